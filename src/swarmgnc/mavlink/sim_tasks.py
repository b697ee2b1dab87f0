"""The few tasks a ground station needs that a scenario does not: armed on the ground, a timed wait, offboard.

They are ``mission.tasks.TaskRuntime``s the engine runs like any other, so their targets go through the
potential field and the safety layer; the two flight-like ones also tell the engine ``wants_armed`` and
``ground_mode`` as ``mission.flight_tasks`` does.
"""
from __future__ import annotations

import math

import numpy as np

from swarmgnc.guidance.safety_filter import GROUND_FLIGHT, GROUND_LANDING, GROUND_NONE
from swarmgnc.mavlink.offboard import flyable
from swarmgnc.mavlink.vehicle import Setpoint
from swarmgnc.mission import flight_tasks as F
from swarmgnc.mission import tasks as T

# PX4's COM_DISARM_PRFLT: an armed drone that has not taken off disarms after this long
DISARM_PREFLIGHT_S = 10.0
# how far an offboard velocity carrot may run ahead of the drone (m): a drone the safety layer holds back
# does not wind up a target it would then race to
OFFBOARD_LEASH_M = 1.0
# how far an acceleration-only setpoint's velocity may run ahead of the drone's (m/s), for the same reason
OFFBOARD_VEL_LEASH = 1.0
# a position setpoint this close above the ground (m) or below it is a landing: the flight row's H_min
# (SAFETY_SPEC §2.4) would otherwise hold the drone there
FLOOR_M = 0.3
# a landing carrot's lead below the drone (m), as the land task's descent keeps its own below it
LAND_PUSH_M = 0.3
# the horizontal speed a landing may touch down at (m/s; SAFETY_SPEC §6: ‖v_xy‖ ≤ 0.5 m/s below 1 m)
LAND_XY_SPEED = 0.5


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
    """Follow the latest offboard setpoint (``source()`` returns it, world NED; None: hold) as PX4's position
    controller does, per axis, through the potential field (and so the safety layer):

    - a position is the target, its velocity (if given) the feed-forward;
    - a velocity alone moves a carrot at that velocity, kept within OFFBOARD_LEASH_M of the drone;
    - an acceleration alone is integrated into the carrot's velocity, kept within OFFBOARD_VEL_LEASH of the
      drone's (so that one the safety layer holds back does not wind up a speed it would then race to);
    - an acceleration with a position or a velocity is PX4's feed-forward: the target velocity is shifted by
      a / (2 k_v) (``gains()`` = the field's k_p_xy, k_p_z, k_v_xy, k_v_z), so the field's attraction
      2 K_v δv carries it (by a / (2 k_p) on the position where k_v is 0);
    - a setpoint PX4 would not fly (``offboard.flyable``) stops the drone (PX4's failsafe setpoint).

    Landing: a target at or below the ground's flight floor (``FLOOR_M`` above ``ground_z``), or a descent
    asked for within FLIGHT_ABOVE_M of the ground, while the drone moves no faster than LAND_XY_SPEED across
    it, switches the ground row to its touchdown form (the impact speed bounded) and keeps the carrot below the
    drone, so it settles on the ground and the land detector says landed; ``disarm_s()`` (PX4's COM_DISARM_LAND) later it wants the motors off (DISARM_PREFLIGHT_S if it
    never took off). On the ground the drone stays on it (ground mode "none") until a setpoint lifts it."""

    kind = "offboard"

    def __init__(self, robot_id, source, armed: bool, gains, ground_z: float = 0.0, disarm_s=lambda: 2.0, **kw):
        super().__init__(robot_id, **kw)
        self.source, self.gains, self.disarm_s = source, gains, disarm_s
        self.ground_z = float(ground_z)
        self.wants_armed = bool(armed)
        self.ground_mode = GROUND_NONE
        self.carrot = self.carrot_v = None
        self.landing = False
        self.landed_for = 0.0
        self.flew = False   # left the ground since the task began (PX4: taken off since arming)

    def arm(self) -> None:
        """Armed again (by a command): the auto-disarm counts from here."""
        self.wants_armed, self.landed_for, self.flew = True, 0.0, False

    def start(self, t, me):
        super().start(t, me)
        self.carrot = np.array(me.position, dtype=float)
        self.carrot_v = np.array(me.velocity, dtype=float)

    def target(self, t, dt, me, states, emit):
        p, v = np.asarray(me.position, dtype=float), np.asarray(me.velocity, dtype=float)
        sp = self.source()
        if sp is not None and not flyable(sp):
            sp = Setpoint(velocity=np.zeros(3))   # PX4's failsafe setpoint: stop
        given = (None, None, None) if sp is None else (sp.position, sp.velocity, sp.acceleration)
        pos, vel, acc = (np.full(3, np.nan) if x is None else np.asarray(x, dtype=float) for x in given)
        has_p, has_v, has_a = np.isfinite(pos), np.isfinite(vel), np.isfinite(acc)
        only_a = has_a & ~has_p & ~has_v
        cv = np.where(has_v, vel, np.where(only_a, self.carrot_v + np.where(only_a, acc, 0.0) * dt, 0.0))
        cv = np.where(only_a, np.clip(cv, v - OFFBOARD_VEL_LEASH, v + OFFBOARD_VEL_LEASH), cv)
        self.carrot_v = np.where(only_a, cv, v)   # an axis leaving acceleration-only starts from the drone's
        self.carrot = self.carrot + cv * dt
        gap = self.carrot - p
        dist = float(np.linalg.norm(gap))
        if dist > OFFBOARD_LEASH_M:
            self.carrot = p + gap * (OFFBOARD_LEASH_M / dist)
        self.carrot[has_p] = pos[has_p]
        p_tar, v_tar = self.carrot.copy(), cv.copy()
        ff = has_a & ~only_a
        if ff.any():
            kp_xy, kp_z, kv_xy, kv_z = self.gains()
            kp, kv = np.array([kp_xy, kp_xy, kp_z]), np.array([kv_xy, kv_xy, kv_z])
            by_v = ff & (kv > 0)
            v_tar[by_v] += acc[by_v] / (2.0 * kv[by_v])
            by_p = ff & ~by_v
            p_tar[by_p] += acc[by_p] / (2.0 * kp[by_p])
        return self._ground(dt, me, p, p_tar, v_tar, has_p[2])

    def _ground(self, dt, me, p, p_tar, v_tar, z_given: bool):
        """The ground row and the landing on setpoints (class docstring); returns (p_tar, v_tar)."""
        height = self.ground_z - p[2]
        down = (p_tar[2] >= self.ground_z - FLOOR_M) if z_given else (v_tar[2] > 0.0 and height < F.FLIGHT_ABOVE_M)
        # a drone moving across the ground faster than a landing allows keeps the flight row (its floor) until
        # it slows: touching down at speed is a crash, whatever the setpoint says
        self.landing = bool(down and math.hypot(me.velocity[0], me.velocity[1]) <= LAND_XY_SPEED)
        if me.landed:
            self.ground_mode = GROUND_NONE
            self.landed_for += dt
            # PX4's auto-disarm: COM_DISARM_LAND after a landing, COM_DISARM_PRFLT when it never took off
            if (self.landing or not self.flew) and \
                    self.landed_for >= (self.disarm_s() if self.flew else DISARM_PREFLIGHT_S):
                self.wants_armed = False
        else:
            self.landed_for = 0.0
            self.flew = self.flew or bool(me.armed)
            self.ground_mode = GROUND_LANDING if self.landing else GROUND_FLIGHT
        if self.landing:
            # below the drone, and down at the touchdown speed: it reaches the ground and asks for less than hover
            p_tar[2] = max(p_tar[2], p[2] + LAND_PUSH_M)
            v_tar[2] = max(v_tar[2], F.CRAWL_SPEED)
            self.carrot[2] = p_tar[2]
        return p_tar, v_tar
