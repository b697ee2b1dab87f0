"""Geometric tracking controller on SE(3) for the quadrotor.

T. Lee, M. Leok, N. H. McClamroch, "Geometric tracking control of a quadrotor UAV on SE(3)", IEEE CDC 2010
(the controller RotorPy flies). The paper already writes the model z-down: m v̇ = m g e3 − f R e3 with the
thrust f along −b3, which is swarmgnc's NED world / FRD body (R body→world, Ω body rates), so the law is
taken with its signs as printed:

    e_x = x − x_d,  e_v = v − v_d
    t   = k_x e_x + k_v e_v + m g e3 − m ẍ_d          (−A of the paper: b3d = t/‖t‖, f = t·R e3)
    b2d = b3d × b1d / ‖b3d × b1d‖,  R_d = [b2d × b3d, b2d, b3d],  b1d = (cos ψ_d, sin ψ_d, 0)
    e_R = ½ (R_dᵀR − RᵀR_d)^∨,  e_Ω = Ω − RᵀR_d Ω_d
    M   = −k_R e_R − k_Ω e_Ω + Ω × JΩ − J (Ω̂ RᵀR_d Ω_d − RᵀR_d Ω̇_d)

with the attitude error function Ψ(R, R_d) = ½ tr(I − R_dᵀR) ∈ [0, 2]: the attitude error converges
exponentially from any start with Ψ < 2 and a rate error ‖e_Ω‖² < 2 k_R (2 − Ψ) / λ_min(J) (the paper's
almost-global region; Ψ = 2 is a 180° error).

Ω_d and Ω̇_d come from R_d, Ṙ_d, R̈_d (Ω̂_d = R_dᵀṘ_d, Ω̂̇_d = R_dᵀR̈_d − Ω̂_d², whose antisymmetric part is
R_dᵀR̈_d's), hence from ṫ and ẗ: these need ė_v and ë_v, taken from the model with the commanded thrust
(v̇ = g e3 − f R e3 / m, as in the paper's proof) and the reference's jerk and snap (rows 3 and 4 of the
reference jet). The desired frame's jet is backstepping's (same construction of b1d, b2d from the thrust
axis and the heading). A nominal linear drag D (``Se3Gains.drag``; QuadSim gives it the preset's rotor
drag, as it does the backstepping's) is a known force at the reference velocity, −D ẋ_d: it joins the
feed-forward as the acceleration D ẋ_d / m with its derivatives (not in the paper). Thrust is clipped to
[T_min, T_max]; the allocator (control/mixer.py) turns [f, M] into rotor speeds.

Gains: k_x (N/m), k_v (N·s/m), k_R (N·m/rad), k_Ω (N·m·s/rad), scalars as in the paper. ``Se3Gains`` leaves
them None by default and derives them from closed-loop bandwidths and the vehicle's mass and inertia, so one
default serves every preset (see ``Se3Gains``).

Kernels (numba, float64 arrays)::

    se3_control(p, v, R, omega, ref, yaw, gains, mass, J_diag, T_min, T_max, out)
        The law for p, v (3,), R (3, 3), Ω (3,), the reference jet ref (5, 3) = x_d … x⁗_d, the yaw jet yaw (3,)
        = ψ_d, ψ̇_d, ψ̈_d; writes ``out`` (OUT.size,): wrench [f, Mx, My, Mz] in out[OUT.t:OUT.t+4] and the
        errors, Ψ, R_d, Ω_d, Ω̇_d (see the O_* indices).
    se3_step(x, ref, yaw_in, settings, gains, mass, J_diag, T_min, T_max, state, out, R)
        One control step on the state x (≥ 13: p, v, q, Ω) with the yaw by backstepping's ``settings`` mode
        (constant, heading of the reference velocity — held below 0.05 m/s, in ``state`` —, or ``yaw_in``);
        R (3, 3) is the caller's work array.
"""

from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import asdict, dataclass

import numpy as np

from swarmgnc.control.backstepping import (
    SETTINGS,
    YAW_GIVEN,
    YAW_HEADING,
    _add3,
    _col3,
    _cols_times3,
    _cross3,
    _desired_frame3,
    _dot3,
    _heading_jet3,
    _matTvec3,
    _normalize_jet3,
    _put3,
    _row3,
    _scale3,
    _sub3,
    _vex_antisym_gram,
)
from swarmgnc.core.errors import UserError
from swarmgnc.core.jit import njit
from swarmgnc.core.layout import Layout
from swarmgnc.core.parts import implements
from swarmgnc.core.quad_steps import controller_step, reference_sample
from swarmgnc.core.rotations import normalized_quat_to_rot_into

GRAVITY = 9.80665

# ---- gains array (Se3Gains.to_array) ----
GAINS = Layout(
    "geometric_gains",
    kx=1,  # k_x (N/m)
    kv=1,  # k_v (N·s/m)
    kr=1,  # k_R (N·m/rad)
    kw=1,  # k_Ω (N·m·s/rad)
    drag=3,  # nominal linear drag D (3,), kg/s, for the drag feed-forward; 0 = none
)

# ---- controller state: the heading held while the reference velocity is too slow to define one ----
STATE = Layout(
    "geometric_state",
    psi_hold=1,
)

# ---- out array ----
OUT = Layout(
    "geometric_out",
    t=4,  # thrust f (N); OUT.t:OUT.t+4 is the wrench [f, Mx, My, Mz] (N, N·m, body FRD)
    ex=3,  # e_x (3), m
    ev=3,  # e_v (3), m/s
    er=3,  # e_R (3)
    ew=3,  # e_Ω (3), rad/s
    psi=1,  # Ψ(R, R_d) ∈ [0, 2]
    rd=9,  # R_d (9), row-major
    wd=3,  # Ω_d (3), rad/s
    wd_dot=3,  # Ω̇_d (3), rad/s²
)


@dataclass(frozen=True)
class Se3Gains:
    """Gains of the SE(3) controller. k_x, k_v, k_R, k_Omega in the paper's units (N/m, N·s/m, N·m/rad,
    N·m·s/rad); each left None is derived from a closed-loop bandwidth and the vehicle's mass m and roll
    inertia J_xx (``to_array``):

        k_x = m ω_x²,  k_v = 2 ζ_x ω_x m,  k_R = J_xx ω_R²,  k_Ω = 2 ζ_R ω_R J_xx

    so that near hover the position error obeys ë + 2ζ_xω_x ė + ω_x² e = 0 and the roll/pitch error the same
    with ω_R, ζ_R, on any preset (yaw, with J_zz > J_xx, is slower by √(J_xx/J_zz), as with the paper's scalar
    gains). Defaults: ω_R = 12 rad/s, ζ_R = 1 — the bandwidth of the PID's attitude cascade (attitude P 7 s⁻¹
    times rate P 20 s⁻¹: ω² = 140, ω ≈ 11.8 rad/s); ω_x = 4 rad/s, ζ_x = 1 — the paper's own k_x = 16 m, three
    times slower than the attitude, and critically damped (the paper's ζ = 0.7 overshoots a step by 5 %).
    At ω_x = 2 rad/s (the backstepping's k1 = 2 s⁻¹) the 4 m/s circle's error is half as large again
    (docs/dev/architecture.md has the figures).
    """

    k_x: float | None = None
    k_v: float | None = None
    k_R: float | None = None
    k_Omega: float | None = None
    omega_x: float = 4.0
    zeta_x: float = 1.0
    omega_R: float = 12.0
    zeta_R: float = 1.0
    drag: tuple = (0.0, 0.0, 0.0)

    def __post_init__(self):
        drag = tuple(float(x) for x in self.drag)
        if len(drag) != 3 or not all(math.isfinite(x) and x >= 0.0 for x in drag):
            raise UserError("se3.drag: needs three finite values >= 0 (kg/s)")
        object.__setattr__(self, "drag", drag)
        for name in ("k_x", "k_v", "k_R", "k_Omega", "omega_x", "zeta_x", "omega_R", "zeta_R"):
            val = getattr(self, name)
            if val is None and name.startswith("k_"):
                continue
            if isinstance(val, bool) or not isinstance(val, (int, float)) or not (math.isfinite(val) and val > 0):
                raise UserError(f"se3.{name}: must be a positive finite number, got {val!r}")

    def to_array(self, mass: float, J_diag) -> np.ndarray:
        """The gains array for a vehicle of ``mass`` (kg) and principal inertia ``J_diag`` (kg m²)."""
        jxx = float(J_diag[0])
        a = np.empty(GAINS.size)
        a[GAINS.kx] = self.k_x if self.k_x is not None else mass * self.omega_x ** 2
        a[GAINS.kv] = self.k_v if self.k_v is not None else 2.0 * self.zeta_x * self.omega_x * mass
        a[GAINS.kr] = self.k_R if self.k_R is not None else jxx * self.omega_R ** 2
        a[GAINS.kw] = self.k_Omega if self.k_Omega is not None else 2.0 * self.zeta_R * self.omega_R * jxx
        a[GAINS.drag:GAINS.drag + 3] = self.drag
        return a

    def as_dict(self) -> dict:
        return asdict(self)


def se3_state_init(yaw: float = 0.0) -> np.ndarray:
    """A fresh controller state: the held heading (rad)."""
    s = np.zeros(STATE.size)
    s[STATE.psi_hold] = yaw
    return s


@njit
def _se3_law(p, v, R, omega, ref, yaw, gains, mass, J, T_min, T_max, out):
    """``se3_control`` with p, v, Ω and the yaw jet as tuples."""
    kx = gains[GAINS.kx]
    kv = gains[GAINS.kv]
    kR = gains[GAINS.kr]
    kW = gains[GAINS.kw]
    m = mass
    r1 = _col3(R, 0)
    r2 = _col3(R, 1)
    r3 = _col3(R, 2)
    acc_d = _row3(ref, 2)
    jerk_d = _row3(ref, 3)
    snap_d = _row3(ref, 4)
    # the known drag force at the reference velocity, −D ẋ_d, joins the feed-forward with its derivatives
    dx, dy, dz = gains[GAINS.drag], gains[GAINS.drag + 1], gains[GAINS.drag + 2]
    vel_d = _row3(ref, 1)
    drag_a = (dx * vel_d[0] / m, dy * vel_d[1] / m, dz * vel_d[2] / m)
    drag_a1 = (dx * acc_d[0] / m, dy * acc_d[1] / m, dz * acc_d[2] / m)
    drag_a2 = (dx * jerk_d[0] / m, dy * jerk_d[1] / m, dz * jerk_d[2] / m)
    acc_d = _add3(acc_d, drag_a)
    jerk_d = _add3(jerk_d, drag_a1)
    snap_d = _add3(snap_d, drag_a2)
    g_e3 = (0.0, 0.0, GRAVITY)
    ex = _sub3(p, _row3(ref, 0))
    ev = _sub3(v, vel_d)
    # t = −A: the force the rotors should give, pointing along +b3d (down the desired body z)
    t0 = _add3(_add3(_scale3(kx, ex), _scale3(kv, ev)), _scale3(m, _sub3(g_e3, acc_d)))
    f_raw = _dot3(t0, r3)
    f = min(T_max, max(T_min, f_raw))
    clipped = f != f_raw
    # ė_v, ë_v from the model with the commanded thrust (the paper's v̇ = g e3 − f R e3 / m)
    ev1 = _sub3(_sub3(g_e3, _scale3(f / m, r3)), acc_d)
    t1 = _sub3(_add3(_scale3(kx, ev), _scale3(kv, ev1)), _scale3(m, jerk_d))
    r3_dot = _sub3(_scale3(omega[1], r1), _scale3(omega[0], r2))  # R Ω̂ e3
    f_dot = 0.0 if clipped else _dot3(t1, r3) + _dot3(t0, r3_dot)
    ev2 = _sub3(_scale3(-1.0 / m, _add3(_scale3(f_dot, r3), _scale3(f, r3_dot))), jerk_d)
    t2 = _sub3(_add3(_scale3(kx, ev1), _scale3(kv, ev2)), _scale3(m, snap_d))
    if _dot3(t0, t0) > (1e-6 * m * GRAVITY) ** 2:
        _, b3d, b3d1, b3d2 = _normalize_jet3(t0, t1, t2)
    else:  # no thrust direction asked for (a commanded free fall): keep the current axis
        b3d, b3d1, b3d2 = r3, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    b1d, b1d1, b1d2, b2d, b2d1, b2d2 = _desired_frame3(b3d, b3d1, b3d2, yaw[0], yaw[1], yaw[2])
    # Ω_d = (R_dᵀṘ_d)^∨, Ω̇_d = (antisymmetric part of R_dᵀR̈_d)^∨
    wd = _vex_antisym_gram(b1d, b2d, b3d, b1d1, b2d1, b3d1)
    wd_dot = _vex_antisym_gram(b1d, b2d, b3d, b1d2, b2d2, b3d2)
    eR = _vex_antisym_gram(b1d, b2d, b3d, r1, r2, r3)  # ½ (R_dᵀR − RᵀR_d)^∨
    wd_body = _matTvec3(R, _cols_times3(b1d, b2d, b3d, wd))  # RᵀR_d Ω_d
    wd_dot_body = _matTvec3(R, _cols_times3(b1d, b2d, b3d, wd_dot))  # RᵀR_d Ω̇_d
    eW = _sub3(omega, wd_body)
    Jw = (J[0] * omega[0], J[1] * omega[1], J[2] * omega[2])
    inner = _sub3(_cross3(omega, wd_body), wd_dot_body)
    M = _sub3(_add3(_scale3(-kR, eR), _scale3(-kW, eW)), _sub3((J[0] * inner[0], J[1] * inner[1], J[2] * inner[2]),
                                                                _cross3(omega, Jw)))
    out[OUT.t] = f
    _put3(out, OUT.t + 1, M)
    _put3(out, OUT.ex, ex)
    _put3(out, OUT.ev, ev)
    _put3(out, OUT.er, eR)
    _put3(out, OUT.ew, eW)
    out[OUT.psi] = 0.5 * (3.0 - _dot3(b1d, r1) - _dot3(b2d, r2) - _dot3(b3d, r3))
    for i in range(3):
        out[OUT.rd + 3 * i] = b1d[i]
        out[OUT.rd + 3 * i + 1] = b2d[i]
        out[OUT.rd + 3 * i + 2] = b3d[i]
    _put3(out, OUT.wd, wd)
    _put3(out, OUT.wd_dot, wd_dot)


@njit
def se3_control(p, v, R, omega, ref, yaw, gains, mass, J_diag, T_min, T_max, out):
    """The SE(3) law (see the module doc for the arguments)."""
    _se3_law((p[0], p[1], p[2]), (v[0], v[1], v[2]), R, (omega[0], omega[1], omega[2]), ref,
             (yaw[0], yaw[1], yaw[2]), gains, mass, J_diag, T_min, T_max, out)


@njit
def se3_step(x, ref, yaw_in, settings, gains, mass, J_diag, T_min, T_max, state, out, R):
    """One control step on the state x (≥ 13), the yaw by the ``settings`` mode (see the module doc)."""
    normalized_quat_to_rot_into((x[6], x[7], x[8], x[9]), R)
    mode = int(settings[SETTINGS.yaw_mode])
    if mode == YAW_GIVEN:
        yaw = (yaw_in[0], yaw_in[1], yaw_in[2])
    elif mode == YAW_HEADING:
        ok, h0, h1, h2 = _heading_jet3(ref, 1)  # heading of the reference velocity
        if ok:
            state[STATE.psi_hold] = h0
            yaw = (h0, h1, h2)
        else:
            yaw = (state[STATE.psi_hold], 0.0, 0.0)
    else:
        yaw = (settings[SETTINGS.yaw], 0.0, 0.0)
    _se3_law((x[0], x[1], x[2]), (x[3], x[4], x[5]), R, (x[10], x[11], x[12]), ref, yaw, gains, mass, J_diag,
             T_min, T_max, out)


# ---- as the quadrotor's part (core.parts) ----------------------------------------------------------------
Se3Controller = namedtuple("Se3Controller", "gains state")


@implements(controller_step, Se3Controller)
def _se3_controller_step(ctrl, ref, x, t, dt, mass, J, T_min, T_max, landed, sat_flags, wrench, out, R):
    reference_sample(ref, t, dt, x[0:3], x[3:6])
    se3_step(x, ref.jet, ref.yaw, ref.settings, ctrl.gains, mass, J, T_min, T_max, ctrl.state, out, R)
    for i in range(4):
        wrench[i] = out[i]
    return 0.0


def quad_controller(config, params, bs_gains, bs_state):
    """The quadrotor's SE(3) part from a ``QuadSimConfig`` (its ``se3_gains``; the preset's rotor drag fed
    forward with ``bs_drag_feedforward``)."""
    from dataclasses import replace

    sg = config.se3_gains or Se3Gains()
    if config.bs_drag_feedforward and not any(sg.drag):
        sg = replace(sg, drag=params.rotor_drag)
    return Se3Controller(sg.to_array(params.mass, params.inertia), se3_state_init(config.yaw))
