"""The shortcuts of PotentialFieldGuidance.step's kernels give exactly what the plain way gives: the grid
neighbour search the pairs of the k-d tree search, and the mirrored pair forces (robots with the same
parameters) the forces computed from each robot's side."""

import numpy as np
import pytest

from swarmgnc.guidance import potential_field as pf


def _guidance(n, rng, exclude=(), mixed_params=True):
    kinds = [True if i % 5 == 4 else False for i in range(n)]
    variants = [pf.PotentialFieldParams(eta=1.0, rho_0=2.5),
                pf.PotentialFieldParams(rho_0=1.5, z_scale=0.5, a_max=1.0)] if mixed_params else \
        [pf.PotentialFieldParams(eta=1.0, rho_0=2.5)]
    params = [variants[i % len(variants)] for i in range(n)]
    return pf.PotentialFieldGuidance(params, kinds, rng.uniform(0.1, 0.4, n), exclude_pairs=exclude)


def _grid_pairs(g, p, speeds):
    return pf._grid_pairs(p, g._s_min, speeds, g._reach_base, g._reach_a_max, g._radius_max, g._excluded_keys)


LAYOUTS = {
    # scattered in a volume, a flat sheet, a dense cluster with coincident robots, a line far from the origin
    "volume": lambda rng, n: rng.uniform(-20.0, 20.0, (n, 3)),
    "sheet": lambda rng, n: np.column_stack([rng.uniform(0, 60, n), rng.uniform(0, 60, n), np.full(n, -10.0)]),
    "cluster": lambda rng, n: np.repeat(rng.normal(0.0, 0.8, (n // 2, 3)), 2, axis=0),
    "far line": lambda rng, n: np.column_stack([1e6 + rng.uniform(0, 100, n), np.full(n, -3e5), rng.normal(0, 1, n)]),
}


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_grid_search_finds_the_pairs_of_the_tree_search(layout):
    rng = np.random.default_rng(3)
    n = 300
    exclude = [(0, 1), (5, 2), (10, 11), (40, 200)]
    g = _guidance(n, rng, exclude)
    for trial in range(4):
        p = LAYOUTS[layout](rng, n)
        speeds = rng.uniform(0.0, 3.0 * trial, n)
        pairs, fits = _grid_pairs(g, p, speeds)
        assert fits
        want = g._tree_pairs(p, speeds)
        assert pairs.dtype == np.int64 and pairs.shape[1] == 2
        np.testing.assert_array_equal(pairs, want)
        np.testing.assert_array_equal(g._robot_pairs(p, speeds), want)
        if layout != "far line":
            assert len(want) > 20  # the layouts do have neighbours
        assert not any((a, b) in g._excluded for a, b in pairs.tolist())


def test_team_spread_too_wide_for_the_grid_falls_back_to_the_tree():
    rng = np.random.default_rng(4)
    g = _guidance(6, rng)
    p = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, -1.0], [1e14, 0.0, -1.0], [1e14, 0.5, -1.0],
                  [0.0, 3e13, -1.0], [50.0, 0.0, -1.0]])
    speeds = np.zeros(6)
    _, fits = _grid_pairs(g, p, speeds)
    assert not fits
    np.testing.assert_array_equal(g._robot_pairs(p, speeds), [[0, 1], [2, 3]])


def _repulsion(g, p, v, pairs, param_group):
    n = len(p)
    f_rep, flags, min_clear = np.empty((n, 3)), np.empty((2, n), dtype=bool), np.empty(n)
    count = pf._accumulate_repulsion(p, v, g._prm, g._radii, g._planar, param_group, pairs, g._no_pairs,
                                     g._no_vectors, g._no_vectors, g._no_scalars, g._no_scalars, g._no_rows,
                                     g._no_vectors, g._no_vectors, g._no_scalars, f_rep, flags[0], flags[1], min_clear)
    return f_rep, flags, min_clear, count


@pytest.mark.parametrize("mixed_params", [False, True])
def test_mirrored_pair_forces_equal_the_forces_from_each_side_bit_for_bit(mixed_params):
    rng = np.random.default_rng(5)
    n = 120
    g = _guidance(n, rng, mixed_params=mixed_params)
    assert len(np.unique(g._param_group)) == (2 if mixed_params else 1)
    each_alone = np.arange(n, dtype=np.int64)  # no two robots share a group: both sides computed
    for trial in range(5):
        p = rng.uniform(-4.0, 4.0, (n, 3))
        p[1] = p[0]  # coincident centres: no direction, not mirrored
        p[g.planar, 2] = 0.0
        v = rng.normal(0.0, 1.0 + trial, (n, 3))
        v[g.planar, 2] = 0.0
        pairs = g._robot_pairs(p, np.linalg.norm(v, axis=1))
        fast = _repulsion(g, p, v, pairs, g._param_group)
        plain = _repulsion(g, p, v, pairs, each_alone)
        for a, b in zip(fast, plain):
            np.testing.assert_array_equal(a, b)
        f_rep, flags, _, count = fast
        assert count == 2 * len(pairs) and flags[0].sum() > 10 and flags[1].sum() > 0
        assert np.abs(f_rep).max() > 0.1
