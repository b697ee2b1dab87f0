"""Geometric paths p_d(γ) in NED with derivatives to 4th order in γ (MATH_SPEC §3.2, §3.8).

Every path is packed into one flat float64 "path table" (``Path.to_array()``) that the compiled
``path_jet(table, gamma, out)`` evaluates without allocating; the table layout and the evaluator are in
``swarmgnc.core.curves`` (re-exported here), so that controllers can follow a path. Circles are analytic
(γ = arc length); polylines (degree 1), the smoothed square (periodic quintic B-spline) and interpolating
splines are piecewise degree-5 polynomials sharing one evaluator.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.interpolate import BSpline, make_interp_spline

from swarmgnc.core.curves import (  # noqa: F401 - the table layout and its compiled evaluator
    CIRCLE, KIND_CIRCLE, KIND_PPOLY, PATH, PPOLY_DEGREE, PPOLY_NCOEF, path_closest_gamma, path_jet)
from swarmgnc.core.errors import UserError

# smallest radius of curvature of a SmoothSquare corner per metre of corner_blend (uniform periodic
# quintic B-spline through a right-angle corner of collinear control points)
CORNER_RADIUS_PER_BLEND = 3.0 / (8.0 * math.sqrt(2.0))


# ---------------------------------------------------------------------------------------------
# Python classes


class Path:
    """Base class. Subclasses fill ``self._table`` and may override ``closest_gamma`` and ``length``."""

    _table: np.ndarray

    def to_array(self) -> np.ndarray:
        """The flat float64 path table read by the compiled ``path_jet`` (layout in the module doc)."""
        return self._table.copy()

    @property
    def closed(self) -> bool:
        return bool(self._table[PATH.closed] > 0.5)

    @property
    def gamma_range(self) -> tuple[float, float]:
        """(γ0, γ1): the parameter interval of one lap (closed) or of the whole path (open)."""
        return float(self._table[PATH.g0]), float(self._table[PATH.g1])

    @property
    def period(self) -> float | None:
        """γ length of one lap for closed paths, None for open ones."""
        g0, g1 = self.gamma_range
        return g1 - g0 if self.closed else None

    def jet(self, gamma) -> np.ndarray:
        """(5, 3) rows p, p', p'', p''', p'''' at a scalar γ; (n, 5, 3) for an array of γ."""
        g = np.asarray(gamma, dtype=float)
        flat = g.reshape(-1)
        out = np.empty((flat.size, 5, 3))
        for i, gi in enumerate(flat):
            path_jet(self._table, float(gi), out[i])
        return out[0] if g.ndim == 0 else out.reshape(g.shape + (5, 3))

    def speed_norm(self, gamma):
        """‖p'(γ)‖ (m per unit γ; 1 for arc-length paths)."""
        j = self.jet(gamma)
        return np.linalg.norm(j[..., 1, :], axis=-1)

    def closest_gamma(self, p) -> float:
        """γ of the path point closest to the NED point ``p`` (m)."""
        n = max(400, 16 * int(self._table[PATH.nseg]))
        return float(path_closest_gamma(self._table, np.asarray(p, dtype=float), n))

    @property
    def length(self) -> float:
        """Length in metres of one lap (closed) or of the whole path (open): Gauss–Legendre of ‖p'‖."""
        nseg = int(self._table[PATH.nseg])
        breaks = self._table[PATH.size:PATH.size + nseg + 1]
        x, w = np.polynomial.legendre.leggauss(8)
        total = 0.0
        for a, b in zip(breaks[:-1], breaks[1:]):
            gs = 0.5 * (b - a) * x + 0.5 * (a + b)
            total += 0.5 * (b - a) * float(np.dot(w, self.speed_norm(gs)))
        return total


def _as_point(value, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.size != 3 or not np.all(np.isfinite(arr)):
        raise UserError(f"{name}: expected 3 finite numbers (x, y, z in metres, NED)")
    return arr


class Circle(Path):
    """Horizontal circle at the NED point ``center`` (z = −altitude), γ = arc length in metres.

    ``clockwise=True`` turns from North toward East (clockwise seen from above). ``phase`` (rad) is the
    angle, from North toward East, of the start point γ = 0 seen from the centre.
    """

    def __init__(self, center=(0.0, 0.0, -1.0), radius: float = 1.5, clockwise: bool = True,
                 phase: float = 0.0):
        c = _as_point(center, "center")
        if not (radius > 0.0 and math.isfinite(radius)):
            raise UserError("radius: must be a positive number of metres")
        if not math.isfinite(phase):
            raise UserError("phase: must be finite")
        self.center = c
        self.radius = float(radius)
        self.clockwise = bool(clockwise)
        self.phase = float(phase)
        t = np.zeros(PATH.size + CIRCLE.size)
        t[PATH.kind] = KIND_CIRCLE
        t[PATH.closed] = 1.0
        t[PATH.g0] = 0.0
        t[PATH.g1] = 2.0 * math.pi * self.radius
        t[PATH.nseg] = 1.0
        t[PATH.size + CIRCLE.centre:PATH.size + CIRCLE.centre + 3] = c
        t[PATH.size + CIRCLE.radius] = self.radius
        t[PATH.size + CIRCLE.direction] = 1.0 if self.clockwise else -1.0
        t[PATH.size + CIRCLE.phase] = self.phase
        self._table = t

    def closest_gamma(self, p) -> float:
        p = np.asarray(p, dtype=float)
        dx, dy = p[0] - self.center[0], p[1] - self.center[1]
        if dx * dx + dy * dy < 1e-24:
            return 0.0
        theta = math.atan2(dy, dx)
        sign = 1.0 if self.clockwise else -1.0
        return float(((theta - self.phase) * sign * self.radius) % (2.0 * math.pi * self.radius))

    @property
    def length(self) -> float:
        return 2.0 * math.pi * self.radius


def _ppoly_table(breaks: np.ndarray, coeffs: np.ndarray, closed: bool) -> np.ndarray:
    """Pack breakpoints (nseg+1,) and coefficients (nseg, 3, 6) into a KIND_PPOLY table."""
    nseg = coeffs.shape[0]
    t = np.empty(PATH.size + nseg + 1 + nseg * 3 * PPOLY_NCOEF)
    t[PATH.kind] = KIND_PPOLY
    t[PATH.closed] = 1.0 if closed else 0.0
    t[PATH.g0] = breaks[0]
    t[PATH.g1] = breaks[-1]
    t[PATH.nseg] = nseg
    t[PATH.size:PATH.size + nseg + 1] = breaks
    t[PATH.size + nseg + 1:] = coeffs.reshape(-1)
    return t


def _ppoly_from_bspline(spl: BSpline, a: float, b: float):
    """Taylor coefficients of a (vector) B-spline of degree ≤ 5 on each knot span inside [a, b]."""
    k = spl.k
    knots = np.unique(spl.t)
    breaks = knots[(knots >= a - 1e-12) & (knots <= b + 1e-12)]
    nseg = breaks.size - 1
    coeffs = np.zeros((nseg, 3, PPOLY_NCOEF))
    left = breaks[:-1]
    mid = 0.5 * (breaks[:-1] + breaks[1:])
    for r in range(k + 1):
        # derivatives below the degree are continuous at the knots; the top one is constant per span
        x = left if r < k else mid
        coeffs[:, :, r] = spl(x, nu=r) / math.factorial(r)
    return breaks, coeffs


class Polyline(Path):
    """Piecewise-linear open path through ``waypoints`` (N, 3) NED metres; γ = arc length.

    Only C⁰: p' jumps at the vertices and higher derivatives are zero. Good for PID and ground robots;
    the backstepping controller needs a C⁴ path (use ``SplinePath``).
    """

    def __init__(self, waypoints):
        w = np.asarray(waypoints, dtype=float)
        if w.ndim != 2 or w.shape[1] != 3 or w.shape[0] < 2 or not np.all(np.isfinite(w)):
            raise UserError("waypoints: expected an (N, 3) array of finite NED metres with N >= 2")
        seg = np.diff(w, axis=0)
        lengths = np.linalg.norm(seg, axis=1)
        if np.any(lengths < 1e-9):
            raise UserError("waypoints: consecutive waypoints must differ")
        breaks = np.concatenate([[0.0], np.cumsum(lengths)])
        coeffs = np.zeros((seg.shape[0], 3, PPOLY_NCOEF))
        coeffs[:, :, 0] = w[:-1]
        coeffs[:, :, 1] = seg / lengths[:, None]
        self.waypoints = w
        self._table = _ppoly_table(breaks, coeffs, closed=False)

    @property
    def length(self) -> float:
        return float(self._table[PATH.g1] - self._table[PATH.g0])


class SmoothSquare(Path):
    """Square with C⁴ rounded corners: a periodic quintic B-spline (MATH_SPEC §3.8). Closed.

    ``side`` (m) edge length, ``center`` (x, y) NED metres, ``z`` NED (−altitude). Every edge of the
    control polygon is a row of equally spaced collinear points, so the spline is exactly straight on
    each edge away from the corners. Two corner shapes:

    * ``corner_radius`` (m), RECOMMENDED: the control polygon follows a circular fillet of that radius
      (≥ 4 spans per quarter arc), so the corner curvature is close to 1/corner_radius (a few % tighter,
      from the B-spline's averaging) and rises smoothly (C⁴) from 0 on the edges. Straight within
      ``straight_margin`` = corner_radius + 2 h of each corner.
    * ``corner_blend`` (m), the default (0.5) when neither is given: the control polygon keeps the sharp
      corner; the spline leaves the edge ``corner_blend`` before the corner and cuts it. This corner is
      tight: its smallest radius of curvature is ``CORNER_RADIUS_PER_BLEND`` = 3/(8√2) ≈ 0.265 times
      corner_blend (0.13 m for the default), i.e. a lateral acceleration v²/(0.265 corner_blend) at speed
      v. ``corner_blend`` is rounded so that h = corner_blend/2 divides the side (≥ 5 spans per edge).

    ``spacing`` (m) is the control-point spacing h of the fillet mode (default min(side/20, π r/12)).
    γ is the spline parameter in metres with knot spacing h: on the straight parts ‖p'‖ = 1 exactly
    (γ = arc length there); in the corners ‖p'‖ differs from 1 (down to 1/√2 with corner_blend,
    within a few % with corner_radius). γ = 0 lies on the first edge (North-going, west side, for
    ``clockwise=True``), two control spacings past the end of the south-west corner.
    """

    def __init__(self, side: float = 3.0, center=(0.0, 0.0), z: float = -1.0,
                 corner_blend: float | None = None, clockwise: bool = True,
                 corner_radius: float | None = None, spacing: float | None = None):
        if not (side > 0.0 and math.isfinite(side)):
            raise UserError("side: must be a positive number of metres")
        if corner_blend is not None and corner_radius is not None:
            raise UserError("corner_radius: give either corner_blend or corner_radius, not both")
        c = np.asarray(center, dtype=float).reshape(-1)
        if c.size != 2 or not np.all(np.isfinite(c)) or not math.isfinite(z):
            raise UserError("center: expected (x, y) finite NED metres and a finite z")
        half = 0.5 * side
        corners = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])  # SW NW NE SE
        if not clockwise:
            corners = corners[[0, 3, 2, 1]]
        if corner_radius is not None:
            pts, h = self._fillet_polygon(corners, side, corner_radius, spacing)
            self.corner_radius = float(corner_radius)
            self.corner_blend = None
            self.straight_margin = self.corner_radius + 2.0 * h
        else:
            if corner_blend is None:
                corner_blend = 0.5
            if not (corner_blend > 0.0 and math.isfinite(corner_blend)):
                raise UserError("corner_blend: must be a positive number of metres")
            if corner_blend > 0.4 * side:
                raise UserError("corner_blend: must be at most 0.4 * side so that the edges keep a straight part")
            spans = max(5, int(round(side / (0.5 * corner_blend))))  # control spacings per edge
            h = side / spans
            pts = []
            for i in range(4):
                a, b = corners[i], corners[(i + 1) % 4]
                for j in range(spans):
                    pts.append(a + (b - a) * j / spans)
            self.corner_blend = 2.0 * h
            self.corner_radius = CORNER_RADIUS_PER_BLEND * self.corner_blend
            self.straight_margin = self.corner_blend
        ctrl = np.zeros((len(pts), 3))
        ctrl[:, :2] = np.asarray(pts) + c
        ctrl[:, 2] = z
        n = ctrl.shape[0]
        k = PPOLY_DEGREE
        ext = np.vstack([ctrl, ctrl[:k]])  # periodic: repeat the first k control points
        knots = (np.arange(n + k + k + 1) - k) * h
        spl = BSpline(knots, ext, k, extrapolate=False)
        breaks, coeffs = _ppoly_from_bspline(spl, 0.0, n * h)
        self.side = float(side)
        self.spacing = h
        self.control_points = ctrl
        self.center = np.array([c[0], c[1], z])
        self._table = _ppoly_table(breaks, coeffs, closed=True)

    @staticmethod
    def _fillet_polygon(corners, side, radius, spacing):
        """Control points along the straight parts and the quarter-circle fillets, spacing ≈ h."""
        if not (radius > 0.0 and math.isfinite(radius)):
            raise UserError("corner_radius: must be a positive number of metres")
        straight = side - 2.0 * radius
        arc = 0.5 * math.pi * radius
        target = spacing if spacing is not None else min(side / 20.0, arc / 6.0)
        if not (target > 0.0 and math.isfinite(target)):
            raise UserError("spacing: must be a positive number of metres")
        if straight < 5.0 * target:
            raise UserError("corner_radius: too large for the side; the edges need a straight part of "
                            "at least 5 control spacings (side - 2 corner_radius >= 5 spacing)")
        n_s = max(5, int(math.ceil(straight / target)))
        h = straight / n_s
        n_a = max(4, int(round(arc / h)))
        pts = []
        for i in range(4):
            a, b = corners[i], corners[(i + 1) % 4]
            d_in = (b - a) / side
            d_out = (corners[(i + 2) % 4] - b) / side
            start = a + radius * d_in
            for j in range(n_s):
                pts.append(start + d_in * h * j)
            centre = b - radius * d_in + radius * d_out
            for j in range(n_a):
                phi = 0.5 * math.pi * j / n_a
                pts.append(centre + radius * (-math.cos(phi) * d_out + math.sin(phi) * d_in))
        return pts, h


class SplinePath(Path):
    """C⁴ quintic spline interpolating ``waypoints`` (N, 3) NED metres, γ = cumulative chord length.

    Open (default): natural end conditions p''' = p'''' = 0 at both ends. ``closed=True``: periodic
    through the waypoints and back to the first. ‖p'‖ ≈ 1 but not exactly (chord-length parameter).
    """

    def __init__(self, waypoints, closed: bool = False):
        w = np.asarray(waypoints, dtype=float)
        if w.ndim != 2 or w.shape[1] != 3 or not np.all(np.isfinite(w)):
            raise UserError("waypoints: expected an (N, 3) array of finite NED metres")
        if closed:
            if w.shape[0] < 3:
                raise UserError("waypoints: a closed spline needs at least 3 waypoints")
            w = np.vstack([w, w[:1]])
        elif w.shape[0] < 2:
            raise UserError("waypoints: an open spline needs at least 2 waypoints")
        chords = np.linalg.norm(np.diff(w, axis=0), axis=1)
        if np.any(chords < 1e-9):
            raise UserError("waypoints: consecutive waypoints must differ")
        s = np.concatenate([[0.0], np.cumsum(chords)])
        if closed:
            if w.shape[0] < 7:
                # a periodic quintic needs more sites than its degree: insert chord midpoints
                mids = 0.5 * (w[:-1] + w[1:])
                dense = np.empty((2 * (w.shape[0] - 1) + 1, 3))
                dense[0::2] = w
                dense[1::2] = mids
                w = dense
                s_dense = np.empty(dense.shape[0])
                s_dense[0::2] = s
                s_dense[1::2] = 0.5 * (s[:-1] + s[1:])
                s = s_dense
            spl = make_interp_spline(s, w, k=PPOLY_DEGREE, bc_type="periodic")
        else:
            end = [(3, np.zeros(3)), (4, np.zeros(3))]
            spl = make_interp_spline(s, w, k=PPOLY_DEGREE, bc_type=(end, end))
        breaks, coeffs = _ppoly_from_bspline(spl, s[0], s[-1])
        self.waypoints = np.asarray(waypoints, dtype=float)
        self._table = _ppoly_table(breaks, coeffs, closed=closed)
