"""Quadrotor backstepping path-following controller (MATH_SPEC §3).

The law is the one derived in swarmgnc's MATH_SPEC §3 [D]: it has the structure printed in the Drones
2022 paper (errors e1..e4, smooth saturation σ(e1), thrust T = T_d r3ᵀr3d, torque τ = J ω̇_c + ω × Jω,
yaw and timing law), and a strict Lyapunov function (§3.7); it is not claimed to be the exact law of
Cabecinhas et al. (TCST 2015). Frames: world NED, body FRD, R body→world, ω body rates (rad/s), SI.

Compiled kernels (numba, float64 arrays; all work with NUMBA_DISABLE_JIT=1)::

    bs_control(p, v, R, omega, ref, yaw, dhat, gains, mass, J_diag, out)
        One evaluation of §3.3 steps 1–21 for the state p, v (NED, m, m/s), R (3, 3), omega (3,),
        the reference jet ref (5, 3) = p_d..p⁗_d in time, the yaw jet yaw (3,) = ψ_d, ψ̇_d, ψ̈_d,
        the disturbance-force estimate dhat (3,) N. Writes ``out`` (OUT.size,), see the O_* indices:
        wrench [T, τx, τy, τz] in out[OUT.t:OUT.t+4], e1, e2, σ, σ̇, the Lyapunov value V (§3.7, without
        the unknown ‖d̃‖² term), the projected estimator rate d̂̇, and the jets used by the tests.
        τ̂_gyro (rotor gyroscopic torque) is not compensated (taken as 0). With a nominal linear drag
        ``drag`` (gains, kg/s), the known force −D ṗ_d and its exact derivatives −D p̈_d, −D p⃛_d are added to
        d̂, d̂̇, d̂̈ (MATH_SPEC §3.5's drag feed-forward, evaluated at the reference velocity so that it is a
        known smooth signal and §3.7's decrease is kept).

    bs_step_path(x, t, dt, table, settings, yaw_in, gains, mass, J_diag, state, ref, out)
        Full per-control-step work in path-following mode: timing law and γ chain (§3.6), Faà di
        Bruno reference jet (§3.2) into ``ref`` (5, 3), yaw reference, ``bs_control``, then advance the
        γ chain and the disturbance estimate by ``dt`` (s). ``x`` is the estimated state (≥ 13):
        p[0:3], v[3:6], q[6:10] (Hamilton, scalar first, body→world), ω[10:13]; the 17-element plant
        layout works as is. ``t`` (s) is the time (for the v_ref ramp), ``table`` a path table
        (built by swarmgnc.guidance.paths, read by swarmgnc.core.curves), ``settings`` (SETTINGS.size,) from ``path_settings`` (v_ref, ramp, yaw mode),
        ``yaw_in`` (3,) the yaw jet used in YAW_GIVEN mode, ``state`` (STATE.size,) the controller state
        (γ chain, d̂, held heading) updated in place. Wrench and diagnostics in ``out``.

    bs_step_traj(x, dt, ref, yaw_in, settings, gains, mass, J_diag, state, out)
        Trajectory-tracking mode (γ ≡ t): ``ref`` (5, 3) is given (e.g. by the reference model,
        swarmgnc.guidance.reference_model). Yaw from ``settings``: constant, heading of ṗ_d (held when
        the horizontal reference speed is below 0.05 m/s), or ``yaw_in``. Updates d̂ in ``state``.

``bs_step`` is an alias of ``bs_step_path``. ``bs_step_path_into(..., R, pj)``, ``bs_step_traj_into(..., R)``
and ``path_reference_into(..., pj)`` are the same kernels with the caller's work arrays (R (3, 3), pj (5, 3)),
for the fast loop, which must not allocate per step.

Helpers: ``sigma_jet``, ``normalize_jet``, ``desired_frame_jet`` (§3.4), ``disturbance_rate`` and
``disturbance_update`` (§3.5), ``path_reference`` and ``gamma_chain_advance`` (§3.6),
``lyapunov_value`` (§3.7).
"""

from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import asdict, dataclass

import numpy as np

from swarmgnc.core.errors import UserError
from swarmgnc.core.jit import njit, njit_inline
from swarmgnc.core.layout import Layout, pack
from swarmgnc.core.rotations import (normalized_quat_to_rot_into, quat_normalize, quat_to_rot, rot_to_euler_zyx,
                                     rot_to_quat)
from swarmgnc.core.curves import PATH, path_closest_gamma, path_jet
from swarmgnc.core.parts import implements
from swarmgnc.guidance.reference_model import TrajectoryReference
from swarmgnc.core.quad_steps import controller_step, reference_begin, reference_end, reference_sample

# The big per-call pieces of the step kernels (the law, the desired frame, the yaw reference) are @njit_inline,
# inlined into their callers at numba's level: as separate functions each call passed a dozen arrays (a
# reference count taken and dropped on each) and spilled the tuples (docs/dev/kernels.md has the cost).

GRAVITY = 9.80665

# ---- gains array (BacksteppingGains.to_array) -------------------------------------------------
GAINS = Layout(
    "backstepping_gains",
    k1=1,
    k2=1,
    p_max=1,
    l_sigma=1,
    k3=1,
    k4=1,
    l1=1,
    l2=1,
    k_d=1,
    dmax=1,  # N; a negative value means 0.5 m g (resolved in the kernel, which knows the mass)
    omega_gamma=1,
    zeta_gamma=1,
    k_gamma=1,
    s_gamma=1,
    w_at=1,
    n_min=1,
    t_min=1,
    t_max=1,
    drag=3,  # nominal linear drag (3,) in kg/s for the drag feed-forward; 0 = none
)

# ---- settings array (path_settings) ------------------------------------------------------------
SETTINGS = Layout(
    "backstepping_settings",
    vref=1,  # m/s along the path
    ramp=1,  # s, smoothstep ramp of v_ref from 0 (0 = no ramp)
    t0=1,  # s, time at which the ramp starts
    yaw_mode=1,  # YAW_CONSTANT, YAW_HEADING or YAW_GIVEN
    yaw=1,  # rad, the constant yaw of YAW_CONSTANT
)

YAW_CONSTANT = 0
YAW_HEADING = 1
YAW_GIVEN = 2
YAW_MODES = {"constant": YAW_CONSTANT, "heading": YAW_HEADING, "given": YAW_GIVEN}

# ---- controller state (updated in place) ---------------------------------------------------------
STATE = Layout(
    "backstepping_state",
    gamma=4,  # γ, γ̇, γ̈, γ⃛ at STATE.gamma .. STATE.gamma + 3
    dhat=3,  # d̂ (3,), N
    psi_hold=1,  # last valid heading (rad), used when the heading is undefined
)

# ---- out array (bs_control and the step kernels) -------------------------------------------------
OUT = Layout(
    "backstepping_out",
    t=1,  # thrust T (N); OUT.t:OUT.t+4 is the wrench [T, τx, τy, τz]
    tau=3,  # τ (3,), N·m, body FRD
    e1=3,
    e2=3,
    sig=3,
    sigdot=3,
    v=3,  # Lyapunov value of §3.7 without the ‖d̃‖² term
    dhatdot=3,  # projected d̂̇ (3,), N/s
    td=1,  # T_d (N)
    tdot=1,  # Ṫ (N/s), derivative of the unclipped T
    td_dot=1,  # Ṫ_d (N/s)
    tvec=3,  # t_d (3,), m/s²
    tvec_dot=3,  # ṫ_d (3,)
    tvec_ddot=3,  # ẗ_d (3,)
    r3d=3,
    omega_d=3,
    omega_d_dot=3,
    omega_dot_c=3,
    e4=3,
    z_psi=1,
    z2=1,
    gamma=1,  # γ, γ̇ at the start of the step (path mode)
    gamma_dot=1,
    u_gamma=1,
    psi_d=3,  # yaw jet used (3,)
    flags=1,  # guard bitmask: FLAG_NMIN | FLAG_TCLIP | FLAG_TILT
    vdot=1,  # V̇ predicted by §3.7 for the exact model (no disturbance, no guard active)
)

FLAG_NMIN = 1  # ‖t_d‖ < n_min, t_d rescaled
FLAG_TCLIP = 2  # T clipped to [T_min, T_max]
FLAG_TILT = 4  # r3ᵀ r3d ≤ 0, T set to T_min

HEADING_MIN_SPEED = 0.05  # m/s (or m per unit γ): below it the heading is held


@dataclass(frozen=True)
class BacksteppingGains:
    """Gains of the backstepping controller, timing law and estimator (MATH_SPEC §3.5–3.8).

    Translation k1 (1/s), k2 (-, > 1/4), saturation P_max and ℓσ (m); tilt k3, k4 (1/s); yaw l1, l2 (1/s);
    disturbance estimator k_d (N/(m·s), 0 disables) with bound d_max (N, None = 0.5 m g); timing law
    ω_γ (rad/s), ζ_γ, k_γ (1/s), s_γ (units of γ̇), w_at ∈ {0, 1}; thrust-direction guard n_min (m/s²)
    and thrust limits T_min, T_max (N). T_max defaults to +inf: the mixer's rotor limits are the real
    bound; pass the vehicle's 4 c_t Ω_max² to keep the controller's bookkeeping consistent.

    The estimator is an integral action: with the default k_d = 1 a transient leaves a d̂ that decays
    slowly (seconds), so on an exact model the residual error decays slower than with k_d = 0.
    """

    k1: float = 2.0
    k2: float = 1.5
    p_max: float = 1.0
    l_sigma: float = 1.0
    k3: float = 10.0
    k4: float = 10.0
    l1: float = 3.0
    l2: float = 6.0
    k_d: float = 1.0
    d_max: float | None = None
    omega_gamma: float = 8.0
    zeta_gamma: float = 1.0
    k_gamma: float = 1.0
    s_gamma: float = 2.0
    w_at: float = 0.0
    n_min: float = 0.2 * GRAVITY
    t_min: float = 0.0
    t_max: float = math.inf
    drag: tuple = (0.0, 0.0, 0.0)

    def __post_init__(self):
        drag = tuple(float(x) for x in self.drag)
        if len(drag) != 3 or not all(math.isfinite(x) and x >= 0.0 for x in drag):
            raise UserError("drag: needs three finite values >= 0 (kg/s)")
        object.__setattr__(self, "drag", drag)
        positive = ("k1", "p_max", "l_sigma", "k3", "k4", "l1", "l2", "omega_gamma", "zeta_gamma",
                    "k_gamma", "s_gamma", "n_min")
        for name in positive:
            val = getattr(self, name)
            if not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0.0):
                raise UserError(f"{name}: must be a positive finite number")
        if not (math.isfinite(self.k2) and self.k2 > 0.25):
            raise UserError("k2: must be greater than 1/4 (Lyapunov condition, MATH_SPEC §3.7)")
        if not (math.isfinite(self.k_d) and self.k_d >= 0.0):
            raise UserError("k_d: must be >= 0 (0 disables the disturbance estimator)")
        if self.d_max is not None and not (math.isfinite(self.d_max) and self.d_max > 0.0):
            raise UserError("d_max: must be a positive number of newtons (or None for 0.5 m g)")
        if self.w_at not in (0, 1, 0.0, 1.0):
            raise UserError("w_at: must be 0 (speed profile) or 1 (along-track term of the paper)")
        if not (math.isfinite(self.t_min) and self.t_min >= 0.0):
            raise UserError("t_min: must be >= 0 N")
        if not (self.t_max > self.t_min):
            raise UserError("t_max: must be greater than t_min")

    def to_array(self) -> np.ndarray:
        return pack(GAINS, self, dmax=-1.0 if self.d_max is None else self.d_max)

    def as_dict(self) -> dict:
        return asdict(self)


def path_settings(v_ref: float = 1.0, ramp_time: float = 0.0, t0: float = 0.0, yaw_mode: str = "constant",
                  yaw: float = 0.0) -> np.ndarray:
    """Pack the path-following settings: v_ref (m/s), v_ref ramp time (s, smoothstep from 0 starting at
    ``t0``), yaw mode ("constant" at ``yaw`` rad, "heading" of the path tangent / reference velocity,
    or "given" by the caller's yaw jet)."""
    if not math.isfinite(v_ref):
        raise UserError("v_ref: must be finite (m/s)")
    if not (math.isfinite(ramp_time) and ramp_time >= 0.0):
        raise UserError("ramp_time: must be >= 0 s")
    if yaw_mode not in YAW_MODES:
        raise UserError(f"yaw_mode: must be one of {sorted(YAW_MODES)}")
    if not (math.isfinite(yaw) and math.isfinite(t0)):
        raise UserError("yaw: must be finite (rad)")
    s = np.zeros(SETTINGS.size)
    s[SETTINGS.vref] = v_ref
    s[SETTINGS.ramp] = ramp_time
    s[SETTINGS.t0] = t0
    s[SETTINGS.yaw_mode] = YAW_MODES[yaw_mode]
    s[SETTINGS.yaw] = yaw
    return s


# ================================================================================================
# 3-vectors as tuples
#
# The kernels carry 3-vectors as tuples of floats: numba keeps them in registers, whereas every
# np.empty(3), slice copy or array expression (a * b + c makes temporaries) is a heap allocation, and
# np.dot / @ on tiny arrays are BLAS calls; the law in vector form made dozens of each per call.
# The helpers keep numpy's operation order (e.g. a division stays a division), so the results equal
# the plain vector form to rounding.


@njit
def _v3(a):
    """(a[0], a[1], a[2]) of a 1-D array or view."""
    return (a[0], a[1], a[2])


@njit
def _row3(M, i):
    return (M[i, 0], M[i, 1], M[i, 2])


@njit
def _col3(M, j):
    return (M[0, j], M[1, j], M[2, j])


@njit
def _put3(out, k, a):
    """out[k:k+3] = a."""
    out[k] = a[0]
    out[k + 1] = a[1]
    out[k + 2] = a[2]


@njit
def _add3(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@njit
def _sub3(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@njit
def _scale3(s, a):
    """s a."""
    return (s * a[0], s * a[1], s * a[2])


@njit
def _div3(a, s):
    """a / s."""
    return (a[0] / s, a[1] / s, a[2] / s)


@njit
def _dot3(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit
def _cross3(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit
def _matvec3(M, a):
    """M a for a (3, 3) array M."""
    return (M[0, 0] * a[0] + M[0, 1] * a[1] + M[0, 2] * a[2],
            M[1, 0] * a[0] + M[1, 1] * a[1] + M[1, 2] * a[2],
            M[2, 0] * a[0] + M[2, 1] * a[1] + M[2, 2] * a[2])


@njit
def _matTvec3(M, a):
    """Mᵀ a for a (3, 3) array M."""
    return (M[0, 0] * a[0] + M[1, 0] * a[1] + M[2, 0] * a[2],
            M[0, 1] * a[0] + M[1, 1] * a[1] + M[2, 1] * a[2],
            M[0, 2] * a[0] + M[1, 2] * a[1] + M[2, 2] * a[2])


@njit
def _cols_times3(c0, c1, c2, w):
    """[c0 c1 c2] w: the matrix with columns c0, c1, c2 times w."""
    return (c0[0] * w[0] + c1[0] * w[1] + c2[0] * w[2],
            c0[1] * w[0] + c1[1] * w[1] + c2[1] * w[2],
            c0[2] * w[0] + c1[2] * w[1] + c2[2] * w[2])


@njit
def _vex_antisym_gram(a0, a1, a2, b0, b1, b2):
    """vex of the antisymmetric part of AᵀB, A = [a0 a1 a2] and B = [b0 b1 b2] by columns."""
    return (0.5 * (_dot3(a2, b1) - _dot3(a1, b2)),
            0.5 * (_dot3(a0, b2) - _dot3(a2, b0)),
            0.5 * (_dot3(a1, b0) - _dot3(a0, b1)))


@njit
def _su3(x):
    """S(u3) x = u3 × x."""
    return (-x[1], x[0], 0.0)


@njit
def _su3_sq(x):
    """S(u3)² x = −Π⊥ x."""
    return (-x[0], -x[1], 0.0)


# ================================================================================================
# §3.4 jets


@njit
def _sigma_stage1(x0, x1, p_max, ell):
    """σ, σ̇ (tuples) from e1, ė1, and the terms σ̈ and σ⃛ reuse (``_sigma_stage2``, ``_sigma_stage3``): the
    control law needs σ̈ and σ⃛ later, once ë1 and e⃛1 are known, and this way does not redo the first part."""
    a0 = _div3(x0, ell)
    a1 = _div3(x1, ell)
    s = 1.0 / np.sqrt(1.0 + _dot3(a0, a0))
    u = _dot3(a0, a1)
    s3 = s * s * s
    s5 = s3 * s * s
    s7 = s5 * s * s
    sd = -s3 * u
    c0 = p_max * s
    sig0 = (c0 * a0[0], c0 * a0[1], c0 * a0[2])
    sig1 = (p_max * (sd * a0[0] + s * a1[0]),
            p_max * (sd * a0[1] + s * a1[1]),
            p_max * (sd * a0[2] + s * a1[2]))
    return sig0, sig1, (a0, a1, s, s3, s5, s7, u, sd)


@njit
def _sigma_stage2(base, x2, p_max, ell):
    """σ̈ from ë1 and ``_sigma_stage1``'s terms; returns it and the terms σ⃛ reuses."""
    a0, a1, s, s3, s5, s7, u, sd = base
    a2 = _div3(x2, ell)
    ud = _dot3(a1, a1) + _dot3(a0, a2)
    sdd = 3.0 * s5 * u * u - s3 * ud
    sig2 = (p_max * (sdd * a0[0] + 2.0 * sd * a1[0] + s * a2[0]),
            p_max * (sdd * a0[1] + 2.0 * sd * a1[1] + s * a2[1]),
            p_max * (sdd * a0[2] + 2.0 * sd * a1[2] + s * a2[2]))
    return sig2, (a2, ud, sdd)


@njit
def _sigma_stage3(base, base2, x3, p_max, ell):
    """σ⃛ from e⃛1 and the earlier stages' terms."""
    a0, a1, s, s3, s5, s7, u, sd = base
    a2, ud, sdd = base2
    a3 = _div3(x3, ell)
    udd = 3.0 * _dot3(a1, a2) + _dot3(a0, a3)
    sddd = -15.0 * s7 * u * u * u + 9.0 * s5 * u * ud - s3 * udd
    return (p_max * (sddd * a0[0] + 3.0 * sdd * a1[0] + 3.0 * sd * a2[0] + s * a3[0]),
            p_max * (sddd * a0[1] + 3.0 * sdd * a1[1] + 3.0 * sd * a2[1] + s * a3[1]),
            p_max * (sddd * a0[2] + 3.0 * sdd * a1[2] + 3.0 * sd * a2[2] + s * a3[2]))


@njit
def _sigma_jet3(x0, x1, x2, x3, p_max, ell):
    """σ, σ̇, σ̈, σ⃛ (tuples) of ``sigma_jet`` from e1 and its derivatives x0..x3 (tuples)."""
    sig0, sig1, base = _sigma_stage1(x0, x1, p_max, ell)
    sig2, base2 = _sigma_stage2(base, x2, p_max, ell)
    return sig0, sig1, sig2, _sigma_stage3(base, base2, x3, p_max, ell)


@njit
def sigma_jet(x0, x1, x2, x3, p_max, ell, out):
    """σ(x) = P_max a/sqrt(1 + ‖a‖²), a = x/ℓσ, and its time derivatives to 3rd order.

    ``x0..x3`` are e1 and its time derivatives (3,); ``out`` (4, 3) gets σ, σ̇, σ̈, σ⃛. Derivatives of
    unknown higher orders may be passed as zeros: row r depends only on x0..xr.
    """
    jet = _sigma_jet3(_v3(x0), _v3(x1), _v3(x2), _v3(x3), p_max, ell)
    for r in range(4):
        for i in range(3):
            out[r, i] = jet[r][i]


@njit
def _normalize_jet3(t0, t1, t2):
    """(n, u0, u1, u2) of ``normalize_jet`` for tuples."""
    n = np.sqrt(_dot3(t0, t0))
    u0 = _div3(t0, n)
    c1 = _dot3(u0, t1)
    u1 = _div3(_sub3(t1, _scale3(c1, u0)), n)
    return n, u0, u1, _normalize_jet3_u2(n, u0, u1, c1, t1, t2)


@njit
def _normalize_jet3_u2(n, u0, u1, c1, t1, t2):
    """u2 of ``_normalize_jet3`` from its n, u0, u1 and c1 = u0ᵀt1."""
    # u2 = (t2 − (u1ᵀt1 + u0ᵀt2) u0 − 2 (u0ᵀt1) u1) / n
    c2 = _dot3(u1, t1) + _dot3(u0, t2)
    c3 = 2.0 * c1
    return ((t2[0] - c2 * u0[0] - c3 * u1[0]) / n,
            (t2[1] - c2 * u0[1] - c3 * u1[1]) / n,
            (t2[2] - c2 * u0[2] - c3 * u1[2]) / n)


@njit
def normalize_jet(t0, t1, t2, out):
    """u = t/‖t‖ and its first two time derivatives into ``out`` (3, 3); returns n = ‖t‖ (> 0)."""
    n, u0, u1, u2 = _normalize_jet3(_v3(t0), _v3(t1), _v3(t2))
    _put3(out[0], 0, u0)
    _put3(out[1], 0, u1)
    _put3(out[2], 0, u2)
    return n


@njit_inline
def _desired_frame3(r3d, r3d1, r3d2, psi, psi1, psi2):
    """Columns r1d, r2d of R_d and their first two derivatives (tuples): (r1, r1', r1'', r2, r2', r2'')."""
    cp = np.cos(psi)
    sp = np.sin(psi)
    h = (cp, sp, 0.0)
    hp = (-sp, cp, 0.0)
    h1 = _scale3(psi1, hp)
    h2 = _sub3(_scale3(psi2, hp), _scale3(psi1 * psi1, h))
    # r2d = normalize(r3d × h) and its jet
    c0 = _cross3(r3d, h)
    c1 = _add3(_cross3(r3d1, h), _cross3(r3d, h1))
    c2 = _add3(_add3(_cross3(r3d2, h), _scale3(2.0, _cross3(r3d1, h1))), _cross3(r3d, h2))
    _, r2_0, r2_1, r2_2 = _normalize_jet3(c0, c1, c2)
    # r1d = r2d × r3d and its jet
    r1_0 = _cross3(r2_0, r3d)
    r1_1 = _add3(_cross3(r2_1, r3d), _cross3(r2_0, r3d1))
    r1_2 = _add3(_add3(_cross3(r2_2, r3d), _scale3(2.0, _cross3(r2_1, r3d1))), _cross3(r2_0, r3d2))
    return r1_0, r1_1, r1_2, r2_0, r2_1, r2_2


@njit
def desired_frame_jet(r3d, r3d1, r3d2, psi, psi1, psi2, Rd, Rd1, Rd2):
    """R_d = [r1d r2d r3d] from the thrust axis and the yaw, with Ṙ_d and R̈_d (§3.4), into (3, 3)s."""
    r1_0, r1_1, r1_2, r2_0, r2_1, r2_2 = _desired_frame3(_v3(r3d), _v3(r3d1), _v3(r3d2), psi, psi1, psi2)
    for i in range(3):
        Rd[i, 0] = r1_0[i]
        Rd[i, 1] = r2_0[i]
        Rd[i, 2] = r3d[i]
        Rd1[i, 0] = r1_1[i]
        Rd1[i, 1] = r2_1[i]
        Rd1[i, 2] = r3d1[i]
        Rd2[i, 0] = r1_2[i]
        Rd2[i, 1] = r2_2[i]
        Rd2[i, 2] = r3d2[i]


# ================================================================================================
# §3.5 disturbance estimator


@njit
def _d_max(gains, mass):
    return gains[GAINS.dmax] if gains[GAINS.dmax] > 0.0 else 0.5 * mass * GRAVITY


@njit
def _disturbance_rate3(dhat, e2, k_d, d_max):
    """``disturbance_rate`` for tuples; returns d̂̇."""
    r = _scale3(k_d, e2)
    nd2 = _dot3(dhat, dhat)
    if nd2 >= d_max * d_max and nd2 > 0.0:
        radial = _dot3(dhat, r)
        if radial > 0.0:
            r = (r[0] - dhat[0] * radial / nd2, r[1] - dhat[1] * radial / nd2, r[2] - dhat[2] * radial / nd2)
    return r


@njit
def disturbance_rate(dhat, e2, k_d, d_max, out):
    """d̂̇ = Proj(k_d e2, d̂) into ``out`` (3,): the radial part is removed on the ball ‖d̂‖ = d_max."""
    _put3(out, 0, _disturbance_rate3(_v3(dhat), _v3(e2), k_d, d_max))


@njit
def _disturbance_update_state(state, out, d_max, dt):
    """``disturbance_update(state[STATE.dhat:+3], out[OUT.dhatdot:+3], ...)`` by index, without the two views."""
    for i in range(3):
        state[STATE.dhat + i] += out[OUT.dhatdot + i] * dt
    nd = np.sqrt(state[STATE.dhat] * state[STATE.dhat] + state[STATE.dhat + 1] * state[STATE.dhat + 1]
                 + state[STATE.dhat + 2] * state[STATE.dhat + 2])
    if nd > d_max:
        for i in range(3):
            state[STATE.dhat + i] *= d_max / nd


@njit
def disturbance_update(dhat, dhat_dot, d_max, dt):
    """Euler step d̂ += d̂̇ dt in place, then clip ‖d̂‖ ≤ d_max (rounding guard of the projection)."""
    for i in range(3):
        dhat[i] += dhat_dot[i] * dt
    nd = np.sqrt(dhat[0] * dhat[0] + dhat[1] * dhat[1] + dhat[2] * dhat[2])
    if nd > d_max:
        for i in range(3):
            dhat[i] *= d_max / nd


# ================================================================================================
# §3.3 control law


@njit
def _lyapunov3(e1, e2, r3, r3d, e4, p_max, ell):
    a = _div3(e1, ell)
    e3 = _sub3(r3, r3d)  # 1 − r3ᵀr3d = ½‖e3‖² for unit vectors, without the cancellation near zero
    return (p_max * ell * (np.sqrt(1.0 + _dot3(a, a)) - 1.0) + 0.5 * _dot3(e2, e2)
            + 0.5 * _dot3(e3, e3) + 0.5 * _dot3(e4, e4))


@njit
def lyapunov_value(e1, e2, r3, r3d, e4, p_max, ell):
    """V of §3.7 (without the ‖d̃‖² term): P_max ℓσ(√(1+‖e1/ℓσ‖²) − 1) + ½‖e2‖² + (1 − r3ᵀr3d) + ½‖e4‖²."""
    return _lyapunov3(_v3(e1), _v3(e2), _v3(r3), _v3(r3d), _v3(e4), p_max, ell)


@njit_inline
def _bs_law(p, v, R, omega, ref, yaw, dhat, gains, mass, J_diag, out):
    """``bs_control`` with p, v, ω, the yaw jet and d̂ as tuples (R (3, 3), ref (5, 3) arrays)."""
    k1 = gains[GAINS.k1]
    k2 = gains[GAINS.k2]
    p_max = gains[GAINS.p_max]
    ell = gains[GAINS.l_sigma]
    k3 = gains[GAINS.k3]
    k4 = gains[GAINS.k4]
    l1 = gains[GAINS.l1]
    l2 = gains[GAINS.l2]
    k_d = gains[GAINS.k_d]
    m = mass
    kk2 = k1 * k1 * k2
    u3 = (0.0, 0.0, 1.0)
    g_u3 = (0.0, 0.0, GRAVITY)
    ref2 = _row3(ref, 2)
    ref3 = _row3(ref, 3)
    # known force: the rotor drag at the reference velocity, −D ṗ_d, with its exact time derivatives
    # −D p̈_d, −D p⃛_d (a known signal, like p̈_d, so the Lyapunov decrease of §3.7 is kept)
    dx, dy, dz = gains[GAINS.drag], gains[GAINS.drag + 1], gains[GAINS.drag + 2]
    ref1 = _row3(ref, 1)
    f_ff = (-dx * ref1[0], -dy * ref1[1], -dz * ref1[2])
    f_ff_dot = (-dx * ref2[0], -dy * ref2[1], -dz * ref2[2])
    f_ff_ddot = (-dx * ref3[0], -dy * ref3[1], -dz * ref3[2])
    dhat_m = _div3(_add3(dhat, f_ff), m)
    flags = 0

    # 1. position and velocity errors
    e1 = _sub3(p, _row3(ref, 0))
    e1d = _sub3(v, _row3(ref, 1))
    # 2. σ, σ̇
    sig, sigd, sig_base = _sigma_stage1(e1, e1d, p_max, ell)
    # 3. e2 = σ + ė1/k1
    e2 = _add3(sig, _div3(e1d, k1))
    # estimator rates (certainty equivalence): d̂̇ = Proj(k_d e2), d̂̈ = k_d ė2 (after step 7)
    dhat_dot = _disturbance_rate3(dhat, e2, k_d, _d_max(gains, m))
    dhat_dot_m = _div3(_add3(dhat_dot, f_ff_dot), m)
    # 4. desired thrust vector t_d = k1²k2 e2 + k1 σ̇ + g u3 + d̂/m − p̈_d (m/s²) and its guard
    td = (kk2 * e2[0] + k1 * sigd[0] + g_u3[0] + dhat_m[0] - ref2[0],
          kk2 * e2[1] + k1 * sigd[1] + g_u3[1] + dhat_m[1] - ref2[1],
          kk2 * e2[2] + k1 * sigd[2] + g_u3[2] + dhat_m[2] - ref2[2])
    n_raw = np.sqrt(_dot3(td, td))
    n_min = gains[GAINS.n_min]
    if n_raw < n_min:
        flags |= FLAG_NMIN
    n = max(n_raw, n_min)
    T_d = m * n
    if n_raw > 1e-9:
        r3d = _div3(td, n_raw)
        n_dir = n_raw  # the direction's derivatives scale with the raw norm
    else:
        r3d = u3
        n_dir = n_min
    # 5. thrust on the actual axis
    r3 = _col3(R, 2)
    r3_r3d = _dot3(r3, r3d)
    T = T_d * r3_r3d
    # 6. model-predicted error acceleration ë1 = −T r3/m + g u3 + d̂/m − p̈_d
    e1dd = (-T * r3[0] / m + g_u3[0] + dhat_m[0] - ref2[0],
            -T * r3[1] / m + g_u3[1] + dhat_m[1] - ref2[1],
            -T * r3[2] / m + g_u3[2] + dhat_m[2] - ref2[2])
    # 7. σ̈, ė2 = σ̇ + ë1/k1
    sigdd, sig_base2 = _sigma_stage2(sig_base, e1dd, p_max, ell)
    e2d = _add3(sigd, _div3(e1dd, k1))
    dhat_ddot = _add3(_scale3(k_d, e2d), f_ff_ddot)
    # 8. ṫ_d = k1²k2 ė2 + k1 σ̈ + d̂̇/m − p⃛_d, Ṫ_d, ṙ3d
    td1 = (kk2 * e2d[0] + k1 * sigdd[0] + dhat_dot_m[0] - ref3[0],
           kk2 * e2d[1] + k1 * sigdd[1] + dhat_dot_m[1] - ref3[1],
           kk2 * e2d[2] + k1 * sigdd[2] + dhat_dot_m[2] - ref3[2])
    r3d_td1 = _dot3(r3d, td1)
    T_d_dot = m * r3d_td1 if (flags & FLAG_NMIN) == 0 else 0.0
    r3d1 = _div3(_sub3(td1, _scale3(r3d_td1, r3d)), n_dir)
    # 9. ṙ3 = R S(ω) u3 = R (ω × u3)
    r3_dot = _matvec3(R, (omega[1], -omega[0], 0.0))
    T_dot = T_d_dot * r3_r3d + T_d * (_dot3(r3_dot, r3d) + _dot3(r3, r3d1))
    # 10. e⃛1 = −(Ṫ r3 + T ṙ3)/m + d̂̇/m − p⃛_d
    e1ddd = (-(T_dot * r3[0] + T * r3_dot[0]) / m + dhat_dot_m[0] - ref3[0],
             -(T_dot * r3[1] + T * r3_dot[1]) / m + dhat_dot_m[1] - ref3[1],
             -(T_dot * r3[2] + T * r3_dot[2]) / m + dhat_dot_m[2] - ref3[2])
    # 11. σ⃛, ë2 = σ̈ + e⃛1/k1
    sigddd = _sigma_stage3(sig_base, sig_base2, e1ddd, p_max, ell)
    e2dd = _add3(sigdd, _div3(e1ddd, k1))
    # 12. ẗ_d = k1²k2 ë2 + k1 σ⃛ + d̂̈/m − p⁗_d, r̈3d
    td2 = (kk2 * e2dd[0] + k1 * sigddd[0] + dhat_ddot[0] / m - ref[4, 0],
           kk2 * e2dd[1] + k1 * sigddd[1] + dhat_ddot[1] / m - ref[4, 1],
           kk2 * e2dd[2] + k1 * sigddd[2] + dhat_ddot[2] / m - ref[4, 2])
    if n_raw > 1e-9:
        # r3d, ṙ3d are u0, u1 of normalize_jet(t_d, ṫ_d, ẗ_d) (the same operations): only u2 is left to do
        r3d2 = _normalize_jet3_u2(n_raw, r3d, r3d1, r3d_td1, td1, td2)
    else:
        r3d2 = _div3(_sub3(td2, _scale3(_dot3(r3d, td2), r3d)), n_dir)
    # 13. desired frame R_d = [r1d r2d r3d] and its derivatives, by columns
    r1d, r1d1, r1d2, r2d, r2d1, r2d2 = _desired_frame3(r3d, r3d1, r3d2, yaw[0], yaw[1], yaw[2])
    # 14. ω_d = vex(R_dᵀ Ṙ_d), ω̇_d = vex(R_dᵀ R̈_d) (antisymmetric parts)
    omega_d = _vex_antisym_gram(r1d, r2d, r3d, r1d1, r2d1, r3d1)
    omega_d_dot = _vex_antisym_gram(r1d, r2d, r3d, r1d2, r2d2, r3d2)
    # 15. body-frame quantities: b = Rᵀr3d, ḃ = −ω × b + Rᵀṙ3d, w_d = RᵀR_d ω_d, ẇ_d = −ω × w_d + RᵀR_d ω̇_d
    b = _matTvec3(R, r3d)
    b_dot = _add3(_scale3(-1.0, _cross3(omega, b)), _matTvec3(R, r3d1))
    w_d = _matTvec3(R, _cols_times3(r1d, r2d, r3d, omega_d))
    w_d_dot = _add3(_scale3(-1.0, _cross3(omega, w_d)), _matTvec3(R, _cols_times3(r1d, r2d, r3d, omega_d_dot)))
    # 16. e4 = S(u3)(ω − w_d) − k3 S(u3)² b − T_d/(m k1) S(u3)² Rᵀe2
    Rte2 = _matTvec3(R, e2)
    c_e2 = T_d / (m * k1)
    s_w = _su3(_sub3(omega, w_d))
    s_b = _su3_sq(b)
    s_e2 = _su3_sq(Rte2)
    e4 = (s_w[0] - k3 * s_b[0] - c_e2 * s_e2[0],
          s_w[1] - k3 * s_b[1] - c_e2 * s_e2[1],
          s_w[2] - k3 * s_b[2] - c_e2 * s_e2[2])
    # 17. D_z = d/dt (T_d Rᵀ e2) = Ṫ_d Rᵀe2 − T_d ω × Rᵀe2 + T_d Rᵀė2
    w_e2 = _cross3(omega, Rte2)
    Rte2d = _matTvec3(R, e2d)
    Dz = (T_d_dot * Rte2[0] - T_d * w_e2[0] + T_d * Rte2d[0],
          T_d_dot * Rte2[1] - T_d * w_e2[1] + T_d * Rte2d[1],
          T_d_dot * Rte2[2] - T_d * w_e2[2] + T_d * Rte2d[2])
    # 18. Z = −k4 e4 − b + k3 S(u3)² ḃ + S(u3)² D_z / (m k1)   (only Z_x, Z_y are used)
    s_bd = _su3_sq(b_dot)
    s_dz = _su3_sq(Dz)
    mk1 = m * k1
    Z0 = -k4 * e4[0] - b[0] + k3 * s_bd[0] + s_dz[0] / mk1
    Z1 = -k4 * e4[1] - b[1] + k3 * s_bd[1] + s_dz[1] / mk1
    # 19. yaw: z_ψ = r2dᵀ r1 ≈ sin(ψ − ψ_d), ṙ1 = R (ω × u1)
    r1 = _col3(R, 0)
    z_psi = _dot3(r2d, r1)
    z_psi_dot = _dot3(r2d1, r1) + _dot3(r2d, _matvec3(R, (0.0, omega[2], -omega[1])))
    omega3d = w_d[2]
    omega3d_dot = w_d_dot[2]
    z2 = omega[2] - omega3d + l1 * z_psi
    omega3c_dot = -l2 * z2 + omega3d_dot - l1 * z_psi_dot
    # 20. ω̇_c = Π⊥(S(u3)ᵀ Z + ẇ_d) + u3 ω̇3c, with S(u3)ᵀ Z = [Z_y, −Z_x, 0]
    omega_dot_c = (Z1 + w_d_dot[0], -Z0 + w_d_dot[1], omega3c_dot)
    # 21. τ = J ω̇_c + ω × Jω   (τ̂_gyro = 0)
    Jw = (J_diag[0] * omega[0], J_diag[1] * omega[1], J_diag[2] * omega[2])
    tau = _add3((J_diag[0] * omega_dot_c[0], J_diag[1] * omega_dot_c[1], J_diag[2] * omega_dot_c[2]),
                _cross3(omega, Jw))

    # guards on the thrust (§3.8); they act after the law, so the jets above stay exact
    T_out = T
    if r3_r3d <= 0.0:
        T_out = gains[GAINS.t_min]
        flags |= FLAG_TILT
    elif T < gains[GAINS.t_min] or T > gains[GAINS.t_max]:
        T_out = min(max(T, gains[GAINS.t_min]), gains[GAINS.t_max])
        flags |= FLAG_TCLIP

    out[OUT.t] = T_out
    _put3(out, OUT.tau, tau)
    _put3(out, OUT.e1, e1)
    _put3(out, OUT.e2, e2)
    _put3(out, OUT.sig, sig)
    _put3(out, OUT.sigdot, sigd)
    _put3(out, OUT.dhatdot, dhat_dot)
    _put3(out, OUT.tvec, td)
    _put3(out, OUT.tvec_dot, td1)
    _put3(out, OUT.tvec_ddot, td2)
    _put3(out, OUT.r3d, r3d)
    _put3(out, OUT.omega_d, omega_d)
    _put3(out, OUT.omega_d_dot, omega_d_dot)
    _put3(out, OUT.omega_dot_c, omega_dot_c)
    _put3(out, OUT.e4, e4)
    _put3(out, OUT.psi_d, yaw)
    out[OUT.v] = _lyapunov3(e1, e2, r3, r3d, e4, p_max, ell)
    # §3.7: V̇ = −k1 [σ; e2]ᵀ [[1, −½], [−½, k2]] [σ; e2] − k3 ‖Π⊥ Rᵀ r3d‖² − k4 ‖e4‖²
    out[OUT.vdot] = (-k1 * (_dot3(sig, sig) - _dot3(sig, e2) + k2 * _dot3(e2, e2))
                   - k3 * (b[0] * b[0] + b[1] * b[1]) - k4 * _dot3(e4, e4))
    out[OUT.td] = T_d
    out[OUT.tdot] = T_dot
    out[OUT.td_dot] = T_d_dot
    out[OUT.z_psi] = z_psi
    out[OUT.z2] = z2
    out[OUT.flags] = flags


@njit
def bs_control(p, v, R, omega, ref, yaw, dhat, gains, mass, J_diag, out):
    """One backstepping evaluation, MATH_SPEC §3.3 steps 1–21 in order (see the module doc)."""
    _bs_law(_v3(p), _v3(v), R, _v3(omega), ref, _v3(yaw), _v3(dhat), gains, mass, J_diag, out)


# ================================================================================================
# §3.6 timing law and γ chain; §3.2 Faà di Bruno and yaw references


@njit
def _vref_ramp(settings, t):
    """(v_ref_eff, dv_ref_eff/dt) with a smoothstep ramp from 0 over SETTINGS.ramp seconds after SETTINGS.t0."""
    v = settings[SETTINGS.vref]
    ramp = settings[SETTINGS.ramp]
    if ramp <= 0.0:
        return v, 0.0
    tau = (t - settings[SETTINGS.t0]) / ramp
    if tau <= 0.0:
        return 0.0, 0.0
    if tau >= 1.0:
        return v, 0.0
    return v * tau * tau * (3.0 - 2.0 * tau), v * 6.0 * tau * (1.0 - tau) / ramp


@njit
def faa_di_bruno(pj, g1, g2, g3, g4, out):
    """Time jet (5, 3) of p_d(γ(t)) from the γ-jet ``pj`` (5, 3) and γ̇..γ⁗ (MATH_SPEC §3.2)."""
    for i in range(3):
        d1 = pj[1, i]
        d2 = pj[2, i]
        d3 = pj[3, i]
        d4 = pj[4, i]
        out[0, i] = pj[0, i]
        out[1, i] = d1 * g1
        out[2, i] = d2 * g1 * g1 + d1 * g2
        out[3, i] = d3 * g1 * g1 * g1 + 3.0 * d2 * g1 * g2 + d1 * g3
        out[4, i] = (d4 * g1 ** 4 + 6.0 * d3 * g1 * g1 * g2 + 3.0 * d2 * g2 * g2
                     + 4.0 * d2 * g1 * g3 + d1 * g4)


@njit
def _path_reference(table, chain, t, settings, gains, p, v, ref, pj):
    """``path_reference`` with p, v as tuples; leaves the path's γ-jet at γ in ``pj`` (5, 3)."""
    k1 = gains[GAINS.k1]
    k2 = gains[GAINS.k2]
    wg = gains[GAINS.omega_gamma]
    zg = gains[GAINS.zeta_gamma]
    sg = gains[GAINS.s_gamma]
    gamma = chain[0]
    g1 = chain[1]
    g2 = chain[2]
    g3 = chain[3]
    path_jet(table, gamma, pj)
    d1 = _row3(pj, 1)
    vref, vref_dot = _vref_ramp(settings, t)
    speed = np.sqrt(_dot3(d1, d1))
    at_end = table[PATH.closed] < 0.5 and ((gamma >= table[PATH.g1] and vref > 0.0)
                                         or (gamma <= table[PATH.g0] and vref < 0.0))
    if speed < 1e-9 or at_end:
        gd = 0.0
        dgd = 0.0
        gd_t = 0.0
    else:
        gd = vref / speed  # desired γ̇
        dgd = -vref * _dot3(d1, _row3(pj, 2)) / (speed * speed * speed)  # dγ̇_d/dγ
        gd_t = vref_dot / speed  # ∂γ̇_d/∂t from the ramp
    xi = g1 - gd
    u_gamma = dgd * g1 + gd_t - gains[GAINS.k_gamma] * sg * xi / np.sqrt(sg * sg + xi * xi)
    if gains[GAINS.w_at] != 0.0 and speed >= 1e-9:
        # along-track term (the paper's Eq. 8, fixed): needs e2 and σ̇ at the current reference point
        e1 = _sub3(p, _row3(pj, 0))
        e1d = _sub3(v, _scale3(g1, d1))
        zero = (0.0, 0.0, 0.0)
        sig, sigd, _, _ = _sigma_jet3(e1, e1d, zero, zero, gains[GAINS.p_max], gains[GAINS.l_sigma])
        e2 = _add3(sig, _div3(e1d, k1))
        # w = k1²k2 e2 + k1 σ̇ − p''_d γ̇²
        kk2 = k1 * k1 * k2
        w = (kk2 * e2[0] + k1 * sigd[0] - pj[2, 0] * g1 * g1,
             kk2 * e2[1] + k1 * sigd[1] - pj[2, 1] * g1 * g1,
             kk2 * e2[2] + k1 * sigd[2] - pj[2, 2] * g1 * g1)
        u_gamma += gains[GAINS.w_at] * _dot3(d1, w) / (speed * speed)
    g4 = wg * wg * (u_gamma - g2) - 2.0 * zg * wg * g3
    faa_di_bruno(pj, g1, g2, g3, g4, ref)
    return u_gamma


@njit
def path_reference(table, chain, t, settings, gains, p, v, ref):
    """Timing law of §3.6 at the current chain state (γ, γ̇, γ̈, γ⃛) and vehicle p, v (NED, SI).

    Fills ``ref`` (5, 3) with the time jet of p_d(γ(t)) (Faà di Bruno, γ⁗ algebraic in u_γ) and returns
    u_γ (the commanded γ̈ fed to the chain). On an open path the desired γ̇ drops to 0 past the end.
    """
    return path_reference_into(table, chain, t, settings, gains, p, v, ref, np.empty((5, 3)))


@njit
def path_reference_into(table, chain, t, settings, gains, p, v, ref, pj):
    """``path_reference`` with the caller's work array pj (5, 3) (it is left holding the path's γ-jet)."""
    return _path_reference(table, chain, t, settings, gains, _v3(p), _v3(v), ref, pj)


@njit
def gamma_chain_advance(chain, u_gamma, omega_gamma, zeta_gamma, dt):
    """Advance (γ, γ̇, γ̈, γ⃛) by dt with u_γ held: γ⁗ = ω_γ²(u_γ − γ̈) − 2ζ_γω_γγ⃛ (RK4)."""
    w2 = omega_gamma * omega_gamma
    c = 2.0 * zeta_gamma * omega_gamma
    x0, x1, x2, x3 = chain[0], chain[1], chain[2], chain[3]
    h = 0.5 * dt
    a1, a2, a3, a4 = x1, x2, x3, w2 * (u_gamma - x2) - c * x3
    b1, b2, b3 = x1 + h * a2, x2 + h * a3, x3 + h * a4
    b4 = w2 * (u_gamma - b2) - c * b3
    c1, c2, c3 = x1 + h * b2, x2 + h * b3, x3 + h * b4
    c4 = w2 * (u_gamma - c2) - c * c3
    d1, d2, d3 = x1 + dt * c2, x2 + dt * c3, x3 + dt * c4
    d4 = w2 * (u_gamma - d2) - c * d3
    s = dt / 6.0
    chain[0] = x0 + s * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
    chain[1] = x1 + s * (a2 + 2.0 * b2 + 2.0 * c2 + d2)
    chain[2] = x2 + s * (a3 + 2.0 * b3 + 2.0 * c3 + d3)
    chain[3] = x3 + s * (a4 + 2.0 * b4 + 2.0 * c4 + d4)


@njit_inline
def _heading_jet3(M, r):
    """``heading_jet`` of the rows r, r+1, r+2 of M (the first derivative and the next two): returns
    (ok, ψ, ψ', ψ''), the angles being 0 when not ok."""
    x1, y1 = M[r, 0], M[r, 1]
    den = x1 * x1 + y1 * y1
    if den < HEADING_MIN_SPEED * HEADING_MIN_SPEED:
        return False, 0.0, 0.0, 0.0
    num = x1 * M[r + 1, 1] - y1 * M[r + 1, 0]
    num_d = x1 * M[r + 2, 1] - y1 * M[r + 2, 0]
    den_d = 2.0 * (x1 * M[r + 1, 0] + y1 * M[r + 1, 1])
    return True, np.arctan2(y1, x1), num / den, (num_d * den - num * den_d) / (den * den)


@njit
def heading_jet(d1, d2, d3, out):
    """Heading ψ = atan2(y', x') of the horizontal part of d1 and its first two derivatives, given d1 and
    its derivatives d2, d3 (3,) with respect to the same variable. Returns False (out untouched) if
    ‖d1_xy‖ < HEADING_MIN_SPEED."""
    x1, y1 = d1[0], d1[1]
    den = x1 * x1 + y1 * y1
    if den < HEADING_MIN_SPEED * HEADING_MIN_SPEED:
        return False
    num = x1 * d2[1] - y1 * d2[0]
    num_d = x1 * d3[1] - y1 * d3[0]
    den_d = 2.0 * (x1 * d2[0] + y1 * d2[1])
    out[0] = np.arctan2(y1, x1)
    out[1] = num / den
    out[2] = (num_d * den - num * den_d) / (den * den)
    return True


@njit_inline
def _yaw_reference(settings, yaw_in, heading, ok, state):
    """The yaw jet (tuple) by mode; in heading mode hold the last valid heading when undefined."""
    mode = int(settings[SETTINGS.yaw_mode])
    if mode == YAW_GIVEN:
        return (yaw_in[0], yaw_in[1], yaw_in[2])
    if mode == YAW_HEADING:
        if ok:
            state[STATE.psi_hold] = heading[0]
            return heading
        return (state[STATE.psi_hold], 0.0, 0.0)
    return (settings[SETTINGS.yaw], 0.0, 0.0)


@njit
def _state_rotation(x):
    return quat_to_rot(quat_normalize(x[6:10]))


@njit
def bs_step_path(x, t, dt, table, settings, yaw_in, gains, mass, J_diag, state, ref, out):
    """Path-following control step (see the module doc for the arguments)."""
    bs_step_path_into(x, t, dt, table, settings, yaw_in, gains, mass, J_diag, state, ref, out,
                      np.empty((3, 3)), np.empty((5, 3)))


@njit
def bs_step_path_into(x, t, dt, table, settings, yaw_in, gains, mass, J_diag, state, ref, out, R, pj):
    """``bs_step_path`` with the caller's work arrays R (3, 3) and pj (5, 3) (no allocation per step)."""
    # the state read element by element: no array views (each costs a reference count) per control step
    p = (x[0], x[1], x[2])
    v = (x[3], x[4], x[5])
    normalized_quat_to_rot_into((x[6], x[7], x[8], x[9]), R)
    omega = (x[10], x[11], x[12])
    chain = state[STATE.gamma:STATE.gamma + 4]
    # pj: the path's γ-jet at γ, from the timing law
    u_gamma = _path_reference(table, chain, t, settings, gains, p, v, ref, pj)
    if int(settings[SETTINGS.yaw_mode]) == YAW_HEADING:
        # heading of the path tangent: ψ(γ), ψ'(γ), ψ''(γ), then in time by the chain rule
        ok, h0, h1, h2 = _heading_jet3(pj, 1)
        heading = (h0, h1 * chain[1], h2 * chain[1] * chain[1] + h1 * chain[2])
    else:  # the other modes do not read it
        ok, heading = False, (0.0, 0.0, 0.0)
    yaw = _yaw_reference(settings, yaw_in, heading, ok, state)
    _bs_law(p, v, R, omega, ref, yaw, (state[STATE.dhat], state[STATE.dhat + 1], state[STATE.dhat + 2]), gains, mass,
            J_diag, out)
    out[OUT.gamma] = chain[0]
    out[OUT.gamma_dot] = chain[1]
    out[OUT.u_gamma] = u_gamma
    gamma_chain_advance(chain, u_gamma, gains[GAINS.omega_gamma], gains[GAINS.zeta_gamma], dt)
    _disturbance_update_state(state, out, _d_max(gains, mass), dt)


@njit
def bs_step_traj(x, dt, ref, yaw_in, settings, gains, mass, J_diag, state, out):
    """Trajectory-tracking control step, γ ≡ t (see the module doc for the arguments)."""
    bs_step_traj_into(x, dt, ref, yaw_in, settings, gains, mass, J_diag, state, out, np.empty((3, 3)))


@njit
def bs_step_traj_into(x, dt, ref, yaw_in, settings, gains, mass, J_diag, state, out, R):
    """``bs_step_traj`` with the caller's work array R (3, 3) (no allocation per step)."""
    # the state read element by element: no array views (each costs a reference count) per control step
    p = (x[0], x[1], x[2])
    v = (x[3], x[4], x[5])
    normalized_quat_to_rot_into((x[6], x[7], x[8], x[9]), R)
    omega = (x[10], x[11], x[12])
    if int(settings[SETTINGS.yaw_mode]) == YAW_HEADING:
        ok, h0, h1, h2 = _heading_jet3(ref, 1)  # heading of the reference velocity
    else:  # the other modes do not read it
        ok, h0, h1, h2 = False, 0.0, 0.0, 0.0
    yaw = _yaw_reference(settings, yaw_in, (h0, h1, h2), ok, state)
    _bs_law(p, v, R, omega, ref, yaw, (state[STATE.dhat], state[STATE.dhat + 1], state[STATE.dhat + 2]), gains, mass,
            J_diag, out)
    out[OUT.gamma] = 0.0
    out[OUT.gamma_dot] = 1.0
    out[OUT.u_gamma] = 0.0
    _disturbance_update_state(state, out, _d_max(gains, mass), dt)


bs_step = bs_step_path


# ================================================================================================
# Python wrapper


def init_controller_state(table, p, yaw: float = 0.0) -> np.ndarray:
    """A fresh controller state: γ at the path point closest to ``p`` (if a path table is given), γ̇ =
    γ̈ = γ⃛ = 0, d̂ = 0, held heading = ``yaw`` (rad)."""
    s = np.zeros(STATE.size)
    if table is not None:
        s[STATE.gamma] = path_closest_gamma(table, np.asarray(p, dtype=float), 400)
    s[STATE.psi_hold] = yaw
    return s


def _as_state13(state) -> np.ndarray:
    """Accept a ≥13-vector [p, v, q, ω, ...] or a tuple (p, v, R, ω)."""
    if isinstance(state, (tuple, list)) and len(state) == 4:
        p, v, R, w = (np.asarray(a, dtype=float) for a in state)
        return np.concatenate([p, v, rot_to_quat(np.ascontiguousarray(R)), w])
    x = np.asarray(state, dtype=float).reshape(-1)
    if x.size < 13:
        raise UserError("state: expected [p, v, q, ω, ...] (>= 13 numbers) or (p, v, R, ω)")
    return np.ascontiguousarray(x[:13])


class BacksteppingController:
    """Backstepping controller for a quadrotor (MATH_SPEC §3; derived in swarmgnc's MATH_SPEC).

    ``gains`` a ``BacksteppingGains``; ``mass`` (kg) and ``J`` (3 diagonal values or a (3, 3) diagonal
    matrix, kg·m²) are the controller's nominal model. With a ``path`` (swarmgnc.guidance.paths.Path) it
    follows the path at ``v_ref`` (m/s) using the timing law; without one it tracks the reference jet
    passed to ``step`` (trajectory mode). ``yaw_mode``: "constant" (at ``yaw`` rad), "heading" (path
    tangent, or reference velocity in trajectory mode) or "given" (``yaw_ref`` passed to ``step``).
    """

    def __init__(self, gains: BacksteppingGains | None = None, mass: float = 1.3,
                 J=(0.015, 0.015, 0.025), path=None, v_ref: float = 1.0, yaw_mode: str = "constant",
                 yaw: float = 0.0, ramp_time: float = 0.0):
        self.gains = gains if gains is not None else BacksteppingGains()
        if not (math.isfinite(mass) and mass > 0.0):
            raise UserError("mass: must be a positive number of kg")
        J = np.asarray(J, dtype=float)
        J_diag = np.diag(J).copy() if J.ndim == 2 else J.reshape(-1)
        if J_diag.size != 3 or not np.all(J_diag > 0.0):
            raise UserError("J: expected 3 positive diagonal inertias (kg m^2)")
        self.mass = float(mass)
        self.J_diag = J_diag
        self.path = path
        self.table = path.to_array() if path is not None else None
        self.settings = path_settings(v_ref=v_ref, ramp_time=ramp_time, yaw_mode=yaw_mode, yaw=yaw)
        self.gains_arr = self.gains.to_array()
        self.state = init_controller_state(None, np.zeros(3), yaw)
        self.ref = np.zeros((5, 3))
        self.out = np.zeros(OUT.size)
        self._initialised = False

    def reset(self, state, t0: float = 0.0) -> None:
        """Initialise γ at the path point closest to the vehicle, γ̇ = γ̈ = γ⃛ = 0, d̂ = 0; the v_ref ramp
        starts at ``t0``; the held heading starts at the vehicle's yaw."""
        x = _as_state13(state)
        yaw0 = float(rot_to_euler_zyx(_state_rotation(x))[2])
        if int(self.settings[SETTINGS.yaw_mode]) == YAW_CONSTANT:
            yaw0 = float(self.settings[SETTINGS.yaw])
        self.state = init_controller_state(self.table, x[0:3], yaw0)
        self.settings[SETTINGS.t0] = t0
        self._initialised = True

    @property
    def gamma(self) -> np.ndarray:
        """(γ, γ̇, γ̈, γ⃛) of the path-parameter chain."""
        return self.state[STATE.gamma:STATE.gamma + 4].copy()

    @property
    def dhat(self) -> np.ndarray:
        """Disturbance-force estimate (N, NED)."""
        return self.state[STATE.dhat:STATE.dhat + 3].copy()

    def step(self, state, t: float, dt: float, ref=None, yaw_ref=None) -> np.ndarray:
        """Wrench [T, τx, τy, τz] (N, N·m) for the current state; advances the internal states by dt.

        ``state``: [p, v, q, ω, ...] (≥ 13) or (p, v, R, ω). Trajectory mode (no path): ``ref`` (5, 3) is
        required. ``yaw_ref`` (3,) is used in "given" yaw mode. Diagnostics are in ``self.out``.
        """
        x = _as_state13(state)
        if not self._initialised:
            self.reset(x, t0=t)
        yaw_in = np.zeros(3) if yaw_ref is None else np.asarray(yaw_ref, dtype=float)
        if int(self.settings[SETTINGS.yaw_mode]) == YAW_GIVEN and yaw_ref is None:
            raise UserError("yaw_ref: required in 'given' yaw mode")
        if self.table is not None:
            bs_step_path(x, float(t), float(dt), self.table, self.settings, yaw_in, self.gains_arr,
                         self.mass, self.J_diag, self.state, self.ref, self.out)
        else:
            if ref is None:
                raise UserError("ref: a (5, 3) reference jet is required without a path")
            self.ref[:] = np.asarray(ref, dtype=float)
            bs_step_traj(x, float(dt), self.ref, yaw_in, self.settings, self.gains_arr, self.mass,
                         self.J_diag, self.state, self.out)
        return self.out[OUT.t:OUT.t + 4].copy()


# ---- as the quadrotor's parts (core.parts) ---------------------------------------------------------------
# the path reference: p_d(γ(t)) with γ by the timing law of MATH_SPEC §3.6, whose chain lives in ``state``
# (STATE.gamma, the controller state array) and whose gains in ``gains`` (the BS gains array)
PathReference = namedtuple("PathReference", "table settings yaw jet path_jet gains state")
BsController = namedtuple("BsController", "gains state")


@implements(reference_begin, PathReference)
def _path_begin(ref):
    pass


@implements(reference_end, PathReference)
def _path_end(ref, dt):
    pass


@implements(reference_sample, PathReference)
def _path_sample(ref, t, dt, p, v):
    chain = ref.state[STATE.gamma:STATE.gamma + 4]
    u_gamma = path_reference_into(ref.table, chain, t, ref.settings, ref.gains, p, v, ref.jet, ref.path_jet)
    gamma_chain_advance(chain, u_gamma, ref.gains[GAINS.omega_gamma], ref.gains[GAINS.zeta_gamma], dt)


@njit
def _bs_wrench(state, landed, wrench, out):
    for i in range(4):
        wrench[i] = out[i]
    if landed:
        for i in range(3):
            state[STATE.dhat + i] = 0.0  # the ground's reaction is not a disturbance to learn
    return out[OUT.v]


@implements(controller_step, BsController, PathReference)
def _bs_path_step(ctrl, ref, x, t, dt, mass, J, T_min, T_max, landed, sat_flags, wrench, out, R):
    # the path's reference is part of the law (its γ chain, its heading)
    bs_step_path_into(x, t, dt, ref.table, ref.settings, ref.yaw, ctrl.gains, mass, J, ctrl.state, ref.jet, out, R,
                      ref.path_jet)
    return _bs_wrench(ctrl.state, landed, wrench, out)


@implements(controller_step, BsController, TrajectoryReference)
def _bs_trajectory_step(ctrl, ref, x, t, dt, mass, J, T_min, T_max, landed, sat_flags, wrench, out, R):
    bs_step_traj_into(x, dt, ref.jet, ref.yaw, ref.settings, ctrl.gains, mass, J, ctrl.state, out, R)
    return _bs_wrench(ctrl.state, landed, wrench, out)


def quad_controller(config, params, bs_gains, bs_state):
    """The quadrotor's backstepping part: its gains and state are the loop's (they carry the path's timing)."""
    return BsController(bs_gains, bs_state)
