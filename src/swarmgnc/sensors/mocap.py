"""Motion capture: pose samples at the system's frame rate, with noise and latency.

Indoor systems (Vicon/OptiTrack class, as in the paper's indoor tests) deliver position and attitude at
100–120 Hz with about 1 mm / 0.2° noise and about 10 ms of latency. The buffer keeps the recent samples
so that a reader at time t gets the newest sample taken at or before ``t - latency``.

Kernel API (all arrays float64):
- ``new_buffer(params) -> buf``: an (MOCAP_SLOTS + 1, SAMPLE.size) array; row 0 is the ``HEADER``
  (samples taken, next sample time), rows 1.. a ring of ``SAMPLE``s (t, p, q).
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
from swarmgnc.core.layout import WXYZ, XYZ, Layout, pack
from swarmgnc.core.rotations import quat_exp_tuple, quat_mul_tuple

PARAMS = Layout("mocap_params", rate_hz=1, position_sigma_m=1, attitude_sigma=1, latency_s=1)  # σ_att in rad

MOCAP_SLOTS = 64
# the buffer: a header row, then a ring of samples (both rows SAMPLE.size wide)
SAMPLE = Layout("mocap_sample", t=1, p=XYZ, q=WXYZ)
HEADER = Layout("mocap_header", n_taken=1, next_t=1, unused=SAMPLE.size - 2)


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
        return pack(PARAMS, self, attitude_sigma=np.deg2rad(self.attitude_sigma_deg))

    def as_dict(self) -> dict:
        return asdict(self)


def new_buffer(params: MocapParams | None = None) -> np.ndarray:
    buf = np.zeros((MOCAP_SLOTS + 1, SAMPLE.size))
    buf[0, HEADER.next_t] = 0.0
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
    if t + 1e-12 < buf[0, HEADER.next_t]:
        return
    n = int(buf[0, HEADER.n_taken])
    row = 1 + n % MOCAP_SLOTS
    buf[row, SAMPLE.t] = t
    sp = params[PARAMS.position_sigma_m]
    for i in range(3):
        buf[row, SAMPLE.p + i] = p[i] + sp * rng.normal(stream)
    _perturb_attitude(q, params[PARAMS.attitude_sigma], stream, buf[row, SAMPLE.q:SAMPLE.q + 4])
    buf[0, HEADER.n_taken] = n + 1
    # next epoch on the fixed frame grid, robust to callers stepping in uneven increments
    period = 1.0 / params[PARAMS.rate_hz]
    nxt = buf[0, HEADER.next_t] + period
    while nxt <= t + 1e-12:
        nxt += period
    buf[0, HEADER.next_t] = nxt


@njit
def mocap_sample_due(t, buf):
    """Whether ``mocap_update`` at time t would take a sample (a check small enough for the compiler to inline,
    where a call of ``mocap_update_state`` that finds nothing due costs more than the check)."""
    return not t + 1e-12 < buf[0, HEADER.next_t]


@njit
def mocap_update_state(t, x, params, buf, stream):
    """``mocap_update`` of the plant state x (p = x[0:3], q = x[6:10]), read in place: the fast loop calls
    it every physics step, mostly to find that no sample is due."""
    if t + 1e-12 < buf[0, HEADER.next_t]:
        return
    mocap_update(t, (x[0], x[1], x[2]), (x[6], x[7], x[8], x[9]), params, buf, stream)


@njit
def mocap_read(t, params, buf, out_p, out_q):
    """Write into out_p/out_q the newest sample taken at or before t - latency; False if none yet."""
    return mocap_read_stamped(t, params, buf, out_p, out_q) >= 0.0


@njit
def mocap_read_stamped(t, params, buf, out_p, out_q):
    """Like ``mocap_read``, returning the time stamp of the sample written (−1.0 if none yet)."""
    n = int(buf[0, HEADER.n_taken])
    limit = t - params[PARAMS.latency_s] + 1e-12
    k = n - 1
    lowest = max(0, n - MOCAP_SLOTS)
    while k >= lowest:
        row = 1 + k % MOCAP_SLOTS
        if buf[row, SAMPLE.t] <= limit:
            for i in range(3):
                out_p[i] = buf[row, SAMPLE.p + i]
            for i in range(4):
                out_q[i] = buf[row, SAMPLE.q + i]
            return buf[row, SAMPLE.t]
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
    n = int(buf[0, HEADER.n_taken])
    limit = t - params[PARAMS.latency_s] + 1e-12
    k = max(count, n - MOCAP_SLOTS)
    while k < n and buf[1 + k % MOCAP_SLOTS, SAMPLE.t] <= limit:
        k += 1
    return k
