"""Attitude CF (MATH_SPEC §7): §11 test 6 — convergence from 60°, gyro-bias convergence, the v_0a
sign-flip regression — plus initialisation, rest-bias learning, gating, and batch = sample-by-sample."""

import math

import numpy as np
import pytest

from swarmgnc.core.errors import UserError
from swarmgnc.core.rotations import euler_zyx_to_quat, quat_angle_between, quat_exp, quat_mul, quat_to_rot
from swarmgnc.navigation.attitude import AttitudeFilter, AttitudeFilterParams, attitude_from_acc_mag

G = 9.80665
INCL = math.radians(60.0)
M0 = np.array([math.cos(INCL), 0.0, math.sin(INCL)])  # NED field direction, declination 0


def _motion(t_end, dt=0.005, seed=0, bias=(0.02, -0.015, 0.01), rate_amp=0.3, gyr_noise=0.002,
            acc_noise=0.05, mag_noise=0.005, q0=None, mag_dist=None):
    """Truth and IMU samples for a gentle oscillating rotation. Returns q_true (N,4), gyr, acc, mag."""
    rng = np.random.default_rng(seed)
    n = int(round(t_end / dt))
    q = np.array([1.0, 0.0, 0.0, 0.0]) if q0 is None else np.asarray(q0, float)
    Q = np.empty((n, 4))
    gyr = np.empty((n, 3))
    acc = np.empty((n, 3))
    mag = np.empty((n, 3))
    for k in range(n):
        t = k * dt
        w = rate_amp * np.array([np.sin(0.7 * t), np.sin(0.5 * t + 1.0), 0.8 * np.sin(0.3 * t + 2.0)])
        q = quat_mul(q, quat_exp(w * dt))
        R = quat_to_rot(q)
        Q[k] = q
        gyr[k] = w + np.asarray(bias) + rng.normal(0, gyr_noise, 3)
        acc[k] = R.T @ np.array([0.0, 0.0, -G]) + rng.normal(0, acc_noise, 3)
        m = M0.copy()
        if mag_dist is not None and mag_dist[0] <= t < mag_dist[1]:
            m = m + np.array([0.0, 0.6, 0.0])  # a strong local disturbance (pointing east)
        mag[k] = R.T @ m + rng.normal(0, mag_noise, 3)
    return Q, gyr, acc, mag


def _errors_deg(Q_est, Q_true):
    return np.degrees([quat_angle_between(a, b) for a, b in zip(Q_est, Q_true)])


def _run_from_error(params, err_deg=60.0, t_end=60.0, **kw):
    Q, gyr, acc, mag = _motion(t_end, **kw)
    f = AttitudeFilter(params)
    # start 60° off about a tilted axis (roll, pitch and yaw all wrong)
    axis = np.array([1.0, 1.0, 1.0]) / math.sqrt(3.0)
    f.reset(q=quat_mul(Q[0], quat_exp(axis * math.radians(err_deg))))
    t = np.arange(len(Q)) * 0.005
    q_est, b_est = f.run(t, gyr, acc, mag)
    return _errors_deg(q_est, Q), b_est, f


def test_converges_from_60_deg_and_learns_bias():
    # §7.3 defaults (k_P = 1, k_I = 0.3), heading-only magnetometer; no rest (always rotating)
    err, b, f = _run_from_error(AttitudeFilterParams(rest_bias_tau=0.0, fast_time=0.0))
    assert err[0] > 59.0
    assert err[int(20 / 0.005)] < 5.0
    assert np.max(err[int(50 / 0.005):]) < 0.5
    # App. B: bias better than 1e-3 rad/s
    assert np.max(np.abs(b[-1] - [0.02, -0.015, 0.01])) < 1e-3


def test_sign_flip_of_v0a_diverges():
    # the seed's [0, 0, g] reference in a NED filter: the tilt correction pushes the wrong way
    err, _, _ = _run_from_error(AttitudeFilterParams(acc_ref_z=+1.0, rest_bias_tau=0.0, fast_time=0.0),
                                err_deg=5.0, t_end=30.0)
    assert np.median(err[int(20 / 0.005):]) > 90.0


def test_full_vector_magnetometer_mode_converges():
    p = AttitudeFilterParams(mag_mode=1, inclination=INCL, rest_bias_tau=0.0, fast_time=0.0)
    err, _, _ = _run_from_error(p)
    assert np.max(err[int(50 / 0.005):]) < 0.5


def test_initialisation_from_acc_mag():
    q_true = euler_zyx_to_quat(0.3, -0.2, 2.0)
    R = quat_to_rot(q_true)
    q = attitude_from_acc_mag(R.T @ np.array([0.0, 0.0, -G]), R.T @ M0, True, 0.0)
    assert np.degrees(quat_angle_between(q, q_true)) < 1e-6
    # declination: magnetic north 10° east of true north
    d = math.radians(10.0)
    m_true = np.array([math.cos(INCL) * math.cos(d), math.cos(INCL) * math.sin(d), math.sin(INCL)])
    q = attitude_from_acc_mag(R.T @ np.array([0.0, 0.0, -G]), R.T @ m_true, True, d)
    assert np.degrees(quat_angle_between(q, q_true)) < 1e-6


def test_rest_detection_learns_bias_quickly():
    # at rest with a constant gyro bias: rest detection takes the gyro mean as the bias within seconds
    Q, gyr, acc, mag = _motion(10.0, rate_amp=0.0, bias=(0.01, -0.02, 0.015), q0=euler_zyx_to_quat(0.1, 0.2, 0.5))
    f = AttitudeFilter(AttitudeFilterParams(k_i=0.0))
    q_est, b = f.run(np.arange(len(Q)) * 0.005, gyr, acc, mag)
    assert f.at_rest
    assert np.max(np.abs(b[-1] - [0.01, -0.02, 0.015])) < 5e-4
    assert _errors_deg(q_est[-1:], Q[-1:])[0] < 1.0
    # without rest learning and without the integral term, the bias stays 0
    f2 = AttitudeFilter(AttitudeFilterParams(k_i=0.0, rest_bias_tau=0.0))
    _, b2 = f2.run(np.arange(len(Q)) * 0.005, gyr, acc, mag)
    assert np.max(np.abs(b2[-1])) == 0.0


def test_magnetic_disturbance_is_gated():
    # 20 s of a strong local field: the gate must keep heading; without it the heading is pulled away
    Q, gyr, acc, mag = _motion(40.0, mag_dist=(15.0, 35.0))
    t = np.arange(len(Q)) * 0.005
    gated = AttitudeFilter(AttitudeFilterParams())
    ungated = AttitudeFilter(AttitudeFilterParams(mag_norm_tol=10.0, mag_dip_tol=math.pi))
    for f in (gated, ungated):
        f.reset(q=Q[0], bias=[0.02, -0.015, 0.01])
    e_g = _errors_deg(gated.run(t, gyr, acc, mag)[0], Q)
    e_u = _errors_deg(ungated.run(t, gyr, acc, mag)[0], Q)
    window = (t > 20) & (t < 35)
    assert e_g[window].max() < 2.0
    assert e_u[window].max() > 10.0


def test_accelerometer_gate_rejects_large_specific_force():
    # a 2 s burst of 0.8 g sideways acceleration (|a| = 1.28 g): the gated filter barely moves
    Q, gyr, acc, mag = _motion(10.0, rate_amp=0.0)
    t = np.arange(len(Q)) * 0.005
    burst = (t > 4) & (t < 6)
    acc = acc.copy()
    acc[burst] += np.array([0.8 * G, 0.0, 0.0])
    on = AttitudeFilter(AttitudeFilterParams(rest_bias_tau=0.0))
    off = AttitudeFilter(AttitudeFilterParams(acc_gate=10.0, rest_bias_tau=0.0))
    for f in (on, off):
        f.reset(q=Q[0], bias=[0.02, -0.015, 0.01])
    e_on = _errors_deg(on.run(t, gyr, acc, mag)[0], Q)
    e_off = _errors_deg(off.run(t, gyr, acc, mag)[0], Q)
    assert e_on[burst].max() < 0.5
    assert e_off[burst].max() > 10.0


def test_batch_equals_sample_by_sample():
    Q, gyr, acc, mag = _motion(3.0)
    p = AttitudeFilterParams.robust()
    t = np.arange(len(Q)) * 0.005
    a = AttitudeFilter(p)
    qa, _ = a.run(t, gyr, acc, mag)
    b = AttitudeFilter(p)
    dt = np.diff(t, prepend=t[0])
    dt[0] = 0.005
    for k in range(len(Q)):
        qb = b.update(gyr[k], acc[k], mag[k], dt[k])
    assert np.allclose(qa[-1], qb, atol=1e-12)


def test_validation_names_field():
    with pytest.raises(UserError, match="k_p"):
        AttitudeFilterParams(k_p=-1.0)
    with pytest.raises(UserError, match="mag_mode"):
        AttitudeFilterParams(mag_mode=3)
