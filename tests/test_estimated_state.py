"""The `navigation: estimated` state source: analytic truth trajectories through sensors and filters."""

import math

import numpy as np
import pytest

from swarmgnc.core.rotations import quat_angle_between, rot_to_quat
from swarmgnc.sensors.gnss import GnssParams
from swarmgnc.sim import estimated_state as es

G = 9.80665
PHYSICS = 1000.0


def smoothstep(x):
    """C² ramp 0 → 1 and its derivative."""
    x = np.clip(x, 0.0, 1.0)
    return 10 * x**3 - 15 * x**4 + 6 * x**5, 30 * x**2 - 60 * x**3 + 30 * x**4


def quad_circle(duration, radius=6.0, speed=3.0, rest=3.0, ramp=3.0, height=10.0):
    """Hover at rest, then speed up along a circle; yaw along the velocity; attitude consistent with
    the acceleration (body z against the specific force). Returns t, p, v, q, ω_body, f_body."""
    t = np.arange(int(duration * PHYSICS)) / PHYSICS
    x = (t - rest) / ramp
    s5, ds5 = smoothstep(x)
    V = speed * s5
    Vd = speed * ds5 / ramp * ((x > 0) & (x < 1))
    s = np.concatenate([[0.0], np.cumsum(0.5 * (V[1:] + V[:-1]) / PHYSICS)])
    th = s / radius
    c, sn = np.cos(th), np.sin(th)
    zero = np.zeros_like(t)
    P = np.stack([radius * c, radius * sn, zero - height], 1)
    Vel = np.stack([-V * sn, V * c, zero], 1)
    A = np.stack([-Vd * sn - V**2 / radius * c, Vd * c - V**2 / radius * sn, zero], 1)
    fw = A.copy()
    fw[:, 2] -= G
    zb = -fw / np.linalg.norm(fw, axis=1)[:, None]
    psi = th + math.pi / 2
    xc = np.stack([np.cos(psi), np.sin(psi), zero], 1)
    yb = np.cross(zb, xc)
    yb /= np.linalg.norm(yb, axis=1)[:, None]
    xb = np.cross(yb, zb)
    R = np.stack([xb, yb, zb], 2)
    Q = np.array([rot_to_quat(r) for r in R])
    Rdot = np.gradient(R, 1.0 / PHYSICS, axis=0)
    Om = np.einsum("nji,njk->nik", R, Rdot)  # R^T Ṙ = S(ω)
    W = np.stack([Om[:, 2, 1] - Om[:, 1, 2], Om[:, 0, 2] - Om[:, 2, 0], Om[:, 1, 0] - Om[:, 0, 1]], 1) / 2
    F = np.einsum("nji,nj->ni", R, fw)
    return t, P, Vel, Q, W, F


def run_quad(cfg, duration, seed=1, chunk=500, **traj):
    """Run the estimator over the circle; also record the GNSS's slowly varying error per chunk."""
    t, P, V, Q, W, F = quad_circle(duration, **traj)
    est = es.QuadEstimator(cfg, PHYSICS, seed=seed)
    logs, gm = [], []
    for k in range(0, len(t), chunk):
        gm.append(np.repeat(est.gnss_error[None], min(chunk, len(t) - k), axis=0))
        logs.append(est.run(k, P[k:k + chunk], V[k:k + chunk], Q[k:k + chunk], W[k:k + chunk], F[k:k + chunk]))
    log = np.concatenate(logs)
    att_err = np.degrees([quat_angle_between(a, b) for a, b in zip(log[:, es.EST.q:es.EST.q + 4], Q)])
    return dict(t=t, P=P, V=V, W=W, log=log, gm=np.concatenate(gm), att=att_err, est=est)


def rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


@pytest.fixture(scope="module")
def circle():
    return run_quad(es.QuadEstimatorConfig(), 30.0)


def test_quadrotor_circle_attitude_position_velocity(circle):
    t, P, V, log, gm = circle["t"], circle["P"], circle["V"], circle["log"], circle["gm"]
    settled = t >= 6.0
    # attitude within ~1° in the 3 m/s turn (1.5 m/s² centripetal, a banked, yawing vehicle)
    assert rms(circle["att"][settled]) < 1.0
    assert circle["att"][settled].max() < 2.0
    # position: the filter follows the GNSS, whose slowly varying error it cannot know, closely
    e_h = log[:, es.EST.p:es.EST.p + 2] - P[:, :2]
    assert rms(np.linalg.norm(e_h - gm[:, :2], axis=1)[settled]) < 0.3
    assert rms(np.linalg.norm(e_h, axis=1)[settled]) < 0.3 + rms(np.linalg.norm(gm[:, :2], axis=1))
    # height: the barometer, referenced at the seeding fixes, holds z within 0.3 m of their error
    e_z = log[:, es.EST.p + 2] - P[:, 2]
    z0 = e_z[np.argmax(log[:, es.EST.valid] > 0)]  # the seed's height error: the GNSS's at the seeding fixes
    assert rms((e_z - z0)[settled]) < 0.3
    assert rms(np.linalg.norm(log[:, es.EST.v:es.EST.v + 3] - V, axis=1)[settled]) < 0.15
    # body rates: bias-corrected gyro, so within a few noise sigmas of the truth
    e_w = log[:, es.EST.w:es.EST.w + 3] - circle["W"]
    assert rms(e_w[settled]) < 0.01
    assert np.all(log[settled, es.EST.valid] == 1.0) and not log[settled, es.EST.degraded].any()


def test_initialisation_at_rest_and_first_fix(circle):
    t, P, log, est = circle["t"], circle["P"], circle["log"], circle["est"]
    first = np.argmax(log[:, es.EST.valid] > 0)
    # valid after the attitude filter's averaging (0.1 s) and the first fix's latency (0.11 s)
    assert 0.1 <= t[first] <= 0.35
    assert not log[:first, es.EST.valid].any()
    assert np.linalg.norm(log[first, es.EST.p:es.EST.p + 3] - P[first]) < 3.0
    # the gyro bias (turn-on 0.5 °/s) is being learned at rest (the filter's rest detection needs
    # 1.5 s, then pulls with a 2 s time constant) and is learned by the end of the flight
    at_rest_end = np.searchsorted(t, 3.0)
    b_true = est.true_gyro_bias
    b_err = np.linalg.norm(log[:, es.EST.gyro_bias:es.EST.gyro_bias + 3] - b_true, axis=1)
    assert b_err[at_rest_end] < 0.6 * np.linalg.norm(b_true)
    # in the turn the gyro's 0.5 % scale error adds ≈ 2.5e-3 rad/s at 0.5 rad/s, which the filter
    # absorbs only partly: the corrected rate keeps an offset well below the raw turn-on bias
    last = t > t[-1] - 5.0
    offset = np.mean(log[last, es.EST.w:es.EST.w + 3] - circle["W"][last], axis=0)
    assert np.linalg.norm(offset) < 4e-3 < np.linalg.norm(b_true)


def test_without_tilt_aiding_the_turn_tilts_the_estimate():
    """The GNSS-aided tilt reference is what keeps the attitude in sustained turns."""
    res = run_quad(es.QuadEstimatorConfig(tilt_aiding=False), 20.0, chunk=20000)
    assert rms(res["att"][res["t"] >= 8.0]) > 3.0


def test_gnss_dropout_degraded_flag_and_bounded_drift():
    cfg = es.QuadEstimatorConfig(gnss=GnssParams(dropout_windows=[(12.0, 22.0)]))
    for speed, drift_bound in ((0.0, 1.0), (3.0, 8.0)):
        res = run_quad(cfg, 26.0, speed=speed)
        t, P, log, gm = res["t"], res["P"], res["log"], res["gm"]
        deg = log[:, es.EST.degraded] > 0
        # raised after 2 GNSS periods without a fix (plus the latency), cleared by the first new fix
        assert not deg[(t > 1.0) & (t < 12.0)].any()
        assert deg[(t > 12.6) & (t < 22.0)].all()
        assert not deg[t > 22.5].any()
        e_h = np.linalg.norm(log[:, es.EST.p:es.EST.p + 2] - P[:, :2] - gm[:, :2], axis=1)
        inside = (t >= 12.0) & (t < 22.2)
        assert e_h[inside].max() < drift_bound
        assert e_h[t > 24.0].max() < 0.6  # re-converged
        # the barometer keeps z; the gyro holds the tilt through the outage
        e_z = log[:, es.EST.p + 2] - P[:, 2]
        e_z -= e_z[np.argmax(log[:, es.EST.valid] > 0)]  # the seed's height error (the seeding fixes')
        assert np.abs(e_z[inside]).max() < 0.3
        assert res["att"][inside].max() < 2.5


def test_same_seed_same_estimates():
    a = run_quad(es.QuadEstimatorConfig(), 2.0, chunk=5000)["log"]
    b = run_quad(es.QuadEstimatorConfig(), 2.0, chunk=5000)["log"]
    c = run_quad(es.QuadEstimatorConfig(), 2.0, seed=2, chunk=5000)["log"]
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


# ---- ground robot ---------------------------------------------------------------------------------
def ugv_drive(duration, speed=2.0, rest=3.0, ramp=2.0, r=0.05, d=0.30, psi0=0.3):
    """Rest, then weave (yaw rate 0.25 sin(2πt/20) rad/s) at ``speed``; rows x, y, ψ, v, ω, ω_R, ω_L."""
    n = int(duration * PHYSICS)
    dt = 1.0 / PHYSICS
    t = np.arange(n) * dt
    s5, _ = smoothstep((t - rest) / ramp)
    v = speed * s5
    om = 0.25 * np.sin(2 * np.pi * t / 20.0) * (t > rest)
    psi = psi0 + np.concatenate([[0.0], np.cumsum(om[:-1] * dt)])
    mid = psi[:-1] + 0.5 * om[:-1] * dt
    X = np.concatenate([[0.0], np.cumsum(v[:-1] * np.cos(mid) * dt)])
    Y = np.concatenate([[0.0], np.cumsum(v[:-1] * np.sin(mid) * dt)])
    wheel_r = (v - om * d / 2) / r
    wheel_l = (v + om * d / 2) / r
    return t, np.stack([X, Y, (psi + np.pi) % (2 * np.pi) - np.pi, v, om, wheel_r, wheel_l], 1)


def test_ground_robot_heading_position_and_dropout():
    t, X = ugv_drive(50.0)
    cfg = es.GroundEstimatorConfig(gnss=GnssParams(dropout_windows=[(30.0, 40.0)]))
    est = es.GroundEstimator(cfg, PHYSICS, seed=1)
    logs, gm = [], []
    for k in range(0, len(t), 1000):
        gm.append(np.repeat(est.st[es.GS.gnss + 2:es.GS.gnss + 4][None], 1000, axis=0))
        logs.append(est.run(k, X[k:k + 1000]))
    log, gm = np.concatenate(logs), np.concatenate(gm)
    moving = (t > 6.0) & (t < 30.0)
    e_psi = np.degrees((log[:, es.EST.psi] - X[:, 2] + np.pi) % (2 * np.pi) - np.pi)
    assert rms(e_psi[moving]) < 2.0
    e_h = np.linalg.norm(log[:, es.EST.p:es.EST.p + 2] - X[:, :2] - gm, axis=1)
    assert rms(e_h[moving]) < 0.4
    assert rms(log[moving, es.EST.speed] - X[moving, 3]) < 0.1
    # 10 s of odometry-only dead reckoning at 2 m/s (20 m): drift stays well under a metre
    inside = (t >= 30.0) & (t < 40.2)
    assert log[(t > 30.7) & (t < 40.0), es.EST.degraded].all()
    assert e_h[inside].max() < 1.0
    assert not log[t > 41.0, es.EST.degraded].any()


def test_gnss_outliers_are_rejected():
    cfg = es.QuadEstimatorConfig(gnss=GnssParams(outlier_probability=0.05))
    res = run_quad(cfg, 20.0, chunk=2000)
    assert res["est"].st[es.QS.gnss + es.gnss.STATE.n_outliers] >= 3  # some outliers were produced
    t, P, log, gm = res["t"], res["P"], res["log"], res["gm"]
    e_h = np.linalg.norm(log[:, es.EST.p:es.EST.p + 2] - P[:, :2] - gm[:, :2], axis=1)
    assert e_h[t > 6.0].max() < 0.6


def test_magnetic_disturbance_is_gated():
    """A 20 µT (east) disturbance over part of the circle: the norm/dip gate keeps the heading (the heading is
    on the gyro while inside, so it drifts a little); without the gate the heading is pulled away."""
    from swarmgnc.navigation.attitude import AttitudeFilterParams
    from swarmgnc.sensors.magnetometer import MagnetometerParams

    box = {"box": (-10.0, 10.0, 3.0, 10.0, -20.0, 0.0), "field_ut": (0.0, 20.0, 0.0)}
    mag = MagnetometerParams(disturbances=[box])
    gated = run_quad(es.QuadEstimatorConfig(magnetometer=mag), 20.0, chunk=20000)
    ungated_att = AttitudeFilterParams(inclination=math.radians(47.0), declination=math.radians(4.5),
                                       mag_norm_tol=10.0, mag_dip_tol=math.pi)
    ungated = run_quad(es.QuadEstimatorConfig(magnetometer=mag, attitude=ungated_att), 20.0, chunk=20000)
    settled = gated["t"] >= 6.0
    inside = settled & (gated["P"][:, 1] > 3.0)
    assert inside.mean() > 0.2  # the path does cross the disturbance
    assert gated["att"][settled].max() < 3.5 and rms(gated["att"][settled]) < 2.0
    assert ungated["att"][settled].max() > 10.0


def test_steady_slow_turns_are_not_taken_for_rest():
    """0.1 rad/s is below the attitude filter's rest-detector rate bound; the estimators know better
    (wheels turn, the corrected gyro shows a rotation) and do not learn the turn rate as gyro bias."""
    from swarmgnc.core.rotations import euler_zyx_to_quat

    n = int(30 * PHYSICS)
    t = np.arange(n) / PHYSICS
    rate = np.where(t > 3.0, 0.1, 0.0)
    yaw = np.concatenate([[0.0], np.cumsum(rate[:-1]) / PHYSICS])
    # a quadrotor yawing slowly in hover
    Q = np.array([euler_zyx_to_quat(0.0, 0.0, y) for y in yaw])
    P = np.tile([0.0, 0.0, -5.0], (n, 1))
    W = np.zeros((n, 3))
    W[:, 2] = rate
    F = np.tile([0.0, 0.0, -G], (n, 1))
    quad = es.QuadEstimator(es.QuadEstimatorConfig(), PHYSICS, seed=1)
    log = quad.run(0, P, np.zeros((n, 3)), Q, W, F)
    assert abs(log[-1, es.EST.gyro_bias + 2] - quad.true_gyro_bias[2]) < 0.01
    err = np.degrees([quat_angle_between(a, b) for a, b in zip(log[t > 5, es.EST.q:es.EST.q + 4], Q[t > 5])])
    assert err.max() < 3.0
    # a ground robot in a steady 1 m/s, 0.1 rad/s turn
    v = np.where(t > 3.0, 1.0, 0.0)
    X = np.concatenate([[0.0], np.cumsum(v[:-1] * np.cos(yaw[:-1])) / PHYSICS])
    Y = np.concatenate([[0.0], np.cumsum(v[:-1] * np.sin(yaw[:-1])) / PHYSICS])
    rows = np.stack([X, Y, yaw, v, rate, (v - rate * 0.15) / 0.05, (v + rate * 0.15) / 0.05], 1)
    ugv = es.GroundEstimator(es.GroundEstimatorConfig(), PHYSICS, seed=1)
    log = ugv.run(0, rows)
    assert abs(log[-1, es.EST.gyro_bias + 2] - ugv.st[es.GS.imu + 4]) < 0.01
    e_psi = np.degrees((log[:, es.EST.psi] - yaw + np.pi) % (2 * np.pi) - np.pi)
    assert np.abs(e_psi[t > 5]).max() < 3.0
