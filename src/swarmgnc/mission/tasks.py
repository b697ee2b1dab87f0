"""Task runtimes: each turns a scenario task into a moving target (position, velocity) for one robot per
guidance step, decides when it is done, and reports events (waypoint reached, photo taken, task done).

A robot runs its tasks in the order the scenario lists them; a task starts no earlier than ``start_s``
and ends at ``until_s`` (if given) or when it is complete. Targets are NED (m, m/s). Potential-field
guidance then pulls the robot toward the target while keeping it clear of the others.

Many robots on route-following tasks (goto, waypoints, patrol) can be served at once: ``route_targets(tasks,
t, dt, positions, emit)`` (or a ``RouteBatch`` of one's own) does what each task's ``target`` does, vectorised
over the tasks and bit-identical to it; ``batchable(task)`` says which tasks it takes.
"""

from __future__ import annotations

import math
from operator import attrgetter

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
    reads each task's state (carrot s and elapsed, next_wp) from the objects and writes it back (carrot s,
    elapsed, v_now; next_wp, lap, done through the task's own methods), so a caller may mix this and the
    per-task path from one tick to the next. Events are emitted in the order the per-task calls would: task by
    task in list order, a task's waypoint_reached before its task_done.

    The routes live in a pool: every task's dense points and arc lengths appended once to one buffer, with
    per-task offsets. A new list of tasks (compared by identity) only looks up its tasks' slots; tasks not yet
    pooled are appended; the pool is rebuilt when most of it belongs to tasks no longer listed. Each task keeps
    a hint of its carrot's segment, so finding the segment is a step or two forward from the hint (a binary
    search on the task's own arc lengths when the hint is behind by more, or past s on a closed route). A
    task's route must not change once it is pooled (a started task's route never does).
    """

    _WALK = 4  # forward steps from the hint before falling back to a binary search

    def __init__(self):
        self._tasks = []
        self._reset_pool()

    def _reset_pool(self):
        self._pool = []  # pooled tasks (keeps them alive, so their ids stay theirs while pooled)
        self._slot = {}  # id(task) -> slot
        self._points = np.zeros((1024, 3))
        self._arc = np.zeros(1024)
        self._used = 0
        self._pool_arrays = {name: np.zeros(0, dtype=bool if name == "closed" else
                                            np.int64 if name in ("off", "end", "n_wp", "wp_off") else float)
                             for name in ("off", "end", "length", "closed", "total", "speed", "slow_m", "stop_m",
                                          "ramp_s", "tolerance", "n_wp", "wp_off")}
        self._wp, self._wp_s_min = np.zeros((1, 3)), np.zeros(1)  # a dummy row for tasks without waypoints
        self._n_wp_rows = 1
        self._hint = np.zeros(0, dtype=np.int64)
        # each task's last carrot target: the (wrapped) arc length and the point there
        self._last_s, self._last_p = np.zeros(0), np.zeros((0, 3))
        self._tasks = []

    def _add(self, new):
        """Append the routes and parameters of the tasks ``new`` to the pool."""
        # a one-point route becomes two equal points, so that segment k, k + 1 always exists
        pts = [tk.route.points if len(tk.route.points) > 1 else np.repeat(tk.route.points, 2, axis=0) for tk in new]
        arc = [tk.route.s if len(tk.route.s) > 1 else np.zeros(2) for tk in new]
        n = np.array([len(x) for x in pts], dtype=np.int64)
        off = self._used + np.cumsum(n) - n
        need = self._used + int(n.sum())
        if need > len(self._arc):  # grow the buffers geometrically
            cap = max(need, 2 * len(self._arc))
            self._points = np.concatenate([self._points[:self._used], np.zeros((cap - self._used, 3))])
            self._arc = np.concatenate([self._arc[:self._used], np.zeros(cap - self._used)])
        self._points[self._used:need] = np.concatenate(pts)
        self._arc[self._used:need] = np.concatenate(arc)
        self._used = need
        n_wp = np.array([len(tk.raw_waypoints) for tk in new], dtype=np.int64)
        carrots = [tk.carrot for tk in new]
        new_rows = {
            "off": off, "end": off + n - 1, "length": [tk.route.length for tk in new],
            "closed": [tk.route.closed for tk in new], "total": [c.total for c in carrots],
            "speed": [c.speed for c in carrots], "slow_m": [c.slow_m for c in carrots],
            "stop_m": [c.stop_m for c in carrots], "ramp_s": [c.ramp_s for c in carrots],
            "tolerance": [tk.tolerance for tk in new], "n_wp": n_wp,
            "wp_off": self._n_wp_rows + np.cumsum(n_wp) - n_wp}
        for name, rows in new_rows.items():
            dtype = bool if name == "closed" else np.int64 if name in ("off", "end", "n_wp", "wp_off") else float
            self._pool_arrays[name] = np.concatenate([self._pool_arrays[name], np.asarray(rows, dtype=dtype)])
        self._wp = np.concatenate([self._wp] + [tk.raw_waypoints for tk in new])
        self._wp_s_min = np.concatenate([self._wp_s_min] + [np.asarray(tk._wp_s, dtype=float).reshape(-1)
                                                            - 2 * tk.tolerance for tk in new])
        self._n_wp_rows += int(n_wp.sum())
        self._hint = np.concatenate([self._hint, off])
        self._last_s = np.concatenate([self._last_s, np.full(len(new), np.nan)])
        self._last_p = np.concatenate([self._last_p, np.zeros((len(new), 3))])
        for tk in new:
            self._slot[id(tk)] = len(self._pool)
            self._pool.append(tk)

    def _select(self, tasks):
        """Per-task arrays for this list of tasks (pooling the new ones)."""
        if len(self._pool) > 64 and len(self._pool) > 2 * len(tasks):
            self._reset_pool()
        new = [tk for tk in tasks if id(tk) not in self._slot]
        if new:
            self._add(list({id(tk): tk for tk in new}.values()))  # each task once
        slots = [self._slot[id(tk)] for tk in tasks]
        sel = np.array(slots, dtype=np.int64)
        a = {name: v[sel] for name, v in self._pool_arrays.items()}
        a["last"] = a["end"] - 1  # the last segment's first point
        a["wrap"] = a["closed"] & (a["length"] > 0)
        a["wrap_length"] = np.where(a["wrap"], a["length"], 1.0)
        a["zero_length"] = np.flatnonzero(a["length"] == 0.0)
        self._any_wrap = bool(a["wrap"].any())
        self._sel = sel
        self._cur = a
        self._tasks = list(tasks)
        self._carrots = [tk.carrot for tk in tasks]

    def _wrap(self, s):
        """``Carrot._wrap``: s modulo the route's length on closed routes."""
        if not self._any_wrap:
            return s
        return np.where(self._cur["wrap"], s % self._cur["wrap_length"], s)

    def _segment(self, s, k):
        """For each task, the index (in the pool) of the last route point with arc length <= s, clamped to the
        route's last segment: what ``Route.at``'s searchsorted finds, found by walking forward from ``k``."""
        a, arc = self._cur, self._arc
        search = arc[k] > s  # the hint is past s (a closed route came round): search afresh
        for _ in range(self._WALK):
            nxt = np.minimum(k + 1, a["end"])
            step = (k < a["end"]) & (arc[nxt] <= s) & ~search
            if not step.any():
                break
            k = k + step
        else:
            search |= (k < a["end"]) & (arc[np.minimum(k + 1, a["end"])] <= s)
        for i in np.flatnonzero(search).tolist():
            off, end = a["off"][i], a["end"][i]
            k[i] = off + int(np.searchsorted(arc[off:end + 1], s[i], side="right")) - 1
        return np.minimum(k, a["last"])

    def _at(self, s, k):
        """``Route.at`` for every task: positions (M, 3), unit tangents (M, 3) at arc lengths s (M,) (and the
        segment found, the next hint), from segment hints k."""
        a = self._cur
        s = np.minimum(np.maximum(s, 0.0), a["length"])
        k = self._segment(s, k)
        s0 = self._arc[k]
        ds = self._arc[k + 1] - s0
        p0 = self._points[k]
        step = self._points[k + 1] - p0
        flat = ds == 0
        if flat.any():  # a zero-length segment (a repeated point): u = 0, no tangent, as Route.at
            ds_or_1 = np.where(flat, 1.0, ds)
            u = np.where(flat, 0.0, (s - s0) / ds_or_1)
            tangent = np.where(flat[:, None], 0.0, step / ds_or_1[:, None])
        else:
            u = (s - s0) / ds
            tangent = step / ds[:, None]
        p = p0 + u[:, None] * step
        z = a["zero_length"]
        if len(z):
            p[z] = self._points[a["off"][z]]
            tangent[z] = 0.0
        return p, tangent, k

    def targets(self, tasks, t, dt, positions, emit):
        if not isinstance(tasks, list):
            tasks = list(tasks)
        if tasks != self._tasks:  # compared by identity (tasks define no __eq__)
            self._select(tasks)
        m = len(tasks)
        if m == 0:
            return np.zeros((0, 3)), np.zeros((0, 3))
        a, carrots = self._cur, self._carrots
        positions = np.asarray(positions, dtype=float)
        s = np.fromiter(map(_get_s, carrots), float, m)
        elapsed = np.fromiter(map(_get_elapsed, carrots), float, m)
        next_wp = np.fromiter(map(_get_next_wp, tasks), np.int64, m)
        hint = self._hint[self._sel]
        # Carrot.advance, from the carrots' points: those of the last call if no carrot moved since
        s_wrapped = self._wrap(s)
        if np.array_equal(s_wrapped, self._last_s[self._sel]):
            p = self._last_p[self._sel]
        else:
            p, _, hint = self._at(s_wrapped, hint)
        lag = norm3_rows(positions - p)
        slow_m, stop_m, ramp_s = a["slow_m"], a["stop_m"], a["ramp_s"]
        with np.errstate(divide="ignore", invalid="ignore"):
            between = 1.0 - (lag - slow_m) / (stop_m - slow_m)
            gain = np.where(lag <= slow_m, 1.0, np.where(lag >= stop_m, 0.0, between))
            elapsed = elapsed + dt
            ramp = np.where(ramp_s > 0, np.minimum(1.0, elapsed / ramp_s), 1.0)
        v_now = a["speed"] * gain * ramp
        s = np.minimum(a["total"], s + v_now * dt)
        # the next waypoint reached?
        has_wp = next_wp < a["n_wp"]
        row = np.where(has_wp, a["wp_off"] + next_wp, 0)
        reached = has_wp & (norm3_rows(positions - self._wp[row]) <= a["tolerance"]) & \
            (self._wrap(s) >= self._wp_s_min[row])
        # Carrot.target and the end of the task
        s_wrapped = self._wrap(s)
        p_tar, tangent, hint = self._at(s_wrapped, hint)
        self._hint[self._sel] = hint
        self._last_s[self._sel] = s_wrapped
        self._last_p[self._sel] = p_tar
        carrot_done = s >= a["total"] - 1e-9
        v_tar = tangent * np.where(carrot_done, 0.0, v_now)[:, None]
        arrived = carrot_done & (norm3_rows(positions - p_tar) <= a["tolerance"])
        for c, s_i, e_i, v_i in zip(carrots, s.tolist(), elapsed.tolist(), v_now.tolist()):
            c.s, c.elapsed, c.v_now = s_i, e_i, v_i
        for i in np.flatnonzero(reached | arrived).tolist():
            tk = tasks[i]
            if reached[i]:
                tk._waypoint_reached(t, emit)
            if arrived[i]:
                tk.finish(t, emit)
        return p_tar, v_tar


_get_s, _get_elapsed, _get_next_wp = attrgetter("s"), attrgetter("elapsed"), attrgetter("next_wp")


_default_batch = RouteBatch()


def route_targets(tasks, t, dt, positions, emit):
    """(p_tar (M, 3), v_tar (M, 3)) of M distinct, started, not-done ``batchable`` tasks at once: what
    ``[task.target(t, dt, me_i, states, emit) for task in tasks]`` returns and does, with
    ``me_i.position == positions[i]`` (see ``RouteBatch``; this one uses a module-wide ``RouteBatch``, an
    engine may keep its own)."""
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
