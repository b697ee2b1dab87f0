"""Ground-robot wheel odometry (paper Eq. 24, MATH_SPEC §9) and its fusion with an IMU heading and GNSS.

Frames and units: world NED, planar position ``(x north, y east)`` m, heading ``ψ`` rad from north
towards east (about +z down). Wheel increments are in ticks, the wheel radius ``r`` and track ``d``
in m. In NED a faster left wheel turns right: ``δψ = r (δφ_L − δφ_R)/d``.

Odometry (Eq. 24, midpoint rule; exact arc when ``|δψ| > 1e−6`` and ``exact`` is set)::

    δφ = 2π Δticks/(N_ticks·gear);  δs = r (δφ_R + δφ_L)/2;  δψ = r (δφ_L − δφ_R)/d
    x += δs cos(ψ + δψ/2);  y += δs sin(ψ + δψ/2);  ψ += δψ

Fusion (§9, recommended form; the track-matching heading correction is ours, derived in swarmgnc's
MATH_SPEC notes, not the paper's law): the heading increment comes from the IMU attitude filter, not
from the encoders (slip), and odometry replaces accelerometer integration::

    predict:   p̂ += ŝ δs [cos, sin](ψ̂ + δψ/2);  ψ̂ += δψ
    GNSS:      p̂ += T_m k_p p̃;   ŝ += T_m k_s (p̃·t̂)/v   (v the signed, low-passed speed, so
               reversing keeps the sign right; only when |v| > v_min; ŝ clipped)
    heading:   over each stretch of ≥ track_len metres of GNSS track, the angle between the GNSS
               displacement and the odometry displacement is a heading error; ψ̂ += k_h·error
               (the first one fully, which also initialises an unknown heading)

A fix whose innovation exceeds ``gate`` m is rejected (unless rejections persist for
``reject_reset_time`` s: then p̂ is reset to the fix). No accepted fix for more than ``2 T_m``: the
``degraded`` flag is raised and the robot dead-reckons on odometry alone.

Kernels::

    wheel_increments(dticks_r, dticks_l, params) -> (ds, dpsi)
    odometry_step(pose, ds, dpsi, exact) -> None            pose = [x, y, ψ], in place
    odometry_step_3d(pose4, ds, dpsi, pitch) -> None        pose4 = [x, y, z, ψ] (terrain, §9)
    odometry_fusion_predict(state, params, ds, dpsi, dt) -> None
    odometry_fusion_gnss(state, params, p_meas) -> int      0 accepted, 1 rejected, 2 reset
    odometry_fusion_run(state, params, kind, t, data, out) -> None
        merged time-sorted events: kind 0 = odometry (data = [ds, dpsi, _]), 1 = GNSS (data = [N, E, ok]);
        ``out`` (N, 4) = x, y, ψ, ŝ after each event

State (``N_STATE``): ``S_X`` 0, ``S_Y`` 1, ``S_PSI`` 2, ``S_SCALE`` 3, ``S_V`` 4 (signed speed m/s, low-passed),
``S_T`` 5, ``S_T_GNSS`` 6, ``S_DEGRADED`` 7, ``S_GNSS_EVER`` 8, ``S_HEADING_OK`` 9,
``S_ODO_X`` 10, ``S_ODO_Y`` 11 (odometry-only displacement accumulator), ``S_ANCHOR_GX`` 12,
``S_ANCHOR_GY`` 13, ``S_ANCHOR_OX`` 14, ``S_ANCHOR_OY`` 15, ``S_T_REJECT`` 16, ``S_N_RESET`` 17.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarmgnc.core.errors import UserError
from swarmgnc.core.jit import njit
from swarmgnc.core.rotations import wrap_angle

# wheel parameters
W_RADIUS = 0
W_TRACK = 1
W_TICKS = 2
W_GEAR = 3
N_WHEEL_PARAMS = 4

# fusion parameters
P_KP = 0
P_KS = 1
P_KH = 2
P_T_GNSS = 3
P_V_MIN = 4
P_TRACK_LEN = 5
P_GATE = 6
P_REJECT_RESET_TIME = 7
P_SCALE_MIN = 8
P_SCALE_MAX = 9
P_V_TAU = 10
N_PARAMS = 11

S_X = 0
S_Y = 1
S_PSI = 2
S_SCALE = 3
S_V = 4
S_T = 5
S_T_GNSS = 6
S_DEGRADED = 7
S_GNSS_EVER = 8
S_HEADING_OK = 9
S_ODO_X = 10
S_ODO_Y = 11
S_ANCHOR_GX = 12
S_ANCHOR_GY = 13
S_ANCHOR_OX = 14
S_ANCHOR_OY = 15
S_T_REJECT = 16
S_N_RESET = 17
N_STATE = 18


@dataclass
class WheelParams:
    """Wheel geometry: ``radius`` m, ``track`` m (wheel separation), ``ticks_per_rev``, ``gear`` ratio
    (motor revolutions per wheel revolution; 1 if the encoder is on the wheel)."""

    radius: float = 0.1
    track: float = 0.5
    ticks_per_rev: float = 1024.0
    gear: float = 1.0

    def __post_init__(self):
        for name in ("radius", "track", "ticks_per_rev", "gear"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise UserError(f"{name}: must be a positive finite number, got {v!r}")

    def to_array(self) -> np.ndarray:
        p = np.zeros(N_WHEEL_PARAMS)
        p[W_RADIUS] = self.radius
        p[W_TRACK] = self.track
        p[W_TICKS] = self.ticks_per_rev
        p[W_GEAR] = self.gear
        return p


@dataclass
class OdometryFusionParams:
    """Fusion gains: ``k_p`` s⁻¹ GNSS position gain (§9: 0.5–1), ``k_s`` scale gain, ``k_h`` fraction of
    a track-matched heading error applied, ``t_gnss`` s nominal fix period, ``v_min`` m/s below which
    the scale is not adapted, ``track_len`` m of GNSS track per heading comparison, ``gate`` m
    innovation gate, ``reject_reset_time`` s, scale clip ``[scale_min, scale_max]``, ``v_tau`` s speed
    low-pass."""

    k_p: float = 0.5
    k_s: float = 0.01
    k_h: float = 0.5
    t_gnss: float = 0.2
    v_min: float = 0.3
    track_len: float = 10.0
    gate: float = 10.0
    reject_reset_time: float = 5.0
    scale_min: float = 0.7
    scale_max: float = 1.3
    v_tau: float = 1.0

    def __post_init__(self):
        for name in ("k_p", "k_s", "k_h", "t_gnss", "v_min", "track_len", "gate", "reject_reset_time",
                     "scale_min", "scale_max", "v_tau"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise UserError(f"{name}: must be a finite number >= 0, got {v!r}")
        if self.k_p * self.t_gnss >= 1.0:
            raise UserError(f"k_p: k_p·t_gnss = {self.k_p * self.t_gnss:.2f} must be < 1")
        if self.k_h > 1.0:
            raise UserError(f"k_h: must be <= 1 (a fraction of the heading error), got {self.k_h!r}")
        if not self.scale_min <= 1.0 <= self.scale_max:
            raise UserError("scale_min, scale_max: must bracket 1")

    def to_array(self) -> np.ndarray:
        p = np.zeros(N_PARAMS)
        p[P_KP] = self.k_p
        p[P_KS] = self.k_s
        p[P_KH] = self.k_h
        p[P_T_GNSS] = self.t_gnss
        p[P_V_MIN] = self.v_min
        p[P_TRACK_LEN] = self.track_len
        p[P_GATE] = self.gate
        p[P_REJECT_RESET_TIME] = self.reject_reset_time
        p[P_SCALE_MIN] = self.scale_min
        p[P_SCALE_MAX] = self.scale_max
        p[P_V_TAU] = self.v_tau
        return p


@njit
def wheel_increments(dticks_r, dticks_l, params):
    """Travelled distance (m) and NED heading increment (rad) from encoder tick increments."""
    k = 2.0 * math.pi / (params[W_TICKS] * params[W_GEAR])
    dphi_r = k * dticks_r
    dphi_l = k * dticks_l
    ds = params[W_RADIUS] * 0.5 * (dphi_r + dphi_l)
    dpsi = params[W_RADIUS] * (dphi_l - dphi_r) / params[W_TRACK]
    return ds, dpsi


@njit
def odometry_step(pose, ds, dpsi, exact):
    """Eq. 24: advance pose [x, y, ψ] by ds along the arc with heading change dpsi (in place)."""
    psi = pose[2]
    if exact and abs(dpsi) > 1e-6:
        pose[0] += (ds / dpsi) * (math.sin(psi + dpsi) - math.sin(psi))
        pose[1] -= (ds / dpsi) * (math.cos(psi + dpsi) - math.cos(psi))
    else:
        pose[0] += ds * math.cos(psi + 0.5 * dpsi)
        pose[1] += ds * math.sin(psi + 0.5 * dpsi)
    pose[2] = wrap_angle(psi + dpsi)


@njit
def odometry_step_3d(pose, ds, dpsi, pitch):
    """Terrain odometry (§9): pose [x, y, z, ψ]; ``pitch`` rad (nose up positive) from the attitude filter."""
    psi = pose[3] + 0.5 * dpsi
    c = math.cos(pitch)
    pose[0] += ds * c * math.cos(psi)
    pose[1] += ds * c * math.sin(psi)
    pose[2] -= ds * math.sin(pitch)
    pose[3] = wrap_angle(pose[3] + dpsi)


def new_state(x0=0.0, y0=0.0, psi0=0.0, heading_known: bool = False) -> np.ndarray:
    s = np.zeros(N_STATE)
    s[S_X] = x0
    s[S_Y] = y0
    s[S_PSI] = psi0
    s[S_SCALE] = 1.0
    s[S_T_GNSS] = -1e9
    s[S_HEADING_OK] = 1.0 if heading_known else 0.0
    s[S_T_REJECT] = np.nan
    return s


@njit
def odometry_fusion_predict(state, params, ds, dpsi, dt):
    """Odometry step: distance ``ds`` m (wheels), heading increment ``dpsi`` rad (IMU filter), ``dt`` s."""
    psi_mid = state[S_PSI] + 0.5 * dpsi
    step = state[S_SCALE] * ds
    dx = step * math.cos(psi_mid)
    dy = step * math.sin(psi_mid)
    state[S_X] += dx
    state[S_Y] += dy
    state[S_ODO_X] += dx
    state[S_ODO_Y] += dy
    state[S_PSI] = wrap_angle(state[S_PSI] + dpsi)
    if dt > 0.0:
        # signed speed: reversing flips the direction in which a too-short odometry lags the fixes
        a = min(1.0, dt / params[P_V_TAU])
        state[S_V] += a * (ds / dt - state[S_V])
    state[S_T] += dt
    if state[S_GNSS_EVER] > 0.0 and state[S_T] - state[S_T_GNSS] > 2.0 * params[P_T_GNSS]:
        state[S_DEGRADED] = 1.0


@njit
def _set_anchor(state, gx, gy):
    state[S_ANCHOR_GX] = gx
    state[S_ANCHOR_GY] = gy
    state[S_ANCHOR_OX] = state[S_ODO_X]
    state[S_ANCHOR_OY] = state[S_ODO_Y]


@njit
def odometry_fusion_gnss(state, params, p_meas):
    """GNSS fix (north, east) m: position correction, scale and track-matched heading corrections."""
    gx = p_meas[0]
    gy = p_meas[1]
    if state[S_GNSS_EVER] == 0.0:
        state[S_X] = gx
        state[S_Y] = gy
        state[S_GNSS_EVER] = 1.0
        state[S_T_GNSS] = state[S_T]
        _set_anchor(state, gx, gy)
        return 2
    ex = gx - state[S_X]
    ey = gy - state[S_Y]
    if math.sqrt(ex * ex + ey * ey) > params[P_GATE]:
        if math.isnan(state[S_T_REJECT]):
            state[S_T_REJECT] = state[S_T]
        if state[S_T] - state[S_T_REJECT] < params[P_REJECT_RESET_TIME]:
            return 1
        state[S_X] = gx
        state[S_Y] = gy
        state[S_N_RESET] += 1.0
        state[S_T_REJECT] = np.nan
        state[S_T_GNSS] = state[S_T]
        state[S_DEGRADED] = 0.0
        _set_anchor(state, gx, gy)
        return 2
    state[S_T_REJECT] = np.nan
    Tm = params[P_T_GNSS]
    state[S_X] += Tm * params[P_KP] * ex
    state[S_Y] += Tm * params[P_KP] * ey
    v = state[S_V]
    if abs(v) > params[P_V_MIN] and state[S_HEADING_OK] > 0.0:
        along = ex * math.cos(state[S_PSI]) + ey * math.sin(state[S_PSI])
        s = state[S_SCALE] + Tm * params[P_KS] * along / v
        state[S_SCALE] = min(params[P_SCALE_MAX], max(params[P_SCALE_MIN], s))
    # heading from the track: GNSS displacement vs odometry displacement over >= track_len metres
    dgx = gx - state[S_ANCHOR_GX]
    dgy = gy - state[S_ANCHOR_GY]
    dox = state[S_ODO_X] - state[S_ANCHOR_OX]
    doy = state[S_ODO_Y] - state[S_ANCHOR_OY]
    lg = math.sqrt(dgx * dgx + dgy * dgy)
    lo = math.sqrt(dox * dox + doy * doy)
    if lg >= params[P_TRACK_LEN]:
        if lo > 0.5 * lg and lo < 2.0 * lg:
            err = math.atan2(dox * dgy - doy * dgx, dox * dgx + doy * dgy)
            k = params[P_KH] if state[S_HEADING_OK] > 0.0 else 1.0
            state[S_PSI] = wrap_angle(state[S_PSI] + k * err)
            state[S_HEADING_OK] = 1.0
        _set_anchor(state, gx, gy)
    state[S_T_GNSS] = state[S_T]
    state[S_DEGRADED] = 0.0
    return 0


@njit
def odometry_fusion_run(state, params, kind, t, data, out):
    """Run merged, time-sorted odometry (kind 0) and GNSS (kind 1) events; see the module docstring."""
    t_prev = t[0]
    for k in range(kind.shape[0]):
        if kind[k] == 0:
            odometry_fusion_predict(state, params, data[k, 0], data[k, 1], t[k] - t_prev)
            t_prev = t[k]
        elif data[k, 2] > 0.5:
            odometry_fusion_gnss(state, params, data[k, 0:2])
        out[k, 0] = state[S_X]
        out[k, 1] = state[S_Y]
        out[k, 2] = state[S_PSI]
        out[k, 3] = state[S_SCALE]


class OdometryFusion:
    """Wheel odometry + IMU heading + GNSS for a ground robot (NED, m, rad).

    >>> f = OdometryFusion(OdometryFusionParams(t_gnss=0.4))
    >>> f.predict(ds, dpsi, dt)          # every odometry step (dpsi from the attitude filter)
    >>> f.gnss([north, east])            # at each fix
    >>> x, y, psi = f.pose
    """

    def __init__(self, params: OdometryFusionParams | None = None, x0=0.0, y0=0.0, psi0=0.0,
                 heading_known: bool = False):
        self.params = params if params is not None else OdometryFusionParams()
        self._p = self.params.to_array()
        self.state = new_state(x0, y0, psi0, heading_known)

    def predict(self, ds: float, dpsi: float, dt: float) -> None:
        odometry_fusion_predict(self.state, self._p, float(ds), float(dpsi), float(dt))

    def gnss(self, p_ne) -> int:
        return int(odometry_fusion_gnss(self.state, self._p, np.asarray(p_ne, float)))

    def run(self, odo_t, ds, dpsi, gnss_t=None, gnss_ne=None) -> np.ndarray:
        """Whole recordings: odometry steps at ``odo_t`` and fixes at ``gnss_t``; returns (M, 5) rows
        ``t, x, y, ψ, ŝ`` at the odometry times."""
        odo_t = np.asarray(odo_t, float)
        n = odo_t.size
        if gnss_t is None:
            gnss_t = np.zeros(0)
            gnss_ne = np.zeros((0, 2))
        gnss_t = np.asarray(gnss_t, float)
        m = gnss_t.size
        t = np.concatenate([odo_t, gnss_t])
        kind = np.concatenate([np.zeros(n, np.int64), np.ones(m, np.int64)])
        data = np.zeros((n + m, 3))
        data[:n, 0] = ds
        data[:n, 1] = dpsi
        if m:
            data[n:, 0:2] = np.asarray(gnss_ne, float)[:, :2]
            data[n:, 2] = 1.0
        order = np.argsort(t, kind="stable")
        t, kind, data = t[order], kind[order], data[order]
        out = np.zeros((n + m, 4))
        odometry_fusion_run(self.state, self._p, kind, t, data, out)
        sel = kind == 0
        return np.column_stack([t[sel], out[sel]])

    @property
    def pose(self) -> np.ndarray:
        return self.state[S_X:S_PSI + 1].copy()

    @property
    def scale(self) -> float:
        return float(self.state[S_SCALE])

    @property
    def degraded(self) -> bool:
        return bool(self.state[S_DEGRADED])
