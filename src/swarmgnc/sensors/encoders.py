"""Wheel encoders of a differential-drive robot (MATH_SPEC §9).

Each sample, the wheel's true rotation since the previous sample, Δφ (rad, from the plant's wheel
angles), becomes a measured rotation

    Δφ_m = κ · Δφ · (1 + σ_slip · n)

(κ: a constant scale error from a wheel radius that differs from the nominal one; the random
factor: slip and tyre deformation, which make the wheel turn more or less than the ground moved).
The encoder accumulates Δφ_m and reports the whole number of ticks,
``ticks = floor(φ_m · N_ticks · gear / 2π)``: quantisation. The odometry (MATH_SPEC Eq. 24) turns
tick increments back into angles with ``δφ = 2π Δticks / (N_ticks · gear)``.

Default values: a 64-count-per-revolution quadrature encoder on the motor shaft with a 30:1
gearbox (Pololu 37D-class gearmotor, 1920 ticks per wheel turn), read at 50 Hz (MATH_SPEC §0.3:
50–100 Hz); wheel radius mismatch +0.3 % right, −0.2 % left; slip 2 % (1σ, relative, per sample).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarmgnc.core.jit import njit
from swarmgnc.core.rng import make_stream, normal
from swarmgnc.sensors.imu import sample_decimation, validate_fields

# ---- parameter array layout ----------------------------------------------------------------
P_RATE = 0
P_TICKS_PER_RAD = 1  # N_ticks · gear / 2π
P_SCALE_RIGHT = 2
P_SCALE_LEFT = 3
P_SLIP_SIGMA = 4
N_PARAMS = 5

# ---- state --------------------------------------------------------------------------------------
S_DECIM = 0
S_STARTED = 1  # 0 until the first sample has stored the wheel angles
S_TRUE_ANGLE = 2  # 2: true wheel angles (R, L) at the previous sample (rad)
S_MEAS_ANGLE = 4  # 2: accumulated measured angles (R, L) (rad)
S_TICKS = 6  # 2: tick counts at the previous sample
S_LAST_T = 8
N_STATE = 9

# ---- output -------------------------------------------------------------------------------------
OUT_NEW = 0
OUT_T = 1
OUT_TICKS_R = 2  # cumulative tick counts
OUT_TICKS_L = 3
OUT_DTICKS_R = 4  # ticks since the previous sample
OUT_DTICKS_L = 5
OUT_DPHI_R = 6  # the same as wheel angles, 2π Δticks / (N·gear) (rad)
OUT_DPHI_L = 7
OUT_DT = 8  # time since the previous sample (s)
N_OUT = 9


@dataclass
class EncoderParams:
    """Wheel-encoder parameters (defaults: Pololu-class gearmotor encoder, see the module docstring)."""

    rate_hz: float = 50.0
    ticks_per_rev: float = 64.0  # counts per motor-shaft revolution
    gear_ratio: float = 30.0
    scale_right: float = 1.003
    scale_left: float = 0.998
    slip_sigma: float = 0.02

    def __post_init__(self):
        validate_fields(self, "encoders", zero_ok=("slip_sigma",))

    @property
    def ticks_per_wheel_rev(self) -> float:
        return self.ticks_per_rev * self.gear_ratio

    @classmethod
    def ideal(cls, rate_hz: float = 50.0, ticks_per_rev: float = 64.0, gear_ratio: float = 30.0):
        """Exact wheels and no slip: only quantisation remains."""
        return cls(rate_hz=rate_hz, ticks_per_rev=ticks_per_rev, gear_ratio=gear_ratio,
                   scale_right=1.0, scale_left=1.0, slip_sigma=0.0)

    def to_array(self) -> np.ndarray:
        a = np.zeros(N_PARAMS)
        a[P_RATE] = self.rate_hz
        a[P_TICKS_PER_RAD] = self.ticks_per_rev * self.gear_ratio / (2.0 * math.pi)
        a[P_SCALE_RIGHT] = self.scale_right
        a[P_SCALE_LEFT] = self.scale_left
        a[P_SLIP_SIGMA] = self.slip_sigma
        return a


@njit
def encoders_init(prm, state, decimation):
    state[:] = 0.0
    state[S_DECIM] = decimation


@njit
def encoders_step(prm, state, rng, step, t, angle_right, angle_left, out):
    """Called every physics step with the true wheel angles (rad; positive = rolling forward).
    On a sample step writes tick counts and increments, with out[OUT_NEW] = 1; else 0.
    The first sample only stores the angles (all increments zero)."""
    if step % int(state[S_DECIM]) != 0:
        out[OUT_NEW] = 0.0
        return
    if state[S_STARTED] < 0.5:
        state[S_STARTED] = 1.0
        state[S_TRUE_ANGLE] = angle_right
        state[S_TRUE_ANGLE + 1] = angle_left
        state[S_LAST_T] = t
    for w in range(2):
        true_angle = angle_right if w == 0 else angle_left
        scale = prm[P_SCALE_RIGHT] if w == 0 else prm[P_SCALE_LEFT]
        d_true = true_angle - state[S_TRUE_ANGLE + w]
        state[S_TRUE_ANGLE + w] = true_angle
        state[S_MEAS_ANGLE + w] += scale * d_true * (1.0 + prm[P_SLIP_SIGMA] * normal(rng))
        ticks = np.floor(state[S_MEAS_ANGLE + w] * prm[P_TICKS_PER_RAD])
        dticks = ticks - state[S_TICKS + w]
        state[S_TICKS + w] = ticks
        out[OUT_TICKS_R + w] = ticks
        out[OUT_DTICKS_R + w] = dticks
        out[OUT_DPHI_R + w] = dticks / prm[P_TICKS_PER_RAD]
    out[OUT_DT] = t - state[S_LAST_T]
    state[S_LAST_T] = t
    out[OUT_T] = t
    out[OUT_NEW] = 1.0


class WheelEncoders:
    """Seeded right/left wheel encoders (Python holder of parameters, state, RNG stream, output)."""

    def __init__(self, params: EncoderParams, physics_rate_hz: float, seed: int = 0, name: str = "encoders"):
        self.params = params
        self.decimation = sample_decimation(params.rate_hz, physics_rate_hz, "encoders.rate_hz")
        self.prm = params.to_array()
        self.state = np.zeros(N_STATE)
        self.rng = make_stream(seed, name)
        self.out = np.zeros(N_OUT)
        encoders_init(self.prm, self.state, float(self.decimation))

    def step(self, step: int, t: float, angle_right: float, angle_left: float) -> bool:
        encoders_step(self.prm, self.state, self.rng, step, t, float(angle_right), float(angle_left), self.out)
        return self.out[OUT_NEW] > 0.5

    @property
    def ticks(self) -> tuple[int, int]:
        return int(self.out[OUT_TICKS_R]), int(self.out[OUT_TICKS_L])
