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
from swarmgnc.mission.route import Carrot, Route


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
            if np.linalg.norm(p - wp) <= self.tolerance and s_here >= self._wp_s[self.next_wp] - 2 * self.tolerance:
                emit(Event(t, self.robot_id, "waypoint_reached", {"index": self.next_wp, "lap": self.lap,
                                                                   "position": [float(x) for x in wp]}))
                self.next_wp += 1
                if self.next_wp == len(self.raw_waypoints) and self.closed and self.lap + 1 < self.laps:
                    self.lap += 1
                    self.next_wp = 0
        p_tar, v_tar = c.target()
        if c.done and np.linalg.norm(p - p_tar) <= self.tolerance:
            self.finish(t, emit)
        return p_tar, v_tar

    def route_points(self):
        return self.route.points if self.route is not None else self.raw_waypoints


class GotoTask(RouteTask):
    kind = "goto"

    def __init__(self, robot_id, position, speed, tolerance=0.3, **kw):
        super().__init__(robot_id, [position], speed, tolerance=tolerance, **kw)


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
