"""Motion capture: pose samples at the system's frame rate, with noise and latency.

Indoor systems (Vicon/OptiTrack class, as in the paper's indoor tests) deliver position and attitude at
100–120 Hz with about 1 mm / 0.2° noise and about 10 ms of latency. The buffer keeps the recent samples
so that a reader at time t gets the newest sample taken at or before ``t - latency``.

Kernel API (all arrays float64):
- ``new_buffer(params) -> buf``: an (MOCAP_SLOTS + 1, 8) array; row 0 is a header
  ``[n_taken, next_sample_time, ...]``, rows 1.. a ring of ``[t, px, py, pz, qw, qx, qy, qz]``.
- ``mocap_update(t, p, q, params_arr, buf, stream)``: takes a noisy sample when one is due
  (``mocap_update_state(t, x, ...)``: the same for the plant state x; ``mocap_sample_due(t, buf)``: whether
  one is due).
- ``mocap_read(t, params_arr, buf, out_p, out_q) -> bool``: the delayed sample; False until one exists.
- ``mocap_read_stamped(...) -> float``: the same, returning the sample's time stamp (−1.0 if none yet).
- ``mocap_visible_count(t, params_arr, buf, count) -> int``: how many samples have been taken at or before
  ``t - latency``, counted on from an earlier answer; ``mocap_row(k)`` is the buffer row of sample k. A reader
  called every step (the quadrotor's mocap source) keeps the count and reads the ring only when it grows.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from swarmgnc.core import rng
from swarmgnc.core.errors import UserError
from swarmgnc.core.jit import njit
from swarmgnc.core.rotations import quat_exp_tuple, quat_mul_tuple

M_RATE = 0
M_POS_SIGMA = 1
M_ATT_SIGMA = 2
M_LATENCY = 3
MOCAP_NPARAM = 4

MOCAP_SLOTS = 64
_HDR_COUNT = 0
_HDR_NEXT = 1


@dataclass
class MocapParams:
    """Motion-capture characteristics (defaults: a Vicon/OptiTrack-class indoor system)."""

    rate_hz: float = 120.0
    position_sigma_m: float = 1e-3
    attitude_sigma_deg: float = 0.2
    latency_s: float = 0.01

    def __post_init__(self):
        if not self.rate_hz > 0:
            raise UserError(f"mocap.rate_hz: must be positive, got {self.rate_hz}")
        for name in ("position_sigma_m", "attitude_sigma_deg", "latency_s"):
            if getattr(self, name) < 0:
                raise UserError(f"mocap.{name}: must be zero or positive, got {getattr(self, name)}")
        if self.latency_s * self.rate_hz > MOCAP_SLOTS - 4:
            raise UserError(f"mocap.latency_s: {self.latency_s} s is too long for the {MOCAP_SLOTS}-sample buffer")

    def to_array(self) -> np.ndarray:
        out = np.zeros(MOCAP_NPARAM)
        out[M_RATE] = self.rate_hz
        out[M_POS_SIGMA] = self.position_sigma_m
        out[M_ATT_SIGMA] = np.deg2rad(self.attitude_sigma_deg)
        out[M_LATENCY] = self.latency_s
        return out

    def as_dict(self) -> dict:
        return asdict(self)


def new_buffer(params: MocapParams | None = None) -> np.ndarray:
    buf = np.zeros((MOCAP_SLOTS + 1, 8))
    buf[0, _HDR_NEXT] = 0.0
    return buf


@njit
def _perturb_attitude(q, sigma, stream, out):
    """out = normalize(q ⊗ exp(φ)), φ ~ N(0, σ² I): ``quat_normalize(quat_mul(q, quat_exp(normal3(stream,
    σ))))`` in scalars (the same draws and operations, without their four small arrays)."""
    phi0 = sigma * rng.normal(stream)
    phi1 = sigma * rng.normal(stream)
    phi2 = sigma * rng.normal(stream)
    e = quat_exp_tuple(phi0, phi1, phi2)
    m0, m1, m2, m3 = quat_mul_tuple(q, e)
    # quat_normalize
    n = np.sqrt(m0 * m0 + m1 * m1 + m2 * m2 + m3 * m3)
    out[0] = m0 / n
    out[1] = m1 / n
    out[2] = m2 / n
    out[3] = m3 / n


@njit
def mocap_update(t, p, q, params, buf, stream):
    """Take a sample of the true pose (p, q) if one is due at time t."""
    if t + 1e-12 < buf[0, _HDR_NEXT]:
        return
    n = int(buf[0, _HDR_COUNT])
    row = 1 + n % MOCAP_SLOTS
    buf[row, 0] = t
    sp = params[M_POS_SIGMA]
    for i in range(3):
        buf[row, 1 + i] = p[i] + sp * rng.normal(stream)
    _perturb_attitude(q, params[M_ATT_SIGMA], stream, buf[row, 4:8])
    buf[0, _HDR_COUNT] = n + 1
    # next epoch on the fixed frame grid, robust to callers stepping in uneven increments
    period = 1.0 / params[M_RATE]
    nxt = buf[0, _HDR_NEXT] + period
    while nxt <= t + 1e-12:
        nxt += period
    buf[0, _HDR_NEXT] = nxt


@njit
def mocap_sample_due(t, buf):
    """Whether ``mocap_update`` at time t would take a sample (a check small enough for the compiler to inline,
    where a call of ``mocap_update_state`` that finds nothing due costs more than the check)."""
    return not t + 1e-12 < buf[0, _HDR_NEXT]


@njit
def mocap_update_state(t, x, params, buf, stream):
    """``mocap_update`` of the plant state x (p = x[0:3], q = x[6:10]), read in place: the fast loop calls
    it every physics step, mostly to find that no sample is due."""
    if t + 1e-12 < buf[0, _HDR_NEXT]:
        return
    mocap_update(t, (x[0], x[1], x[2]), (x[6], x[7], x[8], x[9]), params, buf, stream)


@njit
def mocap_read(t, params, buf, out_p, out_q):
    """Write into out_p/out_q the newest sample taken at or before t - latency; False if none yet."""
    return mocap_read_stamped(t, params, buf, out_p, out_q) >= 0.0


@njit
def mocap_read_stamped(t, params, buf, out_p, out_q):
    """Like ``mocap_read``, returning the time stamp of the sample written (−1.0 if none yet)."""
    n = int(buf[0, _HDR_COUNT])
    limit = t - params[M_LATENCY] + 1e-12
    k = n - 1
    lowest = max(0, n - MOCAP_SLOTS)
    while k >= lowest:
        row = 1 + k % MOCAP_SLOTS
        if buf[row, 0] <= limit:
            for i in range(3):
                out_p[i] = buf[row, 1 + i]
            for i in range(4):
                out_q[i] = buf[row, 4 + i]
            return buf[row, 0]
        k -= 1
    return -1.0


@njit
def mocap_row(k):
    """The buffer row holding sample number k (0 = the first sample taken)."""
    return 1 + k % MOCAP_SLOTS


@njit
def mocap_visible_count(t, params, buf, count):
    """The number of samples taken at or before t - latency, given ``count``, that number at an earlier time.

    Samples are taken in time order, so they become visible in that order: only the samples after the first
    ``count`` need a look (usually one, still too recent). Sample ``count - 1`` is then the one
    ``mocap_read_stamped`` returns, as long as the reader calls at least once per ``MOCAP_SLOTS`` samples
    (``MocapParams`` keeps the latency below the ring's length, so a reader called every physics step does)."""
    n = int(buf[0, _HDR_COUNT])
    limit = t - params[M_LATENCY] + 1e-12
    k = max(count, n - MOCAP_SLOTS)
    while k < n and buf[1 + k % MOCAP_SLOTS, 0] <= limit:
        k += 1
    return k
