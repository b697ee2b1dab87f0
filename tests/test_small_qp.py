"""The H = I dual active-set projection (guidance.small_qp) against quadprog, KKT and infeasibility."""

import numpy as np
import pytest

from swarmgnc.core.errors import UserError
from swarmgnc.guidance import small_qp
from swarmgnc.guidance.small_qp import INFEASIBLE, MAXITER, OPTIMAL, solve_qp

quadprog = pytest.importorskip("quadprog")


def _instance(rng, t, feasible):
    n = int(rng.choice([3, 4]))
    m = int(rng.integers(1, 41))
    A = rng.normal(size=(m, n))
    if t % 3 == 0 and m > 3:
        # near-parallel rows: the degenerate case an active-set method gets wrong first
        A[1:m // 2] = A[0] + 1e-7 * rng.normal(size=(m // 2 - 1, n))
    x_in = rng.normal(size=n)
    slack = rng.uniform(0.0, 1.0, m) if feasible else rng.normal(0.0, 1.0, m)
    if feasible and t % 4 == 0:
        slack[: m // 3] = 0.0           # rows through one point: several active at once
    b = A @ x_in + slack
    x0 = 3.0 * rng.normal(size=n)
    return x0, A, b


def _reference(x0, A, b):
    n = x0.shape[0]
    try:
        return quadprog.solve_qp(np.eye(n), x0, -A.T, -b, 0)[0]
    except ValueError:
        return None


def test_agrees_with_quadprog_on_2000_feasible_instances():
    rng = np.random.default_rng(1)
    worst = 0.0
    iters = []
    refused = 0
    for t in range(2000):
        x0, A, b = _instance(rng, t, True)
        ref = _reference(x0, A, b)
        x, status, lam, it = solve_qp(x0, A, b)
        assert status == OPTIMAL, t
        if ref is None:
            # quadprog gives up on a few feasible, highly degenerate instances: the KKT checks below decide
            refused += 1
        else:
            worst = max(worst, float(np.max(np.abs(x - ref))))
        iters.append(it)
        # KKT: stationarity, primal and dual feasibility, complementarity
        assert np.max(np.abs(x - x0 + A.T @ lam)) < 1e-8
        assert np.max(A @ x - b) < 1e-8
        assert np.min(lam) >= 0.0
        assert np.max(np.abs(lam * (A @ x - b))) < 1e-8
    assert worst < 1e-8
    assert refused < 60
    assert max(iters) < small_qp.DEFAULT_MAX_ITER


def test_infeasible_instances_are_detected():
    rng = np.random.default_rng(2)
    n_inf = 0
    for t in range(1500):
        x0, A, b = _instance(rng, t, False)
        ref = _reference(x0, A, b)
        x, status, _, _ = solve_qp(x0, A, b)
        if ref is None:
            n_inf += 1
            assert status in (INFEASIBLE, MAXITER), t
        else:
            assert status == OPTIMAL, t
            assert np.max(np.abs(x - ref)) < 1e-8
    assert n_inf > 200


def test_simple_cases_by_hand():
    x, st, lam, _ = solve_qp([2.0, 0.0, 0.0], [[1.0, 0.0, 0.0]], [1.0])
    assert st == OPTIMAL and np.allclose(x, [1.0, 0.0, 0.0]) and np.isclose(lam[0], 1.0)
    # x ≤ 0 and −x ≤ −1: empty
    _, st, _, _ = solve_qp([0.0, 0.0, 0.0], [[1.0, 0, 0], [-1.0, 0, 0]], [0.0, -1.0])
    assert st == INFEASIBLE
    # no rows, or all satisfied: x0 back unchanged
    x, st, _, _ = solve_qp([0.3, -0.2, 0.1], np.zeros((0, 3)), np.zeros(0))
    assert st == OPTIMAL and np.array_equal(x, [0.3, -0.2, 0.1])
    with pytest.raises(UserError):
        solve_qp([np.nan, 0.0, 0.0], [[1.0, 0, 0]], [1.0])


def test_plain_python_path_matches():
    """The same kernel as plain Python (what NUMBA_DISABLE_JIT=1 runs)."""
    rng = np.random.default_rng(3)
    kernel = getattr(small_qp.qp_project, "py_func", small_qp.qp_project)
    for t in range(30):
        x0, A, b = _instance(rng, t, t % 4 != 0)
        n, m = x0.shape[0], A.shape[0]
        x = np.empty(n)
        lam = np.zeros(m)
        status, _ = kernel(x0, A, b, m, 1e-9, 50, x, lam, np.zeros(n + 1, np.int64), np.zeros((n + 1, 2 * n + 4)))
        ref = _reference(x0, A, b)
        if ref is None:
            assert status != OPTIMAL
        else:
            assert status == OPTIMAL
            assert np.max(np.abs(x - ref)) < 1e-8
