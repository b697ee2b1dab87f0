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
from swarmgnc.core.rng import make_stream, normal
from swarmgnc.sensors.imu import sample_decimation, validate_fields

P0_PA = 101325.0
ISA_H_SCALE = 44330.77  # m
ISA_EXPONENT = 0.190263

# ---- parameter array layout ----------------------------------------------------------------
P_RATE = 0
P_NOISE = 1  # m
P_OFFSET = 2  # m
P_DRIFT_RATE = 3  # m/s
P_DRIFT_RW = 4  # m/√s
P_ORIGIN_ALT = 5  # m
N_PARAMS = 6

# ---- state --------------------------------------------------------------------------------------
S_DECIM = 0
S_DRIFT = 1  # random-walk part of the bias (m)
N_STATE = 2

# ---- output -------------------------------------------------------------------------------------
OUT_NEW = 0
OUT_T = 1
OUT_ALT = 2  # h_b (m, up, relative to the origin)
OUT_PRESSURE = 3  # Pa
N_OUT = 4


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
        a = np.zeros(N_PARAMS)
        a[P_RATE] = self.rate_hz
        a[P_NOISE] = self.noise_m
        a[P_OFFSET] = self.offset_m
        a[P_DRIFT_RATE] = self.drift_rate
        a[P_DRIFT_RW] = self.drift_random_walk
        a[P_ORIGIN_ALT] = self.origin_alt_m
        return a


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
    state[S_DECIM] = decimation
    state[S_DRIFT] = 0.0


@njit
def baro_step(prm, state, rng, step, t, z, out):
    """Called every physics step with the true NED ``z`` (m, down). On a sample step writes the
    altitude h_b (m, up) and pressure, with out[OUT_NEW] = 1; else out[OUT_NEW] = 0."""
    if step % int(state[S_DECIM]) != 0:
        out[OUT_NEW] = 0.0
        return
    dt = 1.0 / prm[P_RATE]  # sample period
    state[S_DRIFT] += prm[P_DRIFT_RW] * np.sqrt(dt) * normal(rng)
    h = -z + prm[P_OFFSET] + prm[P_DRIFT_RATE] * t + state[S_DRIFT] + prm[P_NOISE] * normal(rng)
    out[OUT_ALT] = h
    out[OUT_PRESSURE] = pressure_from_altitude(prm[P_ORIGIN_ALT] + h)
    out[OUT_T] = t
    out[OUT_NEW] = 1.0


class Barometer:
    """A seeded barometer (Python holder of parameters, state, RNG stream, output)."""

    def __init__(self, params: BarometerParams, physics_rate_hz: float, seed: int = 0, name: str = "baro"):
        self.params = params
        self.decimation = sample_decimation(params.rate_hz, physics_rate_hz, "barometer.rate_hz")
        self.prm = params.to_array()
        self.state = np.zeros(N_STATE)
        self.rng = make_stream(seed, name)
        self.out = np.zeros(N_OUT)
        baro_init(self.prm, self.state, float(self.decimation))

    def step(self, step: int, t: float, z: float) -> bool:
        baro_step(self.prm, self.state, self.rng, step, t, float(z), self.out)
        return self.out[OUT_NEW] > 0.5

    @property
    def altitude(self) -> float:
        return float(self.out[OUT_ALT])

    @property
    def drift(self) -> float:
        """The true random-walk part of the bias (m) — simulator truth, for tests only."""
        return float(self.state[S_DRIFT])
