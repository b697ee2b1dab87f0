"""Ground-robot plants in the NED plane: differential drive and car-like (kinematic bicycle) (MATH_SPEC §2).

Both are driven through the same command ``(v, ω)``: forward speed (m/s) and yaw rate (rad/s, about
+z down, so positive ω turns clockwise seen from above, from North toward East).

Differential drive (NED, ψ clockwise):
    ẋ = v cos ψ,  ẏ = v sin ψ,  ψ̇ = ω,  v = r (ω_R + ω_L)/2,  ω = r (ω_L − ω_R)/d
    inverse: ω_R = (v − ω d/2)/r,  ω_L = (v + ω d/2)/r
Car-like (kinematic bicycle about the rear axle, wheelbase L):
    ẋ = v cos ψ,  ẏ = v sin ψ,  ψ̇ = v tan δ / L,  steering command δ_c = atan(ω L / v), |δ| ≤ δ_max

Actuators: a command is first scaled as a whole (v and ω by one factor, so the curvature ω/v is
kept) until |v| ≤ v_max, |ω| ≤ ω_max and every wheel speed ≤ ω_w,max. The wheels (or the drive and the
steering of the car) then follow with a first-order lag and an acceleration (or steering-rate) limit.
Optional slip: a fraction of each wheel's speed is lost, ``s = slip_fraction + n`` with ``n`` a seeded
first-order Gauss–Markov process (std ``slip_sigma``, correlation time ``slip_tau_s``), so
ground speed = r ω_wheel (1 − s).

State ``x`` (``STATE.size``, float64): laid out by ``STATE``. The pose integrates as an exact arc
over each physics step (v and ω held).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from swarmgnc.core import rng
from swarmgnc.core.errors import UserError
from swarmgnc.core.jit import njit
from swarmgnc.core.layout import Layout, pack
from swarmgnc.core.rotations import wrap_angle

KIND_DIFFDRIVE = 0
KIND_CAR = 1
KINDS = {"diffdrive": KIND_DIFFDRIVE, "car": KIND_CAR}

STATE = Layout(
    "ground_robot_state",
    x=1,  # north (m)
    y=1,  # east (m)
    psi=1,  # heading from North toward East (rad, wrapped to (-π, π])
    v=1,  # actual forward ground speed (m/s), slip included
    w=1,  # actual yaw rate (rad/s)
    act1=1,  # diffdrive: right wheel speed (rad/s); car: drive speed at the wheels (m/s)
    act2=1,  # diffdrive: left wheel speed (rad/s); car: steering angle δ (rad)
    slip1=1,  # Gauss–Markov slip noise, right wheel (car: drive)
    slip2=1,  # Gauss–Markov slip noise, left wheel
)

# the packed parameters (GroundRobotParams.to_array): the kind as its id, angles in radians
PLANT = Layout("ground_robot_params", kind=1, wheel_radius_m=1, track_m=1, wheelbase_m=1, v_max_mps=1, omega_max_radps=1,
               wheel_speed_max_radps=1, accel_max_mps2=1, wheel_lag_s=1, steer_max=1, steer_rate_max=1, steer_lag_s=1,
               slip_fraction=1, slip_sigma=1, slip_tau_s=1)

_MAX_SLIP = 0.9  # never lose more than 90 % of a wheel's speed (keeps the model meaningful)


@dataclass
class GroundRobotParams:
    """Physical parameters of a ground robot (SI). A preset is data: override any field with ``replace``.

    ``kind`` is ``"diffdrive"`` (wheel_radius, track, wheel_speed_max used) or ``"car"`` (wheelbase,
    steering limits used; the drive is one speed with the same lag and acceleration limit).
    """

    kind: str = "diffdrive"
    wheel_radius_m: float = 0.05  # r
    track_m: float = 0.30  # d, distance between the wheels
    wheelbase_m: float = 0.45  # L (car only)
    v_max_mps: float = 5.0
    omega_max_radps: float = 10.0
    wheel_speed_max_radps: float = 120.0  # ω_w,max (diffdrive)
    accel_max_mps2: float = 10.0  # per-wheel (diffdrive) or drive (car) acceleration limit
    wheel_lag_s: float = 0.05  # τ_w, first-order lag of wheel (or drive) speed; 0 = ideal
    steer_max_deg: float = 30.0  # δ_max (car)
    steer_rate_max_degps: float = 360.0  # steering rate limit (car)
    steer_lag_s: float = 0.05  # steering servo lag (car); 0 = ideal
    slip_fraction: float = 0.0  # mean fraction of wheel speed lost (0 = no slip)
    slip_sigma: float = 0.0  # std of the slip fraction's random part
    slip_tau_s: float = 0.5  # correlation time of the slip noise
    radius_m: float = 0.25  # footprint radius for collisions
    name: str = "custom"

    def __post_init__(self):
        if self.kind not in KINDS:
            raise UserError(f"ground_robot.kind: must be one of {sorted(KINDS)}, got {self.kind!r}")
        positive = ("wheel_radius_m", "track_m", "wheelbase_m", "v_max_mps", "omega_max_radps",
                    "wheel_speed_max_radps", "accel_max_mps2", "steer_max_deg", "steer_rate_max_degps",
                    "slip_tau_s", "radius_m")
        for key in positive:
            value = getattr(self, key)
            if not (isinstance(value, (int, float)) and value > 0 and math.isfinite(value)):
                raise UserError(f"ground_robot.{key}: must be a positive number, got {value}")
        for key in ("wheel_lag_s", "steer_lag_s", "slip_sigma"):
            value = getattr(self, key)
            if not (isinstance(value, (int, float)) and value >= 0 and math.isfinite(value)):
                raise UserError(f"ground_robot.{key}: must be zero or positive, got {value}")
        if not 0.0 <= self.slip_fraction < _MAX_SLIP:
            raise UserError(f"ground_robot.slip_fraction: must be in [0, {_MAX_SLIP}), got {self.slip_fraction}")
        if self.steer_max_deg >= 89.0:
            raise UserError(f"ground_robot.steer_max_deg: must be below 89°, got {self.steer_max_deg}")

    @property
    def kind_id(self) -> int:
        return KINDS[self.kind]

    def min_turn_radius_m(self) -> float:
        """Tightest turn (m): 0 for a differential drive (turns in place)."""
        if self.kind == "car":
            return self.wheelbase_m / math.tan(math.radians(self.steer_max_deg))
        return 0.0

    def to_array(self) -> np.ndarray:
        return pack(PLANT, self, kind=self.kind_id, steer_max=math.radians(self.steer_max_deg),
                    steer_rate_max=math.radians(self.steer_rate_max_degps))

    def as_dict(self) -> dict:
        return asdict(self)


def indoor_diffdrive(**overrides) -> GroundRobotParams:
    """A small indoor differential-drive robot able to reach 4 m/s (the paper's indoor robot).

    r = 5 cm, d = 30 cm, τ_w = 0.05 s (MATH_SPEC §2 placeholders). 120 rad/s wheels allow 4 m/s while
    turning at 8 rad/s on a 0.5 m corner (outer wheel (4 + 8·0.15)/0.05 = 104 rad/s) with a margin up to
    ω_max = 12 rad/s; 20 m/s² per wheel lets the yaw rate change by 8 rad/s in about 0.06 s.
    """
    base = GroundRobotParams(kind="diffdrive", wheel_radius_m=0.05, track_m=0.30, v_max_mps=5.0,
                             omega_max_radps=12.0, wheel_speed_max_radps=120.0, accel_max_mps2=20.0,
                             wheel_lag_s=0.05, radius_m=0.2, name="indoor_diffdrive")
    return replace(base, **overrides)


def outdoor_car(**overrides) -> GroundRobotParams:
    """A car-like (Ackermann) robot for 5 m/s campus patrols: 1/5-scale chassis, 0.55 m wheelbase,
    ±30° steering (minimum turn radius 0.95 m), 3 m/s² drive."""
    base = GroundRobotParams(kind="car", wheel_radius_m=0.1, track_m=0.45, wheelbase_m=0.55, v_max_mps=6.0,
                             omega_max_radps=3.0, wheel_speed_max_radps=80.0, accel_max_mps2=3.0,
                             wheel_lag_s=0.1, steer_max_deg=30.0, steer_rate_max_degps=180.0,
                             steer_lag_s=0.05, radius_m=0.5, name="outdoor_car")
    return replace(base, **overrides)


PRESETS = {"indoor_diffdrive": indoor_diffdrive, "outdoor_car": outdoor_car}


def preset(name: str, **overrides) -> GroundRobotParams:
    """A named preset (``indoor_diffdrive`` or ``outdoor_car``) with optional field overrides."""
    if name not in PRESETS:
        raise UserError(f"ground_robot.preset: unknown preset {name!r}; known: {sorted(PRESETS)}")
    known = set(GroundRobotParams.__dataclass_fields__)
    for key in overrides:
        if key not in known:
            raise UserError(f"ground_robot.{key}: unknown parameter (known: {', '.join(sorted(known))})")
    return PRESETS[name](**overrides)


def initial_state(x: float = 0.0, y: float = 0.0, psi: float = 0.0) -> np.ndarray:
    """A robot at rest at (x, y) (m, NED) with heading ψ (rad)."""
    state = np.zeros(STATE.size)
    state[STATE.x] = x
    state[STATE.y] = y
    state[STATE.psi] = psi
    return state


# ------------------------------------------------------------------------------------------------ kernels


@njit
def level_quat(psi):
    """Body→NED quaternion of a level robot with heading ψ, as a 4-tuple: ``core.rotations``'s
    ``euler_zyx_to_quat(0, 0, psi)`` with the same arithmetic (ZYX matrix, then Shepperd's method and
    normalisation), without its three temporary arrays (the sensors take it at every sample)."""
    cr, sr = np.cos(0.0), np.sin(0.0)
    cp, sp = np.cos(0.0), np.sin(0.0)
    cy, sy = np.cos(psi), np.sin(psi)
    r00 = cy * cp
    r01 = cy * sp * sr - sy * cr
    r02 = cy * sp * cr + sy * sr
    r10 = sy * cp
    r11 = sy * sp * sr + cy * cr
    r12 = sy * sp * cr - cy * sr
    r20 = -sp
    r21 = cp * sr
    r22 = cp * cr
    tr = r00 + r11 + r22
    if tr > 0.0:
        s = 2.0 * np.sqrt(1.0 + tr)
        q = (0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s)
    elif r00 > r11 and r00 > r22:
        s = 2.0 * np.sqrt(1.0 + r00 - r11 - r22)
        q = ((r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s)
    elif r11 > r22:
        s = 2.0 * np.sqrt(1.0 + r11 - r00 - r22)
        q = ((r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s)
    else:
        s = 2.0 * np.sqrt(1.0 + r22 - r00 - r11)
        q = ((r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s)
    if q[0] < 0.0:
        q = (-q[0], -q[1], -q[2], -q[3])
    n = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


@njit
def saturate_command(v, w, params, out):
    """Scale (v, ω) by one factor ≤ 1 so every limit holds; the curvature ω/v is kept. Writes out[0:2]."""
    scale = 1.0
    vmax = params[PLANT.v_max_mps]
    wmax = params[PLANT.omega_max_radps]
    if abs(v) > vmax:
        scale = min(scale, vmax / abs(v))
    if abs(w) > wmax:
        scale = min(scale, wmax / abs(w))
    if params[PLANT.kind] == KIND_DIFFDRIVE:
        r = params[PLANT.wheel_radius_m]
        half = 0.5 * params[PLANT.track_m]
        wheel_max = params[PLANT.wheel_speed_max_radps]
        wr = abs((v - w * half) / r)
        wl = abs((v + w * half) / r)
        biggest = max(wr, wl)
        if biggest > wheel_max:
            scale = min(scale, wheel_max / biggest)
    out[0] = v * scale
    out[1] = w * scale
    return scale


@njit
def _lag_toward(current, target, alpha, rate_max, dt):
    """One step of a first-order lag (alpha = 1 − e^{−dt/τ}) with a rate limit."""
    step = alpha * (target - current)
    limit = rate_max * dt
    if step > limit:
        step = limit
    elif step < -limit:
        step = -limit
    return current + step


@njit
def _slip_noise_step(n, params, dt, stream):
    """Exact discretisation of a Gauss–Markov process with std σ and correlation time τ."""
    decay = math.exp(-dt / params[PLANT.slip_tau_s])
    return n * decay + params[PLANT.slip_sigma] * math.sqrt(1.0 - decay * decay) * rng.normal(stream)


@njit
def _slip(params, noise):
    s = params[PLANT.slip_fraction] + noise
    if s < 0.0:
        return 0.0
    if s > _MAX_SLIP:
        return _MAX_SLIP
    return s


@njit
def ground_robot_step(state, cmd_v, cmd_w, params, dt, stream, sat):
    """Advance the plant by dt (s) under the command (v m/s, ω rad/s). ``sat`` (2,) is scratch space.

    Returns the scale factor applied by the saturation (1.0 = the command was feasible).
    """
    scale = saturate_command(cmd_v, cmd_w, params, sat)
    v_c = sat[0]
    w_c = sat[1]
    lag = params[PLANT.wheel_lag_s]
    alpha = 1.0 if lag <= 0.0 else 1.0 - math.exp(-dt / lag)
    with_slip = params[PLANT.slip_fraction] > 0.0 or params[PLANT.slip_sigma] > 0.0
    if with_slip and params[PLANT.slip_sigma] > 0.0:
        state[STATE.slip1] = _slip_noise_step(state[STATE.slip1], params, dt, stream)
        state[STATE.slip2] = _slip_noise_step(state[STATE.slip2], params, dt, stream)
    if params[PLANT.kind] == KIND_DIFFDRIVE:
        r = params[PLANT.wheel_radius_m]
        d = params[PLANT.track_m]
        wheel_accel = params[PLANT.accel_max_mps2] / r
        target_r = (v_c - 0.5 * w_c * d) / r
        target_l = (v_c + 0.5 * w_c * d) / r
        state[STATE.act1] = _lag_toward(state[STATE.act1], target_r, alpha, wheel_accel, dt)
        state[STATE.act2] = _lag_toward(state[STATE.act2], target_l, alpha, wheel_accel, dt)
        ground_r = r * state[STATE.act1]
        ground_l = r * state[STATE.act2]
        if with_slip:
            ground_r *= 1.0 - _slip(params, state[STATE.slip1])
            ground_l *= 1.0 - _slip(params, state[STATE.slip2])
        v = 0.5 * (ground_r + ground_l)
        w = (ground_l - ground_r) / d  # NED: left wheel faster turns clockwise (toward East)
    else:
        L = params[PLANT.wheelbase_m]
        steer_max = params[PLANT.steer_max]
        # steering = atan(ω L / v); at a standstill the car cannot turn, so hold the wheel angle
        if abs(v_c) > 1e-6:
            steer_c = math.atan(w_c * L / v_c)
        else:
            steer_c = state[STATE.act2]
        steer_c = min(steer_max, max(-steer_max, steer_c))
        slag = params[PLANT.steer_lag_s]
        salpha = 1.0 if slag <= 0.0 else 1.0 - math.exp(-dt / slag)
        state[STATE.act1] = _lag_toward(state[STATE.act1], v_c, alpha, params[PLANT.accel_max_mps2], dt)
        state[STATE.act2] = _lag_toward(state[STATE.act2], steer_c, salpha, params[PLANT.steer_rate_max], dt)
        v = state[STATE.act1]
        if with_slip:
            v *= 1.0 - _slip(params, state[STATE.slip1])
        w = v * math.tan(state[STATE.act2]) / L
    # exact arc with (v, ω) held over the step
    psi = state[STATE.psi]
    dpsi = w * dt
    if abs(dpsi) > 1e-9:
        radius = v / w
        state[STATE.x] += radius * (math.sin(psi + dpsi) - math.sin(psi))
        state[STATE.y] -= radius * (math.cos(psi + dpsi) - math.cos(psi))
    else:
        mid = psi + 0.5 * dpsi
        state[STATE.x] += v * dt * math.cos(mid)
        state[STATE.y] += v * dt * math.sin(mid)
    state[STATE.psi] = wrap_angle(psi + dpsi)
    state[STATE.v] = v
    state[STATE.w] = w
    return scale


class GroundRobot:
    """A plant with its state and its slip-noise stream, stepped from Python (tests, user loops).

    The fast loop (``swarmgnc.sim.ground_loop``) calls the kernel directly instead.
    """

    def __init__(self, params: GroundRobotParams, x: float = 0.0, y: float = 0.0, psi: float = 0.0,
                 seed: int = 0, name: str = "ugv0"):
        self.params = params
        self.params_array = params.to_array()
        self.state = initial_state(x, y, psi)
        self.stream = rng.make_stream(seed, f"{name}/slip")
        self._scratch = np.zeros(2)

    def step(self, v_cmd: float, w_cmd: float, dt: float, n: int = 1) -> np.ndarray:
        """Hold the command (m/s, rad/s) for n steps of dt (s); returns the state (a view)."""
        for _ in range(int(n)):
            ground_robot_step(self.state, float(v_cmd), float(w_cmd), self.params_array, float(dt),
                              self.stream, self._scratch)
        return self.state
