"""Paths (MATH_SPEC §3.2, §3.8) and the reference model (§6.5)."""

import math

import numpy as np
import pytest

from swarmgnc.core.errors import UserError
from swarmgnc.guidance.paths import (CORNER_RADIUS_PER_BLEND, PATH, Circle, Polyline,
                                     SmoothSquare, SplinePath, path_jet)
from swarmgnc.guidance.reference_model import ReferenceModel, reference_model_jet, reference_model_step

WAYPOINTS = np.array([[0.0, 0.0, -1.0], [2.0, 0.0, -1.0], [2.5, 2.0, -1.5], [0.0, 3.0, -1.2],
                      [-1.0, 1.0, -1.0]])


def all_paths():
    return {
        "circle": Circle(center=(1.0, -2.0, -1.5), radius=1.5, clockwise=True, phase=0.3),
        "circle_ccw": Circle(center=(0.0, 0.0, -1.0), radius=2.0, clockwise=False),
        "square": SmoothSquare(side=3.0, center=(0.5, -0.5), z=-1.2, corner_blend=0.5),
        "square_fillet": SmoothSquare(side=4.0, center=(0.5, -0.5), z=-1.2, corner_radius=0.5),
        "spline_open": SplinePath(WAYPOINTS),
        "spline_closed": SplinePath(WAYPOINTS, closed=True),
        "polyline": Polyline(WAYPOINTS),
    }


def breakpoints(path):
    t = path.to_array()
    n = int(t[PATH.nseg])
    return t[PATH.size:PATH.size + n + 1]


@pytest.mark.parametrize("name", list(all_paths()))
def test_jet_rows_are_derivatives_of_the_lower_rows(name):
    path = all_paths()[name]
    g0, g1 = path.gamma_range
    h = 1e-4
    gammas = np.linspace(g0, g1, 97)[1:-1] + 0.0123
    if name == "polyline":  # only C⁰: stay away from the vertices
        b = breakpoints(path)
        gammas = np.array([g for g in gammas if np.min(np.abs(b - g)) > 2 * h])
    hi = path.jet(gammas + h)
    lo = path.jet(gammas - h)
    mid = path.jet(gammas)
    for r in range(4):
        numeric = (hi[:, r] - lo[:, r]) / (2 * h)
        scale = max(1.0, np.abs(mid[:, r + 1]).max())
        assert np.abs(numeric - mid[:, r + 1]).max() < 1e-5 * scale, f"row {r + 1}"


def test_circle_geometry_and_direction():
    c = Circle(center=(1.0, 2.0, -3.0), radius=1.5, clockwise=True)
    g = np.linspace(0.0, c.period, 50)
    j = c.jet(g)
    assert np.allclose(np.linalg.norm(j[:, 0, :2] - [1.0, 2.0], axis=1), 1.5, atol=1e-12)
    assert np.allclose(j[:, 0, 2], -3.0)
    assert np.allclose(c.speed_norm(g), 1.0, atol=1e-12)
    # phase 0 starts north of the centre; clockwise (seen from above) then heads east
    assert np.allclose(j[0, 0], [2.5, 2.0, -3.0])
    assert np.allclose(j[0, 1], [0.0, 1.0, 0.0], atol=1e-12)
    ccw = Circle(center=(1.0, 2.0, -3.0), radius=1.5, clockwise=False)
    assert np.allclose(ccw.jet(0.0)[1], [0.0, -1.0, 0.0], atol=1e-12)
    assert c.length == pytest.approx(2 * math.pi * 1.5)
    assert c.period == pytest.approx(2 * math.pi * 1.5)


@pytest.mark.parametrize("name", ["circle", "square", "square_fillet", "spline_closed"])
def test_closed_paths_wrap(name):
    path = all_paths()[name]
    for g in (0.37, 2.9):
        assert np.allclose(path.jet(g), path.jet(g + path.period), atol=1e-9)
        assert np.allclose(path.jet(g), path.jet(g - 3 * path.period), atol=1e-9)


def test_open_paths_clamp_and_stop():
    for path in (Polyline(WAYPOINTS), SplinePath(WAYPOINTS)):
        g0, g1 = path.gamma_range
        assert path.period is None
        after = path.jet(g1 + 1.0)
        before = path.jet(g0 - 1.0)
        assert np.allclose(after[0], WAYPOINTS[-1], atol=1e-9)
        assert np.allclose(before[0], WAYPOINTS[0], atol=1e-9)
        assert np.all(after[1:] == 0.0) and np.all(before[1:] == 0.0)


def test_polyline_is_arc_length_and_piecewise_linear():
    pl = Polyline(WAYPOINTS)
    seg = np.linalg.norm(np.diff(WAYPOINTS, axis=0), axis=1)
    assert pl.length == pytest.approx(seg.sum())
    g = np.linspace(0.01, pl.length - 0.01, 40)
    assert np.allclose(pl.speed_norm(g), 1.0)
    assert np.all(pl.jet(g)[:, 2:] == 0.0)
    assert np.allclose(pl.jet(seg[0] + seg[1])[0], WAYPOINTS[2])


def test_spline_interpolates_waypoints():
    for closed in (False, True):
        sp = SplinePath(WAYPOINTS, closed=closed)
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(WAYPOINTS, axis=0), axis=1))])
        assert np.allclose(sp.jet(s[:-1] + 0.0)[:, 0], WAYPOINTS[:-1], atol=1e-9)
        # chord-length parameter: close to unit speed, and a length a bit above the chords
        assert 0.5 < sp.speed_norm(np.linspace(0.1, s[-1] - 0.1, 30)).min()
        assert sp.length > s[-1]


SQUARES = {
    "blend": dict(side=3.0, center=(0.0, 0.0), z=-1.0, corner_blend=0.5),
    "fillet": dict(side=3.0, center=(0.0, 0.0), z=-1.0, corner_radius=0.5),
}


@pytest.mark.parametrize("kind", list(SQUARES))
def test_smooth_square_edges_straight_and_inside(kind):
    sq = SmoothSquare(**SQUARES[kind])
    side = 3.0
    half = side / 2
    margin = sq.straight_margin
    g = np.linspace(0.0, sq.period, 4001)
    j = sq.jet(g)
    p = j[:, 0]
    assert np.all(np.abs(p[:, :2]) <= half + 1e-12)
    assert np.allclose(p[:, 2], -1.0)
    # points farther than `margin` from every corner lie exactly on an edge, with p'' = 0, unit speed
    on_edge = (np.abs(np.abs(p[:, 0]) - half) < 1e-12) | (np.abs(np.abs(p[:, 1]) - half) < 1e-12)
    straight = np.abs(p[:, :2]).min(axis=1) <= half - margin - 1e-9
    assert np.all(on_edge[straight])
    assert np.abs(j[straight, 2]).max() < 1e-9
    assert np.allclose(np.linalg.norm(j[straight, 1], axis=1), 1.0, atol=1e-9)
    # ...and the straight parts are most of the edge: 4 (side - 2 margin) of arc length
    dg = g[1] - g[0]
    assert straight.sum() * dg == pytest.approx(4 * (side - 2 * margin), abs=8 * dg)
    # clockwise seen from above: starts on the west edge heading North
    assert np.allclose(j[0, 1], [1.0, 0.0, 0.0], atol=1e-9)
    assert j[0, 0, 1] == pytest.approx(-half)


def test_smooth_square_blend_length_and_corner_curvature():
    blend = 0.5
    sq = SmoothSquare(side=3.0, corner_blend=blend)
    # corners are cut: the length sits between the chord cut and the sharp square
    assert 4 * (3.0 - 2 * blend) + 4 * blend * math.sqrt(2) < sq.length < 4 * 3.0
    j = sq.jet(np.linspace(0.0, sq.period, 40001))
    curvature = np.abs(np.cross(j[:, 1], j[:, 2])[:, 2]) / np.linalg.norm(j[:, 1], axis=1) ** 3
    assert 1.0 / curvature.max() == pytest.approx(CORNER_RADIUS_PER_BLEND * blend, rel=1e-4)


@pytest.mark.parametrize("radius", [0.2, 0.5, 0.8])
def test_smooth_square_fillet_follows_the_corner_radius(radius):
    sq = SmoothSquare(side=3.0, corner_radius=radius)
    j = sq.jet(np.linspace(0.0, sq.period, 40001))
    speed = np.linalg.norm(j[:, 1], axis=1)
    curvature = np.abs(np.cross(j[:, 1], j[:, 2])[:, 2]) / speed ** 3
    r_min = 1.0 / curvature.max()
    assert 0.97 * radius < r_min <= radius  # the spline averages the fillet polygon slightly inward
    assert np.abs(speed - 1.0).max() < 0.05  # near arc length everywhere
    ideal = 4 * (3.0 - 2 * radius) + 2 * math.pi * radius  # the square with exact circular fillets
    assert sq.length == pytest.approx(ideal, rel=0.01)
    with pytest.raises(UserError, match="corner_radius"):
        SmoothSquare(side=3.0, corner_radius=1.4)


@pytest.mark.parametrize("kind", list(SQUARES))
def test_smooth_square_is_c4_but_not_c5_at_the_joints(kind):
    sq = SmoothSquare(**SQUARES[kind])
    eps = 1e-11
    jumps5 = []
    for b in breakpoints(sq)[1:-1]:
        left = sq.jet(b - eps)
        right = sq.jet(b + eps)
        assert np.abs(left - right).max() < 1e-6, "rows 0..4 continuous"
        # the 5th derivative (per-segment constant) is what may jump
        jumps5.append(np.abs(sq.jet(b + 1e-3)[4] - sq.jet(b - 1e-3)[4]).max() / 2e-3)
    assert max(jumps5) > 1.0  # corners really are quintic blends, not C⁵ curves


def test_closest_gamma_finds_the_foot_point():
    for name, path in all_paths().items():
        g0, g1 = path.gamma_range
        for g_true in np.linspace(g0, g1, 7)[1:-1] + 0.05:
            j = path.jet(g_true)
            t = j[1] / np.linalg.norm(j[1])
            normal = np.cross(t, [0.0, 0.0, 1.0])  # horizontal normal
            normal /= np.linalg.norm(normal)
            p = j[0] + 0.05 * normal
            g = path.closest_gamma(p)
            assert np.linalg.norm(path.jet(g)[0] - j[0]) < 1e-6, name


def test_path_validation():
    with pytest.raises(UserError, match="radius"):
        Circle(radius=-1.0)
    with pytest.raises(UserError, match="corner_blend"):
        SmoothSquare(side=3.0, corner_blend=2.0)
    with pytest.raises(UserError, match="waypoints"):
        Polyline([[0, 0, 0]])
    with pytest.raises(UserError, match="waypoints"):
        SplinePath([[0, 0, 0], [0, 0, 0], [1, 0, 0]])


def test_path_jet_kernel_writes_in_place():
    table = SmoothSquare().to_array()
    out = np.full((5, 3), np.nan)
    path_jet(table, 1.234, out)
    assert np.all(np.isfinite(out))
    assert np.allclose(out, SmoothSquare().jet(1.234))


# ---------------------------------------------------------------- reference model (§6.5)

def test_reference_model_step_response_is_critically_damped_and_exact():
    w, z, dt = 8.0, 1.0, 0.002
    rm = ReferenceModel(omega_f=w, zeta_f=z, p0=(0.0, 0.0, -1.0))
    a_cmd = np.array([1.0, -2.0, 0.5])
    acc = []
    for _ in range(1500):
        rm.step(a_cmd, dt)
        acc.append(rm.state[2].copy())
    acc = np.array(acc)
    t = dt * np.arange(1, 1501)
    exact = a_cmd * (1.0 - (1.0 + w * t) * np.exp(-w * t))[:, None]  # critically damped step
    assert np.abs(acc - exact).max() < 1e-6
    assert np.allclose(rm.state[2], a_cmd, atol=1e-6)  # converges to the command
    assert np.abs(rm.state[3]).max() < 1e-5
    assert np.all(np.abs(acc) <= np.abs(a_cmd) * (1 + 1e-9))  # no overshoot


def test_reference_model_jet_is_consistent():
    state = np.array([[0.1, 0.2, -1.0], [1.0, 0.0, 0.3], [0.2, -0.5, 0.0], [3.0, 1.0, -2.0]])
    a_cmd = np.array([0.5, 1.5, -1.0])
    out = np.empty((5, 3))
    reference_model_jet(state, a_cmd, 8.0, 1.0, out)
    assert np.allclose(out[:4], state)
    h = 1e-5
    fwd = state.copy()
    bwd = state.copy()
    reference_model_step(fwd, a_cmd, 8.0, 1.0, h)
    reference_model_step(bwd, a_cmd, 8.0, 1.0, -h)
    # each row's derivative is the next row; p⁗ (the last) comes from a_cmd
    assert np.allclose((fwd - bwd) / (2 * h), out[1:], rtol=0.0, atol=1e-5)
