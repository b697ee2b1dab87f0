"""Wind: a constant mean, seeded gusts per axis (first-order Gauss–Markov, or Dryden's first-order
(longitudinal) form with time constant L/V applied per axis) and fan jets
(MATH_SPEC §1.3). They add up: w(t, p) = w_mean + w_gust(t) + Σ w_fan(p).

Fan jet (an exit point p_f blowing along the unit direction n_f):
    w_fan(p) = W0 · D0/(D0 + s) · exp(−ρ_r²/(2 b(s)²)) · n_f,   s = n_f·(p − p_f) ≥ 0,
    ρ_r = ‖(I − n_f n_fᵀ)(p − p_f)‖,  b(s) = b0 + 0.1 s;  zero behind the fan (s < 0).

Packed array (float64): laid out by ``WIND`` (mean, gust model, σ, scale — τ in s for Gauss–Markov, length
L in m for Dryden —, the number of fans), then each fan as ``FAN`` lays it out: p_f, n_f, W0, D0, b0. The gust state is its own array (``gust_state_new``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from swarmgnc.core import rng
from swarmgnc.core.errors import UserError
from swarmgnc.core.jit import njit
from swarmgnc.core.layout import XYZ, Layout, pack

GUST_NONE = 0
GUST_GAUSS_MARKOV = 1
GUST_DRYDEN = 2
_GUST_MODELS = {"none": GUST_NONE, "gauss_markov": GUST_GAUSS_MARKOV, "dryden": GUST_DRYDEN}

WIND = Layout("wind_params", mean=XYZ, gust_model=1, sigma=XYZ, scale=XYZ, nfan=1)
"""The packed wind (``WindParams.to_array``); the fans follow it, ``FAN.size`` numbers each."""
FAN = Layout("fan", position=XYZ, direction=XYZ, speed=1, diameter=1, width=1)


@dataclass
class Fan:
    """A fan jet: exit point (NED, m), blowing direction, exit speed W0 (m/s), exit diameter D0 (m),
    jet half-width at the exit b0 (m)."""

    position: tuple
    direction: tuple = (0.0, 1.0, 0.0)
    speed: float = 5.0
    diameter: float = 0.5
    width: float = 0.25

    def __post_init__(self):
        self.position = tuple(float(v) for v in self.position)
        d = np.asarray(self.direction, dtype=float)
        if d.shape != (3,) or not np.linalg.norm(d) > 0:
            raise UserError(f"fan.direction: needs a non-zero 3-vector, got {self.direction}")
        self.direction = tuple(d / np.linalg.norm(d))
        if len(self.position) != 3:
            raise UserError(f"fan.position: needs 3 coordinates, got {self.position}")
        for key in ("diameter", "width"):
            if not getattr(self, key) > 0:
                raise UserError(f"fan.{key}: must be positive, got {getattr(self, key)}")
        if self.speed < 0:
            raise UserError(f"fan.speed: must be >= 0, got {self.speed}")


@dataclass
class WindParams:
    """Mean wind (NED, m/s), gusts (model, σ per axis in m/s, scale per axis), fans."""

    mean: tuple = (0.0, 0.0, 0.0)
    gust_model: str = "none"
    gust_sigma: tuple = (0.0, 0.0, 0.0)
    gust_scale: tuple = (2.0, 2.0, 2.0)  # τ (s) for gauss_markov; length scale L (m) for dryden
    fans: list = field(default_factory=list)

    def __post_init__(self):
        if self.gust_model not in _GUST_MODELS:
            raise UserError(f"wind.gust_model: unknown model {self.gust_model!r} (known: {', '.join(_GUST_MODELS)})")
        for key in ("mean", "gust_sigma", "gust_scale"):
            vals = tuple(float(v) for v in getattr(self, key))
            if len(vals) != 3:
                raise UserError(f"wind.{key}: needs 3 values, got {vals}")
            setattr(self, key, vals)
        if min(self.gust_sigma) < 0:
            raise UserError(f"wind.gust_sigma: must be >= 0, got {self.gust_sigma}")
        if min(self.gust_scale) <= 0:
            raise UserError(f"wind.gust_scale: must be positive, got {self.gust_scale}")
        self.fans = [f if isinstance(f, Fan) else Fan(**f) for f in self.fans]

    def to_array(self) -> np.ndarray:
        a = np.zeros(WIND.size + FAN.size * len(self.fans))
        a[WIND.mean:WIND.mean + 3] = self.mean
        a[WIND.gust_model] = _GUST_MODELS[self.gust_model]
        a[WIND.sigma:WIND.sigma + 3] = self.gust_sigma
        a[WIND.scale:WIND.scale + 3] = self.gust_scale
        a[WIND.nfan] = len(self.fans)
        for k, f in enumerate(self.fans):
            pack(FAN, f, a[WIND.size + FAN.size * k:WIND.size + FAN.size * (k + 1)])
        return a


def gust_state_new() -> np.ndarray:
    """Per-axis gust filter states (row 0 is the gust velocity; row 1 is reserved for higher-order forms)."""
    return np.zeros((2, 3))


@njit
def fan_velocity(W, p, out):
    """Add the air velocity of every fan at position p into ``out``."""
    nfan = int(W[WIND.nfan])
    for k in range(nfan):
        o = WIND.size + FAN.size * k
        dx = p[0] - W[o + FAN.position]
        dy = p[1] - W[o + FAN.position + 1]
        dz = p[2] - W[o + FAN.position + 2]
        nx, ny, nz = W[o + FAN.direction], W[o + FAN.direction + 1], W[o + FAN.direction + 2]
        s = nx * dx + ny * dy + nz * dz
        if s < 0.0:
            continue
        rx = dx - s * nx
        ry = dy - s * ny
        rz = dz - s * nz
        b = W[o + FAN.width] + 0.1 * s
        d0 = W[o + FAN.diameter]
        mag = W[o + FAN.speed] * d0 / (d0 + s) * math.exp(-(rx * rx + ry * ry + rz * rz) / (2.0 * b * b))
        out[0] += mag * nx
        out[1] += mag * ny
        out[2] += mag * nz


@njit
def gust_step(W, gust, airspeed, dt, stream):
    """Advance the gust filters by dt (exact discretisation of each first-order stage)."""
    model = int(W[WIND.gust_model])
    if model == GUST_NONE:
        return
    for i in range(3):
        sigma = W[WIND.sigma + i]
        if sigma == 0.0:
            continue
        if model == GUST_GAUSS_MARKOV:
            tau = W[WIND.scale + i]
        else:
            # Dryden: time constant L/V; a hovering vehicle still sees the gusts advect at ≥ 1 m/s
            tau = W[WIND.scale + i] / max(airspeed, 1.0)
        a = math.exp(-dt / tau)
        # first-order shaping filter with stationary std sigma (exact discretisation)
        gust[0, i] = a * gust[0, i] + sigma * math.sqrt(1.0 - a * a) * rng.normal(stream)


@njit
def gust_coefficients(W, dt, coef):
    """Precompute the Gauss–Markov filter's per-axis factors for a fixed dt into ``coef`` (6,):
    ``[a_x, a_y, a_z, b_x, b_y, b_z]`` with a = exp(−dt/τ) and b = σ √(1 − a²) (Dryden's depend on the
    airspeed and are not cached)."""
    for i in range(6):
        coef[i] = 0.0
    if int(W[WIND.gust_model]) != GUST_GAUSS_MARKOV:
        return
    for i in range(3):
        if W[WIND.sigma + i] == 0.0:
            continue
        a = math.exp(-dt / W[WIND.scale + i])
        coef[i] = a
        coef[3 + i] = W[WIND.sigma + i] * math.sqrt(1.0 - a * a)


@njit
def gust_step_cached(W, gust, airspeed, dt, stream, coef):
    """``gust_step`` with the Gauss–Markov factors from ``gust_coefficients(W, dt, coef)``: the same
    numbers and draws, without two transcendental functions per axis and step."""
    model = int(W[WIND.gust_model])
    if model != GUST_GAUSS_MARKOV:
        gust_step(W, gust, airspeed, dt, stream)
        return
    for i in range(3):
        if W[WIND.sigma + i] == 0.0:
            continue
        gust[0, i] = coef[i] * gust[0, i] + coef[3 + i] * rng.normal(stream)


@njit
def wind_at(W, gust, p, out):
    """Air velocity (NED, m/s) at position p: mean + gust + fans."""
    for i in range(3):
        out[i] = W[WIND.mean + i] + gust[0, i]
    fan_velocity(W, p, out)
