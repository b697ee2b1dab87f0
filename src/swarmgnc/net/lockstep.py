"""The lockstep exchange of the networked simulator (issue 12, stage 2): keys, messages and a blocking inbox.

Every message is one Zenoh put of little-endian float64 values: ``[step, n, values...]`` — the physics tick it
belongs to and how many values follow (what a receiver checks before it uses a sample). The processes and what
they exchange (docs/network.md, "Processes"):

| key | from → to | values |
|---|---|---|
| ``<d>/sim/<id>/records`` | sim → robot | the robot's sensor records of one control period (``sim.split``) |
| ``<d>/<id>/swarmgnc/reply`` | robot → sim | its onboard reply of a control tick (rotor speeds, speed command) |
| ``<d>/<id>/swarmgnc/estimate`` | robot → robots, coordinator | at a guidance tick: its estimate, navigation output |
| ``<d>/coordinator/guidance`` | coordinator → robots | at a guidance tick: the tasks' targets, arming, safety inputs |
| ``<d>/sim/plant`` | sim → coordinator | at a guidance tick: the plants' states (the record, the safety metrics) |
| ``<d>/coordinator/stop`` | coordinator → all | the run is over |
| ``<d>/clock/...`` | sim → all | rosgraph_msgs/Clock (ROS's /clock, rmw_zenoh format) at each guidance tick |

Keys sit under each sender's own prefix (``sim``, ``<id>``, ``coordinator``), the ones the TLS router's access
control gives it (docs/network.md, Security). Presence: each process declares the liveliness token
``<d>/<who>/swarmgnc/ready`` once its subscribers are declared; the simulator starts when it sees all of them.
Publishers are reliable with congestion control BLOCK (lockstep loses nothing) and express (no batching delay).
"""

from __future__ import annotations

import collections
import queue
import struct
import time

import numpy as np

from swarmgnc.core.errors import UserError

DOMAIN = 0


def records_key(rid: str, d: int = DOMAIN) -> str:
    return f"{d}/sim/{rid}/records"


def reply_key(rid: str, d: int = DOMAIN) -> str:
    return f"{d}/{rid}/swarmgnc/reply"


def estimate_key(rid: str, d: int = DOMAIN) -> str:
    return f"{d}/{rid}/swarmgnc/estimate"


def guidance_key(d: int = DOMAIN) -> str:
    return f"{d}/coordinator/guidance"


def plant_key(d: int = DOMAIN) -> str:
    return f"{d}/sim/plant"


def stop_key(d: int = DOMAIN) -> str:
    return f"{d}/coordinator/stop"


def ready_token(who: str, d: int = DOMAIN) -> str:
    return f"{d}/{who}/swarmgnc/ready"


def encode(step: int, values) -> bytes:
    v = np.ascontiguousarray(values, dtype="<f8").reshape(-1)
    return struct.pack("<dd", float(step), float(v.size)) + v.tobytes()


def decode(raw: bytes):
    """(step, values) of a message, or None when it is not one (too short, a count that does not match, a
    step that is not a whole number)."""
    if len(raw) < 16 or len(raw) % 8:
        return None
    step, n = struct.unpack_from("<dd", raw)
    if not (step == step and n == n) or n != (len(raw) - 16) // 8 or step != int(step):
        return None
    return int(step), np.frombuffer(raw, dtype="<f8", offset=16)


class Stopped(Exception):
    """The coordinator ended the run."""


_GONE = "@gone"  # the inbox's own key for a watched process whose ready token went


class Inbox:
    """Messages by key, in arrival order; ``get(key, step)`` blocks until the message of that step is there.
    Malformed messages (``decode``) are dropped and counted in ``malformed``; one of another step than the one
    awaited (a duplicate, a stale one) is dropped and counted in ``out_of_step``."""

    def __init__(self, session, keys, stop: str | None = None, watch=()):
        self._q = queue.Queue()
        self._held = collections.defaultdict(collections.deque)
        self.malformed = 0
        self.out_of_step = 0
        self.stop = stop
        self._subs = [session.declare_subscriber(k, self._on) for k in list(keys) + ([stop] if stop else [])]
        # the processes ``watch`` names (their ready tokens): one that goes ends every wait at once (Zenoh drops a
        # killed peer's tokens when its links close, a frozen one's after the link lease)
        self._watched = {ready_token(w): w for w in watch}
        if self._watched:
            self._subs.append(session.liveliness().declare_subscriber(f"{DOMAIN}/*/swarmgnc/ready", self._on_token))

    def _on(self, sample) -> None:  # Zenoh's thread: keep it short
        self._q.put((str(sample.key_expr), bytes(sample.payload)))

    def _on_token(self, sample) -> None:
        who = self._watched.get(str(sample.key_expr))
        if who is not None and "DELETE" in str(sample.kind):
            self._q.put((_GONE, who))

    def get(self, key: str, step: int, timeout: float, who: str = "", width: int | None = None):
        """The values of the message on ``key`` for ``step``; a ``UserError`` naming ``who`` after ``timeout``
        seconds without it; ``Stopped`` when the stop message arrives first. ``width``: the number of values
        expected (else any)."""
        deadline = time.monotonic() + timeout
        held = self._held[key]
        while True:
            while held:
                raw = held.popleft()
                got = decode(raw)
                if got is None or (width is not None and got[1].size != width):
                    self.malformed += 1
                elif got[0] != step:
                    self.out_of_step += 1
                else:
                    return got[1]
            left = deadline - time.monotonic()
            if left <= 0:
                raise UserError(f"no message from {who or key} for step {step} in {timeout:g} s "
                                f"(is its process running?)")
            try:
                k, raw = self._q.get(timeout=min(left, 0.5))
            except queue.Empty:
                continue
            if k == self.stop:
                raise Stopped()
            if k == _GONE:
                self._after_gone(raw, f"{who or key} at step {step}")
            self._held[k].append(raw)

    def latest(self, key: str, width: int | None = None):
        """(step, values) of the newest well-formed message on ``key`` that has arrived, or None; never waits
        (real time, ``net.realtime``). Older ones are dropped uncounted: superseded, not out of step."""
        while True:
            try:
                k, raw = self._q.get_nowait()
            except queue.Empty:
                break
            if k == self.stop:
                raise Stopped()
            if k == _GONE:
                self._after_gone(raw, f"{key} (real time)")
            self._held[k].append(raw)
        held, got = self._held[key], None
        while held:
            msg = decode(held.popleft())
            if msg is None or (width is not None and msg[1].size != width):
                self.malformed += 1
            else:
                got = msg
        return got

    def _after_gone(self, gone: str, waiting: str) -> None:
        """A watched process went: the end of the run if the stop follows (it may overtake the token), else an error."""
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            try:
                k, raw = self._q.get(timeout=0.1)
            except queue.Empty:
                continue
            if k == self.stop:
                raise Stopped()
            self._held[k].append(raw)
        raise UserError(f"{gone} left the run (its process ended or was killed) while waiting for {waiting}")

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()


def publisher(session, key: str):
    import zenoh

    return session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK, express=True)


def wait_for_tokens(session, who, timeout: float) -> None:
    """Block until the ready tokens of every name in ``who`` are alive; a one-line error naming the missing."""
    want = {ready_token(w): w for w in who}
    deadline = time.monotonic() + timeout
    while True:
        seen = set()
        for reply in session.liveliness().get(f"{DOMAIN}/*/swarmgnc/ready", timeout=2.0):
            if reply.ok is not None:
                seen.add(str(reply.ok.key_expr))
        missing = [w for k, w in want.items() if k not in seen]
        if not missing:
            return
        if time.monotonic() > deadline:
            raise UserError(f"not started after {timeout:g} s: {', '.join(missing)}")
        time.sleep(0.2)
