"""The SE(3) geometric tracking controller (Lee, Leok & McClamroch, CDC 2010): its attitude error function
and error vectors against plain numpy, its Ω_d / Ω̇_d against finite differences, and closed loops on both
presets (hover, a step, 150° of roll, a circle)."""

import math

import numpy as np
import pytest

from helpers_quad import G, rigid_body_rate
from swarmgnc.control import geometric as geo
from swarmgnc.core.errors import UserError
from swarmgnc.guidance.paths import Circle
from swarmgnc.sim.quad_loop import QuadSim, QuadSimConfig
from swarmgnc.vehicles.quadrotor import PRESETS, hover_state

PRESET_NAMES = ("aero", "hummingbird")


def _rot(q):
    """Hamilton scalar-first quaternion → rotation matrix (body → world)."""
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _random_rotation(rng):
    return _rot(rng.normal(size=4))


def _vee(S):
    return np.array([S[2, 1], S[0, 2], S[1, 0]])


def _hat(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _law(p, v, R, w, ref, yaw, preset="aero", gains=None):
    P = PRESETS[preset]
    J = np.array(P.inertia)
    g = (gains or geo.Se3Gains()).to_array(P.mass, J)
    out = np.zeros(geo.OUT.size)
    geo.se3_control(np.asarray(p, float), np.asarray(v, float), np.ascontiguousarray(R), np.asarray(w, float), ref,
                    np.asarray(yaw, float), g, P.mass, J, 0.0, 1e3, out)
    return out, g, P.mass, J


def test_attitude_error_function_and_vectors_match_the_paper():
    rng = np.random.default_rng(7)
    for _ in range(200):
        R = _random_rotation(rng)
        w = rng.normal(size=3)
        ref = rng.normal(size=(5, 3))
        yaw = rng.normal(size=3)
        out, g, m, J = _law(rng.normal(size=3), rng.normal(size=3), R, w, ref, yaw)
        Rd = out[geo.OUT.rd:geo.OUT.rd + 9].reshape(3, 3)
        wd, wd_dot = out[geo.OUT.wd:geo.OUT.wd + 3], out[geo.OUT.wd_dot:geo.OUT.wd_dot + 3]
        assert np.allclose(Rd.T @ Rd, np.eye(3), atol=1e-12) and np.linalg.det(Rd) > 0
        # the paper's definitions, written here independently
        psi = 0.5 * np.trace(np.eye(3) - Rd.T @ R)
        e_R = 0.5 * _vee(Rd.T @ R - R.T @ Rd)
        e_W = w - R.T @ Rd @ wd
        M = -g[geo.GAINS.kr] * e_R - g[geo.GAINS.kw] * e_W + np.cross(w, J * w) \
            - J * (_hat(w) @ R.T @ Rd @ wd - R.T @ Rd @ wd_dot)
        assert 0.0 <= out[geo.OUT.psi] < 2.0
        assert out[geo.OUT.psi] == pytest.approx(psi, abs=1e-12)
        assert np.allclose(out[geo.OUT.er:geo.OUT.er + 3], e_R, atol=1e-12)
        assert np.allclose(out[geo.OUT.ew:geo.OUT.ew + 3], e_W, atol=1e-12)
        assert np.allclose(out[1:4], M, atol=1e-10)
        # Ψ = 1 − cos θ of the rotation R_dᵀR, and ‖e_R‖² = Ψ (2 − Ψ) (the paper's Prop. 1 bounds rest on it)
        theta = math.acos(np.clip((np.trace(Rd.T @ R) - 1.0) / 2.0, -1.0, 1.0))
        assert psi == pytest.approx(1.0 - math.cos(theta), abs=1e-9)
        assert e_R @ e_R == pytest.approx(psi * (2.0 - psi), abs=1e-9)
        # the thrust axis: b3d along t = k_x e_x + k_v e_v + m g e3 − m ẍ_d, f its projection on b3
        e_x, e_v = out[geo.OUT.ex:geo.OUT.ex + 3], out[geo.OUT.ev:geo.OUT.ev + 3]
        t = g[geo.GAINS.kx] * e_x + g[geo.GAINS.kv] * e_v + m * (np.array([0, 0, G]) - ref[2])
        assert np.allclose(Rd[:, 2], t / np.linalg.norm(t), atol=1e-12)
        assert out[0] == pytest.approx(np.clip(t @ R[:, 2], 0.0, 1e3), abs=1e-9)
        # heading: b1d lies in the vertical plane of (cos ψ, sin ψ, 0)
        assert Rd[:, 1] @ np.array([math.cos(yaw[0]), math.sin(yaw[0]), 0.0]) == pytest.approx(0.0, abs=1e-12)


def test_zero_error_hover_and_at_180_degrees_psi_is_two():
    ref = np.zeros((5, 3))
    out, _, m, _ = _law((0, 0, 0), (0, 0, 0), np.eye(3), (0, 0, 0), ref, (0, 0, 0))
    assert out[0] == pytest.approx(m * G) and np.allclose(out[1:4], 0.0, atol=1e-15) and out[geo.OUT.psi] == 0.0
    upside_down = np.diag([1.0, -1.0, -1.0])  # 180° of roll
    out, *_ = _law((0, 0, 0), (0, 0, 0), upside_down, (0, 0, 0), ref, (0, 0, 0))
    assert out[geo.OUT.psi] == pytest.approx(2.0) and np.allclose(out[geo.OUT.er:geo.OUT.er + 3], 0.0, atol=1e-15)
    assert out[0] == 0.0  # no thrust pointing up-side down: clipped at T_min


def _circle_jet(t, r=1.0, w=2.0, z=-1.0):
    c, s = math.cos(w * t), math.sin(w * t)
    ref = np.zeros((5, 3))
    for k in range(5):
        ref[k, 0] = r * w ** k * [c, -s, -c, s, c][k]
        ref[k, 1] = r * w ** k * [s, c, -s, -c, s][k]
    ref[0, 2] = z
    return ref


@pytest.mark.parametrize("preset", PRESET_NAMES)
def test_desired_rates_are_the_derivatives_of_the_desired_attitude(preset):
    """Ω_d and Ω̇_d (from the reference's jerk and snap and the model's v̇) against central differences of R_d
    and Ω_d along a closed-loop flight of the ideal model, controlled continuously (at every RK4 stage)."""
    P = PRESETS[preset]
    J = np.array(P.inertia)
    g = geo.Se3Gains().to_array(P.mass, J)
    out = np.zeros(geo.OUT.size)

    def control(t, x):
        R = _rot(x[6:10])
        geo.se3_control(x[0:3], x[3:6], R, x[10:13], _circle_jet(t), np.array([0.3 * t, 0.3, 0.0]), g, P.mass, J,
                        0.0, 1e3, out)
        return out.copy()

    x = np.concatenate([[1.2, 0.1, -1.1], [0.0, 1.5, 0.0], [math.cos(0.2), math.sin(0.2), 0.0, 0.0], [0, 0, 0.0]])
    dt = 2e-4
    rows = []
    for k in range(1500):
        t = k * dt
        rows.append(control(t, x))
        x = _rk4(x, t, dt, control, P.mass, J)
    rows = np.array(rows)
    Rd = rows[:, geo.OUT.rd:geo.OUT.rd + 9].reshape(-1, 3, 3)
    wd = rows[:, geo.OUT.wd:geo.OUT.wd + 3]
    wd_dot = rows[:, geo.OUT.wd_dot:geo.OUT.wd_dot + 3]
    worst_w, worst_wdot = 0.0, 0.0
    for k in range(1, len(rows) - 1):
        fd = _vee(Rd[k].T @ (Rd[k + 1] - Rd[k - 1]) / (2 * dt))
        worst_w = max(worst_w, np.max(np.abs(fd - wd[k])))
        worst_wdot = max(worst_wdot, np.max(np.abs((wd[k + 1] - wd[k - 1]) / (2 * dt) - wd_dot[k])))
    assert np.max(np.abs(wd)) > 0.5 and np.max(np.abs(wd_dot)) > 1.0  # a manoeuvre, not a hover
    assert worst_w < 1e-3 * np.max(np.abs(wd))
    assert worst_wdot < 1e-2 * np.max(np.abs(wd_dot))


def _rk4(x, t, dt, control, mass, J):
    def f(tt, xx):
        return rigid_body_rate(xx, control(tt, xx), mass=mass, J=J)

    k1 = f(t, x)
    k2 = f(t + dt / 2, x + dt / 2 * k1)
    k3 = f(t + dt / 2, x + dt / 2 * k2)
    k4 = f(t + dt, x + dt * k3)
    xn = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    xn[6:10] /= np.linalg.norm(xn[6:10])
    return xn


@pytest.mark.parametrize("preset", PRESET_NAMES)
def test_recovers_from_150_degrees_of_roll(preset):
    """The almost-global attitude property (Ψ < 2): from 150° of roll at rest the ideal model comes back level
    and to its hover point. (In QuadSim the loop's attitude recovery takes over past 45°, so this flies the
    paper's model directly, at the simulator's 500 Hz control rate.)"""
    P = PRESETS[preset]
    J = np.array(P.inertia)
    g = geo.Se3Gains().to_array(P.mass, J)
    out = np.zeros(geo.OUT.size)
    ref = np.zeros((5, 3))
    ref[0] = (0.0, 0.0, -2.0)
    a = math.radians(150.0)
    x = np.concatenate([ref[0], [0, 0, 0], [math.cos(a / 2), math.sin(a / 2), 0, 0], [0, 0, 0]])
    t_max = 4 * P.mass * G * 2.0  # generous rotor limits: the test is about the attitude law
    dt, psi = 0.002, []
    for k in range(int(6.0 / dt)):
        geo.se3_control(x[0:3], x[3:6], _rot(x[6:10]), x[10:13], ref, np.zeros(3), g, P.mass, J, 0.0, t_max, out)
        psi.append(out[geo.OUT.psi])
        wrench = out[0:4].copy()
        x = _rk4(x, k * dt, dt, lambda tt, xx: wrench, P.mass, J)
    tilt = math.degrees(math.acos(np.clip(_rot(x[6:10])[2, 2], -1, 1)))
    assert psi[0] == pytest.approx(1.0 - math.cos(a), abs=1e-9)  # 1.87 < 2
    assert max(psi[int(1.0 / dt):]) < 0.05  # level within a second
    assert tilt < 1.0
    assert np.linalg.norm(x[0:3] - ref[0]) < 0.05 and np.linalg.norm(x[3:6]) < 0.05


def _sim(preset, **kw):
    cfg = dict(preset=preset, controller="se3", state_source="truth", ground_z=None)
    cfg.update(kw)
    return QuadSim(QuadSimConfig(**cfg))


@pytest.mark.parametrize("preset", PRESET_NAMES)
def test_hover_hold(preset):
    """On motion capture (its noise, latency and the accelerometer filter) the hover stays within millimetres."""
    sim = _sim(preset, initial_state=hover_state((0.0, 0.0, -1.5), 0.4, PRESETS[preset]), yaw=0.4,
               state_source="mocap")
    log = sim.run(4.0)
    assert np.max(np.linalg.norm(log.p - np.array([0.0, 0.0, -1.5]), axis=1)) < 0.006
    assert np.degrees(np.max(log.tilt)) < 1.0
    yaw = 2.0 * np.arctan2(log.q[:, 3], log.q[:, 0])
    assert np.max(np.abs(yaw - 0.4)) < 0.01


@pytest.mark.parametrize("preset", PRESET_NAMES)
def test_position_step_converges_without_overshoot(preset):
    sim = _sim(preset, initial_state=hover_state((0.0, 0.0, -1.5), 0.0, PRESETS[preset]))
    # the reference jumps by (0.4, −0.2, −0.2) m and stays there (a larger step tilts past the loop's 45°
    # recovery threshold with k_x = 16 m)
    sim.refm_state[0] = (0.4, -0.2, -1.7)
    log = sim.run(5.0)
    target = np.array([0.4, -0.2, -1.7])
    start = np.array([0.0, 0.0, -1.5])
    step = target - start
    progress = (log.p - start) @ step / (step @ step)  # 0 at the start, 1 on the target
    assert np.max(progress) < 1.01  # overshoot below 1 % of the step
    late = log.t > 3.0
    assert np.max(np.linalg.norm(log.p[late] - target, axis=1)) < 0.005
    assert np.degrees(np.max(log.tilt)) < 25.0


@pytest.mark.parametrize("preset", PRESET_NAMES)
def test_circle_tracking_error_is_bounded(preset):
    lap = 2 * math.pi * 1.5 / 3.0
    sim = _sim(preset, path=Circle(center=(0.0, 0.0, -1.2), radius=1.5), speed=3.0, ground_z=0.0)
    log = sim.run(2.0 + 2 * lap)
    err = np.linalg.norm(log.p - log.p_ref, axis=1)
    scored = log.t > 2.0 + lap
    assert np.max(err[scored]) < 0.025
    assert np.max(err) < 0.04
    assert not sim.crashed


def test_gains_derive_from_bandwidths_and_bad_gains_are_refused():
    P = PRESETS["hummingbird"]
    a = geo.Se3Gains(omega_x=3.0, zeta_x=0.5, omega_R=10.0, zeta_R=0.8).to_array(P.mass, P.inertia)
    assert a[geo.GAINS.kx] == pytest.approx(P.mass * 9.0) and a[geo.GAINS.kv] == pytest.approx(P.mass * 3.0)
    assert a[geo.GAINS.kr] == pytest.approx(P.inertia[0] * 100.0) and a[geo.GAINS.kw] == pytest.approx(P.inertia[0] * 16.0)
    b = geo.Se3Gains(k_x=5.0, k_Omega=0.1).to_array(P.mass, P.inertia)
    assert b[geo.GAINS.kx] == 5.0 and b[geo.GAINS.kw] == 0.1
    for bad in (dict(k_x=-1.0), dict(omega_R=0.0), dict(zeta_x=math.nan), dict(drag=(1.0, 2.0))):
        with pytest.raises(UserError):
            geo.Se3Gains(**bad)


def test_scenario_robot_accepts_se3_and_its_gains():
    from swarmgnc.mission.schema import Robot

    r = Robot(id="d1", kind="quadrotor", preset="aero", initial={"position": (0, 0, -1)}, controller="se3",
              gains={"omega_x": 3.0})
    assert r.unknown_parameter() is None
    r = Robot(id="d1", kind="quadrotor", preset="aero", initial={"position": (0, 0, -1)}, controller="se3",
              gains={"k1": 3.0})
    assert "unknown parameter 'k1'" in r.unknown_parameter()
