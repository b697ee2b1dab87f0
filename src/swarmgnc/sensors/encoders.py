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
from swarmgnc.core.layout import Layout, pack
from swarmgnc.core.rng import make_stream, normal
from swarmgnc.sensors.imu import sample_decimation, validate_fields

# ---- parameter array layout ----------------------------------------------------------------
PARAMS = Layout(
    "encoders_params",
    rate_hz=1,
    ticks_per_rad=1,  # N_ticks · gear / 2π
    scale_right=1,
    scale_left=1,
    slip_sigma=1,
)

# ---- state --------------------------------------------------------------------------------------
STATE = Layout(
    "encoders_state",
    decim=1,
    started=1,  # 0 until the first sample has stored the wheel angles
    true_angle=2,  # 2: true wheel angles (R, L) at the previous sample (rad)
    meas_angle=2,  # 2: accumulated measured angles (R, L) (rad)
    ticks=2,  # 2: tick counts at the previous sample
    last_t=1,
)

# ---- output -------------------------------------------------------------------------------------
OUT = Layout(
    "encoders_out",
    new=1,
    t=1,
    ticks_r=1,  # cumulative tick counts
    ticks_l=1,
    dticks_r=1,  # ticks since the previous sample
    dticks_l=1,
    dphi_r=1,  # the same as wheel angles, 2π Δticks / (N·gear) (rad)
    dphi_l=1,
    dt=1,  # time since the previous sample (s)
)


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
        return pack(PARAMS, self, ticks_per_rad=self.ticks_per_rev * self.gear_ratio / (2.0 * math.pi))


@njit
def encoders_init(prm, state, decimation):
    state[:] = 0.0
    state[STATE.decim] = decimation


@njit
def encoders_step(prm, state, rng, step, t, angle_right, angle_left, out):
    """Called every physics step with the true wheel angles (rad; positive = rolling forward).
    On a sample step writes tick counts and increments, with out[OUT.new] = 1; else 0.
    The first sample only stores the angles (all increments zero)."""
    if step % int(state[STATE.decim]) != 0:
        out[OUT.new] = 0.0
        return
    if state[STATE.started] < 0.5:
        state[STATE.started] = 1.0
        state[STATE.true_angle] = angle_right
        state[STATE.true_angle + 1] = angle_left
        state[STATE.last_t] = t
    for w in range(2):
        true_angle = angle_right if w == 0 else angle_left
        scale = prm[PARAMS.scale_right] if w == 0 else prm[PARAMS.scale_left]
        d_true = true_angle - state[STATE.true_angle + w]
        state[STATE.true_angle + w] = true_angle
        state[STATE.meas_angle + w] += scale * d_true * (1.0 + prm[PARAMS.slip_sigma] * normal(rng))
        ticks = np.floor(state[STATE.meas_angle + w] * prm[PARAMS.ticks_per_rad])
        dticks = ticks - state[STATE.ticks + w]
        state[STATE.ticks + w] = ticks
        out[OUT.ticks_r + w] = ticks
        out[OUT.dticks_r + w] = dticks
        out[OUT.dphi_r + w] = dticks / prm[PARAMS.ticks_per_rad]
    out[OUT.dt] = t - state[STATE.last_t]
    state[STATE.last_t] = t
    out[OUT.t] = t
    out[OUT.new] = 1.0


class WheelEncoders:
    """Seeded right/left wheel encoders (Python holder of parameters, state, RNG stream, output)."""

    def __init__(self, params: EncoderParams, physics_rate_hz: float, seed: int = 0, name: str = "encoders"):
        self.params = params
        self.decimation = sample_decimation(params.rate_hz, physics_rate_hz, "encoders.rate_hz")
        self.prm = params.to_array()
        self.state = np.zeros(STATE.size)
        self.rng = make_stream(seed, name)
        self.out = np.zeros(OUT.size)
        encoders_init(self.prm, self.state, float(self.decimation))

    def step(self, step: int, t: float, angle_right: float, angle_left: float) -> bool:
        encoders_step(self.prm, self.state, self.rng, step, t, float(angle_right), float(angle_left), self.out)
        return self.out[OUT.new] > 0.5

    @property
    def ticks(self) -> tuple[int, int]:
        return int(self.out[OUT.ticks_r]), int(self.out[OUT.ticks_l])
