"""A robot process's radio link to the coordinator, in real time (issue 12, item 5: link loss → the failsafe).

The coordinator's guidance message (every robot's targets, safety inputs and arming) comes every guidance tick.
A robot that has heard none for the scenario's ``link_loss.timeout_s`` (simulated s) flies its link-loss
failsafe on its own computer: ``mission.failsafe.LinkLossTask`` (brake and hold for ``hold_s``, then return to
its launch point and land, or land where it is; a ground robot stops) supplies its own row of the guidance
inputs from then on, and its guidance and safety layer go on as before, on its neighbours' states from their
link. It keeps the failsafe when the link comes back (PX4 stays in its failsafe mode until switched out).

The scenario's ``link_lost`` faults cut the link, both ways, for a window of simulated time: the coordinator's
messages are dropped as they arrive (``cut_messages``) and the robot's estimates to it are not sent; its
odometry to its neighbours goes on (the robots' mesh is another link). The coordinator notices as long after
the last estimate it had (``net.processes.NetTeam``) and gives the robot's work to the others
(``MissionEngine.link_lost``). Lockstep cannot lose a message (every process waits for every one), so a
scenario with a ``link_lost`` fault runs among processes only in real time.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np

from swarmgnc.core.errors import UserError
from swarmgnc.net import lockstep as ls

# a process's heartbeat, from a thread of its own: 5 a second (MAVLink's HEARTBEAT is 1), so the default 3 s of
# silence is 15 beats missed
BEAT_PERIOD_S = 0.2


def heartbeat_key(who: str) -> str:
    """Where ``who`` (a robot's id, or ``coordinator``) beats: ``<d>/<who>/swarmgnc/heartbeat/...``."""
    return ls.topic_key(f"/{who}/swarmgnc/heartbeat")


class Heartbeat:
    """``who``'s heartbeat: a thread that puts a message on ``heartbeat_key(who)`` every ``BEAT_PERIOD_S`` of
    wall time while ``sending()`` says so. Link loss is the link's silence, not the process's: the main loop
    may stall for seconds (a kernel compiled mid-run, a slow guidance tick) while the radio link is up, as a
    ground station's heartbeat goes on while its planner thinks (MAVLink's HEARTBEAT, PX4's data-link loss)."""

    def __init__(self, session, who: str, sending=lambda: True):
        self._pub = ls.publisher(session, heartbeat_key(who))
        self._sending = sending
        self._stop = threading.Event()
        self.sent = 0
        self._thread = threading.Thread(target=self._beat, name=f"{who} heartbeat", daemon=True)
        self._thread.start()

    def _beat(self) -> None:
        while not self._stop.wait(BEAT_PERIOD_S):
            if self._sending():
                try:
                    self._pub.put(ls.encode(self.sent, [time.time()]))
                except Exception:  # the session is closing under it
                    return
                self.sent += 1

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)


class BeatListener:
    """The heartbeats of ``who`` as they arrive (on Zenoh's thread): ``take()`` — whether any came since the
    last call."""

    def __init__(self, session, who: str):
        self._fresh = False
        self.received = 0
        self._sub = session.declare_subscriber(heartbeat_key(who), self._arrived)

    def _arrived(self, sample) -> None:
        self._fresh = True
        self.received += 1

    def take(self) -> bool:
        fresh, self._fresh = self._fresh, False
        return fresh

    def close(self) -> None:
        self._sub.undeclare()


def link_faults(scenario, rid: str) -> list[tuple[float, float]]:
    """The windows ``[start, end)`` (simulated s) in which robot ``rid``'s link is cut by the scenario."""
    return [(f.at_s, f.at_s + (f.for_s if f.for_s is not None else math.inf))
            for f in scenario.faults if f.type == "link_lost" and f.robot == rid]


def refuse_in_lockstep(scenario) -> None:
    """A one-line error for a scenario with a ``link_lost`` fault run among processes in lockstep."""
    for k, f in enumerate(scenario.faults):
        if f.type == "link_lost":
            raise UserError(f"faults[{k}]: a link_lost fault needs --realtime among processes (lockstep waits for "
                            f"every message, so it cannot lose one); `swarmgnc run` stands in for it in one process")


class LinkWatch:
    """Robot ``rid``'s end of the link: ``cut(t)``, and ``override(t, dt, me, g)`` at each guidance tick."""

    def __init__(self, engine, i: int):
        self.engine, self.i = engine, i
        self.rid = engine.team.ids[i]
        self.windows = link_faults(engine.scenario, self.rid)
        self.config = engine.link_loss
        self.heard_t = 0.0  # simulated time of the last guidance message that got through
        self.cut_messages = 0
        self.task = None
        self.lost_t = None
        self.now = 0.0  # simulated time of the last guidance tick
        self._beat = self._coordinator = None

    def connect(self, session) -> None:
        """Real time: its own heartbeat (silent while its link is cut) and the coordinator's, listened to."""
        self._beat = Heartbeat(session, self.rid, sending=lambda: not self.cut(self.now))
        self._coordinator = BeatListener(session, "coordinator")

    def cut(self, t: float) -> bool:
        return any(a <= t + 1e-9 < b for a, b in self.windows)

    def heard(self, t: float) -> None:
        self.heard_t = t

    def arrived(self, t: float, got):
        """At guidance tick ``t``: the coordinator's newest guidance message ``got`` (or None) as the link lets
        it through (None while cut); the link is heard if it or a heartbeat of the coordinator's came."""
        self.now = t
        beat = self._coordinator.take() if self._coordinator is not None else False
        if self.cut(t):
            self.cut_messages += got is not None
            return None
        if got is not None or beat:
            self.heard(t)
        return got

    def close(self) -> None:
        for end in (self._beat, self._coordinator):
            if end is not None:
                end.close()

    def override(self, t: float, dt: float, me, g):
        """The guidance message ``g`` (n, 10: p_tar, v_tar, hold, responsive, ground mode, armed) in force: as
        it came, or, once nothing has come for ``timeout_s``, a copy with the failsafe task's row ``i``."""
        if self.task is None:
            if t - self.heard_t < self.config.timeout_s - 1e-9:
                return g
            self.task = self.engine.link_loss_task(self.rid)
            self.task.start(t, me)
            self.lost_t = t
        p_tar, v_tar = self.task.target(t, dt, me, {}, _drop)
        g = np.array(g, dtype=float)  # the message as decoded is read-only, and stays as it came
        g[self.i] = (*p_tar, *v_tar, 0.0, 1.0, float(self.task.ground_mode), float(bool(self.task.wants_armed)))
        return g

    def stats(self) -> dict:
        return {"link_cut_messages": self.cut_messages, "link_lost_t": self.lost_t,
                "link_failsafe_phase": None if self.task is None else self.task.phase,
                "heartbeats_sent": None if self._beat is None else self._beat.sent,
                "coordinator_heartbeats": None if self._coordinator is None else self._coordinator.received}


def _drop(event) -> None:
    """The robot keeps no events: the coordinator's mission reports the link loss."""
