"""A route to follow: a polyline through waypoints (optionally with rounded corners), sampled densely by
arc length, with a "carrot" that moves along it at the task's speed but waits for a robot that lags.

Frames: NED metres. The carrot is the moving target that potential-field attraction pulls a robot to.
"""

from __future__ import annotations

import math

import numpy as np

from swarmgnc.core.errors import UserError
from swarmgnc.core.layout import Layout


class Route:
    def __init__(self, waypoints, closed: bool = False, corner_radius: float = 0.0, spacing: float = 0.2):
        w = np.asarray(waypoints, dtype=float)
        if w.ndim != 2 or w.shape[1] != 3 or len(w) < 1 or not np.all(np.isfinite(w)):
            raise UserError(f"waypoints: expected finite (north, east, down) points, got shape {w.shape}")
        self.waypoints = w
        self.closed = closed
        pts = np.vstack([w, w[:1]]) if closed and len(w) > 2 else w
        if corner_radius > 0 and len(pts) >= 3:
            pts = _round_corners(pts, corner_radius, closed and len(w) > 2)
        self.points = _dense_points(pts, spacing)
        seg = np.linalg.norm(np.diff(self.points, axis=0), axis=1)
        self.s = np.concatenate([[0.0], np.cumsum(seg)])
        self.length = float(self.s[-1])
        # arc length at which each waypoint is passed (closest dense point, in order)
        self.waypoint_s = []
        start = 0
        for p in w:
            d = np.linalg.norm(self.points[start:] - p, axis=1)
            k = start + int(np.argmin(d))
            self.waypoint_s.append(float(self.s[k]))
            start = k

    def at(self, s: float):
        """Position (3,) and unit tangent (3,) at arc length s (clamped to the route)."""
        if self.length == 0.0:
            return self.points[0].copy(), np.zeros(3)
        s = min(max(s, 0.0), self.length)
        k = int(np.searchsorted(self.s, s, side="right") - 1)
        k = min(max(k, 0), len(self.s) - 2)
        ds = self.s[k + 1] - self.s[k]
        u = 0.0 if ds == 0 else (s - self.s[k]) / ds
        p = self.points[k] + u * (self.points[k + 1] - self.points[k])
        tangent = (self.points[k + 1] - self.points[k]) / ds if ds > 0 else np.zeros(3)
        return p, tangent

    def cross_track(self, points) -> np.ndarray:
        """Horizontal distance from each point (M, 3) to the route (closest dense point)."""
        from scipy.spatial import cKDTree

        tree = cKDTree(self.points[:, :2])
        d, _ = tree.query(np.atleast_2d(points)[:, :2])
        return d


def _dense_points(pts: np.ndarray, spacing: float) -> np.ndarray:
    """The polyline ``pts`` resampled: each leg a -> b cut into n = ceil(|b - a| / spacing) equal steps,
    point k at a + (b - a) * k / n (the same floating-point operations as a loop over legs and steps)."""
    if len(pts) < 2:
        return pts[:1].copy()
    legs = pts[1:] - pts[:-1]
    # per leg, as the reference loop did (np.linalg.norm of each leg; a last-bit change could change n)
    n = np.array([max(1, int(np.ceil(np.linalg.norm(d) / spacing))) for d in legs])
    leg = np.repeat(np.arange(len(legs)), n)
    k = np.arange(1, int(n.sum()) + 1) - np.repeat(np.cumsum(n) - n, n)  # 1..n within each leg
    steps = pts[:-1][leg] + legs[leg] * k[:, None] / n[leg][:, None]
    return np.vstack([pts[:1], steps])


def norm3(d) -> float:
    """Length of one 3-vector as sqrt((x*x + y*y) + z*z): the formula ``norm3_rows`` uses on many rows, so the
    per-task and the batched paths agree to the last bit (np.linalg.norm goes through a BLAS dot)."""
    x, y, z = d.tolist() if isinstance(d, np.ndarray) else d
    return math.sqrt(x * x + y * y + z * z)


def norm3_rows(d: np.ndarray) -> np.ndarray:
    """Length of each row of ``d`` (M, 3), the same floating-point operations as ``norm3``."""
    x, y, z = d[:, 0], d[:, 1], d[:, 2]
    return np.sqrt(x * x + y * y + z * z)


def _round_corners(pts: np.ndarray, radius: float, closed: bool) -> np.ndarray:
    """Replace each interior corner by a circular arc of ``radius`` tangent to both legs (horizontal)."""
    out = [pts[0]]
    n = len(pts)
    idx = range(1, n - 1)
    for i in idx:
        a, b, c = pts[i - 1], pts[i], pts[i + 1]
        out.extend(_fillet(a, b, c, radius))
    out.append(pts[-1])
    if closed:
        # the closing corner at the start point
        arc = _fillet(pts[-2], pts[0], pts[1], radius)
        out = list(arc[len(arc) // 2:]) + out[1:-1] + list(arc[: len(arc) // 2 + 1])
    return np.array(out)


def _fillet(a, b, c, radius, n=12):
    u = a - b
    v = c - b
    lu, lv = np.linalg.norm(u[:2]), np.linalg.norm(v[:2])
    if lu < 1e-9 or lv < 1e-9:
        return [b]
    u2, v2 = u[:2] / lu, v[:2] / lv
    cos_t = float(np.clip(np.dot(u2, v2), -1.0, 1.0))
    theta = np.arccos(cos_t)  # interior angle
    if theta > np.pi - 1e-3:
        return [b]  # straight through
    if theta < 1e-3:
        return [b]  # a U-turn: no arc is tangent to both legs (the fillet's centre would be 0/0)
    d = min(radius / np.tan(theta / 2), 0.45 * lu, 0.45 * lv)
    r = d * np.tan(theta / 2)
    p1 = b + u * (d / lu)
    p2 = b + v * (d / lv)
    bis = (u2 + v2) / np.linalg.norm(u2 + v2)
    centre = b[:2] + bis * (r / np.sin(theta / 2))
    a1 = np.arctan2(p1[1] - centre[1], p1[0] - centre[0])
    a2 = np.arctan2(p2[1] - centre[1], p2[0] - centre[0])
    da = (a2 - a1 + np.pi) % (2 * np.pi) - np.pi
    pts = []
    for k in range(n + 1):
        ang = a1 + da * k / n
        z = p1[2] + (p2[2] - p1[2]) * k / n
        pts.append(np.array([centre[0] + r * np.cos(ang), centre[1] + r * np.sin(ang), z]))
    return pts


# columns of a carrot store's ``carrot_state`` (see ``Carrot.bind``)
CARROT = Layout("carrot_state", s=1, elapsed=1, v_now=1)


class Carrot:
    """A target moving along a route at ``speed``; it slows down when the robot falls behind by more than
    ``slow_m`` and stops at ``stop_m``, so potential-field attraction never drags a robot across a corner.

    Its state (``s``, ``elapsed``, ``v_now``) lives in the object, or, while it is bound to a store
    (``bind(store, row)``, as ``RouteBatch`` does), in row ``row`` of ``store.carrot_state``: the batch then
    advances many carrots in one compiled call, and the per-task methods read and write the same numbers.
    """

    def __init__(self, route: Route, speed: float, laps: int = 1, slow_m: float | None = None,
                 stop_m: float | None = None, ramp_s: float = 2.0):
        self._store = None
        self._row = 0
        self.route = route
        self.speed = speed
        self.total = route.length * (laps if route.closed else 1)
        self.s = 0.0
        self.slow_m = slow_m if slow_m is not None else max(1.0, 0.5 * speed)
        self.stop_m = stop_m if stop_m is not None else 3.0 * self.slow_m
        self.ramp_s = ramp_s
        self.elapsed = 0.0
        self.v_now = 0.0

    def bind(self, store, row: int) -> None:
        """Keep the state in ``store.carrot_state[row]`` from now on (the store may reallocate that array)."""
        store.carrot_state[row] = (self.s, self.elapsed, self.v_now)
        self._store, self._row = store, row

    def unbind(self) -> None:
        """Take the state back from the store into the object."""
        if self._store is not None:
            s, elapsed, v_now = self._store.carrot_state[self._row].tolist()
            self._store = None
            self.s, self.elapsed, self.v_now = s, elapsed, v_now

    def __getstate__(self):
        # a copy (deepcopy, pickle) is a carrot of its own: it takes the values, not the binding
        state = dict(self.__dict__, _store=None, _row=0)
        state.update(_s=self.s, _elapsed=self.elapsed, _v_now=self.v_now)
        return state

    # the state: in the object, or in the store's row while bound
    @property
    def s(self) -> float:
        return self._s if self._store is None else float(self._store.carrot_state[self._row, CARROT.s])

    @s.setter
    def s(self, value):
        if self._store is None:
            self._s = value
        else:
            self._store.carrot_state[self._row, CARROT.s] = value

    @property
    def elapsed(self) -> float:
        return self._elapsed if self._store is None else float(self._store.carrot_state[self._row, CARROT.elapsed])

    @elapsed.setter
    def elapsed(self, value):
        if self._store is None:
            self._elapsed = value
        else:
            self._store.carrot_state[self._row, CARROT.elapsed] = value

    @property
    def v_now(self) -> float:
        return self._v_now if self._store is None else float(self._store.carrot_state[self._row, CARROT.v_now])

    @v_now.setter
    def v_now(self, value):
        if self._store is None:
            self._v_now = value
        else:
            self._store.carrot_state[self._row, CARROT.v_now] = value

    def _wrap(self, s):
        if self.route.closed and self.route.length > 0:
            return s % self.route.length
        return s

    @property
    def done(self) -> bool:
        return self.s >= self.total - 1e-9

    def advance(self, dt: float, robot_p) -> None:
        p, _ = self.route.at(self._wrap(self.s))
        lag = norm3(np.asarray(robot_p) - p)
        if lag <= self.slow_m:
            gain = 1.0
        elif lag >= self.stop_m:
            gain = 0.0
        else:
            gain = 1.0 - (lag - self.slow_m) / (self.stop_m - self.slow_m)
        self.elapsed += dt
        ramp = min(1.0, self.elapsed / self.ramp_s) if self.ramp_s > 0 else 1.0
        self.v_now = self.speed * gain * ramp
        self.s = min(self.total, self.s + self.v_now * dt)

    def target(self):
        """(position, velocity) of the carrot."""
        p, tangent = self.route.at(self._wrap(self.s))
        v = tangent * (0.0 if self.done else self.v_now)
        return p, v
