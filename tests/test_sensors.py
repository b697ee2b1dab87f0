"""Sensor models: statistics against their parameters, rates, latency, dropouts, outliers, quantisation."""

import math

import numpy as np
import pytest

from swarmgnc.core.errors import UserError
from swarmgnc.core.rotations import euler_zyx_to_quat
from swarmgnc.sensors import barometer, encoders, gnss, imu, magnetometer
from swarmgnc.sensors.imu import GRAVITY, Imu, ImuParams, specific_force_body

LEVEL = np.array([1.0, 0.0, 0.0, 0.0])


def run_imu(params, n, omega=np.zeros(3), force=np.array([0.0, 0.0, -GRAVITY]), physics=None, seed=3):
    physics = physics or params.rate_hz
    sensor = Imu(params, physics, seed=seed)
    gyro, acc, bias = [], [], []
    for k in range(n):
        if sensor.step(k, k / physics, omega, force):
            gyro.append(sensor.gyro)
            acc.append(sensor.accel)
            bias.append(sensor.gyro_bias)
    return sensor, np.array(gyro), np.array(acc), np.array(bias)


def allan_variance(y, rate, tau):
    """Non-overlapping Allan variance of a rate signal ``y`` (N, 3) at cluster time ``tau``."""
    m = int(round(tau * rate))
    k = len(y) // m
    means = y[: k * m].reshape(k, m, -1).mean(axis=1)
    return 0.5 * np.mean(np.diff(means, axis=0) ** 2, axis=0)


# ---- IMU ----------------------------------------------------------------------------------------------
def test_level_accelerometer_at_rest_reads_minus_g():
    f = specific_force_body(LEVEL, np.zeros(3))
    np.testing.assert_allclose(f, [0.0, 0.0, -GRAVITY], atol=1e-12)
    _, _, acc, _ = run_imu(ImuParams.ideal(), 50)
    np.testing.assert_allclose(acc, np.tile([0.0, 0.0, -GRAVITY], (50, 1)), atol=1e-12)
    # with default noise, turn-on bias and scale error: the mean is (1 + s)(−g) plus the drawn bias
    sensor, _, acc, _ = run_imu(ImuParams(accel_bias_random_walk=0.0), 2500)
    scale = sensor.state[imu.STATE.acc_scale:imu.STATE.acc_scale + 3]
    expect = scale * [0.0, 0.0, -GRAVITY] + sensor.accel_bias
    np.testing.assert_allclose(acc.mean(axis=0), expect, atol=5e-3)
    assert np.linalg.norm(acc.mean(axis=0)) == pytest.approx(GRAVITY, rel=0.03)


def test_specific_force_rotates_gravity_into_body():
    # pitched up 30°: gravity has a forward component in FRD (nose up -> x_B points up-forward)
    q = euler_zyx_to_quat(0.0, math.radians(30.0), 0.0)
    f = specific_force_body(q, np.zeros(3))
    np.testing.assert_allclose(f, [GRAVITY * math.sin(math.radians(30)), 0.0, -GRAVITY * math.cos(math.radians(30))], atol=1e-12)
    # free fall reads zero
    np.testing.assert_allclose(specific_force_body(q, np.array([0, 0, GRAVITY])), 0.0, atol=1e-12)


def test_imu_white_noise_matches_density():
    p = ImuParams(gyro_bias_random_walk=0.0, gyro_turn_on_bias_sigma=0.0, gyro_scale_sigma=0.0,
                  accel_bias_random_walk=0.0, accel_turn_on_bias_sigma=0.0, accel_scale_sigma=0.0)
    _, gyro, acc, _ = run_imu(p, 20000)
    expect_g = p.gyro_noise_density * math.sqrt(p.rate_hz)
    expect_a = p.accel_noise_density * math.sqrt(p.rate_hz)
    np.testing.assert_allclose(gyro.std(axis=0), expect_g, rtol=0.03)
    np.testing.assert_allclose(acc.std(axis=0), expect_a, rtol=0.03)
    np.testing.assert_allclose(gyro.mean(axis=0), 0.0, atol=4 * expect_g / math.sqrt(20000))


def test_gyro_allan_deviation_shows_white_noise_and_bias_random_walk():
    # a large random walk so that both regimes appear within 200 s
    n_density, k_walk, rate = 2e-3, 1e-2, 250.0
    p = ImuParams(gyro_noise_density=n_density, gyro_bias_random_walk=k_walk, gyro_turn_on_bias_sigma=0.0,
                  gyro_scale_sigma=0.0)
    _, gyro, _, bias = run_imu(p, 50000)
    short = allan_variance(gyro, rate, 0.004).mean()  # τ = one sample: white dominated
    long = allan_variance(gyro, rate, 4.0).mean()  # random-walk dominated
    assert short == pytest.approx(n_density**2 / 0.004 + k_walk**2 * 0.004 / 3, rel=0.1)
    assert long == pytest.approx(k_walk**2 * 4.0 / 3 + n_density**2 / 4.0, rel=0.3)
    # the true bias increments grow as K² Δt
    lag = int(10 * rate)
    inc = bias[lag::lag] - bias[:-lag:lag]
    assert np.var(inc) == pytest.approx(k_walk**2 * 10.0, rel=0.35)


def test_imu_scale_bias_and_saturation():
    p = ImuParams.ideal()
    p = ImuParams(**{**p.__dict__, "gyro_bias": (0.01, -0.02, 0.03), "accel_bias": (0.1, 0.0, -0.2)})
    omega = np.array([0.5, -1.0, 2.0])
    _, gyro, acc, _ = run_imu(p, 3, omega=omega)
    np.testing.assert_allclose(gyro[0], omega + [0.01, -0.02, 0.03], atol=1e-12)
    np.testing.assert_allclose(acc[0], [0.1, 0.0, -GRAVITY - 0.2], atol=1e-12)
    # beyond ±2000 °/s and ±16 g the output clips
    _, gyro, acc, _ = run_imu(ImuParams.ideal(), 1, omega=np.array([50.0, -50.0, 1.0]),
                              force=np.array([0.0, 0.0, -30 * GRAVITY]))
    np.testing.assert_allclose(gyro[0], [math.radians(2000), -math.radians(2000), 1.0])
    assert acc[0, 2] == pytest.approx(-16 * GRAVITY)
    # turn-on scale errors are drawn with the configured sigma (over many seeds)
    scales = [Imu(ImuParams(gyro_scale_sigma=0.01), 250, seed=s).state[imu.STATE.gyro_scale] for s in range(400)]
    assert np.std(scales) == pytest.approx(0.01, rel=0.15)
    assert np.mean(scales) == pytest.approx(1.0, abs=0.002)


def test_rates_and_divisor_check():
    physics = 1000.0
    counts = {}
    sensors = {
        "imu": Imu(ImuParams(), physics),
        "mag": magnetometer.Magnetometer(magnetometer.MagnetometerParams(), physics),
        "baro": barometer.Barometer(barometer.BarometerParams(), physics),
        "gnss": gnss.Gnss(gnss.GnssParams(latency_s=0.0), physics),
        "enc": encoders.WheelEncoders(encoders.EncoderParams(), physics),
    }
    zero = np.zeros(3)
    for name, s in sensors.items():
        counts[name] = 0
        for k in range(2000):
            t = k / physics
            if name == "imu":
                new = s.step(k, t, zero, zero)
            elif name == "mag":
                new = s.step(k, t, LEVEL, zero)
            elif name == "baro":
                new = s.step(k, t, 0.0)
            elif name == "gnss":
                new = s.step(k, t, zero, zero)
            else:
                new = s.step(k, t, 0.0, 0.0)
            counts[name] += int(new)
    assert counts == {"imu": 500, "mag": 100, "baro": 100, "gnss": 10, "enc": 100}
    with pytest.raises(UserError, match="imu.rate_hz"):
        Imu(ImuParams(rate_hz=300.0), 1000.0)


def test_parameters_are_validated():
    with pytest.raises(UserError, match="imu.gyro_noise_density"):
        ImuParams(gyro_noise_density=-1.0)
    with pytest.raises(UserError, match="gnss.dropout_windows"):
        gnss.GnssParams(dropout_windows=[(5.0, 2.0)])
    with pytest.raises(UserError, match="magnetometer.inclination_deg"):
        magnetometer.MagnetometerParams(inclination_deg=120.0)
    with pytest.raises(UserError, match="gnss.latency_s"):
        gnss.Gnss(gnss.GnssParams(rate_hz=10.0, latency_s=2.0), 1000.0)


def test_same_seed_same_numbers_and_streams_differ_by_name():
    a = run_imu(ImuParams(), 100, seed=7)[1]
    b = run_imu(ImuParams(), 100, seed=7)[1]
    c = run_imu(ImuParams(), 100, seed=8)[1]
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


# ---- GNSS -----------------------------------------------------------------------------------------------
def quiet_gnss(**kw):
    base = dict(pos_noise_h=0.0, pos_noise_v=0.0, gm_sigma_h=0.0, gm_sigma_v=0.0, vel_noise_h=0.0,
                vel_noise_v=0.0, outlier_probability=0.0)
    base.update(kw)
    return gnss.GnssParams(**base)


def truth(t):
    """A vehicle moving north at 2 m/s and east at 1 m/s at 10 m altitude."""
    return np.array([2.0 * t, 1.0 * t, -10.0]), np.array([2.0, 1.0, 0.0])


def run_gnss(params, physics, seconds, seed=1):
    rx = gnss.Gnss(params, physics, seed=seed)
    msgs = []
    for k in range(int(seconds * physics)):
        t = k / physics
        p, v = truth(t)
        if rx.step(k, t, p, v):
            msgs.append((t, rx.out.copy()))
    return rx, msgs


def test_gnss_latency_delivers_old_fixes():
    physics = 1000.0
    _, msgs = run_gnss(quiet_gnss(latency_s=0.15, rate_hz=10.0), physics, 3.0)
    assert len(msgs) == 29  # fixes at 0.0 … 2.8 s arrive by 2.95 s
    for t_arrive, out in msgs:
        assert t_arrive - out[gnss.OUT.t] == pytest.approx(0.15, abs=1e-9)
        p_then, v_then = truth(out[gnss.OUT.t])
        np.testing.assert_allclose(out[gnss.OUT.pos:gnss.OUT.pos + 3], p_then, atol=1e-12)
        np.testing.assert_allclose(out[gnss.OUT.vel:gnss.OUT.vel + 3], v_then, atol=1e-12)


def test_gnss_dropouts_on_schedule_and_by_region():
    # schedule: no fix for t_meas in [2, 4); region: no fix while north in [10, 12] m (t in [5, 6])
    box = (10.0, 12.0, -100.0, 100.0, -50.0, 0.0)
    _, msgs = run_gnss(quiet_gnss(latency_s=0.1, dropout_windows=[(2.0, 4.0)], dropout_regions=[box]), 100.0, 8.0)
    for _, out in msgs:
        tm = out[gnss.OUT.t]
        lost = (2.0 <= tm < 4.0) or (5.0 <= tm <= 6.0 + 1e-9)
        if lost:
            assert out[gnss.OUT.fix] == gnss.FIX_NONE and out[gnss.OUT.n_sat] == 0
            assert np.isnan(out[gnss.OUT.pos:gnss.OUT.pos + 3]).all()
        else:
            assert out[gnss.OUT.fix] == gnss.FIX_3D and out[gnss.OUT.n_sat] >= 6
            assert np.isfinite(out[gnss.OUT.pos:gnss.OUT.pos + 6]).all()
    n_lost = sum(out[gnss.OUT.fix] == 0 for _, out in msgs)
    assert n_lost == 10 + 6  # 2 s at 5 Hz, plus fixes at 5.0, 5.2, …, 6.0


def test_gnss_noise_gauss_markov_and_outliers():
    # white + Gauss–Markov statistics with a short correlation time so the test stays short
    params = gnss.GnssParams(latency_s=0.0, pos_noise_h=0.3, pos_noise_v=0.5, gm_sigma_h=0.6, gm_sigma_v=1.0,
                             gm_tau_s=2.0, vel_noise_h=0.05, vel_noise_v=0.08, outlier_probability=0.0)
    rx, msgs = run_gnss(params, 5.0, 4000.0)
    t = np.array([o[gnss.OUT.t] for _, o in msgs])
    p_true = np.array([truth(x)[0] for x in t])
    err = np.array([o[gnss.OUT.pos:gnss.OUT.pos + 3] for _, o in msgs]) - p_true
    verr = np.array([o[gnss.OUT.vel:gnss.OUT.vel + 3] for _, o in msgs]) - [2.0, 1.0, 0.0]
    np.testing.assert_allclose(err.std(axis=0), [math.hypot(0.3, 0.6)] * 2 + [math.hypot(0.5, 1.0)], rtol=0.06)
    np.testing.assert_allclose(verr.std(axis=0), [0.05, 0.05, 0.08], rtol=0.05)
    # the slow part is correlated: lag-τ autocorrelation of the error ≈ σ_gm² e^-1 / σ_total²
    lag = 10  # 2 s at 5 Hz
    e = err[:, 0]
    rho = np.mean(e[lag:] * e[:-lag]) / np.var(e)
    assert rho == pytest.approx(0.36 / 0.45 * math.exp(-1.0), abs=0.06)
    # outliers: the configured fraction of fixes jumps far beyond the noise
    params = gnss.GnssParams(latency_s=0.0, outlier_probability=0.05)
    rx, msgs = run_gnss(params, 5.0, 800.0)
    t = np.array([o[gnss.OUT.t] for _, o in msgs])
    err = np.array([o[gnss.OUT.pos:gnss.OUT.pos + 3] for _, o in msgs]) - np.array([truth(x)[0] for x in t])
    big = np.linalg.norm(err - np.median(err, axis=0), axis=1) > 6.0
    assert rx.n_outliers / len(msgs) == pytest.approx(0.05, abs=0.012)
    # every large error is an outlier; ~5 % of 10 m-σ jumps are shorter than 6 m and hide
    assert 0.88 * rx.n_outliers <= big.sum() <= rx.n_outliers


# ---- magnetometer ------------------------------------------------------------------------------------
def test_magnetometer_field_heading_and_disturbance():
    params = magnetometer.MagnetometerParams(noise_ut=0.0, hard_iron_ut=(0.0, 0.0, 0.0),
                                             disturbances=[{"box": (5, 6, -1, 1, -3, 0), "field_ut": (0, 10, 0)}])
    mag = magnetometer.Magnetometer(params, 50.0)
    mag.step(0, 0.0, LEVEL, np.zeros(3))
    m = mag.field
    assert np.linalg.norm(m) == pytest.approx(44.5e-6, rel=1e-12)
    # level, facing north: horizontal field points to magnetic north, i.e. declination east of north
    assert math.degrees(math.atan2(m[1], m[0])) == pytest.approx(4.5)
    assert math.degrees(math.atan2(m[2], math.hypot(m[0], m[1]))) == pytest.approx(47.0)
    # facing east (yaw +90°): magnetic north appears at −(90 − D) degrees in the body frame
    mag.step(0, 0.0, euler_zyx_to_quat(0.0, 0.0, math.pi / 2), np.zeros(3))
    assert math.degrees(math.atan2(mag.field[1], mag.field[0])) == pytest.approx(4.5 - 90.0)
    # inside the disturbance box the field gains 10 µT east
    mag.step(0, 0.0, LEVEL, np.array([5.5, 0.0, -1.0]))
    np.testing.assert_allclose(mag.field - m, [0.0, 10e-6, 0.0], atol=1e-15)
    # noise and hard iron with the defaults
    mag = magnetometer.Magnetometer(magnetometer.MagnetometerParams(), 50.0, seed=2)
    samples = []
    for k in range(4000):
        mag.step(k, k / 50.0, LEVEL, np.zeros(3))
        samples.append(mag.field)
    samples = np.array(samples)
    np.testing.assert_allclose(samples.std(axis=0), 0.3e-6, rtol=0.06)
    np.testing.assert_allclose(samples.mean(axis=0) - m, np.array([0.2, -0.1, 0.15]) * 1e-6, atol=2e-8)


# ---- barometer -------------------------------------------------------------------------------------------
def test_barometer_noise_drift_and_pressure():
    params = barometer.BarometerParams(drift_random_walk=0.0)
    baro = barometer.Barometer(params, 50.0, seed=4)
    h = []
    for k in range(5000):
        baro.step(k, k / 50.0, -12.0)
        h.append(baro.altitude)
    h = np.array(h)
    assert h.mean() == pytest.approx(12.0, abs=0.01)
    assert h.std() == pytest.approx(0.1, rel=0.05)
    alt = barometer.altitude_from_pressure(baro.out[barometer.OUT.pressure])
    assert alt == pytest.approx(600.0 + baro.altitude, abs=1e-6)
    # drift: the variance of the random-walk bias grows as σ² t (over many seeds)
    params = barometer.BarometerParams(drift_random_walk=0.05, noise_m=0.0)
    finals = []
    for seed in range(200):
        baro = barometer.Barometer(params, 50.0, seed=seed)
        for k in range(250):  # 5 s
            baro.step(k, k / 50.0, 0.0)
        finals.append(baro.altitude)
    assert np.var(finals) == pytest.approx(0.05**2 * 5.0, rel=0.25)
    # linear drift and offset
    baro = barometer.Barometer(barometer.BarometerParams(noise_m=0.0, drift_random_walk=0.0, offset_m=1.5,
                                                         drift_rate=0.01), 50.0)
    baro.step(500, 10.0, -3.0)
    assert baro.altitude == pytest.approx(3.0 + 1.5 + 0.1)


# ---- wheel encoders ---------------------------------------------------------------------------------------
def test_encoder_quantisation_and_counts():
    params = encoders.EncoderParams.ideal()
    enc = encoders.WheelEncoders(params, 50.0)
    per_rev = params.ticks_per_wheel_rev
    assert per_rev == 1920
    dphi_r = 0.0
    for k in range(101):
        # right wheel: exactly one turn over 2 s; left: −0.3 turn, slowly
        ar = 2 * math.pi * k / 100.0
        al = -0.3 * 2 * math.pi * k / 100.0
        enc.step(k, k / 50.0, ar, al)
        dphi_r += enc.out[encoders.OUT.dphi_r]
        # counts are the floor of the angle in ticks: within one tick of the exact value
        assert -1e-6 <= ar * per_rev / (2 * math.pi) - enc.out[encoders.OUT.ticks_r] < 1.0 + 1e-6
    assert enc.ticks == (1920, math.floor(-0.3 * 1920))
    assert dphi_r == pytest.approx(2 * math.pi, abs=1e-9)
    # a slow wheel moves less than a tick per sample: increments are 0 or 1, never fractions
    enc = encoders.WheelEncoders(params, 50.0)
    d = []
    for k in range(200):
        enc.step(k, k / 50.0, 0.4 * 2 * math.pi / per_rev * k, 0.0)
        d.append(enc.out[encoders.OUT.dticks_r])
    assert set(d) <= {0.0, 1.0} and sum(d) == math.floor(0.4 * 199 + 1e-9)


def test_encoder_scale_and_slip():
    params = encoders.EncoderParams(scale_right=1.01, scale_left=0.99, slip_sigma=0.05)
    enc = encoders.WheelEncoders(params, 50.0, seed=5)
    per_rev = params.ticks_per_wheel_rev
    incs = []
    for k in range(2001):
        a = 0.5 * k  # 0.5 rad per sample
        enc.step(k, k / 50.0, a, a)
        if k:
            incs.append(enc.out[encoders.OUT.dphi_r])
    total_r, total_l = enc.ticks
    true_ticks = 0.5 * 2000 * per_rev / (2 * math.pi)
    assert total_r / true_ticks == pytest.approx(1.01, abs=0.004)
    assert total_l / true_ticks == pytest.approx(0.99, abs=0.004)
    assert np.std(incs) / 0.5 == pytest.approx(1.01 * 0.05, rel=0.1)
