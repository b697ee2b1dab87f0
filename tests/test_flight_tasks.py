"""Takeoff, land and return-to-launch tasks on synthetic state estimates (no simulator), and their schema."""

import math

import numpy as np
import pytest

from swarmgnc.comms.messages import StateEstimate
from swarmgnc.core.errors import UserError
from swarmgnc.mission import flight_tasks as F
from swarmgnc.mission import tasks as T
from swarmgnc.mission.schema import parse_scenario

DT = 0.05


def _me(p, v=(0.0, 0.0, 0.0), t=0.0, rid="d1", **flags):
    return StateEstimate(rid, t, tuple(float(x) for x in p), tuple(float(x) for x in v), (1.0, 0.0, 0.0, 0.0),
                         **flags)


class _Events(list):
    def __call__(self, e):
        self.append(e)


class _Robot:
    """A point robot that follows its target (velocity feed-forward plus a position gain, speed-limited) and
    rests on a flat ground at z = 0 (landed while resting there, armed or not as the engine would set it)."""

    def __init__(self, p, armed=False, landed=True, nav_ready=True, v_max_z=1.0, v_max_xy=8.0):
        self.p = np.array(p, dtype=float)
        self.v = np.zeros(3)
        self.armed, self.landed, self.nav_ready = armed, landed, nav_ready
        self.v_max_z, self.v_max_xy = v_max_z, v_max_xy

    def me(self, t):
        return _me(self.p, self.v, t, armed=self.armed, landed=self.landed, nav_ready=self.nav_ready)

    def follow(self, p_tar, v_tar, dt=DT):
        if not self.armed:
            self.v[:] = 0.0
            return
        v = np.asarray(v_tar) + 1.0 * (np.asarray(p_tar) - self.p)
        s = math.hypot(v[0], v[1])
        if s > self.v_max_xy:
            v[:2] *= self.v_max_xy / s
        v[2] = min(max(v[2], -self.v_max_z), self.v_max_z)
        self.p = self.p + v * dt
        if self.p[2] >= 0.0:
            self.p[2] = 0.0
            v[2] = 0.0
            self.landed = True
        else:
            self.landed = False
        self.v = v


def _run(task, robot, t_end, emit=None, states=None, t0=0.0):
    """Run ``task`` on ``robot`` the way the engine would (arming as the task wants); per-tick log."""
    emit = emit if emit is not None else _Events()
    task.start(t0, robot.me(t0))
    log = []
    t = t0
    while t < t_end and not task.done:
        me = robot.me(t)
        p_tar, v_tar = task.target(t, DT, me, states or {}, emit)
        log.append((t, robot.p.copy(), np.array(p_tar, dtype=float), np.array(v_tar, dtype=float),
                    task.ground_mode, task.wants_armed, getattr(task, "phase", None)))
        robot.armed = F.wants_armed_of(task, me)
        robot.follow(p_tar, v_tar)
        t = round(t + DT, 10)
    return log


# ------------------------------------------------------------------------------------------ takeoff


def test_takeoff_waits_on_the_ground_until_navigation_is_ready():
    task = F.TakeoffTask("d1", altitude_m=2.5)
    start = (3.0, -4.0, 0.0)
    task.start(0.0, _me(start, armed=False, landed=True, nav_ready=False))
    ev = _Events()
    for k in range(100):
        p_tar, v_tar = task.target(k * DT, DT, _me(start, armed=False, landed=True, nav_ready=False), {}, ev)
        assert np.allclose(p_tar, start) and np.allclose(v_tar, 0.0)
        assert task.ground_mode == F.GROUND_NONE and not task.wants_armed and not task.done
    # ready: it wants the motors armed, but climbs only once they are
    task.target(5.0, DT, _me(start, armed=False, landed=True, nav_ready=True), {}, ev)
    assert task.wants_armed and task.climb.anchor is None
    p_tar, v_tar = task.target(5.05, DT, _me(start, armed=True, landed=True, nav_ready=True), {}, ev)
    assert p_tar[2] < 0.0 and v_tar[2] < 0.0
    assert [e.data["phase"] for e in ev if e.kind == "flight_phase"] == ["climb"]


def test_takeoff_climbs_vertically_at_the_ramped_speed():
    task = F.TakeoffTask("d1", altitude_m=2.5, speed=1.5, ramp_s=3.0)
    robot = _Robot((3.0, -4.0, 0.0), v_max_z=2.0)
    log = _run(task, robot, 20.0)
    assert task.done
    t = np.array([r[0] for r in log])
    p_tar = np.array([r[2] for r in log])
    v_tar = np.array([r[3] for r in log])
    # xy held where it began; the target never goes past the altitude
    assert np.allclose(p_tar[:, :2], [3.0, -4.0]) and p_tar[:, 2].min() >= -2.5 - 1e-9
    # the climb speed ramps in linearly over 3 s, then 1.5 m/s (the first tick arms the motors)
    t_climb = t[np.flatnonzero(v_tar[:, 2] < 0)[0]]
    for dt_after, speed in ((0.75, 0.375), (1.5, 0.75), (2.25, 1.125)):
        k = int(np.argmin(abs(t - (t_climb + dt_after))))
        assert -v_tar[k, 2] == pytest.approx(speed, abs=0.06)
    assert -v_tar[:, 2].min() == pytest.approx(1.5, abs=1e-9)
    assert robot.p[2] == pytest.approx(-2.5, abs=0.3)
    # 2.5 m: 3 s of ramp (2.25 m) then 0.25 m at 1.5 m/s, plus the follower's settling
    assert 3.0 < task.done_t < 5.5
    # no ground row on the ground and in the first half metre; the flight row above it
    modes = np.array([r[4] for r in log])
    heights = -np.array([r[1][2] for r in log])
    assert np.all(modes[heights < 0.45] == F.GROUND_NONE) and np.all(modes[heights > 0.55] == F.GROUND_FLIGHT)


def test_takeoff_carrot_waits_for_a_robot_slower_than_the_profile():
    # the field limits vertical speed (v_lim_z, 1 m/s by default): the target never runs away from the robot
    task = F.TakeoffTask("d1", altitude_m=10.0, speed=1.5, ramp_s=0.0)
    robot = _Robot((0.0, 0.0, 0.0), v_max_z=0.5)
    log = _run(task, robot, 60.0)
    lag = np.array([abs(r[2][2] - r[1][2]) for r in log])
    assert lag.max() < 1.6 and task.done


def test_vertical_carrots_never_pull_a_robot_that_is_ahead_back():
    ev = _Events()
    task = F.TakeoffTask("d1", altitude_m=10.0, ramp_s=0.0)
    task.start(0.0, _me((0, 0, 0), armed=True, landed=True))
    task.target(0.0, DT, _me((0, 0, 0), armed=True, landed=True), {}, ev)
    p_tar, v_tar = task.target(DT, DT, _me((0, 0, -3.0), armed=True), {}, ev)  # a gust took it 3 m up
    assert -3.0 - 1e-9 <= p_tar[2] <= -3.0 + F.AHEAD_M + 1e-9 and v_tar[2] < 0
    task = F.LandTask("d1")
    task.start(0.0, _me((0, 0, -8.0), armed=True))
    task.target(0.0, DT, _me((0, 0, -8.0), armed=True), {}, ev)
    p_tar, v_tar = task.target(DT, DT, _me((0, 0, -5.0), armed=True), {}, ev)  # dropped 3 m
    assert -5.0 - F.AHEAD_M - 1e-9 <= p_tar[2] <= -5.0 + 1e-9 and v_tar[2] >= 0


def test_takeoff_already_high_enough_is_done_at_once_and_waits_for_a_clear_column():
    task = F.TakeoffTask("d1", altitude_m=2.5)
    task.start(0.0, _me((0, 0, -5.0)))
    ev = _Events()
    task.target(0.0, DT, _me((0, 0, -5.0), nav_ready=False), {}, ev)  # an estimate not ready is not believed
    assert not task.done
    task.target(0.0, DT, _me((0, 0, -5.0)), {}, ev)
    assert task.done and [e.kind for e in ev] == ["task_done"]
    # someone in the air within clear_radius_m horizontally, above it: stay on the ground
    task = F.TakeoffTask("d1", clear_radius_m=1.0)
    me = _me((0, 0, 0), armed=True, landed=True)
    task.start(0.0, me)
    states = {"d1": me, "d2": _me((0.6, 0.0, -2.0), rid="d2")}
    p_tar, _ = task.target(0.0, DT, me, states, ev)
    assert p_tar[2] == 0.0 and task.climb.anchor is None
    states["d2"] = _me((1.6, 0.0, -2.0), rid="d2")
    p_tar, _ = task.target(0.05, DT, me, states, ev)
    assert task.climb.anchor is not None
    # a drone parked beside it on the ground (or seen at the same estimated point) does not hold it
    task = F.TakeoffTask("d1", clear_radius_m=1.0)
    task.start(0.0, me)
    task.target(0.0, DT, me, {"d1": me, "d2": _me((0.0, 0.0, 0.0), rid="d2", landed=True)}, ev)
    assert task.climb.anchor is not None


# ------------------------------------------------------------------------------------------ landing


def test_descent_speed_profile_by_height():
    assert F.descent_speed_at(40.0) == 1.5 and F.descent_speed_at(10.0) == 1.5
    assert F.descent_speed_at(7.5) == pytest.approx(0.5 * (1.5 + 0.7))
    assert F.descent_speed_at(5.0) == pytest.approx(0.7) and F.descent_speed_at(2.0) == pytest.approx(0.7)
    assert F.descent_speed_at(0.9) == pytest.approx(0.3) and F.descent_speed_at(0.0) == pytest.approx(0.3)
    assert F.descent_speed_at(20.0, fast=3.0) == 3.0


def test_land_descends_with_the_profile_and_completes_after_landed_held_1_s():
    task = F.LandTask("d1")
    robot = _Robot((2.0, 1.0, -15.0), armed=True, landed=False, v_max_z=4.0)
    log = _run(task, robot, 120.0)
    assert task.done and not task.wants_armed
    t = np.array([r[0] for r in log])
    z_tar = np.array([r[2][2] for r in log])
    vz = np.array([r[3][2] for r in log])
    # the target's speed ramps in from the hover over 2 s, then is the profile's at the target's height
    assert vz[int(round(1.0 / DT))] == pytest.approx(0.5 * 1.5, abs=0.1)
    checked = 0
    for k in range(int(round(F.DESCENT_RAMP_S / DT)) + 1, len(log), 7):
        h = -z_tar[k] + vz[k] * DT  # the carrot's height before this tick's step
        if h > 0.05:
            assert vz[k] == pytest.approx(F.descent_speed_at(h), abs=0.02)
            checked += 1
    assert checked > 20
    assert np.allclose([r[2][:2] for r in log], [2.0, 1.0])  # straight down where it was
    # touchdown, then 1 s landed before done (and disarmed)
    t_touch = t[np.flatnonzero(np.array([r[1][2] for r in log]) >= 0.0)[0]]
    assert task.done_t - t_touch == pytest.approx(1.0, abs=2 * DT)
    modes = [r[4] for r in log]
    assert modes[0] == F.GROUND_LANDING and modes[-1] == F.GROUND_NONE
    assert robot.p[2] == 0.0 and not robot.armed
    # 15 m: 5 m at 1.5 m/s, a blend over 5 m, 4 m at 0.7 m/s, 1 m at 0.3 m/s: ~ 3.3 + 4.5 + 5.7 + 3.3 s
    assert 15.0 < t_touch < 20.0


def test_land_is_done_only_after_landed_has_held_for_1_s():
    task = F.LandTask("d1")
    ev = _Events()
    task.start(0.0, _me((0, 0, -0.1), armed=True))
    t = 0.0
    # landed 0.9 s, a bounce, landed again: done 1 s after the second touchdown, not before
    for landed, n in ((True, 18), (False, 2), (True, 19)):
        for _ in range(n):
            task.target(t, DT, _me((0, 0, 0.0), armed=True, landed=landed), {}, ev)
            assert not task.done and task.wants_armed
            t += DT
    task.target(t, DT, _me((0, 0, 0.0), armed=True, landed=True), {}, ev)
    assert task.done and not task.wants_armed and task.done_t == pytest.approx(t)
    assert [e.kind for e in ev if e.kind == "task_done"] == ["task_done"]


def test_land_elsewhere_flies_there_first_then_waits_for_a_clear_pad():
    task = F.LandTask("d1", position=(10.0, 0.0, -3.0), speed=2.0)
    robot = _Robot((0.0, 0.0, -5.0), armed=True, landed=False, v_max_z=2.0)
    ev = _Events()
    log = _run(task, robot, 120.0, emit=ev)
    assert task.done and robot.p[:2] == pytest.approx([10.0, 0.0], abs=0.5)
    phases = [e.data["phase"] for e in ev if e.kind == "flight_phase"]
    assert phases[:2] == ["approach", "descend"] and phases[-1] == "landed"
    # the approach keeps the height, and its own task_done is not the landing's
    approach = [r for r in log if r[6] == "approach"]
    assert approach and all(abs(r[2][2] + 5.0) < 1e-9 for r in approach)
    assert [e.kind for e in ev].count("task_done") == 1
    # a robot under the landing column: the descent waits
    task = F.LandTask("d1")
    me = _me((0, 0, -3.0), armed=True)
    task.start(0.0, me)
    other = _me((0.4, 0.0, 0.0), rid="d2", landed=True)
    for k in range(40):
        p_tar, v_tar = task.target(k * DT, DT, me, {"d1": me, "d2": other}, ev)
        assert v_tar[2] == 0.0 and p_tar[2] == pytest.approx(-3.0)


def test_land_on_a_spot_a_robot_stands_on_moves_aside_after_waiting_or_says_blocked():
    """A landing whose column stays busy (a robot landed on the spot: it will not move) waits LAND_WAIT_S, then
    lands at the nearest free spot, away from the occupant (``landing_moved``); with every spot around taken
    it says ``blocked`` once and goes on waiting."""
    task = F.LandTask("d1")
    robot = _Robot((0.0, 0.0, -4.0), armed=True, landed=False, v_max_z=2.0)
    parked = _me((-0.3, 0.0, 0.0), rid="d2", landed=True)

    class Team(dict):  # the states as the engine gives them: the robot's own, fresh each tick
        def items(self):
            return [("d1", robot.me(0.0)), ("d2", parked)]

    ev = _Events()
    log = _run(task, robot, 60.0, emit=ev, states=Team(d2=parked))
    moved = [e for e in ev if e.kind == "landing_moved"]
    assert task.done and len(moved) == 1 and "d2 below" in moved[0].data["why"]
    assert moved[0].t == pytest.approx(F.LAND_WAIT_S, abs=2 * DT)
    # it held its height while it waited, then came down 3 clear radii from where it was, away from d2
    assert all(abs(r[1][2] + 4.0) < 0.05 for r in log if r[0] < moved[0].t)
    assert robot.p[:2] == pytest.approx([3.0, 0.0], abs=0.3) and robot.landed
    # a spot ringed by parked robots: no free spot at 3 or 6 radii, so blocked, said once
    ring = {f"p{r:g}-{k}": _me((r * math.cos(k * math.pi / 4), r * math.sin(k * math.pi / 4), 0.0),
                               rid=f"p{r:g}-{k}", landed=True) for r in (0.0, 3.0, 6.0) for k in range(8)}
    task = F.LandTask("d1")
    me = _me((0.0, 0.0, -4.0), armed=True)
    task.start(0.0, me)
    ev = _Events()
    for k in range(int(3 * F.LAND_WAIT_S / DT)):
        p_tar, v_tar = task.target(k * DT, DT, me, {"d1": me, **ring}, ev)
        assert v_tar[2] == 0.0
    assert [e.kind for e in ev].count("blocked") == 1 and not any(e.kind == "landing_moved" for e in ev)


def test_land_on_estimates_that_put_it_underground_still_descends_until_landed():
    # the estimate says 0.3 m below the ground while the robot is still in the air: keep going down
    task = F.LandTask("d1")
    task.start(0.0, _me((0, 0, -2.0), armed=True))
    ev = _Events()
    for k in range(120):
        z = min(0.3, -2.0 + 0.5 * k * DT * 10)  # the estimate sinks to 0.3 m below the ground and stays there
        p_tar, v_tar = task.target(k * DT, DT, _me((0, 0, z), armed=True, landed=False), {}, ev)
    # the target stays below the robot (it is asked down), not at the ground it seems to be under
    assert p_tar[2] > 0.3 + 0.4 and v_tar[2] >= 0.0 and not task.done
    assert task.ground_mode == F.GROUND_LANDING


# ------------------------------------------------------------------------------------------ return to launch


def test_return_to_launch_climbs_returns_and_lands_at_launch():
    task = F.ReturnToLaunchTask("d1", launch_position=(0.0, 0.0, 0.0), altitude_m=10.0, speed=4.0)
    robot = _Robot((30.0, 40.0, -4.0), armed=True, landed=False, v_max_z=2.0, v_max_xy=5.0)
    ev = _Events()
    log = _run(task, robot, 300.0, emit=ev)
    assert task.done and not task.wants_armed
    assert robot.p == pytest.approx([0.0, 0.0, 0.0], abs=0.3)
    phases = [e.data["phase"] for e in ev if e.kind == "flight_phase"]
    assert phases == ["climb", "return", "descend", "landed"]
    by_phase = {ph: np.array([r[1] for r in log if r[6] == ph]) for ph in phases[:-1]}
    # the climb is vertical, the return at the return altitude, the landing at launch
    assert np.ptp(by_phase["climb"][:, :2], axis=0).max() < 0.05
    ret = by_phase["return"]
    assert np.all(ret[len(ret) // 4:, 2] == pytest.approx(-10.0, abs=0.3))
    assert np.all(np.hypot(*by_phase["descend"][:, :2].T) < 0.6)
    assert [e.kind for e in ev].count("task_done") == 1 and ev[-1].kind == "task_done"
    modes = [r[4] for r in log]
    assert F.GROUND_FLIGHT in modes and modes[-1] == F.GROUND_NONE and F.GROUND_LANDING in modes


def test_return_to_launch_above_the_return_altitude_keeps_its_height():
    task = F.ReturnToLaunchTask("d1", launch_position=(0.0, 0.0, 0.0), altitude_m=10.0, speed=4.0)
    robot = _Robot((20.0, 0.0, -25.0), armed=True, landed=False, v_max_z=3.0, v_max_xy=5.0)
    log = _run(task, robot, 300.0)
    assert task.done
    ret = np.array([r[1] for r in log if r[6] == "return"])
    assert ret[:, 2].max() < -24.5  # never came down before it was home


class _WindBlown(_Robot):
    """A robot that holds a steady 1 m offset east of its target (a position loop without enough integral
    action in a steady wind)."""

    def follow(self, p_tar, v_tar, dt=DT):
        super().follow(np.asarray(p_tar, dtype=float) + [0.0, 1.0, 0.0], v_tar, dt)


def test_return_to_launch_with_a_steady_offset_still_comes_home_and_lands():
    # within 0.5 m of home it never comes; 2 m horizontally is home enough, the descent closes the rest
    task = F.ReturnToLaunchTask("d1", launch_position=(0.0, 0.0, 0.0), altitude_m=10.0, speed=4.0)
    robot = _WindBlown((30.0, 40.0, -10.0), armed=True, landed=False, v_max_z=2.0, v_max_xy=5.0)
    ev = _Events()
    _run(task, robot, 200.0, emit=ev)
    assert task.done and not task.wants_armed
    assert [e.data["phase"] for e in ev if e.kind == "flight_phase"] == ["climb", "return", "descend", "landed"]
    assert robot.p[2] == 0.0 and math.hypot(robot.p[0], robot.p[1]) == pytest.approx(1.0, abs=0.05)
    # a tighter acceptance than the robot's offset would leave it hovering over home
    stuck = F.ReturnToLaunchTask("d1", launch_position=(0.0, 0.0, 0.0), altitude_m=10.0, speed=4.0, accept_m=0.5)
    robot = _WindBlown((30.0, 40.0, -10.0), armed=True, landed=False, v_max_z=2.0, v_max_xy=5.0)
    _run(stuck, robot, 200.0)
    assert not stuck.done and robot.p[2] < -9.0


def test_engine_helpers_for_robots_without_a_flight_task():
    grounded = _me((0, 0, 0), armed=False, landed=True)
    flying = _me((0, 0, -5), armed=True, landed=False)
    hover = T.HoverTask("d1")
    assert F.ground_mode_of(None, grounded) == F.GROUND_NONE and F.ground_mode_of(hover, flying) == F.GROUND_FLIGHT
    # a drone on the ground without a flight task stays there, disarmed
    assert not F.wants_armed_of(hover, grounded) and F.stays_on_ground(hover, grounded)
    assert F.wants_armed_of(None, flying) and not F.stays_on_ground(None, flying)
    # landed with its motors on after a flight task: it disarms (PX4's COM_DISARM_LAND)
    assert not F.wants_armed_of(hover, _me((0, 0, 0), armed=True, landed=True))
    tk = F.TakeoffTask("d1")
    tk.start(0.0, grounded)
    tk.target(0.0, DT, _me((0, 0, 0), armed=False, landed=True, nav_ready=True), {}, _Events())
    assert F.wants_armed_of(tk, grounded) and not F.stays_on_ground(tk, grounded)


def test_mission_window_leaves_out_takeoff_and_landing():
    ev = _Events()
    takeoff, survey, land = F.TakeoffTask("d1"), T.GotoTask("d1", (5, 0, -3), 1.0), F.LandTask("d1")
    for tk, (t0, t1) in zip((takeoff, survey, land), ((0.0, 12.0), (12.0, 40.0), (40.0, 55.0))):
        tk.start(t0, _me((0, 0, -3)))
        tk.finish(t1, ev)
    assert F.mission_window([takeoff, survey, land]) == (12.0, 40.0)
    follower = [F.TakeoffTask("d2"), T.FollowLeaderTask("d2", "d1", (0, 0, 0))]
    follower[0].start(0.0, _me((0, 0, 0)))
    follower[0].finish(4.0, ev)
    follower[1].start(4.0, _me((0, 0, -3)))
    assert F.mission_window(follower) == (4.0, None)
    assert F.mission_span([[takeoff, survey, land], follower]) == (4.0, 40.0)


# ------------------------------------------------------------------------------------------ schema


def _doc(tasks, z=0.0, kind="quadrotor", preset="aero", **world):
    return {"name": "t", "world": world,
            "robots": [{"id": "d1", "kind": kind, "preset": preset, "initial": {"position": [0.0, 0.0, z]}}],
            "tasks": tasks, "run": {"duration_s": 10}}


def test_schema_accepts_the_flight_tasks():
    sc = parse_scenario(_doc([{"type": "takeoff", "robot": "d1", "altitude_m": 5, "speed": 1.0},
                              {"type": "goto", "robot": "d1", "position": [4, 0, -5]},
                              {"type": "land", "robot": "d1", "position": [3, 4, 0]},
                              {"type": "takeoff", "robot": "d1"},
                              {"type": "return_to_launch", "robot": "d1", "altitude_m": 20, "speed": 3}]))
    assert [t.type for t in sc.tasks] == ["takeoff", "goto", "land", "takeoff", "return_to_launch"]
    assert sc.tasks[0].altitude_m == 5 and sc.tasks[1 + 1].position == (3, 4, 0) and sc.tasks[4].speed == 3
    assert sc.starts_on_ground(sc.robots[0])
    # in the air: any first task; the ground may be lower than the origin
    sc = parse_scenario(_doc([{"type": "goto", "robot": "d1", "position": [4, 0, -5]}], z=-2.0))
    assert not sc.starts_on_ground(sc.robots[0])
    sc = parse_scenario(_doc([{"type": "takeoff", "robot": "d1"}], z=3.0, ground_z_m=3.0))
    assert sc.starts_on_ground(sc.robots[0])


@pytest.mark.parametrize("doc, message", [
    (_doc([{"type": "takeoff", "robot": "d1", "altitude_m": -1}]), "tasks.0.altitude_m: Input should be greater than 0"),
    (_doc([{"type": "takeoff", "robot": "d1", "speed": 0}]), "tasks.0.speed: Input should be greater than 0"),
    (_doc([{"type": "return_to_launch", "robot": "d1", "altitude_m": 0}]), "tasks.0.altitude_m"),
    (_doc([{"type": "land", "robot": "d1", "descent_speed": -0.5}]), "tasks.0.descent_speed"),
    (_doc([{"type": "land", "robot": "d1", "position": [1, 1, 0], "position_ll": [1, 1]}]), "at most one of position"),
    (_doc([{"type": "takeoff", "robot": "d1"}], kind="ground", preset="outdoor_car"),
     "tasks[0].robots: takeoff is for quadrotors; 'd1' is a ground robot"),
    (_doc([{"type": "land", "robot": "d1"}], kind="ground", preset="outdoor_car"), "tasks[0].robots: land is for"),
    (_doc([{"type": "goto", "robot": "d1", "position": [1, 1, -2]}]), "tasks[0]: robot 'd1' starts on the ground"),
    (_doc([{"type": "takeoff", "robot": "d1"}], z=1.0), "robots.d1.initial.position: down = 1 m is below the ground"),
])
def test_schema_refuses_bad_flight_tasks_in_one_line_naming_the_field(doc, message):
    with pytest.raises(UserError) as err:
        parse_scenario(doc)
    text = str(err.value)
    assert message in text and "\n" not in text


def test_team_helpers_match_the_per_robot_ones():
    flags = [(False, True), (True, True), (True, False), (True, False), (False, False)]
    tk = F.TakeoffTask("d1")
    tk.start(0.0, _me((0, 0, 0), armed=False, landed=True))
    tk.target(0.0, DT, _me((0, 0, 0), armed=False, landed=True, nav_ready=True), {}, _Events())
    land = F.LandTask("d1")
    land.start(0.0, _me((0, 0, -4), armed=True))
    land.target(0.0, DT, _me((0, 0, -4), armed=True), {}, _Events())
    tasks = [tk, None, land, T.HoverTask("d1"), None]
    armed, landed = np.array([a for a, _ in flags]), np.array([b for _, b in flags])
    want = F.armed_wanted(tasks, armed, landed)
    modes = F.ground_modes(tasks, armed, landed, np.zeros(5, dtype=bool))
    for i, task in enumerate(tasks):
        me = _me((0, 0, 0), armed=bool(armed[i]), landed=bool(landed[i]))
        assert want[i] == F.wants_armed_of(task, me)
    assert want.tolist() == [True, False, True, True, False]
    assert modes.tolist() == [F.GROUND_NONE, F.GROUND_NONE, F.GROUND_LANDING, F.GROUND_FLIGHT, F.GROUND_NONE]
    # a ground robot has no ground row whatever it runs
    assert F.ground_modes([None], [True], [False], [True]).tolist() == [F.GROUND_NONE]
