"""The few tasks a ground station needs that a scenario does not: armed on the ground, a timed wait, offboard.

They are ``mission.tasks.TaskRuntime``s the engine runs like any other, so their targets go through the
potential field and the safety layer; the two flight-like ones also tell the engine ``wants_armed`` and
``ground_mode`` as ``mission.flight_tasks`` does.
"""
from __future__ import annotations

import numpy as np

from swarmgnc.guidance.safety_filter import GROUND_FLIGHT, GROUND_NONE
from swarmgnc.mission import tasks as T

# PX4's COM_DISARM_PRFLT: an armed drone that has not taken off disarms after this long
DISARM_PREFLIGHT_S = 10.0
# how far an offboard velocity carrot may run ahead of the drone (m): a drone the safety layer holds back
# does not wind up a target it would then race to
OFFBOARD_LEASH_M = 1.0


class ArmedOnGround(T.TaskRuntime):
    """Armed, motors idling on the ground where it is, until ``timeout_s`` passes (then it disarms)."""

    kind = "armed"

    def __init__(self, robot_id, timeout_s: float = DISARM_PREFLIGHT_S, **kw):
        super().__init__(robot_id, **kw)
        self.timeout_s = float(timeout_s)
        self.wants_armed = True
        self.ground_mode = GROUND_NONE
        self.position = None

    def start(self, t, me):
        super().start(t, me)
        self.position = np.array(me.position, dtype=float)

    def target(self, t, dt, me, states, emit):
        if self.timeout_s > 0 and t - self.started_t >= self.timeout_s:
            self.wants_armed = False
            self.finish(t, emit, reason="timeout")
        return self.position, np.zeros(3)


class DelayTask(T.TaskRuntime):
    """Hold where it is for ``seconds`` (NAV_DELAY, a waypoint's hold time)."""

    kind = "delay"
    finite = True

    def __init__(self, robot_id, seconds: float, **kw):
        super().__init__(robot_id, **kw)
        self.seconds = max(0.0, float(seconds))
        self.position = None

    def start(self, t, me):
        super().start(t, me)
        self.position = np.array(me.position, dtype=float)

    def target(self, t, dt, me, states, emit):
        if t - self.started_t >= self.seconds - 1e-9:
            self.finish(t, emit)
        return self.position, np.zeros(3)


class OffboardTask(T.TaskRuntime):
    """Follow the latest offboard setpoint (``source()`` returns it, world NED; None: hold).

    A position setpoint is the target (its velocity, if any, the feed-forward); a velocity alone moves a
    carrot at that velocity, kept within OFFBOARD_LEASH_M of the drone. NaN components are left to the
    carrot (non-finite ones too). Yaw and acceleration are not flown: the field sets the heading, the controller the acceleration.
    On the ground the drone stays on it (ground mode "none") until a setpoint lifts it."""

    kind = "offboard"

    def __init__(self, robot_id, source, armed: bool, **kw):
        super().__init__(robot_id, **kw)
        self.source = source
        self.wants_armed = bool(armed)
        self.ground_mode = GROUND_NONE
        self.carrot = None

    def start(self, t, me):
        super().start(t, me)
        self.carrot = np.array(me.position, dtype=float)

    def target(self, t, dt, me, states, emit):
        p = np.asarray(me.position, dtype=float)
        self.ground_mode = GROUND_NONE if me.landed else GROUND_FLIGHT
        sp = self.source()
        vel = np.zeros(3)
        if sp is not None and sp.velocity is not None:
            vel = np.where(np.isfinite(sp.velocity), sp.velocity, 0.0)
        self.carrot = self.carrot + vel * dt
        gap = self.carrot - p
        dist = float(np.linalg.norm(gap))
        if dist > OFFBOARD_LEASH_M:
            self.carrot = p + gap * (OFFBOARD_LEASH_M / dist)
        if sp is not None and sp.position is not None:
            given = np.isfinite(sp.position)
            self.carrot[given] = sp.position[given]
        return self.carrot.copy(), vel
