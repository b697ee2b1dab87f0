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

State (``STATE.size``): ``STATE.x`` 0, ``STATE.y`` 1, ``STATE.psi`` 2, ``STATE.scale`` 3, ``STATE.v`` 4 (signed speed m/s, low-passed),
``STATE.t`` 5, ``STATE.t_gnss`` 6, ``STATE.degraded`` 7, ``STATE.gnss_ever`` 8, ``STATE.heading_ok`` 9,
``STATE.odo_x`` 10, ``STATE.odo_y`` 11 (odometry-only displacement accumulator), ``STATE.anchor_gx`` 12,
``STATE.anchor_gy`` 13, ``STATE.anchor_ox`` 14, ``STATE.anchor_oy`` 15, ``STATE.t_reject`` 16, ``STATE.n_reset`` 17.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarmgnc.core.errors import UserError
from swarmgnc.core.jit import njit
from swarmgnc.core.layout import Layout, pack
from swarmgnc.core.rotations import wrap_angle

# wheel parameters
WHEEL = Layout(
    "odometry_wheel",
    radius=1,
    track=1,
    ticks_per_rev=1,
    gear=1,
)

# fusion parameters
PARAMS = Layout(
    "odometry_params",
    k_p=1,
    k_s=1,
    k_h=1,
    t_gnss=1,
    v_min=1,
    track_len=1,
    gate=1,
    reject_reset_time=1,
    scale_min=1,
    scale_max=1,
    v_tau=1,
)

STATE = Layout(
    "odometry_state",
    x=1,
    y=1,
    psi=1,
    scale=1,
    v=1,
    t=1,
    t_gnss=1,
    degraded=1,
    gnss_ever=1,
    heading_ok=1,
    odo_x=1,
    odo_y=1,
    anchor_gx=1,
    anchor_gy=1,
    anchor_ox=1,
    anchor_oy=1,
    t_reject=1,
    n_reset=1,
)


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
        return pack(WHEEL, self)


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
        return pack(PARAMS, self)


@njit
def wheel_increments(dticks_r, dticks_l, params):
    """Travelled distance (m) and NED heading increment (rad) from encoder tick increments."""
    k = 2.0 * math.pi / (params[WHEEL.ticks_per_rev] * params[WHEEL.gear])
    dphi_r = k * dticks_r
    dphi_l = k * dticks_l
    ds = params[WHEEL.radius] * 0.5 * (dphi_r + dphi_l)
    dpsi = params[WHEEL.radius] * (dphi_l - dphi_r) / params[WHEEL.track]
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
    s = np.zeros(STATE.size)
    s[STATE.x] = x0
    s[STATE.y] = y0
    s[STATE.psi] = psi0
    s[STATE.scale] = 1.0
    s[STATE.t_gnss] = -1e9
    s[STATE.heading_ok] = 1.0 if heading_known else 0.0
    s[STATE.t_reject] = np.nan
    return s


@njit
def odometry_fusion_predict(state, params, ds, dpsi, dt):
    """Odometry step: distance ``ds`` m (wheels), heading increment ``dpsi`` rad (IMU filter), ``dt`` s."""
    psi_mid = state[STATE.psi] + 0.5 * dpsi
    step = state[STATE.scale] * ds
    dx = step * math.cos(psi_mid)
    dy = step * math.sin(psi_mid)
    state[STATE.x] += dx
    state[STATE.y] += dy
    state[STATE.odo_x] += dx
    state[STATE.odo_y] += dy
    state[STATE.psi] = wrap_angle(state[STATE.psi] + dpsi)
    if dt > 0.0:
        # signed speed: reversing flips the direction in which a too-short odometry lags the fixes
        a = min(1.0, dt / params[PARAMS.v_tau])
        state[STATE.v] += a * (ds / dt - state[STATE.v])
    state[STATE.t] += dt
    if state[STATE.gnss_ever] > 0.0 and state[STATE.t] - state[STATE.t_gnss] > 2.0 * params[PARAMS.t_gnss]:
        state[STATE.degraded] = 1.0


@njit
def _set_anchor(state, gx, gy):
    state[STATE.anchor_gx] = gx
    state[STATE.anchor_gy] = gy
    state[STATE.anchor_ox] = state[STATE.odo_x]
    state[STATE.anchor_oy] = state[STATE.odo_y]


@njit
def odometry_fusion_gnss(state, params, p_meas):
    """GNSS fix (north, east) m: position correction, scale and track-matched heading corrections."""
    gx = p_meas[0]
    gy = p_meas[1]
    if state[STATE.gnss_ever] == 0.0:
        state[STATE.x] = gx
        state[STATE.y] = gy
        state[STATE.gnss_ever] = 1.0
        state[STATE.t_gnss] = state[STATE.t]
        _set_anchor(state, gx, gy)
        return 2
    ex = gx - state[STATE.x]
    ey = gy - state[STATE.y]
    if math.sqrt(ex * ex + ey * ey) > params[PARAMS.gate]:
        if math.isnan(state[STATE.t_reject]):
            state[STATE.t_reject] = state[STATE.t]
        if state[STATE.t] - state[STATE.t_reject] < params[PARAMS.reject_reset_time]:
            return 1
        state[STATE.x] = gx
        state[STATE.y] = gy
        state[STATE.n_reset] += 1.0
        state[STATE.t_reject] = np.nan
        state[STATE.t_gnss] = state[STATE.t]
        state[STATE.degraded] = 0.0
        _set_anchor(state, gx, gy)
        return 2
    state[STATE.t_reject] = np.nan
    Tm = params[PARAMS.t_gnss]
    state[STATE.x] += Tm * params[PARAMS.k_p] * ex
    state[STATE.y] += Tm * params[PARAMS.k_p] * ey
    v = state[STATE.v]
    if abs(v) > params[PARAMS.v_min] and state[STATE.heading_ok] > 0.0:
        along = ex * math.cos(state[STATE.psi]) + ey * math.sin(state[STATE.psi])
        s = state[STATE.scale] + Tm * params[PARAMS.k_s] * along / v
        state[STATE.scale] = min(params[PARAMS.scale_max], max(params[PARAMS.scale_min], s))
    # heading from the track: GNSS displacement vs odometry displacement over >= track_len metres
    dgx = gx - state[STATE.anchor_gx]
    dgy = gy - state[STATE.anchor_gy]
    dox = state[STATE.odo_x] - state[STATE.anchor_ox]
    doy = state[STATE.odo_y] - state[STATE.anchor_oy]
    lg = math.sqrt(dgx * dgx + dgy * dgy)
    lo = math.sqrt(dox * dox + doy * doy)
    if lg >= params[PARAMS.track_len]:
        if lo > 0.5 * lg and lo < 2.0 * lg:
            err = math.atan2(dox * dgy - doy * dgx, dox * dgx + doy * dgy)
            k = params[PARAMS.k_h] if state[STATE.heading_ok] > 0.0 else 1.0
            state[STATE.psi] = wrap_angle(state[STATE.psi] + k * err)
            state[STATE.heading_ok] = 1.0
        _set_anchor(state, gx, gy)
    state[STATE.t_gnss] = state[STATE.t]
    state[STATE.degraded] = 0.0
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
        out[k, 0] = state[STATE.x]
        out[k, 1] = state[STATE.y]
        out[k, 2] = state[STATE.psi]
        out[k, 3] = state[STATE.scale]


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
        return self.state[STATE.x:STATE.psi + 1].copy()

    @property
    def scale(self) -> float:
        return float(self.state[STATE.scale])

    @property
    def degraded(self) -> bool:
        return bool(self.state[STATE.degraded])
