"""Cascaded PID (MATH_SPEC §5.1) on an ideal rigid body with the wrench [T, τ] as direct input.

The plant here is the inertial-form model of MATH_SPEC Eq. (1e), (1c), (1d) without drag, rotors or
noise, integrated with RK4 at the controller rate (500 Hz), the wrench held over each step.

Run ``python tests/test_pid.py`` to print the circle figures (MSE_xy at 1, 3, 4 m/s, a_ff on and off).
"""

import math

import numpy as np
import pytest

from swarmgnc.control.pid import (
    GRAVITY, OUT, SAT_FLAGS_SIZE, SAT, STATE, PidController, PidGains, attitude_control, constrain_xy,
    desired_frame, pid_control, pid_state_init, rate_control)
from swarmgnc.core.errors import UserError
from swarmgnc.core.jit import njit
from swarmgnc.core.rotations import (
    euler_zyx_to_quat,
    quat_angle_between,
    quat_mul,
    quat_normalize,
    quat_to_euler_zyx,
    quat_to_rot,
)
from swarmgnc.experiments.common import tracking_metrics

MASS = 1.3
J = np.array([0.015, 0.015, 0.025])
T_MAX = 4 * 1.2e-5 * 1100.0**2  # the 'aero' preset's collective limit, 58 N (4.5 m g)
DT = 0.002  # 500 Hz


# ---------------------------------------------------------------------------------------------------
# ideal plant
# ---------------------------------------------------------------------------------------------------

@njit
def _rigid_body_derivative(x, u, mass, Jd):
    """x = [p, v, q, ω] (13); u = [T, τx, τy, τz]. ṗ = v, m v̇ = −T r3 + m g u3, q̇ = ½ q⊗[0, ω],
    J ω̇ = τ − ω × Jω."""
    dx = np.empty(13)
    q = x[6:10]
    w = x[10:13]
    R = quat_to_rot(q)
    for i in range(3):
        dx[i] = x[3 + i]
        dx[3 + i] = -u[0] * R[i, 2] / mass
    dx[5] += GRAVITY
    qd = 0.5 * quat_mul(q, np.array([0.0, w[0], w[1], w[2]]))
    dx[6:10] = qd
    dx[10] = (u[1] - (w[1] * Jd[2] * w[2] - w[2] * Jd[1] * w[1])) / Jd[0]
    dx[11] = (u[2] - (w[2] * Jd[0] * w[0] - w[0] * Jd[2] * w[2])) / Jd[1]
    dx[12] = (u[3] - (w[0] * Jd[1] * w[1] - w[1] * Jd[0] * w[0])) / Jd[2]
    return dx


@njit
def _rk4(x, u, mass, Jd, dt):
    k1 = _rigid_body_derivative(x, u, mass, Jd)
    k2 = _rigid_body_derivative(x + 0.5 * dt * k1, u, mass, Jd)
    k3 = _rigid_body_derivative(x + 0.5 * dt * k2, u, mass, Jd)
    k4 = _rigid_body_derivative(x + dt * k3, u, mass, Jd)
    xn = x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    xn[6:10] = quat_normalize(xn[6:10])
    return xn


@njit
def _simulate(x0, refs, yaws, gains, mass, Jd, t_min, t_max, dt, log_state, plant_mass):
    """Closed loop for refs.shape[0] steps (the plant may be heavier than the controller's nominal
    ``mass``); returns the plant states (N+1, 13), the controller outputs
    (N, OUT.size) and, per step, the velocity and rate integrators (N, 6)."""
    n = refs.shape[0]
    xs = np.empty((n + 1, 13))
    outs = np.empty((n, OUT.size))
    ints = np.empty((n, 6))
    xs[0] = x0
    state = np.zeros(log_state)
    out = np.zeros(OUT.size)
    sat = np.zeros(SAT_FLAGS_SIZE)
    no_acc = np.full(3, np.nan)
    x = x0.copy()
    for k in range(n):
        pid_control(x[0:3], x[3:6], x[6:10], x[10:13], no_acc, refs[k], yaws[k], gains, mass, Jd,
                    t_min, t_max, sat, False, state, dt, out)
        outs[k] = out
        ints[k, 0:3] = state[STATE.vel_int:STATE.vel_int + 3]
        ints[k, 3:6] = state[STATE.rate_int:STATE.rate_int + 3]
        x = _rk4(x, out[0:4], plant_mass, Jd, dt)
        xs[k + 1] = x
    return xs, outs, ints


def run(x0, refs, yaws=None, gains=None, t_max=T_MAX, t_min=0.0, mass=MASS, plant_mass=None):
    gains = gains if gains is not None else PidGains()
    if yaws is None:
        yaws = np.zeros((refs.shape[0], 3))
    return _simulate(np.asarray(x0, dtype=float), refs, yaws, gains.to_array(), mass, J, t_min, t_max, DT,
                     pid_state_init().shape[0], mass if plant_mass is None else plant_mass)


def hover_x0(p=(0.0, 0.0, -1.0), roll=0.0, pitch=0.0, yaw=0.0):
    x = np.zeros(13)
    x[0:3] = p
    x[6:10] = euler_zyx_to_quat(roll, pitch, yaw)
    return x


def constant_refs(p, seconds):
    refs = np.zeros((int(round(seconds / DT)), 5, 3))
    refs[:, 0] = p
    return refs


def circle_refs(speed, radius=1.5, height=1.2, ramp=2.0, laps=4):
    """Circle about the origin at altitude ``height`` (NED z = −height), starting at (radius, 0) in hover;
    the speed ramps linearly over ``ramp`` s. Returns refs (N, 5, 3), time (N,), index of the scored part
    (the laps after the first full-speed lap)."""
    t_lap = 2 * math.pi * radius / speed
    t_end = ramp + laps * t_lap
    t = np.arange(int(round(t_end / DT))) * DT
    ramping = t < ramp
    s = np.where(ramping, 0.5 * speed * t**2 / ramp, speed * (t - 0.5 * ramp))  # arc length
    sd = np.where(ramping, speed * t / ramp, speed)
    sdd = np.where(ramping, speed / ramp, 0.0)
    th = s / radius
    c, sn = np.cos(th), np.sin(th)
    refs = np.zeros((t.size, 5, 3))
    refs[:, 0, 0] = radius * c
    refs[:, 0, 1] = radius * sn
    refs[:, 0, 2] = -height
    refs[:, 1, 0] = -sd * sn
    refs[:, 1, 1] = sd * c
    refs[:, 2, 0] = -sdd * sn - sd**2 / radius * c
    refs[:, 2, 1] = sdd * c - sd**2 / radius * sn
    scored = t >= ramp + t_lap
    return refs, t, scored


def circle_metrics(speed, gains=None):
    refs, _, scored = circle_refs(speed)
    x0 = hover_x0((1.5, 0.0, -1.2))
    xs, _, _ = run(x0, refs, gains=gains)
    x = xs[1:]  # state after each step, compared with the reference of that step's time
    # the state after step k is at time (k+1)·dt; compare it with the reference at that time
    pos, vel = x[:-1, 0:3], x[:-1, 3:6]
    pref, vref = refs[1:, 0], refs[1:, 1]
    sel = scored[1:]
    return tracking_metrics(pos[sel], vel[sel], pref[sel], vref[sel])


# ---------------------------------------------------------------------------------------------------
# position / velocity loops
# ---------------------------------------------------------------------------------------------------

def test_hover_thrust_and_zero_torque_at_rest():
    ctl = PidController(None, MASS, J, T_MAX)
    u = ctl.step([0, 0, -1], [0, 0, 0], [1, 0, 0, 0], [0, 0, 0], [[0, 0, -1]], 0.0)
    assert u[0] == pytest.approx(MASS * GRAVITY, rel=1e-12)
    assert np.abs(u[1:]).max() < 1e-12
    np.testing.assert_allclose(ctl.attitude_setpoint, [1, 0, 0, 0], atol=1e-12)


def test_hover_hold_from_offset_converges():
    target = np.array([0.0, 0.0, -1.0])
    x0 = hover_x0(target + [0.5, -0.3, 0.4], yaw=0.3)
    xs, outs, _ = run(x0, constant_refs(target, 8.0))
    err = np.linalg.norm(xs[:, 0:3] - target, axis=1)
    assert err[0] == pytest.approx(math.sqrt(0.5), rel=1e-9)
    assert err[-1] < 0.01  # within 1 cm after 8 s
    assert np.linalg.norm(xs[-1, 3:6]) < 0.01
    assert outs[-1, 0] == pytest.approx(MASS * GRAVITY, rel=2e-3)
    # the yaw setpoint 0 is reached too
    assert abs(quat_to_euler_zyx(xs[-1, 6:10])[2]) < 0.01


def test_position_step_settles_without_large_overshoot():
    x0 = hover_x0((0.0, 0.0, -1.0))
    target = np.array([2.0, 0.0, -1.0])
    xs, _, _ = run(x0, constant_refs(target, 10.0))
    x = xs[:, 0]
    overshoot = x.max() - 2.0
    # the §5.1 defaults give 11 % (the velocity I and the D on the measured acceleration add to the
    # 4.5 % of the plain P-P cascade); 'not large' is taken as below 15 %
    assert 0.0 < overshoot < 0.15 * 2.0
    t = np.arange(xs.shape[0]) * DT
    outside = np.abs(x - 2.0) > 0.02 * 2.0
    settle = t[np.nonzero(outside)[0][-1]]
    assert settle < 7.0  # measured 6.0 s to the 2 % band
    assert np.abs(xs[:, 1]).max() < 1e-6 and np.abs(xs[:, 2] + 1.0).max() < 0.02  # the other axes stay


def test_velocity_feed_forward_on_a_1_m_s_circle():
    with_ff = circle_metrics(1.0)
    without = circle_metrics(1.0, PidGains(use_velocity_ff=False))
    # without v_ff the position loop alone must produce the 1 m/s: the vehicle lags the reference
    assert without["rmse_xy"] > 0.3
    assert with_ff["rmse_xy"] < 0.1
    assert without["mse_xy"] > 20 * with_ff["mse_xy"]


def test_acceleration_feed_forward_needed_at_3_m_s():
    with_aff = circle_metrics(3.0)
    without = circle_metrics(3.0, PidGains(use_acceleration_ff=False))
    assert with_aff["mse_xy"] < 0.4  # measured 0.31 m² (MATH_SPEC App. B quotes 0.21)
    assert without["mse_xy"] > 5 * with_aff["mse_xy"]


def test_horizontal_speed_limit_gives_priority_to_position_error():
    # the position-error part is kept whole, the feed-forward is shortened to fit
    vx, vy = constrain_xy(0.0, 3.0, 4.0, 0.0, 5.0)
    assert math.hypot(vx, vy) == pytest.approx(5.0)
    assert vy == pytest.approx(3.0) and vx == pytest.approx(4.0)
    vx, vy = constrain_xy(0.0, 3.0, 10.0, 0.0, 5.0)
    assert math.hypot(vx, vy) == pytest.approx(5.0) and vy == pytest.approx(3.0)
    vx, vy = constrain_xy(0.0, 6.0, 10.0, 0.0, 5.0)
    assert (vx, vy) == pytest.approx((0.0, 5.0))
    vx, vy = constrain_xy(1.0, 0.0, 1.0, 1.0, 5.0)  # inside the limit: plain sum
    assert (vx, vy) == pytest.approx((2.0, 1.0))


def test_tilt_limit_respected():
    gains = PidGains(tilt_max_deg=30.0)
    xs, outs, _ = run(hover_x0(), constant_refs([20.0, 0.0, -1.0], 1.0), gains=gains)
    tilt = [math.acos(min(1.0, quat_to_rot(outs[k, 4:8])[2, 2])) for k in range(outs.shape[0])]
    assert max(tilt) == pytest.approx(math.radians(30.0), abs=1e-9)
    # vertical priority: the altitude is held while the axis is on the limit
    assert np.abs(xs[:, 2] + 1.0).max() < 0.05


def test_vertical_anti_windup_while_thrust_saturated():
    # 1.15 m g available, a 4 m climb: the thrust sits on its limit for seconds
    t_max = 1.15 * MASS * GRAVITY
    refs = constant_refs([0.0, 0.0, -5.0], 12.0)
    xs_aw, outs_aw, ints_aw = run(hover_x0(), refs, t_max=t_max)
    xs_no, outs_no, ints_no = run(hover_x0(), refs, t_max=t_max, gains=PidGains(anti_windup=False))
    sat_aw = outs_aw[:, 0] >= t_max - 1e-9
    sat_no = outs_no[:, 0] >= t_max - 1e-9
    assert sat_aw.mean() > 0.1 and sat_no.mean() > 0.1  # the test really saturates (≈ 1.4 s)
    # while saturated, the vertical integrator is frozen with anti-windup and winds up without it
    assert np.abs(ints_aw[sat_aw, 2]).max() < 0.05
    assert ints_no[sat_no, 2].min() < -3.0
    assert np.abs(ints_aw[:, 2]).max() < 0.25 * np.abs(ints_no[:, 2]).max()
    # and the wound-up integrator overshoots the target altitude
    over_aw = -5.0 - xs_aw[:, 2].min()
    over_no = -5.0 - xs_no[:, 2].min()
    assert over_aw < 0.15
    assert over_no > 2 * over_aw + 0.1


def test_horizontal_tracking_anti_windup_under_tilt_limit():
    # a 10 m move with a 15° tilt limit: the acceleration demand is cut for seconds
    refs = constant_refs([10.0, 0.0, -1.0], 12.0)
    xs_aw, _, ints_aw = run(hover_x0(), refs, gains=PidGains(tilt_max_deg=15.0))
    xs_no, _, ints_no = run(hover_x0(), refs, gains=PidGains(tilt_max_deg=15.0, anti_windup=False))
    # without the tracking term the x integrator winds up positive (toward the target) and overshoots
    assert ints_no[:, 0].max() > 3.0
    assert ints_aw[:, 0].max() < 0.1
    over_aw = xs_aw[:, 0].max() - 10.0
    over_no = xs_no[:, 0].max() - 10.0
    assert over_aw < 0.4  # measured 0.22 m
    assert over_no > 5 * over_aw  # measured 4.7 m
    # the price of the tracking term: the integrator it drove negative unwinds slowly (K_vi = 0.4 s⁻²),
    # leaving a 0.2 m tail at 12 s
    assert abs(xs_aw[-1, 0] - 10.0) < 0.3


def test_vertical_integrator_removes_a_mass_error():
    # the vehicle is 40 % heavier than the controller thinks: I_v,z must supply −0.4 g
    xs, _, ints = run(hover_x0(), constant_refs([0.0, 0.0, -1.0], 12.0), plant_mass=1.4 * MASS)
    assert ints[-1, 2] == pytest.approx(-0.4 * GRAVITY, rel=0.02)
    assert abs(xs[-1, 2] + 1.0) < 0.01
    assert np.abs(xs[:, 2] + 1.0).max() < 0.8  # measured sag 0.59 m; at 12 s 6 mm


def test_vertical_integrator_clamped_to_g():
    # 2.5 × the nominal mass would need I_v,z = −1.5 g: the clamp holds it at −g (and the vehicle sinks)
    refs = constant_refs([0.0, 0.0, -1.0], 4.0)
    xs, _, ints = run(hover_x0(), refs, plant_mass=2.5 * MASS)
    assert ints[:, 2].min() == pytest.approx(-GRAVITY, rel=1e-12)
    assert xs[-1, 2] > -1.0 + 0.5
    _, _, ints_no = run(hover_x0(), refs, plant_mass=2.5 * MASS, gains=PidGains(anti_windup=False))
    assert ints_no[:, 2].min() < -1.2 * GRAVITY


# ---------------------------------------------------------------------------------------------------
# attitude / rate loops
# ---------------------------------------------------------------------------------------------------

@njit
def _attitude_sim(q0, q_d, gains, Jd, dt, n):
    """Rotational dynamics only under attitude P + rate PID toward a fixed q_d. Returns the quaternions."""
    x = np.zeros(13)
    x[6:10] = q0
    qs = np.empty((n + 1, 4))
    qs[0] = q0
    state = np.zeros(40)
    sat = np.zeros(8)
    rate_sp = np.empty(3)
    torque = np.empty(3)
    u = np.zeros(4)
    for k in range(n):
        attitude_control(x[6:10], q_d, 0.0, gains, rate_sp)
        rate_control(x[10:13], rate_sp, gains, Jd, sat, False, state, dt, k == 0, torque)
        u[1:4] = torque
        u[0] = 0.0
        x = _rk4(x, u, 1.0, Jd, dt)
        x[0:6] = 0.0  # translation is irrelevant here
        qs[k + 1] = x[6:10]
    return qs


def _tilt_and_yaw_errors(qs, q_d):
    """Angle between the body z axes (rad) and the remaining rotation about the desired z axis (rad)."""
    zd = quat_to_rot(q_d)[:, 2]
    tilt = np.array([math.acos(min(1.0, float(quat_to_rot(q)[:, 2] @ zd))) for q in qs])
    total = np.array([quat_angle_between(q, q_d) for q in qs])
    return tilt, total


def test_attitude_from_30_deg_tilt_converges_with_roll_pitch_priority():
    gains = PidGains().to_array()
    q_d = np.array([1.0, 0.0, 0.0, 0.0])
    q0 = euler_zyx_to_quat(math.radians(30.0), 0.0, math.radians(60.0))
    qs = _attitude_sim(q0, q_d, gains, J, DT, 2500)
    tilt, total = _tilt_and_yaw_errors(qs, q_d)
    assert tilt[0] == pytest.approx(math.radians(30.0), abs=1e-9)
    k05 = int(0.5 / DT)
    # the thrust axis is back within 1° after 0.5 s while half of the 66° total error remains
    assert tilt[k05] < math.radians(1.0)
    assert total[k05] > math.radians(30.0)
    # the thrust axis error never grows (reduced attitude first); everything converges by 5 s
    assert np.all(np.diff(tilt[: k05]) < 1e-6)
    assert total[-1] < math.radians(0.5)
    # without the yaw de-weighting (full attitude error) the thrust axis comes back more slowly
    tilt_full, _ = _tilt_and_yaw_errors(_attitude_sim(q0, q_d, PidGains(yaw_weight=1.0).to_array(), J, DT,
                                                      k05), q_d)
    k03 = int(0.3 / DT)
    assert tilt[k03] < 0.8 * tilt_full[k03]  # measured 2.2° vs 3.8°


def test_yaw_weight_reduces_yaw_authority():
    q_d = np.array([1.0, 0.0, 0.0, 0.0])
    q0 = euler_zyx_to_quat(0.0, 0.0, math.radians(20.0))
    r_full = np.empty(3)
    r_weighted = np.empty(3)
    attitude_control(q0, q_d, 0.0, PidGains(yaw_weight=1.0).to_array(), r_full)
    attitude_control(q0, q_d, 0.0, PidGains(yaw_weight=0.4).to_array(), r_weighted)
    # for a pure yaw error the command scales with w_yaw: 2 sin(0.4·10°) / 2 sin(10°)
    expected = math.sin(math.radians(4.0)) / math.sin(math.radians(10.0))
    assert r_weighted[2] / r_full[2] == pytest.approx(expected, rel=1e-9)
    assert r_full[2] == pytest.approx(-3.0 * 2 * math.sin(math.radians(10.0)), rel=1e-9)
    # closed loop: the lower weight makes the heading converge slower
    n = int(2.0 / DT)
    yaw_full = [quat_to_euler_zyx(q)[2] for q in _attitude_sim(q0, q_d, PidGains(yaw_weight=1.0).to_array(),
                                                                J, DT, n)]
    yaw_w = [quat_to_euler_zyx(q)[2] for q in _attitude_sim(q0, q_d, PidGains(yaw_weight=0.4).to_array(),
                                                             J, DT, n)]
    k1 = int(1.0 / DT)
    assert abs(yaw_full[k1]) < 0.15 * math.radians(20.0)
    assert abs(yaw_w[k1]) > 2.0 * abs(yaw_full[k1])


def test_rate_integrator_respects_allocator_saturation():
    gains = PidGains().to_array()
    rate_sp = np.array([1.0, -1.0, 0.5])
    omega = np.zeros(3)
    torque = np.empty(3)
    sat = np.zeros(SAT_FLAGS_SIZE)
    sat[SAT.tx_pos] = 1.0  # τx cannot grow: a positive roll-rate error must not integrate
    sat[SAT.tx_neg + 2] = 1.0  # τy cannot shrink: a negative pitch-rate error must not integrate
    state = pid_state_init()
    for k in range(100):
        rate_control(omega, rate_sp, gains, J, sat, False, state, DT, k == 0, torque)
    i_w = state[STATE.rate_int:STATE.rate_int + 3]
    assert i_w[0] == 0.0 and i_w[1] == 0.0
    # the yaw axis is free: 100 steps of K_i e dt with the fade factor for 0.5 rad/s
    i_f = 1.0 - (0.5 / math.radians(400.0)) ** 2
    assert i_w[2] == pytest.approx(100 * i_f * 2.0 * 0.5 * DT, rel=1e-9)
    # landed: nothing integrates
    state2 = pid_state_init()
    rate_control(omega, rate_sp, gains, J, np.zeros(SAT_FLAGS_SIZE), True, state2, DT, True, torque)
    assert np.all(state2[STATE.rate_int:STATE.rate_int + 3] == 0.0)
    # the torque is J·K_p·e (no integral yet, D = 0, ω = 0)
    np.testing.assert_allclose(torque, J * np.array([20.0, 20.0, 10.0]) * rate_sp, rtol=1e-12)


def test_desired_frame_matches_yaw_and_thrust_axis():
    Rd = desired_frame(np.array([0.0, 0.0, 1.0]), 0.0)
    np.testing.assert_allclose(Rd, np.eye(3), atol=1e-15)
    r3d = np.array([0.3, -0.2, 0.9])
    r3d /= np.linalg.norm(r3d)
    Rd = desired_frame(r3d, 0.7)
    np.testing.assert_allclose(Rd.T @ Rd, np.eye(3), atol=1e-12)
    assert np.linalg.det(Rd) == pytest.approx(1.0)
    np.testing.assert_allclose(Rd[:, 2], r3d, atol=1e-15)
    # r2d = normalize(r3d × h) is perpendicular to the heading vector h
    h = np.array([math.cos(0.7), math.sin(0.7), 0.0])
    assert abs(Rd[:, 1] @ h) < 1e-15
    # for a level thrust axis the frame is the pure yaw rotation
    np.testing.assert_allclose(desired_frame(np.array([0.0, 0.0, 1.0]), 0.7),
                               quat_to_rot(euler_zyx_to_quat(0.0, 0.0, 0.7)), atol=1e-15)


def test_posvel_divider_holds_setpoints_and_still_tracks():
    gains = PidGains(posvel_divider=5)
    target = np.array([0.5, -0.5, -1.5])
    xs, outs, _ = run(hover_x0(), constant_refs(target, 8.0), gains=gains)
    # the acceleration setpoint changes only every 5th call
    changes = np.nonzero(np.any(np.diff(outs[:, 11:14], axis=0) != 0.0, axis=1))[0] + 1
    assert np.all(changes % 5 == 0)
    assert np.linalg.norm(xs[-1, 0:3] - target) < 0.01


def test_gain_validation():
    with pytest.raises(UserError, match="pid.k_pos"):
        PidGains(k_pos=(1.0, 0.0, 1.0))
    with pytest.raises(UserError, match="pid.yaw_weight"):
        PidGains(yaw_weight=1.5)
    with pytest.raises(UserError, match="pid.tilt_max_deg"):
        PidGains(tilt_max_deg=95.0)
    with pytest.raises(UserError, match="pid.k_vel_i"):
        PidGains(k_vel_i=(0.4, 0.4))
    with pytest.raises(UserError, match="pid.posvel_divider"):
        PidGains(posvel_divider=0)
    with pytest.raises(UserError, match="pid.thrust_max"):
        PidController(None, MASS, J, thrust_max=0.5 * MASS * GRAVITY)
    a = PidGains().to_array()
    assert a.shape == (47,)
    assert a[15] == 0.4  # G_YAW_WEIGHT


def test_controller_reset_and_measured_acceleration():
    ctl = PidController(PidGains(), MASS, J, T_MAX)
    for _ in range(50):
        ctl.step([0.3, 0, -1], [0, 0, 0], [1, 0, 0, 0], [0, 0, 0], [[0, 0, -1]], 0.0, DT)
    assert ctl.velocity_integrator[0] < 0.0  # integrating toward the reference (−x)
    ctl.reset()
    assert np.all(ctl.state == 0.0)
    # the D term acts on a measured acceleration when one is given: a_sp,x = −K_vd · filtered v̇
    u0 = ctl.step([0, 0, -1], [0, 0, 0], [1, 0, 0, 0], [0, 0, 0], [[0, 0, -1]], 0.0, DT, accel=[1.0, 0, 0])
    assert ctl.acceleration_setpoint[0] == pytest.approx(-0.2 * 1.0, rel=1e-12)
    # level body: the thrust is the vertical force demand, projected on the current axis
    assert u0[0] == pytest.approx(MASS * GRAVITY, rel=1e-12)


if __name__ == "__main__":
    for aff in (True, False):
        for speed in (1.0, 3.0, 4.0):
            m = circle_metrics(speed, PidGains(use_acceleration_ff=aff))
            print(f"a_ff={'on ' if aff else 'off'} v={speed:.0f} m/s  MSE_xy={m['mse_xy']:.4f} m²  "
                  f"MSE_vxy={m['mse_vxy']:.4f}  MSE_z={m['mse_z']:.2e}  MSE_vz={m['mse_vz']:.2e}")
