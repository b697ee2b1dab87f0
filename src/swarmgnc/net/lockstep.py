"""The lockstep exchange of the networked simulator (issue 12, stage 2): keys, messages and a blocking inbox.

Every message is a ROS 2 std_msgs/Float64MultiArray (``ros2_messages.ticked_array_msg``): ``data = [tick,
values...]`` — the physics tick it belongs to, then its values — with one dimension labelled ``tick,values``; a
receiver checks the tick and the number of values before it uses a sample. Each goes on its topic's rmw_zenoh
data key (``<d>/<topic>/std_msgs::msg::dds_::Float64MultiArray_/RIHS01_...``) with rmw_zenoh's attachment, from a
publisher with its liveliness tokens (node ``/<owner>/lockstep``), so ROS 2 nodes on rmw_zenoh see and echo them.
The processes and what they exchange (docs/network.md, "Processes"):

| topic | from → to | values |
|---|---|---|
| ``/sim/<id>/records`` | sim → robot | the robot's sensor records of one control period (``sim.split``) |
| ``/<id>/swarmgnc/reply`` | robot → sim | its onboard reply of a control tick (rotor speeds, speed command) |
| ``/<id>/swarmgnc/estimate`` | robot → robots, coordinator | at a guidance tick: its estimate, navigation output |
| ``/coordinator/guidance`` | coordinator → robots | at a guidance tick: the tasks' targets, arming, safety inputs |
| ``/sim/plant`` | sim → coordinator | at a guidance tick: the plants' states (the record, the safety metrics) |
| ``/coordinator/stop`` | coordinator → all | the run is over |
| ``/clock`` | sim → all | rosgraph_msgs/Clock (ROS's /clock) at each guidance tick |

Keys sit under each sender's own prefix (``<d>/sim``, ``<d>/<id>``, ``<d>/coordinator``), the ones the TLS
router's access control gives it (docs/network.md, Security). Presence: each process declares the liveliness token
``<d>/<who>/swarmgnc/ready`` once its subscribers are declared; the simulator starts when it sees all of them.
Publishers are reliable with congestion control BLOCK (lockstep loses nothing; rmw_zenoh's KEEP_ALL) and express
(no batching delay).
"""

from __future__ import annotations

import collections
import queue
import time

from swarmgnc.core.errors import UserError
from swarmgnc.net import ros2_messages as rm
from swarmgnc.net.ros2_names import KEEP_ALL, QoS, data_key
from swarmgnc.net.ros2_node import Ros2Context

DOMAIN = 0
MESSAGE_TYPE = rm.FLOAT64_MULTI_ARRAY
_TYPE_HASH = rm.type_hash(MESSAGE_TYPE)
QOS = QoS(history=KEEP_ALL)


def topic_key(topic: str, d: int = DOMAIN) -> str:
    """The rmw_zenoh data key of a lockstep topic."""
    return data_key(d, topic, MESSAGE_TYPE, _TYPE_HASH)


def records_key(rid: str, d: int = DOMAIN) -> str:
    return topic_key(f"/sim/{rid}/records", d)


def reply_key(rid: str, d: int = DOMAIN) -> str:
    return topic_key(f"/{rid}/swarmgnc/reply", d)


def estimate_key(rid: str, d: int = DOMAIN) -> str:
    return topic_key(f"/{rid}/swarmgnc/estimate", d)


def guidance_key(d: int = DOMAIN) -> str:
    return topic_key("/coordinator/guidance", d)


def plant_key(d: int = DOMAIN) -> str:
    return topic_key("/sim/plant", d)


def stop_key(d: int = DOMAIN) -> str:
    return topic_key("/coordinator/stop", d)


def ready_token(who: str, d: int = DOMAIN) -> str:
    return f"{d}/{who}/swarmgnc/ready"


def running_token(d: int = DOMAIN) -> str:
    """Declared by the simulator once every process was there and the run began."""
    return f"{d}/sim/swarmgnc/running"


def run_under_way(session, d: int = DOMAIN) -> bool:
    """Whether the simulator's run has begun (a robot process started again joins it)."""
    return any(r.ok is not None for r in session.liveliness().get(running_token(d), timeout=2.0))


def encode(step: int, values) -> bytes:
    return rm.encode(rm.ticked_array_msg(step, values))


def decode(raw: bytes):
    """(step, values) of a message, or None when it is not one (not a Float64MultiArray's CDR, another layout, a
    tick that is not a whole number)."""
    try:
        got = rm.ticked_array_fields(rm.decode(raw, MESSAGE_TYPE))
    except rm.MessageError:
        return None
    return None if got is None else (got["tick"], got["values"])


class Stopped(Exception):
    """The coordinator ended the run."""


class Lost(Exception):
    """A ``tolerate``d process left while a message was awaited (``Inbox.get(..., lost=True)``)."""

    def __init__(self, who: str):
        super().__init__(who)
        self.who = who


_GONE = "@gone"  # the inbox's own key for a watched process whose ready token went
_LOST = "@lost"  # ... for a tolerated one (net.failover)
_BACK = "@back"  # ... a tolerated one's token declared again (a restarted process)


class Inbox:
    """Messages by key, in arrival order; ``get(key, step)`` blocks until the message of that step is there.
    Malformed messages (``decode``) are dropped and counted in ``malformed``; one of another step than the one
    awaited (a duplicate, a stale one) is dropped and counted in ``out_of_step``."""

    def __init__(self, session, keys, stop: str | None = None, watch=(), alias=None, tolerate=()):
        self._q = queue.Queue()
        # alias: messages on key A are filed under key B (a robot's failover estimate stands for its own);
        # tolerate: processes whose leaving is not the end of the run (``gone_at``: when each went, Unix s)
        self._alias = dict(alias or {})
        keys = list(keys) + list(self._alias)
        self._tolerated = set(tolerate)
        self.gone_at: dict[str, float] = {}
        self._lost = []  # tolerated processes gone, not yet raised as Lost
        self.back = []  # tolerated processes whose token came back, in order (the caller takes them)
        watch = list(watch) + sorted(self._tolerated - set(watch))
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
        key = str(sample.key_expr)
        self._q.put((self._alias.get(key, key), bytes(sample.payload)))

    def _on_token(self, sample) -> None:
        who = self._watched.get(str(sample.key_expr))
        if who is not None and "DELETE" in str(sample.kind):
            if who in self._tolerated:
                self.gone_at[who] = time.time()
                self._q.put((_LOST, who))
            else:
                self._q.put((_GONE, who))
        elif who in self._tolerated and who in self.gone_at:
            self._q.put((_BACK, who))

    def get(self, key: str, step: int, timeout: float, who: str = "", width: int | None = None,
            lost: bool = False):
        """The values of the message on ``key`` for ``step``; a ``UserError`` naming ``who`` after ``timeout``
        seconds without it; ``Stopped`` when the stop message arrives first. ``width``: the number of values
        expected (else any). ``lost``: while the message has not come, a tolerated process that left raises
        ``Lost`` (once each; what it sent before it went arrives before the notice of its leaving). ``step``
        None: the first message on ``key`` whatever its step, returned as (step, values)."""
        deadline = time.monotonic() + timeout
        held = self._held[key]
        while True:
            while held:
                raw = held.popleft()
                got = decode(raw)
                if got is None or (width is not None and got[1].size != width):
                    self.malformed += 1
                elif step is not None and got[0] != step:
                    self.out_of_step += 1
                elif step is None:
                    return got
                else:
                    return got[1]
            if lost and self._lost:
                raise Lost(self._lost.pop(0))
            left = deadline - time.monotonic()
            if left <= 0:
                raise UserError(f"no message from {who or key} for step {step} in {timeout:g} s "
                                f"(is its process running?)")
            self._pump(min(left, 0.5), f"{who or key} at step {step}")

    def _pump(self, timeout: float, waiting: str) -> bool:
        """File the next arrival (waiting up to ``timeout`` s; 0: not at all); False if none came. The stop raises
        ``Stopped``; a watched process gone ends the wait for ``waiting`` (``_after_gone``)."""
        try:
            k, raw = self._q.get(timeout=timeout)
        except queue.Empty:
            return False
        if k == self.stop:
            raise Stopped()
        if k == _GONE:
            self._after_gone(raw, waiting)
        self._file(k, raw)
        return True

    def wait_heard(self, keys, timeout: float) -> list[str]:
        """Block until a message has come on each of ``keys`` (kept for ``get``) or ``timeout`` seconds have
        passed; returns the keys not heard. A process joining a run under way waits so before it says it is ready:
        a message from a publisher shows that the publisher has the route to this process's subscribers."""
        deadline = time.monotonic() + timeout
        while True:
            missing = [k for k in keys if not self._held[k]]
            left = deadline - time.monotonic()
            if not missing or left <= 0:
                return missing
            self._pump(min(left, 0.1), "the run under way")

    def _file(self, k, raw) -> None:
        if k == _LOST:
            self._lost.append(raw)
        elif k == _BACK:
            self.back.append(raw)
        else:
            self._held[k].append(raw)

    def latest(self, key: str, width: int | None = None):
        """(step, values) of the newest well-formed message on ``key`` that has arrived, or None; never waits
        (real time, ``net.realtime``). Older ones are dropped uncounted: superseded, not out of step."""
        while self._pump(0.0, f"{key} (real time)"):
            pass
        held, got = self._held[key], None
        while held:
            msg = decode(held.popleft())
            if msg is None or (width is not None and msg[1].size != width):
                self.malformed += 1
            else:
                got = msg
        return got

    def take_lost(self) -> list[str]:
        """The tolerated processes that left since the last call (or ``get``'s ``Lost``), in order; never waits
        (real time, ``net.realtime``)."""
        while self._pump(0.0, "a process gone (real time)"):
            pass
        lost, self._lost = self._lost, []
        return lost

    def take_back(self) -> list[str]:
        """The tolerated processes whose token came back since the last call, in order."""
        back, self.back = self.back, []
        return back

    def _after_gone(self, gone: str, waiting: str) -> None:
        """A watched process went: the end of the run if the stop follows (it may overtake the token), else an error."""
        self.settle(1.0)
        raise UserError(f"{gone} left the run (its process ended or was killed) while waiting for {waiting}")

    def settle(self, seconds: float) -> None:
        """Take what arrives for ``seconds``: ``Stopped`` if the stop does (a process that leaves at the end of
        the run may be heard of before the stop)."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            try:
                k, raw = self._q.get(timeout=0.05)
            except queue.Empty:
                continue
            if k == self.stop:
                raise Stopped()
            self._file(k, raw)

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()


def publisher(session, key: str):
    """A reliable, blocking publisher on a lockstep ``key`` (``topic_key``), declared as rmw_zenoh declares one:
    the node ``/<owner>/lockstep`` of the topic's first name and the publisher's tokens; ``put(encode(...))``
    adds the attachment."""
    import zenoh

    domain, _, rest = key.partition("/")
    topic = "/" + rest.rsplit("/", 2)[0]
    owner = topic.split("/")[1]
    node = Ros2Context.of(session, int(domain)).node_once(f"/{owner}", "lockstep")
    pub = node.publisher(topic, MESSAGE_TYPE, QOS, congestion_control=zenoh.CongestionControl.BLOCK, express=True)
    if pub.key != key:
        raise UserError(f"not a lockstep key: {key}")
    return pub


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
