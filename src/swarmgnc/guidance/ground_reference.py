"""Ground-robot references (x_d, y_d, ψ_d, v_d, ω_d) from a planar path at a speed profile.

A path is followed at arc length s(t) = ∫ v_d dt; the heading is the tangent's,
ψ_d = atan2(p'_y, p'_x) (from North toward East), and the yaw rate is ω_d = v_d κ with the signed
curvature κ = dψ/ds (positive turning clockwise seen from above). Such a reference satisfies the unicycle
kinematics that the controllers of ``swarmgnc.control.ugv_*`` require (MATH_SPEC §4.1). Where the speed
vanishes, s stops, so the last ψ_d is held (MATH_SPEC §4.3 rule 2).

Paths:
- ``LineArcPath``: straight segments joined by circular fillets of one radius (a polyline with rounded
  corners; exact arc length and curvature). ``rounded_square`` builds the square of MATH_SPEC §10.2
  (side 4 m, corner radius 0.5 m: ω_d = v/r_c in the corners).
- any ``swarmgnc.guidance.paths.Path`` (Circle, Polyline, SmoothSquare, SplinePath): only x, y are used;
  its parameter γ is mapped to arc length numerically.

Reference rows are laid out by ``swarmgnc.control.ugv_kanayama.REF`` (x, y, ψ, v, ω), which the ground
controllers read.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarmgnc.control.ugv_kanayama import REF
from swarmgnc.core.errors import UserError


_LINE = 0
_ARC = 1


class LineArcPath:
    """Planar path of lines and circular fillets through ``waypoints`` (N, 2) NED metres (x north, y east).

    Every interior vertex (every vertex if ``closed``) is rounded by an arc of ``corner_radius_m``
    tangent to both segments; collinear vertices get no arc. The parameter is arc length s (m) from
    the first waypoint (open) or from where the path leaves vertex 0 (closed).
    """

    def __init__(self, waypoints, corner_radius_m: float = 0.5, closed: bool = False):
        w = np.asarray(waypoints, dtype=float)
        if w.ndim != 2 or w.shape[1] < 2 or w.shape[0] < 2 or not np.all(np.isfinite(w)):
            raise UserError("waypoints: expected an (N, 2) array of finite NED metres with N >= 2")
        w = w[:, :2].copy()
        if closed and w.shape[0] < 3:
            raise UserError("waypoints: a closed path needs at least 3 waypoints")
        if not (corner_radius_m >= 0 and math.isfinite(corner_radius_m)):
            raise UserError(f"corner_radius_m: must be zero or a positive number of metres, got {corner_radius_m}")
        self.waypoints = w
        self.corner_radius_m = float(corner_radius_m)
        self.closed = bool(closed)
        pts = np.vstack([w, w[:1]]) if closed else w
        seg = np.diff(pts, axis=0)
        seg_len = np.linalg.norm(seg, axis=1)
        if np.any(seg_len < 1e-9):
            raise UserError("waypoints: consecutive waypoints must differ")
        heading = np.arctan2(seg[:, 1], seg[:, 0])
        n_seg = seg.shape[0]
        # turn at each vertex between segment i-1 and i (vertex i), and the fillet's tangent length
        turn = np.zeros(n_seg)
        vertices = range(n_seg) if closed else range(1, n_seg)
        for i in vertices:
            turn[i] = math.remainder(heading[i] - heading[i - 1], 2.0 * math.pi)
            if abs(abs(turn[i]) - math.pi) < 1e-6:
                raise UserError(f"waypoints: the path reverses at vertex {i}; a fillet cannot round a U-turn")
        tangent = self.corner_radius_m * np.tan(np.abs(turn) / 2.0)
        # segment i runs from vertex i to vertex i+1 (wrapping when closed)
        trim_start = tangent.copy()
        trim_end = np.zeros(n_seg)
        for i in range(n_seg):
            nxt = (i + 1) % n_seg
            if closed or i + 1 < n_seg:
                trim_end[i] = tangent[nxt]
        straight = seg_len - trim_start - trim_end
        if np.any(straight < -1e-9):
            bad = int(np.argmin(straight))
            raise UserError(f"corner_radius_m: {corner_radius_m} m is too large for segment {bad} "
                            f"({seg_len[bad]:.3f} m long)")
        prims = []  # (kind, x0, y0, psi0, curvature, length)
        for i in range(n_seg):
            u = seg[i] / seg_len[i]
            start = pts[i] + u * trim_start[i]
            if straight[i] > 1e-12:
                prims.append((_LINE, start[0], start[1], heading[i], 0.0, max(straight[i], 0.0)))
            nxt = (i + 1) % n_seg
            if (closed or i + 1 < n_seg) and abs(turn[nxt]) > 1e-12 and self.corner_radius_m > 0:
                p_in = pts[i + 1] - u * trim_end[i]
                kappa = math.copysign(1.0 / self.corner_radius_m, turn[nxt])
                prims.append((_ARC, p_in[0], p_in[1], heading[i], kappa, abs(turn[nxt]) * self.corner_radius_m))
        table = np.array(prims, dtype=float)
        self._kind = table[:, 0].astype(int)
        self._x0 = table[:, 1]
        self._y0 = table[:, 2]
        self._psi0 = table[:, 3]
        self._kappa = table[:, 4]
        self._len = table[:, 5]
        self._s0 = np.concatenate([[0.0], np.cumsum(self._len)[:-1]])
        self.length = float(np.sum(self._len))

    def _wrap_s(self, s):
        s = np.asarray(s, dtype=float)
        if self.closed:
            return np.mod(s, self.length)
        return np.clip(s, 0.0, self.length)

    def sample(self, s):
        """Position x, y (m), heading ψ (rad) and signed curvature κ (1/m) at arc length(s) s."""
        s = np.atleast_1d(self._wrap_s(s))
        idx = np.clip(np.searchsorted(self._s0, s, side="right") - 1, 0, self._len.size - 1)
        ds = s - self._s0[idx]
        psi0 = self._psi0[idx]
        kappa = self._kappa[idx]
        is_arc = self._kind[idx] == _ARC
        psi = psi0 + kappa * ds
        x = self._x0[idx] + np.cos(psi0) * ds
        y = self._y0[idx] + np.sin(psi0) * ds
        if np.any(is_arc):
            k = kappa[is_arc]
            # centre c = p0 + (1/κ) n_r(ψ0), p = c − (1/κ) n_r(ψ), with right normal n_r = (−sin ψ, cos ψ)
            x[is_arc] = self._x0[idx][is_arc] + (-np.sin(psi0[is_arc]) + np.sin(psi[is_arc])) / k
            y[is_arc] = self._y0[idx][is_arc] + (np.cos(psi0[is_arc]) - np.cos(psi[is_arc])) / k
        psi = np.arctan2(np.sin(psi), np.cos(psi))
        return x, y, psi, kappa

    def distance(self, points) -> np.ndarray:
        """Distance (m) from each point (M, 2) to the path: the cross-track error to the closest point."""
        p = np.atleast_2d(np.asarray(points, dtype=float))[:, :2]
        best = np.full(p.shape[0], np.inf)
        for i in range(self._len.size):
            x0, y0, psi0, k, length = self._x0[i], self._y0[i], self._psi0[i], self._kappa[i], self._len[i]
            if self._kind[i] == _LINE:
                ux, uy = math.cos(psi0), math.sin(psi0)
                t = np.clip((p[:, 0] - x0) * ux + (p[:, 1] - y0) * uy, 0.0, length)
                d = np.hypot(p[:, 0] - x0 - t * ux, p[:, 1] - y0 - t * uy)
            else:
                r = 1.0 / abs(k)
                cx = x0 - math.sin(psi0) / k
                cy = y0 + math.cos(psi0) / k
                # angle of the point seen from the centre, measured like the arc's progress
                ang0 = math.atan2(y0 - cy, x0 - cx)
                ang = np.arctan2(p[:, 1] - cy, p[:, 0] - cx)
                sweep = length * k  # signed angle swept (NED: clockwise positive, same as atan2 here)
                rel = np.mod((ang - ang0) * math.copysign(1.0, sweep), 2.0 * math.pi)
                inside = rel <= abs(sweep)
                d_arc = np.abs(np.hypot(p[:, 0] - cx, p[:, 1] - cy) - r)
                xe, ye, _, _ = self.sample(self._s0[i] + length)
                d_end = np.minimum(np.hypot(p[:, 0] - x0, p[:, 1] - y0), np.hypot(p[:, 0] - xe[0], p[:, 1] - ye[0]))
                d = np.where(inside, d_arc, d_end)
            best = np.minimum(best, d)
        return best


def rounded_square(side_m: float = 4.0, corner_radius_m: float = 0.5, center=(0.0, 0.0),
                   clockwise: bool = True) -> LineArcPath:
    """Square centred at ``center`` (x, y NED m) with rounded corners, starting at the middle of the
    west edge heading North (clockwise: North, East, South, West edges in turn)."""
    if not (side_m > 0 and math.isfinite(side_m)):
        raise UserError(f"side: must be a positive number of metres, got {side_m}")
    if not (0 < corner_radius_m <= side_m / 2):
        raise UserError(f"corner_radius: must be positive and at most side/2 = {side_m / 2} m, got {corner_radius_m}")
    h = side_m / 2.0
    cx, cy = float(center[0]), float(center[1])
    if clockwise:  # North along the west edge, then East, South, West
        pts = [(0.0, -h), (h, -h), (h, h), (-h, h), (-h, -h)]
    else:  # South along the west edge, then East, North, West
        pts = [(0.0, -h), (-h, -h), (-h, h), (h, h), (h, -h)]
    w = np.array(pts) + np.array([cx, cy])
    return LineArcPath(w, corner_radius_m, closed=True)


class _JetPathAdapter:
    """Arc-length view of a ``swarmgnc.guidance.paths.Path`` (x, y only), through its jet."""

    def __init__(self, path, samples_per_m: float = 50.0):
        self.path = path
        self.closed = bool(path.closed)
        g0, g1 = path.gamma_range
        approx = max(float(path.length), 1e-3)
        n = int(min(2_000_000, max(2000, approx * samples_per_m)))
        gam = np.linspace(g0, g1, n + 1)
        jets = path.jet(gam)
        speed = np.hypot(jets[:, 1, 0], jets[:, 1, 1])
        if np.any(speed < 1e-9):
            raise UserError("path: its planar tangent vanishes somewhere (vertical or degenerate path)")
        s = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(gam))])
        self._gamma = gam
        self._s = s
        self.length = float(s[-1])
        self._dense = jets[:, 0, :2]

    def sample(self, s):
        s = np.atleast_1d(np.asarray(s, dtype=float))
        s = np.mod(s, self.length) if self.closed else np.clip(s, 0.0, self.length)
        gam = np.interp(s, self._s, self._gamma)
        jets = self.path.jet(gam)
        d1 = jets[:, 1, :2]
        d2 = jets[:, 2, :2]
        psi = np.arctan2(d1[:, 1], d1[:, 0])
        n2 = np.sum(d1 * d1, axis=1)
        kappa = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / (n2 * np.sqrt(n2))
        return jets[:, 0, 0], jets[:, 0, 1], psi, kappa

    def distance(self, points) -> np.ndarray:
        from scipy.spatial import cKDTree

        p = np.atleast_2d(np.asarray(points, dtype=float))[:, :2]
        tree = cKDTree(self._dense)
        _, idx = tree.query(p)
        best = np.full(p.shape[0], np.inf)
        # refine on the two dense chords around the nearest sample
        for off in (-1, 0):
            i0 = np.clip(idx + off, 0, self._dense.shape[0] - 2)
            a = self._dense[i0]
            b = self._dense[i0 + 1]
            ab = b - a
            t = np.clip(np.sum((p - a) * ab, axis=1) / np.maximum(np.sum(ab * ab, axis=1), 1e-18), 0.0, 1.0)
            best = np.minimum(best, np.hypot(*(p - a - t[:, None] * ab).T))
        return best


def as_planar_path(path):
    """A ``LineArcPath`` as is, or an arc-length adapter around a ``guidance.paths.Path``."""
    if isinstance(path, LineArcPath) or isinstance(path, _JetPathAdapter):
        return path
    if hasattr(path, "jet") and hasattr(path, "gamma_range"):
        return _JetPathAdapter(path)
    raise UserError(f"path: expected a LineArcPath or a guidance.paths.Path, got {type(path).__name__}")


@dataclass
class SpeedProfile:
    """Reference speed v_d(t) (m/s): a smooth start, a cruise speed and optional stop-and-restart events.

    Each speed change is a cosine blend over ``ramp_s`` (C¹: no step in acceleration beyond
    ±(π/2) v/ramp). ``stops`` is a sequence of ``(t_start_s, hold_s)``: from t_start the speed blends to
    zero over ramp_s, holds zero for hold_s, then blends back to cruise.
    """

    cruise_mps: float = 1.0
    ramp_s: float = 1.0
    stops: tuple = ()

    def __post_init__(self):
        if not (self.cruise_mps > 0 and math.isfinite(self.cruise_mps)):
            raise UserError(f"speed.cruise_mps: must be a positive number, got {self.cruise_mps}")
        if not (self.ramp_s >= 0 and math.isfinite(self.ramp_s)):
            raise UserError(f"speed.ramp_s: must be zero or positive, got {self.ramp_s}")
        self.stops = tuple((float(a), float(b)) for a, b in self.stops)
        for a, b in self.stops:
            if a < 0 or b < 0:
                raise UserError("speed.stops: start and hold times must be zero or positive")

    @staticmethod
    def _blend(u):
        """0 → 1 smoothly for u in [0, 1] (half cosine), clamped outside."""
        u = np.clip(u, 0.0, 1.0)
        return 0.5 - 0.5 * np.cos(np.pi * u)

    def speed(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        ramp = max(self.ramp_s, 1e-9)
        factor = self._blend(t / ramp) if self.ramp_s > 0 else np.where(t >= 0, 1.0, 0.0)
        for t0, hold in self.stops:
            down = self._blend((t - t0) / ramp)
            up = self._blend((t - t0 - ramp - hold) / ramp)
            factor = factor * (1.0 - down + up)
        return self.cruise_mps * factor


class GroundReference:
    """Reference (x_d, y_d, ψ_d, v_d, ω_d) along a path at a speed profile, sampled on any time grid.

    ``path``: a ``LineArcPath`` or a ``guidance.paths.Path``; ``speed``: a ``SpeedProfile`` or a cruise
    speed in m/s; ``s0_m``: arc length at t = 0. On an open path the speed blends to zero so that the
    reference stops exactly at the end.
    """

    def __init__(self, path, speed, s0_m: float = 0.0, dt_grid_s: float = 1e-3):
        self.path = as_planar_path(path)
        self.profile = speed if isinstance(speed, SpeedProfile) else SpeedProfile(cruise_mps=float(speed))
        self.s0_m = float(s0_m)
        self.dt_grid_s = float(dt_grid_s)
        self._t = np.zeros(1)
        self._s = np.array([self.s0_m])
        self._v = np.zeros(1)

    def _ensure_grid(self, t_end: float) -> None:
        if self._t[-1] >= t_end:
            return
        n = int(math.ceil(max(t_end, 1e-3) * 1.05 / self.dt_grid_s)) + 2
        t = np.arange(n) * self.dt_grid_s
        v = self.profile.speed(t)
        s = self.s0_m + np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * self.dt_grid_s)])
        if not self.path.closed:
            # stop at the end: from the first instant the blended stop would reach the end, blend to 0
            ramp = max(self.profile.ramp_s, 0.5)
            reach = s + v * ramp / 2.0
            hit = np.nonzero(reach >= self.path.length)[0]
            if hit.size:
                k = hit[0]
                vb = v[k]
                ramp_eff = 2.0 * max(self.path.length - s[k], 0.0) / max(vb, 1e-9)
                u = (t[k:] - t[k]) / max(ramp_eff, 1e-9)
                v[k:] = vb * (1.0 - SpeedProfile._blend(u))
                s = self.s0_m + np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * self.dt_grid_s)])
                s = np.minimum(s, self.path.length)
        self._t, self._s, self._v = t, s, v

    def sample(self, t) -> np.ndarray:
        """(N, 5) rows [x_d, y_d, ψ_d, v_d, ω_d] at the times t (s)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        self._ensure_grid(float(np.max(t)) if t.size else 0.0)
        s = np.interp(t, self._t, self._s)
        v = np.interp(t, self._t, self._v)
        x, y, psi, kappa = self.path.sample(s)
        out = np.empty((t.size, REF.size))
        out[:, REF.x] = x
        out[:, REF.y] = y
        out[:, REF.psi] = psi
        out[:, REF.v] = v
        out[:, REF.w] = v * kappa
        return out

    def arc_length(self, t) -> np.ndarray:
        """Arc length s(t) (m) of the reference point."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        self._ensure_grid(float(np.max(t)))
        return np.interp(t, self._t, self._s)


def reference_velocity(ref: np.ndarray) -> np.ndarray:
    """(N, 2) NED velocity (m/s) of reference rows: v_d [cos ψ_d, sin ψ_d]."""
    return np.column_stack([ref[:, REF.v] * np.cos(ref[:, REF.psi]), ref[:, REF.v] * np.sin(ref[:, REF.psi])])
