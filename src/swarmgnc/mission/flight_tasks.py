"""Flight-phase tasks of a drone: take off, land, return to launch (SAFETY_SPEC §6, PX4's profiles).

Each is a ``tasks.TaskRuntime`` the engine runs like any other task, and each tells the engine two more
things every tick, read after ``target``:

- ``wants_armed``: the motors should be armed (a takeoff arms once navigation is ready; a landing disarms
  once it has been landed for ``landed_hold_s``);
- ``ground_mode``: which ground barrier the safety layer applies — ``GROUND_NONE`` (2) on the ground and in
  the first centimetres of a takeoff, ``GROUND_FLIGHT`` (0) in flight, ``GROUND_LANDING`` (1) while coming
  down to touch (the touchdown form).

Heights are above the world's ground (``ground_z``, NED z of the terrain; altitude = ground_z − z). Targets are
a point that moves at the profile's speed (a carrot) plus that velocity, so potential-field attraction follows
it without overshoot; the carrot waits when the robot falls behind (the field limits vertical speed to
``v_lim_z``, which may be below the profile's speed).

``mission_window(tasks)`` gives the part of a robot's tasks that is the mission proper (takeoff, landing and
the return excluded), for mission times comparable with flights that started in the air.
"""

from __future__ import annotations

import math

import numpy as np

from swarmgnc.comms.messages import Event, StateEstimate
from swarmgnc.guidance.safety_filter import GROUND_FLIGHT, GROUND_LANDING, GROUND_NONE
from swarmgnc.mission import tasks as T


# PX4's defaults (SAFETY_SPEC §6)
TAKEOFF_ALTITUDE_M = 2.5  # mission takeoff altitude
TAKEOFF_SPEED = 1.5  # MPC_TKO_SPEED
TAKEOFF_RAMP_S = 3.0  # MPC_TKO_RAMP_T
DESCENT_SPEED = 1.5  # MPC_Z_V_AUTO_DN: normal descent above LAND_ALT1
LAND_SPEED = 0.7  # MPC_LAND_SPEED, below LAND_ALT2
CRAWL_SPEED = 0.3  # MPC_LAND_CRWL, below LAND_ALT3
LAND_ALT1, LAND_ALT2, LAND_ALT3 = 10.0, 5.0, 1.0  # MPC_LAND_ALT1..3 (m above the ground)
LANDED_HOLD_S = 1.0  # LNDMC_TRIG_TIME
DESCENT_RAMP_S = 2.0  # the descent's speed ramps in from the hover
COLUMN_MARGIN_M = 0.5  # a robot this much higher than a drone on the ground is in its climb's way
AHEAD_M = 0.3  # a robot further ahead of its vertical carrot than this takes the carrot with it
FLIGHT_ABOVE_M = 0.5  # the ground row comes on above H_min (0.3 m) + 0.2 m
RTL_ACCEPT_M = 2.0  # the return is home within this horizontally (PX4's NAV_ACC_RAD idea; its default is 10 m)
# a landing that has waited this long on a robot in its column (one landed on its spot, one holding below it)
# moves over to the nearest free spot LAND_ASIDE_RADII × its clear radius away, rather than hover for ever
LAND_WAIT_S = 5.0
LAND_ASIDE_RADII = (3.0, 6.0)

FLIGHT_PHASE_KINDS = ("takeoff", "land", "return_to_launch", "companion_loss", "link_loss")


def _vec(x):
    return np.asarray(x, dtype=float)


def descent_speed_at(height: float, fast: float = DESCENT_SPEED, land: float = LAND_SPEED,
                     crawl: float = CRAWL_SPEED, alt1: float = LAND_ALT1, alt2: float = LAND_ALT2,
                     alt3: float = LAND_ALT3) -> float:
    """PX4's landing descent speed (m/s) at ``height`` m above the ground: ``fast`` above alt1, blended linearly
    down to ``land`` at alt2, ``land`` below alt2, ``crawl`` below alt3."""
    if height >= alt1:
        return fast
    if height >= alt2:
        u = (height - alt2) / (alt1 - alt2)
        return land + u * (fast - land)
    if height >= alt3:
        return land
    return crawl


def _lag_gain(lag: float, slow_m: float, stop_m: float) -> float:
    """1 while the robot is within slow_m of the carrot, 0 beyond stop_m, linear between."""
    if lag <= slow_m:
        return 1.0
    if lag >= stop_m:
        return 0.0
    return 1.0 - (lag - slow_m) / (stop_m - slow_m)


def _column_busy(me: StateEstimate, states, xy, radius: float, below: bool) -> bool:
    """Another robot (not crashed) within ``radius`` horizontally of ``xy`` and in the column the drone is about
    to fly through: below it (a descent), or above it and in the air (a climb; robots standing beside it on
    the ground do not count, so two drones parked close together do not wait for each other for ever)."""
    return bool(_in_column(me, states, xy, radius, below))


def _in_column(me: StateEstimate, states, xy, radius: float, below: bool) -> list:
    """The ids of the robots ``_column_busy`` finds (in the order of ``states``)."""
    if radius <= 0 or not states:
        return []
    z = me.position[2]
    found = []
    for rid, other in states.items():
        if rid == me.robot_id or getattr(other, "crashed", False):
            continue
        q = other.position
        if math.hypot(q[0] - xy[0], q[1] - xy[1]) >= radius:
            continue
        if (q[2] > z) if below else (q[2] < z - COLUMN_MARGIN_M and not getattr(other, "landed", False)):
            found.append(rid)
    return found


def free_landing_spot(me: StateEstimate, states, xy, radius: float, occupants):
    """The nearest spot to ``xy`` whose column below ``me`` is free: eight directions at each of
    ``LAND_ASIDE_RADII`` × ``radius``, the first pointing away from the occupants; None if none is."""
    xy = _vec(xy)[:2]
    away = xy - np.mean([_vec(states[rid].position)[:2] for rid in occupants], axis=0) if occupants else np.zeros(2)
    a0 = math.atan2(away[1], away[0]) if np.hypot(*away) > 1e-6 else 0.0
    for k_r in LAND_ASIDE_RADII:
        for k in (0, 1, -1, 2, -2, 3, -3, 4):
            a = a0 + k * math.pi / 4
            spot = xy + k_r * radius * np.array([math.cos(a), math.sin(a)])
            if not _in_column(me, states, spot, radius, below=True):
                return spot
    return None


class _Quiet:
    """An ``emit`` for a sub-task: its own task_done is not the flight task's (the engine would move on), and
    its phases are reported as the flight task's."""

    def __init__(self, emit):
        self.emit = emit

    def __call__(self, event):
        if event.kind not in ("task_done", "flight_phase"):
            self.emit(event)


class _Climb:
    """A vertical climb from where the robot is to NED z ``z_goal``: a carrot whose speed ramps up over ramp_s
    (PX4's takeoff ramp); xy held where the climb began. Starts once navigation is ready (and the motors
    armed) and the column above is clear."""

    def __init__(self, z_goal, speed, ramp_s, tolerance_m, ground_z, clear_radius_m):
        self.z_goal = z_goal
        self.speed = speed
        self.ramp_s = ramp_s
        self.tolerance_m = tolerance_m
        self.ground_z = ground_z
        self.clear_radius_m = clear_radius_m
        self.anchor = None  # (x, y, z) where the climb began
        self.z_c = None  # the carrot's z
        self.elapsed = 0.0
        self.v_now = 0.0
        self.airborne = False  # above FLIGHT_ABOVE_M once (the flight ground row from then on)
        self.done = False

    def step(self, dt, me, states):
        """(p_tar, v_tar, ground_mode); sets ``done``."""
        p = _vec(me.position)
        if p[2] <= self.z_goal + self.tolerance_m and self.anchor is None and me.nav_ready:
            self.done = True  # already at or above the goal (an estimate not yet ready is not believed)
        if not self.airborne and self.ground_z - p[2] > FLIGHT_ABOVE_M:
            self.airborne = True
        mode = GROUND_FLIGHT if self.airborne else GROUND_NONE
        if self.done:
            hold = p if self.anchor is None else np.array([self.anchor[0], self.anchor[1], self.z_goal])
            return hold, np.zeros(3), mode
        ready = me.nav_ready and me.armed and not me.crashed
        if self.anchor is None:
            if not ready or _column_busy(me, states, p[:2], self.clear_radius_m, below=False):
                return p, np.zeros(3), mode  # stay where it is (on the ground: stay on it)
            self.anchor = p.copy()
            self.z_c = float(p[2])
        if not ready:  # lost readiness mid-climb: hold the carrot (the engine decides what follows)
            return np.array([self.anchor[0], self.anchor[1], self.z_c]), np.zeros(3), mode
        self.elapsed += dt
        ramp = 1.0 if self.ramp_s <= 0 else min(1.0, self.elapsed / self.ramp_s)
        if p[2] < self.z_c - AHEAD_M:  # well ahead of the carrot: it does not pull the robot back down
            self.z_c = max(self.z_goal, float(p[2]) + AHEAD_M)
        lag = p[2] - self.z_c
        self.v_now = self.speed * ramp * _lag_gain(lag, 0.5, 1.5)
        self.z_c = max(self.z_goal, self.z_c - self.v_now * dt)
        at_top = self.z_c <= self.z_goal
        v_z = 0.0 if at_top else -self.v_now
        if at_top and abs(p[2] - self.z_goal) <= self.tolerance_m:
            self.done = True
        return np.array([self.anchor[0], self.anchor[1], self.z_c]), np.array([0.0, 0.0, v_z]), mode


class _Descent:
    """A vertical descent onto ``xy`` at PX4's landing profile, until the robot has been landed for hold_s.

    The carrot is not stopped at the ground: it keeps going down at the crawl speed (waiting whenever the robot
    is behind), so the drone touches down even when its height estimate is off, and keeps asking for less
    thrust than its weight once on the ground."""

    def __init__(self, xy, speeds, ground_z, hold_s, clear_radius_m, ramp_s=DESCENT_RAMP_S):
        self.xy = _vec(xy)[:2].copy()
        self.ramp_s = ramp_s  # from hovering to the profile's speed (a step would make the field overshoot it)
        self.elapsed = 0.0
        self.speeds = speeds  # (fast, land, crawl)
        self.ground_z = ground_z
        self.hold_s = hold_s
        self.clear_radius_m = clear_radius_m
        self.z_c = None
        self.landed_for = 0.0
        self.waited = 0.0  # how long the column below has been busy, without a break
        self.below = []    # who was in it at the last step
        self.done = False

    def step(self, dt, me, states):
        p = _vec(me.position)
        if self.z_c is None:
            self.z_c = float(p[2])
        if me.landed:
            self.landed_for += dt
        else:
            self.landed_for = 0.0
        if self.landed_for >= self.hold_s - 1e-9:
            self.done = True
        mode = GROUND_NONE if me.landed else GROUND_LANDING
        fast, land, crawl = self.speeds
        # the speed at the carrot's height: it is below the robot, so the slower of the two
        height = self.ground_z - self.z_c
        v = descent_speed_at(height, fast, land, crawl)
        self.elapsed += dt
        if self.ramp_s > 0:
            v *= min(1.0, self.elapsed / self.ramp_s)
        self.below = _in_column(me, states, self.xy, self.clear_radius_m, below=True)
        if self.below:
            v = 0.0  # someone is below in the landing column: wait
            self.waited += dt
        else:
            self.waited = 0.0
        if p[2] > self.z_c + AHEAD_M:  # well below the carrot: it does not pull the robot back up
            self.z_c = float(p[2]) - AHEAD_M
        lag = self.z_c - p[2]
        v *= _lag_gain(lag, 0.1, 0.6)
        self.z_c += v * dt
        return np.array([self.xy[0], self.xy[1], self.z_c]), np.array([0.0, 0.0, v]), mode


class FlightTask(T.TaskRuntime):
    """What the three flight tasks share: ``wants_armed``, ``ground_mode`` and the world's ground."""

    finite = True

    def __init__(self, robot_id, ground_z: float = 0.0, **kw):
        super().__init__(robot_id, **kw)
        self.ground_z = float(ground_z)
        self.wants_armed = False
        self.ground_mode = GROUND_NONE
        self.phase = "waiting"

    def _phase(self, t, emit, phase):
        if phase != self.phase:
            self.phase = phase
            emit(Event(t, self.robot_id, "flight_phase", {"task": self.kind, "phase": phase}))


class TakeoffTask(FlightTask):
    """Climb vertically from where the robot is to ``altitude_m`` above the ground at PX4's takeoff profile
    (``speed`` ramped in over ``ramp_s``); done within ``tolerance_m`` of that height. Waits, on the ground and
    disarmed, until the robot's navigation is ready; then wants the motors armed, and climbs once they are
    (and no other robot is within ``clear_radius_m`` horizontally)."""

    kind = "takeoff"

    def __init__(self, robot_id, altitude_m: float = TAKEOFF_ALTITUDE_M, speed: float = TAKEOFF_SPEED,
                 ramp_s: float = TAKEOFF_RAMP_S, tolerance_m: float = 0.3, ground_z: float = 0.0,
                 clear_radius_m: float = 1.0, **kw):
        super().__init__(robot_id, ground_z=ground_z, **kw)
        self.altitude_m = float(altitude_m)
        self.climb_speed = float(speed)  # not ``speed``: the engine sizes horizontal speed limits by that name
        self.ramp_s = float(ramp_s)
        self.tolerance_m = float(tolerance_m)
        self.clear_radius_m = float(clear_radius_m)
        self.climb = None

    def start(self, t, me):
        super().start(t, me)
        self.climb = _Climb(self.ground_z - self.altitude_m, self.climb_speed, self.ramp_s, self.tolerance_m,
                            self.ground_z, self.clear_radius_m)

    def target(self, t, dt, me, states, emit):
        self.wants_armed = bool(me.nav_ready and not me.crashed)
        p_tar, v_tar, self.ground_mode = self.climb.step(dt, me, states)
        if self.climb.anchor is not None:
            self._phase(t, emit, "climb")
        if self.climb.done:
            self.finish(t, emit)
        return p_tar, v_tar


class LandTask(FlightTask):
    """Land here, or at ``position`` (its xy: flown to at the current height first, at ``speed``): descend with
    PX4's landing profile (``descent_speed`` above 10 m, blending to 0.7 m/s below 5 m, 0.3 m/s below 1 m);
    done once the robot has been landed for ``landed_hold_s``, and then wants the motors disarmed."""

    kind = "land"

    def __init__(self, robot_id, position=None, speed: float = 2.0, descent_speed: float = DESCENT_SPEED,
                 land_speed: float = LAND_SPEED, crawl_speed: float = CRAWL_SPEED, ground_z: float = 0.0,
                 landed_hold_s: float = LANDED_HOLD_S, tolerance_m: float = 0.5, clear_radius_m: float = 1.0, **kw):
        super().__init__(robot_id, ground_z=ground_z, **kw)
        self.position = None if position is None else _vec(position).copy()
        self.approach_speed = float(speed)
        self.speeds = (float(descent_speed), float(land_speed), float(crawl_speed))
        self.landed_hold_s = float(landed_hold_s)
        self.tolerance_m = float(tolerance_m)
        self.clear_radius_m = float(clear_radius_m)
        self.approach = None  # a GotoTask to above the landing point, if it is elsewhere
        self.descent = None
        self._said_blocked = False  # a landing with no free spot says so once

    def start(self, t, me):
        super().start(t, me)
        self.wants_armed = bool(me.armed)
        p = _vec(me.position)
        xy = p[:2] if self.position is None else self.position[:2]
        self.position = np.array([xy[0], xy[1], self.ground_z])
        if not me.landed and math.hypot(*(p[:2] - xy)) > self.tolerance_m:
            self.approach = T.GotoTask(self.robot_id, [xy[0], xy[1], p[2]], self.approach_speed,
                                       tolerance=self.tolerance_m)
            self.approach.start(t, me)
        self.descent = _Descent(xy, self.speeds, self.ground_z, self.landed_hold_s, self.clear_radius_m)

    def target(self, t, dt, me, states, emit):
        if self.approach is not None and not self.approach.done:
            self._phase(t, emit, "approach")
            self.ground_mode = GROUND_FLIGHT
            p_tar, v_tar = self.approach.target(t, dt, me, states, _Quiet(emit))
            if not self.approach.done:
                return p_tar, v_tar
        self._phase(t, emit, "descend" if not me.landed else "landed")
        p_tar, v_tar, self.ground_mode = self.descent.step(dt, me, states)
        if self.descent.waited >= LAND_WAIT_S and not me.landed:
            self._move_aside(t, me, states, emit)
        if self.descent.done:
            self.wants_armed = False
            self.finish(t, emit)
        return p_tar, v_tar


    def _move_aside(self, t, me, states, emit) -> None:
        """The column below has been busy for LAND_WAIT_S: land at the nearest free spot instead (a
        ``landing_moved`` event), or say ``blocked`` once if there is none (and go on waiting)."""
        below = list(self.descent.below)
        spot = free_landing_spot(me, states, self.descent.xy, self.clear_radius_m, below)
        if spot is None:
            if not self._said_blocked:
                self._said_blocked = True
                emit(Event(t, self.robot_id, "blocked", {"where": [float(x) for x in self.position], "task": self.kind,
                                                         "why": f"no free landing spot ({', '.join(below)} below)"}))
            self.descent.waited = 0.0
            return
        old = self.descent.xy.copy()
        p = _vec(me.position)
        self.position = np.array([spot[0], spot[1], self.ground_z])
        self.approach = T.GotoTask(self.robot_id, [spot[0], spot[1], p[2]], self.approach_speed,
                                   tolerance=self.tolerance_m)
        self.approach.start(t, me)
        self.descent = _Descent(spot, self.speeds, self.ground_z, self.landed_hold_s, self.clear_radius_m)
        emit(Event(t, self.robot_id, "landing_moved", {"from": [float(x) for x in old], "to": [float(x) for x in spot],
                                                       "why": f"{', '.join(below)} below for {LAND_WAIT_S:g} s"}))


class ReturnToLaunchTask(FlightTask):
    """PX4's return: climb vertically to ``altitude_m`` above the ground if lower, fly at that height (or the
    current one, if higher) to above ``launch_position`` at ``speed``, then land there (``LandTask``); done when
    landed. From the ground elsewhere it takes off first (it wants the motors armed). The return leg ends within
    ``accept_m`` of home horizontally (the descent's carrot is over home, so the drone closes the rest on the way
    down): a drone holding a steady offset in wind never comes within a tight tolerance and would hover for ever."""

    kind = "return_to_launch"

    def __init__(self, robot_id, launch_position, altitude_m: float = 30.0, speed: float = 5.0,
                 climb_speed: float = TAKEOFF_SPEED, descent_speed: float = DESCENT_SPEED, ground_z: float = 0.0,
                 tolerance_m: float = 0.5, clear_radius_m: float = 1.0, accept_m: float = RTL_ACCEPT_M, **kw):
        super().__init__(robot_id, ground_z=ground_z, **kw)
        self.launch_position = _vec(launch_position).copy()
        self.accept_m = max(float(accept_m), float(tolerance_m))
        self.altitude_m = float(altitude_m)
        self.speed = float(speed)  # horizontal: the engine's speed limits may count it
        self.climb_speed = float(climb_speed)
        self.descent_speed = float(descent_speed)
        self.tolerance_m = float(tolerance_m)
        self.clear_radius_m = float(clear_radius_m)
        self.climb = self.leg = self.land = None

    def start(self, t, me):
        super().start(t, me)
        p = _vec(me.position)
        self.wants_armed = bool(me.armed)
        home = self.launch_position[:2]
        if me.landed and math.hypot(*(p[:2] - home)) <= self.accept_m:
            self._land(t, me)  # already home: it only has to stay landed
            return
        z_ret = min(self.ground_z - self.altitude_m, float(p[2]))
        self.climb = _Climb(z_ret, self.climb_speed, 0.0 if not me.landed else TAKEOFF_RAMP_S, self.tolerance_m,
                            self.ground_z, self.clear_radius_m)
        self.climb.airborne = not me.landed and self.ground_z - p[2] > FLIGHT_ABOVE_M

    def _land(self, t, me):
        self.land = LandTask(self.robot_id, position=self.launch_position, speed=self.speed,
                             descent_speed=self.descent_speed, ground_z=self.ground_z, tolerance_m=self.accept_m,
                             clear_radius_m=self.clear_radius_m)
        self.land.start(t, me)

    def target(self, t, dt, me, states, emit):
        if self.land is None and self.leg is None:
            if not self.climb.done:
                self.wants_armed = bool(me.nav_ready and not me.crashed) or self.wants_armed
                self._phase(t, emit, "climb")
                p_tar, v_tar, self.ground_mode = self.climb.step(dt, me, states)
                if not self.climb.done:
                    return p_tar, v_tar
            z = min(self.climb.z_goal, float(me.position[2]))
            self.leg = T.GotoTask(self.robot_id, [self.launch_position[0], self.launch_position[1], z], self.speed,
                                  tolerance=self.accept_m)
            self.leg.start(t, me)
        if self.land is None:
            self._phase(t, emit, "return")
            self.ground_mode = GROUND_FLIGHT
            p_tar, v_tar = self.leg.target(t, dt, me, states, _Quiet(emit))
            if not self.leg.done:
                return p_tar, v_tar
            self._land(t, me)
        p_tar, v_tar = self.land.target(t, dt, me, states, _Quiet(emit))
        self._phase(t, emit, self.land.phase)  # descend, landed
        self.ground_mode = self.land.ground_mode
        self.wants_armed = self.land.wants_armed
        if self.land.done:
            self.finish(t, emit)
        return p_tar, v_tar

    def route_points(self):
        return self.leg.route_points() if self.leg is not None else None


# ------------------------------------------------------------------------------------------ for the engine


def ground_mode_of(task, me: StateEstimate) -> int:
    """The safety layer's ground mode for a robot whose current task is ``task`` (None: no task): a flight
    task's own; otherwise on the ground (landed or disarmed) ``GROUND_NONE``, else ``GROUND_FLIGHT``."""
    mode = getattr(task, "ground_mode", None)
    if mode is not None:
        return int(mode)
    return GROUND_NONE if (me.landed or not me.armed) else GROUND_FLIGHT


def wants_armed_of(task, me: StateEstimate) -> bool:
    """Whether a drone's motors should be armed: a flight task decides; with any other task (or none) a drone in
    the air stays armed and one on the ground disarms (PX4's COM_DISARM_LAND), so it stays on the ground."""
    wanted = getattr(task, "wants_armed", None)
    if wanted is not None:
        return bool(wanted)
    return bool(me.armed and not me.landed)


def armed_wanted(tasks, armed, landed, rows=None) -> np.ndarray:
    """``wants_armed_of`` for a team at once: ``tasks`` each robot's current task (or None), ``armed`` and
    ``landed`` (N,) bool (a batch estimate's flags); (N,) bool. ``rows``: the only robots whose task may
    decide (the others' tasks have no ``wants_armed``); default all."""
    out = np.asarray(armed, dtype=bool) & ~np.asarray(landed, dtype=bool)
    for i in range(len(tasks)) if rows is None else rows:
        wanted = getattr(tasks[i], "wants_armed", None)
        if wanted is not None:
            out[i] = bool(wanted)
    return out


def ground_modes(tasks, armed, landed, planar, rows=None) -> np.ndarray:
    """``ground_mode_of`` for a team at once ((N,) int8); ``planar`` (N,) marks ground robots (no ground row:
    they drive on it). A landed drone has none whatever its task says. ``rows``: as in ``armed_wanted``."""
    armed, landed, planar = (np.asarray(x, dtype=bool) for x in (armed, landed, planar))
    out = np.where(landed | ~armed | planar, GROUND_NONE, GROUND_FLIGHT).astype(np.int8)
    for i in range(len(tasks)) if rows is None else rows:
        mode = getattr(tasks[i], "ground_mode", None)
        if mode is not None and not planar[i]:
            out[i] = mode
    out[landed & ~planar] = GROUND_NONE
    return out


def stays_on_ground(task, me: StateEstimate) -> bool:
    """True for a drone that should not be given a flying target: on the ground or disarmed, and its task (if
    any) is not a flight task that wants it armed (the engine holds it where it is, motors off)."""
    return (me.landed or not me.armed) and not wants_armed_of(task, me)


def mission_window(tasks) -> tuple[float | None, float | None]:
    """(start, end) times of a robot's mission proper: from the first start to the last finish of its tasks
    that are not takeoff, land or return_to_launch (None where none started / not all of them finished)."""
    core = [tk for tk in tasks if tk.kind not in FLIGHT_PHASE_KINDS]
    starts = [tk.started_t for tk in core if tk.started_t is not None]
    finite = [tk for tk in core if tk.finite]
    start = min(starts) if starts else None
    end = max(tk.done_t for tk in finite) if finite and all(tk.done for tk in finite) else None
    return start, end


def mission_span(task_lists) -> tuple[float | None, float | None]:
    """(start, end) of a team's mission proper over its robots' task lists (``mission_window`` of each): the
    earliest start, and the last end of the robots whose mission proper can finish (None if one has not)."""
    starts, ends, open_ = [], [], False
    for tasks in task_lists:
        tasks = list(tasks)
        start, end = mission_window(tasks)
        if start is not None:
            starts.append(start)
        if any(tk.finite for tk in tasks if tk.kind not in FLIGHT_PHASE_KINDS):
            if end is None:
                open_ = True
            else:
                ends.append(end)
    return (min(starts) if starts else None), (None if open_ or not ends else max(ends))
