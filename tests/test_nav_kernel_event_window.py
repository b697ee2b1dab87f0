"""The estimators skip the sensor kernels on steps before the next sensor event (``*_NEXT_EVENT``): the
estimates, the sensor outputs and the filter states must be exactly those of calling every kernel on
every step (forced here by clearing the window before each step), also when the caller skips steps."""

import numpy as np
import pytest

from swarmgnc.sensors.gnss import GnssParams
from swarmgnc.sim import estimated_state as es

G = 9.80665
PHYSICS = 1000.0


def quad_truth(n):
    """Rest for 3.5 s, then a level turn at 2 m/s."""
    t = np.arange(n) / PHYSICS
    rate = np.where(t > 3.5, 0.2, 0.0)
    psi = np.cumsum(rate) / PHYSICS
    speed = np.where(t > 3.5, 2.0, 0.0)
    P = np.column_stack([np.cumsum(speed * np.cos(psi)) / PHYSICS, np.cumsum(speed * np.sin(psi)) / PHYSICS,
                         np.full(n, -5.0)])
    V = np.column_stack([speed * np.cos(psi), speed * np.sin(psi), np.zeros(n)])
    Q = np.column_stack([np.cos(psi / 2), np.zeros(n), np.zeros(n), np.sin(psi / 2)])
    W = np.column_stack([np.zeros(n), np.zeros(n), rate])
    F = np.tile([0.0, 0.0, -G], (n, 1))
    F[:, 1] = speed * rate
    return P, V, Q, W, F


def ground_truth(n):
    t = np.arange(n) / PHYSICS
    v = np.where(t > 2.0, 1.0, 0.0)
    omega = np.where(t > 2.0, 0.4 * np.sin(0.7 * t), 0.0)
    psi = 0.3 + np.cumsum(omega) / PHYSICS
    return np.column_stack([np.cumsum(v * np.cos(psi)) / PHYSICS, np.cumsum(v * np.sin(psi)) / PHYSICS, psi, v, omega,
                            (v - 0.15 * omega) / 0.05, (v + 0.15 * omega) / 0.05])


def gnss_with_dropout():
    return GnssParams(dropout_windows=[(4.5, 5.5)], outlier_probability=0.05)


@pytest.mark.parametrize("steps", ["every", "gaps"])
def test_quad_event_window_is_exact(steps):
    n = 6500
    P, V, Q, W, F = quad_truth(n)
    ks = np.arange(n) if steps == "every" else np.sort(np.random.default_rng(1).choice(n, n // 2, replace=False))
    cfg = es.QuadEstimatorConfig(gnss=gnss_with_dropout())
    fast = es.QuadEstimator(cfg, PHYSICS, seed=4)
    full = es.QuadEstimator(cfg, PHYSICS, seed=4)
    window_skips = 0
    for k in ks:
        args = (int(k), k / PHYSICS, P[k], V[k], Q[k], W[k], F[k])
        if fast.st[es.QS.nav_est + es.ES.last_step] < k < fast.st[es.QS.nav_est + es.ES.next_event]:
            window_skips += 1
        fast.step(*args)
        full.st[es.QS.nav_est + es.ES.next_event] = 0.0  # no window: every kernel runs
        full.step(*args)
        np.testing.assert_array_equal(fast.out, full.out, err_msg=f"step {k}")
    n_est = es.QS.nav_est + es.ES.last_step  # the window's own slots differ by construction
    np.testing.assert_array_equal(fast.st[:n_est], full.st[:n_est])
    np.testing.assert_array_equal(fast.hist, full.hist)
    np.testing.assert_array_equal(fast.streams, full.streams)
    assert fast.out[es.EST.valid] == 1.0
    assert window_skips > (0.5 if steps == "every" else 0.1) * len(ks)


@pytest.mark.parametrize("steps", ["every", "gaps"])
def test_ground_event_window_is_exact(steps):
    n = 6500
    X = ground_truth(n)
    ks = np.arange(n) if steps == "every" else np.sort(np.random.default_rng(2).choice(n, n // 2, replace=False))
    cfg = es.GroundEstimatorConfig(gnss=gnss_with_dropout())
    fast = es.GroundEstimator(cfg, PHYSICS, seed=4)
    full = es.GroundEstimator(cfg, PHYSICS, seed=4)
    window_skips = 0
    for k in ks:
        if fast.st[es.GS.nav_est + es.GE.last_step] < k < fast.st[es.GS.nav_est + es.GE.next_event]:
            window_skips += 1
        fast.step(int(k), k / PHYSICS, *X[k])
        full.st[es.GS.nav_est + es.GE.next_event] = 0.0
        full.step(int(k), k / PHYSICS, *X[k])
        np.testing.assert_array_equal(fast.out, full.out, err_msg=f"step {k}")
    n_est = es.GS.nav_est + es.GE.last_step
    np.testing.assert_array_equal(fast.st[:n_est], full.st[:n_est])
    np.testing.assert_array_equal(fast.streams, full.streams)
    assert fast.out[es.EST.valid] == 1.0
    assert window_skips > (0.5 if steps == "every" else 0.1) * len(ks)
