"""Quadrotor 6-DOF plant: rigid body in NED/FRD, four rotors in an X frame, motor lag, gyroscopic
torque, rotor drag and translational lift per rotor at its hub, body drag (MATH_SPEC §1; the per-rotor
aerodynamics as RotorPy models them, docs/plant.md).

State ``x`` (17, float64): ``p[0:3]`` NED position, ``v[3:6]`` inertial velocity, ``q[6:10]`` attitude
(Hamilton, scalar first, body→world), ``ω[10:13]`` body rates (FRD), ``Ω[13:17]`` rotor speeds (rad/s).
Rotors: 1 front-right, 2 front-left, 3 rear-left, 4 rear-right, hubs at r_i = d (±1, ±1, 0); 1 and 3 spin
CCW seen from above.

Equations (inertial form, MATH_SPEC Eq. 1e, 1c, 1d):
    ṗ = v,  m v̇ = R Σ_i F_i + R f_D + m g u3 + f_ext,  J ω̇ = Σ_i r_i × F_i + τ_yaw − ω × Jω + τ_gyro,
    q̇ = ½ q ⊗ [0, ω],  Ω̇ = (Ω_cmd − Ω)/τ_m,
with each rotor's force F_i = −Ω_i k ∘ a_i − (c_t Ω_i² + k_h (a_ix² + a_iy²)) u3 at its hub airspeed
a_i = v_rel,B + ω × r_i (rotor drag k = (k_d, k_d, k_z) = D_r / 4Ω_h, translational lift k_h), body drag
f_D = −c_D ∘ ‖v_rel,B‖ v_rel,B at the centre of mass, v_rel = v − w the velocity relative to the air,
τ_yaw = −c_q Σ s_i Ω_i² u3 (the rotors' reaction, s_i the spin about +z_B) and
τ_gyro = −ω × (J_m Σ s_i Ω_i u3) (MATH_SPEC §1.2). g is the preset's.
The wind is sampled once per physics step (held over the step's RK4 stages).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

import numpy as np

from swarmgnc.core.errors import UserError
from swarmgnc.core.jit import njit, njit_inline

GRAVITY = 9.80665
STATE_SIZE = 17

# indices into the packed parameter array
Q_MASS = 0
Q_JXX = 1
Q_JYY = 2
Q_JZZ = 3
Q_ARM = 4  # moment arm d = ℓ_arm/√2 (X frame)
Q_CT = 5
Q_CQ = 6
Q_TAU_M = 7
Q_OMEGA_MIN = 8
Q_OMEGA_MAX = 9
Q_JM = 10
Q_DRX = 11
Q_DRY = 12
Q_DRZ = 13
Q_CDX = 14
Q_CDY = 15
Q_CDZ = 16
Q_KDX = 17  # per-rotor drag coefficients k = D_r / (4 Ω_h) (kg/rad), x, y, z
Q_KDY = 18
Q_KDZ = 19
Q_KH = 20  # translational lift k_h (kg/m)
Q_GRAV = 21  # gravity g (m/s²)
Q_AERO = 22  # 1.0 when any per-rotor term (k_d, k_z, k_h) is non-zero, else 0.0: the hub terms are skipped
Q_NPARAM = 23

# spin direction of each rotor about +z_B (down): CCW seen from above = −1
SPIN = np.array([-1.0, 1.0, -1.0, 1.0])


def _all_numbers(values) -> bool:
    return all(isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) and math.isfinite(v)
               for v in values)


@dataclass
class QuadrotorParams:
    """Physical parameters of a quadrotor. A preset is data: override any field by name."""

    mass: float
    inertia: tuple = (0.015, 0.015, 0.025)  # principal moments Jxx, Jyy, Jzz (kg m²)
    arm_length: float = 0.18  # rotor-to-centre distance ℓ_arm (m); moment arm d = ℓ_arm/√2
    thrust_coeff: float = 1.2e-5  # c_t (N s²): T_i = c_t Ω_i²
    torque_coeff: float = 1.9e-7  # c_q (N m s²): yaw reaction c_q Ω_i²
    motor_time_constant: float = 0.03  # τ_m (s)
    rotor_speed_min: float = 0.0  # (rad/s)
    rotor_speed_max: float = 1100.0  # (rad/s)
    rotor_inertia: float = 3e-5  # J_m (kg m²), for the gyroscopic torque
    # D_r: the four rotors' drag at hover speed, in the body frame (kg/s); applied per rotor at its hub,
    # scaled with that rotor's speed: H_i = −Ω_i (D_r / 4Ω_h) ∘ (v_rel,B + ω × r_i)
    rotor_drag: tuple = (0.2, 0.2, 0.1)
    body_drag: tuple = (0.0, 0.0, 0.0)  # c_D per body axis, quadratic (N per (m/s)²)
    translational_lift: float = 0.0  # k_h (kg/m): each rotor's thrust gains k_h (a_x² + a_y²) at hub airspeed a
    gravity: float = GRAVITY  # g (m/s²) of the plant; RotorPy's presets use 9.81
    radius: float = 0.25  # bounding radius for collisions (m)
    name: str = "custom"

    def __post_init__(self):
        # overrides come from scenario files: a value of the wrong type is named here, not met as a TypeError
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "name":
                continue
            if f.name in ("inertia", "rotor_drag", "body_drag"):
                if isinstance(value, (str, bytes)) or not _all_numbers(value if np.iterable(value) else [value]):
                    raise UserError(f"quadrotor.{f.name}: needs three finite numbers, got {value!r}")
                setattr(self, f.name, tuple(float(v) for v in value))
            elif not _all_numbers([value]):
                raise UserError(f"quadrotor.{f.name}: must be a finite number, got {value!r}")
        positive = ("mass", "arm_length", "thrust_coeff", "torque_coeff", "motor_time_constant",
                    "rotor_speed_max", "radius", "gravity")
        for key in positive:
            value = getattr(self, key)
            if not (value > 0 and math.isfinite(value)):
                raise UserError(f"quadrotor.{key}: must be a positive number, got {value}")
        if len(self.inertia) != 3 or min(self.inertia) <= 0:
            raise UserError(f"quadrotor.inertia: needs three positive moments, got {self.inertia}")
        for key in ("rotor_drag", "body_drag"):
            vals = getattr(self, key)
            if len(vals) != 3 or min(vals) < 0:
                raise UserError(f"quadrotor.{key}: needs three values >= 0, got {vals}")
        if not 0 <= self.rotor_speed_min < self.rotor_speed_max:
            raise UserError(
                f"quadrotor.rotor_speed_min: must be in [0, rotor_speed_max), got {self.rotor_speed_min}")
        for key in ("rotor_inertia", "translational_lift"):
            if getattr(self, key) < 0:
                raise UserError(f"quadrotor.{key}: must be >= 0, got {getattr(self, key)}")
        if self.max_thrust <= self.mass * self.gravity:
            raise UserError(
                f"quadrotor.rotor_speed_max: {self.rotor_speed_max} rad/s gives {self.max_thrust:.2f} N, "
                f"not enough to lift {self.mass} kg")

    @classmethod
    def preset(cls, name: str, **overrides) -> "QuadrotorParams":
        if name not in PRESETS:
            raise UserError(f"quadrotor preset: unknown preset {name!r} (known: {', '.join(sorted(PRESETS))})")
        base = PRESETS[name]
        known = {f.name for f in fields(cls)}
        for key in overrides:
            if key not in known:
                raise UserError(f"quadrotor.{key}: unknown parameter (known: {', '.join(sorted(known))})")
        return replace(base, **overrides)

    @property
    def moment_arm(self) -> float:
        return self.arm_length / math.sqrt(2.0)

    @property
    def max_thrust(self) -> float:
        return 4.0 * self.thrust_coeff * self.rotor_speed_max**2

    @property
    def min_thrust(self) -> float:
        return 4.0 * self.thrust_coeff * self.rotor_speed_min**2

    @property
    def hover_rotor_speed(self) -> float:
        return math.sqrt(self.mass * self.gravity / (4.0 * self.thrust_coeff))

    @property
    def rotor_drag_coeff(self) -> tuple:
        """Per-rotor drag coefficients (k_d, k_d, k_z) in kg/rad: ``rotor_drag`` / (4 Ω_h)."""
        return tuple(d / (4.0 * self.hover_rotor_speed) for d in self.rotor_drag)

    def to_array(self) -> np.ndarray:
        a = np.zeros(Q_NPARAM)
        a[Q_MASS] = self.mass
        a[Q_JXX:Q_JZZ + 1] = self.inertia
        a[Q_ARM] = self.moment_arm
        a[Q_CT] = self.thrust_coeff
        a[Q_CQ] = self.torque_coeff
        a[Q_TAU_M] = self.motor_time_constant
        a[Q_OMEGA_MIN] = self.rotor_speed_min
        a[Q_OMEGA_MAX] = self.rotor_speed_max
        a[Q_JM] = self.rotor_inertia
        a[Q_DRX:Q_DRZ + 1] = self.rotor_drag
        a[Q_CDX:Q_CDZ + 1] = self.body_drag
        a[Q_KDX:Q_KDZ + 1] = self.rotor_drag_coeff
        a[Q_KH] = self.translational_lift
        a[Q_GRAV] = self.gravity
        a[Q_AERO] = 1.0 if any(self.rotor_drag) or self.translational_lift > 0 else 0.0
        return a

    def allocator_array(self) -> np.ndarray:
        """What the control allocator needs, in its order: [c_t, d, c_q, Ω_min, Ω_max]
        (``swarmgnc.control.mixer.A_*``)."""
        return np.array([self.thrust_coeff, self.moment_arm, self.torque_coeff, self.rotor_speed_min,
                         self.rotor_speed_max])

    def as_dict(self) -> dict:
        return asdict(self)


def _hummingbird() -> QuadrotorParams:
    # RotorPy's Hummingbird (AscTec) as RotorPy 3 ships it: mass, inertia, arm, k_eta, k_m, motor constant,
    # max speed, parasitic drag, rotor drag k_d = 1.19e-4 and k_z = 2.32e-4 per rotor (stored as the hover-speed
    # total D_r = 4 Ω_h k), translational lift k_h = 3.39e-3 and g = 9.81. RotorPy gives no rotor inertia (and
    # no gyroscopic torque); 2.5e-6 kg m² (a 5" prop and bell) is our estimate.
    g = 9.81
    omega_h = math.sqrt(0.5 * g / (4 * 5.57e-6))
    return QuadrotorParams(
        name="hummingbird", mass=0.5, inertia=(3.65e-3, 3.68e-3, 7.03e-3), arm_length=0.17,
        thrust_coeff=5.57e-6, torque_coeff=1.36e-7, motor_time_constant=0.005,
        rotor_speed_min=0.0, rotor_speed_max=1500.0, rotor_inertia=2.5e-6,
        rotor_drag=(4 * omega_h * 1.19e-4, 4 * omega_h * 1.19e-4, 4 * omega_h * 2.32e-4),
        body_drag=(5e-3, 5e-3, 1e-2), translational_lift=3.39e-3, gravity=g, radius=0.2)


def _aero() -> QuadrotorParams:
    # Intel Aero-class 1.3 kg quadrotor with MATH_SPEC §1.4's placeholder values (not identified on hardware).
    # Body drag ½ρC_D A ≈ ½·1.2·1.0·0.02 m² ≈ 0.012 N/(m/s)² is our estimate for a 36 cm frame.
    return QuadrotorParams(
        name="aero", mass=1.3, inertia=(0.015, 0.015, 0.025), arm_length=0.18, thrust_coeff=1.2e-5,
        torque_coeff=1.9e-7, motor_time_constant=0.03, rotor_speed_min=100.0, rotor_speed_max=1100.0,
        rotor_inertia=3e-5, rotor_drag=(0.2, 0.2, 0.1), body_drag=(0.012, 0.012, 0.02), radius=0.3)


PRESETS = {"hummingbird": _hummingbird(), "aero": _aero()}


def hover_state(position=(0.0, 0.0, -1.0), yaw: float = 0.0, params: QuadrotorParams | None = None) -> np.ndarray:
    """A state at rest at ``position`` (NED) with heading ``yaw`` and rotors at hover speed."""
    x = np.zeros(STATE_SIZE)
    x[0:3] = position
    x[6] = math.cos(yaw / 2)
    x[9] = math.sin(yaw / 2)
    if params is not None:
        x[13:17] = params.hover_rotor_speed
    return x


@njit
def rotor_wrench(omega, P, out):
    """Total thrust and body torques [T, τx, τy, τz] of rotor speeds ``omega`` (MATH_SPEC §1.2)."""
    ct = P[Q_CT]
    d = P[Q_ARM]
    cq = P[Q_CQ]
    w1 = omega[0] * omega[0]
    w2 = omega[1] * omega[1]
    w3 = omega[2] * omega[2]
    w4 = omega[3] * omega[3]
    out[0] = ct * (w1 + w2 + w3 + w4)
    out[1] = d * ct * (-w1 + w2 + w3 - w4)
    out[2] = d * ct * (w1 + w2 - w3 - w4)
    out[3] = cq * (w1 - w2 + w3 - w4)


# inlined into quad_rk4_step at numba's level: as a call, each of the four stages passed the 17-tuple and four
# arrays on the stack and read its 17 results back from memory; inlined, the step is ~20 % cheaper (same
# arithmetic, so the same bits)
@njit_inline
def _derivative(s, omega_cmd, wind, f_ext, P):
    """``quad_derivative`` of the state as a 17-tuple, returned as a 17-tuple (kept in registers)."""
    qw, qx, qy, qz = s[6], s[7], s[8], s[9]
    wx, wy, wz = s[10], s[11], s[12]
    o1, o2, o3, o4 = s[13], s[14], s[15], s[16]
    m = P[Q_MASS]
    ct = P[Q_CT]
    d = P[Q_ARM]
    cq = P[Q_CQ]
    s1, s2, s3, s4 = o1 * o1, o2 * o2, o3 * o3, o4 * o4

    # rotation matrix (body→world)
    r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
    r01 = 2.0 * (qx * qy - qw * qz)
    r02 = 2.0 * (qx * qz + qw * qy)
    r10 = 2.0 * (qx * qy + qw * qz)
    r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
    r12 = 2.0 * (qy * qz - qw * qx)
    r20 = 2.0 * (qx * qz - qw * qy)
    r21 = 2.0 * (qy * qz + qw * qx)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)

    # air-relative velocity in the body frame; body (parasitic) drag at the centre of mass
    ax_ = s[3] - wind[0]
    ay_ = s[4] - wind[1]
    az_ = s[5] - wind[2]
    ub = r00 * ax_ + r10 * ay_ + r20 * az_
    vb = r01 * ax_ + r11 * ay_ + r21 * az_
    wb = r02 * ax_ + r12 * ay_ + r22 * az_
    speed = math.sqrt(ub * ub + vb * vb + wb * wb)
    fbx = -P[Q_CDX] * speed * ub
    fby = -P[Q_CDY] * speed * vb
    fbz = -P[Q_CDZ] * speed * wb
    T = ct * (s1 + s2 + s3 + s4)
    tx = d * ct * (-s1 + s2 + s3 - s4)
    ty = d * ct * (s1 + s2 - s3 - s4)
    tz = cq * (s1 - s2 + s3 - s4)
    if P[Q_AERO] != 0.0:
        # rotor drag H_i = −Ω_i k ∘ a_i and lift k_h (a_ix² + a_iy²) at each hub r_i = d (sx_i, sy_i, 0), with
        # a_i = (ub − r d sy_i, vb + r d sx_i, wb + (p sy_i − q sx_i) d), summed over the rotors in closed form
        # (docs/plant.md): S, A, B, C are Σ Ω_i weighted by 1, sy_i, sx_i, sx_i sy_i
        S = o1 + o2 + o3 + o4
        A = o1 - o2 - o3 + o4
        B = o1 + o2 - o3 - o4
        C = o1 - o2 + o3 - o4
        rd, pd, qd = wz * d, wx * d, wy * d
        kx, ky, kz, kh = P[Q_KDX], P[Q_KDY], P[Q_KDZ], P[Q_KH]
        fbx -= kx * (ub * S - rd * A)
        fby -= ky * (vb * S + rd * B)
        fbz -= kz * (wb * S + pd * A - qd * B)
        tx -= d * kz * (wb * A + pd * S - qd * C)
        ty += d * kz * (wb * B + pd * C - qd * S)
        tz += d * (kx * (ub * A - rd * S) - ky * (vb * B + rd * S))
        if kh != 0.0:
            T += 4.0 * kh * (ub * ub + vb * vb + 2.0 * rd * rd)
            tx += 8.0 * d * kh * rd * ub
            ty += 8.0 * d * kh * rd * vb
    fbz -= T
    fx = r00 * fbx + r01 * fby + r02 * fbz + f_ext[0]
    fy = r10 * fbx + r11 * fby + r12 * fbz + f_ext[1]
    fz = r20 * fbx + r21 * fby + r22 * fbz + f_ext[2]
    jx, jy, jz = P[Q_JXX], P[Q_JYY], P[Q_JZZ]
    hs = P[Q_JM] * (-o1 + o2 - o3 + o4)  # rotor angular momentum about +z_B
    inv_tau = 1.0 / P[Q_TAU_M]
    # ṗ = v, v̇, q̇ = ½ q ⊗ [0, ω], J ω̇ = τ − ω × Jω + τ_gyro with τ_gyro = −ω × (h u3) = h [−q, p, 0], Ω̇
    return (s[3], s[4], s[5], fx / m, fy / m, fz / m + P[Q_GRAV],
            0.5 * (-qx * wx - qy * wy - qz * wz),
            0.5 * (qw * wx + qy * wz - qz * wy),
            0.5 * (qw * wy - qx * wz + qz * wx),
            0.5 * (qw * wz + qx * wy - qy * wx),
            (tx - (wy * jz * wz - wz * jy * wy) - hs * wy) / jx,
            (ty - (wz * jx * wx - wx * jz * wz) + hs * wx) / jy,
            (tz - (wx * jy * wy - wy * jx * wx)) / jz,
            (omega_cmd[0] - o1) * inv_tau, (omega_cmd[1] - o2) * inv_tau,
            (omega_cmd[2] - o3) * inv_tau, (omega_cmd[3] - o4) * inv_tau)


@njit
def _axpy17(s, h, k):
    """s + h k for 17-tuples."""
    return (s[0] + h * k[0], s[1] + h * k[1], s[2] + h * k[2], s[3] + h * k[3], s[4] + h * k[4], s[5] + h * k[5],
            s[6] + h * k[6], s[7] + h * k[7], s[8] + h * k[8], s[9] + h * k[9], s[10] + h * k[10], s[11] + h * k[11],
            s[12] + h * k[12], s[13] + h * k[13], s[14] + h * k[14], s[15] + h * k[15], s[16] + h * k[16])


@njit
def _as_tuple17(x):
    return (x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], x[8], x[9], x[10], x[11], x[12], x[13], x[14], x[15],
            x[16])


@njit
def quad_derivative(x, omega_cmd, wind, f_ext, P, dx):
    """dx = f(x): the time derivative of the 17-state for rotor commands, air velocity and external force."""
    d = _derivative(_as_tuple17(x), omega_cmd, wind, f_ext, P)
    for i in range(STATE_SIZE):
        dx[i] = d[i]


@njit
def quad_rk4_step(x, omega_cmd, wind, f_ext, P, dt, scratch):
    """Advance ``x`` in place by one RK4 step of ``dt``; ``scratch`` is a (5, 17) work array (row 0 is left
    holding the first stage, the derivative at the start of the step).

    The stages are 17-tuples rather than rows of ``scratch``: the same operations in the same order as
    the array form, without storing and reloading every stage."""
    s = _as_tuple17(x)
    k1 = _derivative(s, omega_cmd, wind, f_ext, P)
    k2 = _derivative(_axpy17(s, 0.5 * dt, k1), omega_cmd, wind, f_ext, P)
    k3 = _derivative(_axpy17(s, 0.5 * dt, k2), omega_cmd, wind, f_ext, P)
    k4 = _derivative(_axpy17(s, dt, k3), omega_cmd, wind, f_ext, P)
    for i in range(STATE_SIZE):
        scratch[0, i] = k1[i]
    h = dt / 6.0
    x[0] = s[0] + h * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
    x[1] = s[1] + h * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
    x[2] = s[2] + h * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
    x[3] = s[3] + h * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])
    x[4] = s[4] + h * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4])
    x[5] = s[5] + h * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5])
    x[6] = s[6] + h * (k1[6] + 2.0 * k2[6] + 2.0 * k3[6] + k4[6])
    x[7] = s[7] + h * (k1[7] + 2.0 * k2[7] + 2.0 * k3[7] + k4[7])
    x[8] = s[8] + h * (k1[8] + 2.0 * k2[8] + 2.0 * k3[8] + k4[8])
    x[9] = s[9] + h * (k1[9] + 2.0 * k2[9] + 2.0 * k3[9] + k4[9])
    x[10] = s[10] + h * (k1[10] + 2.0 * k2[10] + 2.0 * k3[10] + k4[10])
    x[11] = s[11] + h * (k1[11] + 2.0 * k2[11] + 2.0 * k3[11] + k4[11])
    x[12] = s[12] + h * (k1[12] + 2.0 * k2[12] + 2.0 * k3[12] + k4[12])
    x[13] = s[13] + h * (k1[13] + 2.0 * k2[13] + 2.0 * k3[13] + k4[13])
    x[14] = s[14] + h * (k1[14] + 2.0 * k2[14] + 2.0 * k3[14] + k4[14])
    x[15] = s[15] + h * (k1[15] + 2.0 * k2[15] + 2.0 * k3[15] + k4[15])
    x[16] = s[16] + h * (k1[16] + 2.0 * k2[16] + 2.0 * k3[16] + k4[16])
    qn = math.sqrt(x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9])
    for i in range(6, 10):
        x[i] /= qn


@njit
def specific_force_body(x, omega_cmd, wind, f_ext, P, dx):
    """What an ideal accelerometer at the centre of mass reads: R^T (v̇ − g u3) (MATH_SPEC §1.5)."""
    quad_derivative(x, omega_cmd, wind, f_ext, P, dx)
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    ax_ = dx[3]
    ay_ = dx[4]
    az_ = dx[5] - P[Q_GRAV]
    out = np.empty(3)
    out[0] = (1.0 - 2.0 * (qy * qy + qz * qz)) * ax_ + 2.0 * (qx * qy + qw * qz) * ay_ + 2.0 * (qx * qz - qw * qy) * az_
    out[1] = 2.0 * (qx * qy - qw * qz) * ax_ + (1.0 - 2.0 * (qx * qx + qz * qz)) * ay_ + 2.0 * (qy * qz + qw * qx) * az_
    out[2] = 2.0 * (qx * qz + qw * qy) * ax_ + 2.0 * (qy * qz - qw * qx) * ay_ + (1.0 - 2.0 * (qx * qx + qy * qy)) * az_
    return out
