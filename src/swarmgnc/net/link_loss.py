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

import numpy as np

from swarmgnc.core.errors import UserError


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
        from swarmgnc.mission.failsafe import LinkLoss

        self.engine, self.i = engine, i
        self.rid = engine.team.ids[i]
        self.windows = link_faults(engine.scenario, self.rid)
        self.config = LinkLoss.of(engine.scenario)
        self.heard_t = 0.0  # simulated time of the last guidance message that got through
        self.cut_messages = 0
        self.task = None
        self.lost_t = None

    def cut(self, t: float) -> bool:
        return any(a <= t + 1e-9 < b for a, b in self.windows)

    def heard(self, t: float) -> None:
        self.heard_t = t

    def override(self, t: float, dt: float, me, g):
        """The guidance message ``g`` (n, 10: p_tar, v_tar, hold, responsive, ground mode, armed) in force: as
        it came, or, once nothing has come for ``timeout_s``, a copy with the failsafe task's row ``i``."""
        from swarmgnc.mission.failsafe import LinkLossTask

        if self.task is None:
            if t - self.heard_t < self.config.timeout_s - 1e-9:
                return g
            i = self.i
            home = self.engine.world.initial_pose(self.engine.scenario.robots[i])[0]
            self.task = LinkLossTask(self.rid, home, self.config, flies=bool(self.engine.flies[i]),
                                     ground_z=self.engine.ground_z)
            self.task.start(t, me)
            self.lost_t = t
        p_tar, v_tar = self.task.target(t, dt, me, {}, _drop)
        g = np.array(g, dtype=float)  # the message as decoded is read-only, and stays as it came
        g[self.i] = (*p_tar, *v_tar, 0.0, 1.0, float(self.task.ground_mode), float(bool(self.task.wants_armed)))
        return g

    def stats(self) -> dict:
        return {"link_cut_messages": self.cut_messages, "link_lost_t": self.lost_t,
                "link_failsafe_phase": None if self.task is None else self.task.phase}


def _drop(event) -> None:
    """The robot keeps no events: the coordinator's mission reports the link loss."""
