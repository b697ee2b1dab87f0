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
from swarmgnc.core.layout import XYZ, Layout, pack
from swarmgnc.core.rng import make_stream, normal, uniform
from swarmgnc.sensors.imu import check_vector, sample_decimation, validate_fields

MAX_WINDOWS = 16
MAX_REGIONS = 16
QUEUE_SLOTS = 16  # pending fixes in the latency FIFO

FIX_NONE = 0.0
FIX_3D = 3.0

PARAMS = Layout(
    "gnss_params",
    rate_hz=1,
    latency_s=1,  # s
    pos_noise_h=1,  # m
    pos_noise_v=1,
    gm_sigma_h=1,  # m
    gm_sigma_v=1,
    gm_tau_s=1,  # s
    vel_noise_h=1,  # m/s
    vel_noise_v=1,
    outlier_probability=1,
    outlier_sigma=1,  # m
    n_sat=1,
    hdop=1,
    n_windows=1,
    windows=2 * MAX_WINDOWS,  # MAX_WINDOWS x (t_start, t_end)
    n_regions=1,
    regions=6 * MAX_REGIONS,  # MAX_REGIONS x (x_min, x_max, y_min, y_max, z_min, z_max)
)

# one pending fix in the latency FIFO
SLOT = Layout("gnss_slot", deliver_step=1, t_meas=1, fix=1, p=XYZ, v=XYZ)

STATE = Layout(
    "gnss_state",
    decim=1,
    latency_steps=1,
    gm=XYZ,  # Gauss–Markov error (m, NED)
    head=1,  # index of the oldest pending fix
    pending=1,  # number of pending fixes
    n_outliers=1,  # outliers produced so far (simulator truth, for tests)
    queue=QUEUE_SLOTS * SLOT.size,
)

OUT = Layout(
    "gnss_out",
    new=1,  # 1 on the step a fix message arrives (also for a "no fix" message)
    t=1,  # t_meas: the instant the fix refers to (s); arrival time is t_meas + latency
    fix=1,  # 3 = 3-D fix, 0 = no fix
    pos=XYZ,  # NED position (m), NaN without a fix
    vel=XYZ,  # NED velocity (m/s), NaN without a fix
    n_sat=1,
    hdop=1,
)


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
        windows = np.zeros((MAX_WINDOWS, 2))
        windows[: len(self.dropout_windows)] = np.reshape(self.dropout_windows, (-1, 2))
        regions = np.zeros((MAX_REGIONS, 6))
        regions[: len(self.dropout_regions)] = np.reshape(self.dropout_regions, (-1, 6))
        return pack(PARAMS, self, n_windows=len(self.dropout_windows), windows=windows,
                    n_regions=len(self.dropout_regions), regions=regions)


@njit
def _axis_sigma(prm, axis, horizontal_index, vertical_index):
    return prm[vertical_index] if axis == 2 else prm[horizontal_index]


@njit
def gnss_init(prm, state, rng, decimation, latency_steps):
    """Fill ``state``; the Gauss–Markov error starts from its stationary distribution."""
    state[STATE.decim] = decimation
    state[STATE.latency_steps] = latency_steps
    for i in range(3):
        state[STATE.gm + i] = _axis_sigma(prm, i, PARAMS.gm_sigma_h, PARAMS.gm_sigma_v) * normal(rng)
    state[STATE.head] = 0.0
    state[STATE.pending] = 0.0
    state[STATE.n_outliers] = 0.0


@njit
def gnss_in_dropout(prm, t, p):
    """True if a fix taken at time ``t`` (s) at NED position ``p`` (m) is lost."""
    for k in range(int(prm[PARAMS.n_windows])):
        if prm[PARAMS.windows + 2 * k] <= t < prm[PARAMS.windows + 2 * k + 1]:
            return True
    for k in range(int(prm[PARAMS.n_regions])):
        base = PARAMS.regions + 6 * k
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
    period = 1.0 / prm[PARAMS.rate_hz]
    phi = np.exp(-period / prm[PARAMS.gm_tau_s])
    drive = np.sqrt(1.0 - phi * phi)
    for i in range(3):
        state[STATE.gm + i] = phi * state[STATE.gm + i] + drive * _axis_sigma(prm, i, PARAMS.gm_sigma_h, PARAMS.gm_sigma_v) * normal(rng)
    count = int(state[STATE.pending])
    slot = (int(state[STATE.head]) + count) % QUEUE_SLOTS
    base = STATE.queue + slot * SLOT.size
    state[base + SLOT.deliver_step] = step + state[STATE.latency_steps]
    state[base + SLOT.t_meas] = t
    if gnss_in_dropout(prm, t, p):
        state[base + SLOT.fix] = FIX_NONE
        for i in range(3):
            state[base + SLOT.p + i] = np.nan
            state[base + SLOT.v + i] = np.nan
    else:
        state[base + SLOT.fix] = FIX_3D
        outlier = uniform(rng) < prm[PARAMS.outlier_probability]
        if outlier:
            state[STATE.n_outliers] += 1.0
        for i in range(3):
            e = state[STATE.gm + i] + _axis_sigma(prm, i, PARAMS.pos_noise_h, PARAMS.pos_noise_v) * normal(rng)
            if outlier:
                e += prm[PARAMS.outlier_sigma] * normal(rng)
            state[base + SLOT.p + i] = p[i] + e
            state[base + SLOT.v + i] = v[i] + _axis_sigma(prm, i, PARAMS.vel_noise_h, PARAMS.vel_noise_v) * normal(rng)
    if count < QUEUE_SLOTS:
        state[STATE.pending] = count + 1
    else:  # cannot happen with a validated latency; drop the oldest rather than corrupt memory
        state[STATE.head] = (int(state[STATE.head]) + 1) % QUEUE_SLOTS


@njit
def gnss_step(prm, state, rng, step, t, p, v, out):
    """Called every physics step with the true NED position ``p`` (m) and velocity ``v`` (m/s).
    Takes a fix when due and, when a pending fix's latency has elapsed, writes it to ``out`` with
    out[OUT.new] = 1 (otherwise out[OUT.new] = 0 and the last message stays)."""
    if step % int(state[STATE.decim]) == 0:
        _take_fix(prm, state, rng, step, t, p, v)
    out[OUT.new] = 0.0
    if state[STATE.pending] > 0.5:
        head = int(state[STATE.head])
        base = STATE.queue + head * SLOT.size
        if state[base + SLOT.deliver_step] <= step:
            fix = state[base + SLOT.fix]
            out[OUT.t] = state[base + SLOT.t_meas]
            out[OUT.fix] = fix
            for i in range(3):
                out[OUT.pos + i] = state[base + SLOT.p + i]
                out[OUT.vel + i] = state[base + SLOT.v + i]
            if fix > 0.5:
                out[OUT.n_sat] = prm[PARAMS.n_sat]
                out[OUT.hdop] = prm[PARAMS.hdop]
            else:
                out[OUT.n_sat] = 0.0
                out[OUT.hdop] = np.nan
            out[OUT.new] = 1.0
            state[STATE.head] = (head + 1) % QUEUE_SLOTS
            state[STATE.pending] -= 1.0


@njit
def gnss_next_event(state, step):
    """The first step after ``step`` at which ``gnss_step`` takes a fix or delivers one (a caller may
    skip the calls before it, setting out[OUT.new] = 0 itself)."""
    decim = int(state[STATE.decim])
    nxt = float(step - step % decim + decim)
    if state[STATE.pending] > 0.5:
        nxt = min(nxt, state[STATE.queue + int(state[STATE.head]) * SLOT.size])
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
        self.state = np.zeros(STATE.size)
        self.rng = make_stream(seed, name)
        self.out = np.zeros(OUT.size)
        gnss_init(self.prm, self.state, self.rng, float(self.decimation), float(self.latency_steps))

    def step(self, step: int, t: float, p, v) -> bool:
        gnss_step(self.prm, self.state, self.rng, step, t, np.asarray(p, float), np.asarray(v, float), self.out)
        return self.out[OUT.new] > 0.5

    @property
    def fix_ok(self) -> bool:
        return self.out[OUT.fix] > 2.5

    @property
    def position(self) -> np.ndarray:
        return self.out[OUT.pos : OUT.pos + 3].copy()

    @property
    def velocity(self) -> np.ndarray:
        return self.out[OUT.vel : OUT.vel + 3].copy()

    @property
    def gauss_markov_error(self) -> np.ndarray:
        """The current slowly varying error (m, NED) — simulator truth, for tests and plots only."""
        return self.state[STATE.gm : STATE.gm + 3].copy()

    @property
    def n_outliers(self) -> int:
        return int(self.state[STATE.n_outliers])

