"""ground_estimate_step skips the estimate write (and the truth-to-sensor conversions) on steps where no
sample reaches the filters: every step must still leave exactly what a full write from the state gives."""

import math

import numpy as np

from swarmgnc.sensors.gnss import GnssParams
from swarmgnc.sim import estimated_state as es

PHYSICS = 1000.0
R_WHEEL = 0.05
HALF_TRACK = 0.15


def drive(n):
    """At rest for 2 s, then 1 m/s with a slow weave: rows x, y, ψ, v, ω, wheel rates R, L."""
    t = np.arange(n) / PHYSICS
    v = np.where(t > 2.0, 1.0, 0.0)
    omega = np.where(t > 2.0, 0.4 * np.sin(0.7 * t), 0.0)
    psi = 0.3 + np.cumsum(omega) / PHYSICS
    x = np.cumsum(v * np.cos(psi)) / PHYSICS
    y = np.cumsum(v * np.sin(psi)) / PHYSICS
    return np.column_stack([x, y, psi, v, omega, (v - HALF_TRACK * omega) / R_WHEEL,
                            (v + HALF_TRACK * omega) / R_WHEEL])


def test_skipped_steps_hold_the_full_ground_estimate():
    cfg = es.GroundEstimatorConfig(gnss=GnssParams(dropout_windows=[(4.0, 5.0)], outlier_probability=0.05),
                                   wheel_radius_m=R_WHEEL, track_m=2 * HALF_TRACK)
    est = es.GroundEstimator(cfg, PHYSICS, seed=5)
    n = 7000
    X = drive(n)
    full = np.empty(es.EST.size)
    skipped = 0
    degraded = 0
    for k in range(n):
        t = k / PHYSICS
        est.step(k, t, *X[k])
        full[:] = est.out
        es.write_ground_out(t, est.st[es.GS.nav:es.GS.size], full)
        np.testing.assert_array_equal(est.out, full, err_msg=f"step {k}")
        new = [est.st[off + 0] for off in (es.GS.imu_out, es.GS.enc_out, es.GS.gnss_out)]
        if max(new) == 0.0 and est.out[es.EST.valid] > 0.0:
            skipped += 1
        degraded += est.out[es.EST.degraded] > 0.0
    assert est.out[es.EST.valid] == 1.0
    assert skipped > 0.6 * n  # most steps took the short path
    assert 0 < degraded < n  # through the dropout and out of it
    assert abs(est.out[es.EST.speed] - 1.0) < 0.2  # and the estimate is a real one
    assert math.hypot(est.out[es.EST.p] - X[-1, 0], est.out[es.EST.p + 1] - X[-1, 1]) < 3.0
