"""Multirotor 6-DOF plant: rigid body in NED/FRD, four rotors in an X frame (or N as data), motor lag, gyroscopic
torque, rotor drag and translational lift per rotor at its hub, body drag (MATH_SPEC §1; the per-rotor
aerodynamics as RotorPy models them, docs/plant.md).

State ``x`` (17, float64): ``p[0:3]`` NED position, ``v[3:6]`` inertial velocity, ``q[6:10]`` attitude
(Hamilton, scalar first, body→world), ``ω[10:13]`` body rates (FRD), ``Ω[13:17]`` rotor speeds (rad/s).
Rotors: 1 front-right, 2 front-left, 3 rear-left, 4 rear-right, hubs at r_i = d (±1, ±1, 0); 1 and 3 spin
CCW seen from above. Other frames (``hexarotor``) give their N hubs and spins as data
(``rotor_positions``, ``rotor_spins``): the state has 13 + N values and the kernels sum the rotors in a loop;
the X quadrotor keeps its closed form.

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
from dataclasses import asdict, dataclass, field, fields, replace

import numpy as np

from swarmgnc.core.errors import UserError
from swarmgnc.core.jit import njit, njit_inline
from swarmgnc.core.layout import XYZ, Layout, pack

GRAVITY = 9.80665
STATE_SIZE = 17  # the quadrotor's: 13 rigid-body states and 4 rotor speeds (13 + N for N rotors)
MAX_ROTORS = 8

# the packed parameter array (``QuadrotorParams.to_array``); ``hub`` holds the N hub positions (body FRD, m)
# row by row and ``spin`` each rotor's spin about +z_B, both padded with zeros to MAX_ROTORS
QP = Layout(
    "quadrotor_params",
    mass=1, inertia=XYZ,
    arm=1,  # moment arm d = ℓ_arm/√2 (X frame)
    ct=1, cq=1, tau_m=1, omega_min=1, omega_max=1, jm=1,
    rotor_drag=XYZ, body_drag=XYZ,
    k_rotor=XYZ,  # per-rotor drag coefficients k = D_r / (N Ω_h) (kg/rad), x, y, z
    k_h=1,  # translational lift k_h (kg/m)
    gravity=1,  # g (m/s²)
    aero=1,  # 1.0 when any per-rotor term (k_d, k_z, k_h) is non-zero, else 0.0: the hub terms are skipped
    n_rotors=1,  # N
    general=1,  # 0.0: the four-rotor X frame, summed in closed form; 1.0: the general loop over N hubs
    hub=3 * MAX_ROTORS,
    spin=MAX_ROTORS,
)

# the control allocator's array (``QuadrotorParams.allocator_array``, read by ``control.mixer.allocate``)
ALLOC = Layout(
    "allocator_params",
    ct=1,  # c_t (N s²)
    arm=1,  # moment arm d = ℓ_arm/√2 (m)
    cq=1,  # c_q (N m s²)
    omega_min=1,  # rad/s
    omega_max=1,  # rad/s
    n_rotors=1,
    general=1,  # 0.0: the X quadrotor's closed form; 1.0: the pseudo-inverse below
    pinv=4 * MAX_ROTORS,  # B⁺ (N, 4) of the effectiveness matrix B, row by row (rotor i's row at pinv + 4 i)
)

# spin direction of each rotor about +z_B (down) in the X frame: CCW seen from above = −1
SPIN = np.array([-1.0, 1.0, -1.0, 1.0])
# the X frame's hubs in units of d: 1 front-right, 2 front-left, 3 rear-left, 4 rear-right (FRD: +y is right)
X_HUBS = np.array([[1.0, 1.0, 0.0], [1.0, -1.0, 0.0], [-1.0, -1.0, 0.0], [-1.0, 1.0, 0.0]])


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
    # the rotor geometry as data: hub positions (body FRD, m) and spins about +z_B (+1 CW seen from above,
    # −1 CCW), one per rotor; both empty = the four-rotor X frame of arm_length (X_HUBS, SPIN)
    rotor_positions: tuple = field(default=(), metadata={"width": 3 * MAX_ROTORS})
    rotor_spins: tuple = field(default=(), metadata={"width": MAX_ROTORS})
    name: str = "custom"

    def __post_init__(self):
        # overrides come from scenario files: a value of the wrong type is named here, not met as a TypeError
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in ("name", "rotor_positions", "rotor_spins"):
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
        self._check_geometry()
        if self.max_thrust <= self.mass * self.gravity:
            raise UserError(
                f"quadrotor.rotor_speed_max: {self.rotor_speed_max} rad/s gives {self.max_thrust:.2f} N, "
                f"not enough to lift {self.mass} kg")

    def _check_geometry(self):
        if not self.rotor_positions and not self.rotor_spins:
            return
        hubs, spins = self.rotor_positions, self.rotor_spins
        if not (4 <= len(hubs) <= MAX_ROTORS) or len(spins) != len(hubs):
            raise UserError(f"quadrotor.rotor_positions: needs 4 to {MAX_ROTORS} hubs and as many rotor_spins, "
                            f"got {len(hubs)} and {len(spins)}")
        for h in hubs:
            if isinstance(h, (str, bytes)) or not np.iterable(h) or len(h) != 3 or not _all_numbers(h):
                raise UserError(f"quadrotor.rotor_positions: each hub needs three finite numbers, got {h!r}")
        if any(sp not in (-1, 1) for sp in spins):
            raise UserError(f"quadrotor.rotor_spins: each spin must be +1 or -1, got {spins!r}")
        self.rotor_positions = tuple(tuple(float(v) for v in h) for h in hubs)
        self.rotor_spins = tuple(float(sp) for sp in spins)
        r = np.array(self.rotor_positions)
        # a balanced frame (hubs centred on the centre of mass, as many rotors each way) hovers with equal
        # rotor speeds: the allocator's collective is then the same on every rotor
        if abs(r[:, 0].sum()) > 1e-9 or abs(r[:, 1].sum()) > 1e-9 or sum(self.rotor_spins) != 0:
            raise UserError("quadrotor.rotor_positions: the frame must be balanced (hubs summing to 0 in x and y, "
                            "as many rotors spinning each way)")
        if np.linalg.matrix_rank(self.effectiveness()) < 4:
            raise UserError("quadrotor.rotor_positions: these hubs and spins cannot produce every thrust and torque")

    @property
    def n_rotors(self) -> int:
        return len(self.rotor_spins) if self.rotor_spins else 4

    @property
    def general_frame(self) -> bool:
        """True unless the four-rotor X frame of ``arm_length`` (which the kernels sum in closed form)."""
        return bool(self.rotor_spins)

    @property
    def hubs(self) -> np.ndarray:
        """(N, 3) hub positions, body FRD (m)."""
        return np.array(self.rotor_positions) if self.general_frame else self.moment_arm * X_HUBS

    @property
    def spins(self) -> np.ndarray:
        return np.array(self.rotor_spins) if self.general_frame else SPIN.copy()

    def effectiveness(self) -> np.ndarray:
        """B (4, N) with [T, τx, τy, τz] = B [Ω_1², …, Ω_N²]: thrust −c_t Ω² u3 at hub r gives τ = c_t (−r_y, r_x)
        about x, y, the reaction −s c_q Ω² about z (MATH_SPEC §1.2)."""
        r = self.hubs
        ct, cq = self.thrust_coeff, self.torque_coeff
        return np.array([np.full(len(r), ct), -ct * r[:, 1], ct * r[:, 0], -cq * self.spins])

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
        return self.n_rotors * self.thrust_coeff * self.rotor_speed_max**2

    @property
    def min_thrust(self) -> float:
        return self.n_rotors * self.thrust_coeff * self.rotor_speed_min**2

    @property
    def hover_rotor_speed(self) -> float:
        return math.sqrt(self.mass * self.gravity / (self.n_rotors * self.thrust_coeff))

    @property
    def rotor_drag_coeff(self) -> tuple:
        """Per-rotor drag coefficients (k_d, k_d, k_z) in kg/rad: ``rotor_drag`` / (N Ω_h)."""
        return tuple(d / (self.n_rotors * self.hover_rotor_speed) for d in self.rotor_drag)

    def to_array(self) -> np.ndarray:
        hub = np.zeros((MAX_ROTORS, 3))
        hub[:self.n_rotors] = self.hubs
        spin = np.zeros(MAX_ROTORS)
        spin[:self.n_rotors] = self.spins
        return pack(QP, self, mass=self.mass, arm=self.moment_arm, ct=self.thrust_coeff, cq=self.torque_coeff,
                    tau_m=self.motor_time_constant, omega_min=self.rotor_speed_min, omega_max=self.rotor_speed_max,
                    jm=self.rotor_inertia, k_rotor=self.rotor_drag_coeff, k_h=self.translational_lift,
                    aero=1.0 if any(self.rotor_drag) or self.translational_lift > 0 else 0.0,
                    n_rotors=self.n_rotors, general=float(self.general_frame), hub=hub, spin=spin)

    def allocator_array(self) -> np.ndarray:
        """What the control allocator needs (``ALLOC``): the X quadrotor's constants, and for a frame given as
        data the pseudo-inverse B⁺ = Bᵀ(BBᵀ)⁻¹ of its effectiveness matrix."""
        a = pack(ALLOC, self, ct=self.thrust_coeff, arm=self.moment_arm, cq=self.torque_coeff,
                 omega_min=self.rotor_speed_min, omega_max=self.rotor_speed_max, n_rotors=self.n_rotors,
                 general=float(self.general_frame), pinv=np.zeros(4 * MAX_ROTORS))
        if self.general_frame:
            B = self.effectiveness()
            a[ALLOC.pinv:ALLOC.pinv + 4 * self.n_rotors] = (B.T @ np.linalg.inv(B @ B.T)).ravel()
        return a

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


def _hexarotor() -> QuadrotorParams:
    # A ~2 kg inspection hexacopter in the hex-X frame of a 550 mm class airframe (DJI F550-like: 0.275 m
    # hubs at ±30°, ±90°, ±150° from the nose, neighbours spinning opposite ways). Every number is a
    # placeholder scaled from the aero preset, not identified on hardware: c_t gives hover at ~570 rad/s and a
    # thrust-to-weight of ~2.8, c_q/c_t = 0.016 m, J from a 2 kg frame of this span.
    arm = 0.275
    angles = np.radians([30.0, 90.0, 150.0, 210.0, 270.0, 330.0])
    hubs = tuple((float(arm * math.cos(a)), float(arm * math.sin(a)), 0.0) for a in angles)
    return QuadrotorParams(
        name="hexarotor", mass=2.0, inertia=(0.035, 0.035, 0.06), arm_length=arm, thrust_coeff=1.0e-5,
        torque_coeff=1.6e-7, motor_time_constant=0.04, rotor_speed_min=100.0, rotor_speed_max=950.0,
        rotor_inertia=4e-5, rotor_drag=(0.3, 0.3, 0.15), body_drag=(0.02, 0.02, 0.03), radius=0.45,
        rotor_positions=hubs, rotor_spins=(-1, 1, -1, 1, -1, 1))


PRESETS = {"hummingbird": _hummingbird(), "aero": _aero(), "hexarotor": _hexarotor()}


def hover_state(position=(0.0, 0.0, -1.0), yaw: float = 0.0, params: QuadrotorParams | None = None) -> np.ndarray:
    """A state at rest at ``position`` (NED) with heading ``yaw`` and rotors at hover speed (13 + N values)."""
    x = np.zeros(13 + (4 if params is None else params.n_rotors))
    x[0:3] = position
    x[6] = math.cos(yaw / 2)
    x[9] = math.sin(yaw / 2)
    if params is not None:
        x[13:] = params.hover_rotor_speed
    return x


@njit
def rotor_wrench(omega, P, out):
    """Total thrust and body torques [T, τx, τy, τz] of rotor speeds ``omega`` (MATH_SPEC §1.2)."""
    if P[QP.general] != 0.0:
        for j in range(4):
            out[j] = 0.0
        for i in range(int(P[QP.n_rotors])):
            w2 = omega[i] * omega[i]
            out[0] += P[QP.ct] * w2
            out[1] -= P[QP.ct] * P[QP.hub + 3 * i + 1] * w2
            out[2] += P[QP.ct] * P[QP.hub + 3 * i] * w2
            out[3] -= P[QP.cq] * P[QP.spin + i] * w2
        return
    ct = P[QP.ct]
    d = P[QP.arm]
    cq = P[QP.cq]
    w1 = omega[0] * omega[0]
    w2 = omega[1] * omega[1]
    w3 = omega[2] * omega[2]
    w4 = omega[3] * omega[3]
    out[0] = ct * (w1 + w2 + w3 + w4)
    out[1] = d * ct * (-w1 + w2 + w3 - w4)
    out[2] = d * ct * (w1 + w2 - w3 - w4)
    out[3] = cq * (w1 - w2 + w3 - w4)


@njit_inline
def _frame_and_body_drag(qw, qx, qy, qz, vx, vy, vz, wind, P):
    """The rotation matrix (body→world, row by row), the air-relative velocity in the body frame and the body
    (parasitic) drag at the centre of mass, as one tuple."""
    r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
    r01 = 2.0 * (qx * qy - qw * qz)
    r02 = 2.0 * (qx * qz + qw * qy)
    r10 = 2.0 * (qx * qy + qw * qz)
    r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
    r12 = 2.0 * (qy * qz - qw * qx)
    r20 = 2.0 * (qx * qz - qw * qy)
    r21 = 2.0 * (qy * qz + qw * qx)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    ax_ = vx - wind[0]
    ay_ = vy - wind[1]
    az_ = vz - wind[2]
    ub = r00 * ax_ + r10 * ay_ + r20 * az_
    vb = r01 * ax_ + r11 * ay_ + r21 * az_
    wb = r02 * ax_ + r12 * ay_ + r22 * az_
    speed = math.sqrt(ub * ub + vb * vb + wb * wb)
    return (r00, r01, r02, r10, r11, r12, r20, r21, r22, ub, vb, wb,
            -P[QP.body_drag] * speed * ub, -P[QP.body_drag + 1] * speed * vb, -P[QP.body_drag + 2] * speed * wb)


# inlined into quad_rk4_step at numba's level: as a call, each of the four stages passed the 17-tuple and four
# arrays on the stack and read its 17 results back from memory; inlined, the step is cheaper (same arithmetic,
# so the same bits; docs/dev/kernels.md has the figure)
@njit_inline
def _derivative(s, omega_cmd, wind, f_ext, P):
    """``quad_derivative`` of the state as a 17-tuple, returned as a 17-tuple (kept in registers)."""
    qw, qx, qy, qz = s[6], s[7], s[8], s[9]
    wx, wy, wz = s[10], s[11], s[12]
    o1, o2, o3, o4 = s[13], s[14], s[15], s[16]
    m = P[QP.mass]
    ct = P[QP.ct]
    d = P[QP.arm]
    cq = P[QP.cq]
    s1, s2, s3, s4 = o1 * o1, o2 * o2, o3 * o3, o4 * o4

    r00, r01, r02, r10, r11, r12, r20, r21, r22, ub, vb, wb, fbx, fby, fbz = _frame_and_body_drag(
        qw, qx, qy, qz, s[3], s[4], s[5], wind, P)
    T = ct * (s1 + s2 + s3 + s4)
    tx = d * ct * (-s1 + s2 + s3 - s4)
    ty = d * ct * (s1 + s2 - s3 - s4)
    tz = cq * (s1 - s2 + s3 - s4)
    if P[QP.aero] != 0.0:
        # rotor drag H_i = −Ω_i k ∘ a_i and lift k_h (a_ix² + a_iy²) at each hub r_i = d (sx_i, sy_i, 0), with
        # a_i = (ub − r d sy_i, vb + r d sx_i, wb + (p sy_i − q sx_i) d), summed over the rotors in closed form
        # (docs/plant.md): S, A, B, C are Σ Ω_i weighted by 1, sy_i, sx_i, sx_i sy_i
        S = o1 + o2 + o3 + o4
        A = o1 - o2 - o3 + o4
        B = o1 + o2 - o3 - o4
        C = o1 - o2 + o3 - o4
        rd, pd, qd = wz * d, wx * d, wy * d
        kx, ky, kz, kh = P[QP.k_rotor], P[QP.k_rotor + 1], P[QP.k_rotor + 2], P[QP.k_h]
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
    jx, jy, jz = P[QP.inertia], P[QP.inertia + 1], P[QP.inertia + 2]
    hs = P[QP.jm] * (-o1 + o2 - o3 + o4)  # rotor angular momentum about +z_B
    inv_tau = 1.0 / P[QP.tau_m]
    # ṗ = v, v̇, q̇ = ½ q ⊗ [0, ω], J ω̇ = τ − ω × Jω + τ_gyro with τ_gyro = −ω × (h u3) = h [−q, p, 0], Ω̇
    return (s[3], s[4], s[5], fx / m, fy / m, fz / m + P[QP.gravity],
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
def _derivative_n(x, omega_cmd, wind, f_ext, P, dx):
    """The derivative of a (13 + N)-state, the rotors summed one by one over their hubs and spins in ``P``:
    the same model as ``_derivative`` for any balanced frame (the module docstring's sums, term by term)."""
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    wx, wy, wz = x[10], x[11], x[12]
    r00, r01, r02, r10, r11, r12, r20, r21, r22, ub, vb, wb, fbx, fby, fbz = _frame_and_body_drag(
        qw, qx, qy, qz, x[3], x[4], x[5], wind, P)
    kx, ky, kz, kh = P[QP.k_rotor], P[QP.k_rotor + 1], P[QP.k_rotor + 2], P[QP.k_h]
    ct, cq = P[QP.ct], P[QP.cq]
    tx = 0.0
    ty = 0.0
    tz = 0.0
    hs = 0.0  # rotor angular momentum about +z_B over J_m
    inv_tau = 1.0 / P[QP.tau_m]
    for i in range(int(P[QP.n_rotors])):
        rx, ry, rz = P[QP.hub + 3 * i], P[QP.hub + 3 * i + 1], P[QP.hub + 3 * i + 2]
        sp = P[QP.spin + i]
        o = x[13 + i]
        # hub airspeed a = v_rel,B + ω × r; force F = −Ω k ∘ a − (c_t Ω² + k_h (a_x² + a_y²)) u3 at r
        hx = ub + wy * rz - wz * ry
        hy = vb + wz * rx - wx * rz
        hz = wb + wx * ry - wy * rx
        gx = -o * kx * hx
        gy = -o * ky * hy
        gz = -o * kz * hz - (ct * o * o + kh * (hx * hx + hy * hy))
        fbx += gx
        fby += gy
        fbz += gz
        tx += ry * gz - rz * gy
        ty += rz * gx - rx * gz
        tz += rx * gy - ry * gx - cq * sp * o * o
        hs += sp * o
        dx[13 + i] = (omega_cmd[i] - o) * inv_tau
    hs *= P[QP.jm]
    m = P[QP.mass]
    dx[0] = x[3]
    dx[1] = x[4]
    dx[2] = x[5]
    dx[3] = (r00 * fbx + r01 * fby + r02 * fbz + f_ext[0]) / m
    dx[4] = (r10 * fbx + r11 * fby + r12 * fbz + f_ext[1]) / m
    dx[5] = (r20 * fbx + r21 * fby + r22 * fbz + f_ext[2]) / m + P[QP.gravity]
    dx[6] = 0.5 * (-qx * wx - qy * wy - qz * wz)
    dx[7] = 0.5 * (qw * wx + qy * wz - qz * wy)
    dx[8] = 0.5 * (qw * wy - qx * wz + qz * wx)
    dx[9] = 0.5 * (qw * wz + qx * wy - qy * wx)
    jx, jy, jz = P[QP.inertia], P[QP.inertia + 1], P[QP.inertia + 2]
    dx[10] = (tx - (wy * jz * wz - wz * jy * wy) - hs * wy) / jx
    dx[11] = (ty - (wz * jx * wx - wx * jz * wz) + hs * wx) / jy
    dx[12] = (tz - (wx * jy * wy - wy * jx * wx)) / jz


@njit
def _rk4_step_n(x, omega_cmd, wind, f_ext, P, dt, scratch):
    """``quad_rk4_step`` for the general frame: stages in rows 0–3 of ``scratch`` (5, 13 + N), row 4 the
    stage state."""
    n = x.shape[0]
    y = scratch[4]
    _derivative_n(x, omega_cmd, wind, f_ext, P, scratch[0])
    for k, h in ((1, 0.5 * dt), (2, 0.5 * dt), (3, dt)):
        for i in range(n):
            y[i] = x[i] + h * scratch[k - 1, i]
        _derivative_n(y, omega_cmd, wind, f_ext, P, scratch[k])
    h = dt / 6.0
    for i in range(n):
        x[i] += h * (scratch[0, i] + 2.0 * scratch[1, i] + 2.0 * scratch[2, i] + scratch[3, i])
    qn = math.sqrt(x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9])
    for i in range(6, 10):
        x[i] /= qn


@njit
def quad_derivative(x, omega_cmd, wind, f_ext, P, dx):
    """dx = f(x): the time derivative of the (13 + N)-state for rotor commands, air velocity and external
    force."""
    if P[QP.general] != 0.0:
        _derivative_n(x, omega_cmd, wind, f_ext, P, dx)
        return
    d = _derivative(_as_tuple17(x), omega_cmd, wind, f_ext, P)
    for i in range(STATE_SIZE):
        dx[i] = d[i]


@njit
def quad_rk4_step(x, omega_cmd, wind, f_ext, P, dt, scratch):
    """Advance ``x`` in place by one RK4 step of ``dt``; ``scratch`` is a (5, 13 + N) work array (row 0 is
    left holding the first stage, the derivative at the start of the step).

    For the X quadrotor the stages are 17-tuples rather than rows of ``scratch``: the same operations in the
    same order as the array form, without storing and reloading every stage. Other frames take the loop
    over their rotors (``_rk4_step_n``)."""
    if P[QP.general] != 0.0:
        _rk4_step_n(x, omega_cmd, wind, f_ext, P, dt, scratch)
        return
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
    az_ = dx[5] - P[QP.gravity]
    out = np.empty(3)
    out[0] = (1.0 - 2.0 * (qy * qy + qz * qz)) * ax_ + 2.0 * (qx * qy + qw * qz) * ay_ + 2.0 * (qx * qz - qw * qy) * az_
    out[1] = 2.0 * (qx * qy - qw * qz) * ax_ + (1.0 - 2.0 * (qx * qx + qz * qz)) * ay_ + 2.0 * (qy * qz + qw * qx) * az_
    out[2] = 2.0 * (qx * qz + qw * qy) * ax_ + 2.0 * (qy * qz - qw * qx) * ay_ + (1.0 - 2.0 * (qx * qx + qy * qy)) * az_
    return out
