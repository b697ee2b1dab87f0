"""Route tasks with a planner: detours at start from where the robot is, the progress watchdog, replans and
the ``blocked`` outcome."""

import numpy as np
import shapely

from swarmgnc.comms.messages import StateEstimate
from swarmgnc.guidance.route_planner import RoutePlanner
from swarmgnc.mission import tasks as T


def box(cx, cy, lx, ly, h=3.0, name="b"):
    return {"id": name, "shape": "box", "height": h, "size": {"half_extents": (lx / 2, ly / 2), "yaw_deg": 0.0},
            "centre": np.array([cx, cy, 0.0])}


def me(p, rid="r0"):
    return StateEstimate(robot_id=rid, t=0.0, position=tuple(float(x) for x in p), velocity=(0.0, 0.0, 0.0),
                         attitude=(1.0, 0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0))


WALL = [box(10, -10.5, 0.4, 18, name="w1"), box(10, 10.5, 0.4, 18, name="w2")]  # 3 m gap at east = 0
WALL_SHAPE = shapely.unary_union([shapely.box(9.8, -19.5, 10.2, -1.5), shapely.box(9.8, 1.5, 10.2, 19.5)])


def with_planner(task, planner, radius=0.3, clearance=0.2, planar=True):
    task.planner, task.radius, task.clearance, task.planar = planner, radius, clearance, planar
    return task


def test_goto_with_planner_starts_where_the_robot_is_and_avoids_the_wall():
    planner = RoutePlanner(WALL)
    here = np.array([2.0, 6.0, 0.0])  # not the scenario's origin
    task = with_planner(T.GotoTask("r0", [20.0, 6.0, 0.0], speed=1.0), planner)
    task.start(0.0, me(here))
    pts = task.route_points()
    assert np.allclose(pts[0], here)
    assert np.allclose(pts[-1], [20, 6, 0])
    d = shapely.distance(WALL_SHAPE, shapely.points(pts[:, :2]))
    assert d.min() >= 0.5 - 0.01
    straight = np.linalg.norm([18.0, 0.0])
    assert task.route_length_m > straight + 1.0  # the detour through the gap, not the straight line
    assert abs(task.route_length_m - task.route.length) < 1e-9
    # the batched follower serves it as before: the carrot starts at the robot, on the route
    batch = T.RouteBatch()
    events = []
    p_tar, _ = batch.targets([task], 0.02, 0.02, here[None], events.append)
    assert np.linalg.norm(p_tar[0] - here) < 0.05


def test_without_planner_the_route_is_the_straight_line():
    task = T.GotoTask("r0", [20.0, 6.0, 0.0], speed=1.0)
    task.start(0.0, me([2.0, 6.0, 0.0]))
    assert abs(task.route.length - 18.0) < 1e-9


def test_waypoints_leg_by_leg_and_loops():
    planner = RoutePlanner(WALL)
    wps = [[20.0, 5.0, 0.0], [20.0, -5.0, 0.0]]
    task = with_planner(T.RouteTask("r0", wps, speed=1.0, closed=True, laps=2), planner)
    task.start(0.0, me([0.0, 0.0, 0.0]))
    pts = task.route.points
    assert shapely.distance(WALL_SHAPE, shapely.points(pts[:, :2])).min() >= 0.5 - 0.01
    # each waypoint keeps its place on the detoured loop, in order
    assert len(task._wp_s) == 2 and 0 < task._wp_s[0] < task._wp_s[1] < task.route.length


class Stalled:
    """Drive a task with a robot that never moves (pushed against a blocker the static planner cannot see)."""

    def __init__(self, task, p):
        self.task, self.p, self.events = task, np.asarray(p, float), []

    def run(self, t0, t1, dt=0.02, batch=None):
        t = t0
        while t < t1 + 1e-9:
            if batch is not None:
                batch.targets([self.task], t, dt, self.p[None], self.events.append)
            else:
                self.task.target(t, dt, me(self.p), {}, self.events.append)
            if self.task.needs_progress(t):
                self.task.note_progress(t, me(self.p), emit=self.events.append)
            t += dt
        return [e.kind for e in self.events]


def test_watchdog_deadlock_backoff_replan_then_blocked():
    planner = RoutePlanner(WALL)
    task = with_planner(T.GotoTask("r0", [20.0, 0.0, 0.0], speed=1.0), planner)
    p = np.array([0.0, 0.0, 0.0])
    task.start(0.0, me(p))
    robot = Stalled(task, p)
    kinds = robot.run(0.0, 3.9)
    assert "deadlock" not in kinds  # the carrot's ramp-up and the first STALL_S are grace
    kinds = robot.run(3.92, 5.0)
    assert kinds.count("deadlock") == 1
    assert task._phase == "backoff"
    dl = next(e for e in robot.events if e.kind == "deadlock")
    assert np.allclose(dl.data["where"], p) and dl.data["progress_mps"] < 0.05
    # backing off: the target goes back, not toward the goal, and the task does not finish
    p_tar, _ = task.target(5.5, 0.02, me(p), {}, robot.events.append)
    assert p_tar[0] <= p[0] + 1e-9 and not task.done
    kinds = robot.run(5.52, 60.0, batch=T.RouteBatch())
    assert kinds.count("replanned") == 3
    assert kinds.count("blocked") == 1 and kinds[-1] == "blocked"
    blocked = next(e for e in robot.events if e.kind == "blocked")
    assert np.allclose(blocked.data["where"], p) and "replans" in blocked.data["why"]
    assert task.finite and task.blocked and not task.done
    # holds where it is, for good
    p_tar, v_tar = task.target(61.0, 0.02, me(p), {}, robot.events.append)
    assert np.allclose(p_tar, p) and np.allclose(v_tar, 0) and not task.done
    assert "task_done" not in [e.kind for e in robot.events]


def test_watchdog_quiet_for_a_moving_robot_and_near_the_goal():
    planner = RoutePlanner(WALL)
    task = with_planner(T.GotoTask("r0", [5.0, 0.0, 0.0], speed=1.0), planner)
    task.start(0.0, me([0.0, 0.0, 0.0]))
    events = []
    t, dt = 0.0, 0.02
    p = np.zeros(3)
    while t < 30.0 and not task.done:
        p_tar, _ = task.target(t, dt, me(p), {}, events.append)
        p = p + np.clip(p_tar - p, -0.6 * dt, 0.6 * dt)  # a robot that follows at 0.6 m/s
        task.note_progress(t, me(p), emit=events.append)
        t += dt
    kinds = [e.kind for e in events]
    assert task.done and "deadlock" not in kinds
    # a robot that stops within reach of the goal is not deadlocked
    task = with_planner(T.GotoTask("r0", [5.0, 0.0, 0.0], speed=1.0), planner)
    task.start(0.0, me([0.0, 0.0, 0.0]))
    robot = Stalled(task, [4.5, 0.0, 0.0])
    assert "deadlock" not in robot.run(0.0, 10.0)


def test_unreachable_goal_is_blocked_at_start():
    walls = [box(0, 5.5, 12, 1, name="n"), box(0, -5.5, 12, 1, name="s"), box(5.5, 0, 1, 12, name="e"),
             box(-5.5, 0, 1, 12, name="w")]
    task = with_planner(T.GotoTask("r0", [0.0, 0.0, 0.0], speed=1.0), RoutePlanner(walls))
    start = np.array([20.0, 0.0, 0.0])
    task.start(0.0, me(start))
    events = task.note_progress(0.02, me(start))
    assert [e.kind for e in events] == ["blocked"]
    assert "enclosed" in events[0].data["why"] and np.allclose(events[0].data["where"], [0, 0, 0])
    p_tar, _ = task.target(0.04, 0.02, me(start), {}, events.append)
    assert np.allclose(p_tar, start) and not task.done


def test_survey_lanes_detour_and_photos_follow_the_route():
    planner = RoutePlanner([box(10, 0, 2, 2, h=40.0, name="tower")])
    wps = [[0.0, 0.0, -5.0], [20.0, 0.0, -5.0]]
    photos = [[5.0, 0.0, -5.0], [15.0, 0.0, -5.0]]
    task = with_planner(T.SurveyTask("d0", wps, photos, 2.0, (4.0, 3.0), 0.0), planner, planar=False)
    task.start(0.0, me([0.0, 0.0, -5.0]))
    pts = task.route.points
    tower = shapely.box(9, -1, 11, 1)
    assert shapely.distance(tower, shapely.points(pts[:, :2])).min() >= 0.5 - 0.01
    assert task._photo_k[0] < task._photo_k[1]
