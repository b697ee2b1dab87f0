"""MATH_SPEC §11 tests 1 (frames) and 2 (mixer), and the plant's physics."""

import math

import numpy as np
import pytest

from swarmgnc.control.mixer import (
    SAT, allocate, mixer_inverse, mixer_matrix)
from swarmgnc.core.errors import UserError
from swarmgnc.core.rotations import euler_zyx_to_quat
from swarmgnc.vehicles.quadrotor import (
    GRAVITY, QuadrotorParams, hover_state, quad_derivative, quad_rk4_step, rotor_wrench, specific_force_body)

ZERO3 = np.zeros(3)


@pytest.fixture(params=["aero", "hummingbird"])
def params(request):
    return QuadrotorParams.preset(request.param)


def test_hover_is_an_equilibrium(params):
    P = params.to_array()
    x = hover_state((0, 0, -1), params=params)
    dx = np.zeros(17)
    quad_derivative(x, x[13:17].copy(), ZERO3, ZERO3, P, dx)
    np.testing.assert_allclose(dx, 0.0, atol=1e-12)  # ṗ = 0, v̇ = 0, ω̇ = 0 with T = m g and R = I
    f = specific_force_body(x, x[13:17].copy(), ZERO3, ZERO3, P, dx)
    np.testing.assert_allclose(f, [0, 0, -params.gravity], atol=1e-12)  # level accelerometer reads [0, 0, −g]


def test_mixer_inverse_is_exact(params):
    P = params.allocator_array()
    np.testing.assert_allclose(mixer_inverse(P) @ mixer_matrix(P), np.eye(4), atol=1e-10)


def test_front_right_rotor_signs(params):
    P = params.to_array()
    u = np.zeros(4)
    rotor_wrench(np.array([500.0, 0, 0, 0]), P, u)
    assert u[0] > 0 and u[1] < 0 and u[2] > 0 and u[3] > 0  # negative roll, positive pitch, positive yaw


def test_allocate_inverts_feasible_wrench(params):
    P = params.to_array()
    u = np.array([params.mass * GRAVITY, 0.02, -0.01, 0.003])
    om, flags = np.zeros(4), np.zeros(SAT.size)
    allocate(u, params.allocator_array(), om, flags)
    back = np.zeros(4)
    rotor_wrench(om, P, back)
    np.testing.assert_allclose(back, u, rtol=1e-9, atol=1e-12)
    assert not flags.any()


def test_allocate_priority_roll_pitch_over_yaw():
    p = QuadrotorParams.preset("aero")
    P = p.to_array()
    A = p.allocator_array()
    om, flags = np.zeros(4), np.zeros(SAT.size)
    u = np.array([p.mass * GRAVITY, 0.5, 0.0, 0.5])  # yaw far beyond the headroom
    allocate(u, A, om, flags)
    back = np.zeros(4)
    rotor_wrench(om, P, back)
    assert flags[SAT.tz_pos] == 1 and flags[SAT.tx_pos] == 0 and flags[SAT.tx_neg] == 0
    assert back[1] == pytest.approx(0.5, rel=1e-9)  # roll kept exactly
    assert back[0] == pytest.approx(u[0], rel=1e-9)  # thrust kept
    assert 0 <= back[3] < 0.5
    assert np.all(om <= p.rotor_speed_max + 1e-9) and np.all(om >= p.rotor_speed_min - 1e-9)
    # thrust beyond the maximum is reduced and flagged
    allocate(np.array([10 * p.max_thrust, 0, 0, 0]), A, om, flags)
    assert flags[SAT.t_high] == 1
    np.testing.assert_allclose(om, p.rotor_speed_max)


def test_free_fall_and_thrust_axis():
    p = QuadrotorParams.preset("aero", rotor_speed_min=0.0, rotor_drag=(0, 0, 0), body_drag=(0, 0, 0))
    P = p.to_array()
    x = hover_state((0, 0, -10), params=p)
    x[13:17] = 0.0
    scratch = np.zeros((5, 17))
    for _ in range(1000):
        quad_rk4_step(x, np.zeros(4), ZERO3, ZERO3, P, 1e-3, scratch)
    assert x[2] == pytest.approx(-10 + 0.5 * GRAVITY, abs=1e-9)
    assert x[5] == pytest.approx(GRAVITY, abs=1e-9)
    # a 30° roll (right side down) tilts the thrust to push east (+y)
    x = hover_state((0, 0, -10), params=p)
    x[6:10] = euler_zyx_to_quat(math.radians(30), 0, 0)
    dx = np.zeros(17)
    quad_derivative(x, x[13:17].copy(), ZERO3, ZERO3, P, dx)
    assert dx[4] == pytest.approx(GRAVITY * math.tan(0) + math.sin(math.radians(30)) * GRAVITY, rel=1e-9)


def test_drag_opposes_relative_wind_and_energy():
    p = QuadrotorParams.preset("aero")
    P = p.to_array()
    x = hover_state(params=p)
    dx = np.zeros(17)
    quad_derivative(x, x[13:17].copy(), np.array([3.0, 0, 0]), ZERO3, P, dx)
    assert dx[3] > 0  # wind from the south pushes north
    x[3] = 3.0
    quad_derivative(x, x[13:17].copy(), np.array([3.0, 0, 0]), ZERO3, P, dx)
    assert abs(dx[3]) < 1e-12  # moving with the air: no drag


def test_gyroscopic_torque_sign():
    # rotors spinning with net angular momentum h along +z_B; body rolling at p: τ_gyro = h [−q, p, 0] → +y
    p = QuadrotorParams.preset("aero", rotor_drag=(0, 0, 0), body_drag=(0, 0, 0))
    P = p.to_array()
    x = hover_state(params=p)
    x[13:17] = [400.0, 600.0, 400.0, 600.0]  # CW rotors faster: h = J_m (−400 + 600 − 400 + 600) > 0
    x[10] = 1.0
    dx = np.zeros(17)
    cmd = x[13:17].copy()
    quad_derivative(x, cmd, ZERO3, ZERO3, P, dx)
    h = p.rotor_inertia * 400.0
    assert dx[11] == pytest.approx(h * 1.0 / p.inertia[1], rel=1e-9)


def _rates_only(p, w):
    x = hover_state(params=p)
    x[10:13] = w
    dx = np.zeros(17)
    quad_derivative(x, x[13:17].copy(), ZERO3, ZERO3, p.to_array(), dx)
    return dx


def test_rotor_drag_at_the_hubs_damps_the_body_rates():
    # at hover speed Ω_h with k = D_r / 4Ω_h: a roll rate p moves the hubs at ±p d along z_B, so
    # τx = −D_rz d² p; a yaw rate r moves them tangentially at r √2 d, so τz = −2 D_rx d² r (our derivation,
    # the time constants RotorPy's Hummingbird shows: J_x / (D_rz d²) ≈ 0.58 s, J_z / (2 D_rx d²) ≈ 1.09 s)
    p = QuadrotorParams.preset("hummingbird", rotor_inertia=0.0)
    d = p.moment_arm
    dx = _rates_only(p, (0.5, 0.0, 0.0))
    assert dx[10] == pytest.approx(-p.rotor_drag[2] * d * d * 0.5 / p.inertia[0], rel=1e-12)
    assert p.inertia[0] / (p.rotor_drag[2] * d * d) == pytest.approx(0.58, abs=0.01)
    assert dx[11] == pytest.approx(0.0, abs=1e-12) and dx[12] == pytest.approx(0.0, abs=1e-12)
    dx = _rates_only(p, (0.0, 0.0, 0.5))
    assert dx[12] == pytest.approx(-2.0 * p.rotor_drag[0] * d * d * 0.5 / p.inertia[2], rel=1e-12)
    assert p.inertia[2] / (2.0 * p.rotor_drag[0] * d * d) == pytest.approx(1.09, abs=0.01)
    # no rotor drag, no damping: only the rigid body's ω × Jω (zero about a principal axis)
    bare = QuadrotorParams.preset("hummingbird", rotor_inertia=0.0, rotor_drag=(0, 0, 0))
    assert np.all(_rates_only(bare, (0.5, 0.0, 0.0))[10:13] == 0.0)


def test_rotor_drag_scales_with_each_rotors_speed():
    # a yaw rate at unequal rotor speeds: the fast pair's hub drag dominates and leaves a net side force
    p = QuadrotorParams.preset("aero", body_drag=(0, 0, 0))
    x = hover_state(params=p)
    x[12] = 1.0
    x[13:17] = [600.0, 400.0, 400.0, 600.0]  # front-right and rear-right fast
    dx = np.zeros(17)
    quad_derivative(x, x[13:17].copy(), ZERO3, ZERO3, p.to_array(), dx)
    kx = p.rotor_drag_coeff[0]
    d = p.moment_arm
    # the hubs' x airspeed is −r y_i with y = (+d, −d, −d, +d):
    # Σ −k_x Ω_i (−r y_i) = k_x r d (Ω1 − Ω2 − Ω3 + Ω4)
    assert dx[3] * p.mass == pytest.approx(kx * 1.0 * d * (600 - 400 - 400 + 600), rel=1e-9)


def test_translational_lift_adds_thrust_with_airspeed():
    p = QuadrotorParams.preset("hummingbird")
    assert p.translational_lift == 3.39e-3 and p.gravity == 9.81
    x = hover_state(params=p)
    x[3] = 2.0  # flying north level at 2 m/s in still air: each rotor's thrust gains k_h u²
    dx = np.zeros(17)
    quad_derivative(x, x[13:17].copy(), ZERO3, ZERO3, p.to_array(), dx)
    assert dx[5] == pytest.approx(-4.0 * p.translational_lift * 4.0 / p.mass, rel=1e-9)
    assert dx[3] == pytest.approx(-(p.rotor_drag[0] * 2.0 + p.body_drag[0] * 4.0) / p.mass, rel=1e-9)
    with pytest.raises(UserError, match="translational_lift"):
        QuadrotorParams.preset("aero", translational_lift=-1.0)
    with pytest.raises(UserError, match="gravity"):
        QuadrotorParams.preset("aero", gravity=0.0)


def test_motor_lag_time_constant():
    p = QuadrotorParams.preset("hummingbird")
    P = p.to_array()
    x = hover_state(params=p)
    x[13:17] = 400.0
    scratch = np.zeros((5, 17))
    cmd = np.full(4, 500.0)
    steps = int(round(p.motor_time_constant / 1e-4))
    for _ in range(steps):
        quad_rk4_step(x, cmd, ZERO3, ZERO3, P, 1e-4, scratch)
    assert x[13] == pytest.approx(500 - 100 * math.exp(-1), rel=1e-6)


def test_presets_and_overrides():
    hb = QuadrotorParams.preset("hummingbird")
    assert hb.mass == 0.5 and hb.inertia == (3.65e-3, 3.68e-3, 7.03e-3)
    assert hb.moment_arm == pytest.approx(0.17 / math.sqrt(2))
    assert QuadrotorParams.preset("aero", mass=1.5).mass == 1.5
    with pytest.raises(UserError, match="quadrotor.mass"):
        QuadrotorParams.preset("aero", mass=-1)
    with pytest.raises(UserError, match="unknown preset"):
        QuadrotorParams.preset("nope")
    with pytest.raises(UserError, match="quadrotor.masss"):
        QuadrotorParams.preset("aero", masss=1)
    with pytest.raises(UserError, match="not enough to lift"):
        QuadrotorParams.preset("aero", mass=10)


def test_rk4_step_is_the_array_form_of_its_stages_bit_for_bit(params):
    """quad_rk4_step (stages as tuples, the derivative inlined) does exactly the operations of RK4 written with
    quad_derivative on arrays: every bit of the state and of the first stage agrees."""
    rng = np.random.default_rng(3)
    P = params.to_array()
    scratch = np.zeros((5, 17))
    for i in range(200):
        x0 = hover_state(rng.uniform(-5, 5, 3), rng.uniform(-3, 3), params)
        x0[3:6] = rng.normal(0, 3, 3)
        x0[6:10] = rng.normal(size=4)
        x0[6:10] /= np.linalg.norm(x0[6:10])
        x0[10:13] = rng.normal(0, 2, 3)
        x0[13:17] *= rng.uniform(0.5, 1.5, 4)
        cmd = rng.uniform(params.rotor_speed_min, params.rotor_speed_max, 4)
        wind = rng.normal(0, 3, 3) * (i % 2)
        f_ext = rng.normal(0, 2, 3) * (i % 3 == 0)
        dt = (1e-3, 2e-3, 1e-4)[i % 3]
        k = [np.zeros(17) for _ in range(4)]
        quad_derivative(x0, cmd, wind, f_ext, P, k[0])
        quad_derivative(x0 + 0.5 * dt * k[0], cmd, wind, f_ext, P, k[1])
        quad_derivative(x0 + 0.5 * dt * k[1], cmd, wind, f_ext, P, k[2])
        quad_derivative(x0 + dt * k[2], cmd, wind, f_ext, P, k[3])
        expect = x0 + dt / 6.0 * (k[0] + 2.0 * k[1] + 2.0 * k[2] + k[3])
        q = expect[6:10]
        expect[6:10] = q / math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        x = x0.copy()
        quad_rk4_step(x, cmd, wind, f_ext, P, dt, scratch)
        assert np.array_equal(x, expect), f"case {i}: {x - expect}"
        assert np.array_equal(scratch[0], k[0])
