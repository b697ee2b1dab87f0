"""Navigation readiness: is a robot's own navigation initialised and converged? (SAFETY_SPEC §7)

A small state machine per robot, packed in float64 arrays so that it lives inside an estimator's state
(``sim.estimated_state`` keeps it at ``QS.nav_ready`` / ``GS.nav_ready``) and is updated by the compiled estimator
step at its sensor events:

1. **GNSS gate** (PX4 EKF2 ``EKF2_REQ_*`` defaults), checked on every GNSS message: 3-D fix, at least
   ``min_sats`` satellites, DOP ≤ ``max_pdop``, EPH ≤ ``max_eph`` m, EPV ≤ ``max_epv`` m, speed accuracy
   ≤ ``max_sacc`` m/s and, while the robot is known to be at rest, the low-passed GNSS speed (the drift)
   ≤ ``max_drift_h`` / ``max_drift_v`` m/s. Simplified to what ``sensors.gnss`` simulates: the receiver
   reports its fix type, satellite count and HDOP (used in place of PDOP, which it does not report; HDOP ≤
   PDOP, so this is the weaker test); it reports no per-fix EPH/EPV/speed accuracy, so the receiver's
   configured 1σ figures stand for them (a receiver configured worse than the limits never passes). The
   gate must hold continuously for ``gnss_hold_s`` (``EKF2_REQ_GPS_H`` = 10 s); any failing message
   restarts the count.
2. **Estimator checks**, once the GNSS hold is complete: the low-passed innovation test ratios
   ``|ν| / (gate·σ_ν)`` (first order, ``ratio_tau_s``) of the horizontal position, the horizontal velocity
   and the height are ≤ 0.5, 0.5 and 1.0 (``COM_ARM_EKF_POS``/``VEL``/``HGT``) continuously for
   ``estimator_hold_s`` (1 s) ⇒ ``ready``, with the time it happened. A kind with no innovation (a ground
   robot has no height channel) is not checked. The yaw ratio, IMU disagreement and σ limits of §7 are
   not checked: the estimators here are complementary filters without a covariance or a second IMU.
3. **Seeding** (``readiness_seed``): a filter is seeded only by a good fix that the ``seed_confirm_fixes`` good
   fixes before it confirm: each within ``seed_gate_sigma`` of the difference's accuracy (√2·EPH horizontally,
   √2·EPV vertically, the receiver's figures; the earlier fix moved on by its velocity). The seed is the mean of
   the agreeing fixes (moved on to the last one's time), which halves the white noise's variance with two. One
   fix is never trusted
   alone: a receiver outlier (a 10 m jump) taken as the seed puts the height metres off, which the barometer then
   keeps, and a drone flying a few metres up hits the ground. PX4's EKF2 likewise fuses GNSS only after its
   quality checks pass; consecutive fixes share their slow error, so they agree to the white noise. One
   confirming fix is the default: the seed is the later fix of an agreeing pair, so it is an outlier only if
   two outliers in a row agree (``sensors.gnss``'s outliers are independent single-epoch jumps); a receiver
   whose glitches last several epochs wants more.
4. **Loss**: no good GNSS message for more than ``dropout_limit_s`` (``EKF2_NOAID_TOUT`` = 5 s of dead
   reckoning) ⇒ ``ready`` False; regaining it needs the whole gate hold and the estimator checks again.

Robots on motion capture or the truth do not run this: they are ready at t ≥ 0 (``nav_ready_flags``).

Kernels::

    readiness_gnss(prm, st, t, fix, n_sat, hdop, vel, at_rest) -> bool   every GNSS message; True: good fix
    readiness_innovation(prm, st, t, kind, nu) -> None                   kind CHECK.pos, CHECK.vel (|ν| m, m/s), CHECK.hgt
    readiness_update(prm, st, t) -> None                                 after the above; the state machine
    readiness_seed(prm, st, t, pos, vel) -> bool                          a good fix offered as the seed; True: seed
                                                                         at st[STATE.seed_mean:STATE.seed_mean + 3]
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarmgnc.core.errors import UserError
from swarmgnc.core.jit import njit
from swarmgnc.core.layout import Layout, pack

# ---- parameters ------------------------------------------------------------------------------------
PARAMS = Layout(
    "readiness_params",
    gnss_hold_s=1,  # s: GNSS gate held this long
    min_sats=1,
    max_pdop=1,
    max_eph_m=1,  # m
    max_epv_m=1,  # m
    max_sacc_mps=1,  # m/s
    max_drift_h_mps=1,  # m/s, at rest
    max_drift_v_mps=1,
    eph_m=1,  # the receiver's horizontal accuracy (m, 1σ), standing for its reported EPH
    epv_m=1,
    sacc_mps=1,  # m/s
    gate_sigma=1,  # innovation gate in σ (EKF2_GPS_P_GATE, _V_GATE, _BARO_GATE = 5)
    sigma=3,  # 3: σ_ν of position (m), velocity (m/s), height (m)
    ratio_max=3,  # 3: test-ratio limits, position, velocity, height
    ratio_tau_s=1,  # s: low-pass of the test ratios
    estimator_hold_s=1,  # s
    dropout_limit_s=1,  # s
    drift_tau_s=1,  # s: low-pass of the GNSS velocity for the drift check
    seed_confirm_fixes=1,  # earlier good fixes that must agree with the seeding fix
    seed_gate_sigma=1,  # their agreement gate, in σ of the difference of two fixes
)

# the three checks (the components of STATE.lp, lp_t): position, velocity, height innovations
CHECK = Layout("readiness_checks", pos=1, vel=1, hgt=1)

# ---- state ----------------------------------------------------------------------------------------------
STATE = Layout(
    "readiness_state",
    ready=1,  # 1 while navigation is ready
    t_ready=1,  # time of the latest rise of STATE.ready (NaN: never)
    t_first_ready=1,  # time of the first rise (NaN: never)
    n_lost=1,  # times readiness was lost
    gate_t0=1,  # start of the current run of good GNSS messages (NaN: none)
    t_good=1,  # time of the last good GNSS message (−inf: none)
    est_t0=1,  # start of the current run of small test ratios after the hold (NaN: none)
    lp=3,  # 3: low-passed test ratios, position, velocity, height
    lp_t=3,  # 3: time of each ratio's last sample (NaN: no sample yet)
    drift=3,  # 3: low-passed GNSS velocity (m/s, NED)
    drift_t=1,  # time of its last sample (NaN: none)
    gate_ok=1,  # the last GNSS message passed the gate
    seed_n=1,  # consecutive mutually consistent good fixes offered for seeding so far
    seed_t=1,  # time of the last of them
    seed_p=3,  # 3: its position (NED m)
    seed_v=3,  # 3: its velocity (NED m/s; NaN: none)
    seed_mean=3,  # 3: the mean of the run's fixes, each moved on to STATE.seed_t by its velocity: the seed (NED m)
)


@dataclass
class ReadinessParams:
    """Navigation readiness limits (SAFETY_SPEC §7; PX4 EKF2/commander defaults). ``eph_m``/``epv_m``/
    ``sacc_mps`` are the receiver's own accuracy figures (1σ) and ``sigma_*`` the innovation σ; the
    estimator configs fill both from the sensor models (``for_receiver``)."""

    gnss_hold_s: float = 10.0
    min_sats: float = 6.0
    max_pdop: float = 2.5
    max_eph_m: float = 3.0
    max_epv_m: float = 5.0
    max_sacc_mps: float = 0.5
    max_drift_h_mps: float = 0.1
    max_drift_v_mps: float = 0.2
    eph_m: float = 0.45
    epv_m: float = 0.9
    sacc_mps: float = 0.05
    gate_sigma: float = 5.0
    sigma_pos_m: float = 0.45
    sigma_vel_mps: float = 0.05
    sigma_hgt_m: float = 0.1
    max_ratio_pos: float = 0.5
    max_ratio_vel: float = 0.5
    max_ratio_hgt: float = 1.0
    ratio_tau_s: float = 1.0
    estimator_hold_s: float = 1.0
    dropout_limit_s: float = 5.0
    drift_tau_s: float = 1.0
    seed_confirm_fixes: int = 1
    seed_gate_sigma: float = 3.0

    def __post_init__(self):
        for name, v in vars(self).items():
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise UserError(f"navigation.readiness.{name}: must be a finite number >= 0, got {v!r}")
        if self.seed_confirm_fixes != int(self.seed_confirm_fixes):
            raise UserError(f"navigation.readiness.seed_confirm_fixes: must be a whole number, got "
                            f"{self.seed_confirm_fixes!r}")
        for name in ("gate_sigma", "sigma_pos_m", "sigma_vel_mps", "sigma_hgt_m", "ratio_tau_s", "drift_tau_s",
                     "seed_gate_sigma"):
            if getattr(self, name) <= 0:
                raise UserError(f"navigation.readiness.{name}: must be positive, got {getattr(self, name)!r}")

    @classmethod
    def for_receiver(cls, gnss_params, height_sigma_m: float = 0.1, **overrides) -> "ReadinessParams":
        """Defaults with the receiver's accuracy and the innovation σ taken from a ``GnssParams``."""
        g = gnss_params
        sig_h = math.hypot(g.pos_noise_h, g.gm_sigma_h)
        vals = dict(eph_m=sig_h, epv_m=math.hypot(g.pos_noise_v, g.gm_sigma_v), sacc_mps=g.vel_noise_h,
                    sigma_pos_m=max(sig_h, 1e-3), sigma_vel_mps=max(g.vel_noise_h, 1e-3),
                    sigma_hgt_m=max(height_sigma_m, 1e-3))
        vals.update(overrides)
        return cls(**vals)

    def to_array(self) -> np.ndarray:
        return pack(PARAMS, self, sigma=(self.sigma_pos_m, self.sigma_vel_mps, self.sigma_hgt_m), ratio_max=(self.max_ratio_pos, self.max_ratio_vel, self.max_ratio_hgt))


def new_state() -> np.ndarray:
    s = np.zeros(STATE.size)
    s[STATE.t_ready] = np.nan
    s[STATE.t_first_ready] = np.nan
    s[STATE.gate_t0] = np.nan
    s[STATE.t_good] = -np.inf
    s[STATE.est_t0] = np.nan
    s[STATE.lp_t:STATE.lp_t + 3] = np.nan
    s[STATE.drift_t] = np.nan
    s[STATE.seed_t] = np.nan
    s[STATE.seed_p:STATE.seed_mean + 3] = np.nan
    return s


@njit
def _lowpass(old, new, dt, tau):
    return old + (1.0 - math.exp(-dt / tau)) * (new - old)


@njit
def readiness_gnss(prm, st, t, fix, n_sat, hdop, vel, at_rest):
    """One GNSS message at time ``t`` (fix type, satellites, HDOP, NED velocity ``vel``): the gate. ``at_rest``:
    the robot is known not to move (then the drift limits apply). Returns True for a good fix."""
    good = fix > 2.5 and n_sat >= prm[PARAMS.min_sats] and hdop <= prm[PARAMS.max_pdop] \
        and prm[PARAMS.eph_m] <= prm[PARAMS.max_eph_m] and prm[PARAMS.epv_m] <= prm[PARAMS.max_epv_m] and prm[PARAMS.sacc_mps] <= prm[PARAMS.max_sacc_mps]
    if good and math.isfinite(vel[0]) and math.isfinite(vel[1]) and math.isfinite(vel[2]):
        if math.isnan(st[STATE.drift_t]):
            for i in range(3):
                st[STATE.drift + i] = vel[i]
        else:
            for i in range(3):
                st[STATE.drift + i] = _lowpass(st[STATE.drift + i], vel[i], t - st[STATE.drift_t], prm[PARAMS.drift_tau_s])
        st[STATE.drift_t] = t
        if at_rest and (math.hypot(st[STATE.drift], st[STATE.drift + 1]) > prm[PARAMS.max_drift_h_mps]
                        or abs(st[STATE.drift + 2]) > prm[PARAMS.max_drift_v_mps]):
            good = False
    elif not good:
        st[STATE.drift_t] = np.nan  # the drift filter restarts with the next good fix
    if good:
        if math.isnan(st[STATE.gate_t0]):
            st[STATE.gate_t0] = t
        st[STATE.t_good] = t
        st[STATE.gate_ok] = 1.0
    else:
        st[STATE.gate_t0] = np.nan
        st[STATE.gate_ok] = 0.0
        st[STATE.seed_n] = 0.0  # a failing message breaks the run of consistent seeding fixes
    return good


@njit
def _seed_gap(st, i, p, dt):
    """Axis ``i``: the new fix minus the previous one moved on by its velocity (if it had one)."""
    v = st[STATE.seed_v + i]
    return p - st[STATE.seed_p + i] - (v * dt if math.isfinite(v) else 0.0)


@njit
def readiness_seed(prm, st, t, pos, vel):
    """A good fix (NED position ``pos``, velocity ``vel`` or NaN) offered at time ``t`` to seed a filter: True when
    it and the ``PARAMS.seed_confirm_fixes`` good fixes before it agree pairwise (module docstring, item 3). A fix that
    disagrees with the one before starts a new run, so a lone outlier costs a few fixes, never the seed."""
    agree = False
    if st[STATE.seed_n] > 0.0:
        dt = t - st[STATE.seed_t]
        dx = _seed_gap(st, 0, pos[0], dt)
        dy = _seed_gap(st, 1, pos[1], dt)
        dz = _seed_gap(st, 2, pos[2], dt)
        k = prm[PARAMS.seed_gate_sigma] * math.sqrt(2.0)
        agree = math.hypot(dx, dy) <= k * prm[PARAMS.eph_m] and abs(dz) <= k * prm[PARAMS.epv_m]
    n = st[STATE.seed_n] if agree else 0.0  # fixes in the run before this one
    for i in range(3):
        if n > 0.0:
            v = st[STATE.seed_v + i]
            moved = st[STATE.seed_mean + i] + (v * (t - st[STATE.seed_t]) if math.isfinite(v) else 0.0)
            st[STATE.seed_mean + i] = (n * moved + pos[i]) / (n + 1.0)
        else:
            st[STATE.seed_mean + i] = pos[i]
    st[STATE.seed_n] = n + 1.0
    st[STATE.seed_t] = t
    for i in range(3):
        st[STATE.seed_p + i] = pos[i]
        st[STATE.seed_v + i] = vel[i]
    return st[STATE.seed_n] >= prm[PARAMS.seed_confirm_fixes] + 1.0 - 1e-9


@njit
def readiness_innovation(prm, st, t, kind, nu):
    """An innovation magnitude ``nu`` of ``kind`` (CHECK.pos m, CHECK.vel m/s, CHECK.hgt m) at time ``t``: its low-passed
    test ratio |ν| / (gate σ_ν)."""
    ratio = abs(nu) / (prm[PARAMS.gate_sigma] * prm[PARAMS.sigma + kind])
    if not math.isfinite(ratio):
        return
    if math.isnan(st[STATE.lp_t + kind]):
        st[STATE.lp + kind] = ratio
    else:
        st[STATE.lp + kind] = _lowpass(st[STATE.lp + kind], ratio, t - st[STATE.lp_t + kind], prm[PARAMS.ratio_tau_s])
    st[STATE.lp_t + kind] = t


@njit
def _ratios_small(prm, st):
    if math.isnan(st[STATE.lp_t + CHECK.pos]):
        return False  # no position innovation yet: the filter has not been seeded
    for k in range(3):
        if not math.isnan(st[STATE.lp_t + k]) and st[STATE.lp + k] > prm[PARAMS.ratio_max + k]:
            return False
    return True


@njit
def readiness_update(prm, st, t):
    """The state machine at time ``t`` (after this step's ``readiness_gnss`` / ``readiness_innovation``)."""
    if st[STATE.ready] > 0.0:
        if t - st[STATE.t_good] > prm[PARAMS.dropout_limit_s]:
            st[STATE.ready] = 0.0
            st[STATE.n_lost] += 1.0
            st[STATE.est_t0] = np.nan
        return
    held = not math.isnan(st[STATE.gate_t0]) and t - st[STATE.gate_t0] >= prm[PARAMS.gnss_hold_s] - 1e-9
    if held and _ratios_small(prm, st):
        if math.isnan(st[STATE.est_t0]):
            st[STATE.est_t0] = t
        if t - st[STATE.est_t0] >= prm[PARAMS.estimator_hold_s] - 1e-9:
            st[STATE.ready] = 1.0
            st[STATE.t_ready] = t
            if math.isnan(st[STATE.t_first_ready]):
                st[STATE.t_first_ready] = t
    else:
        st[STATE.est_t0] = np.nan


@njit
def readiness_set_ready(st, t):
    """Ready at once (motion capture, truth, or a test)."""
    st[STATE.ready] = 1.0
    st[STATE.t_ready] = t
    st[STATE.t_first_ready] = t
