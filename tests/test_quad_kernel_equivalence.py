"""The allocation-free helpers of the quadrotor fast loop give the same numbers as the code they replace."""

from fractions import Fraction

import numpy as np
import pytest

from swarmgnc.control import backstepping as bs
from swarmgnc.control.mixer import SAT, S_X, S_Y, S_Z, allocate
from swarmgnc.core import rng
from swarmgnc.core.rotations import (normalized_quat_to_rot_into, quat_exp, quat_mul, quat_normalize, quat_to_rot,
                                     quat_to_rot_into, rot_apply_into, rot_apply_t_into)
from swarmgnc.guidance.paths import Circle
from swarmgnc.sensors.mocap import _perturb_attitude
from swarmgnc.sim.quad_loop import LOG, QuadSim, QuadSimConfig
from swarmgnc.vehicles.quadrotor import GRAVITY, QuadrotorParams, hover_state, quad_derivative, quad_rk4_step
from swarmgnc.vehicles.wind import WindParams, gust_coefficients, gust_state_new, gust_step, gust_step_cached


def _quats(n, seed):
    g = np.random.default_rng(seed)
    q = g.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1)[:, None], g


def _fma(a, b, c):
    return float(Fraction(float(a)) * Fraction(float(b)) + Fraction(float(c)))


def test_in_place_rotations_equal_their_allocating_twins():
    q, g = _quats(500, 1)
    R = np.empty((3, 3))
    for k in range(q.shape[0]):
        quat_to_rot_into(q[k], R)
        np.testing.assert_array_equal(R, quat_to_rot(q[k]))
        raw = q[k] * g.uniform(0.5, 2.0)  # not unit: the controller normalises the estimate first
        normalized_quat_to_rot_into(raw, R)
        np.testing.assert_array_equal(R, quat_to_rot(quat_normalize(raw)))


def test_rotation_products_are_the_documented_fused_sums():
    q, g = _quats(300, 2)
    out = np.empty(3)
    out_t = np.empty(3)
    for k in range(q.shape[0]):
        R = quat_to_rot(q[k])
        v = g.normal(size=3) * 10.0 ** g.uniform(-4, 3)
        rot_apply_into(R, v, out)
        rot_apply_t_into(R, v, out_t)
        for i in range(3):
            assert out[i] == _fma(R[i, 2], v[2], _fma(R[i, 0], v[0], R[i, 1] * v[1]))
            assert out_t[i] == _fma(R[2, i], v[2], _fma(R[1, i], v[1], R[0, i] * v[0]))
        scale = np.linalg.norm(v)
        np.testing.assert_allclose(out, R @ v, rtol=0, atol=4e-16 * scale)
        np.testing.assert_allclose(out_t, R.T @ v, rtol=0, atol=4e-16 * scale)


@pytest.mark.parametrize("sigma", [0.0035, 1e-14])  # the second takes quat_exp's small-angle branch
def test_mocap_attitude_noise_equals_the_quaternion_composition(sigma):
    q, _ = _quats(200, 3)
    s1 = rng.make_stream(4, "mocap")
    s2 = s1.copy()
    out = np.empty(4)
    for k in range(q.shape[0]):
        _perturb_attitude(q[k], sigma, s1, out)
        ref = quat_normalize(quat_mul(q[k], quat_exp(rng.normal3(s2, sigma))))
        np.testing.assert_array_equal(out, ref)
    np.testing.assert_array_equal(s1, s2)  # the same number of draws


def _allocate_reference(u, P, flags):
    """The allocator as it was written with numpy arrays (before the tuple rewrite)."""
    ct, d, cq = P[0], P[1], P[2]
    lo, hi = P[3] * P[3], P[4] * P[4]
    flags[:] = 0.0
    base_t = 0.25 * u[0] / ct
    rp = np.array([0.25 * (S_X[i] * u[1] + S_Y[i] * u[2]) / (d * ct) for i in range(4)])
    yw = np.array([0.25 * S_Z[i] * u[3] / cq for i in range(4)])
    rp_min, rp_max = rp.min(), rp.max()
    spread = rp_max - rp_min
    if spread > hi - lo:
        scale = (hi - lo) / spread
        rp *= scale
        rp_min *= scale
        rp_max *= scale
        flags[2 if u[1] > 0 else 3] = 1.0 if u[1] != 0 else 0.0
        flags[4 if u[2] > 0 else 5] = 1.0 if u[2] != 0 else 0.0
    t_hi, t_lo = hi - rp_max, lo - rp_min
    if base_t > t_hi:
        base_t = t_hi
        flags[0] = 1.0
    elif base_t < t_lo:
        base_t = t_lo
        flags[1] = 1.0
    k = 1.0
    for i in range(4):
        b = base_t + rp[i]
        if yw[i] > 0.0:
            k = min(k, (hi - b) / yw[i])
        elif yw[i] < 0.0:
            k = min(k, (lo - b) / yw[i])
    if k < 1.0:
        k = max(k, 0.0)
        flags[6 if u[3] > 0.0 else 7] = 1.0
    return np.sqrt(np.clip(base_t + rp + k * yw, lo, hi))


def test_allocator_equals_the_array_version_including_saturation():
    P = QuadrotorParams.preset("aero").allocator_array()
    g = np.random.default_rng(5)
    omega = np.empty(4)
    flags = np.empty(SAT.size)
    flags_ref = np.empty(SAT.size)
    saturated = 0
    for _ in range(2000):
        u = np.array([g.uniform(0.0, 70.0), g.normal(0, 1.5), g.normal(0, 1.5), g.normal(0, 0.3)])
        if g.uniform() < 0.1:
            u[1:3] = 0.0
        allocate(u, P, omega, flags)
        np.testing.assert_array_equal(omega, _allocate_reference(u, P, flags_ref))
        np.testing.assert_array_equal(flags, flags_ref)
        saturated += flags.any()
    assert 200 < saturated < 1900  # both saturated and free cases were exercised


def test_cached_gauss_markov_gusts_equal_gust_step():
    for model in ("gauss_markov", "dryden"):
        W = WindParams(gust_model=model, gust_sigma=(0.5, 0.0, 0.2), gust_scale=(2.0, 3.0, 1.5)).to_array()
        coef = np.empty(6)
        gust_coefficients(W, 1e-3, coef)
        g1, g2 = gust_state_new(), gust_state_new()
        s1 = rng.make_stream(1, "wind")
        s2 = s1.copy()
        for k in range(3000):
            airspeed = 0.5 + 0.001 * k
            gust_step(W, g1, airspeed, 1e-3, s1)
            gust_step_cached(W, g2, airspeed, 1e-3, s2, coef)
        np.testing.assert_array_equal(g1, g2)
        assert np.abs(g1[0]).max() > 0.01


def test_controller_steps_into_work_arrays_equal_the_allocating_ones():
    x = hover_state((0.2, -0.1, -1.0), 0.3)
    x[3:6] = (0.3, -0.2, 0.1)
    x[6:10] *= 1.001  # an estimate that is not exactly unit
    x[10:13] = (0.05, -0.02, 0.1)
    table = Circle(center=(0, 0, -1.2), radius=1.5).to_array()
    gains = bs.BacksteppingGains().to_array()
    settings = bs.path_settings(1.0, 0.5, 0.0, "heading", 0.0)
    J = np.array([0.015, 0.015, 0.025])
    yaw_in = np.zeros(3)
    st1 = bs.init_controller_state(table, x[0:3], 0.3)
    st2 = st1.copy()
    ref1, ref2 = np.zeros((5, 3)), np.zeros((5, 3))
    out1, out2 = np.zeros(bs.OUT.size), np.zeros(bs.OUT.size)
    for k in range(20):
        bs.bs_step_path(x, 0.002 * k, 0.002, table, settings, yaw_in, gains, 1.3, J, st1, ref1, out1)
        bs.bs_step_path_into(x, 0.002 * k, 0.002, table, settings, yaw_in, gains, 1.3, J, st2, ref2, out2,
                             np.empty((3, 3)), np.empty((5, 3)))
    np.testing.assert_array_equal(out1, out2)
    np.testing.assert_array_equal(st1, st2)
    # the trajectory step against its parts: bs_control on the normalised attitude, then disturbance_update
    out3 = np.zeros(bs.OUT.size)
    constant_yaw = bs.path_settings(1.0, 0.5, 0.0, "constant", 0.3)
    yaw = np.array([0.3, 0.0, 0.0])
    for k in range(20):
        bs.bs_step_traj_into(x, 0.002, ref1, yaw_in, constant_yaw, gains, 1.3, J, st2, out2, np.empty((3, 3)))
        dhat = st1[bs.STATE.dhat:bs.STATE.dhat + 3]
        bs.bs_control(x[0:3], x[3:6], quat_to_rot(quat_normalize(x[6:10])), x[10:13], ref1, yaw, dhat.copy(),
                      gains, 1.3, J, out3)
        bs.disturbance_update(dhat, out3[bs.OUT.dhatdot:bs.OUT.dhatdot + 3], 0.5 * 1.3 * GRAVITY, 0.002)
        np.testing.assert_array_equal(out2[:bs.OUT.gamma], out3[:bs.OUT.gamma])
        np.testing.assert_array_equal(st2[bs.STATE.dhat:bs.STATE.dhat + 3], dhat)
    assert np.abs(dhat).max() > 1e-4  # the estimator moved


def test_mocap_update_of_the_state_equals_mocap_update():
    from swarmgnc.sensors.mocap import MocapParams, mocap_update, mocap_update_state, new_buffer
    mp = MocapParams()
    par = mp.to_array()
    b1, b2 = new_buffer(mp), new_buffer(mp)
    s1 = rng.make_stream(3, "mocap")
    s2 = s1.copy()
    x = hover_state((0.1, 0.2, -1.0), 0.4)
    for k in range(500):
        x[0] += 1e-3
        mocap_update(k * 1e-3, x[0:3], x[6:10], par, b1, s1)
        mocap_update_state(k * 1e-3, x, par, b2, s2)
    np.testing.assert_array_equal(b1, b2)
    assert b1[0, 0] == 60  # 120 Hz over 0.5 s


@pytest.mark.parametrize("source", ["truth", "mocap"])
def test_uneven_advance_pieces_equal_one_run(source):
    # the loop counts control and log phases from step0: pieces not aligned to either period must agree
    wind = WindParams(mean=(0.5, 0.0, 0.0), gust_model="gauss_markov", gust_sigma=(0.3, 0.3, 0.1))

    def make():
        return QuadSim(QuadSimConfig(state_source=source, wind=wind, seed=2, control_hz=250, log_hz=100))

    a = make()
    a.set_acceleration_command((0.5, -0.2, 0.0))
    a.advance(600)
    b = make()
    b.set_acceleration_command((0.5, -0.2, 0.0))
    done = 0
    for n in [7, 3, 13, 1, 9] * 100:
        n = min(n, 600 - done)
        if n == 0:
            break
        b.advance(n)
        done += n
    assert done == 600
    np.testing.assert_array_equal(a.x, b.x)
    # every column but the Lyapunov value: quad_advance starts each call with V = 0 until its first
    # control step (a quirk of the loop that predates the counters), so it depends on the call pattern
    keep = np.arange(LOG.size) != LOG.lyap
    np.testing.assert_array_equal(a._rows[:a._log_row, keep], b._rows[:b._log_row, keep])
    assert a._log_row == 60


def _random_states(n, seed):
    p = QuadrotorParams.preset("aero")
    g = np.random.default_rng(seed)
    for _ in range(n):
        x = hover_state(g.normal(size=3), 0.0, p)
        x[3:6] = g.normal(0, 2.0, 3)
        q = g.normal(size=4)
        x[6:10] = q / np.linalg.norm(q)
        x[10:13] = g.normal(0, 1.0, 3)
        x[13:17] = g.uniform(100.0, 1100.0, 4)
        yield p, x, g.uniform(100.0, 1100.0, 4), g.normal(0, 1.0, 3), g.normal(0, 0.5, 3)


def test_quad_derivative_is_the_rigid_body_model():
    # an independent numpy statement of MATH_SPEC Eq. 1 with the forces per rotor: thrust, translational lift
    # and rotor drag at each hub r_i (airspeed v_rel,B + ω × r_i), their moments r_i × F_i, body drag,
    # the gyroscopic torque and motor lag
    hb = QuadrotorParams.preset("hummingbird")
    for k, (p, x, omega_cmd, wind, f_ext) in enumerate(_random_states(200, 6)):
        p = hb if k % 2 else p
        P = p.to_array()
        dx = np.empty(17)
        quad_derivative(x, omega_cmd, wind, f_ext, P, dx)
        R = quat_to_rot(x[6:10])
        w = x[10:13]
        om = x[13:17]
        d = p.moment_arm
        hubs = d * np.array([[1.0, 1.0, 0.0], [1.0, -1.0, 0.0], [-1.0, -1.0, 0.0], [-1.0, 1.0, 0.0]])
        v_rel_b = R.T @ (x[3:6] - wind)
        k_drag = np.array(p.rotor_drag) / (4.0 * p.hover_rotor_speed)
        f_b = -np.array(p.body_drag) * np.linalg.norm(v_rel_b) * v_rel_b
        tau = np.array([0.0, 0.0, p.torque_coeff * (om[0] ** 2 - om[1] ** 2 + om[2] ** 2 - om[3] ** 2)])
        for r, o in zip(hubs, om):
            a = v_rel_b + np.cross(w, r)
            thrust = p.thrust_coeff * o * o + p.translational_lift * (a[0] ** 2 + a[1] ** 2)
            f = -o * k_drag * a - np.array([0.0, 0.0, thrust])
            f_b = f_b + f
            tau = tau + np.cross(r, f)
        acc = (R @ f_b + f_ext) / p.mass + np.array([0.0, 0.0, p.gravity])
        J = np.array(p.inertia)
        h = p.rotor_inertia * (-x[13] + x[14] - x[15] + x[16])
        w_dot = (tau - np.cross(w, J * w) - np.cross(w, np.array([0.0, 0.0, h]))) / J
        q_dot = 0.5 * quat_mul(x[6:10], np.array([0.0, *w]))
        expected = np.concatenate([x[3:6], acc, q_dot, w_dot, (omega_cmd - x[13:17]) / p.motor_time_constant])
        np.testing.assert_allclose(dx, expected, rtol=1e-11, atol=1e-12 * np.abs(expected).max())


def test_rk4_step_equals_the_array_form_of_rk4():
    for p, x, omega_cmd, wind, f_ext in _random_states(100, 7):
        P = p.to_array()
        dt = 1e-3
        # the classic array form (as the kernel was written before it kept the stages in tuples)
        k = np.zeros((4, 17))
        quad_derivative(x, omega_cmd, wind, f_ext, P, k[0])
        quad_derivative(x + 0.5 * dt * k[0], omega_cmd, wind, f_ext, P, k[1])
        quad_derivative(x + 0.5 * dt * k[1], omega_cmd, wind, f_ext, P, k[2])
        quad_derivative(x + dt * k[2], omega_cmd, wind, f_ext, P, k[3])
        expected = x + dt / 6.0 * (k[0] + 2.0 * k[1] + 2.0 * k[2] + k[3])
        expected[6:10] /= np.sqrt(np.sum(expected[6:10] ** 2))
        got = x.copy()
        scratch = np.zeros((5, 17))
        quad_rk4_step(got, omega_cmd, wind, f_ext, P, dt, scratch)
        np.testing.assert_array_equal(got, expected)
        np.testing.assert_array_equal(scratch[0], k[0])  # the accelerometer reads the first stage


@pytest.mark.parametrize("rate, latency", [(120.0, 0.01), (100.0, 0.0), (240.0, 0.05)])
def test_mocap_visible_count_finds_the_sample_mocap_read_finds(rate, latency):
    from swarmgnc.sensors.mocap import (MocapParams, mocap_read_stamped, mocap_row, mocap_update,
                                        mocap_visible_count, new_buffer)
    mp = MocapParams(rate_hz=rate, latency_s=latency)
    par = mp.to_array()
    buf = new_buffer(mp)
    stream = rng.make_stream(5, "mocap")
    p_out, q_out = np.empty(3), np.empty(4)
    count = 0
    changes = 0
    for k in range(3000):
        t = k * 1e-3
        mocap_update(t, (0.001 * k, 0.0, -1.0), (1.0, 0.0, 0.0, 0.0), par, buf, stream)
        stamp = mocap_read_stamped(t, par, buf, p_out, q_out)
        new_count = mocap_visible_count(t, par, buf, count)
        changes += new_count != count
        count = new_count
        if stamp < 0.0:
            assert count == 0
        else:
            row = mocap_row(count - 1)
            assert buf[row, 0] == stamp
            np.testing.assert_array_equal(buf[row, 1:4], p_out)
    # every sample became visible in turn, all but the last latency's worth of them
    assert changes == count >= int(buf[0, 0]) - latency * rate - 1


def test_cached_gust_coefficients_follow_a_change_of_the_wind():
    from swarmgnc.onboard.quadrotor import new_work
    from swarmgnc.sim.quad_loop import WK_GUST, _cached_gust_coefficients
    work = new_work()
    W = WindParams(gust_model="gauss_markov", gust_sigma=(0.5, 0.0, 0.2), gust_scale=(2.0, 3.0, 1.5)).to_array()
    expected = np.empty(6)
    for change in (None, (4, 0.9), (8, 0.5), (3, 0.0)):  # σ_x, τ_y, the model (none)
        if change is not None:
            W[change[0]] = change[1]
        for dt in (1e-3, 2e-3):
            _cached_gust_coefficients(W, dt, work)
            gust_coefficients(W, dt, expected)
            np.testing.assert_array_equal(work[WK_GUST:WK_GUST + 6], expected)
    assert expected.max() == 0.0 and work[WK_GUST] == 0.0  # the last model has no gusts
