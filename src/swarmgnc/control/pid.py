"""Quadrotor cascaded PID baseline with the PX4 structure, in SI units (MATH_SPEC §5.1).

The cascade, as in PX4's ``PositionControl``, ``AttitudeControl`` and ``rate_control``:

    position P → velocity PID → acceleration → thrust (tilt limit) → attitude P (roll/pitch priority,
    yaw weight) → rate PID → wrench [T, τx, τy, τz]

PX4 works in normalised thrust and torque; here the acceleration setpoint is turned into a force with the
nominal mass and the angular-acceleration command into a torque with the nominal inertia, so the gains are
physical (s⁻¹, s⁻²) and do not depend on the vehicle.

Frames and units: world NED (z down, gravity +g on z), body FRD, quaternions Hamilton scalar-first
body→world, SI throughout (m, m/s, m/s², rad, rad/s, N, N·m).

Kernel
------
``pid_control(p, v, q, omega, accel_meas, ref, yaw, gains, mass, J, T_min, T_max, sat_flags, landed,
state, dt, out)`` advances the controller by one call of period ``dt`` (s) and writes the wrench.

* ``p, v`` (3): position (m) and inertial velocity (m/s), NED. ``q`` (4): attitude. ``omega`` (3): body
  rates (rad/s, FRD, bias-corrected gyro).
* ``accel_meas`` (3): inertial acceleration v̇ (m/s², NED) for the velocity loop's D term, or NaN in
  element 0 to let the kernel differentiate ``v`` itself. Either is low-passed at ``accel_lpf_hz``.
* ``ref`` (5, 3): the reference jet rows ``p_d, ṗ_d, p̈_d, p⃛_d, p⁗_d`` (only the first three are used).
  ``yaw`` (3): ``ψ_d, ψ̇_d, ψ̈_d`` (ψ̈_d unused).
* ``gains``: ``PidGains.to_array()``. ``mass`` (kg), ``J`` (3) principal inertia (kg m²): nominal values.
  ``T_min, T_max`` (N): the vehicle's collective-thrust limits.
* ``sat_flags`` (8): the allocator's saturation flags of the previous step, 1.0 = saturated
  (see ``SAT_*`` below). Pass zeros when there is no allocator feedback.
* ``landed`` (bool): no integration while landed.
* ``state`` (``STATE.size``): integrators and filter memories, layout ``S_*`` below; start from
  ``pid_state_init()`` (all zero means "first call": the filters seed themselves from the inputs).
* ``out`` (4 or ``OUT.size``): ``out[0:4]`` = wrench ``[T, τx, τy, τz]``; when long enough also the
  attitude setpoint ``q_d``, rate setpoint, acceleration and velocity setpoints (layout ``OUT_*``).

All loops run at the call rate unless ``posvel_divider`` = N > 1: then the position/velocity loop runs every
Nth call (with period N·dt) and its force and attitude setpoints are held in between; the thrust is
re-projected on the current body axis at every call.

Saturation flags (the allocator, ``control/mixer.py``, produces them; layout ``SAT``):

    0 SAT.t_high   collective thrust clipped high (more thrust was requested than delivered)
    1 SAT.t_low    collective thrust clipped low
    2 SAT.tx_pos   τx could not be increased (requested τx above what was delivered)
    3 SAT.tx_neg   τx could not be decreased
    4 SAT.ty_pos   5 SAT.ty_neg   6 SAT.tz_pos   7 SAT.tz_neg   likewise for τy, τz

Choices where MATH_SPEC §5.1 is silent (documented so they can be reviewed):

* Tilt limit: when the demanded thrust axis is tilted beyond ``tilt_max_deg``, the axis is tilted back to
  the limit in the same azimuth and the force magnitude is chosen to keep the demanded vertical force
  (PX4's vertical priority, ``thrust = thrust_z / cos``).
* Thrust limit: above ``T_max`` the vertical force is kept (up to ``T_max``) and the horizontal force is
  shortened (PX4's vertical priority, without its horizontal margin). The resulting "produced"
  acceleration feeds the horizontal tracking anti-windup.
* The collective thrust is the projection of the limited force on the *current* body axis,
  ``T = clip(−F·r3, T_min, T_max)``, and ``T_min`` when the axis points away from r3d.
* Vertical anti-windup uses either our own thrust clip or the allocator's ``SAT.t_high``/``SAT.t_low`` flags.
* ``anti_windup = False`` disables all three velocity-loop measures (vertical freeze, horizontal tracking,
  |I_v,z| clamp) and the allocator-direction freeze and clamp of the rate integrators; it exists to show
  what they do.
* ``landed`` freezes the velocity integrator as well as the rate integrators.
* Default tilt limit is 60°, not PX4's 45°: the 4 m/s circle of radius 1.5 m needs ≈ 47° plus margin.
"""

from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import asdict, dataclass

import numpy as np

from swarmgnc.control.mixer import SAT  # noqa: F401 - re-exported: the flags the anti-windup reads
from swarmgnc.core.errors import UserError
from swarmgnc.core.jit import njit
from swarmgnc.core.layout import Layout, pack
from swarmgnc.core.parts import implements
from swarmgnc.core.quad_steps import controller_step, reference_sample
from swarmgnc.core.rotations import cross, quat_conj, quat_mul, quat_to_rot, rot_to_quat

GRAVITY = 9.80665

# ---- packed gains: index constants (each vector takes three slots) ----
GAINS = Layout(
    "pid_gains",
    k_pos=3,  # position P (s⁻¹)
    k_vel_p=3,  # velocity P (s⁻¹)
    k_vel_i=3,  # velocity I (s⁻²)
    k_vel_d=3,  # velocity D on the measured acceleration (s)
    k_att=3,  # attitude P (s⁻¹)
    yaw_weight=1,  # w_yaw ∈ [0, 1]
    k_rate_p=3,  # rate P (s⁻¹)
    k_rate_i=3,  # rate I (s⁻²)
    k_rate_d=3,  # rate D on the measured angular acceleration (dimensionless)
    k_rate_ff=3,  # rate feed-forward (s⁻¹)
    rate_int_limit=3,  # |I_ω| clamp (rad/s²)
    rate_max=3,  # rate setpoint limits (rad/s)
    v_xy_max=1,  # horizontal speed setpoint limit (m/s)
    v_up=1,  # climb speed limit (m/s)
    v_down=1,  # descent speed limit (m/s)
    tilt_max=1,  # tilt limit (rad)
    vel_int_z_limit=1,  # |I_v,z| clamp (m/s²)
    accel_lpf_hz=1,  # cut-off of the acceleration filter for the velocity D term (Hz)
    dterm_lpf_hz=1,  # cut-off of the angular-acceleration filter for the rate D term (Hz)
    rate_i_err_scale=1,  # rate error at which the rate integration fades to zero (rad/s)
    use_velocity_ff=1,  # 1.0 = velocity feed-forward on
    use_acceleration_ff=1,  # 1.0 = acceleration feed-forward on
    use_yaw_rate_ff=1,  # 1.0 = yaw-rate feed-forward on
    anti_windup=1,  # 1.0 = anti-windup on
    posvel_divider=1,  # the position/velocity loop runs every N-th call
)

# ---- controller state: index constants ----
STATE = Layout(
    "pid_state",
    vel_int=3,  # I_v (3), m/s²
    rate_int=3,  # I_ω (3), rad/s²
    acc_f=3,  # filtered v̇ (3), m/s²
    vel_prev=3,  # v at the previous position/velocity step (3), m/s
    rate_prev=3,  # ω at the previous call (3), rad/s
    rate_dot_f=3,  # filtered ω̇ (3), rad/s²
    force=3,  # held limited force setpoint F (3), N, NED
    qd=4,  # held attitude setpoint q_d (4)
    acc_sp=3,  # held acceleration setpoint (3), m/s²
    vel_sp=3,  # held velocity setpoint (3), m/s
    tick=1,  # call counter modulo posvel_divider
    init=1,  # 0 before the first call, 1 after
)

# ---- allocator saturation flags: the allocator's (control/mixer.py) ----
SAT_FLAGS_SIZE = SAT.size

# ---- outputs ----
OUT = Layout(
    "pid_out",
    thrust=1,  # T (N)
    torque=3,  # τ (3), N·m, body FRD
    qd=4,  # attitude setpoint q_d (4)
    rate_sp=3,  # rate setpoint ω_sp (3), rad/s
    acc_sp=3,  # acceleration setpoint a_sp (3), m/s², NED
    vel_sp=3,  # velocity setpoint v_sp (3), m/s, NED
)


def _vec3(name: str, value, *, positive: bool = False) -> tuple:
    try:
        vals = tuple(float(v) for v in value)
    except TypeError:
        raise UserError(f"pid.{name}: needs three numbers, got {value!r}") from None
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise UserError(f"pid.{name}: needs three finite numbers, got {value!r}")
    if positive and min(vals) <= 0:
        raise UserError(f"pid.{name}: all three must be > 0, got {vals}")
    if min(vals) < 0:
        raise UserError(f"pid.{name}: must be >= 0, got {vals}")
    return vals


@dataclass
class PidGains:
    """Gains and limits of the cascaded PID (MATH_SPEC §5.1 defaults, SI).

    Vectors are per world axis (x, y, z = N, E, D) for the position/velocity loops and per body axis
    (roll, pitch, yaw) for the attitude/rate loops.

    Feed-forwards: both ``use_velocity_ff`` and ``use_acceleration_ff`` are on by default, and that is the
    baseline configuration experiments should use and name; MATH_SPEC §5.1 asks for the a_ff-off variant
    to be run as well: without it the 3–4 m/s circles are lost (MSE_xy ≈ 4 m² on the ideal model).
    """

    k_pos: tuple = (1.0, 1.0, 1.0)  # s⁻¹
    k_vel_p: tuple = (2.0, 2.0, 4.0)  # s⁻¹
    k_vel_i: tuple = (0.4, 0.4, 2.0)  # s⁻²
    k_vel_d: tuple = (0.2, 0.2, 0.0)  # s
    k_att: tuple = (7.0, 7.0, 3.0)  # s⁻¹
    yaw_weight: float = 0.4  # PX4 MC_YAW_WEIGHT
    k_rate_p: tuple = (20.0, 20.0, 10.0)  # s⁻¹
    k_rate_i: tuple = (5.0, 5.0, 2.0)  # s⁻²
    k_rate_d: tuple = (0.0, 0.0, 0.0)  # dimensionless (angular acceleration → angular acceleration)
    k_rate_ff: tuple = (0.0, 0.0, 0.0)  # s⁻¹
    rate_int_limit: tuple = (30.0, 30.0, 10.0)  # rad/s² (≈ 0.45 / 0.15 N·m on a 1.3 kg, J = 0.015 frame)
    rate_max_deg_s: tuple = (220.0, 220.0, 200.0)  # PX4 MC_ROLLRATE_MAX / MC_YAWRATE_MAX
    v_xy_max: float = 12.0  # m/s (PX4 MPC_XY_VEL_MAX)
    v_up: float = 3.0  # m/s (PX4 MPC_Z_VEL_MAX_UP)
    v_down: float = 1.5  # m/s (PX4 MPC_Z_VEL_MAX_DN)
    tilt_max_deg: float = 60.0  # PX4 uses 45°; the 4 m/s, 1.5 m circle needs ≈ 47°
    vel_int_z_limit: float = GRAVITY  # |I_v,z| ≤ g (m/s²)
    accel_lpf_hz: float = 5.0  # PX4 MPC_VELD_LP
    dterm_lpf_hz: float = 30.0  # PX4 IMU_DGYRO_CUTOFF
    rate_int_err_scale_deg_s: float = 400.0  # i_f = max(0, 1 − (e_ω/400°/s)²)
    use_velocity_ff: bool = True
    use_acceleration_ff: bool = True
    use_yaw_rate_ff: bool = True
    anti_windup: bool = True
    posvel_divider: int = 1

    def __post_init__(self):
        for name in ("k_vel_i", "k_vel_d", "k_att", "k_rate_i", "k_rate_d", "k_rate_ff", "rate_int_limit"):
            setattr(self, name, _vec3(name, getattr(self, name)))
        for name in ("k_pos", "k_vel_p", "k_rate_p", "rate_max_deg_s"):
            setattr(self, name, _vec3(name, getattr(self, name), positive=True))
        for name in ("v_xy_max", "v_up", "v_down", "accel_lpf_hz", "dterm_lpf_hz", "rate_int_err_scale_deg_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise UserError(f"pid.{name}: must be a positive number, got {value!r}")
        if not (isinstance(self.vel_int_z_limit, (int, float)) and self.vel_int_z_limit >= 0):
            raise UserError(f"pid.vel_int_z_limit: must be >= 0, got {self.vel_int_z_limit!r}")
        if not (isinstance(self.yaw_weight, (int, float)) and 0.0 <= self.yaw_weight <= 1.0):
            raise UserError(f"pid.yaw_weight: must be in [0, 1], got {self.yaw_weight!r}")
        if not (isinstance(self.tilt_max_deg, (int, float)) and 0.0 < self.tilt_max_deg < 90.0):
            raise UserError(f"pid.tilt_max_deg: must be in (0, 90) degrees, got {self.tilt_max_deg!r}")
        if isinstance(self.posvel_divider, bool) or not isinstance(self.posvel_divider, int) \
                or self.posvel_divider < 1:
            raise UserError(f"pid.posvel_divider: must be an integer >= 1, got {self.posvel_divider!r}")
        for name in ("use_velocity_ff", "use_acceleration_ff", "use_yaw_rate_ff", "anti_windup"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise UserError(f"pid.{name}: must be true or false, got {getattr(self, name)!r}")

    def to_array(self) -> np.ndarray:
        return pack(GAINS, self, rate_max=np.radians(self.rate_max_deg_s), tilt_max=math.radians(self.tilt_max_deg), rate_i_err_scale=math.radians(self.rate_int_err_scale_deg_s))

    def as_dict(self) -> dict:
        return asdict(self)


def pid_state_size() -> int:
    return STATE.size


def pid_state_init() -> np.ndarray:
    """A fresh controller state: zero integrators; the filters seed themselves on the first call."""
    return np.zeros(STATE.size)


# ----------------------------------------------------------------------------------------------------
# kernels
# ----------------------------------------------------------------------------------------------------

@njit
def _lpf_alpha(cutoff_hz, dt):
    """Weight of a first-order low-pass y += α (x − y) with cut-off ``cutoff_hz`` at step ``dt``."""
    tau = 1.0 / (2.0 * np.pi * cutoff_hz)
    return dt / (dt + tau)


@njit
def constrain_xy(v0x, v0y, v1x, v1y, vmax):
    """v0 + v1 limited to norm ``vmax``, keeping as much of v0 as fits (priority to v0; PX4 constrainXY).

    Returns the limited 2-vector as a tuple.
    """
    sx = v0x + v1x
    sy = v0y + v1y
    if sx * sx + sy * sy <= vmax * vmax:
        return sx, sy
    n0 = math.sqrt(v0x * v0x + v0y * v0y)
    if n0 >= vmax:
        return v0x / n0 * vmax, v0y / n0 * vmax
    n1 = math.sqrt(v1x * v1x + v1y * v1y)
    if n0 < 1e-9:
        return v1x / n1 * vmax, v1y / n1 * vmax
    # v0 + s u1 with ‖·‖ = vmax, s ≥ 0: s² + 2 (u1·v0) s + (‖v0‖² − vmax²) = 0
    ux = v1x / n1
    uy = v1y / n1
    b = ux * v0x + uy * v0y
    c = n0 * n0 - vmax * vmax
    s = -b + math.sqrt(b * b - c)
    return v0x + s * ux, v0y + s * uy


@njit
def desired_frame(r3d, yaw):
    """R_d = [r1d r2d r3d] from the thrust axis r3d and heading ψ (MATH_SPEC §3.4, values only).

    r2d = normalize(r3d × h), r1d = r2d × r3d, h = [cos ψ, sin ψ, 0]. Singular only for r3d ∥ h
    (a 90° tilt, excluded by the tilt limit); there the frame is built from [−sin ψ, cos ψ, 0] instead.
    """
    h = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    c = cross(r3d, h)
    n = math.sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2])
    if n < 1e-9:
        h2 = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
        r1d = cross(h2, r3d)
        r1d = r1d / math.sqrt(r1d[0] * r1d[0] + r1d[1] * r1d[1] + r1d[2] * r1d[2])
        r2d = cross(r3d, r1d)
    else:
        r2d = c / n
        r1d = cross(r2d, r3d)
    Rd = np.empty((3, 3))
    for i in range(3):
        Rd[i, 0] = r1d[i]
        Rd[i, 1] = r2d[i]
        Rd[i, 2] = r3d[i]
    return Rd


@njit
def _shortest_arc(a, b):
    """Unit quaternion of the smallest rotation taking unit vector ``a`` onto unit vector ``b``."""
    q = np.empty(4)
    d = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    c = cross(a, b)
    if d < -1.0 + 1e-9 and c[0] * c[0] + c[1] * c[1] + c[2] * c[2] < 1e-18:
        # antiparallel: a half turn about any axis perpendicular to a
        if abs(a[0]) < 0.9:
            axis = cross(a, np.array([1.0, 0.0, 0.0]))
        else:
            axis = cross(a, np.array([0.0, 1.0, 0.0]))
        n = math.sqrt(axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2])
        q[0] = 0.0
        q[1] = axis[0] / n
        q[2] = axis[1] / n
        q[3] = axis[2] / n
        return q
    q[0] = 1.0 + d
    q[1] = c[0]
    q[2] = c[1]
    q[3] = c[2]
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return q / n


@njit
def attitude_control(q, q_d, yaw_rate_ff, gains, rate_sp):
    """Attitude P with roll/pitch priority (PX4 AttitudeControl): writes the body-rate setpoint (rad/s).

    The reduced attitude turns the body z axis onto the desired one by the shortest arc; only the
    fraction ``yaw_weight`` of the remaining rotation about the desired z axis is added back, so the
    thrust axis is corrected first. e_q = 2 sign(q_e0) q_e,vec with q_e = q⁻¹ ⊗ q_d;
    ω_sp = K_att ∘ e_q + (R^T u3) ψ̇_ff, clipped to the rate limits.
    """
    R = quat_to_rot(q)
    Rd = quat_to_rot(q_d)
    e_z = R[:, 2].copy()
    e_zd = Rd[:, 2].copy()
    q_red = _shortest_arc(e_z, e_zd)
    if abs(q_red[1]) > 1.0 - 1e-5 or abs(q_red[2]) > 1.0 - 1e-5:
        # thrust axis exactly reversed: the full attitude error already has no yaw part to de-weight
        qd_red = q_d.copy()
    else:
        qd_red = quat_mul(q_red, q)
    q_mix = quat_mul(quat_conj(qd_red), q_d)
    if q_mix[0] < 0.0:
        q_mix = -q_mix
    w = gains[GAINS.yaw_weight]
    m0 = min(1.0, max(-1.0, q_mix[0]))
    m3 = min(1.0, max(-1.0, q_mix[3]))
    yaw_part = np.array([math.cos(w * math.acos(m0)), 0.0, 0.0, math.sin(w * math.asin(m3))])
    q_target = quat_mul(qd_red, yaw_part)
    q_e = quat_mul(quat_conj(q), q_target)
    sgn = 1.0 if q_e[0] >= 0.0 else -1.0
    for i in range(3):
        rate_sp[i] = gains[GAINS.k_att + i] * 2.0 * sgn * q_e[i + 1]
    if gains[GAINS.use_yaw_rate_ff] > 0.5:
        # world-z yaw rate expressed in the body frame: R^T u3 = third row of R
        for i in range(3):
            rate_sp[i] += R[2, i] * yaw_rate_ff
    for i in range(3):
        lim = gains[GAINS.rate_max + i]
        rate_sp[i] = min(lim, max(-lim, rate_sp[i]))


@njit
def _position_velocity_loop(p, v, accel_meas, ref, gains, mass, T_min, T_max, sat_flags, landed,
                            state, dt, first):
    """Position P → velocity PID → limited force; updates the held force, acceleration and velocity
    setpoints in ``state`` and the velocity integrator. Returns the thrust axis r3d (3)."""
    g = GRAVITY
    use_vff = gains[GAINS.use_velocity_ff] > 0.5
    use_aff = gains[GAINS.use_acceleration_ff] > 0.5
    aw = gains[GAINS.anti_windup] > 0.5

    # position P, with the horizontal limit favouring the position-error part over the feed-forward
    v_fb = np.empty(3)
    v_ff = np.zeros(3)
    for i in range(3):
        v_fb[i] = gains[GAINS.k_pos + i] * (ref[0, i] - p[i])
        if use_vff:
            v_ff[i] = ref[1, i]
    v_sp = np.empty(3)
    vx, vy = constrain_xy(v_fb[0], v_fb[1], v_ff[0], v_ff[1], gains[GAINS.v_xy_max])
    v_sp[0] = vx
    v_sp[1] = vy
    v_sp[2] = min(gains[GAINS.v_down], max(-gains[GAINS.v_up], v_fb[2] + v_ff[2]))

    # D on measurement: low-passed acceleration (measured, or differenced velocity)
    have_acc = np.isfinite(accel_meas[0])
    if first:
        for i in range(3):
            state[STATE.vel_prev + i] = v[i]
            state[STATE.acc_f + i] = accel_meas[i] if have_acc else 0.0
    alpha = _lpf_alpha(gains[GAINS.accel_lpf_hz], dt)
    for i in range(3):
        raw = accel_meas[i] if have_acc else (v[i] - state[STATE.vel_prev + i]) / dt
        state[STATE.acc_f + i] += alpha * (raw - state[STATE.acc_f + i])
        state[STATE.vel_prev + i] = v[i]

    e_v = np.empty(3)
    a_sp = np.empty(3)
    for i in range(3):
        e_v[i] = v_sp[i] - v[i]
        a_ff = ref[2, i] if use_aff else 0.0
        a_sp[i] = (a_ff + gains[GAINS.k_vel_p + i] * e_v[i] + state[STATE.vel_int + i]
                   - gains[GAINS.k_vel_d + i] * state[STATE.acc_f + i])

    # acceleration → force: m v̇ = −T r3 + m g u3  ⇒  −T r3 = F = m (a_sp − g u3)
    F = np.empty(3)
    F[0] = mass * a_sp[0]
    F[1] = mass * a_sp[1]
    F[2] = mass * (a_sp[2] - g)
    nF = math.sqrt(F[0] * F[0] + F[1] * F[1] + F[2] * F[2])
    r3d = np.array([0.0, 0.0, 1.0])
    if nF > 1e-9:
        r3d = -F / nF

    # tilt limit: tilt the axis back in the same azimuth, keep the demanded vertical force
    tilt_max = gains[GAINS.tilt_max]
    if r3d[2] < math.cos(tilt_max):
        nh = math.sqrt(r3d[0] * r3d[0] + r3d[1] * r3d[1])
        hx, hy = 1.0, 0.0
        if nh > 1e-12:
            hx, hy = r3d[0] / nh, r3d[1] / nh
        st, ct = math.sin(tilt_max), math.cos(tilt_max)
        r3d[0] = st * hx
        r3d[1] = st * hy
        r3d[2] = ct
        mag = max(-F[2], 0.0) / ct
        for i in range(3):
            F[i] = -mag * r3d[i]

    # thrust limits: above T_max keep the vertical force, shorten the horizontal one
    mag = math.sqrt(F[0] * F[0] + F[1] * F[1] + F[2] * F[2])
    sat_hi = False
    sat_lo = False
    if mag > T_max:
        sat_hi = True
        fz_up = min(max(-F[2], 0.0), T_max)
        h_max = math.sqrt(max(T_max * T_max - fz_up * fz_up, 0.0))
        nh = math.sqrt(F[0] * F[0] + F[1] * F[1])
        if nh > h_max:
            F[0] *= h_max / nh
            F[1] *= h_max / nh
        F[2] = -fz_up
        mag = math.sqrt(F[0] * F[0] + F[1] * F[1] + F[2] * F[2])
        if mag > 1e-9:
            r3d = -F / mag
    elif mag < T_min:
        sat_lo = True
        for i in range(3):
            F[i] = -T_min * r3d[i]
    if sat_flags[SAT.t_high] > 0.5:
        sat_hi = True
    if sat_flags[SAT.t_low] > 0.5:
        sat_lo = True

    for i in range(3):
        state[STATE.force + i] = F[i]
        state[STATE.acc_sp + i] = a_sp[i]
        state[STATE.vel_sp + i] = v_sp[i]

    # integrator with anti-windup (the integral used above is the previous one)
    if not landed:
        e_int = e_v.copy()
        if aw:
            # vertical: no integration that would push the thrust further into its limit
            if (sat_hi and e_v[2] < 0.0) or (sat_lo and e_v[2] > 0.0):
                e_int[2] = 0.0
            # horizontal: tracking anti-windup against the acceleration the limited force produces
            ax_prod = F[0] / mass
            ay_prod = F[1] / mass
            if a_sp[0] * a_sp[0] + a_sp[1] * a_sp[1] > ax_prod * ax_prod + ay_prod * ay_prod:
                e_int[0] -= 2.0 / gains[GAINS.k_vel_p + 0] * (a_sp[0] - ax_prod)
                e_int[1] -= 2.0 / gains[GAINS.k_vel_p + 1] * (a_sp[1] - ay_prod)
        for i in range(3):
            state[STATE.vel_int + i] += gains[GAINS.k_vel_i + i] * e_int[i] * dt
        if aw:
            lim = gains[GAINS.vel_int_z_limit]
            state[STATE.vel_int + 2] = min(lim, max(-lim, state[STATE.vel_int + 2]))
    return r3d


@njit
def rate_control(omega, rate_sp, gains, J, sat_flags, landed, state, dt, first, torque):
    """Rate PID: writes τ = J (K_p e_ω + I_ω − K_d ω̇_f + K_ff ω_sp) + ω × Jω (N·m, body FRD) to ``torque``.

    Updates I_ω and the gyro-derivative filter in ``state`` (``S_RATE_*``); ``first`` seeds the filter.
    """
    aw = gains[GAINS.anti_windup] > 0.5
    if first:
        for i in range(3):
            state[STATE.rate_prev + i] = omega[i]
            state[STATE.rate_dot_f + i] = 0.0
    alpha = _lpf_alpha(gains[GAINS.dterm_lpf_hz], dt)
    for i in range(3):
        raw = (omega[i] - state[STATE.rate_prev + i]) / dt
        state[STATE.rate_dot_f + i] += alpha * (raw - state[STATE.rate_dot_f + i])
        state[STATE.rate_prev + i] = omega[i]

    ang_acc = np.empty(3)
    e_w = np.empty(3)
    for i in range(3):
        e_w[i] = rate_sp[i] - omega[i]
        ang_acc[i] = (gains[GAINS.k_rate_p + i] * e_w[i] + state[STATE.rate_int + i]
                      - gains[GAINS.k_rate_d + i] * state[STATE.rate_dot_f + i] + gains[GAINS.k_rate_ff + i] * rate_sp[i])
    Jw0 = J[0] * omega[0]
    Jw1 = J[1] * omega[1]
    Jw2 = J[2] * omega[2]
    torque[0] = J[0] * ang_acc[0] + omega[1] * Jw2 - omega[2] * Jw1
    torque[1] = J[1] * ang_acc[1] + omega[2] * Jw0 - omega[0] * Jw2
    torque[2] = J[2] * ang_acc[2] + omega[0] * Jw1 - omega[1] * Jw0

    if landed:
        return
    scale = gains[GAINS.rate_i_err_scale]
    for i in range(3):
        e = e_w[i]
        if aw:
            # no integration in the direction the allocator could not deliver
            if sat_flags[SAT.tx_pos + 2 * i] > 0.5:
                e = min(e, 0.0)
            if sat_flags[SAT.tx_neg + 2 * i] > 0.5:
                e = max(e, 0.0)
        i_f = max(0.0, 1.0 - (e_w[i] / scale) ** 2)  # fade integration out at large (e.g. flip) errors
        state[STATE.rate_int + i] += i_f * gains[GAINS.k_rate_i + i] * e * dt
        if aw:
            lim = gains[GAINS.rate_int_limit + i]
            state[STATE.rate_int + i] = min(lim, max(-lim, state[STATE.rate_int + i]))


@njit
def pid_control(p, v, q, omega, accel_meas, ref, yaw, gains, mass, J, T_min, T_max, sat_flags, landed,
                state, dt, out):
    """One step of the cascaded PID (MATH_SPEC §5.1); see the module docstring for every argument.

    Writes the wrench ``[T, τx, τy, τz]`` (N, N·m, body FRD) into ``out[0:4]``.
    """
    first = state[STATE.init] < 0.5
    divider = int(gains[GAINS.posvel_divider] + 0.5)
    tick = int(state[STATE.tick] + 0.5)
    if first or tick % divider == 0:
        r3d = _position_velocity_loop(p, v, accel_meas, ref, gains, mass, T_min, T_max, sat_flags, landed,
                                      state, dt * divider, first)
        q_d = rot_to_quat(desired_frame(r3d, yaw[0]))
        for i in range(4):
            state[STATE.qd + i] = q_d[i]
        tick = 0
    state[STATE.tick] = float((tick + 1) % divider)
    q_d = state[STATE.qd:STATE.qd + 4].copy()

    # collective thrust: the held force projected on the current body z axis
    R = quat_to_rot(q)
    F0, F1, F2 = state[STATE.force], state[STATE.force + 1], state[STATE.force + 2]
    T = -(F0 * R[0, 2] + F1 * R[1, 2] + F2 * R[2, 2])
    Rd = quat_to_rot(q_d)
    if R[0, 2] * Rd[0, 2] + R[1, 2] * Rd[1, 2] + R[2, 2] * Rd[2, 2] <= 0.0:
        T = T_min
    T = min(T_max, max(T_min, T))

    rate_sp = np.empty(3)
    attitude_control(q, q_d, yaw[1], gains, rate_sp)
    torque = np.empty(3)
    rate_control(omega, rate_sp, gains, J, sat_flags, landed, state, dt, first, torque)
    state[STATE.init] = 1.0

    out[OUT.thrust] = T
    out[OUT.torque] = torque[0]
    out[OUT.torque + 1] = torque[1]
    out[OUT.torque + 2] = torque[2]
    if out.shape[0] >= OUT.size:
        for i in range(4):
            out[OUT.qd + i] = q_d[i]
        for i in range(3):
            out[OUT.rate_sp + i] = rate_sp[i]
            out[OUT.acc_sp + i] = state[STATE.acc_sp + i]
            out[OUT.vel_sp + i] = state[STATE.vel_sp + i]


# ----------------------------------------------------------------------------------------------------
# Python convenience
# ----------------------------------------------------------------------------------------------------

class PidController:
    """The cascaded PID with its state, for use from Python (a simulator composes the kernel directly).

    ``mass`` (kg) and ``inertia`` (3 principal moments, kg m²) are the controller's nominal model;
    ``thrust_max`` / ``thrust_min`` (N) are the vehicle's collective-thrust limits.
    """

    def __init__(self, gains: PidGains | None, mass: float, inertia, thrust_max: float,
                 thrust_min: float = 0.0):
        self.gains = gains if gains is not None else PidGains()
        if not (math.isfinite(mass) and mass > 0):
            raise UserError(f"pid.mass: must be a positive number, got {mass!r}")
        self.mass = float(mass)
        self.inertia = np.array(_vec3("inertia", inertia, positive=True))
        if not (math.isfinite(thrust_min) and thrust_min >= 0):
            raise UserError(f"pid.thrust_min: must be >= 0, got {thrust_min!r}")
        if not (thrust_max > thrust_min and thrust_max > self.mass * GRAVITY):
            raise UserError(f"pid.thrust_max: must exceed thrust_min and the weight "
                            f"{self.mass * GRAVITY:.2f} N, got {thrust_max!r}")
        self.thrust_min = float(thrust_min)
        self.thrust_max = float(thrust_max)
        self._gains_arr = self.gains.to_array()
        self.state = pid_state_init()
        self.out = np.zeros(OUT.size)
        self._no_accel = np.full(3, np.nan)
        self._no_sat = np.zeros(SAT_FLAGS_SIZE)
        self._yaw = np.zeros(3)
        self._ref = np.zeros((5, 3))

    def reset(self) -> None:
        """Zero the integrators and forget the filters."""
        self.state[:] = 0.0

    def step(self, p, v, q, omega, ref, yaw=0.0, dt: float = 0.002, accel=None, sat_flags=None,
             landed: bool = False) -> np.ndarray:
        """One control step; returns the wrench ``[T, τx, τy, τz]`` (N, N·m).

        ``ref``: a (5, 3) jet, or fewer rows (``p_d`` alone, or ``p_d, v_d, a_d``); missing rows are zero.
        ``yaw``: ψ_d (rad) or its jet ``(ψ_d, ψ̇_d, ψ̈_d)``. ``accel``: measured v̇ (m/s², NED) or None.
        """
        ref_arr = np.atleast_2d(np.asarray(ref, dtype=float))
        self._ref[:] = 0.0
        self._ref[:ref_arr.shape[0]] = ref_arr
        yaw_arr = np.atleast_1d(np.asarray(yaw, dtype=float))
        self._yaw[:] = 0.0
        self._yaw[:yaw_arr.shape[0]] = yaw_arr
        acc = self._no_accel if accel is None else np.asarray(accel, dtype=float)
        sat = self._no_sat if sat_flags is None else np.asarray(sat_flags, dtype=float)
        pid_control(np.asarray(p, dtype=float), np.asarray(v, dtype=float), np.asarray(q, dtype=float),
                    np.asarray(omega, dtype=float), acc, self._ref, self._yaw, self._gains_arr, self.mass,
                    self.inertia, self.thrust_min, self.thrust_max, sat, bool(landed), self.state,
                    float(dt), self.out)
        return self.out[:4].copy()

    @property
    def attitude_setpoint(self) -> np.ndarray:
        return self.out[OUT.qd:OUT.qd + 4].copy()

    @property
    def rate_setpoint(self) -> np.ndarray:
        return self.out[OUT.rate_sp:OUT.rate_sp + 3].copy()

    @property
    def acceleration_setpoint(self) -> np.ndarray:
        return self.out[OUT.acc_sp:OUT.acc_sp + 3].copy()

    @property
    def velocity_setpoint(self) -> np.ndarray:
        return self.out[OUT.vel_sp:OUT.vel_sp + 3].copy()

    @property
    def velocity_integrator(self) -> np.ndarray:
        return self.state[STATE.vel_int:STATE.vel_int + 3].copy()

    @property
    def rate_integrator(self) -> np.ndarray:
        return self.state[STATE.rate_int:STATE.rate_int + 3].copy()


# ---- as the quadrotor's part (core.parts) ----------------------------------------------------------------
# ``accel``: the accelerometer the position loop may use (NaN: none, the quadrotor loop's case)
PidPart = namedtuple("PidPart", "gains state accel")


@implements(controller_step, PidPart)
def _pid_controller_step(ctrl, ref, x, t, dt, mass, J, T_min, T_max, landed, sat_flags, wrench, out, R):
    p = x[0:3]  # (one view per statement: core.parts)
    v = x[3:6]
    reference_sample(ref, t, dt, p, v)
    # no integration while landed (the ground carries what the integrators would)
    pid_control(p, v, x[6:10], x[10:13], ctrl.accel, ref.jet, ref.yaw, ctrl.gains, mass, J, T_min, T_max,
                sat_flags, landed, ctrl.state, dt, wrench)
    return 0.0


def quad_controller(config, params, bs_gains, bs_state):
    """The quadrotor's PID part from a ``QuadSimConfig`` (its ``pid_gains``, ``pid_acceleration_ff``)."""
    gains = config.pid_gains or PidGains(use_acceleration_ff=config.pid_acceleration_ff)
    return PidPart(gains.to_array(), pid_state_init(), np.full(3, np.nan))
