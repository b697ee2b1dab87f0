"""Task runtimes: each turns a scenario task into a moving target (position, velocity) for one robot per
guidance step, decides when it is done, and reports events (waypoint reached, photo taken, task done).

A robot runs its tasks in the order the scenario lists them; a task starts no earlier than ``start_s``
and ends at ``until_s`` (if given) or when it is complete. Targets are NED (m, m/s). Potential-field
guidance then pulls the robot toward the target while keeping it clear of the others.

Many robots on route-following tasks (goto, waypoints, patrol) can be served at once: ``route_targets(tasks,
t, dt, positions, emit)`` (or a ``RouteBatch`` of one's own) does what each task's ``target`` does, in one
compiled call over the tasks and bit-identical to it; ``batchable(task)`` says which tasks it takes.
"""

from __future__ import annotations

import math

import numpy as np

from swarmgnc.comms.messages import Event, StateEstimate
from swarmgnc.core.jit import njit
from swarmgnc.core.layout import Layout
from swarmgnc.guidance.route_planner import NoRoute
from swarmgnc.mission.route import CARROT, Carrot, Route, norm3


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
        self._store = None  # the RouteBatch whose pool holds next_wp and the carrot's state, if any
        self._row = 0
        self.next_wp = 0
        self.lap = 0

    @property
    def next_wp(self) -> int:
        """Index of the next waypoint to report (kept in the batch's pool while the task is pooled)."""
        return self._next_wp if self._store is None else int(self._store.next_wp_state[self._row])

    @next_wp.setter
    def next_wp(self, value):
        if self._store is None:
            self._next_wp = value
        else:
            self._store.next_wp_state[self._row] = value

    def _bind(self, store, row):
        """Keep next_wp and the carrot's state in row ``row`` of ``store``'s arrays (a started task)."""
        self._unbind()
        store.next_wp_state[row] = self.next_wp
        self.carrot.bind(store, row)
        self._store, self._row = store, row

    def _unbind(self):
        """Take next_wp and the carrot's state back into the objects; the store then holds a stale row."""
        store = self._store
        if store is not None:
            next_wp = int(store.next_wp_state[self._row])
            self._store = None
            self.next_wp = next_wp
            self.carrot.unbind()
            store.stale = True

    def __getstate__(self):
        # a copy (deepcopy, pickle) is a task of its own, not pooled (its carrot copies itself unbound too)
        return dict(self.__dict__, _store=None, _row=0, _next_wp=self.next_wp)

    def start(self, t, me):
        self._unbind()  # a new route and carrot
        super().start(t, me)
        wps = self.raw_waypoints
        if self.from_start:
            # leave from where the robot is (the launch leg is part of the mission, as in the paper)
            wps = np.vstack([_vec(me.position)[None], wps])
        self._visits = None
        self._flown_m = 0.0
        self.blocked, self._phase, self.replans, self.deadlocks = False, "route", 0, 0
        self._launch = wps[0].copy() if len(wps) else None
        self._watch_reset(t)
        if self.planner is None:
            self._set_route(Route(wps, closed=self.closed, corner_radius=self.corner_radius), t)
            self._wp_s = self.route.waypoint_s[1:] if self.from_start else self.route.waypoint_s
        else:
            try:
                pts, at = self._detour(wps, closed=self.closed and len(wps) > 2)
            except NoRoute as exc:
                self._block(t, _vec(me.position), exc.why, exc.where)
                return
            self._set_route(Route(pts, closed=self.closed, corner_radius=self.corner_radius), t)
            ws = np.asarray(self.route.waypoint_s)
            self._wp_s = list(ws[at[1:]] if self.from_start else ws[at])
        self.next_wp = 0

    # --- the global route (a planner set by the engine) --------------------------------------------------
    planner = None  # a guidance.route_planner.RoutePlanner of the world's static obstacles, or None
    radius = 0.0  # the robot's radius [m] (the planner inflates the obstacles by radius + clearance)
    clearance = 0.3  # extra clearance [m]
    planar = False  # True for a ground robot: plan against every obstacle, whatever its height
    blocked = False
    deadlocks = 0
    replans = 0
    _visits = None  # after a replan: (waypoint index, lap) of each remaining waypoint, in order
    _phase = "route"  # "route", or "backoff" for 2 s after a deadlock
    _flown_m = 0.0
    _pending = ()

    @property
    def route_length_m(self) -> float:
        """Length of the route as planned and replanned: the part flown of each replaced route + the current."""
        return self._flown_m + (self.route.length if self.route is not None else 0.0)

    def _wps_table(self) -> np.ndarray:
        """The waypoints reported in order (the raw ones, or the remaining visits after a replan)."""
        return self._visit_wps if self._visits is not None else self.raw_waypoints

    def _detour(self, wps, closed):
        """Waypoints with each leg that enters an inflated obstacle replaced by the planner's detour, and the
        index in the result of each input point. Raises NoRoute."""
        out, at = [wps[0]], [0]
        cur = wps[0]
        legs = list(wps[1:]) + ([wps[0]] if closed else [])
        for k, b in enumerate(legs):
            if self.planner.blocks(cur, b, self.radius, self.clearance, self.planar):
                leg = self.planner.plan(cur, b, self.radius, self.clearance, self.planar)
                note = self.planner.last_notes
                if note:
                    self._pending = tuple(self._pending) + (("route_adjusted", {"leg": k, "notes": list(note)}),)
            else:
                leg = np.array([cur, b])
            if k < len(wps) - 1:
                out.extend(leg[1:])
                at.append(len(out) - 1)
            else:  # the closing leg of a loop: its inner points; Route closes on the first point
                out.extend(leg[1:-1])
            cur = leg[-1]
        return np.array(out), np.array(at, dtype=np.int64)

    def _set_route(self, route, t, carrot=None):
        self._unbind()
        self.route = route
        self.carrot = carrot if carrot is not None else Carrot(route, self.speed, laps=self.laps if route.closed else 1)
        self._route_changed()

    def _route_changed(self):
        """Hook: the route was replaced (a SurveyTask re-maps its photo points)."""

    def finish(self, t, emit, reason="complete"):
        # a blocked task, or one backing off, has not reached its goal: the carrot's end is not the goal
        if reason == "complete" and (self.blocked or self._phase == "backoff"):
            return
        super().finish(t, emit, reason)

    def _block(self, t, p, why, where=None):
        """Hold at p from now on; the task stays finite and not done (the mission is then not a success)."""
        self.blocked = True
        self._phase = "route"
        self._set_route(Route(np.array([p, p])), t)
        self._visits, self._visit_wps = [], np.zeros((0, 3))
        self._wp_s = []
        self.next_wp = 0
        where = p if where is None else where
        self._pending = tuple(self._pending) + (("blocked", {"where": [float(x) for x in where], "why": why,
                                                             "task": self.kind, "replans": self.replans}),)

    # --- progress watchdog ----------------------------------------------------------------------------------
    WATCH_EVERY_S = 0.5  # how often the progress is sampled
    STALL_S = 2.0  # no progress for this long is a deadlock
    STALL_MPS = 0.05  # progress slower than this (or a quarter of the task's speed) is no progress
    BACKOFF_S = 2.0
    MAX_REPLANS = 3

    def _watch_reset(self, t):
        self._samples = []  # (t, progress along the route [m])
        self._next_watch = t + self.WATCH_EVERY_S
        self._proj_k = 0
        self._progress = 0.0

    def _project(self, p):
        """Progress along the route [m]: the closest dense route point in a window ahead of the last one."""
        pts = self.route.points
        lo, hi = max(0, self._proj_k - 20), min(len(pts), self._proj_k + 200)
        d = pts[lo:hi] - p[None]
        k = lo + int(np.argmin(np.einsum("ij,ij->i", d, d)))
        ds = self.route.s[k] - self.route.s[self._proj_k]
        if self.route.closed and self.route.length > 0 and k < self._proj_k - 10:
            ds += self.route.length  # came round the loop
        self._proj_k = k
        self._progress += ds
        return self._progress

    _next_watch = math.inf

    def needs_progress(self, t) -> bool:
        """True when ``note_progress`` has something to do at t (events to hand over, or a progress sample
        due): an engine may skip the call, and building ``me``, otherwise."""
        return bool(self._pending) or (self.planner is not None and t + 1e-9 >= self._next_watch)

    def note_progress(self, t, me, constrained=True, emit=None):
        """Call once per guidance tick while the task is current. Tracks the robot's progress along its route;
        after STALL_S without progress (while the goal is away, and ``constrained``: a robot or obstacle row
        of the safety layer is active, or unknown) it emits ``deadlock``, backs off along the route for
        BACKOFF_S, then replans from where the robot is; after MAX_REPLANS replans, or when no route exists,
        it emits ``blocked`` and holds. Returns the events it made (and passes each to ``emit`` if given)."""
        events = []
        for kind, data in self._pending:
            events.append(Event(t, self.robot_id, kind, data))
        self._pending = ()
        if self.planner is not None and self.started and not self.done and not self.blocked and self.route is not None:
            if t + 1e-9 >= self._next_watch:
                self._next_watch = t + self.WATCH_EVERY_S
                self._watch(t, _vec(me.position), constrained, events)
        if emit is not None:
            for ev in events:
                emit(ev)
        return events

    def _watch(self, t, p, constrained, events):
        if self._phase == "backoff":
            if t + 1e-9 >= self._backoff_until:
                self._phase = "route"
                self._replan(t, p, events)
            return
        prog = self._project(p)
        self._samples.append((t, prog))
        while self._samples and self._samples[0][0] < t - self.STALL_S - 1e-9:
            self._samples.pop(0)
        t0, s0 = self._samples[0]
        if t - t0 < self.STALL_S - 1e-9 or t - self.started_t < self.STALL_S + self.carrot.ramp_s:
            return
        rate = (prog - s0) / (t - t0)
        goal = self.route.points[-1] if not self.route.closed else None
        r_goal = max(1.0, 2.0 * self.tolerance)
        away = goal is None or norm3(p - goal) > r_goal
        if rate < min(self.STALL_MPS, 0.25 * self.speed) and away and constrained is not False:
            self.deadlocks += 1
            events.append(Event(t, self.robot_id, "deadlock", {"where": [float(x) for x in p], "progress_mps": rate,
                                                               "replans": self.replans, "task": self.kind}))
            if self.replans >= self.MAX_REPLANS:
                events.append(Event(t, self.robot_id, "blocked", {
                    "where": [float(x) for x in p], "task": self.kind, "replans": self.replans,
                    "why": f"no progress after {self.replans} replans"}))
                self._block(t, p, "no progress", p)
                self._pending = ()
                return
            self._back_off(t, p)

    def _back_off(self, t, p):
        """Drive back along the route for BACKOFF_S (at most 1 m at up to 0.5 m/s); the task's route state
        is kept in ``_resume`` for the replan."""
        v_b = min(0.5, self.speed)
        d_b = v_b * self.BACKOFF_S
        behind, _ = self.route.at(max(0.0, self.route.s[self._proj_k] - d_b))
        if norm3(behind - p) < 0.2 * d_b:  # at the route's start: straight back from the carrot
            _, tangent = self.route.at(self.route.s[self._proj_k])
            behind = p - tangent * d_b
        self._flown_m += min(self.carrot.s, self.route.length) if not self.route.closed else self.carrot.s
        self._resume = self._remaining_visits()
        self._phase = "backoff"
        self._backoff_until = t + self.BACKOFF_S
        route = Route(np.array([p, behind]))
        self._set_route(route, t, Carrot(route, max(route.length / self.BACKOFF_S, 1e-3), ramp_s=0.0))
        self._wp_s = [math.inf] * len(self._wps_table())

    def _remaining_visits(self):
        """(waypoint index, lap) of the waypoints not yet reported, in order."""
        if self._visits is not None:
            return list(self._visits[self.next_wp:])
        n = len(self.raw_waypoints)
        out = [(k, self.lap) for k in range(self.next_wp, n)]
        if self.closed:
            out += [(k, lap) for lap in range(self.lap + 1, self.laps) for k in range(n)]
        return out

    def _replan(self, t, p, events):
        """A new route from p through the remaining waypoints (a loop's remaining laps unrolled)."""
        self.replans += 1
        visits = self._resume
        wps = [p] + [self.raw_waypoints[k] for k, _ in visits]
        if self.closed and self.from_start and self._launch is not None:
            wps.append(self._launch)  # a loop ends where it started
        try:
            pts, at = self._detour(np.array(wps), closed=False)
        except NoRoute as exc:
            events.append(Event(t, self.robot_id, "blocked", {"where": exc.where, "why": exc.why, "task": self.kind,
                                                              "replans": self.replans}))
            self._block(t, p, exc.why, exc.where)
            self._pending = ()
            return
        route = Route(pts, corner_radius=self.corner_radius)
        self._set_route(route, t, Carrot(route, self.speed))
        self._visits = visits
        self._visit_wps = np.array([self.raw_waypoints[k] for k, _ in visits]).reshape(-1, 3)
        self._wp_s = list(np.asarray(route.waypoint_s)[at[1:1 + len(visits)]])
        self.next_wp = 0
        self._watch_reset(t)
        events.append(Event(t, self.robot_id, "replanned", {"where": [float(x) for x in p], "replans": self.replans,
                                                            "route_length_m": float(route.length)}))

    _launch = None

    def target(self, t, dt, me, states, emit):
        c = self.carrot
        c.advance(dt, me.position)
        p = _vec(me.position)
        table = self._wps_table()
        if self.next_wp < len(table):
            wp = table[self.next_wp]
            s_here = c.s % self.route.length if self.route.closed and self.route.length > 0 else c.s
            if norm3(p - wp) <= self.tolerance and s_here >= self._wp_s[self.next_wp] - 2 * self.tolerance:
                self._waypoint_reached(t, emit)
        p_tar, v_tar = c.target()
        if c.done and norm3(p - p_tar) <= self.tolerance:
            self.finish(t, emit)
        return p_tar, v_tar

    def _waypoint_reached(self, t, emit):
        if self._visits is not None:  # after a replan: the remaining visits, in order
            index, lap = self._visits[self.next_wp]
            self.lap = lap
            emit(Event(t, self.robot_id, "waypoint_reached", {"index": index, "lap": lap,
                                                               "position": [float(x) for x in self._visit_wps[self.next_wp]]}))
            self.next_wp += 1
            return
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


# columns of RouteBatch._par (floats of each pooled task) and RouteBatch._ipar (integers: the route's rows
# off..end, its waypoints' count and first row, closed with a length > 0)
PAR = Layout("route_batch_par", length=1, total=1, speed=1, slow_m=1, stop_m=1, ramp_s=1, tolerance=1)
IPAR = Layout("route_batch_ipar", off=1, end=1, n_wp=1, wp_off=1, wrap=1)
_WALK = 4  # forward steps from a segment hint before falling back to a binary search
REACHED, ARRIVED = 1, 2  # bits of route_tick's flags


class RouteBatch:
    """``RouteTask.target`` for many tasks at once, in one compiled call (``route_tick``) over the tasks.

    ``targets(tasks, t, dt, positions, emit)`` takes M started, not-done tasks (``batchable``) and the robots'
    estimated positions (M, 3) and returns (p_tar, v_tar), both (M, 3), bit-identical to
    ``[task.target(t, dt, me_i, states, emit) for task in tasks]`` with ``me_i.position == positions[i]``. Events
    are emitted in the order the per-task calls would: task by task in list order, a task's waypoint_reached
    before its task_done (through the task's own ``_waypoint_reached`` and ``finish``).

    The routes live in a pool: each task gets a row, its dense points and arc lengths are appended once to one
    buffer (rows ``off..end`` of it), its parameters go to ``_par`` / ``_ipar``. While a task is pooled, its
    changing state lives in the pool, not in the objects: the carrot's s, elapsed and v_now in ``carrot_state``,
    the task's next_wp in ``next_wp_state`` (``RouteTask._bind``; the objects' attributes are properties that
    read and write the pool's row), so the compiled tick reads and writes no Python object, and a caller may
    still mix this and the per-task path from one tick to the next (both change the same numbers). Copies of a
    pooled task (deepcopy, pickle) are unbound; a task pooled by another batch, or started again, leaves this
    pool (``stale`` tells this batch to look its tasks up again).

    A new list of tasks (compared by identity) only looks up its tasks' rows; tasks not yet pooled are
    appended; the pool is rebuilt (its tasks unbound) when most of it belongs to tasks no longer listed. Each
    task keeps a hint of its carrot's segment, so finding the segment is a step or two forward from the hint (a
    binary search on the task's own arc lengths when the hint is behind by more, or past s on a closed route).
    A task's route must not change once it is pooled (a started task's route never does).
    """

    def __init__(self):
        self._tasks = []
        self._reset_pool()

    def _reset_pool(self):
        for tk in getattr(self, "_pool", ()):
            if tk._store is self:
                tk._unbind()
        self._pool = []  # the task of each row (keeps them alive)
        self._points, self._arc, self._used = np.zeros((1024, 3)), np.zeros(1024), 0
        # waypoints and the arc length from which each counts as reached (row 0: a dummy for tasks without any)
        self._wp, self._wp_s_min, self._n_wp_rows = np.zeros((64, 3)), np.zeros(64), 1
        self._par, self._ipar = np.zeros((64, PAR.size)), np.zeros((64, IPAR.size), dtype=np.int64)
        self._hint = np.zeros(64, dtype=np.int64)
        self.carrot_state = np.zeros((64, 3))
        self.next_wp_state = np.zeros(64, dtype=np.int64)
        self._tasks = []
        self.stale = True

    def _add(self, new):
        """Pool the started tasks ``new`` (each once): append their routes, parameters and state."""
        # a one-point route becomes two equal points, so that segment k, k + 1 always exists
        pts = [tk.route.points if len(tk.route.points) > 1 else np.repeat(tk.route.points, 2, axis=0) for tk in new]
        arc = [tk.route.s if len(tk.route.s) > 1 else np.zeros(2) for tk in new]
        n = np.array([len(x) for x in pts], dtype=np.int64)
        off = self._used + np.cumsum(n) - n
        need = self._used + int(n.sum())
        self._points, self._arc = _grown(self._points, self._used, need), _grown(self._arc, self._used, need)
        self._points[self._used:need] = np.concatenate(pts)
        self._arc[self._used:need] = np.concatenate(arc)
        self._used = need
        n_wp = np.array([len(tk._wps_table()) for tk in new], dtype=np.int64)
        wp_off = self._n_wp_rows + np.cumsum(n_wp) - n_wp
        used, need = self._n_wp_rows, self._n_wp_rows + int(n_wp.sum())
        self._wp, self._wp_s_min = _grown(self._wp, used, need), _grown(self._wp_s_min, used, need)
        self._wp[self._n_wp_rows:need] = np.concatenate([tk._wps_table().reshape(-1, 3) for tk in new])
        self._wp_s_min[self._n_wp_rows:need] = np.concatenate(
            [np.asarray(tk._wp_s, dtype=float).reshape(-1) - 2 * tk.tolerance for tk in new])
        self._n_wp_rows = need
        rows, need = len(self._pool), len(self._pool) + len(new)
        for name in ("_par", "_ipar", "_hint", "carrot_state", "next_wp_state"):
            setattr(self, name, _grown(getattr(self, name), rows, need))
        self._par[rows:need] = [(tk.route.length, tk.carrot.total, tk.carrot.speed, tk.carrot.slow_m,
                                 tk.carrot.stop_m, tk.carrot.ramp_s, tk.tolerance) for tk in new]
        wrap = [tk.route.closed and tk.route.length > 0 for tk in new]
        self._ipar[rows:need] = np.stack([off, off + n - 1, n_wp, wp_off, np.array(wrap, dtype=np.int64)], axis=1)
        self._hint[rows:need] = off
        for r, tk in enumerate(new, rows):
            self._pool.append(tk)
            tk._bind(self, r)

    def _select(self, tasks):
        """The pool rows of this list of tasks (pooling the new ones)."""
        if len(self._pool) > 64 and len(self._pool) > 2 * len(tasks):
            self._reset_pool()
        new = [tk for tk in tasks if tk._store is not self]
        if new:
            self._add(list({id(tk): tk for tk in new}.values()))  # each task once
        self._rows = np.array([tk._row for tk in tasks], dtype=np.int64)
        self._tasks = list(tasks)
        self.stale = False

    def targets(self, tasks, t, dt, positions, emit):
        if not isinstance(tasks, list):
            tasks = list(tasks)
        if self.stale or tasks != self._tasks:  # compared by identity (tasks define no __eq__)
            self._select(tasks)
        m = len(tasks)
        positions = np.ascontiguousarray(positions, dtype=float)
        p_tar, v_tar, flags = np.empty((m, 3)), np.empty((m, 3)), np.empty(m, dtype=np.int64)
        n_flagged = route_tick(self._rows, positions, float(dt), self._par, self._ipar, self._points, self._arc,
                               self._wp, self._wp_s_min, self.carrot_state, self.next_wp_state, self._hint,
                               p_tar, v_tar, flags)
        if n_flagged:
            for i in np.flatnonzero(flags).tolist():
                tk = tasks[i]
                if flags[i] & REACHED:
                    tk._waypoint_reached(t, emit)
                if flags[i] & ARRIVED:
                    tk.finish(t, emit)
        return p_tar, v_tar


def compile_route_kernel() -> None:
    """Compile (or load from the cache) ``route_tick`` before a run's route tasks start (no task at all)."""
    RouteBatch().targets([], 0.0, 0.02, np.zeros((0, 3)), None)


def _grown(a, used, need):
    """``a`` if it has ``need`` rows, else a copy of its first ``used`` rows with room for twice as many."""
    if need <= len(a):
        return a
    out = np.zeros((max(need, 2 * len(a)),) + a.shape[1:], dtype=a.dtype)
    out[:used] = a[:used]
    return out


@njit
def route_tick(rows, positions, dt, par, ipar, points, arc, wp, wp_s_min, carrot_state, next_wp, hint,
               p_tar, v_tar, flags):
    """One guidance tick of the pooled route tasks ``rows`` (M,) whose robots are at ``positions`` (M, 3):
    ``Carrot.advance``, the waypoint test and ``Carrot.target`` of ``RouteTask.target``, with the same
    floating-point operations. Writes p_tar, v_tar (M, 3), the rows' carrot state and segment hints, and
    flags (M,): REACHED | ARRIVED bits (the caller emits the events); returns how many tasks are flagged."""
    n_flagged = 0
    for i in range(len(rows)):
        j = rows[i]
        length, total, tolerance = par[j, PAR.length], par[j, PAR.total], par[j, PAR.tolerance]
        off, end, wrap = ipar[j, IPAR.off], ipar[j, IPAR.end], ipar[j, IPAR.wrap] != 0
        x, y, z = positions[i, 0], positions[i, 1], positions[i, 2]
        s = carrot_state[j, CARROT.s]
        # Carrot.advance
        s_at = s % length if wrap else s
        cx, cy, cz, tx, ty, tz, k = _route_at(points, arc, off, end, length, s_at, hint[j])
        dx, dy, dz = x - cx, y - cy, z - cz
        lag = math.sqrt(dx * dx + dy * dy + dz * dz)
        slow_m, stop_m = par[j, PAR.slow_m], par[j, PAR.stop_m]
        if lag <= slow_m:
            gain = 1.0
        elif lag >= stop_m:
            gain = 0.0
        else:
            gain = 1.0 - (lag - slow_m) / (stop_m - slow_m)
        elapsed = carrot_state[j, CARROT.elapsed] + dt
        ramp_s = par[j, PAR.ramp_s]
        ramp = 1.0
        if ramp_s > 0:
            r = elapsed / ramp_s
            ramp = r if r < 1.0 else 1.0  # min(1.0, r)
        v_now = par[j, PAR.speed] * gain * ramp
        s_next = s + v_now * dt
        s = s_next if s_next < total else total  # min(total, s_next)
        s_at = s % length if wrap else s
        # the next waypoint reached?
        flag = 0
        if next_wp[j] < ipar[j, IPAR.n_wp]:
            w = ipar[j, IPAR.wp_off] + next_wp[j]
            dx, dy, dz = x - wp[w, 0], y - wp[w, 1], z - wp[w, 2]
            if math.sqrt(dx * dx + dy * dy + dz * dz) <= tolerance and s_at >= wp_s_min[w]:
                flag = REACHED
        # Carrot.target and the end of the task
        cx, cy, cz, tx, ty, tz, k = _route_at(points, arc, off, end, length, s_at, k)
        hint[j] = k
        done = s >= total - 1e-9
        v = 0.0 if done else v_now
        p_tar[i, 0], p_tar[i, 1], p_tar[i, 2] = cx, cy, cz
        v_tar[i, 0], v_tar[i, 1], v_tar[i, 2] = tx * v, ty * v, tz * v
        if done:
            dx, dy, dz = x - cx, y - cy, z - cz
            if math.sqrt(dx * dx + dy * dy + dz * dz) <= tolerance:
                flag |= ARRIVED
        carrot_state[j, CARROT.s], carrot_state[j, CARROT.elapsed], carrot_state[j, CARROT.v_now] = s, elapsed, v_now
        flags[i] = flag
        if flag:
            n_flagged += 1
    return n_flagged


@njit
def _route_at(points, arc, off, end, length, s, k):
    """``Route.at(s)`` on the pooled route in rows off..end, from the segment hint k: position and unit tangent
    (6 floats) and the segment found (the next hint)."""
    if length == 0.0:
        return points[off, 0], points[off, 1], points[off, 2], 0.0, 0.0, 0.0, k
    if s < 0.0:  # max(s, 0.0)
        s = 0.0
    if length < s:  # min(s, length)
        s = length
    k = _segment(arc, off, end, s, k)
    s0 = arc[k]
    ds = arc[k + 1] - s0
    u = 0.0 if ds == 0 else (s - s0) / ds
    ax, ay, az = points[k, 0], points[k, 1], points[k, 2]
    bx, by, bz = points[k + 1, 0] - ax, points[k + 1, 1] - ay, points[k + 1, 2] - az
    if ds > 0:
        tx, ty, tz = bx / ds, by / ds, bz / ds
    else:
        tx, ty, tz = 0.0, 0.0, 0.0
    return ax + u * bx, ay + u * by, az + u * bz, tx, ty, tz, k


@njit
def _segment(arc, off, end, s, k):
    """The last row in off..end whose arc length is <= s, clamped to the route's last segment (end - 1): what
    ``Route.at``'s searchsorted finds, found by walking forward from the hint k."""
    if s != s:  # NaN: searchsorted places it after every point
        return end - 1
    if arc[k] > s:  # the hint is past s (a closed route came round): search afresh
        k = _last_at_or_below(arc, off, end, s)
    else:
        steps = 0
        while k < end and arc[k + 1] <= s:
            if steps == _WALK:
                k = _last_at_or_below(arc, k, end, s)
                break
            k += 1
            steps += 1
    return min(k, end - 1)


@njit
def _last_at_or_below(arc, lo, end, s):
    """Binary search in the sorted arc[lo..end] (arc[lo] <= s): the last index whose arc length is <= s."""
    hi = end + 1  # arc[hi] > s, or past the end
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if arc[mid] <= s:
            lo = mid
        else:
            hi = mid
    return lo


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
        self.next_photo = 0
        super().start(t, me)

    def _route_changed(self):
        # the photo points' places on the new route (the ones taken keep a place at its start)
        pts = self.route.points
        self.progress_k = 0
        self._photo_k = [0] * self.next_photo
        if self.blocked or self._phase == "backoff":  # not a survey route: only a true closest approach counts
            self._photo_k += [len(pts) + 1] * (len(self.photo_points) - self.next_photo)
            return
        k0 = 0
        for pp in self.photo_points[self.next_photo:]:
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
