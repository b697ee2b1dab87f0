"""Position/velocity CF (MATH_SPEC §8): §11 test 7 — critically damped error decay with triple-pole gains,
bounded drift through a 10 s GNSS dropout with the barometer holding z, latency compensation, gating."""

import numpy as np
import pytest
from scipy.linalg import expm

from swarmgnc.core.errors import UserError
from swarmgnc.core.rotations import euler_zyx_to_quat
from swarmgnc.navigation.position import STATE, PositionFilter, PositionFilterParams, triple_pole_gains

G = 9.80665
Q_LEVEL = np.array([1.0, 0.0, 0.0, 0.0])


def _hover_acc(bias=(0.0, 0.0, 0.0)):
    # level and still: the accelerometer reads -g on body z (plus its bias)
    return np.array([0.0, 0.0, -G]) + np.asarray(bias)


def test_triple_pole_error_decays_critically_damped():
    omega = 1.0
    f = PositionFilter(PositionFilterParams(omega_h=omega, t_gnss=0.02, use_baro=False), p0=[0.0, 0.0, 0.0])
    f.gnss(Q_LEVEL, [0.0, 0.0, 0.0])  # first fix initialises at the truth
    f.state[0] = 1.0  # then a 1 m north error, v and b errors zero
    dt = 0.005
    errs, ts = [], []
    t = 0.0
    for k in range(int(12.0 / dt)):
        f.predict(Q_LEVEL, _hover_acc(), dt)
        t += dt
        if k % 4 == 3:  # 50 Hz fixes of the true position (0)
            f.gnss(Q_LEVEL, [0.0, 0.0, 0.0])
        errs.append(f.p[0])
        ts.append(t)
    errs, ts = np.array(errs), np.array(ts)
    # continuous error dynamics (e_p, e_v, e_b): ė_p = e_v − k_p e_p, ė_v = −e_b − k_v e_p, ė_b = k_b e_p,
    # characteristic polynomial s³ + k_p s² + k_v s + k_b = (s + ω)³
    kp, kv, kb = triple_pole_gains(omega)
    A = np.array([[-kp, 1.0, 0.0], [-kv, 0.0, -1.0], [kb, 0.0, 0.0]])
    assert np.allclose(np.sort(np.linalg.eigvals(A).real), -omega, atol=1e-3)
    analytic = np.array([(expm(A * t) @ [1.0, 0.0, 0.0])[0] for t in ts[::20]])
    assert np.max(np.abs(errs[::20] - analytic)) < 0.03
    # critically damped: (polynomial of degree 2)·e^{−ωt} has at most two zero crossings, then decays
    # monotonically; an under-damped pair would keep ringing
    assert errs.min() > analytic.min() - 0.02
    assert np.sum(np.diff(np.sign(errs[np.abs(errs) > 1e-3])) != 0) <= 2
    late = np.abs(errs[ts > 6.0])
    assert np.all(np.diff(late[::20]) < 1e-4)
    assert abs(errs[-1]) < 0.01


def test_triple_pole_gains():
    assert triple_pole_gains(1.0) == (3.0, 3.0, 1.0)
    kp, kv, kb = triple_pole_gains(2.0)
    assert np.allclose(np.roots([1, kp, kv, kb]), -2.0, atol=1e-4)


def _fly(dropout=(20.0, 30.0), t_end=40.0, latency=0.0, seed=1, bias=(0.05, -0.04, 0.03), outlier_at=None,
         filter_latency=None):
    """A level vehicle on a 2 m circle at 0.5 rad/s; IMU 200 Hz, GNSS 5 Hz (σ 2 cm), baro 50 Hz (σ 1 cm).
    ``latency``: age of the fixes; ``filter_latency``: what the filter is told (default: the truth)."""
    rng = np.random.default_rng(seed)
    told = latency if filter_latency is None else filter_latency
    params = PositionFilterParams(latency=told, sigma_h=0.5)
    r, w = 2.0, 0.5
    f = PositionFilter(params, p0=[r, 0.0, -5.0], v0=[0.0, r * w, 0.0])
    dt = 0.005
    n = int(t_end / dt)
    out = np.zeros((n, 7))
    for k in range(n):
        t = (k + 1) * dt
        # truth: specific force = a - g u3 (level, body = world)
        a = np.array([-r * w * w * np.cos(w * t), -r * w * w * np.sin(w * t), 0.0])
        acc = a - np.array([0.0, 0.0, G]) + np.asarray(bias) + rng.normal(0, 0.02, 3)
        f.predict(Q_LEVEL, acc, dt)
        p_true = np.array([r * np.cos(w * t), r * np.sin(w * t), -5.0])
        if k % 4 == 3:
            f.baro(Q_LEVEL, 5.0 + rng.normal(0, 0.01))
        if k % 40 == 39 and not (dropout[0] <= t < dropout[1]):
            tm = t - latency
            p_meas = np.array([r * np.cos(w * tm), r * np.sin(w * tm), -5.0]) + rng.normal(0, 0.02, 3)
            if outlier_at is not None and abs(t - outlier_at) < 0.1:
                p_meas[0] += 30.0
            f.gnss(Q_LEVEL, p_meas)
        out[k, 0] = t
        out[k, 1:4] = f.p - p_true
        out[k, 4] = f.degraded
        out[k, 5] = f.reset_count
    return out, f


def test_dropout_drift_bounded_and_baro_holds_z():
    out, f = _fly()
    t, e = out[:, 0], out[:, 1:4]
    before = (t > 15) & (t < 20)
    during = (t >= 20) & (t < 30)
    after = t > 36
    h = np.linalg.norm(e[:, :2], axis=1)
    assert h[before].max() < 0.05  # converged, bias learned
    assert np.allclose(f.accel_bias[:2], [0.05, -0.04], atol=0.01)
    # dead reckoning through 10 s: bounded drift (App. B: 0.35 m with its bias error)
    # the bias estimate must do real work: without it the drift would be ½|b|t² ≈ 3.2 m after 10 s
    assert 0.0 < h[during].max() < 1.5
    assert out[during, 4][50:].all()  # degraded flag raised after 2 GNSS periods
    assert h[after].max() < 0.05  # re-converged
    assert np.abs(e[t > 5, 2]).max() < 0.05  # barometer keeps z within 5 cm throughout


def test_latency_compensation_removes_lag_error():
    # fixes 0.15 s old on a 1 m/s circle: compensated, the error stays at the noise level; a filter
    # that ignores the latency lags by ~0.15 m
    comp, _ = _fly(dropout=(1e9, 1e9), t_end=20.0, latency=0.15)
    naive, _ = _fly(dropout=(1e9, 1e9), t_end=20.0, latency=0.15, filter_latency=0.0)
    e_comp = np.linalg.norm(comp[comp[:, 0] > 10, 1:3], axis=1).mean()
    e_naive = np.linalg.norm(naive[naive[:, 0] > 10, 1:3], axis=1).mean()
    assert e_comp < 0.03
    assert e_naive > 3 * e_comp


def test_outlier_rejected():
    out, _ = _fly(dropout=(1e9, 1e9), t_end=20.0, outlier_at=12.0)
    t = out[:, 0]
    h = np.linalg.norm(out[:, 1:3], axis=1)
    assert h[t > 10].max() < 0.05
    assert out[-1, 5] == 0  # no reset


def test_reacquisition_resets_large_error():
    f = PositionFilter(PositionFilterParams(), p0=[0.0, 0.0, 0.0])
    f.gnss(Q_LEVEL, [0.0, 0.0, 0.0])
    for _ in range(600):  # 3 s without fixes, a 1 m/s² accelerometer error: several metres off
        f.predict(Q_LEVEL, _hover_acc((1.0, 0.0, 0.0)), 0.005)
    assert f.degraded and abs(f.p[0]) > 3.0
    assert f.gnss(Q_LEVEL, [0.0, 0.0, 0.0]) == 2
    assert abs(f.p[0]) < 0.1 and f.reset_count == 1 and not f.degraded


def test_validation():
    with pytest.raises(UserError, match="omega_h"):
        PositionFilterParams(omega_h=-1.0)
    with pytest.raises(UserError, match="k_p·T_gnss"):
        PositionFilterParams(omega_h=2.0, t_gnss=0.2)


def test_tilted_bias_update_is_body_frame():
    # rolled 90°: a world-north innovation must adapt the body bias along the body axis that points north
    q = euler_zyx_to_quat(0.0, 0.0, np.pi / 2)  # yaw 90°: body x points east, body y points south... check
    f = PositionFilter(PositionFilterParams(), p0=[0.0, 0.0, 0.0])
    f.gnss(q, [0.0, 0.0, 0.0])
    f.gnss(q, [0.1, 0.0, 0.0])
    db = f.state[STATE.ba:STATE.ba + 3]
    # world north = body -y for a 90° yaw; estimate too far south => specific force bias along body -y... sign:
    # b -= T k_b R^T p~ with p~ north > 0 => R^T p~ = [0, -0.1, 0] => b_y increases
    assert db[1] > 0 and abs(db[0]) < 1e-12
