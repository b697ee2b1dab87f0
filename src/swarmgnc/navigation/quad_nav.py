"""Quadrotor navigation: the attitude filter, the position/velocity filter with GNSS and barometer, the
GNSS-aided tilt reference and navigation readiness, fed with sensor samples.

``quad_nav_update`` takes one instant's samples (the sensors' sample records, ``sensors.*.OUT_*``) and writes
the estimate; it never sees the plant. The simulator's ``navigation: estimated`` source
(``sim.estimated_state``) samples the simulated sensors from the plant and calls it every physics step;
``swarmgnc replay ulog`` calls it on a PX4 log's recorded samples (``quad_nav_run``). Both run this code.

  * every IMU sample: attitude filter (MATH_SPEC §7, ``navigation.attitude``), then the strapdown
    prediction of the position/velocity filter (§8.2, ``navigation.position``);
  * every GNSS fix: latency-compensated correction (§8.3), every barometer sample: z correction;
  * ω̂ = gyro − b̂ (the attitude filter's bias), at the IMU rate.
  * Initialisation (SAFETY_SPEC §7 seeding): the attitude filter averages its first samples: roll/pitch
    from the accelerometer, yaw from the tilt-compensated magnetometer and, if the window was at rest,
    the gyro bias from the mean gyro. The position filter starts at the first GNSS fix that passes the
    readiness gate and that the ``seed_confirm_fixes`` (1) good fixes before it confirm (within 3σ of their
    difference; ``readiness.readiness_seed``: a lone outlier never seeds), with p̂ = fix + v_fix·latency and
    v̂ = v_fix, p̂ from the agreeing fixes' mean (the receiver has no lever arm); the
    barometer is referenced to that altitude. ``valid`` is 0 until both are done; until then the
    estimate is the pose the vehicle was placed at (the prior, ``set_quad_prior``), at rest — never the origin.
  * Height anchoring on the ground (PX4-like; ``ES.landed`` is the vehicle's land detector, which the caller
    writes): a vehicle seeded while it rests where it was placed takes the placement's height (the ground) as
    its height, not the first fix's (the receiver's vertical error is ~0.9 m), and the barometer is referenced
    to it. While landed, every barometer sample is ``navigation.position.position_ground``: the height is reset
    to the ground at touchdown, the ground is a height measurement and the barometer is re-referenced to it
    (``GROUND_BARO_TAU``). In flight the GNSS altitude only slowly calibrates the barometer offset
    (``BARO_OFFSET_RATE``). A vehicle that started in the air takes the height it first touches down at as
    the ground.
  * Readiness (``navigation.readiness``): the GNSS gate on every message, the innovation test ratios on
    every correction, ``EST.nav_ready``/``EST.nav_ready_t`` in the estimate.
  * ``degraded`` is the position filter's dropout flag: no accepted fix for more than 2 T_gnss.
  * Rest: while the vehicle moves (|v̂| > ``EST_PARAMS.moving_speed``) or turns (low-passed bias-corrected rate
    > 2 °/s) the attitude filter runs with its rest bias learning off, so a steady slow turn, which its rest
    detector cannot tell from rest, does not become gyro bias.

  GNSS-aided tilt reference (our addition: neither the cited paper's law nor written out in MATH_SPEC;
  it implements §7.2's advice to "subtract the GNSS-derived acceleration"): in sustained accelerated flight the
  accelerometer does not point along gravity, and §7.2's gate then removes the tilt correction
  altogether. Instead, over a baseline of ~1 s between two fixes j, k (at their measurement times,
  so the latency cancels) the velocity change seen by the GNSS, F_G = v_k − v_j − g u3 Δt, is compared
  with the integral of the specific force rotated by the estimated attitude, F_I = ∫ R̂ a_m dt.
  A small world-frame attitude error δ (R̂ = exp(δ×) R) makes F_I = F_G + δ × F_G, so
  δ ≈ (F_G × F_I)/(|F_G||F_I|). Until the next fix the attitude filter is fed the accelerometer vector
  that carries exactly that error, ``g R̂ᵀ normalise(−u3 − δ × u3)``, so its own §7.3 correction
  k_a (v_a × v̂_a) = −R̂ᵀ δ⊥ removes it. δ is the error averaged over the baseline; the corrections
  fed since the baseline's middle are booked (D) and subtracted, so the delay does not make the loop
  ring. Because F_I uses the raw accelerometer, the attitude absorbs the horizontal part of an
  accelerometer bias; the position filter's b̂_a keeps only its vertical part (two integrators on one
  error would random-walk against each other).
  GNSS outage: while the vehicle accelerates (horizontal specific force > ``EST_PARAMS.level_acc``) the
  tilt is held on the gyro (the accelerometer term is fed zero error) for up to ``EST_PARAMS.tilt_freeze_max``;
  near-level flight uses the raw accelerometer with its norm gate, as without GNSS (indoors).

Arrays: parameters ``prm`` (``PARAMS.size``) and state ``st`` (``STATE.size``) pack the filters' own arrays at the
layouts ``PARAMS`` / ``STATE``; ``hist`` is the position filter's ring buffer; ``out`` (``EST.size``) holds the
estimate, laid out by ``EST`` (also the ground robot's, ``sim.estimated_state``).
"""

from __future__ import annotations

import math

import numpy as np

from swarmgnc.core.errors import UserError
from swarmgnc.core.jit import njit
from swarmgnc.core.layout import XYZ, Layout, concat
from swarmgnc.navigation import attitude as att
from swarmgnc.navigation import position as pos
from swarmgnc.navigation import readiness as rdy
from swarmgnc.sensors import barometer as baro
from swarmgnc.sensors import gnss
from swarmgnc.sensors import imu
from swarmgnc.sensors import magnetometer as mag
from swarmgnc.sensors.imu import GRAVITY

# ---- estimate (out) layout -----------------------------------------------------------------------
EST = Layout(
    "quad_nav_est",
    p=3,  # p̂ (3), NED m
    v=3,  # v̂ (3), NED m/s
    q=4,  # q̂ (4), body→NED
    w=3,  # ω̂ (3), body rad/s, bias-corrected gyro
    valid=1,  # 1 once attitude and position are initialised
    degraded=1,  # 1 during a GNSS dropout (dead reckoning)
    t_since_fix=1,  # s since the last accepted fix
    gyro_bias=3,  # b̂_g (3)
    acc_bias=3,  # b̂_a (3), body
    reset_count=1,  # re-acquisition resets so far (a controller may shift its reference)
    reset_dp=3,  # the last reset's position offset (3)
    tilt_aided=1,  # 1 while the GNSS-aided tilt reference feeds the attitude filter
    psi=1,  # heading ψ̂ (rad, from north towards east): quad: yaw of q̂; ground: the fused heading
    speed=1,  # horizontal speed (m/s); ground: signed forward speed from the encoders
    nav_ready=1,  # 1 while navigation is ready (navigation.readiness: GNSS gate held, innovations small)
    nav_ready_t=1,  # s: when it last became ready (NaN while not ready)
)

# the navigation's own parameters, relative to PARAMS.est
EST_PARAMS = Layout(
    "quad_nav_est_params",
    imu_dt=1,  # s: the nominal IMU period (the tolerance when a fix is matched to its sampling instant)
    imu_decim=1,  # (the simulator's: physics steps per IMU sample)
    gnss_decim=1,  # (the simulator's: physics steps per GNSS fix)
    latency=1,  # s (whole physics steps)
    tilt_aiding=1,  # 0/1
    tilt_baseline=1,  # s
    tilt_hold=1,  # s: the tilt reference expires this long after its fix
    use_gnss_vel=1,
    tilt_freeze_max=1,  # s: longest gyro-only tilt through a GNSS outage before the raw accelerometer
    level_acc=1,  # m/s²: below this horizontal specific force the raw accelerometer is trusted in an outage
    moving_speed=1,  # m/s: above this estimated speed the vehicle is not at rest
)
# the navigation's parameters: the attitude filter's, the position filter's, the attitude filter's without rest bias
# learning (in flight), its own, the readiness check's
PARAMS = concat("quad_nav_params", att=att.PARAMS, pos=pos.PARAMS, att_moving=att.PARAMS, est=EST_PARAMS,
                ready=rdy.PARAMS)

C_SLOTS = 32  # GNSS sampling instants the C ring holds
C_SLOT = 7  # each: t, C (3), D (3)
FIX_SLOTS = 16  # fixes in flight the fix ring holds
FIX_SLOT = 10  # each: t_meas, v (3), C (3), D (3)
# the navigation's own state
ES = Layout(
    "quad_nav_est_state",
    pos_ready=1,
    mag_pending=1,  # 1 once a magnetometer sample exists
    t_fix=1,  # arrival time of the last accepted fix
    c=XYZ,  # ∫ R̂ (a_m − b̂_a) dt since start (m/s, NED)
    delta=XYZ,  # the latest GNSS-derived attitude error δ (rad, NED)
    delta_t=1,  # arrival time of the fix that gave δ (−inf: none)
    gyro=XYZ,  # last bias-corrected gyro
    c_head=1,
    fix_head=1,
    fix_n=1,
    d=XYZ,  # tilt correction applied so far through the aided accelerometer (rad, NED)
    d_ref=XYZ,  # d at the middle of the baseline that gave delta
    fh=2,  # horizontal specific force in the estimated world frame, low-passed (m/s²)
    c_ring=C_SLOTS * C_SLOT,  # at the GNSS sampling instants
    fix_ring=FIX_SLOTS * FIX_SLOT,
    last_step=1,  # (the simulator's: the last physics step seen)
    next_event=1,  # (the simulator's: the next step at which a sensor samples or delivers)
    prior=4,  # the pose the vehicle was placed at (x, y, z NED m, yaw rad): the prior
    prior_set=1,  # 1 once prior holds it
    landed=1,  # 1 while the vehicle rests on the ground (its land detector: set by the caller)
    ground_z=1,  # NED height of the ground it rests on (m; NaN: not known yet)
)
STATE = concat("quad_nav_state", att=att.STATE, pos=pos.STATE, est=ES, ready=rdy.STATE)

BARO_OFFSET_RATE = 0.001
"""s⁻¹: in flight the GNSS altitude calibrates the barometer's offset this slowly (τ = 1000 s). The receiver's
vertical error is slow (Gauss–Markov 0.8 m, τ 120 s: PSD 2σ²τ ≈ 150 m²s below 1/τ) and the barometer's drift
small (random walk 0.01 m/√s, q = 1e-4 m²/s): the steady Kalman gain of that offset, √(q/R), is ≈ 8e-4 s⁻¹.
Over a minute's flight the GNSS error then leaks in by ~6 % (the position filter's default 0.01 s⁻¹: 45 %).
A weather drift (``barometer.drift_rate``, ~0.8 mm/s for 1 hPa in 3 h; 0 by default) would lag by rate/k ≈ 0.8 m:
for long missions in changing weather raise ``navigation.position.k_bb``."""
GROUND_BARO_TAU = 1.0
"""s: on the ground the barometer is re-referenced to the ground with this time constant (averages its 0.1 m
noise to ≈ 1.5 cm and follows its drift)."""


def _without_rest_learning(params: att.AttitudeFilterParams) -> np.ndarray:
    a = params.to_array()
    a[att.PARAMS.rest_bias_tau] = 0.0  # 0 disables the rest bias pull (the integral term runs instead)
    return a


def quad_nav_params(attitude: att.AttitudeFilterParams, position: pos.PositionFilterParams,
                    readiness: rdy.ReadinessParams, *, imu_dt: float, latency: float, tilt_aiding: bool = True,
                    tilt_baseline: float = 1.0, tilt_hold: float = 1.0, use_gnss_velocity: bool = True,
                    tilt_freeze_max: float = 30.0, level_accel: float = 0.3, moving_speed: float = 0.3,
                    imu_decim: float = 0.0, gnss_decim: float = 0.0) -> np.ndarray:
    """The packed parameters (``PARAMS.size``). ``imu_dt`` s: the nominal IMU period; ``latency`` s: the GNSS
    latency; ``tilt_hold`` s: how long a tilt reference is used after its fix (2.5 fix periods in the
    simulator); ``imu_decim``/``gnss_decim``: the simulator's decimations, kept with the parameters."""
    if not (imu_dt > 0.0 and math.isfinite(imu_dt)):
        raise UserError(f"navigation: the IMU period must be positive, got {imu_dt}")
    prm = np.zeros(PARAMS.size)
    prm[PARAMS.att:PARAMS.pos] = attitude.to_array()
    prm[PARAMS.pos:PARAMS.att_moving] = position.to_array()
    prm[PARAMS.att_moving:PARAMS.est] = _without_rest_learning(attitude)
    e = prm[PARAMS.est:PARAMS.ready]
    e[EST_PARAMS.imu_dt] = imu_dt
    e[EST_PARAMS.imu_decim] = imu_decim
    e[EST_PARAMS.gnss_decim] = gnss_decim
    e[EST_PARAMS.latency] = latency
    e[EST_PARAMS.tilt_aiding] = 1.0 if tilt_aiding else 0.0
    e[EST_PARAMS.tilt_baseline] = tilt_baseline
    e[EST_PARAMS.tilt_hold] = tilt_hold
    e[EST_PARAMS.use_gnss_vel] = 1.0 if use_gnss_velocity else 0.0
    e[EST_PARAMS.tilt_freeze_max] = tilt_freeze_max
    e[EST_PARAMS.level_acc] = level_accel
    e[EST_PARAMS.moving_speed] = moving_speed
    prm[PARAMS.ready:PARAMS.size] = readiness.to_array()
    return prm


def quad_nav_state() -> np.ndarray:
    """A fresh navigation state (``STATE.size``): nothing seeded, no prior."""
    st = np.zeros(STATE.size)
    st[STATE.att:STATE.pos] = att.new_state()
    st[STATE.pos:STATE.est] = pos.new_state()
    st[STATE.est + ES.t_fix] = -np.inf
    st[STATE.est + ES.delta_t] = -np.inf
    st[STATE.est + ES.ground_z] = np.nan
    for k in range(C_SLOTS):  # no stored C sample yet
        st[STATE.est + ES.c_ring + k * C_SLOT] = -np.inf
    st[STATE.ready:STATE.size] = rdy.new_state()
    return st


def new_estimate() -> np.ndarray:
    """An estimate row (``EST.size``) before anything is known: identity attitude, never ready."""
    out = np.zeros(EST.size)
    out[EST.q] = 1.0
    out[EST.nav_ready_t] = np.nan
    return out


def set_quad_prior(st, out, position, yaw: float = 0.0) -> None:
    """The pose the vehicle was placed at (NED m, yaw rad): its estimate until the filters are seeded."""
    p = np.asarray(position, dtype=float).reshape(-1)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise UserError(f"navigation: initial_position: must be 3 finite numbers, got {position!r}")
    if not math.isfinite(float(yaw)):
        raise UserError(f"navigation: initial_yaw must be finite, got {yaw!r}")
    b = STATE.est + ES.prior
    st[b:b + 3] = p
    st[b + 3] = float(yaw)
    st[STATE.est + ES.prior_set] = 1.0
    write_quad_prior(st, out)


# ---- kernels ----------------------------------------------------------------------------------------
@njit
def _norm3(v):
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


TURNING_RATE = math.radians(2.0)
"""rad/s: a low-passed bias-corrected rate above this is a turn, not rest (3σ of the turn-on bias
is 1.5 °/s, so a real bias is still learned at rest)."""


@njit
def _turning(a_st):
    """True if the attitude filter's low-passed gyro, less its bias estimate, shows a rotation."""
    w = (a_st[att.STATE.gyr_lp] - a_st[att.STATE.bias], a_st[att.STATE.gyr_lp + 1] - a_st[att.STATE.bias + 1],
         a_st[att.STATE.gyr_lp + 2] - a_st[att.STATE.bias + 2])
    return a_st[att.STATE.init] > 0.0 and _norm3(w) > TURNING_RATE


@njit
def _find_c(es, t_meas, tol):
    """Index (into es) of the stored C sample at ``t_meas`` (within ``tol`` s), or −1."""
    for k in range(C_SLOTS):
        base = ES.c_ring + k * C_SLOT
        if abs(es[base] - t_meas) <= tol:
            return base
    return -1


@njit
def _tilt_from_fix(ep, es, t, t_meas, v_meas):
    """Store a fix for the tilt reference; with a fix one baseline older, form δ (module docstring)."""
    cb = _find_c(es, t_meas, ep[EST_PARAMS.imu_dt])
    if cb < 0:
        return
    head = int(es[ES.fix_head])
    base = ES.fix_ring + head * FIX_SLOT
    es[base] = t_meas
    for i in range(3):
        es[base + 1 + i] = v_meas[i]
        es[base + 4 + i] = es[cb + 1 + i]
        es[base + 7 + i] = es[cb + 4 + i]
    es[ES.fix_head] = (head + 1) % FIX_SLOTS
    es[ES.fix_n] = min(FIX_SLOTS, es[ES.fix_n] + 1.0)
    # the stored fix closest to one baseline earlier
    baseline = ep[EST_PARAMS.tilt_baseline]
    best = -1
    best_err = 0.5 * baseline
    for k in range(int(es[ES.fix_n])):
        b = ES.fix_ring + k * FIX_SLOT
        err = abs(t_meas - es[b] - baseline)
        if err < best_err:
            best = b
            best_err = err
    if best < 0:
        return
    dt = t_meas - es[best]
    fg = (v_meas[0] - es[best + 1], v_meas[1] - es[best + 2], v_meas[2] - es[best + 3] - GRAVITY * dt)
    fi = (es[base + 4] - es[best + 4], es[base + 5] - es[best + 5], es[base + 6] - es[best + 6])
    ng = _norm3(fg)
    ni = _norm3(fi)
    if ng < 1e-6 or ni < 1e-6:
        return
    d = att.cross_tuple(fg, fi)
    for i in range(3):
        es[ES.delta + i] = d[i] / (ng * ni)
        # δ is the mean error over the baseline; what was corrected since its middle is not left
        es[ES.d_ref + i] = 0.5 * (es[base + 7 + i] + es[best + 7 + i])
    es[ES.delta_t] = t


@njit
def _imu_tick(t, gnss_instant, dt, imu_s, mag_s, prm, st, hist):
    """An IMU sample: the tilt reference, the attitude filter, the specific-force integral, the strapdown."""
    ep = prm[PARAMS.est:PARAMS.size]
    es = st[STATE.est:STATE.size]
    a_st = st[STATE.att:STATE.pos]
    p_st = st[STATE.pos:STATE.est]
    p_prm = prm[PARAMS.pos:PARAMS.att_moving]
    # a vehicle known to move or turn is not at rest, whatever the attitude filter's rest detector
    # says (a steady slow turn looks like rest to it, and would teach it the turn rate as gyro bias)
    moving = ((es[ES.pos_ready] > 0.0 and _norm3(p_st[pos.STATE.v:pos.STATE.v + 3]) > ep[EST_PARAMS.moving_speed])
              or _turning(a_st))
    a_prm = prm[PARAMS.att_moving:PARAMS.est] if moving else prm[PARAMS.att:PARAMS.pos]
    gyro = (imu_s[imu.OUT.gyro], imu_s[imu.OUT.gyro + 1], imu_s[imu.OUT.gyro + 2])
    acc = (imu_s[imu.OUT.accel], imu_s[imu.OUT.accel + 1], imu_s[imu.OUT.accel + 2])
    acc_att = acc  # replaced when the tilt reference applies
    aided = False
    since = t - es[ES.delta_t]
    # not during the attitude filter's fast-gain start: k_P T_gnss > 1 would over-correct a held δ
    usable = ep[EST_PARAMS.tilt_aiding] > 0.0 and a_st[att.STATE.init] > 0.0 and a_st[att.STATE.time] >= a_prm[att.PARAMS.fast_time]
    accelerating = math.sqrt(es[ES.fh] ** 2 + es[ES.fh + 1] ** 2) > ep[EST_PARAMS.level_acc]
    if usable and ep[EST_PARAMS.tilt_hold] < since <= ep[EST_PARAMS.tilt_freeze_max] and accelerating:
        # GNSS outage after aided flight: the raw accelerometer would pull the tilt towards the
        # apparent vertical of an accelerating vehicle, so hold the tilt on the gyro instead (a vector
        # equal to the estimate's own vertical makes the accelerometer term zero)
        R = att.rot_tuple(a_st[att.STATE.q:att.STATE.q + 4])
        acc_att = (-GRAVITY * R[6], -GRAVITY * R[7], -GRAVITY * R[8])
    elif usable and since <= ep[EST_PARAMS.tilt_hold]:
        # feed the accelerometer vector that carries the remaining GNSS-derived error δ − (D − D_ref)
        dx = es[ES.delta] - (es[ES.d] - es[ES.d_ref])
        dy = es[ES.delta + 1] - (es[ES.d + 1] - es[ES.d_ref + 1])
        R = att.rot_tuple(a_st[att.STATE.q:att.STATE.q + 4])
        n_up = _norm3((-dy, dx, -1.0))  # −u3 − δ × u3 = [−δ_y, δ_x, −1]
        a = att.mat_t_vec(R, (-dy / n_up, dx / n_up, -1.0 / n_up))
        acc_att = (GRAVITY * a[0], GRAVITY * a[1], GRAVITY * a[2])
        aided = True
        # the filter will rotate the estimate by −k_a k_P δ dt (world frame): book it
        gain = a_prm[att.PARAMS.k_a] * a_prm[att.PARAMS.k_p] * dt
        es[ES.d] += gain * dx
        es[ES.d + 1] += gain * dy
    es_aided = 1.0 if aided else 0.0
    # the latest magnetometer sample is used at every IMU tick (held ≤ one magnetometer period):
    # passing it only on the tick after it arrived would cut the heading gain by the rate ratio
    has_mag = es[ES.mag_pending] > 0.0
    att.attitude_update(a_st, a_prm, gyro, acc_att, mag_s[mag.OUT.field:mag.OUT.field + 3], has_mag, dt)
    for i in range(3):
        es[ES.gyro + i] = gyro[i] - a_st[att.STATE.bias + i]
    if a_st[att.STATE.init] == 0.0:
        return es_aided
    q = (a_st[att.STATE.q], a_st[att.STATE.q + 1], a_st[att.STATE.q + 2], a_st[att.STATE.q + 3])
    # world-frame specific-force integral for the tilt reference. The raw accelerometer, not
    # a_m − b̂_a: with b̂_a inside, a tilt error and a matching b̂_a error would hide each other
    fw = att.mat_vec(att.rot_tuple(q), acc)
    for i in range(3):
        es[ES.c + i] += fw[i] * dt
    lp = min(1.0, dt / 0.5)
    for i in range(2):
        es[ES.fh + i] += lp * (fw[i] - es[ES.fh + i])
    if gnss_instant:
        # a GNSS sampling instant: remember C for the fix taken now (it arrives after the latency)
        head = int(es[ES.c_head])
        base = ES.c_ring + head * C_SLOT
        es[base] = t
        for i in range(3):
            es[base + 1 + i] = es[ES.c + i]
            es[base + 4 + i] = es[ES.d + i]
        es[ES.c_head] = (head + 1) % C_SLOTS
    if es[ES.pos_ready] > 0.0:
        pos.position_predict(p_st, p_prm, q, acc, dt, hist)
    return es_aided


@njit
def _gnss_tick(t, gnss_s, prm, st, hist):
    """A GNSS message: the readiness gate, the filter's correction (or its seeding), the readiness checks."""
    a_st = st[STATE.att:STATE.pos]
    p_st = st[STATE.pos:STATE.est]
    r_prm = prm[PARAMS.ready:PARAMS.size]
    r_st = st[STATE.ready:STATE.size]
    # the drift limits apply at rest before the first readiness (pre-flight, as PX4 checks them when landed)
    at_rest = a_st[att.STATE.rest] > 0.0 and math.isnan(r_st[rdy.STATE.t_first_ready])
    good = rdy.readiness_gnss(r_prm, r_st, t, gnss_s[gnss.OUT.fix], gnss_s[gnss.OUT.n_sat], gnss_s[gnss.OUT.hdop],
                              gnss_s[gnss.OUT.vel:gnss.OUT.vel + 3], at_rest)
    if _gnss_fuse(t, gnss_s, prm, st, hist, good):
        rdy.readiness_innovation(r_prm, r_st, t, rdy.CHECK.pos, math.hypot(p_st[pos.STATE.innov_p], p_st[pos.STATE.innov_p + 1]))
        nv = math.hypot(p_st[pos.STATE.innov_v], p_st[pos.STATE.innov_v + 1])
        if math.isfinite(nv):
            rdy.readiness_innovation(r_prm, r_st, t, rdy.CHECK.vel, nv)
    rdy.readiness_update(r_prm, r_st, t)


@njit
def _gnss_fuse(t, gnss_s, prm, st, hist, good):
    """The position filter's part of a GNSS message; True if it formed an innovation (a correction).
    The filter is seeded by a fix that passes the readiness gate (``good``) and that the good fixes before it
    confirm (``readiness.readiness_seed``)."""
    ep = prm[PARAMS.est:PARAMS.size]
    es = st[STATE.est:STATE.size]
    a_st = st[STATE.att:STATE.pos]
    p_st = st[STATE.pos:STATE.est]
    p_prm = prm[PARAMS.pos:PARAMS.att_moving]
    if gnss_s[gnss.OUT.fix] < 2.5 or a_st[att.STATE.init] == 0.0 or (es[ES.pos_ready] == 0.0 and not good):
        return False
    p_meas = gnss_s[gnss.OUT.pos:gnss.OUT.pos + 3]  # views: only read
    v_meas = gnss_s[gnss.OUT.vel:gnss.OUT.vel + 3]
    q = a_st[att.STATE.q:att.STATE.q + 4]
    if es[ES.pos_ready] == 0.0:
        # the seed: a good fix confirmed by the good fixes before it (one outlier must not place the filter)
        if not rdy.readiness_seed(prm[PARAMS.ready:PARAMS.size], st[STATE.ready:STATE.size], t, p_meas, v_meas):
            return False
        # start the position filter at the agreeing fixes' mean, moved forward by the latency
        lat = ep[EST_PARAMS.latency]
        seed_p = st[STATE.ready + rdy.STATE.seed_mean:STATE.ready + rdy.STATE.seed_mean + 3]
        for i in range(3):
            v0 = v_meas[i] if math.isfinite(v_meas[i]) else 0.0  # a receiver (a log) may not report velocity
            p_st[pos.STATE.p + i] = seed_p[i] + v0 * lat
            p_st[pos.STATE.v + i] = v0
        if es[ES.landed] > 0.0:
            # on the ground where it was placed: the height origin is the ground (PX4 at arming), not the
            # receiver's height, which is ~1 m off; the barometer is referenced to it at its first sample
            if math.isnan(es[ES.ground_z]):
                es[ES.ground_z] = es[ES.prior + 2]
            p_st[pos.STATE.p + 2] = es[ES.ground_z]
            p_st[pos.STATE.v + 2] = 0.0
        p_st[pos.STATE.gnss_ever] = 1.0
        p_st[pos.STATE.t_gnss] = p_st[pos.STATE.t]
        es[ES.pos_ready] = 1.0
        es[ES.t_fix] = t
        formed = False
    else:
        code = pos.position_gnss(p_st, p_prm, q, p_meas, v_meas, ep[EST_PARAMS.use_gnss_vel] > 0.0, True, hist)
        formed = True
        if code == 1:
            return formed  # rejected: neither its position nor its velocity is trusted
        es[ES.t_fix] = t
        if ep[EST_PARAMS.tilt_aiding] > 0.0:
            # the tilt reference already matches R̂ a_m to the GNSS: the horizontal (world) part of an
            # accelerometer bias is absorbed by the attitude. A second integrator on the same error
            # (the position filter's b̂_a) would random-walk against it, so keep only its vertical part.
            R = att.rot_tuple(q)
            bw = att.mat_vec(R, p_st[pos.STATE.ba:pos.STATE.ba + 3])
            bb = att.mat_t_vec(R, (0.0, 0.0, bw[2]))
            for i in range(3):
                p_st[pos.STATE.ba + i] = bb[i]
    if ep[EST_PARAMS.tilt_aiding] > 0.0:
        _tilt_from_fix(ep, es, t, gnss_s[gnss.OUT.t], v_meas)
    return formed


@njit
def quad_nav_update(t, gnss_instant, imu_dt, imu_s, mag_s, gnss_s, baro_s, prm, st, hist, out):
    """Feed one instant's sensor samples to the quadrotor navigation; write the estimate ``out`` (``EST.size``).

    ``imu_s``/``mag_s``/``gnss_s``/``baro_s``: the sensors' sample records (``sensors.imu.OUT_*``, …), each
    used only if its ``OUT.new`` flag is set; ``imu_dt`` s: the IMU sample period; ``gnss_instant``: the
    receiver takes a fix at this IMU sample (the tilt reference stores its specific-force integral for it).
    ``prm``/``st``/``hist``: ``quad_nav_params``/``quad_nav_state``/``position.new_history``."""
    es = st[STATE.est:STATE.size]
    if mag_s[mag.OUT.new] > 0.0:
        es[ES.mag_pending] = 1.0
    new_imu = imu_s[imu.OUT.new] > 0.0
    new_gnss = gnss_s[gnss.OUT.new] > 0.0
    new_baro = baro_s[baro.OUT.new] > 0.0
    if not (new_imu or new_gnss or new_baro) and out[EST.valid] > 0.0:
        # no sample reached the filters (say a fix taken, not yet delivered): the estimate written on
        # the last step is still exact, only the time since the fix moves. Before ``valid`` (``out``
        # may not have been written yet) the whole estimate is written every step.
        out[EST.t_since_fix] = t - es[ES.t_fix]
        return
    if new_imu:
        out[EST.tilt_aided] = _imu_tick(t, gnss_instant, imu_dt, imu_s, mag_s, prm, st, hist)
    if new_gnss:
        _gnss_tick(t, gnss_s, prm, st, hist)
    p_st = st[STATE.pos:STATE.est]
    a_st = st[STATE.att:STATE.pos]
    if new_baro and es[ES.pos_ready] > 0.0:
        if es[ES.landed] > 0.0:
            # resting on the ground: the height is the ground's (a vehicle that started in the air takes the
            # height it touched down at as the ground)
            if math.isnan(es[ES.ground_z]):
                es[ES.ground_z] = p_st[pos.STATE.p + 2]
            k_ref = min(1.0, prm[PARAMS.pos + pos.PARAMS.t_baro] / GROUND_BARO_TAU)
            pos.position_ground(p_st, prm[PARAMS.pos:PARAMS.att_moving], a_st[att.STATE.q:att.STATE.q + 4],
                                baro_s[baro.OUT.alt], es[ES.ground_z], k_ref, hist)
        else:
            p_st[pos.STATE.grounded] = 0.0
            pos.position_baro(p_st, prm[PARAMS.pos:PARAMS.att_moving], a_st[att.STATE.q:att.STATE.q + 4],
                              baro_s[baro.OUT.alt])
        if not math.isnan(p_st[pos.STATE.innov_h]):
            rdy.readiness_innovation(prm[PARAMS.ready:PARAMS.size], st[STATE.ready:STATE.size], t, rdy.CHECK.hgt,
                                     p_st[pos.STATE.innov_h])
    _write_quad_out(t, st, out)


@njit
def _prior_quat(yaw):
    return (math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw))


@njit
def write_quad_prior(st, out):
    """Before the filters are seeded the estimate is the pose the vehicle was placed at, at rest."""
    es = st[STATE.est:STATE.size]
    a_st = st[STATE.att:STATE.pos]
    if es[ES.pos_ready] == 0.0:
        for i in range(3):
            out[EST.p + i] = es[ES.prior + i]
            out[EST.v + i] = 0.0
    if a_st[att.STATE.init] == 0.0:
        qp = _prior_quat(es[ES.prior + 3])
        for i in range(4):
            out[EST.q + i] = qp[i]
        out[EST.psi] = es[ES.prior + 3]
    out[EST.speed] = math.sqrt(out[EST.v] ** 2 + out[EST.v + 1] ** 2)


@njit
def _write_quad_out(t, st, out):
    es = st[STATE.est:STATE.size]
    a_st = st[STATE.att:STATE.pos]
    p_st = st[STATE.pos:STATE.est]
    r_st = st[STATE.ready:STATE.size]
    for i in range(4):
        out[EST.q + i] = a_st[att.STATE.q + i]
    for i in range(3):
        out[EST.p + i] = p_st[pos.STATE.p + i]
        out[EST.v + i] = p_st[pos.STATE.v + i]
        out[EST.w + i] = es[ES.gyro + i]
        out[EST.gyro_bias + i] = a_st[att.STATE.bias + i]
        out[EST.acc_bias + i] = p_st[pos.STATE.ba + i]
        out[EST.reset_dp + i] = p_st[pos.STATE.reset_dp + i]
    ready = a_st[att.STATE.init] > 0.0 and es[ES.pos_ready] > 0.0
    out[EST.valid] = 1.0 if ready else 0.0
    out[EST.degraded] = p_st[pos.STATE.degraded] if ready else 1.0
    out[EST.t_since_fix] = t - es[ES.t_fix]
    out[EST.reset_count] = p_st[pos.STATE.reset_count]
    out[EST.psi] = att.yaw_of_quat(a_st[att.STATE.q:att.STATE.q + 4])
    out[EST.speed] = math.sqrt(out[EST.v] ** 2 + out[EST.v + 1] ** 2)
    if not ready:
        write_quad_prior(st, out)
    nav_ready = ready and r_st[rdy.STATE.ready] > 0.0
    out[EST.nav_ready] = 1.0 if nav_ready else 0.0
    out[EST.nav_ready_t] = r_st[rdy.STATE.t_ready] if nav_ready else np.nan


@njit
def quad_nav_age(t, st, out):
    """No sample at ``t``: the estimate stands, only the time since the last accepted fix moves."""
    out[EST.t_since_fix] = t - st[STATE.est + ES.t_fix]


@njit
def quad_nav_run(T, DT, GNSS_INSTANT, IMU, MAG, GNSS, BARO, prm, st, hist, out, log):
    """``quad_nav_update`` over N instants of recorded samples: row k of ``IMU``/``MAG``/``GNSS``/``BARO`` (each
    (N, the sensor's ``OUT.size``)) is what arrived at ``T[k]`` (flagged by its ``OUT.new``), ``DT[k]`` the IMU
    period; row k of ``log`` (N, ``EST.size``) = the estimate after it."""
    for k in range(T.shape[0]):
        quad_nav_update(T[k], GNSS_INSTANT[k], DT[k], IMU[k], MAG[k], GNSS[k], BARO[k], prm, st, hist, out)
        for j in range(EST.size):
            log[k, j] = out[j]
