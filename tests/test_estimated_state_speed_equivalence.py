"""quad_estimate_step skips the estimate write on steps where no sample reaches the filters: check that
the skipped steps leave exactly what a full write from the state would give."""

import math

import numpy as np

from swarmgnc.sensors.gnss import GnssParams
from swarmgnc.sim import estimated_state as es

G = 9.80665
PHYSICS = 1000.0


def level_flight(n):
    """Rest for 2 s, then level flight north at 2 m/s (yaw 0): p, v, q, ω_body, f_body rows."""
    t = np.arange(n) / PHYSICS
    speed = np.where(t > 2.0, 2.0, 0.0)
    P = np.zeros((n, 3))
    P[:, 0] = np.cumsum(speed) / PHYSICS
    P[:, 2] = -5.0
    V = np.zeros((n, 3))
    V[:, 0] = speed
    Q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    W = np.zeros((n, 3))
    F = np.tile([0.0, 0.0, -G], (n, 1))
    return P, V, Q, W, F


def test_skipped_steps_hold_the_full_estimate():
    cfg = es.QuadEstimatorConfig(gnss=GnssParams(dropout_windows=[(4.0, 5.0)], outlier_probability=0.05))
    est = es.QuadEstimator(cfg, PHYSICS, seed=5)
    n = 6000
    P, V, Q, W, F = level_flight(n)
    full = np.empty(es.EST.size)
    skipped = 0
    for k in range(n):
        t = k / PHYSICS
        est.step(k, t, P[k], V[k], Q[k], W[k], F[k])
        full[:] = est.out
        es.qnav._write_quad_out(t, est.st[es.QS.nav:es.QS.size], full)
        np.testing.assert_array_equal(est.out, full, err_msg=f"step {k}")
        if est.st[es.QS.imu_out + es.imu.OUT.new] == 0.0 and est.out[es.EST.valid] > 0.0:
            skipped += 1
    assert est.out[es.EST.valid] == 1.0
    assert skipped > 0.6 * n  # most steps took the short path
    assert abs(est.out[es.EST.v] - 2.0) < 0.3  # and the estimate is a real one
    assert 0.0 <= est.out[es.EST.t_since_fix] < 0.5


def test_first_call_off_a_sample_step_writes_the_estimate():
    est = es.QuadEstimator(es.QuadEstimatorConfig(), PHYSICS)
    est.step(1, 0.001, [0.0, 0.0, -1.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, -G])
    assert est.out[es.EST.valid] == 0.0
    assert est.out[es.EST.degraded] == 1.0  # written (the initial array has 0)
    assert math.isinf(est.out[es.EST.t_since_fix])
