"""The ``navigation: estimated`` state source: sensors and navigation filters run inside the fast loop.

Called once per physics step with the TRUE plant signals, a kernel here samples the simulated sensors
(``swarmgnc.sensors``) when they are due, runs the navigation filters on their samples only, and writes
the estimated state that the onboard controller uses. Nothing but sensor samples reaches the filters.

Quadrotor (``quad_estimate_step``): IMU, magnetometer, GNSS and barometer.
  * every IMU sample: attitude filter (MATH_SPEC §7, ``navigation.attitude``), then the strapdown
    prediction of the position/velocity filter (§8.2, ``navigation.position``);
  * every GNSS fix: latency-compensated correction (§8.3), every barometer sample: z correction;
  * ω̂ = gyro − b̂ (the attitude filter's bias), at the IMU rate.
  * Initialisation: the attitude filter averages its first samples (the vehicle starts at rest); the
    position filter starts at the first valid GNSS fix, with p̂ = fix + v_fix·latency and v̂ = v_fix;
    the barometer is referenced to that altitude. ``valid`` is 0 until both are done.
  * ``degraded`` is the position filter's dropout flag: no accepted fix for more than 2 T_gnss.

  GNSS-aided tilt reference (derived in swarmgnc's MATH_SPEC sense of §7.2's "subtract the
  GNSS-derived acceleration"; not the cited paper's law): in sustained accelerated flight the
  accelerometer does not point along gravity, and §7.2's gate then removes the tilt correction
  altogether. Instead, over a baseline of ~1 s between two fixes j, k (at their measurement times,
  so the latency cancels) the velocity change seen by the GNSS, F_G = v_k − v_j − g u3 Δt, is compared
  with the integral of the specific force rotated by the estimated attitude, F_I = ∫ R̂ (a_m − b̂_a) dt.
  A small world-frame attitude error δ (R̂ = exp(δ×) R) makes F_I = F_G + δ × F_G, so
  δ ≈ (F_G × F_I)/(|F_G||F_I|). Until the next fix the attitude filter is fed the accelerometer vector
  that carries exactly that error, ``g R̂ᵀ normalise(−u3 − δ × u3)``, so its own §7.3 correction
  k_a (v_a × v̂_a) = −R̂ᵀ δ⊥ removes it. Without recent fixes (indoors, dropout) the raw accelerometer
  goes to the filter, with its norm gate.

Ground robot (``ground_estimate_step``): see the ground section below.

Array conventions: parameters ``prm`` and state ``st`` are flat float64 arrays packing the sensors' and
filters' own arrays at the offsets ``QP_*`` / ``QS_*``; ``hist`` is the position filter's ring buffer;
``streams`` is a (4, 4) uint64 array with one random stream per sensor (rows ``RNG_IMU``, …);
``out`` (``N_EST``) holds the estimate, indices ``E_*``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from swarmgnc.core.errors import UserError
from swarmgnc.core.jit import njit
from swarmgnc.core.rng import make_stream
from swarmgnc.core.rotations import cross, quat_to_rot
from swarmgnc.navigation import attitude as att
from swarmgnc.navigation import position as pos
from swarmgnc.sensors import barometer as baro
from swarmgnc.sensors import gnss
from swarmgnc.sensors import imu
from swarmgnc.sensors import magnetometer as mag
from swarmgnc.sensors.imu import GRAVITY, sample_decimation

# ---- random streams ----------------------------------------------------------------------------
RNG_IMU = 0
RNG_MAG = 1
RNG_GNSS = 2
RNG_BARO = 3
N_STREAMS = 4

# ---- estimate (out) layout -----------------------------------------------------------------------
E_P = 0  # p̂ (3), NED m
E_V = 3  # v̂ (3), NED m/s
E_Q = 6  # q̂ (4), body→NED
E_W = 10  # ω̂ (3), body rad/s, bias-corrected gyro
E_VALID = 13  # 1 once attitude and position are initialised
E_DEGRADED = 14  # 1 during a GNSS dropout (dead reckoning)
E_T_SINCE_FIX = 15  # s since the last accepted fix
E_GYRO_BIAS = 16  # b̂_g (3)
E_ACC_BIAS = 19  # b̂_a (3), body
E_RESET_COUNT = 22  # re-acquisition resets so far (a controller may shift its reference)
E_RESET_DP = 23  # the last reset's position offset (3)
E_TILT_AIDED = 26  # 1 while the GNSS-aided tilt reference feeds the attitude filter
N_EST = 27

# ---- quadrotor parameter packing ------------------------------------------------------------
QP_IMU = 0
QP_MAG = QP_IMU + imu.N_PARAMS
QP_GNSS = QP_MAG + mag.N_PARAMS
QP_BARO = QP_GNSS + gnss.N_PARAMS
QP_ATT = QP_BARO + baro.N_PARAMS
QP_POS = QP_ATT + att.N_PARAMS
QP_EST = QP_POS + pos.N_PARAMS
# the estimator's own parameters, relative to QP_EST
EP_IMU_DT = 0  # s
EP_IMU_DECIM = 1
EP_GNSS_DECIM = 2
EP_LATENCY = 3  # s (whole physics steps)
EP_TILT_AIDING = 4  # 0/1
EP_TILT_BASELINE = 5  # s
EP_TILT_HOLD = 6  # s: the tilt reference expires this long after its fix
EP_USE_GNSS_VEL = 7
EP_TILT_FREEZE_MAX = 8  # s: longest gyro-only tilt through a GNSS outage before the raw accelerometer
N_EP = 9
QP_SIZE = QP_EST + N_EP

# ---- quadrotor state packing --------------------------------------------------------------------
QS_IMU = 0
QS_IMU_OUT = QS_IMU + imu.N_STATE
QS_MAG = QS_IMU_OUT + imu.N_OUT
QS_MAG_OUT = QS_MAG + mag.N_STATE
QS_GNSS = QS_MAG_OUT + mag.N_OUT
QS_GNSS_OUT = QS_GNSS + gnss.N_STATE
QS_BARO = QS_GNSS_OUT + gnss.N_OUT
QS_BARO_OUT = QS_BARO + baro.N_STATE
QS_ATT = QS_BARO_OUT + baro.N_OUT
QS_POS = QS_ATT + att.N_STATE
QS_EST = QS_POS + pos.N_STATE
# the estimator's own state, relative to QS_EST
ES_POS_READY = 0
ES_MAG_PENDING = 1  # 1 once a magnetometer sample exists
ES_T_FIX = 2  # arrival time of the last accepted fix
ES_C = 3  # 3: ∫ R̂ (a_m − b̂_a) dt since start (m/s, NED)
ES_DELTA = 6  # 3: the latest GNSS-derived attitude error δ (rad, NED)
ES_DELTA_T = 9  # arrival time of the fix that gave δ (−inf: none)
ES_GYRO = 10  # 3: last bias-corrected gyro
ES_C_HEAD = 13
ES_FIX_HEAD = 14
ES_FIX_N = 15
ES_D = 16  # 3: tilt correction applied so far through the aided accelerometer (rad, NED)
ES_D_REF = 19  # 3: ES_D at the middle of the baseline that gave ES_DELTA
ES_C_RING = 22  # C_SLOTS x (t, C(3), D(3)) at the GNSS sampling instants
C_SLOTS = 32
C_SLOT = 7
ES_FIX_RING = ES_C_RING + C_SLOTS * C_SLOT  # FIX_SLOTS x (t_meas, v(3), C(3), D(3))
FIX_SLOTS = 16
FIX_SLOT = 10
N_ES = ES_FIX_RING + FIX_SLOTS * FIX_SLOT
QS_SIZE = QS_EST + N_ES


@dataclass
class QuadEstimatorConfig:
    """Sensors and filters of a quadrotor flying on estimated state (outdoor: IMU + mag + GNSS + baro).

    ``attitude``/``position`` None: the filters' defaults, with the site's declination and inclination
    and the GNSS/barometer periods, latency and noise filled in from the sensor parameters.
    ``tilt_aiding``: the GNSS-aided tilt reference (module docstring), baseline ``tilt_baseline_s`` s.
    ``use_gnss_velocity``: the position filter's Variant B (GNSS velocity) instead of Variant A.
    ``tilt_freeze_max_s``: through a GNSS outage after aided flight, the tilt is held on the gyro for
    up to this long (s), then the raw accelerometer takes over again.
    """

    imu: imu.ImuParams = field(default_factory=imu.ImuParams)
    magnetometer: mag.MagnetometerParams = field(default_factory=mag.MagnetometerParams)
    gnss: gnss.GnssParams = field(default_factory=gnss.GnssParams)
    barometer: baro.BarometerParams = field(default_factory=baro.BarometerParams)
    attitude: att.AttitudeFilterParams | None = None
    position: pos.PositionFilterParams | None = None
    tilt_aiding: bool = True
    tilt_baseline_s: float = 1.0
    use_gnss_velocity: bool = True
    tilt_freeze_max_s: float = 30.0

    def __post_init__(self):
        if not self.tilt_freeze_max_s >= 0.0:
            raise UserError(f"navigation.tilt_freeze_max_s: must be >= 0, got {self.tilt_freeze_max_s}")
        if not (self.tilt_baseline_s > 0.0 and math.isfinite(self.tilt_baseline_s)):
            raise UserError(f"navigation.tilt_baseline_s: must be positive, got {self.tilt_baseline_s}")
        if self.tilt_baseline_s * self.gnss.rate_hz > FIX_SLOTS - 2:
            raise UserError(
                f"navigation.tilt_baseline_s: {self.tilt_baseline_s:g} s spans more than {FIX_SLOTS - 2} GNSS fixes"
            )

    def attitude_params(self) -> att.AttitudeFilterParams:
        if self.attitude is not None:
            return self.attitude
        m = self.magnetometer
        return att.AttitudeFilterParams(inclination=math.radians(m.inclination_deg),
                                        declination=math.radians(m.declination_deg))

    def position_params(self, physics_rate_hz: float) -> pos.PositionFilterParams:
        if self.position is not None:
            return self.position
        g = self.gnss
        return pos.PositionFilterParams(
            t_gnss=1.0 / g.rate_hz,
            t_baro=1.0 / self.barometer.rate_hz,
            latency=gnss.latency_steps(g.latency_s, physics_rate_hz) / physics_rate_hz,
            sigma_h=math.hypot(g.pos_noise_h, g.gm_sigma_h),
            use_gnss_velocity=self.use_gnss_velocity,
        )


class QuadEstimator:
    """The packed arrays of one quadrotor's estimated-state source, and Python access to them.

    The fast loop calls ``quad_estimate_step(step, t, p, v, q, omega, f_body, est.prm, est.st,
    est.hist, est.streams, est.out)`` every physics step; ``step``/``run`` do the same from Python."""

    def __init__(self, config: QuadEstimatorConfig, physics_rate_hz: float, seed: int = 0, name: str = "quad"):
        self.config = c = config
        self.physics_rate_hz = float(physics_rate_hz)
        imu_dec = sample_decimation(c.imu.rate_hz, physics_rate_hz, "imu.rate_hz")
        mag_dec = sample_decimation(c.magnetometer.rate_hz, physics_rate_hz, "magnetometer.rate_hz")
        gnss_dec = sample_decimation(c.gnss.rate_hz, physics_rate_hz, "gnss.rate_hz")
        baro_dec = sample_decimation(c.barometer.rate_hz, physics_rate_hz, "barometer.rate_hz")
        lat_steps = gnss.latency_steps(c.gnss.latency_s, physics_rate_hz)
        if lat_steps // gnss_dec + 2 > gnss.QUEUE_SLOTS:
            raise UserError(f"gnss.latency_s: {c.gnss.latency_s:g} s is more than {gnss.QUEUE_SLOTS - 2} fix periods")
        if (c.tilt_baseline_s + c.gnss.latency_s) * c.gnss.rate_hz > C_SLOTS - 4:
            raise UserError("navigation.tilt_baseline_s: baseline plus latency too long for the buffer")
        self.attitude_params = c.attitude_params()
        self.position_params = c.position_params(physics_rate_hz)
        if self.position_params.hist_len < (c.gnss.latency_s + 0.1) * c.imu.rate_hz:
            raise UserError("navigation.position.hist_len: the history is shorter than the GNSS latency")

        self.prm = np.zeros(QP_SIZE)
        self.prm[QP_IMU:QP_MAG] = c.imu.to_array()
        self.prm[QP_MAG:QP_GNSS] = c.magnetometer.to_array()
        self.prm[QP_GNSS:QP_BARO] = c.gnss.to_array()
        self.prm[QP_BARO:QP_ATT] = c.barometer.to_array()
        self.prm[QP_ATT:QP_POS] = self.attitude_params.to_array()
        self.prm[QP_POS:QP_EST] = self.position_params.to_array()
        e = self.prm[QP_EST:QP_SIZE]
        e[EP_IMU_DT] = 1.0 / c.imu.rate_hz
        e[EP_IMU_DECIM] = imu_dec
        e[EP_GNSS_DECIM] = gnss_dec
        e[EP_LATENCY] = lat_steps / physics_rate_hz
        e[EP_TILT_AIDING] = 1.0 if c.tilt_aiding else 0.0
        e[EP_TILT_BASELINE] = c.tilt_baseline_s
        e[EP_TILT_HOLD] = 2.5 / c.gnss.rate_hz
        e[EP_USE_GNSS_VEL] = 1.0 if c.use_gnss_velocity else 0.0
        e[EP_TILT_FREEZE_MAX] = c.tilt_freeze_max_s

        self.streams = np.zeros((N_STREAMS, 4), dtype=np.uint64)
        self.streams[RNG_IMU] = make_stream(seed, f"{name}/imu")
        self.streams[RNG_MAG] = make_stream(seed, f"{name}/magnetometer")
        self.streams[RNG_GNSS] = make_stream(seed, f"{name}/gnss")
        self.streams[RNG_BARO] = make_stream(seed, f"{name}/barometer")

        self.st = np.zeros(QS_SIZE)
        imu.imu_init(self.prm[QP_IMU:QP_MAG], self.st[QS_IMU:QS_IMU_OUT], self.streams[RNG_IMU], float(imu_dec))
        mag.mag_init(self.prm[QP_MAG:QP_GNSS], self.st[QS_MAG:QS_MAG_OUT], float(mag_dec))
        gnss.gnss_init(self.prm[QP_GNSS:QP_BARO], self.st[QS_GNSS:QS_GNSS_OUT], self.streams[RNG_GNSS],
                       float(gnss_dec), float(lat_steps))
        baro.baro_init(self.prm[QP_BARO:QP_ATT], self.st[QS_BARO:QS_BARO_OUT], float(baro_dec))
        self.st[QS_ATT:QS_POS] = att.new_state()
        self.st[QS_POS:QS_EST] = pos.new_state()
        self.st[QS_EST + ES_T_FIX] = -np.inf
        self.st[QS_EST + ES_DELTA_T] = -np.inf
        for k in range(C_SLOTS):  # no stored C sample yet
            self.st[QS_EST + ES_C_RING + k * C_SLOT] = -np.inf
        self.hist = pos.new_history(self.position_params)
        self.out = np.zeros(N_EST)
        self.out[E_Q] = 1.0

    def step(self, step: int, t: float, p, v, q, omega, f_body) -> None:
        quad_estimate_step(int(step), float(t), np.asarray(p, float), np.asarray(v, float), np.asarray(q, float),
                           np.asarray(omega, float), np.asarray(f_body, float), self.prm, self.st, self.hist,
                           self.streams, self.out)

    def run(self, step0: int, P, V, Q, W, F) -> np.ndarray:
        """Feed N physics steps of truth (arrays (N, 3) / (N, 4)); returns the estimates (N, N_EST)."""
        log = np.zeros((len(P), N_EST))
        quad_estimate_run(int(step0), 1.0 / self.physics_rate_hz, np.ascontiguousarray(P, float),
                          np.ascontiguousarray(V, float), np.ascontiguousarray(Q, float),
                          np.ascontiguousarray(W, float), np.ascontiguousarray(F, float), self.prm, self.st,
                          self.hist, self.streams, self.out, log)
        return log

    @property
    def true_gyro_bias(self) -> np.ndarray:
        """Simulator truth of the IMU's gyro bias (rad/s), for tests and plots."""
        return self.st[QS_IMU + imu.S_GYRO_BIAS:QS_IMU + imu.S_GYRO_BIAS + 3].copy()

    @property
    def gnss_error(self) -> np.ndarray:
        """Simulator truth of the GNSS slowly varying error (m, NED), for tests and plots."""
        return self.st[QS_GNSS + gnss.S_GM:QS_GNSS + gnss.S_GM + 3].copy()


# ---- quadrotor kernels ----------------------------------------------------------------------------
@njit
def _norm3(v):
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


@njit
def _find_c(es, t_meas, tol):
    """Index (into es) of the stored C sample at ``t_meas`` (within ``tol`` s), or −1."""
    for k in range(C_SLOTS):
        base = ES_C_RING + k * C_SLOT
        if abs(es[base] - t_meas) <= tol:
            return base
    return -1


@njit
def _tilt_from_fix(ep, es, t, t_meas, v_meas):
    """Store a fix for the tilt reference; with a fix one baseline older, form δ (module docstring)."""
    cb = _find_c(es, t_meas, ep[EP_IMU_DT])
    if cb < 0:
        return
    head = int(es[ES_FIX_HEAD])
    base = ES_FIX_RING + head * FIX_SLOT
    es[base] = t_meas
    for i in range(3):
        es[base + 1 + i] = v_meas[i]
        es[base + 4 + i] = es[cb + 1 + i]
        es[base + 7 + i] = es[cb + 4 + i]
    es[ES_FIX_HEAD] = (head + 1) % FIX_SLOTS
    es[ES_FIX_N] = min(FIX_SLOTS, es[ES_FIX_N] + 1.0)
    # the stored fix closest to one baseline earlier
    baseline = ep[EP_TILT_BASELINE]
    best = -1
    best_err = 0.5 * baseline
    for k in range(int(es[ES_FIX_N])):
        b = ES_FIX_RING + k * FIX_SLOT
        err = abs(t_meas - es[b] - baseline)
        if err < best_err:
            best = b
            best_err = err
    if best < 0:
        return
    dt = t_meas - es[best]
    fg = np.empty(3)
    fi = np.empty(3)
    for i in range(3):
        fg[i] = v_meas[i] - es[best + 1 + i]
        fi[i] = es[base + 4 + i] - es[best + 4 + i]
    fg[2] -= GRAVITY * dt
    ng = _norm3(fg)
    ni = _norm3(fi)
    if ng < 1e-6 or ni < 1e-6:
        return
    d = cross(fg, fi)
    for i in range(3):
        es[ES_DELTA + i] = d[i] / (ng * ni)
        # δ is the mean error over the baseline; what was corrected since its middle is not left
        es[ES_D_REF + i] = 0.5 * (es[base + 7 + i] + es[best + 7 + i])
    es[ES_DELTA_T] = t


@njit
def _imu_tick(step, t, prm, st, hist):
    ep = prm[QP_EST:QP_SIZE]
    es = st[QS_EST:QS_SIZE]
    io = st[QS_IMU_OUT:QS_IMU_OUT + imu.N_OUT]
    a_st = st[QS_ATT:QS_POS]
    a_prm = prm[QP_ATT:QP_POS]
    p_st = st[QS_POS:QS_EST]
    p_prm = prm[QP_POS:QP_EST]
    dt = ep[EP_IMU_DT]
    gyro = io[imu.OUT_GYRO:imu.OUT_GYRO + 3].copy()
    acc = io[imu.OUT_ACCEL:imu.OUT_ACCEL + 3].copy()
    acc_att = acc.copy()
    aided = False
    since = t - es[ES_DELTA_T]
    usable = ep[EP_TILT_AIDING] > 0.0 and a_st[att.S_INIT] > 0.0 and a_st[att.S_TIME] >= a_prm[att.P_FAST_TIME]
    if usable and ep[EP_TILT_HOLD] < since <= ep[EP_TILT_FREEZE_MAX]:
        # GNSS outage after aided flight: the raw accelerometer would pull the tilt towards the
        # apparent vertical of an accelerating vehicle, so hold the tilt on the gyro instead (a vector
        # equal to the estimate's own vertical makes the accelerometer term zero)
        R = quat_to_rot(a_st[att.S_Q:att.S_Q + 4])
        acc_att = -GRAVITY * R[2, :]
    elif usable and since <= ep[EP_TILT_HOLD]:
        # feed the accelerometer vector that carries the remaining GNSS-derived error δ − (D − D_ref)
        # (not during the filter's fast-gain start: k_P T_gnss > 1 would over-correct a held δ)
        dx = es[ES_DELTA] - (es[ES_D] - es[ES_D_REF])
        dy = es[ES_DELTA + 1] - (es[ES_D + 1] - es[ES_D_REF + 1])
        R = quat_to_rot(a_st[att.S_Q:att.S_Q + 4])
        up = np.empty(3)
        up[0] = -dy  # −u3 − δ × u3 = [−δ_y, δ_x, −1]
        up[1] = dx
        up[2] = -1.0
        up = up / _norm3(up)
        acc_att = GRAVITY * (R.T @ up)
        aided = True
        # the filter will rotate the estimate by −k_a k_P δ dt (world frame): book it
        gain = a_prm[att.P_KA] * a_prm[att.P_KP] * dt
        es[ES_D] += gain * dx
        es[ES_D + 1] += gain * dy
    es_aided = 1.0 if aided else 0.0
    mo = st[QS_MAG_OUT:QS_MAG_OUT + mag.N_OUT]
    # the latest magnetometer sample is used at every IMU tick (held ≤ one magnetometer period):
    # passing it only on the tick after it arrived would cut the heading gain by the rate ratio
    has_mag = es[ES_MAG_PENDING] > 0.0
    att.attitude_update(a_st, a_prm, gyro, acc_att, mo[mag.OUT_FIELD:mag.OUT_FIELD + 3].copy(), has_mag, dt)
    for i in range(3):
        es[ES_GYRO + i] = gyro[i] - a_st[att.S_BIAS + i]
    if a_st[att.S_INIT] == 0.0:
        return es_aided
    q = a_st[att.S_Q:att.S_Q + 4].copy()
    # world-frame specific-force integral for the tilt reference. The raw accelerometer, not
    # a_m − b̂_a: with b̂_a inside, a tilt error and a matching b̂_a error would hide each other
    R = quat_to_rot(q)
    fw = R @ acc
    for i in range(3):
        es[ES_C + i] += fw[i] * dt
    gd = int(ep[EP_GNSS_DECIM])
    if step % gd < int(ep[EP_IMU_DECIM]):
        # a GNSS sampling instant: remember C for the fix taken now (it arrives after the latency)
        head = int(es[ES_C_HEAD])
        base = ES_C_RING + head * C_SLOT
        es[base] = t
        for i in range(3):
            es[base + 1 + i] = es[ES_C + i]
            es[base + 4 + i] = es[ES_D + i]
        es[ES_C_HEAD] = (head + 1) % C_SLOTS
    if es[ES_POS_READY] > 0.0:
        pos.position_predict(p_st, p_prm, q, acc, dt, hist)
    return es_aided


@njit
def _gnss_tick(t, prm, st, hist):
    ep = prm[QP_EST:QP_SIZE]
    es = st[QS_EST:QS_SIZE]
    go = st[QS_GNSS_OUT:QS_GNSS_OUT + gnss.N_OUT]
    a_st = st[QS_ATT:QS_POS]
    p_st = st[QS_POS:QS_EST]
    p_prm = prm[QP_POS:QP_EST]
    if go[gnss.OUT_FIX] < 2.5 or a_st[att.S_INIT] == 0.0:
        return
    p_meas = go[gnss.OUT_POS:gnss.OUT_POS + 3].copy()
    v_meas = go[gnss.OUT_VEL:gnss.OUT_VEL + 3].copy()
    q = a_st[att.S_Q:att.S_Q + 4].copy()
    if es[ES_POS_READY] == 0.0:
        # first fix: start the position filter there, moved forward by the latency
        lat = ep[EP_LATENCY]
        for i in range(3):
            p_st[pos.S_P + i] = p_meas[i] + v_meas[i] * lat
            p_st[pos.S_V + i] = v_meas[i]
        p_st[pos.S_GNSS_EVER] = 1.0
        p_st[pos.S_T_GNSS] = p_st[pos.S_T]
        es[ES_POS_READY] = 1.0
        es[ES_T_FIX] = t
    else:
        code = pos.position_gnss(p_st, p_prm, q, p_meas, v_meas, ep[EP_USE_GNSS_VEL] > 0.0, True, hist)
        if code == 1:
            return  # rejected: neither its position nor its velocity is trusted
        es[ES_T_FIX] = t
    if ep[EP_TILT_AIDING] > 0.0:
        _tilt_from_fix(ep, es, t, go[gnss.OUT_T], v_meas)


@njit
def quad_estimate_step(step, t, p, v, q, omega, f_body, prm, st, hist, streams, out):
    """One physics step (index ``step``, time ``t`` s) of the quadrotor's estimated-state source.

    Truth in: ``p``, ``v`` (NED m, m/s), ``q`` (body→NED), ``omega`` (body rad/s), ``f_body`` the
    specific force R^T(v̇ − g u3) (m/s², body). Estimate out: ``out`` (N_EST), indices E_*."""
    imu.imu_step(prm[QP_IMU:QP_MAG], st[QS_IMU:QS_IMU_OUT], streams[RNG_IMU], step, t, omega, f_body,
                 st[QS_IMU_OUT:QS_MAG])
    mag.mag_step(prm[QP_MAG:QP_GNSS], st[QS_MAG:QS_MAG_OUT], streams[RNG_MAG], step, t, q, p,
                 st[QS_MAG_OUT:QS_GNSS])
    gnss.gnss_step(prm[QP_GNSS:QP_BARO], st[QS_GNSS:QS_GNSS_OUT], streams[RNG_GNSS], step, t, p, v,
                   st[QS_GNSS_OUT:QS_BARO])
    baro.baro_step(prm[QP_BARO:QP_ATT], st[QS_BARO:QS_BARO_OUT], streams[RNG_BARO], step, t, p[2],
                   st[QS_BARO_OUT:QS_ATT])
    es = st[QS_EST:QS_SIZE]
    if st[QS_MAG_OUT + mag.OUT_NEW] > 0.0:
        es[ES_MAG_PENDING] = 1.0
    if st[QS_IMU_OUT + imu.OUT_NEW] > 0.0:
        out[E_TILT_AIDED] = _imu_tick(step, t, prm, st, hist)
    if st[QS_GNSS_OUT + gnss.OUT_NEW] > 0.0:
        _gnss_tick(t, prm, st, hist)
    p_st = st[QS_POS:QS_EST]
    a_st = st[QS_ATT:QS_POS]
    if st[QS_BARO_OUT + baro.OUT_NEW] > 0.0 and es[ES_POS_READY] > 0.0:
        pos.position_baro(p_st, prm[QP_POS:QP_EST], a_st[att.S_Q:att.S_Q + 4].copy(), st[QS_BARO_OUT + baro.OUT_ALT])
    _write_quad_out(t, st, out)


@njit
def _write_quad_out(t, st, out):
    es = st[QS_EST:QS_SIZE]
    a_st = st[QS_ATT:QS_POS]
    p_st = st[QS_POS:QS_EST]
    for i in range(4):
        out[E_Q + i] = a_st[att.S_Q + i]
    for i in range(3):
        out[E_P + i] = p_st[pos.S_P + i]
        out[E_V + i] = p_st[pos.S_V + i]
        out[E_W + i] = es[ES_GYRO + i]
        out[E_GYRO_BIAS + i] = a_st[att.S_BIAS + i]
        out[E_ACC_BIAS + i] = p_st[pos.S_BA + i]
        out[E_RESET_DP + i] = p_st[pos.S_RESET_DP + i]
    ready = a_st[att.S_INIT] > 0.0 and es[ES_POS_READY] > 0.0
    out[E_VALID] = 1.0 if ready else 0.0
    out[E_DEGRADED] = p_st[pos.S_DEGRADED] if ready else 1.0
    out[E_T_SINCE_FIX] = t - es[ES_T_FIX]
    out[E_RESET_COUNT] = p_st[pos.S_RESET_COUNT]


@njit
def quad_estimate_run(step0, dt, P, V, Q, W, F, prm, st, hist, streams, out, log):
    """``quad_estimate_step`` over N physics steps of truth rows; row k of ``log`` = the estimate after step k."""
    for k in range(P.shape[0]):
        step = step0 + k
        quad_estimate_step(step, step * dt, P[k], V[k], Q[k], W[k], F[k], prm, st, hist, streams, out)
        for j in range(N_EST):
            log[k, j] = out[j]
