"""Compiled evaluation of path tables: p_d(γ) and its derivatives to 4th order in γ (MATH_SPEC §3.2, §3.8).

The tables are built by ``swarmgnc.guidance.paths`` (``Path.to_array()``); this module only reads them, so
that controllers (which may import ``core`` only) can follow a path. There are two table kinds:

* ``KIND_CIRCLE``: an analytic horizontal circle, γ = arc length (m), ‖p'‖ = 1.
* ``KIND_PPOLY``: a piecewise degree-5 polynomial in the local variable ``u = γ − b_i`` on each
  segment ``[b_i, b_{i+1})``; a binary search finds the segment.

Closed paths wrap γ into ``[γ0, γ1)``; open paths clamp γ to ``[γ0, γ1]`` and, outside that range,
return the end point with zero derivatives (the reference stops there).

Table layout (``PATH`` for the header, ``CIRCLE`` for a circle's data)::

    [kind, closed, γ0, γ1, nseg, data...]
    circle data : centre x, y, z (m, NED), radius (m), direction (+1 clockwise seen from above,
                  i.e. from North toward East), phase (rad, angle of the start point from North)
    ppoly data  : breakpoints b_0..b_nseg (nseg+1 values), then coefficients c[i, axis, k]
                  (nseg x 3 x 6, row-major), p_axis(γ) = Σ_k c[i, axis, k] u^k
"""

import math

import numpy as np

from swarmgnc.core.jit import njit
from swarmgnc.core.layout import XYZ, Layout

KIND_CIRCLE = 0
KIND_PPOLY = 1

PATH = Layout("path_table_header", kind=1, closed=1, g0=1, g1=1, nseg=1)
"""The table's header; the kind's data follow it (from ``PATH.size``)."""
CIRCLE = Layout("circle_data", centre=XYZ, radius=1, direction=1, phase=1)

PPOLY_DEGREE = 5

PPOLY_NCOEF = PPOLY_DEGREE + 1


# ---------------------------------------------------------------------------------------------
# compiled evaluation


@njit
def _find_segment(table, nseg, g):
    """Index i of the segment with b_i <= g < b_{i+1} (binary search; g already inside the range)."""
    lo = 0
    hi = nseg - 1
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if table[PATH.size + mid] <= g:
            lo = mid
        else:
            hi = mid - 1
    return lo


@njit
def path_jet(table, gamma, out):
    """Fill ``out`` (5, 3) with rows p, p', p'', p''', p'''' of the path at ``gamma`` (m, NED, per γ).

    Closed paths wrap γ; open paths clamp it and return zero derivatives beyond either end.
    """
    g0 = table[PATH.g0]
    g1 = table[PATH.g1]
    closed = table[PATH.closed] > 0.5
    outside = False
    g = gamma
    if closed:
        period = g1 - g0
        g = g0 + (gamma - g0) % period
        if g >= g1:  # rounding of the modulo
            g = g0
    elif gamma <= g0:
        g = g0
        outside = gamma < g0
    elif gamma >= g1:
        g = g1
        outside = gamma > g1

    if table[PATH.kind] < 0.5:
        d = PATH.size
        radius = table[d + CIRCLE.radius]
        w = table[d + CIRCLE.direction] / radius  # dθ/dγ
        theta = table[d + CIRCLE.phase] + w * (g - g0)
        scale = radius
        for k in range(5):
            # k-th derivative of r [cos θ, sin θ] is r w^k [cos(θ + kπ/2), sin(θ + kπ/2)]
            a = theta + 0.5 * np.pi * k
            out[k, 0] = scale * np.cos(a)
            out[k, 1] = scale * np.sin(a)
            out[k, 2] = 0.0
            scale *= w
        out[0, 0] += table[d + CIRCLE.centre]
        out[0, 1] += table[d + CIRCLE.centre + 1]
        out[0, 2] += table[d + CIRCLE.centre + 2]
    else:
        nseg = int(table[PATH.nseg])
        i = _find_segment(table, nseg, g)
        u = g - table[PATH.size + i]
        base = PATH.size + nseg + 1 + i * 3 * PPOLY_NCOEF
        for axis in range(3):
            c0 = base + axis * PPOLY_NCOEF
            for r in range(5):
                # Horner on the r-th derivative: Σ_{k>=r} k!/(k-r)! c_k u^(k-r)
                acc = 0.0
                for k in range(PPOLY_DEGREE, r - 1, -1):
                    fall = 1.0
                    for j in range(r):
                        fall *= k - j
                    acc = acc * u + fall * table[c0 + k]
                out[r, axis] = acc
    if outside:
        for r in range(1, 5):
            for axis in range(3):
                out[r, axis] = 0.0


@njit
def path_closest_gamma(table, p, n_samples):
    """γ of the path point closest to ``p`` (m, NED): a grid search then Newton refinement."""
    g0 = table[PATH.g0]
    g1 = table[PATH.g1]
    jet = np.empty((5, 3))
    best_g = g0
    best_d = np.inf
    for s in range(n_samples + 1):
        g = g0 + (g1 - g0) * s / n_samples
        path_jet(table, g, jet)
        d = 0.0
        for a in range(3):
            d += (jet[0, a] - p[a]) ** 2
        if d < best_d:
            best_d = d
            best_g = g
    # Newton on f(γ) = p'·(p_d − p), f' = p''·(p_d − p) + ‖p'‖², with a step limit of one grid cell
    cell = (g1 - g0) / n_samples
    g = best_g
    closed = table[PATH.closed] > 0.5
    for _ in range(20):
        path_jet(table, g, jet)
        f = 0.0
        fp = 0.0
        for a in range(3):
            e = jet[0, a] - p[a]
            f += jet[1, a] * e
            fp += jet[2, a] * e + jet[1, a] * jet[1, a]
        if fp <= 1e-12:
            break
        step = -f / fp
        if step > cell:
            step = cell
        elif step < -cell:
            step = -cell
        g += step
        if not closed:
            g = min(max(g, g0), g1)
        if abs(step) < 1e-12 * max(1.0, abs(g1 - g0)):
            break
    if closed:
        g = g0 + (g - g0) % (g1 - g0)
    return g
