"""Task runtimes: each turns a scenario task into a moving target (position, velocity) for one robot per
guidance step, decides when it is done, and reports events (waypoint reached, photo taken, task done).

A robot runs its tasks in the order the scenario lists them; a task starts no earlier than ``start_s``
and ends at ``until_s`` (if given) or when it is complete. Targets are NED (m, m/s). Potential-field
guidance then pulls the robot toward the target while keeping it clear of the others.
"""

from __future__ import annotations

import math

import numpy as np

from swarmgnc.comms.messages import Event, StateEstimate
from swarmgnc.mission.route import Carrot, Route, norm3, norm3_rows


def _vec(x):
    return np.asarray(x, dtype=float)


class TaskRuntime:
    kind = "task"
    finite = False  # True if the task can complete (it then counts toward mission completion)

    def __init__(self, robot_id: str, start_s: float = 0.0, until_s: float | None = None):
        self.robot_id = robot_id
        self.start_s = start_s
        self.until_s = until_s
        self.done = False
        self.done_t: float | None = None
        self.started = False
        self.started_t: float | None = None

    def start(self, t: float, me: StateEstimate) -> None:
        self.started = True
        self.started_t = t

    def target(self, t: float, dt: float, me: StateEstimate, states: dict, emit):
        """(p_tar, v_tar) for this guidance step; may call ``emit(Event)``."""
        raise NotImplementedError

    def finish(self, t: float, emit, reason: str = "complete") -> None:
        if not self.done:
            self.done = True
            self.done_t = t
            emit(Event(t, self.robot_id, "task_done", {"task": self.kind, "reason": reason}))

    def route_points(self) -> np.ndarray | None:
        """The planned route (K, 3) for figures and cross-track error, if the task has one."""
        return None


class HoverTask(TaskRuntime):
    kind = "hover"

    def __init__(self, robot_id, position=None, **kw):
        super().__init__(robot_id, **kw)
        self.position = None if position is None else _vec(position)

    def start(self, t, me):
        super().start(t, me)
        if self.position is None:
            self.position = _vec(me.position)

    def target(self, t, dt, me, states, emit):
        return self.position, np.zeros(3)


class RouteTask(TaskRuntime):
    """Follow a route with a carrot; report each waypoint as it is reached. Used by goto, waypoints,
    patrol and survey."""

    kind = "waypoints"
    finite = True

    def __init__(self, robot_id, waypoints, speed, closed=False, laps=1, tolerance=0.5, corner_radius=0.0,
                 from_start=True, **kw):
        super().__init__(robot_id, **kw)
        self.raw_waypoints = _vec(waypoints).reshape(-1, 3)
        self.speed = speed
        self.closed = closed
        self.laps = laps
        self.tolerance = tolerance
        self.corner_radius = corner_radius
        self.from_start = from_start
        self.route: Route | None = None
        self.carrot: Carrot | None = None
        self.next_wp = 0
        self.lap = 0

    def start(self, t, me):
        super().start(t, me)
        wps = self.raw_waypoints
        if self.from_start:
            # leave from where the robot is (the launch leg is part of the mission, as in the paper)
            wps = np.vstack([_vec(me.position)[None], wps])
        self.route = Route(wps, closed=self.closed, corner_radius=self.corner_radius)
        self.carrot = Carrot(self.route, self.speed, laps=self.laps)
        self._wp_s = self.route.waypoint_s[1:] if self.from_start else self.route.waypoint_s
        self.next_wp = 0

    def target(self, t, dt, me, states, emit):
        c = self.carrot
        c.advance(dt, me.position)
        p = _vec(me.position)
        if self.next_wp < len(self.raw_waypoints):
            wp = self.raw_waypoints[self.next_wp]
            s_here = c.s % self.route.length if self.closed and self.route.length > 0 else c.s
            if norm3(p - wp) <= self.tolerance and s_here >= self._wp_s[self.next_wp] - 2 * self.tolerance:
                self._waypoint_reached(t, emit)
        p_tar, v_tar = c.target()
        if c.done and norm3(p - p_tar) <= self.tolerance:
            self.finish(t, emit)
        return p_tar, v_tar

    def _waypoint_reached(self, t, emit):
        wp = self.raw_waypoints[self.next_wp]
        emit(Event(t, self.robot_id, "waypoint_reached", {"index": self.next_wp, "lap": self.lap,
                                                           "position": [float(x) for x in wp]}))
        self.next_wp += 1
        if self.next_wp == len(self.raw_waypoints) and self.closed and self.lap + 1 < self.laps:
            self.lap += 1
            self.next_wp = 0

    def route_points(self):
        return self.route.points if self.route is not None else self.raw_waypoints


class GotoTask(RouteTask):
    kind = "goto"

    def __init__(self, robot_id, position, speed, tolerance=0.3, **kw):
        super().__init__(robot_id, [position], speed, tolerance=tolerance, **kw)


def batchable(task) -> bool:
    """True for the tasks ``route_targets`` takes: RouteTask (waypoints, patrol) and GotoTask, not their
    subclasses (a SurveyTask keeps its own per-robot photo logic)."""
    return type(task) is RouteTask or type(task) is GotoTask


class RouteBatch:
    """``RouteTask.target`` for many tasks at once, vectorised with numpy over the tasks.

    ``targets(tasks, t, dt, positions, emit)`` takes M started, not-done tasks (``batchable``) and the robots'
    estimated positions (M, 3) and returns (p_tar, v_tar), both (M, 3), bit-identical to
    ``[task.target(t, dt, me_i, states, emit) for task in tasks]`` with ``me_i.position == positions[i]``. It
    reads each task's state (carrot s, elapsed; next_wp, lap) from the objects and writes it back, so a caller
    may mix this and the per-task path from one tick to the next. Events are emitted in the order the per-task
    calls would: task by task in list order, a task's waypoint_reached before its task_done.

    The M routes are packed once per list of tasks (their dense points concatenated, the key (task index,
    arc length) as one complex array so one searchsorted finds every carrot's segment); the pack is rebuilt
    when the list changes (compared by the tasks' identities). A task's route must not change once started.
    """

    def __init__(self):
        self._key = None
        self._tasks = ()

    def _pack(self, tasks):
        self._key = tuple(map(id, tasks))
        self._tasks = tuple(tasks)  # keeps the tasks alive, so their ids stay theirs while cached
        m = len(tasks)
        # a one-point route (length 0) is padded to two equal points so that segment k, k + 1 always exists
        points = [tk.route.points if len(tk.route.points) > 1 else np.repeat(tk.route.points, 2, axis=0)
                  for tk in tasks]
        arc = [tk.route.s if len(tk.route.s) > 1 else np.zeros(2) for tk in tasks]
        n = np.array([len(x) for x in points])
        self.off = np.cumsum(n) - n
        self.last_k = n - 2
        self.points = np.concatenate(points) if m else np.zeros((0, 3))
        self.arc = np.concatenate(arc) if m else np.zeros(0)
        # lexicographic (task index, s): complex numbers sort by real part, then imaginary part
        self.keys = np.empty(len(self.arc), dtype=complex)
        self.keys.real = np.repeat(np.arange(m), n)
        self.keys.imag = self.arc
        self.task_index = np.arange(m, dtype=float)
        self.query = np.empty(m, dtype=complex)
        self.query.real = self.task_index
        carrots = [tk.carrot for tk in tasks]
        self.length = np.array([tk.route.length for tk in tasks], dtype=float)
        self.zero_length = np.flatnonzero(self.length == 0.0)
        self.wrap = np.array([tk.route.closed for tk in tasks], dtype=bool) & (self.length > 0)
        self.wrap_length = np.where(self.wrap, self.length, 1.0)
        self.total = np.array([c.total for c in carrots], dtype=float)
        self.speed = np.array([c.speed for c in carrots], dtype=float)
        self.slow_m = np.array([c.slow_m for c in carrots], dtype=float)
        self.stop_m = np.array([c.stop_m for c in carrots], dtype=float)
        self.ramp_s = np.array([c.ramp_s for c in carrots], dtype=float)
        self.tolerance = np.array([tk.tolerance for tk in tasks], dtype=float)
        # waypoints to report, packed; one dummy row at the end for tasks without any
        n_wp = np.array([len(tk.raw_waypoints) for tk in tasks], dtype=int)
        self.n_wp = n_wp
        self.wp_off = np.cumsum(n_wp) - n_wp
        self.wp = np.concatenate([tk.raw_waypoints for tk in tasks] + [np.zeros((1, 3))])
        self.wp_s_min = np.concatenate([np.asarray(tk._wp_s, dtype=float).reshape(-1) - 2 * tk.tolerance
                                        for tk in tasks] + [np.zeros(1)])

    def _wrap(self, s):
        return np.where(self.wrap, s % self.wrap_length, s)

    def _at(self, s):
        """``Route.at`` for every task: positions (M, 3) and unit tangents (M, 3) at arc lengths s (M,)."""
        s = np.minimum(np.maximum(s, 0.0), self.length)
        self.query.imag = s
        k = np.searchsorted(self.keys, self.query, side="right") - 1 - self.off
        k = self.off + np.minimum(np.maximum(k, 0), self.last_k)
        s0 = self.arc[k]
        ds = self.arc[k + 1] - s0
        flat = ds == 0
        ds_or_1 = np.where(flat, 1.0, ds)
        u = np.where(flat, 0.0, (s - s0) / ds_or_1)
        p0 = self.points[k]
        step = self.points[k + 1] - p0
        p = p0 + u[:, None] * step
        tangent = np.where(flat[:, None], 0.0, step / ds_or_1[:, None])
        if len(self.zero_length):
            p[self.zero_length] = self.points[self.off[self.zero_length]]
            tangent[self.zero_length] = 0.0
        return p, tangent

    def targets(self, tasks, t, dt, positions, emit):
        if tuple(map(id, tasks)) != self._key:
            self._pack(tasks)
        m = len(tasks)
        if m == 0:
            return np.zeros((0, 3)), np.zeros((0, 3))
        positions = np.asarray(positions, dtype=float)
        state = np.array([(tk.carrot.s, tk.carrot.elapsed, tk.next_wp, tk.lap) for tk in tasks], dtype=float)
        s, elapsed = state[:, 0], state[:, 1]
        next_wp = state[:, 2].astype(int)
        # Carrot.advance
        p, _ = self._at(self._wrap(s))
        lag = norm3_rows(positions - p)
        with np.errstate(divide="ignore", invalid="ignore"):
            between = 1.0 - (lag - self.slow_m) / (self.stop_m - self.slow_m)
            gain = np.where(lag <= self.slow_m, 1.0, np.where(lag >= self.stop_m, 0.0, between))
            elapsed = elapsed + dt
            ramp = np.where(self.ramp_s > 0, np.minimum(1.0, elapsed / self.ramp_s), 1.0)
        v_now = self.speed * gain * ramp
        s = np.minimum(self.total, s + v_now * dt)
        # the next waypoint reached?
        has_wp = next_wp < self.n_wp
        row = np.where(has_wp, self.wp_off + next_wp, len(self.wp) - 1)
        reached = has_wp & (norm3_rows(positions - self.wp[row]) <= self.tolerance) & \
            (self._wrap(s) >= self.wp_s_min[row])
        # Carrot.target and the end of the task
        p_tar, tangent = self._at(self._wrap(s))
        carrot_done = s >= self.total - 1e-9
        v_tar = tangent * np.where(carrot_done, 0.0, v_now)[:, None]
        arrived = carrot_done & (norm3_rows(positions - p_tar) <= self.tolerance)
        for tk, s_i, e_i, v_i in zip(tasks, s.tolist(), elapsed.tolist(), v_now.tolist()):
            c = tk.carrot
            c.s, c.elapsed, c.v_now = s_i, e_i, v_i
        for i in np.flatnonzero(reached | arrived).tolist():
            tk = tasks[i]
            if reached[i]:
                tk._waypoint_reached(t, emit)
            if arrived[i]:
                tk.finish(t, emit)
        return p_tar, v_tar


_default_batch = RouteBatch()


def route_targets(tasks, t, dt, positions, emit):
    """(p_tar (M, 3), v_tar (M, 3)) of M started, not-done ``batchable`` tasks at once: what
    ``[task.target(t, dt, me_i, states, emit) for task in tasks]`` returns and does, with
    ``me_i.position == positions[i]`` (see ``RouteBatch``; this uses one module-wide cache)."""
    return _default_batch.targets(tasks, t, dt, positions, emit)


class TrackTask(TaskRuntime):
    """Follow another robot with a fixed NED offset (the drone-over-ground-robot task)."""

    kind = "track"

    def __init__(self, robot_id, target_id, offset, **kw):
        super().__init__(robot_id, **kw)
        self.target_id = target_id
        self.offset = _vec(offset)

    def target(self, t, dt, me, states, emit):
        other = states[self.target_id]
        p = _vec(other.position) + self.offset
        return p, _vec(other.velocity).copy()


class FollowLeaderTask(TaskRuntime):
    """Keep a formation offset from a leader, in the leader's heading frame (forward, right, down)."""

    kind = "follow_leader"

    def __init__(self, robot_id, leader_id, offset, heading_frame=True, **kw):
        super().__init__(robot_id, **kw)
        self.leader_id = leader_id
        self.offset = _vec(offset)
        self.heading_frame = heading_frame
        self.heading = None

    def target(self, t, dt, me, states, emit):
        lead = states[self.leader_id]
        v = _vec(lead.velocity)
        if self.heading is None:
            q = lead.attitude
            self.heading = math.atan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2))
        if np.hypot(v[0], v[1]) > 0.5:
            self.heading = math.atan2(v[1], v[0])
        off = self.offset
        if self.heading_frame:
            c, s = math.cos(self.heading), math.sin(self.heading)
            off = np.array([c * off[0] - s * off[1], s * off[0] + c * off[1], off[2]])
        return _vec(lead.position) + off, v.copy()


class SurveyTask(RouteTask):
    """Fly a lawn-mower share of a survey and take the planned photos as the drone passes their trigger
    points: a photo is taken when the drone's progress along its route reaches the trigger point's, as a
    distance-triggered survey camera does, at the drone's actual position."""

    kind = "survey"

    def __init__(self, robot_id, waypoints, photo_points, speed, footprint_wh, heading, photo_tolerance=2.0,
                 **kw):
        super().__init__(robot_id, waypoints, speed, tolerance=max(1.0, photo_tolerance), from_start=True, **kw)
        self.photo_points = _vec(photo_points).reshape(-1, 3)
        self.footprint_wh = footprint_wh
        self.heading = heading
        self.photo_tolerance = photo_tolerance
        self.next_photo = 0
        self.progress_k = 0
        self._last_dist = np.inf
        self._last_p = None
        self.photos = []  # (t, position, footprint (4, 2))

    def start(self, t, me):
        super().start(t, me)
        pts = self.route.points
        self._photo_k = []
        k0 = 0
        for pp in self.photo_points:
            k = k0 + int(np.argmin(np.linalg.norm(pts[k0:] - pp, axis=1)))
            self._photo_k.append(k)
            k0 = k

    def target(self, t, dt, me, states, emit):
        p = _vec(me.position)
        pts = self.route.points
        # the drone's progress: closest route point in a window ahead of the last one (never jumps lanes)
        lo, hi = self.progress_k, min(len(pts), self.progress_k + 400)
        self.progress_k = lo + int(np.argmin(np.linalg.norm(pts[lo:hi] - p, axis=1)))
        # trigger at the closest approach to the trigger point: the first step at which the distance grows
        # again, once the drone came within the tolerance or its progress passed the point (a corner cut)
        while self.next_photo < len(self.photo_points):
            pp = self.photo_points[self.next_photo]
            dist = float(np.linalg.norm(p[:2] - pp[:2]))
            passed = self.progress_k >= self._photo_k[self.next_photo]
            closest = self._last_dist
            if not (dist > closest and (closest <= self.photo_tolerance or passed)):
                self._last_dist = dist
                self._last_p = p.copy()
                break
            at, t_at = self._last_p, t - dt
            fp = footprint_polygon(at, self.footprint_wh, self.heading)
            self.photos.append((t_at, at.copy(), fp))
            emit(Event(t_at, self.robot_id, "photo", {"index": self.next_photo, "position": [float(x) for x in at],
                                                      "footprint": fp.tolist()}))
            self.next_photo += 1
            self._last_dist = np.inf
        return super().target(t, dt, me, states, emit)


def footprint_polygon(position, footprint_wh, heading) -> np.ndarray:
    """Corners (4, 2) north/east of a down-looking camera's footprint: width across the lane (heading)."""
    w, h = footprint_wh
    c, s = math.cos(heading), math.sin(heading)
    along = np.array([c, s])
    across = np.array([-s, c])
    centre = np.asarray(position[:2], dtype=float)
    return np.array([centre + 0.5 * h * along * a + 0.5 * w * across * b
                     for a, b in ((1, 1), (1, -1), (-1, -1), (-1, 1))])
