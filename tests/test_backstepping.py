"""Quadrotor backstepping controller (MATH_SPEC §3, §11 tests 3 and 4) on the ideal rigid body."""

import math

import numpy as np
import pytest

from helpers_quad import G, J_DIAG, MASS, rk4_step, state13
from swarmgnc.control.backstepping import (
    FLAG_NMIN,
    FLAG_TCLIP,
    OUT,
    BacksteppingController,
    BacksteppingGains,
    bs_control,
    disturbance_rate,
    disturbance_update,
)
from swarmgnc.core.errors import UserError
from swarmgnc.core.rotations import euler_zyx_to_quat, euler_zyx_to_rot, quat_to_rot, rot_to_euler_zyx
from swarmgnc.guidance.paths import Circle, SmoothSquare, SplinePath
from swarmgnc.guidance.reference_model import ReferenceModel

RADIUS, SPEED = 1.5, 3.0


def circle_ref(t):
    """Time jet of a 3 m/s circle of radius 1.5 m at 1 m altitude (NED)."""
    w = SPEED / RADIUS
    r = np.zeros((5, 3))
    for k in range(5):
        a = w * t + 0.5 * math.pi * k
        r[k, 0] = RADIUS * w ** k * math.cos(a)
        r[k, 1] = RADIUS * w ** k * math.sin(a)
    r[0, 2] = -1.0
    return r


def yaw_ref(t):
    """ψ_d = 0.3 sin(0.5 t) and its two derivatives (MATH_SPEC App. B)."""
    return np.array([0.3 * math.sin(0.5 * t), 0.15 * math.cos(0.5 * t), -0.075 * math.sin(0.5 * t)])


@pytest.fixture(scope="module")
def continuous_circle_run():
    """Closed loop with the controller evaluated inside every RK4 stage (continuous-time control,
    no disturbance, k_d = 0): the setting in which §3.7 promises V̇ ≤ 0 exactly."""
    gains = BacksteppingGains(k_d=0.0).to_array()
    dt, n = 1e-3, 4000
    out = np.zeros(OUT.size)
    dhat = np.zeros(3)
    x = state13([0.5, 1.0, -0.3], q=euler_zyx_to_quat(0.2, -0.1, 1.0))
    clock = {"t": 0.0}

    def control(frac, xs):
        ts = clock["t"] + frac * dt
        R = quat_to_rot(xs[6:10] / np.linalg.norm(xs[6:10]))
        bs_control(xs[0:3].copy(), xs[3:6].copy(), R, xs[10:13].copy(), circle_ref(ts), yaw_ref(ts),
                   dhat, gains, MASS, J_DIAG, out)
        return out[OUT.t:OUT.t + 4].copy()

    rec = np.empty((n, OUT.size))
    for i in range(n):
        control(0.0, x)
        rec[i] = out
        x = rk4_step(x, dt, control)
        clock["t"] += dt
    return dt, rec, x


def test_hover_with_zero_error_gives_weight_and_no_torque():
    gains = BacksteppingGains().to_array()
    out = np.zeros(OUT.size)
    for psi in (0.0, 0.7, -2.5):
        ref = np.zeros((5, 3))
        ref[0] = [1.0, -2.0, -3.0]
        R = euler_zyx_to_rot(0.0, 0.0, psi)
        bs_control(ref[0].copy(), np.zeros(3), R, np.zeros(3), ref, np.array([psi, 0.0, 0.0]),
                   np.zeros(3), gains, MASS, J_DIAG, out)
        assert out[OUT.t] == pytest.approx(MASS * G, rel=1e-12)
        assert np.abs(out[OUT.tau:OUT.tau + 3]).max() < 1e-12
        assert out[OUT.v] < 1e-20


def test_lyapunov_function_never_increases(continuous_circle_run):
    dt, rec, _ = continuous_circle_run
    V = rec[:, OUT.v]
    dV = np.diff(V)
    assert np.all(dV <= 1e-9 * V[:-1]), f"max relative increase {np.max(dV / V[:-1]):.3g}"
    assert V[0] > 10.0  # a real transient: 1.1 m position error, 1 rad yaw error, tilted start
    assert V[-1] < 1e-5 * V[0]
    assert np.linalg.norm(rec[-1, OUT.e1:OUT.e1 + 3]) < 2e-3


def test_lyapunov_derivative_is_the_closed_form_of_section_3_7(continuous_circle_run):
    """dV/dt along the trajectory equals −k1[σ;e2]ᵀ[[1,−½],[−½,k2]][σ;e2] − k3‖Π⊥Rᵀr3d‖² − k4‖e4‖²:
    an exact-cancellation check that catches any term missing from the cascade (e.g. −T_d S(ω)Rᵀe2)."""
    dt, rec, _ = continuous_circle_run
    V = rec[:, OUT.v]
    numeric = (V[2:] - V[:-2]) / (2 * dt)
    analytic = rec[1:-1, OUT.vdot]
    assert np.all(analytic <= 0.0)
    assert np.max(np.abs(numeric - analytic) / np.maximum(np.abs(analytic), 1e-9)) < 2e-3


@pytest.mark.parametrize("value,rate", [(OUT.tvec, OUT.tvec_dot), (OUT.tvec_dot, OUT.tvec_ddot), (OUT.t, OUT.tdot),
                                        (OUT.omega_d, OUT.omega_d_dot)],
                         ids=["t_d", "t_d_dot", "T", "omega_d"])
def test_jets_match_finite_differences(continuous_circle_run, value, rate):
    dt, rec, _ = continuous_circle_run
    width = 1 if value == OUT.t else 3
    f = rec[:, value:value + width]
    analytic = rec[1:-1, rate:rate + width]
    numeric = (f[2:] - f[:-2]) / (2 * dt)
    scale = np.abs(analytic).max()
    assert scale > 1.0
    # central differences at 1 kHz along the transient: O(dt²) ≈ 2e-4 of the scale is expected;
    # a missing term (p⁗, d/dt of T_d, a sign) gives errors of order the scale
    assert np.abs(numeric - analytic).max() < 1e-3 * scale


def test_yaw_tracks_time_varying_reference(continuous_circle_run):
    _, rec, x = continuous_circle_run
    R = quat_to_rot(x[6:10])
    # R_d's x axis is the yaw direction h projected on the plane normal to the thrust axis (§3.4)
    psi_d = yaw_ref(4.0)[0]
    h = np.array([math.cos(psi_d), math.sin(psi_d), 0.0])
    r1_d = h - np.dot(h, R[:, 2]) * R[:, 2]
    r1_d /= np.linalg.norm(r1_d)
    assert np.linalg.norm(R[:, 0] - r1_d) < 1e-3
    assert np.degrees(math.acos(R[2, 2])) > 20.0  # banked on the circle, so the projection matters


def run_path(ctrl, x, t_end, dt=2e-3, force=None):
    """ZOH closed loop at the controller rate through the Python class; returns the error history."""
    n = int(round(t_end / dt))
    errs = np.empty(n)
    V = np.empty(n)
    for i in range(n):
        w = ctrl.step(x, i * dt, dt)
        errs[i] = np.linalg.norm(ctrl.out[OUT.e1:OUT.e1 + 3])
        V[i] = ctrl.out[OUT.v]
        x = rk4_step(x, dt, lambda frac, xs: w, force=force)
    return x, errs, V


def test_path_following_circle_with_timing_law_and_heading():
    circle = Circle(center=(0.0, 0.0, -1.0), radius=RADIUS)
    ctrl = BacksteppingController(BacksteppingGains(k_d=0.0), MASS, J_DIAG, path=circle, v_ref=SPEED,
                                  yaw_mode="heading", ramp_time=2.0)
    x0 = state13([1.0, 1.2, -0.6])
    ctrl.reset(x0)
    assert ctrl.gamma[0] == pytest.approx(circle.closest_gamma(x0[:3]), abs=1e-9)
    x, errs, V = run_path(ctrl, x0, 6.0)
    assert ctrl.gamma[1] == pytest.approx(SPEED, abs=1e-2)  # γ̇ → v_ref (arc-length path)
    # 500 Hz zero-order hold on an ideal model: a few 1e-5 m remain (measured 3e-5 m)
    assert errs[-500:].max() < 2e-4
    assert V[-1] < 1e-6 * V[0]
    # the body x axis points along the path tangent
    tangent = circle.jet(ctrl.gamma[0])[1]
    heading = rot_to_euler_zyx(quat_to_rot(x[6:10]))[2]
    assert abs((heading - math.atan2(tangent[1], tangent[0]) + math.pi) % (2 * math.pi) - math.pi) < 0.02


def test_square_path_with_along_track_timing_term():
    """The C⁴ square at 3 m/s with the seed-like timing law (w_at = 1): corners are tracked closely."""
    square = SmoothSquare(side=3.0, z=-1.0, corner_radius=0.5)
    ctrl = BacksteppingController(BacksteppingGains(k_d=0.0, w_at=1.0), MASS, J_DIAG, path=square,
                                  v_ref=SPEED, yaw_mode="heading", ramp_time=2.0)
    _, errs, _ = run_path(ctrl, state13([1.0, 1.2, -0.6]), 8.0)
    assert errs[-1000:].max() < 0.01  # measured 2.4 mm over the last 2 s (several corners)
    assert ctrl.gamma[0] > 1.5 * square.period  # it kept going round
    assert int(ctrl.out[OUT.flags]) == 0


def test_disturbance_estimator_lowers_the_steady_error_in_constant_wind():
    force = np.array([0.0, 2.0, 0.5])  # N, a constant wind force unknown to the controller
    circle = Circle(center=(0.0, 0.0, -1.0), radius=RADIUS)
    mean_err = {}
    for k_d in (0.0, 2.0):
        ctrl = BacksteppingController(BacksteppingGains(k_d=k_d), MASS, J_DIAG, path=circle, v_ref=SPEED,
                                      ramp_time=2.0)
        _, errs, _ = run_path(ctrl, state13([1.5, 0.0, -1.0]), 8.0, force=force)
        mean_err[k_d] = errs[-1000:].mean()
        if k_d > 0:
            assert np.linalg.norm(ctrl.dhat - force) < 0.25 * np.linalg.norm(force)
    assert mean_err[0.0] > 0.15  # without integral action: ≈ ‖d‖/(m K_p)
    assert mean_err[2.0] < 0.4 * mean_err[0.0]


def test_projection_keeps_the_estimate_bounded():
    d_max = 1.0
    dhat = np.array([0.6, 0.8, 0.0])  # on the boundary
    rate = np.empty(3)
    disturbance_rate(dhat, np.array([1.0, 1.0, 0.0]), 2.0, d_max, rate)  # pushes outward
    assert abs(np.dot(rate, dhat)) < 1e-12
    assert np.linalg.norm(rate) > 0.1  # the tangential part is kept
    disturbance_rate(dhat, np.array([-1.0, 0.0, 0.0]), 2.0, d_max, rate)  # inward: untouched
    assert np.allclose(rate, [-2.0, 0.0, 0.0])
    d = dhat.copy()
    disturbance_update(d, np.array([5.0, 5.0, 0.0]), d_max, 0.1)
    assert np.linalg.norm(d) == pytest.approx(d_max)


def test_trajectory_mode_follows_the_reference_model():
    rm = ReferenceModel(omega_f=8.0, p0=(0.0, 0.0, -1.0))
    ctrl = BacksteppingController(BacksteppingGains(k_d=0.0), MASS, J_DIAG, yaw_mode="heading")
    x = state13([0.0, 0.0, -1.0])
    dt = 2e-3
    errs = []
    for i in range(2000):
        t = i * dt
        a_cmd = np.array([1.5, 0.0, 0.0]) if t < 2.0 else np.array([-1.5, 0.5, -0.2])
        ref = rm.step(a_cmd, dt)
        w = ctrl.step(x, t, dt, ref=ref)
        errs.append(np.linalg.norm(ctrl.out[OUT.e1:OUT.e1 + 3]))
        x = rk4_step(x, dt, lambda frac, xs: w)
    assert max(errs) < 0.01
    assert np.linalg.norm(x[3:6] - rm.state[1]) < 0.01
    # heading mode: the nose turned toward the reference velocity
    heading = rot_to_euler_zyx(quat_to_rot(x[6:10]))[2]
    v = rm.state[1]
    assert abs((heading - math.atan2(v[1], v[0]) + math.pi) % (2 * math.pi) - math.pi) < 0.05


def test_open_path_stops_at_the_end():
    path = SplinePath([[0.0, 0.0, -1.0], [2.0, 1.0, -1.5], [4.0, 0.0, -1.0]])
    ctrl = BacksteppingController(BacksteppingGains(), MASS, J_DIAG, path=path, v_ref=1.5, ramp_time=1.0)
    x, _, _ = run_path(ctrl, state13([0.0, 0.0, -1.0]), 8.0)
    assert np.linalg.norm(x[0:3] - [4.0, 0.0, -1.0]) < 0.05
    assert np.linalg.norm(x[3:6]) < 0.05


def test_thrust_guards():
    out = np.zeros(OUT.size)
    ref = np.zeros((5, 3))
    ref[2] = [0.0, 0.0, G]  # the reference falls freely: t_d = 0
    gains = BacksteppingGains(k_d=0.0)
    bs_control(np.zeros(3), np.zeros(3), np.eye(3), np.zeros(3), ref, np.zeros(3), np.zeros(3),
               gains.to_array(), MASS, J_DIAG, out)
    assert int(out[OUT.flags]) & FLAG_NMIN
    assert out[OUT.t] == pytest.approx(MASS * gains.n_min)
    assert np.allclose(out[OUT.r3d:OUT.r3d + 3], [0.0, 0.0, 1.0])
    ref[2] = [0.0, 0.0, -3 * G]  # a 3 g climb with T_max = 2 m g
    bs_control(np.zeros(3), np.zeros(3), np.eye(3), np.zeros(3), ref, np.zeros(3), np.zeros(3),
               BacksteppingGains(t_max=2 * MASS * G).to_array(), MASS, J_DIAG, out)
    assert int(out[OUT.flags]) & FLAG_TCLIP
    assert out[OUT.t] == pytest.approx(2 * MASS * G)


def test_gain_validation():
    with pytest.raises(UserError, match="k2"):
        BacksteppingGains(k2=0.25)
    with pytest.raises(UserError, match="k1"):
        BacksteppingGains(k1=-1.0)
    with pytest.raises(UserError, match="k_d"):
        BacksteppingGains(k_d=-0.1)
    with pytest.raises(UserError, match="w_at"):
        BacksteppingGains(w_at=0.5)
    with pytest.raises(UserError, match="yaw_mode"):
        BacksteppingController(yaw_mode="sideways")
