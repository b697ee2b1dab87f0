"""Inertial measurement unit: 3-axis gyroscope and accelerometer (MATH_SPEC §1.5).

Measurement model, per axis, in the body frame (FRD):

    gyro   ω_m = (1 + s_g) ∘ ω + b_g + n_g            (rad/s)
    accel  a_m = (1 + s_a) ∘ f + b_a + n_a            (m/s², specific force)
    f = R^T (v̇ − g u3)   -> a level vehicle at rest reads [0, 0, −g]

then clipped to the sensor's range. ``n`` is white noise of density N (std N/sqrt(Δt) per sample),
``b`` is a constant (configured) bias plus a turn-on bias drawn once at start plus a random walk
(ḃ = σ_rw · white), ``s`` is a per-axis scale-factor error drawn once at start.

Default values (Pixhawk-class IMU: MPU-6000 / ICM-20689):
  * noise densities and bias random walks: the PX4 SITL / RotorS Gazebo IMU plugin defaults
    (``kDefaultAdisGyroscopeNoiseDensity`` = 3.39e-4 rad/s/√Hz, ``...RandomWalk`` = 3.88e-5
    rad/s²/√Hz, accelerometer 4e-3 m/s²/√Hz and 6e-3 m/s³/√Hz). The accelerometer density equals the
    MPU-6000 datasheet's 400 µg/√Hz; the gyro density is ~4x the MPU-6000's 0.005 °/s/√Hz, which
    leaves room for airframe vibration.
  * turn-on gyro bias 0.5 °/s (1σ, PX4 SITL); turn-on accelerometer bias 0.05 m/s² (≈5 mg, a
    calibrated board; PX4 SITL uses an uncalibrated 20 mg).
  * scale-factor error 0.5 % (1σ, calibrated; the MPU-6000's initial tolerance is ±3 %).
  * ranges ±2000 °/s and ±16 g (the full-scale settings PX4 uses).
  * rate 250 Hz (MATH_SPEC §0.3: 200–500 Hz).

The sensor samples when due: every ``decimation`` physics steps, decimation = physics rate / rate
(an integer, checked). This module also holds the small helpers the other sensors share.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from swarmgnc.core.errors import UserError
from swarmgnc.core.jit import njit
from swarmgnc.core.layout import Layout, pack
from swarmgnc.core.rng import make_stream, normal
from swarmgnc.core.rotations import mat_t_vec, quat_to_rot, rot_tuple

GRAVITY = 9.80665
"""Standard gravity (m/s²), MATH_SPEC §0.1."""

# ---- parameter array layout (ImuParams.to_array) -------------------------------------------
PARAMS = Layout(
    "imu_params",
    rate_hz=1,
    gyro_noise_density=1,  # rad/s/√Hz
    gyro_bias_random_walk=1,  # rad/s²/√Hz
    gyro_bias=3,  # 3 values, rad/s (fixed part)
    gyro_turn_on_bias_sigma=1,  # rad/s (turn-on, 1σ)
    gyro_scale_sigma=1,  # -
    gyro_range=1,  # rad/s
    accel_noise_density=1,  # m/s²/√Hz
    accel_bias_random_walk=1,  # m/s³/√Hz
    accel_bias=3,  # 3 values, m/s²
    accel_turn_on_bias_sigma=1,  # m/s²
    accel_scale_sigma=1,
    accel_range=1,  # m/s²
)

# ---- state array layout -----------------------------------------------------------------------
STATE = Layout(
    "imu_state",
    decim=1,  # physics steps per sample
    dt=1,  # sample period (s)
    gyro_bias=3,  # 3: current total gyro bias (rad/s)
    gyro_scale=3,  # 3: 1 + scale error
    acc_bias=3,  # 3: current total accelerometer bias (m/s²)
    acc_scale=3,  # 3
)

# ---- output array layout ------------------------------------------------------------------------
OUT = Layout(
    "imu_out",
    new=1,  # 1.0 on a step where a sample was taken, else 0.0
    t=1,  # sample time (s)
    gyro=3,  # 3: ω_m (rad/s, body)
    accel=3,  # 3: a_m (m/s², body)
)


# ---- helpers shared by all sensors ------------------------------------------------------------
@njit
def rot_t_vec(q, v):
    """R(q)ᵀ v as a 3-tuple for a unit quaternion q: ``quat_to_rot(q).T @ v`` with BLAS's rounding (see
    ``core.rotations.mat_t_vec``), without temporaries."""
    return mat_t_vec(rot_tuple(q), v)


def sample_decimation(rate_hz: float, physics_rate_hz: float, field: str) -> int:
    """Physics steps per sensor sample; the sensor rate must divide the physics rate."""
    if not (physics_rate_hz > 0.0 and math.isfinite(physics_rate_hz)):
        raise UserError(f"physics_rate_hz: must be a positive number, got {physics_rate_hz}")
    ratio = physics_rate_hz / rate_hz
    n = int(round(ratio))
    if n < 1 or abs(ratio - n) > 1e-6 * ratio:
        raise UserError(
            f"{field}: {rate_hz:g} Hz is not an integer divisor of the physics rate {physics_rate_hz:g} Hz"
        )
    return n


def check_positive(name: str, value: float, allow_zero: bool = False) -> None:
    ok = math.isfinite(value) and (value >= 0.0 if allow_zero else value > 0.0)
    if not ok:
        raise UserError(f"{name}: must be {'non-negative' if allow_zero else 'positive'}, got {value}")


def check_vector(name: str, value, length: int = 3) -> tuple:
    try:
        vec = tuple(float(x) for x in value)
    except (TypeError, ValueError):
        raise UserError(f"{name}: expected {length} numbers, got {value!r}") from None
    if len(vec) != length or not all(math.isfinite(x) for x in vec):
        raise UserError(f"{name}: expected {length} finite numbers, got {value!r}")
    return vec


def validate_fields(obj, prefix: str, vector_fields=(), zero_ok=(), signed=()) -> None:
    """Check a sensor dataclass: scalars positive (non-negative if in ``zero_ok``, any finite value
    if in ``signed``), vectors of 3 finite numbers."""
    for f in fields(obj):
        value = getattr(obj, f.name)
        name = f"{prefix}.{f.name}"
        if f.name in vector_fields:
            setattr(obj, f.name, check_vector(name, value))
        elif isinstance(value, bool):
            continue
        elif isinstance(value, (int, float)):
            if f.name in signed:
                if not math.isfinite(value):
                    raise UserError(f"{name}: must be a finite number, got {value}")
            else:
                check_positive(name, float(value), allow_zero=f.name in zero_ok)
        elif isinstance(value, str):
            raise UserError(f"{name}: expected a number, got {value!r}")


# ---- parameters ---------------------------------------------------------------------------------
@dataclass
class ImuParams:
    """IMU parameters (SI units; defaults: Pixhawk-class IMU, see the module docstring)."""

    rate_hz: float = 250.0
    gyro_noise_density: float = 3.39e-4  # rad/s/√Hz
    gyro_bias_random_walk: float = 3.88e-5  # rad/s²/√Hz
    gyro_bias: tuple = (0.0, 0.0, 0.0)  # rad/s, fixed part of the bias
    gyro_turn_on_bias_sigma: float = math.radians(0.5)  # rad/s
    gyro_scale_sigma: float = 0.005
    gyro_range: float = math.radians(2000.0)  # rad/s
    accel_noise_density: float = 4.0e-3  # m/s²/√Hz
    accel_bias_random_walk: float = 6.0e-3  # m/s³/√Hz
    accel_bias: tuple = (0.0, 0.0, 0.0)  # m/s², fixed part
    accel_turn_on_bias_sigma: float = 0.05  # m/s²
    accel_scale_sigma: float = 0.005
    accel_range: float = 16.0 * GRAVITY  # m/s²

    def __post_init__(self):
        validate_fields(
            self,
            "imu",
            vector_fields=("gyro_bias", "accel_bias"),
            zero_ok=(
                "gyro_noise_density",
                "gyro_bias_random_walk",
                "gyro_turn_on_bias_sigma",
                "gyro_scale_sigma",
                "accel_noise_density",
                "accel_bias_random_walk",
                "accel_turn_on_bias_sigma",
                "accel_scale_sigma",
            ),
        )

    @classmethod
    def ideal(cls, rate_hz: float = 250.0) -> "ImuParams":
        """A noiseless, bias-free, unit-scale IMU (for tests and truth-like studies)."""
        return cls(
            rate_hz=rate_hz,
            gyro_noise_density=0.0,
            gyro_bias_random_walk=0.0,
            gyro_turn_on_bias_sigma=0.0,
            gyro_scale_sigma=0.0,
            accel_noise_density=0.0,
            accel_bias_random_walk=0.0,
            accel_turn_on_bias_sigma=0.0,
            accel_scale_sigma=0.0,
        )

    def to_array(self) -> np.ndarray:
        return pack(PARAMS, self)


# ---- kernels --------------------------------------------------------------------------------------
@njit
def imu_init(prm, state, rng, decimation):
    """Fill ``state``: draw the turn-on biases and scale errors from ``rng``."""
    state[STATE.decim] = decimation
    state[STATE.dt] = 1.0 / prm[PARAMS.rate_hz]
    for i in range(3):
        state[STATE.gyro_bias + i] = prm[PARAMS.gyro_bias + i] + prm[PARAMS.gyro_turn_on_bias_sigma] * normal(rng)
        state[STATE.gyro_scale + i] = 1.0 + prm[PARAMS.gyro_scale_sigma] * normal(rng)
        state[STATE.acc_bias + i] = prm[PARAMS.accel_bias + i] + prm[PARAMS.accel_turn_on_bias_sigma] * normal(rng)
        state[STATE.acc_scale + i] = 1.0 + prm[PARAMS.accel_scale_sigma] * normal(rng)


@njit
def _clip(x, limit):
    return min(limit, max(-limit, x))


@njit
def imu_step(prm, state, rng, step, t, omega_body, specific_force_body, out):
    """Called every physics step ``step`` (time ``t``, s) with the true body rate (rad/s, FRD) and
    the true specific force R^T(v̇ − g u3) (m/s², FRD). On a sample step writes ω_m, a_m into ``out``
    and sets out[OUT.new] = 1; otherwise sets out[OUT.new] = 0 and leaves the last sample."""
    decim = int(state[STATE.decim])
    if step % decim != 0:
        out[OUT.new] = 0.0
        return
    dt = state[STATE.dt]
    sq = np.sqrt(dt)
    gyro_white = prm[PARAMS.gyro_noise_density] / sq
    acc_white = prm[PARAMS.accel_noise_density] / sq
    for i in range(3):
        # bias random walk advances once per sample
        state[STATE.gyro_bias + i] += prm[PARAMS.gyro_bias_random_walk] * sq * normal(rng)
        state[STATE.acc_bias + i] += prm[PARAMS.accel_bias_random_walk] * sq * normal(rng)
        g = state[STATE.gyro_scale + i] * omega_body[i] + state[STATE.gyro_bias + i] + gyro_white * normal(rng)
        a = (
            state[STATE.acc_scale + i] * specific_force_body[i]
            + state[STATE.acc_bias + i]
            + acc_white * normal(rng)
        )
        out[OUT.gyro + i] = _clip(g, prm[PARAMS.gyro_range])
        out[OUT.accel + i] = _clip(a, prm[PARAMS.accel_range])
    out[OUT.t] = t
    out[OUT.new] = 1.0


@njit
def specific_force_body(q, accel_world):
    """Specific force in the body frame, f = R^T (v̇ − g u3) (m/s²), from the body-to-world
    quaternion and the inertial NED acceleration v̇ (m/s²)."""
    a = accel_world.copy()
    a[2] -= GRAVITY
    out = quat_to_rot(q).T @ a
    return out


# ---- Python wrapper -------------------------------------------------------------------------------
class Imu:
    """A seeded IMU: holds parameters, state, RNG stream and output buffer; ``step`` calls the kernel.

    ``seed`` and ``name`` select the random stream (one per robot and sensor, core.rng)."""

    def __init__(self, params: ImuParams, physics_rate_hz: float, seed: int = 0, name: str = "imu"):
        self.params = params
        self.decimation = sample_decimation(params.rate_hz, physics_rate_hz, "imu.rate_hz")
        self.prm = params.to_array()
        self.state = np.zeros(STATE.size)
        self.rng = make_stream(seed, name)
        self.out = np.zeros(OUT.size)
        imu_init(self.prm, self.state, self.rng, float(self.decimation))

    def step(self, step: int, t: float, omega_body, specific_force) -> bool:
        imu_step(
            self.prm,
            self.state,
            self.rng,
            step,
            t,
            np.asarray(omega_body, dtype=float),
            np.asarray(specific_force, dtype=float),
            self.out,
        )
        return self.out[OUT.new] > 0.5

    @property
    def gyro(self) -> np.ndarray:
        return self.out[OUT.gyro : OUT.gyro + 3].copy()

    @property
    def accel(self) -> np.ndarray:
        return self.out[OUT.accel : OUT.accel + 3].copy()

    @property
    def gyro_bias(self) -> np.ndarray:
        """The true current gyro bias (rad/s) — simulator truth, for tests and plots only."""
        return self.state[STATE.gyro_bias : STATE.gyro_bias + 3].copy()

    @property
    def accel_bias(self) -> np.ndarray:
        return self.state[STATE.acc_bias : STATE.acc_bias + 3].copy()
