"""GNSS receiver: local NED position and velocity fixes with latency, slowly varying error, dropouts
and outliers (MATH_SPEC §1.5, §8.3).

At each epoch (every 1/rate s) the receiver forms, from the truth at that instant t_meas,

    p_m = p + e_gm + n_p    (+ an outlier jump with a small probability)
    v_m = v + n_v

and delivers it ``latency`` seconds later (a FIFO of pending fixes, rounded to whole physics steps).
``e_gm`` is a first-order Gauss–Markov error per axis (std σ_gm, correlation time τ): the slow
wander of an autonomous fix that a filter cannot remove. Fixes are lost (fix type 0, position and
velocity NaN, zero satellites) while t_meas is inside a scheduled window [t_start, t_end) or the true
position is inside a dropout box (axis-aligned, NED): a bridge, trees, an urban canyon.

Default values (u-blox M8N / M9N class receiver, open sky):
  * 5 Hz navigation rate (M8N: 5 Hz with two constellations, up to 10 Hz with one).
  * latency 0.11 s: the default of PX4's ``EKF2_GPS_DELAY`` (MATH_SPEC §0.3: 0.1–0.2 s).
  * white position noise 0.2 m horizontal, 0.4 m vertical (1σ per axis); Gauss–Markov error
    0.4 m / 0.8 m with τ = 120 s. The datasheets' 2.5 m (M8N) and 1.5 m (M9N) CEP are 24-hour
    figures; over a few minutes the slowly varying part dominates, which is what this models.
  * velocity noise 0.05 m/s horizontal, 0.08 m/s vertical (M8N speed accuracy 0.05 m/s).
  * outliers: probability 0.002 per epoch (one every ~100 s at 5 Hz), 3-D jump of 10 m (1σ per axis).
  * reported quality while fixed: 12 satellites, HDOP 0.8.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from swarmgnc.core.errors import UserError
from swarmgnc.core.jit import njit
from swarmgnc.core.rng import make_stream, normal, uniform
from swarmgnc.sensors.imu import check_vector, sample_decimation, validate_fields

MAX_WINDOWS = 16
MAX_REGIONS = 16
QUEUE_SLOTS = 16  # pending fixes in the latency FIFO

FIX_NONE = 0.0
FIX_3D = 3.0

# ---- parameter array layout ---------------------------------------------------------------------
P_RATE = 0
P_LATENCY = 1  # s
P_POS_NOISE_H = 2  # m
P_POS_NOISE_V = 3
P_GM_SIGMA_H = 4  # m
P_GM_SIGMA_V = 5
P_GM_TAU = 6  # s
P_VEL_NOISE_H = 7  # m/s
P_VEL_NOISE_V = 8
P_OUTLIER_PROB = 9
P_OUTLIER_SIGMA = 10  # m
P_N_SAT = 11
P_HDOP = 12
P_N_WINDOWS = 13
P_WINDOWS = 14  # MAX_WINDOWS x (t_start, t_end)
P_N_REGIONS = P_WINDOWS + 2 * MAX_WINDOWS
P_REGIONS = P_N_REGIONS + 1  # MAX_REGIONS x (x_min, x_max, y_min, y_max, z_min, z_max)
N_PARAMS = P_REGIONS + 6 * MAX_REGIONS

# ---- state array layout -------------------------------------------------------------------------
S_DECIM = 0
S_LATENCY_STEPS = 1
S_GM = 2  # 3: Gauss–Markov error (m, NED)
S_HEAD = 5  # index of the oldest pending fix
S_COUNT = 6  # number of pending fixes
S_N_OUTLIERS = 7  # outliers produced so far (simulator truth, for tests)
S_QUEUE = 8
SLOT_SIZE = 9  # deliver_step, t_meas, fix, p (3), v (3)
N_STATE = S_QUEUE + QUEUE_SLOTS * SLOT_SIZE

# ---- output array layout ------------------------------------------------------------------------
OUT_NEW = 0  # 1 on the step a fix message arrives (also for a "no fix" message)
OUT_T = 1  # t_meas: the instant the fix refers to (s); arrival time is t_meas + latency
OUT_FIX = 2  # 3 = 3-D fix, 0 = no fix
OUT_POS = 3  # 3: NED position (m), NaN without a fix
OUT_VEL = 6  # 3: NED velocity (m/s), NaN without a fix
OUT_N_SAT = 9
OUT_HDOP = 10
N_OUT = 11


@dataclass
class GnssParams:
    """GNSS parameters (SI; defaults: u-blox M8/M9-class receiver, see the module docstring).

    ``dropout_windows``: list of (t_start, t_end) in s; ``dropout_regions``: list of NED boxes
    (x_min, x_max, y_min, y_max, z_min, z_max) in m."""

    rate_hz: float = 5.0
    latency_s: float = 0.11
    pos_noise_h: float = 0.2
    pos_noise_v: float = 0.4
    gm_sigma_h: float = 0.4
    gm_sigma_v: float = 0.8
    gm_tau_s: float = 120.0
    vel_noise_h: float = 0.05
    vel_noise_v: float = 0.08
    outlier_probability: float = 0.002
    outlier_sigma: float = 10.0
    n_sat: float = 12.0
    hdop: float = 0.8
    dropout_windows: list = field(default_factory=list)
    dropout_regions: list = field(default_factory=list)

    def __post_init__(self):
        validate_fields(
            self,
            "gnss",
            zero_ok=(
                "latency_s",
                "pos_noise_h",
                "pos_noise_v",
                "gm_sigma_h",
                "gm_sigma_v",
                "vel_noise_h",
                "vel_noise_v",
                "outlier_probability",
                "outlier_sigma",
            ),
        )
        if self.outlier_probability > 1.0:
            raise UserError(f"gnss.outlier_probability: must be in [0, 1], got {self.outlier_probability}")
        windows = [check_vector("gnss.dropout_windows", w, 2) for w in self.dropout_windows]
        for w in windows:
            if not w[0] < w[1]:
                raise UserError(f"gnss.dropout_windows: need t_start < t_end, got {w}")
        if len(windows) > MAX_WINDOWS:
            raise UserError(f"gnss.dropout_windows: at most {MAX_WINDOWS}, got {len(windows)}")
        regions = [check_vector("gnss.dropout_regions", b, 6) for b in self.dropout_regions]
        for b in regions:
            if not (b[0] < b[1] and b[2] < b[3] and b[4] < b[5]):
                raise UserError(f"gnss.dropout_regions: need min < max on each axis, got {b}")
        if len(regions) > MAX_REGIONS:
            raise UserError(f"gnss.dropout_regions: at most {MAX_REGIONS}, got {len(regions)}")
        self.dropout_windows = windows
        self.dropout_regions = regions

    def to_array(self) -> np.ndarray:
        a = np.zeros(N_PARAMS)
        a[P_RATE] = self.rate_hz
        a[P_LATENCY] = self.latency_s
        a[P_POS_NOISE_H] = self.pos_noise_h
        a[P_POS_NOISE_V] = self.pos_noise_v
        a[P_GM_SIGMA_H] = self.gm_sigma_h
        a[P_GM_SIGMA_V] = self.gm_sigma_v
        a[P_GM_TAU] = self.gm_tau_s
        a[P_VEL_NOISE_H] = self.vel_noise_h
        a[P_VEL_NOISE_V] = self.vel_noise_v
        a[P_OUTLIER_PROB] = self.outlier_probability
        a[P_OUTLIER_SIGMA] = self.outlier_sigma
        a[P_N_SAT] = self.n_sat
        a[P_HDOP] = self.hdop
        a[P_N_WINDOWS] = len(self.dropout_windows)
        for k, w in enumerate(self.dropout_windows):
            a[P_WINDOWS + 2 * k : P_WINDOWS + 2 * k + 2] = w
        a[P_N_REGIONS] = len(self.dropout_regions)
        for k, b in enumerate(self.dropout_regions):
            a[P_REGIONS + 6 * k : P_REGIONS + 6 * k + 6] = b
        return a


@njit
def _axis_sigma(prm, axis, horizontal_index, vertical_index):
    return prm[vertical_index] if axis == 2 else prm[horizontal_index]


@njit
def gnss_init(prm, state, rng, decimation, latency_steps):
    """Fill ``state``; the Gauss–Markov error starts from its stationary distribution."""
    state[S_DECIM] = decimation
    state[S_LATENCY_STEPS] = latency_steps
    for i in range(3):
        state[S_GM + i] = _axis_sigma(prm, i, P_GM_SIGMA_H, P_GM_SIGMA_V) * normal(rng)
    state[S_HEAD] = 0.0
    state[S_COUNT] = 0.0
    state[S_N_OUTLIERS] = 0.0


@njit
def gnss_in_dropout(prm, t, p):
    """True if a fix taken at time ``t`` (s) at NED position ``p`` (m) is lost."""
    for k in range(int(prm[P_N_WINDOWS])):
        if prm[P_WINDOWS + 2 * k] <= t < prm[P_WINDOWS + 2 * k + 1]:
            return True
    for k in range(int(prm[P_N_REGIONS])):
        base = P_REGIONS + 6 * k
        inside = True
        for axis in range(3):
            if p[axis] < prm[base + 2 * axis] or p[axis] > prm[base + 2 * axis + 1]:
                inside = False
        if inside:
            return True
    return False


@njit
def _take_fix(prm, state, rng, step, t, p, v):
    """Form a fix from the truth now and append it to the latency FIFO."""
    period = 1.0 / prm[P_RATE]
    phi = np.exp(-period / prm[P_GM_TAU])
    drive = np.sqrt(1.0 - phi * phi)
    for i in range(3):
        state[S_GM + i] = phi * state[S_GM + i] + drive * _axis_sigma(prm, i, P_GM_SIGMA_H, P_GM_SIGMA_V) * normal(rng)
    count = int(state[S_COUNT])
    slot = (int(state[S_HEAD]) + count) % QUEUE_SLOTS
    base = S_QUEUE + slot * SLOT_SIZE
    state[base] = step + state[S_LATENCY_STEPS]
    state[base + 1] = t
    if gnss_in_dropout(prm, t, p):
        state[base + 2] = FIX_NONE
        for i in range(3):
            state[base + 3 + i] = np.nan
            state[base + 6 + i] = np.nan
    else:
        state[base + 2] = FIX_3D
        outlier = uniform(rng) < prm[P_OUTLIER_PROB]
        if outlier:
            state[S_N_OUTLIERS] += 1.0
        for i in range(3):
            e = state[S_GM + i] + _axis_sigma(prm, i, P_POS_NOISE_H, P_POS_NOISE_V) * normal(rng)
            if outlier:
                e += prm[P_OUTLIER_SIGMA] * normal(rng)
            state[base + 3 + i] = p[i] + e
            state[base + 6 + i] = v[i] + _axis_sigma(prm, i, P_VEL_NOISE_H, P_VEL_NOISE_V) * normal(rng)
    if count < QUEUE_SLOTS:
        state[S_COUNT] = count + 1
    else:  # cannot happen with a validated latency; drop the oldest rather than corrupt memory
        state[S_HEAD] = (int(state[S_HEAD]) + 1) % QUEUE_SLOTS


@njit
def gnss_step(prm, state, rng, step, t, p, v, out):
    """Called every physics step with the true NED position ``p`` (m) and velocity ``v`` (m/s).
    Takes a fix when due and, when a pending fix's latency has elapsed, writes it to ``out`` with
    out[OUT_NEW] = 1 (otherwise out[OUT_NEW] = 0 and the last message stays)."""
    if step % int(state[S_DECIM]) == 0:
        _take_fix(prm, state, rng, step, t, p, v)
    out[OUT_NEW] = 0.0
    if state[S_COUNT] > 0.5:
        head = int(state[S_HEAD])
        base = S_QUEUE + head * SLOT_SIZE
        if state[base] <= step:
            fix = state[base + 2]
            out[OUT_T] = state[base + 1]
            out[OUT_FIX] = fix
            for i in range(3):
                out[OUT_POS + i] = state[base + 3 + i]
                out[OUT_VEL + i] = state[base + 6 + i]
            if fix > 0.5:
                out[OUT_N_SAT] = prm[P_N_SAT]
                out[OUT_HDOP] = prm[P_HDOP]
            else:
                out[OUT_N_SAT] = 0.0
                out[OUT_HDOP] = np.nan
            out[OUT_NEW] = 1.0
            state[S_HEAD] = (head + 1) % QUEUE_SLOTS
            state[S_COUNT] -= 1.0


@njit
def gnss_next_event(state, step):
    """The first step after ``step`` at which ``gnss_step`` takes a fix or delivers one (a caller may
    skip the calls before it, setting out[OUT_NEW] = 0 itself)."""
    decim = int(state[S_DECIM])
    nxt = float(step - step % decim + decim)
    if state[S_COUNT] > 0.5:
        nxt = min(nxt, state[S_QUEUE + int(state[S_HEAD]) * SLOT_SIZE])
    return nxt


def latency_steps(latency_s: float, physics_rate_hz: float) -> int:
    """The latency rounded to whole physics steps."""
    return int(round(latency_s * physics_rate_hz))


class Gnss:
    """A seeded GNSS receiver (Python holder of parameters, state, RNG stream, output)."""

    def __init__(self, params: GnssParams, physics_rate_hz: float, seed: int = 0, name: str = "gnss"):
        self.params = params
        self.decimation = sample_decimation(params.rate_hz, physics_rate_hz, "gnss.rate_hz")
        self.latency_steps = latency_steps(params.latency_s, physics_rate_hz)
        if self.latency_steps // self.decimation + 2 > QUEUE_SLOTS:
            raise UserError(
                f"gnss.latency_s: {params.latency_s:g} s is more than {QUEUE_SLOTS - 2} fix periods"
            )
        self.prm = params.to_array()
        self.state = np.zeros(N_STATE)
        self.rng = make_stream(seed, name)
        self.out = np.zeros(N_OUT)
        gnss_init(self.prm, self.state, self.rng, float(self.decimation), float(self.latency_steps))

    def step(self, step: int, t: float, p, v) -> bool:
        gnss_step(self.prm, self.state, self.rng, step, t, np.asarray(p, float), np.asarray(v, float), self.out)
        return self.out[OUT_NEW] > 0.5

    @property
    def fix_ok(self) -> bool:
        return self.out[OUT_FIX] > 2.5

    @property
    def position(self) -> np.ndarray:
        return self.out[OUT_POS : OUT_POS + 3].copy()

    @property
    def velocity(self) -> np.ndarray:
        return self.out[OUT_VEL : OUT_VEL + 3].copy()

    @property
    def gauss_markov_error(self) -> np.ndarray:
        """The current slowly varying error (m, NED) — simulator truth, for tests and plots only."""
        return self.state[S_GM : S_GM + 3].copy()

    @property
    def n_outliers(self) -> int:
        return int(self.state[S_N_OUTLIERS])

