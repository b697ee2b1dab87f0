"""Attitude complementary filter: Mahony's explicit complementary filter with gyro-bias estimation
(MATH_SPEC §7; Mahony, Hamel & Pflimlin 2008), discrete quaternion form of §7.3.

Frames: the world frame is NED, the estimate ``q`` is the Hamilton quaternion (scalar first) from the
body frame to NED. The body frame is whatever the sensor axes are (FRD on our vehicles; a z-up sensor
such as BROAD's works too, because only the world frame enters the filter through
``v_0a = [0, 0, -1]``: the specific force at rest points up). Units: gyro rad/s, accelerometer m/s²
(specific force), magnetometer any unit (only its direction, its norm relative to the learned norm and
its dip angle are used), time s.

Per sample (§7.3, in this order)::

    R̂ = R(q̂);  v̂_a = R̂ᵀ v_0a;  ω_mes = w_a k_a (v_a × v̂_a) + w_m k_m e_m
    ω_c = ω_y − b̂ + k_P ω_mes;  q̂ ← q̂ ⊗ exp_q(ω_c T), normalise, canonical sign (q0 ≥ 0)
    b̂ ← clip(b̂ − T k_I ω_mes, ±b_max)

``e_m`` is the heading-only magnetometer term ``((v_m × v̂_m)·ẑ_b) ẑ_b`` with the inclination-free
reference ``v_0m = normalize([|h_xy| cos D, |h_xy| sin D, h_z])``, ``h = R̂ v_m`` (``mag_mode = 0``,
the default), or the full vector term ``v_m × v̂_m`` with ``v_0m`` from inclination/declination
(``mag_mode = 1``). ``w_a``/``w_m`` are the gates, our additions to §7.2 (derived in swarmgnc's
MATH_SPEC, not the paper's law):

* accelerometer: ``w_a = 1`` if ``| ‖a‖ − g | < acc_gate·g`` else 0 (§7.2);
* magnetometer: ``w_m = 1`` if the norm is within ``mag_norm_tol`` (relative) of the reference norm
  and the dip angle within ``mag_dip_tol`` of the reference dip, else 0. The references are learned
  during initialisation (mean of the first samples) unless given (``mag_norm_ref``/``mag_dip_ref``);
  after ``attitude_set`` only the norm is learned (from the first sample) and the dip is checked only
  if ``mag_dip_ref`` is given.

Rest detection (our addition): the gyro and the accelerometer are low-passed (time constant
``rest_tau``); the sensor is at rest when ``|ω − ω_lp| < rest_gyr_th``, ``|a − a_lp| < rest_acc_th``
and ``|ω_lp| < b_max`` have held for ``rest_time``. At rest the bias is pulled towards ``ω_lp`` with
time constant ``rest_bias_tau`` and the integral term is frozen (it would double-count).

Initialisation (§7.3): the first ``init_time`` seconds of samples are averaged; roll and pitch come
from the mean accelerometer, yaw from the tilt-compensated mean magnetometer (or 0 without one). For
the next ``fast_time`` seconds the proportional gain is ``k_p_fast``.

Kernels (compiled; float64 arrays; also run with ``NUMBA_DISABLE_JIT=1``)::

    attitude_update(state, params, gyr, acc, mag, has_mag, dt) -> None
        one IMU sample; updates ``state`` in place. ``mag`` is ignored when ``has_mag`` is False.
    attitude_run(state, params, dt, gyr, acc, mag, has_mag, out_q, out_bias) -> None
        N samples (gyr, acc, mag: (N, 3); has_mag: (N,) bool; dt: (N,) s) writing (N, 4) and (N, 3).
    attitude_set(state, q, bias) -> None
        skip initialisation: start from a known attitude (mocap, truth) and bias.

State array ``state`` (length ``STATE.size``), indices are the module constants ``S_*``:
``STATE.q`` 0:4 quaternion body→NED; ``STATE.bias`` 4:7 gyro bias rad/s; ``STATE.init`` 7 (1 once initialised);
``STATE.time`` 8 time since start s; ``STATE.rest_t`` 9 rest duration s; ``STATE.rest`` 10 rest flag;
``STATE.gyr_lp`` 11:14, ``STATE.acc_lp`` 14:17 low-passed gyro / accel; ``STATE.w_acc`` 17, ``STATE.w_mag`` 18 the
last gate weights; ``STATE.mag_norm`` 19, ``STATE.mag_dip`` 20 magnetometer references (norm in the sensor's
unit, dip rad positive down); ``STATE.n_init`` 21 samples averaged; ``STATE.acc_sum`` 22:25,
``STATE.mag_sum`` 25:28 sums for the initialisation; ``STATE.n_mag_init`` 28; ``STATE.acc_e`` 29:32 and
``STATE.mag_e`` 32:35 the world-frame low-passed accelerometer / magnetometer directions (``acc_tau``,
``mag_tau`` > 0), ``STATE.mag_e_ok`` 35, ``STATE.t_mag`` 36 time of the last magnetometer sample.

Parameter array (``AttitudeFilterParams.to_array()``), indices ``P_*`` below.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from swarmgnc.core.errors import UserError
from swarmgnc.core.jit import njit
from swarmgnc.core.layout import Layout, pack
from swarmgnc.core.rotations import (  # noqa: F401 - the tuple helpers are used here and re-exported
    cross, cross_tuple, euler_zyx_to_quat, mat_t_vec, mat_vec, quat_exp_tuple, quat_mul, quat_mul_tuple,
    quat_to_rot, rot_to_quat, rot_tuple)

G = 9.80665

# parameter indices
PARAMS = Layout(
    "attitude_params",
    k_p=1,
    k_i=1,
    k_a=1,
    k_m=1,
    b_max=1,
    acc_gate=1,
    g=1,
    mag_mode=1,
    inclination=1,
    declination=1,
    mag_norm_tol=1,
    mag_dip_tol=1,
    mag_norm_ref=1,
    mag_dip_ref=1,
    rest_tau=1,
    rest_gyr_th=1,
    rest_acc_th=1,
    rest_time=1,
    rest_bias_tau=1,
    init_time=1,
    k_p_fast=1,
    fast_time=1,
    acc_ref_z=1,
    acc_tau=1,
    mag_tau=1,
    init_bias_from_rest=1,  # 1: the initialisation also takes the mean gyro as the bias, if the window was at rest
)

# state indices
STATE = Layout(
    "attitude_state",
    q=4,
    bias=3,
    init=1,
    time=1,
    rest_t=1,
    rest=1,
    gyr_lp=3,
    acc_lp=3,
    w_acc=1,
    w_mag=1,
    mag_norm=1,
    mag_dip=1,
    n_init=1,
    acc_sum=3,
    mag_sum=3,
    n_mag_init=1,
    acc_e=3,
    mag_e=3,
    mag_e_ok=1,
    t_mag=1,
    gyr_sum=3,  # 3: gyro sum over the initialisation window
    n_quiet_init=1,  # samples of that window that the rest detector found quiet
)


@dataclass
class AttitudeFilterParams:
    """Gains and options of the attitude filter. Defaults per MATH_SPEC §7.3 (Mahony's experiments).

    Gains: ``k_p`` rad/s, ``k_i`` s⁻², ``k_a``/``k_m`` dimensionless weights, ``b_max`` rad/s.
    ``acc_gate`` is a fraction of g. ``mag_mode`` 0 = heading-only (recommended), 1 = full vector.
    ``inclination``/``declination`` rad (inclination positive down; only the declination is used in
    heading-only mode). ``mag_norm_tol`` relative, ``mag_dip_tol`` rad; ``mag_norm_ref``/``mag_dip_ref``
    NaN = learn at initialisation. Rest detection: ``rest_tau`` s, ``rest_gyr_th`` rad/s,
    ``rest_acc_th`` m/s², ``rest_time`` s, ``rest_bias_tau`` s (0 disables rest bias learning).
    ``init_time`` s of samples averaged to initialise; ``k_p_fast`` used for ``fast_time`` s after it.
    ``init_bias_from_rest``: if every sample of that window was quiet (the rest detector's test), the
    mean gyro over it seeds the bias (SAFETY_SPEC §7 seeding; off by default for the bare filter).
    ``acc_ref_z`` is the z of v_0a: −1 in NED; +1 exists only for the sign-convention regression test.
    """

    k_p: float = 1.0
    k_i: float = 0.3
    k_a: float = 1.0
    k_m: float = 1.0
    b_max: float = 0.2
    acc_gate: float = 0.15
    g: float = G
    mag_mode: int = 0
    inclination: float = 0.0
    declination: float = 0.0
    mag_norm_tol: float = 0.1
    mag_dip_tol: float = math.radians(5.0)
    mag_norm_ref: float = float("nan")
    mag_dip_ref: float = float("nan")
    rest_tau: float = 0.5
    rest_gyr_th: float = math.radians(2.0)
    rest_acc_th: float = 0.5
    rest_time: float = 1.5
    rest_bias_tau: float = 2.0
    init_time: float = 0.1
    k_p_fast: float = 10.0
    fast_time: float = 2.0
    acc_ref_z: float = -1.0
    acc_tau: float = 0.0
    mag_tau: float = 0.0
    init_bias_from_rest: bool = False

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in ("mag_norm_ref", "mag_dip_ref"):
                if not (math.isnan(v) or math.isfinite(v)):
                    raise UserError(f"{f.name}: must be finite or NaN, got {v!r}")
                continue
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise UserError(f"{f.name}: must be a finite number, got {v!r}")
        for name in ("k_p", "k_i", "k_a", "k_m", "b_max", "acc_gate", "mag_norm_tol", "mag_dip_tol",
                     "rest_gyr_th", "rest_acc_th", "rest_time", "rest_bias_tau", "init_time",
                     "k_p_fast", "fast_time", "acc_tau", "mag_tau"):
            if getattr(self, name) < 0:
                raise UserError(f"{name}: must be >= 0, got {getattr(self, name)!r}")
        for name in ("g", "rest_tau"):
            if getattr(self, name) <= 0:
                raise UserError(f"{name}: must be > 0, got {getattr(self, name)!r}")
        if self.mag_mode not in (0, 1):
            raise UserError(f"mag_mode: must be 0 (heading-only) or 1 (full vector), got {self.mag_mode!r}")
        if self.acc_ref_z not in (-1.0, 1.0):
            raise UserError(f"acc_ref_z: must be -1 (NED) or +1, got {self.acc_ref_z!r}")

    @classmethod
    def robust(cls, **overrides) -> "AttitudeFilterParams":
        """The one parameter set used on recorded data (BROAD, PX4 logs, ROS bags), chosen once for
        all BROAD trials: world-frame low-pass of accelerometer (3 s) and magnetometer (3 s), lower
        tilt gain, heading gain 0.9 rad/s, no integral term (the bias is learned at rest), tighter
        magnetic dip gate. Derived in swarmgnc's MATH_SPEC notes, not the paper's law."""
        base = dict(k_p=0.3, k_i=0.0, k_a=1.0, k_m=3.0, acc_gate=0.5, acc_tau=3.0, mag_tau=3.0,
                    mag_dip_tol=math.radians(2.0))
        base.update(overrides)
        return cls(**base)

    def to_array(self) -> np.ndarray:
        return pack(PARAMS, self)


def new_state() -> np.ndarray:
    """A fresh, uninitialised filter state."""
    s = np.zeros(STATE.size)
    s[STATE.q] = 1.0
    s[STATE.mag_norm] = np.nan
    s[STATE.mag_dip] = np.nan
    return s


@njit
def yaw_of_quat(q):
    """The ZYX yaw of q (``quat_to_euler_zyx(q)[2]``, the same arithmetic), without arrays."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return np.arctan2(2.0 * (x * y + w * z), 1.0 - 2.0 * (y * y + z * z))


@njit
def _norm3(v):
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


@njit
def attitude_from_acc_mag(acc, mag, has_mag, declination):
    """Body→NED quaternion from a specific-force vector (roll, pitch) and a magnetometer vector (yaw).

    Works for any body axes: the world z axis (down) is the direction opposite to ``acc``; north is
    the horizontal part of ``mag`` rotated by the declination.
    """
    down = -acc / _norm3(acc)  # world z (down) expressed in body axes
    if has_mag and _norm3(mag) > 0.0:
        m = mag / _norm3(mag)
    else:
        # no magnetometer: take the body x axis (or y if x is vertical) as "north", i.e. yaw ~ 0
        m = np.zeros(3)
        m[0] = 1.0
        if abs(down[0]) > 0.9:
            m[0] = 0.0
            m[1] = 1.0
    east = cross(down, m)
    east = east / _norm3(east)
    north = cross(east, down)
    # rows = world axes in body coordinates, so R maps body to world
    R = np.empty((3, 3))
    for j in range(3):
        R[0, j] = north[j]
        R[1, j] = east[j]
        R[2, j] = down[j]
    # magnetic north -> true north: rotate by the declination about "down"
    qz = euler_zyx_to_quat(0.0, 0.0, declination)
    q = quat_mul(qz, rot_to_quat(R))
    if q[0] < 0.0:
        q = -q
    return q


@njit
def attitude_set(state, q, bias):
    """Start from a known attitude ``q`` (body→NED) and gyro bias (rad/s): no averaging phase."""
    for i in range(4):
        state[STATE.q + i] = q[i]
    for i in range(3):
        state[STATE.bias + i] = bias[i]
    state[STATE.acc_e] = 0.0
    state[STATE.acc_e + 1] = 0.0
    state[STATE.acc_e + 2] = -1.0
    state[STATE.init] = 1.0


@njit
def _initialise(state, params):
    n = state[STATE.n_init]
    acc = np.empty(3)
    mag = np.empty(3)
    for i in range(3):
        acc[i] = state[STATE.acc_sum + i] / n
    nm = state[STATE.n_mag_init]
    if nm > 0:
        for i in range(3):
            mag[i] = state[STATE.mag_sum + i] / nm
    else:
        mag[:] = 0.0
    q = attitude_from_acc_mag(acc, mag, nm > 0, params[PARAMS.declination])
    for i in range(4):
        state[STATE.q + i] = q[i]
    if params[PARAMS.init_bias_from_rest] > 0.0 and state[STATE.n_quiet_init] >= n:
        # at rest the whole window: the mean gyro is the bias (plus noise / sqrt(n))
        for i in range(3):
            b = state[STATE.gyr_sum + i] / n
            state[STATE.bias + i] = min(params[PARAMS.b_max], max(-params[PARAMS.b_max], b))
    accw = quat_to_rot(q) @ acc
    for i in range(3):
        state[STATE.acc_e + i] = accw[i]
    if nm > 0:
        # learn the expected field: its norm and its dip angle (positive down)
        R = quat_to_rot(q)
        h = R @ mag
        mn = _norm3(mag)
        if math.isnan(params[PARAMS.mag_norm_ref]):
            state[STATE.mag_norm] = mn
        else:
            state[STATE.mag_norm] = params[PARAMS.mag_norm_ref]
        if math.isnan(params[PARAMS.mag_dip_ref]):
            state[STATE.mag_dip] = math.asin(min(1.0, max(-1.0, h[2] / mn)))
        else:
            state[STATE.mag_dip] = params[PARAMS.mag_dip_ref]
    state[STATE.init] = 1.0


@njit
def _mag_gate(state, params, mag, R):
    """1 if the magnetometer agrees with the learned field (norm and dip), else 0. ``R``: 9-tuple."""
    mn = _norm3(mag)
    if mn <= 0.0:
        return 0.0
    ref_n = state[STATE.mag_norm]
    if math.isnan(ref_n):
        ref_n = params[PARAMS.mag_norm_ref]
    if not math.isnan(ref_n):
        if abs(mn - ref_n) > params[PARAMS.mag_norm_tol] * ref_n:
            return 0.0
    ref_dip = state[STATE.mag_dip]
    if math.isnan(ref_dip):
        ref_dip = params[PARAMS.mag_dip_ref]
    if not math.isnan(ref_dip):
        h2 = mat_vec(R, mag)[2]
        dip = math.asin(min(1.0, max(-1.0, h2 / mn)))
        if abs(dip - ref_dip) > params[PARAMS.mag_dip_tol]:
            return 0.0
    return 1.0


@njit
def _rotate_state_vector(state, index, R):
    """state[index:index+3] ← R state[index:index+3] (R a 9-tuple)."""
    r = mat_vec(R, (state[index], state[index + 1], state[index + 2]))
    for i in range(3):
        state[index + i] = r[i]


@njit
def attitude_update(state, params, gyr, acc, mag, has_mag, dt):
    """One IMU sample (gyro rad/s, specific force m/s², magnetometer any unit, dt s). In place.

    ``gyr``, ``acc``, ``mag``: 3-vectors (arrays or tuples), only read. No heap allocation after the
    initialisation."""
    state[STATE.time] += dt

    # rest detection on low-passed signals (first-order, time constant rest_tau)
    alpha = min(1.0, dt / params[PARAMS.rest_tau])
    if state[STATE.time] <= dt * 1.5:
        for i in range(3):
            state[STATE.gyr_lp + i] = gyr[i]
            state[STATE.acc_lp + i] = acc[i]
    dg = 0.0
    da = 0.0
    glp = 0.0
    for i in range(3):
        state[STATE.gyr_lp + i] += alpha * (gyr[i] - state[STATE.gyr_lp + i])
        state[STATE.acc_lp + i] += alpha * (acc[i] - state[STATE.acc_lp + i])
        dg += (gyr[i] - state[STATE.gyr_lp + i]) ** 2
        da += (acc[i] - state[STATE.acc_lp + i]) ** 2
        glp += state[STATE.gyr_lp + i] ** 2
    quiet = (math.sqrt(dg) < params[PARAMS.rest_gyr_th] and math.sqrt(da) < params[PARAMS.rest_acc_th]
             and math.sqrt(glp) < params[PARAMS.b_max])
    if quiet:
        state[STATE.rest_t] += dt
    else:
        state[STATE.rest_t] = 0.0
    at_rest = state[STATE.rest_t] >= params[PARAMS.rest_time]
    state[STATE.rest] = 1.0 if at_rest else 0.0

    # initialisation: average the first init_time seconds, then set roll/pitch/yaw from them
    if state[STATE.init] == 0.0:
        state[STATE.n_init] += 1.0
        if quiet:
            state[STATE.n_quiet_init] += 1.0
        for i in range(3):
            state[STATE.acc_sum + i] += acc[i]
            state[STATE.gyr_sum + i] += gyr[i]
        if has_mag:
            state[STATE.n_mag_init] += 1.0
            for i in range(3):
                state[STATE.mag_sum + i] += mag[i]
        if state[STATE.time] >= params[PARAMS.init_time]:
            _initialise(state, params)
            state[STATE.time] = 0.0  # fast-gain phase counts from here
        return

    q = (state[STATE.q], state[STATE.q + 1], state[STATE.q + 2], state[STATE.q + 3])
    R = rot_tuple(q)

    om0 = 0.0  # ω_mes
    om1 = 0.0
    om2 = 0.0
    # accelerometer: v_a x (R^T v_0a), gated on | |a| - g | < acc_gate g
    an = _norm3(acc)
    w_a = 0.0
    use_lp = params[PARAMS.acc_tau] > 0.0
    an_lp = 1.0
    if use_lp:
        # low-pass the specific force in the (estimated) world frame: translational accelerations
        # average out, the vertical stays. The vector is rotated with every correction below, so the
        # correction sees the present error, not a delayed one.
        beta_a = min(1.0, dt / params[PARAMS.acc_tau])
        aw = mat_vec(R, acc)
        for i in range(3):
            state[STATE.acc_e + i] += beta_a * (aw[i] - state[STATE.acc_e + i])
        an_lp = _norm3(state[STATE.acc_e:STATE.acc_e + 3])
    if an > 0.0 and abs(an - params[PARAMS.g]) < params[PARAMS.acc_gate] * params[PARAMS.g]:
        w_a = 1.0
        if use_lp:
            va = mat_t_vec(R, (state[STATE.acc_e], state[STATE.acc_e + 1], state[STATE.acc_e + 2]))
            va = (va[0] / an_lp, va[1] / an_lp, va[2] / an_lp)
        else:
            va = (acc[0] / an, acc[1] / an, acc[2] / an)
        z = params[PARAMS.acc_ref_z]
        e = cross_tuple(va, (R[6] * z, R[7] * z, R[8] * z))  # va × Rᵀ [0, 0, acc_ref_z]
        om0 += params[PARAMS.k_a] * e[0]
        om1 += params[PARAMS.k_a] * e[1]
        om2 += params[PARAMS.k_a] * e[2]
    state[STATE.w_acc] = w_a

    w_m = 0.0
    if has_mag and math.isnan(state[STATE.mag_norm]) and _norm3(mag) > 0.0:
        # started from a given attitude (attitude_set): the norm reference comes from the first
        # sample (it does not depend on the attitude, which may be a poor guess); the dip is then
        # only checked if mag_dip_ref is given
        mn = _norm3(mag)
        state[STATE.mag_norm] = mn if math.isnan(params[PARAMS.mag_norm_ref]) else params[PARAMS.mag_norm_ref]
        state[STATE.mag_dip] = params[PARAMS.mag_dip_ref]
    mag_gap = dt
    if has_mag:
        mag_gap = max(dt, min(1.0, state[STATE.time] - state[STATE.t_mag]))
        state[STATE.t_mag] = state[STATE.time]
        w_m = _mag_gate(state, params, mag, R)
        if w_m > 0.0 and params[PARAMS.mag_tau] > 0.0:
            # low-pass the field in the estimated world frame (rotated with the corrections, as the
            # accelerometer's): heading noise averages out
            mnorm = _norm3(mag)
            mw = mat_vec(R, (mag[0] / mnorm, mag[1] / mnorm, mag[2] / mnorm))
            if state[STATE.mag_e_ok] == 0.0:
                for i in range(3):
                    state[STATE.mag_e + i] = mw[i]
                state[STATE.mag_e_ok] = 1.0
            # the magnetometer may run slower than the IMU: weight by the time since its last sample
            beta_m = min(1.0, mag_gap / params[PARAMS.mag_tau])
            for i in range(3):
                state[STATE.mag_e + i] += beta_m * (mw[i] - state[STATE.mag_e + i])
    if has_mag and w_m > 0.0:
        if params[PARAMS.mag_tau] > 0.0 and state[STATE.mag_e_ok] == 1.0:
            mag_used = mat_t_vec(R, (state[STATE.mag_e], state[STATE.mag_e + 1], state[STATE.mag_e + 2]))
        else:
            mag_used = (mag[0], mag[1], mag[2])
        nu = _norm3(mag_used)
        vm = (mag_used[0] / nu, mag_used[1] / nu, mag_used[2] / nu)
        cd = math.cos(params[PARAMS.declination])
        sd = math.sin(params[PARAMS.declination])
        if params[PARAMS.mag_mode] == 0.0:
            # heading-only: inclination-free reference, correction about body "down" only
            h = mat_vec(R, vm)
            hxy = math.sqrt(h[0] * h[0] + h[1] * h[1])
            e = cross_tuple(vm, mat_t_vec(R, (hxy * cd, hxy * sd, h[2])))
            # about zb = Rᵀ u3 = R[2, :]
            s = e[0] * R[6] + e[1] * R[7] + e[2] * R[8]
            om0 += params[PARAMS.k_m] * s * R[6]
            om1 += params[PARAMS.k_m] * s * R[7]
            om2 += params[PARAMS.k_m] * s * R[8]
        else:
            ci = math.cos(params[PARAMS.inclination])
            e = cross_tuple(vm, mat_t_vec(R, (ci * cd, ci * sd, math.sin(params[PARAMS.inclination]))))
            om0 += params[PARAMS.k_m] * e[0]
            om1 += params[PARAMS.k_m] * e[1]
            om2 += params[PARAMS.k_m] * e[2]
    state[STATE.w_mag] = w_m

    kp = params[PARAMS.k_p]
    if state[STATE.time] < params[PARAMS.fast_time]:
        kp = params[PARAMS.k_p_fast]
    b0 = state[STATE.bias]
    b1 = state[STATE.bias + 1]
    b2 = state[STATE.bias + 2]
    # ω_c = ω_y − b̂ + k_P ω_mes;  q̂ ← q̂ ⊗ exp_q(ω_c T), normalise, canonical sign
    qn = quat_mul_tuple(q, quat_exp_tuple((gyr[0] - b0 + kp * om0) * dt, (gyr[1] - b1 + kp * om1) * dt,
                                          (gyr[2] - b2 + kp * om2) * dt))
    n = math.sqrt(qn[0] ** 2 + qn[1] ** 2 + qn[2] ** 2 + qn[3] ** 2)
    qn = (qn[0] / n, qn[1] / n, qn[2] / n, qn[3] / n)
    if qn[0] < 0.0:
        qn = (-qn[0], -qn[1], -qn[2], -qn[3])
    if use_lp or (params[PARAMS.mag_tau] > 0.0 and state[STATE.mag_e_ok] == 1.0):
        # the correction k_P ω_mes T (body) is the world rotation R̂ k_P ω_mes T: apply it to the
        # low-passed vector too, so it stays expressed in the corrected world frame
        c = mat_vec(rot_tuple(qn), (kp * om0 * dt, kp * om1 * dt, kp * om2 * dt))
        Rd = rot_tuple(quat_exp_tuple(c[0], c[1], c[2]))
        _rotate_state_vector(state, STATE.acc_e, Rd)
        _rotate_state_vector(state, STATE.mag_e, Rd)
    for i in range(4):
        state[STATE.q + i] = qn[i]

    bmax = params[PARAMS.b_max]
    if at_rest and params[PARAMS.rest_bias_tau] > 0.0:
        # at rest the gyro reads its bias: pull the estimate there, freeze the integral term
        beta = min(1.0, dt / params[PARAMS.rest_bias_tau])
        b0 += beta * (state[STATE.gyr_lp] - b0)
        b1 += beta * (state[STATE.gyr_lp + 1] - b1)
        b2 += beta * (state[STATE.gyr_lp + 2] - b2)
    else:
        b0 -= dt * params[PARAMS.k_i] * om0
        b1 -= dt * params[PARAMS.k_i] * om1
        b2 -= dt * params[PARAMS.k_i] * om2
    state[STATE.bias] = min(bmax, max(-bmax, b0))
    state[STATE.bias + 1] = min(bmax, max(-bmax, b1))
    state[STATE.bias + 2] = min(bmax, max(-bmax, b2))


@njit
def attitude_run(state, params, dt, gyr, acc, mag, has_mag, out_q, out_bias):
    """Run ``attitude_update`` over N samples; writes the estimate after each sample."""
    for k in range(gyr.shape[0]):
        attitude_update(state, params, gyr[k], acc[k], mag[k], has_mag[k], dt[k])
        for i in range(4):
            out_q[k, i] = state[STATE.q + i]
        for i in range(3):
            out_bias[k, i] = state[STATE.bias + i]


class AttitudeFilter:
    """The attitude filter around the compiled kernels: sample by sample or over recorded arrays.

    >>> f = AttitudeFilter()
    >>> f.update(gyr, acc, mag, dt)      # one sample; f.q is body→NED [w, x, y, z]
    >>> q, bias = f.run(t, gyr, acc, mag)  # whole arrays (N, 3); t (N,) s
    """

    def __init__(self, params: AttitudeFilterParams | None = None):
        self.params = params if params is not None else AttitudeFilterParams()
        self._p = self.params.to_array()
        self.state = new_state()

    def reset(self, q=None, bias=None) -> None:
        """Forget everything; with ``q`` (and optional ``bias``), start from that attitude."""
        self.state = new_state()
        if q is not None:
            attitude_set(self.state, np.asarray(q, float), np.zeros(3) if bias is None else np.asarray(bias, float))

    @property
    def q(self) -> np.ndarray:
        return self.state[STATE.q:STATE.q + 4].copy()

    @property
    def bias(self) -> np.ndarray:
        return self.state[STATE.bias:STATE.bias + 3].copy()

    @property
    def initialised(self) -> bool:
        return bool(self.state[STATE.init])

    @property
    def at_rest(self) -> bool:
        return bool(self.state[STATE.rest])

    def update(self, gyr, acc, mag=None, dt: float = 0.005) -> np.ndarray:
        has_mag = mag is not None
        m = np.zeros(3) if mag is None else np.asarray(mag, float)
        attitude_update(self.state, self._p, np.asarray(gyr, float), np.asarray(acc, float), m, has_mag, float(dt))
        return self.q

    def run(self, t, gyr, acc, mag=None, has_mag=None):
        """Filter whole arrays: ``t`` (N,) s, ``gyr``/``acc``/``mag`` (N, 3). Returns (q (N,4), bias (N,3)).

        ``mag`` may be None (no magnetometer) and ``has_mag`` (N,) bool marks fresh magnetometer
        samples (default: all rows where ``mag`` is finite). The first step uses the median period.
        """
        t = np.asarray(t, float)
        gyr = np.ascontiguousarray(gyr, float)
        acc = np.ascontiguousarray(acc, float)
        n = gyr.shape[0]
        if mag is None:
            mag = np.zeros((n, 3))
            has_mag = np.zeros(n, dtype=np.bool_)
        else:
            mag = np.ascontiguousarray(mag, float)
            if has_mag is None:
                has_mag = np.all(np.isfinite(mag), axis=1)
            mag = np.where(np.isfinite(mag), mag, 0.0)
        has_mag = np.ascontiguousarray(has_mag, dtype=np.bool_)
        dt = np.diff(t, prepend=t[0])
        if n > 1:
            dt[0] = float(np.median(np.diff(t)))
        dt = np.clip(dt, 0.0, None)
        out_q = np.empty((n, 4))
        out_b = np.empty((n, 3))
        attitude_run(self.state, self._p, dt, gyr, acc, mag, has_mag, out_q, out_b)
        return out_q, out_b
