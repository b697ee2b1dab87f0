"""Navigation readiness: is a robot's own navigation initialised and converged? (SAFETY_SPEC §7)

A small state machine per robot, packed in float64 arrays so that it lives inside an estimator's state
(``sim.estimated_state`` keeps it at ``QS_READY`` / ``GS_READY``) and is updated by the compiled estimator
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
    readiness_innovation(prm, st, t, kind, nu) -> None                   kind K_POS, K_VEL (|ν| m, m/s), K_HGT
    readiness_update(prm, st, t) -> None                                 after the above; the state machine
    readiness_seed(prm, st, t, pos, vel) -> bool                          a good fix offered as the seed; True: seed
                                                                         at st[S_SEED_MEAN:S_SEED_MEAN + 3]
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarmgnc.core.errors import UserError
from swarmgnc.core.jit import njit

# ---- parameters ------------------------------------------------------------------------------------
P_HOLD = 0  # s: GNSS gate held this long
P_MIN_SATS = 1
P_MAX_PDOP = 2
P_MAX_EPH = 3  # m
P_MAX_EPV = 4  # m
P_MAX_SACC = 5  # m/s
P_MAX_DRIFT_H = 6  # m/s, at rest
P_MAX_DRIFT_V = 7
P_EPH = 8  # the receiver's horizontal accuracy (m, 1σ), standing for its reported EPH
P_EPV = 9
P_SACC = 10  # m/s
P_GATE = 11  # innovation gate in σ (EKF2_GPS_P_GATE, _V_GATE, _BARO_GATE = 5)
P_SIGMA = 12  # 3: σ_ν of position (m), velocity (m/s), height (m)
P_RATIO_MAX = 15  # 3: test-ratio limits, position, velocity, height
P_RATIO_TAU = 18  # s: low-pass of the test ratios
P_EST_HOLD = 19  # s
P_DROPOUT_LIMIT = 20  # s
P_DRIFT_TAU = 21  # s: low-pass of the GNSS velocity for the drift check
P_SEED_CONFIRM = 22  # earlier good fixes that must agree with the seeding fix
P_SEED_GATE = 23  # their agreement gate, in σ of the difference of two fixes
N_PARAMS = 24

K_POS = 0
K_VEL = 1
K_HGT = 2

# ---- state ----------------------------------------------------------------------------------------------
S_READY = 0  # 1 while navigation is ready
S_T_READY = 1  # time of the latest rise of S_READY (NaN: never)
S_T_FIRST_READY = 2  # time of the first rise (NaN: never)
S_N_LOST = 3  # times readiness was lost
S_GATE_T0 = 4  # start of the current run of good GNSS messages (NaN: none)
S_T_GOOD = 5  # time of the last good GNSS message (−inf: none)
S_EST_T0 = 6  # start of the current run of small test ratios after the hold (NaN: none)
S_LP = 7  # 3: low-passed test ratios, position, velocity, height
S_LP_T = 10  # 3: time of each ratio's last sample (NaN: no sample yet)
S_DRIFT = 13  # 3: low-passed GNSS velocity (m/s, NED)
S_DRIFT_T = 16  # time of its last sample (NaN: none)
S_GATE_OK = 17  # the last GNSS message passed the gate
S_SEED_N = 18  # consecutive mutually consistent good fixes offered for seeding so far
S_SEED_T = 19  # time of the last of them
S_SEED_P = 20  # 3: its position (NED m)
S_SEED_V = 23  # 3: its velocity (NED m/s; NaN: none)
S_SEED_MEAN = 26  # 3: the mean of the run's fixes, each moved on to S_SEED_T by its velocity: the seed (NED m)
N_STATE = 29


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
        a = np.zeros(N_PARAMS)
        a[P_HOLD] = self.gnss_hold_s
        a[P_MIN_SATS] = self.min_sats
        a[P_MAX_PDOP] = self.max_pdop
        a[P_MAX_EPH] = self.max_eph_m
        a[P_MAX_EPV] = self.max_epv_m
        a[P_MAX_SACC] = self.max_sacc_mps
        a[P_MAX_DRIFT_H] = self.max_drift_h_mps
        a[P_MAX_DRIFT_V] = self.max_drift_v_mps
        a[P_EPH] = self.eph_m
        a[P_EPV] = self.epv_m
        a[P_SACC] = self.sacc_mps
        a[P_GATE] = self.gate_sigma
        a[P_SIGMA:P_SIGMA + 3] = (self.sigma_pos_m, self.sigma_vel_mps, self.sigma_hgt_m)
        a[P_RATIO_MAX:P_RATIO_MAX + 3] = (self.max_ratio_pos, self.max_ratio_vel, self.max_ratio_hgt)
        a[P_RATIO_TAU] = self.ratio_tau_s
        a[P_EST_HOLD] = self.estimator_hold_s
        a[P_DROPOUT_LIMIT] = self.dropout_limit_s
        a[P_DRIFT_TAU] = self.drift_tau_s
        a[P_SEED_CONFIRM] = self.seed_confirm_fixes
        a[P_SEED_GATE] = self.seed_gate_sigma
        return a


def new_state() -> np.ndarray:
    s = np.zeros(N_STATE)
    s[S_T_READY] = np.nan
    s[S_T_FIRST_READY] = np.nan
    s[S_GATE_T0] = np.nan
    s[S_T_GOOD] = -np.inf
    s[S_EST_T0] = np.nan
    s[S_LP_T:S_LP_T + 3] = np.nan
    s[S_DRIFT_T] = np.nan
    s[S_SEED_T] = np.nan
    s[S_SEED_P:S_SEED_MEAN + 3] = np.nan
    return s


@njit
def _lowpass(old, new, dt, tau):
    return old + (1.0 - math.exp(-dt / tau)) * (new - old)


@njit
def readiness_gnss(prm, st, t, fix, n_sat, hdop, vel, at_rest):
    """One GNSS message at time ``t`` (fix type, satellites, HDOP, NED velocity ``vel``): the gate. ``at_rest``:
    the robot is known not to move (then the drift limits apply). Returns True for a good fix."""
    good = fix > 2.5 and n_sat >= prm[P_MIN_SATS] and hdop <= prm[P_MAX_PDOP] \
        and prm[P_EPH] <= prm[P_MAX_EPH] and prm[P_EPV] <= prm[P_MAX_EPV] and prm[P_SACC] <= prm[P_MAX_SACC]
    if good and math.isfinite(vel[0]) and math.isfinite(vel[1]) and math.isfinite(vel[2]):
        if math.isnan(st[S_DRIFT_T]):
            for i in range(3):
                st[S_DRIFT + i] = vel[i]
        else:
            for i in range(3):
                st[S_DRIFT + i] = _lowpass(st[S_DRIFT + i], vel[i], t - st[S_DRIFT_T], prm[P_DRIFT_TAU])
        st[S_DRIFT_T] = t
        if at_rest and (math.hypot(st[S_DRIFT], st[S_DRIFT + 1]) > prm[P_MAX_DRIFT_H]
                        or abs(st[S_DRIFT + 2]) > prm[P_MAX_DRIFT_V]):
            good = False
    elif not good:
        st[S_DRIFT_T] = np.nan  # the drift filter restarts with the next good fix
    if good:
        if math.isnan(st[S_GATE_T0]):
            st[S_GATE_T0] = t
        st[S_T_GOOD] = t
        st[S_GATE_OK] = 1.0
    else:
        st[S_GATE_T0] = np.nan
        st[S_GATE_OK] = 0.0
        st[S_SEED_N] = 0.0  # a failing message breaks the run of consistent seeding fixes
    return good


@njit
def _seed_gap(st, i, p, dt):
    """Axis ``i``: the new fix minus the previous one moved on by its velocity (if it had one)."""
    v = st[S_SEED_V + i]
    return p - st[S_SEED_P + i] - (v * dt if math.isfinite(v) else 0.0)


@njit
def readiness_seed(prm, st, t, pos, vel):
    """A good fix (NED position ``pos``, velocity ``vel`` or NaN) offered at time ``t`` to seed a filter: True when
    it and the ``P_SEED_CONFIRM`` good fixes before it agree pairwise (module docstring, item 3). A fix that
    disagrees with the one before starts a new run, so a lone outlier costs a few fixes, never the seed."""
    agree = False
    if st[S_SEED_N] > 0.0:
        dt = t - st[S_SEED_T]
        dx = _seed_gap(st, 0, pos[0], dt)
        dy = _seed_gap(st, 1, pos[1], dt)
        dz = _seed_gap(st, 2, pos[2], dt)
        k = prm[P_SEED_GATE] * math.sqrt(2.0)
        agree = math.hypot(dx, dy) <= k * prm[P_EPH] and abs(dz) <= k * prm[P_EPV]
    n = st[S_SEED_N] if agree else 0.0  # fixes in the run before this one
    for i in range(3):
        if n > 0.0:
            v = st[S_SEED_V + i]
            moved = st[S_SEED_MEAN + i] + (v * (t - st[S_SEED_T]) if math.isfinite(v) else 0.0)
            st[S_SEED_MEAN + i] = (n * moved + pos[i]) / (n + 1.0)
        else:
            st[S_SEED_MEAN + i] = pos[i]
    st[S_SEED_N] = n + 1.0
    st[S_SEED_T] = t
    for i in range(3):
        st[S_SEED_P + i] = pos[i]
        st[S_SEED_V + i] = vel[i]
    return st[S_SEED_N] >= prm[P_SEED_CONFIRM] + 1.0 - 1e-9


@njit
def readiness_innovation(prm, st, t, kind, nu):
    """An innovation magnitude ``nu`` of ``kind`` (K_POS m, K_VEL m/s, K_HGT m) at time ``t``: its low-passed
    test ratio |ν| / (gate σ_ν)."""
    ratio = abs(nu) / (prm[P_GATE] * prm[P_SIGMA + kind])
    if not math.isfinite(ratio):
        return
    if math.isnan(st[S_LP_T + kind]):
        st[S_LP + kind] = ratio
    else:
        st[S_LP + kind] = _lowpass(st[S_LP + kind], ratio, t - st[S_LP_T + kind], prm[P_RATIO_TAU])
    st[S_LP_T + kind] = t


@njit
def _ratios_small(prm, st):
    if math.isnan(st[S_LP_T + K_POS]):
        return False  # no position innovation yet: the filter has not been seeded
    for k in range(3):
        if not math.isnan(st[S_LP_T + k]) and st[S_LP + k] > prm[P_RATIO_MAX + k]:
            return False
    return True


@njit
def readiness_update(prm, st, t):
    """The state machine at time ``t`` (after this step's ``readiness_gnss`` / ``readiness_innovation``)."""
    if st[S_READY] > 0.0:
        if t - st[S_T_GOOD] > prm[P_DROPOUT_LIMIT]:
            st[S_READY] = 0.0
            st[S_N_LOST] += 1.0
            st[S_EST_T0] = np.nan
        return
    held = not math.isnan(st[S_GATE_T0]) and t - st[S_GATE_T0] >= prm[P_HOLD] - 1e-9
    if held and _ratios_small(prm, st):
        if math.isnan(st[S_EST_T0]):
            st[S_EST_T0] = t
        if t - st[S_EST_T0] >= prm[P_EST_HOLD] - 1e-9:
            st[S_READY] = 1.0
            st[S_T_READY] = t
            if math.isnan(st[S_T_FIRST_READY]):
                st[S_T_FIRST_READY] = t
    else:
        st[S_EST_T0] = np.nan


@njit
def readiness_set_ready(st, t):
    """Ready at once (motion capture, truth, or a test)."""
    st[S_READY] = 1.0
    st[S_T_READY] = t
    st[S_T_FIRST_READY] = t
