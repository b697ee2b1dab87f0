"""Position/velocity complementary filter (MATH_SPEC §8; corrected paper Eq. 23, derived in swarmgnc's
MATH_SPEC): IMU-rate prediction, GNSS and barometer corrections at their own rates, latency
compensation with a ring buffer, accelerometer-bias estimation, dead reckoning through a GNSS
dropout and re-acquisition after it.

Frames and units: world NED (m, m/s), accelerometer specific force in the body frame (m/s²), the
attitude ``q`` body→NED from the attitude filter (§7). Barometer input is an altitude in m (up);
``pressure_to_altitude`` converts a pressure.

Per IMU step (§8.2)::

    a_I = R̂ (a_m − b̂_a) + g u3;   p̂ ← p̂ + T v̂ + T²/2 a_I;   v̂ ← v̂ + T a_I

GNSS epoch (Variant A, position only; triple pole ``k_p = 3ω, k_v = 3ω², k_b = ω³`` per axis)::

    p̃ = p_meas − p̂(t_meas);  δp = T_m k_p∘p̃;  δv = T_m k_v∘p̃;  b̂_a −= T_m R̂ᵀ (k_b∘p̃)
    p̂ += δp + δv τ;  v̂ += δv              (τ = latency; p̂(t_meas) from the ring buffer)

Variant B (GNSS velocity): ``p̂ += T_m k_p p̃; v̂ += T_m k_v ṽ; b̂_a −= T_m R̂ᵀ (k_b ṽ)`` with the
B gains. The barometer corrects z only (Variant A, vertical gains) with ``z_meas = −(h − h0) + b_baro``;
GNSS altitude slowly estimates ``b_baro`` (``k_bb``). Gate: a fix whose horizontal innovation exceeds
``gate_sigma·σ`` is rejected; if fixes keep being rejected for ``reject_reset_time`` the filter
re-acquires. Dropout: no accepted fix for ``> 2 T_gnss`` sets ``degraded``; horizontal corrections
stop, the barometer's bias update keeps only its body-z component. Re-acquisition: if ``|p̃| < reacq_dist``
normal gains resume, else p̂ (and v̂ with GNSS velocity) is reset to the fix; the applied offset is in
``STATE.reset_dp`` and ``STATE.reset_count`` increments, so a controller can shift its reference.

Kernels::

    position_predict(state, params, q, acc, dt, hist) -> None
    position_gnss(state, params, q, p_meas, v_meas, has_vel, fix_ok) -> int
        0 accepted, 1 rejected (gate or quality), 2 re-acquired (reset); the latency is params[PARAMS.latency]
    position_baro(state, params, q, h_baro) -> None
    position_run(state, params, hist, kind, t, data, q, out) -> None
        a merged, time-sorted event list: kind 0 = IMU (data[0:3] = accel, dt = t − previous IMU
        time), 1 = GNSS (data[0:3] position, data[3:6] velocity or NaN, data[6] fix ok),
        2 = barometer (data[0] altitude); ``q`` (N, 4) attitude per row; ``out`` (N, 6) p, v.

State ``state`` (``STATE.size``): ``STATE.p`` 0:3, ``STATE.v`` 3:6, ``STATE.ba`` 6:9, ``STATE.bbaro`` 9, ``STATE.t`` 10 time s,
``STATE.t_gnss`` 11 time of the last accepted fix, ``STATE.degraded`` 12, ``STATE.reset_count`` 13,
``STATE.reset_dp`` 14:17, ``STATE.t_reject`` 17 time of the first of the current run of rejections (NaN none),
``STATE.h0`` 18 barometer reference altitude (NaN = take the first sample), ``STATE.z_baro`` 19 last corrected
baro z, ``STATE.have_baro`` 20, ``STATE.hist_head`` 21, ``STATE.hist_n`` 22, ``STATE.gnss_ever`` 23; the last innovations (for the readiness checks):
``STATE.innov_p`` 24:27 GNSS position, ``STATE.innov_v`` 27:30 GNSS velocity, ``STATE.innov_h`` 30 barometer;
``STATE.grounded`` 31: 1 while the vehicle rests on the ground (``position_ground``).

On the ground (``position_ground``, at the barometer's rate while the vehicle is known to be landed, PX4-like):
the height is the ground's. Entering, p̂_z is reset to the ground height and v̂_z to 0; then the barometer
is re-referenced to the ground (its offset low-passed so that it reads the ground, which averages its noise)
and the ground height is a height measurement with the vertical gains (which also learn the vertical
accelerometer bias of a still vehicle). GNSS altitude corrects neither the height nor the barometer offset
while grounded: the ground is the better reference. In flight GNSS altitude only slowly calibrates the
barometer offset (``k_bb``).
History ``hist`` (``hist_len``, 7): rows ``t, p(3), v(3)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarmgnc.core.errors import UserError
from swarmgnc.core.jit import njit
from swarmgnc.core.layout import Layout, pack
from swarmgnc.navigation.attitude import mat_t_vec, mat_vec, rot_tuple

G = 9.80665

PARAMS = Layout(
    "position_params",
    kp=3,  # 0:3 Variant A gains per axis (x, y from GNSS; z from the barometer, or GNSS without one)
    kv=3,
    kb=3,
    kp_b=3,  # 9:12 Variant B gains
    kv_b=3,
    kb_b=3,
    t_gnss=1,
    t_baro=1,
    latency=1,
    sigma_h=1,
    gate_sigma=1,
    reacq_dist=1,
    reject_reset_time=1,
    k_bb=1,
    use_baro=1,
    use_gnss_velocity=1,
    g=1,
    hist_len=1,
)

STATE = Layout(
    "position_state",
    p=3,
    v=3,
    ba=3,
    bbaro=1,
    t=1,
    t_gnss=1,
    degraded=1,
    reset_count=1,
    reset_dp=3,
    t_reject=1,
    h0=1,
    z_baro=1,
    have_baro=1,
    hist_head=1,
    hist_n=1,
    gnss_ever=1,
    innov_p=3,  # 3: the last GNSS position innovation p_meas − p̂(t_meas) (m, NED; NaN: none)
    innov_v=3,  # 3: the last GNSS velocity innovation (m/s; NaN without a velocity)
    innov_h=1,  # the last barometer innovation z_meas − ẑ (m)
    grounded=1,  # 1 while the vehicle rests on the ground: the ground, not GNSS, references the height
)


def triple_pole_gains(omega_c: float) -> tuple[float, float, float]:
    """Variant A gains (k_p, k_v, k_b) putting the error polynomial s³+k_p s²+k_v s+k_b at (s+ω_c)³."""
    return 3.0 * omega_c, 3.0 * omega_c ** 2, omega_c ** 3


def pressure_to_altitude(pressure, p0):
    """Barometric altitude (m) from pressure and reference pressure (same unit), MATH_SPEC §8.3."""
    return 44330.77 * (1.0 - (np.asarray(pressure, float) / p0) ** 0.190263)


@dataclass
class PositionFilterParams:
    """Gains (continuous time, multiplied by the measurement period) and options. Defaults §8.2:
    horizontal ω_c = 1 rad/s (GNSS 5 Hz), vertical ω_c = 1.5 rad/s (barometer 50 Hz).

    ``omega_h``/``omega_v`` rad/s set the Variant A triple-pole gains and the Variant B gains
    (``k_p = ω``, ``k_v = 2ω``, ``k_b = ω²``: critically damped (v, b) and a first-order p).
    ``t_gnss``/``t_baro`` s nominal periods; ``latency`` s of the GNSS; ``sigma_h`` m horizontal GNSS
    noise for the innovation gate ``gate_sigma`` σ; ``reacq_dist`` m; ``reject_reset_time`` s;
    ``k_bb`` s⁻¹ baro-offset rate; ``use_baro`` (z from the barometer; else from GNSS);
    ``use_gnss_velocity`` (Variant B when a fix carries velocity); ``hist_len`` ring-buffer rows.
    """

    omega_h: float = 1.0
    omega_v: float = 1.5
    t_gnss: float = 0.2
    t_baro: float = 0.02
    latency: float = 0.0
    sigma_h: float = 1.0
    gate_sigma: float = 5.0
    reacq_dist: float = 2.0
    reject_reset_time: float = 2.0
    k_bb: float = 0.01
    use_baro: bool = True
    use_gnss_velocity: bool = False
    g: float = G
    hist_len: int = 256

    def __post_init__(self):
        for name in ("omega_h", "omega_v", "t_gnss", "t_baro", "sigma_h", "gate_sigma", "reacq_dist",
                     "reject_reset_time", "g"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise UserError(f"{name}: must be a positive finite number, got {v!r}")
        for name in ("latency", "k_bb"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise UserError(f"{name}: must be >= 0, got {v!r}")
        if int(self.hist_len) < 2:
            raise UserError(f"hist_len: must be >= 2, got {self.hist_len!r}")
        kp, _, _ = triple_pole_gains(self.omega_h)
        if kp * self.t_gnss >= 1.0:
            raise UserError(f"omega_h: k_p·T_gnss = {kp * self.t_gnss:.2f} must be < 1 (MATH_SPEC §8.2)")
        kpv, _, _ = triple_pole_gains(self.omega_v)
        if self.use_baro and kpv * self.t_baro >= 1.0:
            raise UserError(f"omega_v: k_p·T_baro = {kpv * self.t_baro:.2f} must be < 1 (MATH_SPEC §8.2)")

    def to_array(self) -> np.ndarray:
        kph, kvh, kbh = triple_pole_gains(self.omega_h)
        kpv, kvv, kbv = triple_pole_gains(self.omega_v if self.use_baro else self.omega_h)
        w = self.omega_h
        return pack(PARAMS, self, kp=(kph, kph, kpv), kv=(kvh, kvh, kvv), kb=(kbh, kbh, kbv), kp_b=(w, w, w),
                    kv_b=(2.0 * w,) * 3, kb_b=(w * w,) * 3)


def new_state(p0=None, v0=None) -> np.ndarray:
    s = np.zeros(STATE.size)
    if p0 is not None:
        s[STATE.p:STATE.p + 3] = p0
    if v0 is not None:
        s[STATE.v:STATE.v + 3] = v0
    s[STATE.t_gnss] = -1e9
    s[STATE.t_reject] = np.nan
    s[STATE.h0] = np.nan
    s[STATE.innov_p:STATE.innov_h + 1] = np.nan
    return s


def new_history(params: PositionFilterParams) -> np.ndarray:
    return np.zeros((int(params.hist_len), 7))


@njit
def position_predict(state, params, q, acc, dt, hist):
    """IMU step: strapdown prediction with the attitude ``q`` (body→NED) and specific force ``acc``
    (3-vectors, arrays or tuples). No heap allocation."""
    a = mat_vec(rot_tuple(q), (acc[0] - state[STATE.ba], acc[1] - state[STATE.ba + 1], acc[2] - state[STATE.ba + 2]))
    aI = (a[0], a[1], a[2] + params[PARAMS.g])
    for i in range(3):
        state[STATE.p + i] += dt * state[STATE.v + i] + 0.5 * dt * dt * aI[i]
        state[STATE.v + i] += dt * aI[i]
    state[STATE.t] += dt
    # dropout: no accepted fix for more than two GNSS periods
    if state[STATE.gnss_ever] > 0.0 and state[STATE.t] - state[STATE.t_gnss] > 2.0 * params[PARAMS.t_gnss]:
        state[STATE.degraded] = 1.0
    # ring buffer of (t, p, v) for latency compensation
    L = hist.shape[0]
    h = int(state[STATE.hist_head])
    hist[h, 0] = state[STATE.t]
    for i in range(3):
        hist[h, 1 + i] = state[STATE.p + i]
        hist[h, 4 + i] = state[STATE.v + i]
    state[STATE.hist_head] = (h + 1) % L
    state[STATE.hist_n] = min(L, state[STATE.hist_n] + 1)


@njit
def _buffered(state, hist, t_meas):
    """(t, row) of the buffered state at or just before t_meas: ``hist[row]``, or row −1 for the current
    state (when none is older than it, the oldest buffered row)."""
    L = hist.shape[0]
    n = int(state[STATE.hist_n])
    h = int(state[STATE.hist_head])
    if t_meas >= state[STATE.t] or n == 0:
        return state[STATE.t], -1
    t_found = state[STATE.t]
    row = -1
    for k in range(1, n + 1):
        j = (h - k) % L
        if hist[j, 0] <= t_meas + 1e-9:
            return hist[j, 0], j
        t_found = hist[j, 0]
        row = j
    return t_found, row


@njit
def _shift_history(state, hist, t_from, dp, dv):
    """Apply a correction made at t_from to the buffered states after it (keeps later innovations honest)."""
    n = int(state[STATE.hist_n])
    h = int(state[STATE.hist_head])
    L = hist.shape[0]
    for k in range(1, n + 1):
        j = (h - k) % L
        if hist[j, 0] < t_from:
            break
        tau = hist[j, 0] - t_from
        for i in range(3):
            hist[j, 1 + i] += dp[i] + dv[i] * tau
            hist[j, 4 + i] += dv[i]


@njit
def _axis_correction(params, i, n_axes, variant_b, Tm, pt, vt):
    """(δp, δv, b̂_a correction) of one axis from its position and velocity innovations (0 if unused)."""
    if i >= n_axes:
        return 0.0, 0.0, 0.0
    if variant_b:
        return Tm * params[PARAMS.kp_b + i] * pt, Tm * params[PARAMS.kv_b + i] * vt, Tm * params[PARAMS.kb_b + i] * vt
    return Tm * params[PARAMS.kp + i] * pt, Tm * params[PARAMS.kv + i] * pt, Tm * params[PARAMS.kb + i] * pt


@njit
def position_gnss(state, params, q, p_meas, v_meas, has_vel, fix_ok, hist):
    """GNSS epoch: gate, latency-compensated correction, dropout and re-acquisition (§8.3)."""
    if not fix_ok:
        return 1
    tau = params[PARAMS.latency]
    t_meas = state[STATE.t] - tau
    t_b, row = _buffered(state, hist, t_meas)
    if row < 0:
        pb = (state[STATE.p], state[STATE.p + 1], state[STATE.p + 2])
        vb = (state[STATE.v], state[STATE.v + 1], state[STATE.v + 2])
    else:
        pb = (hist[row, 1], hist[row, 2], hist[row, 3])
        vb = (hist[row, 4], hist[row, 5], hist[row, 6])
    tau_eff = state[STATE.t] - t_b
    grounded = state[STATE.grounded] > 0.0
    use_z = params[PARAMS.use_baro] == 0.0 and not grounded
    pt = (p_meas[0] - pb[0], p_meas[1] - pb[1], p_meas[2] - pb[2])
    dh = math.sqrt(pt[0] * pt[0] + pt[1] * pt[1])
    for i in range(3):
        state[STATE.innov_p + i] = pt[i]
        state[STATE.innov_v + i] = v_meas[i] - vb[i] if has_vel else np.nan
    first = state[STATE.gnss_ever] == 0.0
    degraded = state[STATE.degraded] > 0.0
    reset = first
    if not first and not degraded and dh > params[PARAMS.gate_sigma] * params[PARAMS.sigma_h]:
        # outlier? reject, unless the rejections persist (then the estimate is what is wrong)
        if math.isnan(state[STATE.t_reject]):
            state[STATE.t_reject] = state[STATE.t]
        if state[STATE.t] - state[STATE.t_reject] < params[PARAMS.reject_reset_time]:
            return 1
        reset = True
    if degraded and dh >= params[PARAMS.reacq_dist]:
        reset = True
    state[STATE.t_reject] = np.nan
    if not use_z and state[STATE.have_baro] > 0.0 and not grounded:
        # GNSS altitude slowly calibrates the barometer offset (on the ground the ground references it)
        state[STATE.bbaro] += params[PARAMS.t_gnss] * params[PARAMS.k_bb] * (p_meas[2] - state[STATE.z_baro])
    n_axes = 3 if use_z else 2
    variant_b = has_vel and params[PARAMS.use_gnss_velocity] > 0.0
    if reset:
        for i in range(n_axes):
            dp = p_meas[i] + (state[STATE.v + i] * tau_eff) - state[STATE.p + i]
            state[STATE.p + i] += dp
            state[STATE.reset_dp + i] = dp
            if variant_b:
                state[STATE.v + i] = v_meas[i]
        if not first:
            state[STATE.reset_count] += 1.0
        state[STATE.hist_n] = 0.0  # the buffered states are from before the jump: forget them
        state[STATE.gnss_ever] = 1.0
        state[STATE.t_gnss] = state[STATE.t]
        state[STATE.degraded] = 0.0
        return 2
    Tm = params[PARAMS.t_gnss]
    cx = _axis_correction(params, 0, n_axes, variant_b, Tm, pt[0], v_meas[0] - vb[0])
    cy = _axis_correction(params, 1, n_axes, variant_b, Tm, pt[1], v_meas[1] - vb[1])
    cz = _axis_correction(params, 2, n_axes, variant_b, Tm, pt[2], v_meas[2] - vb[2])
    dp = (cx[0], cy[0], cz[0])
    dv = (cx[1], cy[1], cz[1])
    db = mat_t_vec(rot_tuple(q), (cx[2], cy[2], cz[2]))
    for i in range(3):
        state[STATE.p + i] += dp[i] + dv[i] * tau_eff
        state[STATE.v + i] += dv[i]
        state[STATE.ba + i] -= db[i]
    _shift_history(state, hist, t_b, dp, dv)
    state[STATE.gnss_ever] = 1.0
    state[STATE.t_gnss] = state[STATE.t]
    state[STATE.degraded] = 0.0
    return 0


@njit
def position_baro(state, params, q, h_baro):
    """Barometer epoch: altitude ``h_baro`` m (up) corrects the z channel (Variant A, vertical gains)."""
    if math.isnan(state[STATE.h0]):
        state[STATE.h0] = h_baro + state[STATE.p + 2]  # so the first reading agrees with the estimate
    z_meas = -(h_baro - state[STATE.h0]) + state[STATE.bbaro]
    state[STATE.z_baro] = z_meas
    state[STATE.have_baro] = 1.0
    if params[PARAMS.use_baro] == 0.0:
        return
    Tm = params[PARAMS.t_baro]
    pt = z_meas - state[STATE.p + 2]
    state[STATE.innov_h] = pt
    state[STATE.p + 2] += Tm * params[PARAMS.kp + 2] * pt
    state[STATE.v + 2] += Tm * params[PARAMS.kv + 2] * pt
    db = mat_t_vec(rot_tuple(q), (0.0, 0.0, Tm * params[PARAMS.kb + 2] * pt))
    if state[STATE.degraded] > 0.0:
        # dropout: freeze the horizontal (body x, y) bias components
        db = (0.0, 0.0, db[2])
    for i in range(3):
        state[STATE.ba + i] -= db[i]


@njit
def position_ground(state, params, q, h_baro, z_ground, k_ref, hist):
    """Barometer epoch while the vehicle rests on the ground at height ``z_ground`` (NED m): the ground is the
    height (module docstring). ``k_ref`` (0..1] is the barometer re-referencing gain per sample (T_baro / τ)."""
    if state[STATE.grounded] == 0.0:
        # touched down (or seeded on the ground): the height is the ground's, the vehicle is still vertically
        dz = z_ground - state[STATE.p + 2]
        dvz = -state[STATE.v + 2]
        state[STATE.p + 2] = z_ground
        state[STATE.v + 2] = 0.0
        n = int(state[STATE.hist_n])
        h = int(state[STATE.hist_head])
        L = hist.shape[0]
        for k in range(1, n + 1):
            j = (h - k) % L
            hist[j, 3] += dz
            hist[j, 6] += dvz
        state[STATE.grounded] = 1.0
    if math.isnan(state[STATE.h0]):
        state[STATE.h0] = h_baro + z_ground
    # re-reference the barometer to the ground: its offset low-passed towards what makes it read the ground
    z_raw = -(h_baro - state[STATE.h0]) + state[STATE.bbaro]
    state[STATE.bbaro] += k_ref * (z_ground - z_raw)
    z_meas = z_raw + k_ref * (z_ground - z_raw)
    state[STATE.z_baro] = z_meas
    state[STATE.have_baro] = 1.0
    state[STATE.innov_h] = z_meas - state[STATE.p + 2]
    # the ground as the height measurement (vertical gains; corrects v̂_z and the vertical b̂_a too)
    Tm = params[PARAMS.t_baro]
    pt = z_ground - state[STATE.p + 2]
    state[STATE.p + 2] += Tm * params[PARAMS.kp + 2] * pt
    state[STATE.v + 2] += Tm * params[PARAMS.kv + 2] * pt
    db = mat_t_vec(rot_tuple(q), (0.0, 0.0, Tm * params[PARAMS.kb + 2] * pt))
    for i in range(3):
        state[STATE.ba + i] -= db[i]


@njit
def position_run(state, params, hist, kind, t, data, q, out):
    """Run a merged, time-sorted event list (see the module docstring). ``out`` (N, 6): p, v."""
    t_prev = t[0]
    for k in range(kind.shape[0]):
        if kind[k] == 0:
            dt = t[k] - t_prev
            t_prev = t[k]
            position_predict(state, params, q[k], data[k, 0:3], dt, hist)
        elif kind[k] == 1:
            position_gnss(state, params, q[k], data[k, 0:3], data[k, 3:6], not math.isnan(data[k, 3]),
                          data[k, 6] > 0.5, hist)
        else:
            position_baro(state, params, q[k], data[k, 0])
        for i in range(6):
            out[k, i] = state[i]


class PositionFilter:
    """The position/velocity filter around the kernels.

    >>> f = PositionFilter(PositionFilterParams(latency=0.1))
    >>> f.predict(q, acc, dt)                 # every IMU sample (q from the attitude filter)
    >>> f.gnss(q, p_ned, v_ned=None)          # at a fix; f.baro(q, altitude) at a baro sample
    >>> f.p, f.v, f.accel_bias, f.degraded
    """

    def __init__(self, params: PositionFilterParams | None = None, p0=None, v0=None):
        self.params = params if params is not None else PositionFilterParams()
        self._p = self.params.to_array()
        self.state = new_state(p0, v0)
        self.hist = new_history(self.params)

    def predict(self, q, acc, dt: float) -> None:
        position_predict(self.state, self._p, np.asarray(q, float), np.asarray(acc, float), float(dt), self.hist)

    def gnss(self, q, p_ned, v_ned=None, fix_ok: bool = True) -> int:
        has_vel = v_ned is not None
        v = np.zeros(3) if v_ned is None else np.asarray(v_ned, float)
        return int(position_gnss(self.state, self._p, np.asarray(q, float), np.asarray(p_ned, float), v,
                                 has_vel, bool(fix_ok), self.hist))

    def baro(self, q, altitude_m: float) -> None:
        position_baro(self.state, self._p, np.asarray(q, float), float(altitude_m))

    @property
    def p(self):
        return self.state[STATE.p:STATE.p + 3].copy()

    @property
    def v(self):
        return self.state[STATE.v:STATE.v + 3].copy()

    @property
    def accel_bias(self):
        return self.state[STATE.ba:STATE.ba + 3].copy()

    @property
    def degraded(self) -> bool:
        return bool(self.state[STATE.degraded])

    @property
    def reset_count(self) -> int:
        return int(self.state[STATE.reset_count])
