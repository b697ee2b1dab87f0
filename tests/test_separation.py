"""Robot–robot clearances from the grid search equal the all-pairs answer, whatever the team's shape."""

import numpy as np
import pytest

from swarmgnc.sim.separation import clearances, grid_cell_size


def _brute(p, radii, excluded):
    n = len(p)
    d = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=2)
    gap = d - radii[:, None] - radii[None, :]
    np.fill_diagonal(gap, np.inf)
    touch = sorted((int(a), int(b)) for a, b in np.argwhere(np.triu(gap < 0.0, 1)))
    for a, b in excluded:
        gap[a, b] = gap[b, a] = np.inf
    return gap.min(axis=1), touch


def _team(kind, n, g):
    if kind == "dense":  # a crowd with bodies overlapping
        p = g.uniform(0, 3, (n, 3))
    elif kind == "grid":  # the benchmark's sky grid, jittered
        side = int(np.ceil(np.sqrt(n)))
        k = np.arange(n)
        p = np.c_[5.0 * (k // side), 5.0 * (k % side), np.full(n, -10.0)] + g.normal(0, 0.3, (n, 3))
    elif kind == "clusters":  # a few far-apart groups: the grid is mostly empty
        centres = g.uniform(-5000, 5000, (4, 3))
        p = centres[g.integers(0, 4, n)] + g.normal(0, 2.0, (n, 3))
    elif kind == "line":  # strung out along one axis
        p = np.c_[g.uniform(0, 20000, n), np.zeros(n), g.uniform(-0.5, 0.5, n)]
    else:  # stacked vertically: the horizontal grid sees one cell
        p = np.c_[g.normal(0, 0.01, n), g.normal(0, 0.01, n), -np.linspace(0, 50, n)]
    return p


@pytest.mark.parametrize("kind", ["dense", "grid", "clusters", "line", "tower"])
@pytest.mark.parametrize("n", [2, 7, 60, 400])
def test_grid_gaps_and_contacts_equal_all_pairs(kind, n):
    g = np.random.default_rng(n + len(kind))
    p = _team(kind, n, g)
    radii = g.uniform(0.1, 0.4, n)
    excluded = {(int(a), int(b)) for a, b in g.integers(0, n, (n // 5, 2)) if a != b}
    gaps, touch = clearances(p, radii, excluded)
    want_gaps, want_touch = _brute(p, radii, excluded)
    np.testing.assert_allclose(gaps, want_gaps, rtol=0, atol=1e-9)
    assert sorted(touch) == want_touch
    if kind == "dense" and n >= 60:
        assert len(touch) > 16  # more contacts than the first buffer holds: the second pass found them all


def test_a_robot_with_a_blown_up_state_is_left_out():
    p = np.array([[0.0, 0, 0], [0.5, 0, 0], [np.nan, 0, 0], [10.0, 0, 0]])
    radii = np.full(4, 0.3)
    gaps, touch = clearances(p, radii)
    np.testing.assert_allclose(gaps, [-0.1, -0.1, np.inf, 9.5 - 0.6])
    assert touch == [(0, 1)]


def test_the_grid_stays_small_however_the_team_spreads():
    g = np.random.default_rng(3)
    for p in (g.uniform(-1e6, 1e6, (50, 3)), np.zeros((50, 3)), g.uniform(0, 1, (1000, 3))):
        h, nx, ny = grid_cell_size(p, np.full(len(p), 0.2))
        assert nx * ny <= 4 * len(p) + 64 and h >= 0.8


def test_contacts_of_three_bodies_and_a_tracking_pair():
    g = np.random.default_rng(5)
    p = g.uniform(0.0, 12.0, size=(80, 3))
    p[7] = p[3] + [0.2, 0.1, 0.0]  # two bodies in contact (radii 0.3 + 0.3)
    p[50] = p[3] - [0.3, 0.0, 0.1]  # and a third touching the first
    radii = np.full(80, 0.3)
    gaps, touch = clearances(p, radii)
    assert {(3, 7), (3, 50)} <= set(touch)
    # a tracking pair (a drone over its ground robot) is no one's nearest neighbour, but still a contact
    gaps_ex, touch_ex = clearances(p, radii, {(7, 3)})
    assert touch_ex == touch
    assert gaps[7] == pytest.approx(np.hypot(0.2, 0.1) - 0.6) and gaps_ex[7] > gaps[7]
    assert gaps_ex[3] == pytest.approx(np.hypot(0.3, 0.1) - 0.6)  # 3's nearest is now 50
