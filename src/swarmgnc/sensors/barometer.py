"""Barometric altimeter (MATH_SPEC §1.5, §8.3).

    h_b = −z + b_baro(t) + n_b         (m, altitude up relative to the NED origin)
    b_baro(t) = offset + drift_rate · t + random walk (σ_rw per √s)

The pressure is reported too, from the ISA relation MATH_SPEC §8.3 uses,
``P = P0 (1 − (h0 + h_b)/44330.77)^(1/0.190263)`` with P0 = 101325 Pa and h0 the origin's altitude.

Default values (MS5611, the barometer of Pixhawk 1–4): 50 Hz (MATH_SPEC §0.3), white noise 0.1 m
(the MS5611's 0.012 mbar RMS at OSR 4096 ≈ 0.1 m), a random-walk drift of 0.01 m/√s (≈0.1 m over
100 s: temperature and airflow effects), no fixed offset or linear drift (weather drifts ~1 hPa per
3 h, negligible over a mission; set ``drift_rate`` for long runs). Origin altitude 600 m (Zarqa).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmgnc.core.jit import njit
from swarmgnc.core.layout import Layout, pack
from swarmgnc.core.rng import make_stream, normal
from swarmgnc.sensors.imu import sample_decimation, validate_fields

P0_PA = 101325.0
ISA_H_SCALE = 44330.77  # m
ISA_EXPONENT = 0.190263

# ---- parameter array layout ----------------------------------------------------------------
PARAMS = Layout(
    "barometer_params",
    rate_hz=1,
    noise_m=1,  # m
    offset_m=1,  # m
    drift_rate=1,  # m/s
    drift_random_walk=1,  # m/√s
    origin_alt_m=1,  # m
)

# ---- state --------------------------------------------------------------------------------------
STATE = Layout(
    "barometer_state",
    decim=1,
    drift=1,  # random-walk part of the bias (m)
)

# ---- output -------------------------------------------------------------------------------------
OUT = Layout(
    "barometer_out",
    new=1,
    t=1,
    alt=1,  # h_b (m, up, relative to the origin)
    pressure=1,  # Pa
)


@dataclass
class BarometerParams:
    """Barometer parameters (SI; defaults: MS5611, see the module docstring)."""

    rate_hz: float = 50.0
    noise_m: float = 0.1
    offset_m: float = 0.0
    drift_rate: float = 0.0  # m/s
    drift_random_walk: float = 0.01  # m/√s
    origin_alt_m: float = 600.0

    def __post_init__(self):
        validate_fields(
            self,
            "barometer",
            zero_ok=("noise_m", "drift_random_walk"),
            signed=("offset_m", "drift_rate", "origin_alt_m"),
        )

    def to_array(self) -> np.ndarray:
        return pack(PARAMS, self)


@njit
def pressure_from_altitude(h):
    """ISA pressure (Pa) at altitude ``h`` (m above sea level)."""
    return P0_PA * (1.0 - h / ISA_H_SCALE) ** (1.0 / ISA_EXPONENT)


@njit
def altitude_from_pressure(p):
    """ISA altitude (m) of pressure ``p`` (Pa), MATH_SPEC §8.3."""
    return ISA_H_SCALE * (1.0 - (p / P0_PA) ** ISA_EXPONENT)


@njit
def baro_init(prm, state, decimation):
    state[STATE.decim] = decimation
    state[STATE.drift] = 0.0


@njit
def baro_step(prm, state, rng, step, t, z, out):
    """Called every physics step with the true NED ``z`` (m, down). On a sample step writes the
    altitude h_b (m, up) and pressure, with out[OUT.new] = 1; else out[OUT.new] = 0."""
    if step % int(state[STATE.decim]) != 0:
        out[OUT.new] = 0.0
        return
    dt = 1.0 / prm[PARAMS.rate_hz]  # sample period
    state[STATE.drift] += prm[PARAMS.drift_random_walk] * np.sqrt(dt) * normal(rng)
    h = -z + prm[PARAMS.offset_m] + prm[PARAMS.drift_rate] * t + state[STATE.drift] + prm[PARAMS.noise_m] * normal(rng)
    out[OUT.alt] = h
    out[OUT.pressure] = pressure_from_altitude(prm[PARAMS.origin_alt_m] + h)
    out[OUT.t] = t
    out[OUT.new] = 1.0


class Barometer:
    """A seeded barometer (Python holder of parameters, state, RNG stream, output)."""

    def __init__(self, params: BarometerParams, physics_rate_hz: float, seed: int = 0, name: str = "baro"):
        self.params = params
        self.decimation = sample_decimation(params.rate_hz, physics_rate_hz, "barometer.rate_hz")
        self.prm = params.to_array()
        self.state = np.zeros(STATE.size)
        self.rng = make_stream(seed, name)
        self.out = np.zeros(OUT.size)
        baro_init(self.prm, self.state, float(self.decimation))

    def step(self, step: int, t: float, z: float) -> bool:
        baro_step(self.prm, self.state, self.rng, step, t, float(z), self.out)
        return self.out[OUT.new] > 0.5

    @property
    def altitude(self) -> float:
        return float(self.out[OUT.alt])

    @property
    def drift(self) -> float:
        """The true random-walk part of the bias (m) — simulator truth, for tests only."""
        return float(self.state[STATE.drift])
