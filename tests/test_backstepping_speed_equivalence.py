"""The compiled backstepping kernels against a plain-numpy transcription of MATH_SPEC §3.3 (steps 1–21).

The kernels carry 3-vectors as tuples so that a call allocates (almost) nothing; the reference below keeps
the vector form of the spec, so the two must agree to rounding on arbitrary states, guards included
(thrust-direction guard n_min, t_d = 0, tilt past 90°, thrust clip, estimator projection on the ball).
The step kernels are checked against the same computation composed from the public pieces.
"""

import math

import numpy as np
import pytest

from swarmgnc.control import backstepping as bs
from swarmgnc.core.rotations import quat_to_rot
from swarmgnc.guidance.paths import Circle, SplinePath, path_jet

MASS = 1.3
J_DIAG = np.array([0.015, 0.015, 0.025])
U3 = np.array([0.0, 0.0, 1.0])


# ---- reference: the law in vector form ---------------------------------------------------------

def ref_sigma_jet(x, p_max, ell):
    """σ and its derivatives for x = (e1, ė1, ë1, e⃛1)."""
    a0, a1, a2, a3 = (xi / ell for xi in x)
    s = 1.0 / math.sqrt(1.0 + a0 @ a0)
    u = a0 @ a1
    ud = a1 @ a1 + a0 @ a2
    udd = 3.0 * (a1 @ a2) + a0 @ a3
    sd = -s ** 3 * u
    sdd = 3.0 * s ** 5 * u * u - s ** 3 * ud
    sddd = -15.0 * s ** 7 * u ** 3 + 9.0 * s ** 5 * u * ud - s ** 3 * udd
    return (p_max * s * a0, p_max * (sd * a0 + s * a1), p_max * (sdd * a0 + 2 * sd * a1 + s * a2),
            p_max * (sddd * a0 + 3 * sdd * a1 + 3 * sd * a2 + s * a3))


def ref_normalize_jet(t0, t1, t2):
    n = np.linalg.norm(t0)
    u0 = t0 / n
    u1 = (t1 - u0 * (u0 @ t1)) / n
    u2 = (t2 - (u1 @ t1 + u0 @ t2) * u0 - 2.0 * (u0 @ t1) * u1) / n
    return u0, u1, u2


def ref_frame_jet(r3d, r3d1, r3d2, psi, psi1, psi2):
    h = np.array([math.cos(psi), math.sin(psi), 0.0])
    hp = np.array([-math.sin(psi), math.cos(psi), 0.0])
    h1 = psi1 * hp
    h2 = psi2 * hp - psi1 ** 2 * h
    r2 = ref_normalize_jet(np.cross(r3d, h), np.cross(r3d1, h) + np.cross(r3d, h1),
                           np.cross(r3d2, h) + 2 * np.cross(r3d1, h1) + np.cross(r3d, h2))
    r1 = (np.cross(r2[0], r3d), np.cross(r2[1], r3d) + np.cross(r2[0], r3d1),
          np.cross(r2[2], r3d) + 2 * np.cross(r2[1], r3d1) + np.cross(r2[0], r3d2))
    return [np.column_stack([r1[k], r2[k], (r3d, r3d1, r3d2)[k]]) for k in range(3)]


def vex_antisym(M):
    return 0.5 * np.array([M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]])


def su3(x):
    return np.cross(U3, x)


def su3_sq(x):
    return np.cross(U3, np.cross(U3, x))


def reference_out(p, v, R, w, ref, yaw, dhat, g, m, J):
    """bs_control's ``out`` array (the O_* entries it fills) computed in vector form."""
    k1, k2, p_max, ell = g[bs.GAINS.k1], g[bs.GAINS.k2], g[bs.GAINS.p_max], g[bs.GAINS.l_sigma]
    k3, k4, l1, l2, k_d = g[bs.GAINS.k3], g[bs.GAINS.k4], g[bs.GAINS.l1], g[bs.GAINS.l2], g[bs.GAINS.k_d]
    d_max = g[bs.GAINS.dmax] if g[bs.GAINS.dmax] > 0 else 0.5 * m * bs.GRAVITY
    gu3 = bs.GRAVITY * U3
    z = np.zeros(3)
    flags = 0
    e1, e1d = p - ref[0], v - ref[1]                                       # 1
    sig, sigd, _, _ = ref_sigma_jet((e1, e1d, z, z), p_max, ell)           # 2
    e2 = sig + e1d / k1                                                    # 3
    dhat_dot = k_d * e2
    if dhat @ dhat >= d_max ** 2 and dhat @ dhat > 0 and dhat @ dhat_dot > 0:
        dhat_dot = dhat_dot - dhat * (dhat @ dhat_dot) / (dhat @ dhat)
    td = k1 ** 2 * k2 * e2 + k1 * sigd + gu3 + dhat / m - ref[2]           # 4
    n_raw = np.linalg.norm(td)
    if n_raw < g[bs.GAINS.n_min]:
        flags |= bs.FLAG_NMIN
    T_d = m * max(n_raw, g[bs.GAINS.n_min])
    r3d, n_dir = (td / n_raw, n_raw) if n_raw > 1e-9 else (U3, g[bs.GAINS.n_min])
    r3 = R[:, 2]
    T = T_d * (r3 @ r3d)                                                   # 5
    e1dd = -T * r3 / m + gu3 + dhat / m - ref[2]                           # 6
    sigdd = ref_sigma_jet((e1, e1d, e1dd, z), p_max, ell)[2]               # 7
    e2d = sigd + e1dd / k1
    td1 = k1 ** 2 * k2 * e2d + k1 * sigdd + dhat_dot / m - ref[3]          # 8
    T_d_dot = m * (r3d @ td1) if not flags & bs.FLAG_NMIN else 0.0
    r3d1 = (td1 - r3d * (r3d @ td1)) / n_dir
    r3_dot = R @ np.cross(w, U3)                                           # 9
    T_dot = T_d_dot * (r3 @ r3d) + T_d * (r3_dot @ r3d + r3 @ r3d1)
    e1ddd = -(T_dot * r3 + T * r3_dot) / m + dhat_dot / m - ref[3]         # 10
    sigddd = ref_sigma_jet((e1, e1d, e1dd, e1ddd), p_max, ell)[3]          # 11
    e2dd = sigdd + e1ddd / k1
    td2 = k1 ** 2 * k2 * e2dd + k1 * sigddd + k_d * e2d / m - ref[4]       # 12
    if n_raw > 1e-9:
        r3d2 = ref_normalize_jet(td, td1, td2)[2]
    else:
        r3d2 = (td2 - r3d * (r3d @ td2)) / n_dir
    Rd, Rd1, Rd2 = ref_frame_jet(r3d, r3d1, r3d2, *yaw)                    # 13
    omega_d, omega_d_dot = vex_antisym(Rd.T @ Rd1), vex_antisym(Rd.T @ Rd2)  # 14
    b = R.T @ r3d                                                          # 15
    b_dot = -np.cross(w, b) + R.T @ r3d1
    w_d = R.T @ Rd @ omega_d
    w_d_dot = -np.cross(w, w_d) + R.T @ Rd @ omega_d_dot
    e4 = su3(w - w_d) - k3 * su3_sq(b) - T_d / (m * k1) * su3_sq(R.T @ e2)  # 16
    Dz = T_d_dot * R.T @ e2 - T_d * np.cross(w, R.T @ e2) + T_d * R.T @ e2d  # 17
    Z = -k4 * e4 - b + k3 * su3_sq(b_dot) + su3_sq(Dz) / (m * k1)          # 18
    z_psi = Rd[:, 1] @ R[:, 0]                                             # 19
    z_psi_dot = Rd1[:, 1] @ R[:, 0] + Rd[:, 1] @ (R @ np.cross(w, [1.0, 0.0, 0.0]))
    z2 = w[2] - w_d[2] + l1 * z_psi
    w3c_dot = -l2 * z2 + w_d_dot[2] - l1 * z_psi_dot
    omega_dot_c = np.array([Z[1] + w_d_dot[0], -Z[0] + w_d_dot[1], w3c_dot])  # 20
    tau = J * omega_dot_c + np.cross(w, J * w)                             # 21
    T_out = T
    if r3 @ r3d <= 0.0:
        T_out, flags = g[bs.GAINS.t_min], flags | bs.FLAG_TILT
    elif not g[bs.GAINS.t_min] <= T <= g[bs.GAINS.t_max]:
        T_out, flags = min(max(T, g[bs.GAINS.t_min]), g[bs.GAINS.t_max]), flags | bs.FLAG_TCLIP
    out = np.zeros(bs.OUT.size)
    out[bs.OUT.t] = T_out
    for k, vec in ((bs.OUT.tau, tau), (bs.OUT.e1, e1), (bs.OUT.e2, e2), (bs.OUT.sig, sig), (bs.OUT.sigdot, sigd),
                   (bs.OUT.dhatdot, dhat_dot), (bs.OUT.tvec, td), (bs.OUT.tvec_dot, td1), (bs.OUT.tvec_ddot, td2),
                   (bs.OUT.r3d, r3d), (bs.OUT.omega_d, omega_d), (bs.OUT.omega_d_dot, omega_d_dot),
                   (bs.OUT.omega_dot_c, omega_dot_c), (bs.OUT.e4, e4), (bs.OUT.psi_d, yaw)):
        out[k:k + 3] = vec
    a = e1 / ell
    out[bs.OUT.v] = (p_max * ell * (math.sqrt(1 + a @ a) - 1) + 0.5 * e2 @ e2
                   + 0.5 * (r3 - r3d) @ (r3 - r3d) + 0.5 * e4 @ e4)
    out[bs.OUT.vdot] = (-k1 * (sig @ sig - sig @ e2 + k2 * e2 @ e2) - k3 * (b[0] ** 2 + b[1] ** 2)
                      - k4 * e4 @ e4)
    out[bs.OUT.td], out[bs.OUT.tdot], out[bs.OUT.td_dot] = T_d, T_dot, T_d_dot
    out[bs.OUT.z_psi], out[bs.OUT.z2], out[bs.OUT.flags] = z_psi, z2, flags
    return out


# ---- cases --------------------------------------------------------------------------------------

GAIN_SETS = [bs.BacksteppingGains(), bs.BacksteppingGains(k_d=0.0), bs.BacksteppingGains(d_max=0.5),
             bs.BacksteppingGains(t_min=3.0, t_max=20.0), bs.BacksteppingGains(n_min=15.0),
             bs.BacksteppingGains(k1=3.0, k2=0.8, p_max=2.0, l_sigma=0.5, k3=5.0, k4=7.0, l1=2.0, l2=4.0)]


def random_case(rng, i):
    q = rng.normal(size=4) if i % 3 else np.array([1.0, 0.0, 0.0, 0.0]) + 0.1 * rng.normal(size=4)
    R = quat_to_rot(q / np.linalg.norm(q))
    p, v, w = rng.uniform(-3, 3, 3), rng.uniform(-3, 3, 3), rng.uniform(-3, 3, 3)
    ref = rng.uniform(-3, 3, (5, 3)) * np.array([[1.0], [1.0], [1.0], [2.0], [4.0]])
    dhat = rng.uniform(-4, 4, 3) if i % 2 else rng.uniform(-0.3, 0.3, 3)
    if i % 25 == 7:  # t_d = 0 exactly (e1 = e2 = 0, p̈_d = g u3): the r3d = u3 branch
        p, v, dhat = ref[0].copy(), ref[1].copy(), np.zeros(3)
        ref[2] = [0.0, 0.0, bs.GRAVITY]
    return p, v, R, w, ref, rng.uniform(-3, 3, 3), dhat, GAIN_SETS[i % len(GAIN_SETS)].to_array()


def test_bs_control_matches_vector_form_to_rounding():
    rng = np.random.default_rng(7)
    seen_flags = 0
    for i in range(150):
        p, v, R, w, ref, yaw, dhat, g = random_case(rng, i)
        out = np.zeros(bs.OUT.size)
        bs.bs_control(p, v, R, w, ref, yaw, dhat, g, MASS, J_DIAG, out)
        expect = reference_out(p, v, R, w, ref, yaw, dhat, g, MASS, J_DIAG)
        np.testing.assert_allclose(out, expect, rtol=1e-11, atol=1e-11, err_msg=f"case {i}")
        seen_flags |= int(out[bs.OUT.flags])
    # the guards were exercised
    assert seen_flags == bs.FLAG_NMIN | bs.FLAG_TCLIP | bs.FLAG_TILT


def expected_path_step(x, t, dt, table, settings, yaw_in, g, state):
    """bs_step_path composed from the public pieces: timing law, heading of the tangent, yaw selection,
    bs_control, γ chain and estimator updates."""
    state = state.copy()
    chain = state[bs.STATE.gamma:bs.STATE.gamma + 4]
    R = quat_to_rot(x[6:10] / np.linalg.norm(x[6:10]))
    ref = np.zeros((5, 3))
    u_gamma = bs.path_reference(table, chain, t, settings, g, x[0:3].copy(), x[3:6].copy(), ref)
    pj = np.zeros((5, 3))
    path_jet(table, chain[0], pj)
    hg = np.zeros(3)
    ok = bs.heading_jet(pj[1], pj[2], pj[3], hg)
    mode = int(settings[bs.SETTINGS.yaw_mode])
    if mode == bs.YAW_GIVEN:
        yaw = yaw_in.copy()
    elif mode == bs.YAW_HEADING and ok:
        yaw = np.array([hg[0], hg[1] * chain[1], hg[2] * chain[1] ** 2 + hg[1] * chain[2]])
        state[bs.STATE.psi_hold] = hg[0]
    elif mode == bs.YAW_HEADING:
        yaw = np.array([state[bs.STATE.psi_hold], 0.0, 0.0])
    else:
        yaw = np.array([settings[bs.SETTINGS.yaw], 0.0, 0.0])
    out = np.zeros(bs.OUT.size)
    dhat = state[bs.STATE.dhat:bs.STATE.dhat + 3]
    bs.bs_control(x[0:3].copy(), x[3:6].copy(), R, x[10:13].copy(), ref, yaw, dhat, g, MASS, J_DIAG, out)
    out[bs.OUT.gamma], out[bs.OUT.gamma_dot], out[bs.OUT.u_gamma] = chain[0], chain[1], u_gamma
    bs.gamma_chain_advance(chain, u_gamma, g[bs.GAINS.omega_gamma], g[bs.GAINS.zeta_gamma], dt)
    d_max = g[bs.GAINS.dmax] if g[bs.GAINS.dmax] > 0 else 0.5 * MASS * bs.GRAVITY
    bs.disturbance_update(dhat, out[bs.OUT.dhatdot:bs.OUT.dhatdot + 3].copy(), d_max, dt)
    return out, ref, state


@pytest.mark.parametrize("path", [Circle(center=(0, 0, -1.2), radius=1.5),
                                  SplinePath([[0, 0, -1], [2, 1, -1.5], [4, -1, -2], [5, 2, -1]])],
                         ids=["circle", "spline"])
def test_bs_step_path_matches_its_pieces(path):
    rng = np.random.default_rng(11)
    table = path.to_array()
    g0, g1 = path.gamma_range
    for i in range(60):
        x = np.zeros(17)
        x[0:6] = rng.uniform(-3, 3, 6)
        x[6:10] = rng.normal(size=4)  # not normalised: the kernel normalises
        x[10:13] = rng.uniform(-3, 3, 3)
        settings = bs.path_settings(v_ref=rng.uniform(-3, 3), ramp_time=2.0 * (i % 2), t0=0.3,
                                    yaw_mode=("constant", "heading", "given")[i % 3], yaw=0.4)
        g = bs.BacksteppingGains(w_at=float(i % 4 == 0)).to_array()
        state = np.zeros(bs.STATE.size)
        state[0] = rng.uniform(g0 - 0.5, g1 + 0.5)
        state[1:4] = rng.uniform(-3, 3, 3) * (i % 7 != 0)
        state[bs.STATE.dhat:bs.STATE.dhat + 3] = rng.uniform(-4, 4, 3)
        yaw_in, t = rng.uniform(-3, 3, 3), rng.uniform(0, 4)
        exp_out, exp_ref, exp_state = expected_path_step(x, t, 2e-3, table, settings, yaw_in, g, state)
        out, ref = np.zeros(bs.OUT.size), np.zeros((5, 3))
        bs.bs_step_path(x, t, 2e-3, table, settings, yaw_in, g, MASS, J_DIAG, state, ref, out)
        np.testing.assert_allclose(ref, exp_ref, rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(out, exp_out, rtol=1e-11, atol=1e-11, err_msg=f"case {i}")
        np.testing.assert_allclose(state, exp_state, rtol=1e-13, atol=1e-13)


def test_bs_step_traj_heading_and_hold():
    """Trajectory mode: heading of ṗ_d when it is defined, the held heading (unchanged) when it is not."""
    rng = np.random.default_rng(5)
    g = bs.BacksteppingGains().to_array()
    settings = bs.path_settings(yaw_mode="heading")
    for slow in (False, True):
        x = np.concatenate([rng.uniform(-1, 1, 6), [0.9, 0.1, -0.2, 0.3], rng.uniform(-1, 1, 3)])
        ref = rng.uniform(-3, 3, (5, 3))
        if slow:
            ref[1, 0:2] = [0.02, -0.03]
        state = np.zeros(bs.STATE.size)
        state[bs.STATE.psi_hold] = 1.1
        out = np.zeros(bs.OUT.size)
        bs.bs_step_traj(x, 2e-3, ref, np.zeros(3), settings, g, MASS, J_DIAG, state, out)
        if slow:
            yaw = np.array([1.1, 0.0, 0.0])
        else:
            hg = np.zeros(3)
            assert bs.heading_jet(ref[1], ref[2], ref[3], hg)
            yaw = hg
        assert state[bs.STATE.psi_hold] == pytest.approx(yaw[0], abs=1e-15)
        R = quat_to_rot(x[6:10] / np.linalg.norm(x[6:10]))
        expect = reference_out(x[0:3], x[3:6], R, x[10:13], ref, yaw, np.zeros(3), g, MASS, J_DIAG)
        expect[bs.OUT.gamma_dot] = 1.0
        np.testing.assert_allclose(out, expect, rtol=1e-11, atol=1e-11)


# ---- bit-for-bit pins of the shortcuts in the law and the step kernels ----------------------------

def test_r3d_jet_from_td_is_normalize_jets_bit_for_bit():
    """The law takes r3d, ṙ3d as they come (t_d/‖t_d‖ and its derivative) and only adds r̈3d: the result must
    be exactly normalize_jet(t_d, ṫ_d, ẗ_d), hence the same desired frame and rates, to the last bit."""
    rng = np.random.default_rng(21)
    checked = 0
    for i in range(300):
        p, v, R, w, ref, yaw, dhat, g = random_case(rng, i)
        out = np.zeros(bs.OUT.size)
        bs.bs_control(p, v, R, w, ref, yaw, dhat, g, MASS, J_DIAG, out)
        if int(out[bs.OUT.flags]) & bs.FLAG_NMIN:
            continue  # guarded: ṙ3d scales with n_min, not with ‖t_d‖
        td, td1, td2 = (tuple(out[k:k + 3]) for k in (bs.OUT.tvec, bs.OUT.tvec_dot, bs.OUT.tvec_ddot))
        _, u0, u1, u2 = bs._normalize_jet3(td, td1, td2)
        assert tuple(out[bs.OUT.r3d:bs.OUT.r3d + 3]) == u0
        r1, r1d, r1dd, r2, r2d, r2dd = bs._desired_frame3(u0, u1, u2, yaw[0], yaw[1], yaw[2])
        assert tuple(out[bs.OUT.omega_d:bs.OUT.omega_d + 3]) == bs._vex_antisym_gram(r1, r2, u0, r1d, r2d, u1)
        assert tuple(out[bs.OUT.omega_d_dot:bs.OUT.omega_d_dot + 3]) == bs._vex_antisym_gram(r1, r2, u0, r1dd, r2dd, u2)
        checked += 1
    assert checked > 200


@pytest.mark.parametrize("yaw_mode", ["constant", "given", "heading"])
def test_bs_step_traj_is_bs_control_bit_for_bit(yaw_mode):
    """bs_step_traj = normalised rotation, yaw by mode, bs_control, estimator step, exactly; in the constant and
    given modes the reference's heading (defined here: ṗ_d is fast) is not read and the held heading stays."""
    from swarmgnc.core.rotations import normalized_quat_to_rot_into
    rng = np.random.default_rng(8)
    settings = bs.path_settings(yaw_mode=yaw_mode, yaw=0.4)
    for i in range(100):
        x = np.concatenate([rng.uniform(-3, 3, 6), rng.normal(size=4), rng.uniform(-3, 3, 3)])
        ref = rng.uniform(-3, 3, (5, 3))
        ref[1, 0:2] = rng.uniform(0.5, 3, 2) * rng.choice([-1.0, 1.0], 2)
        g = GAIN_SETS[i % len(GAIN_SETS)].to_array()
        state = np.zeros(bs.STATE.size)
        state[bs.STATE.dhat:bs.STATE.dhat + 3] = rng.uniform(-4, 4, 3)
        state[bs.STATE.psi_hold] = 1.1
        yaw_in = rng.uniform(-3, 3, 3)
        if yaw_mode == "heading":
            yaw = np.zeros(3)
            assert bs.heading_jet(ref[1], ref[2], ref[3], yaw)
        else:
            yaw = yaw_in.copy() if yaw_mode == "given" else np.array([0.4, 0.0, 0.0])
        R = np.zeros((3, 3))
        normalized_quat_to_rot_into((x[6], x[7], x[8], x[9]), R)
        expect = np.zeros(bs.OUT.size)
        dhat = state[bs.STATE.dhat:bs.STATE.dhat + 3].copy()
        bs.bs_control(x[0:3].copy(), x[3:6].copy(), R, x[10:13].copy(), ref, yaw, dhat, g, MASS, J_DIAG, expect)
        expect[bs.OUT.gamma_dot] = 1.0
        d_max = g[bs.GAINS.dmax] if g[bs.GAINS.dmax] > 0 else 0.5 * MASS * bs.GRAVITY
        bs.disturbance_update(dhat, expect[bs.OUT.dhatdot:bs.OUT.dhatdot + 3].copy(), d_max, 2e-3)
        out = np.zeros(bs.OUT.size)
        bs.bs_step_traj(x, 2e-3, ref, yaw_in, settings, g, MASS, J_DIAG, state, out)
        assert np.array_equal(out, expect), f"case {i}"
        assert np.array_equal(state[bs.STATE.dhat:bs.STATE.dhat + 3], dhat)
        assert state[bs.STATE.psi_hold] == (yaw[0] if yaw_mode == "heading" else 1.1)
