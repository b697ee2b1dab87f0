"""The estimated-state navigation's arrays and its part: the layouts, configurations and set-up of the
quadrotor's and the ground robot's ``navigation: estimated`` source, fed with sensor samples.

The navigation itself is ``navigation.quad_nav`` / ``navigation.ground_nav``; here are the packed arrays the
onboard part carries. Parameters ``prm`` and state ``st`` are flat float64 arrays: the sensors' parameters and
states, then their sample records (``sensors.*.OUT``: what navigation reads), then the navigation's own (from
``QP.nav`` / ``QS.nav``, ``GP.nav`` / ``GS.nav`` on). The sensors' regions are the simulator's: its simulated
sensors (``sim.estimated_state``) keep their state there and write their records beside it; a robot's onboard
software (``onboard``) writes the records it receives and leaves the rest zero. ``QuadNavigation`` /
``GroundNavigation`` set up the navigation's regions; ``sim.estimated_state.QuadEstimator`` /
``GroundEstimator`` add the simulated sensors'. ``hist`` is the position filter's ring buffer; ``out``
(``EST.size``) holds the estimate.
"""

from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import dataclass, field

import numpy as np

from swarmgnc.core.errors import UserError
from swarmgnc.core.jit import njit
from swarmgnc.core.layout import Layout, concat
from swarmgnc.core.parts import implements
from swarmgnc.core.quad_steps import (
    estimate_into, pose_into, source_begin, source_estimate, source_holds, source_log, source_measure, source_update)
from swarmgnc.navigation import attitude as att
from swarmgnc.navigation import ground_nav as gnav
from swarmgnc.navigation import odometry as odo
from swarmgnc.navigation import position as pos
from swarmgnc.navigation import quad_nav as qnav
from swarmgnc.navigation import readiness as rdy
from swarmgnc.navigation.ground_nav import GE, GROUND_EST_PARAMS, RING_SLOTS, write_ground_out
from swarmgnc.navigation.mocap_fusion import SOURCE_PARAMS
from swarmgnc.navigation.quad_nav import (
    BARO_OFFSET_RATE, C_SLOTS, ES, EST, EST_PARAMS, FIX_SLOTS, _without_rest_learning, quad_nav_age, quad_nav_update)
from swarmgnc.sensors import barometer as baro
from swarmgnc.sensors import encoders as enc
from swarmgnc.sensors import gnss
from swarmgnc.sensors import imu
from swarmgnc.sensors import magnetometer as mag
from swarmgnc.sensors.imu import sample_decimation

# ---- quadrotor packing (module docstring): the sensors' parameters, then the navigation's (navigation.quad_nav.PARAMS, from QP.nav
# on); the sensors' states and sample records, then the navigation's (quad_nav.STATE, from QS.nav on)
QP = concat("quad_estimator_params", imu=imu.PARAMS, mag=mag.PARAMS, gnss=gnss.PARAMS, baro=baro.PARAMS,
            nav=qnav.PARAMS)
QS = concat("quad_estimator_state", imu=imu.STATE, imu_out=imu.OUT, mag=mag.STATE, mag_out=mag.OUT,
            gnss=gnss.STATE, gnss_out=gnss.OUT, baro=baro.STATE, baro_out=baro.OUT, nav=qnav.STATE)


def _common_decimations(c, physics_rate_hz: float):
    """The IMU's, magnetometer's and GNSS receiver's physics steps per sample and the GNSS latency in steps, for
    either kind's estimator configuration ``c`` (checked: the latency FIFO must hold the fixes in flight)."""
    imu_dec = sample_decimation(c.imu.rate_hz, physics_rate_hz, "imu.rate_hz")
    mag_dec = sample_decimation(c.magnetometer.rate_hz, physics_rate_hz, "magnetometer.rate_hz")
    gnss_dec = sample_decimation(c.gnss.rate_hz, physics_rate_hz, "gnss.rate_hz")
    lat_steps = gnss.latency_steps(c.gnss.latency_s, physics_rate_hz)
    if lat_steps // gnss_dec + 2 > gnss.QUEUE_SLOTS:
        raise UserError(f"gnss.latency_s: {c.gnss.latency_s:g} s is more than {gnss.QUEUE_SLOTS - 2} fix periods")
    return imu_dec, mag_dec, gnss_dec, lat_steps


@dataclass
class QuadEstimatorConfig:
    """Sensors and filters of a quadrotor flying on estimated state (outdoor: IMU + mag + GNSS + baro).

    ``attitude``/``position`` None: the filters' defaults, with the site's declination and inclination
    and the GNSS/barometer periods, latency and noise filled in from the sensor parameters.
    ``tilt_aiding``: the GNSS-aided tilt reference (module docstring), baseline ``tilt_baseline_s`` s.
    ``use_gnss_velocity``: the position filter's Variant B (GNSS velocity) instead of Variant A.
    ``tilt_freeze_max_s``: through a GNSS outage after aided flight, the tilt is held on the gyro for
    up to this long (s), then the raw accelerometer takes over again. The hold applies only while the
    vehicle accelerates: with the horizontal specific force (estimated world frame, low-passed 0.5 s)
    below ``outage_level_accel`` m/s² the raw accelerometer is right and gyro drift is not.
    ``readiness``: the ``nav_ready`` limits (``navigation.readiness``); None: the defaults with the
    receiver's and the barometer's accuracy.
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
    outage_level_accel: float = 0.3
    readiness: rdy.ReadinessParams | None = None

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
                                        declination=math.radians(m.declination_deg), init_bias_from_rest=True)

    def readiness_params(self) -> rdy.ReadinessParams:
        if self.readiness is not None:
            return self.readiness
        return rdy.ReadinessParams.for_receiver(self.gnss, height_sigma_m=self.barometer.noise_m)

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
            k_bb=BARO_OFFSET_RATE,
        )


def _finite_vector(name, value, n) -> np.ndarray:
    a = np.asarray(value, dtype=float).reshape(-1)
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise UserError(f"{name}: must be {n} finite numbers, got {value!r}")
    return a


class _Readiness:
    """Navigation readiness as an estimator reports it, from its ``out`` row and its state array ``st`` (the
    readiness state machine at ``st[_READY]``)."""

    _READY = slice(0, 0)

    @property
    def nav_ready(self) -> bool:
        return bool(self.out[EST.nav_ready] > 0.0)

    @property
    def nav_ready_time(self) -> float:
        """When navigation last became ready (s; NaN while not ready)."""
        return float(self.out[EST.nav_ready_t])

    @property
    def readiness_state(self) -> np.ndarray:
        """The readiness state machine's array (``navigation.readiness.S_*``), a copy."""
        return self.st[self._READY].copy()


class QuadNavigation(_Readiness):
    """The packed arrays of one quadrotor's estimated-state navigation (module docstring), its navigation regions
    set up from ``config`` for a source stepped at ``physics_rate_hz``.

    ``initial_position`` (NED m) / ``initial_yaw`` (rad): where the vehicle was placed (the scenario's initial
    pose), the estimate until the filters are seeded. None: the plant's pose at the first step, which is the
    same placement (the vehicle is put there before it starts)."""

    _READY = slice(QS.nav_ready, QS.size)

    def __init__(self, config: QuadEstimatorConfig, physics_rate_hz: float, initial_position=None,
                 initial_yaw: float | None = None):
        self.config = c = config
        self.physics_rate_hz = float(physics_rate_hz)
        self.decimations = imu_dec, mag_dec, gnss_dec, lat_steps = _common_decimations(c, physics_rate_hz)
        self.baro_decimation = sample_decimation(c.barometer.rate_hz, physics_rate_hz, "barometer.rate_hz")
        if (c.tilt_baseline_s + c.gnss.latency_s) * c.gnss.rate_hz > C_SLOTS - 4:
            raise UserError("navigation.tilt_baseline_s: baseline plus latency too long for the buffer")
        self.attitude_params = c.attitude_params()
        self.position_params = c.position_params(physics_rate_hz)
        if self.position_params.hist_len < (c.gnss.latency_s + 0.1) * c.imu.rate_hz:
            raise UserError("navigation.position.hist_len: the history is shorter than the GNSS latency")

        self.prm = np.zeros(QP.size)
        self.readiness_params = c.readiness_params()
        self.prm[QP.nav:QP.size] = qnav.quad_nav_params(
            self.attitude_params, self.position_params, self.readiness_params, imu_dt=1.0 / c.imu.rate_hz,
            latency=lat_steps / physics_rate_hz, tilt_aiding=c.tilt_aiding, tilt_baseline=c.tilt_baseline_s,
            tilt_hold=2.5 / c.gnss.rate_hz, use_gnss_velocity=c.use_gnss_velocity,
            tilt_freeze_max=c.tilt_freeze_max_s, level_accel=c.outage_level_accel, moving_speed=0.3,
            imu_decim=imu_dec, gnss_decim=gnss_dec)
        self.st = np.zeros(QS.size)
        self.st[QS.nav:QS.size] = qnav.quad_nav_state()
        self.hist = pos.new_history(self.position_params)
        self.out = qnav.new_estimate()
        if initial_position is not None or initial_yaw is not None:
            self.set_prior(initial_position if initial_position is not None else (0.0, 0.0, 0.0),
                           0.0 if initial_yaw is None else initial_yaw)

    def set_prior(self, position, yaw: float = 0.0) -> None:
        """The pose the vehicle was placed at (NED m, yaw rad): its estimate until the filters are seeded."""
        qnav.set_quad_prior(self.st[QS.nav:QS.size], self.out, position, yaw)

    @property
    def landed(self) -> bool:
        """Whether the vehicle rests on the ground (its land detector; ``QuadSim`` sets it from the LANDED latch
        every physics step). While it does, the height estimate is the ground's (``navigation.quad_nav``)."""
        return bool(self.st[QS.nav_est + ES.landed] > 0.0)

    @landed.setter
    def landed(self, value: bool) -> None:
        self.st[QS.nav_est + ES.landed] = 1.0 if value else 0.0

    @property
    def ground_z(self) -> float:
        """NED height of the ground the estimator references its height to (NaN until it has rested on it)."""
        return float(self.st[QS.nav_est + ES.ground_z])


# ---- the quadrotor's estimated source, as a part (core.parts) ---------------------------------------------
# The sample records (what navigation reads) sit in ``st`` at QS.imu_out, QS.mag_out, QS.gnss_out, QS.baro_out
# (sensors.imu.OUT, magnetometer.OUT, gnss OUT_*, barometer.OUT), with ``flags`` (EST_FLAGS) beside them.
EST_FLAGS = Layout("estimated_source_flags",
                   gnss_instant=1)  # 1: the GNSS receiver takes a fix at this step's IMU sample
EstimatedSource = namedtuple("EstimatedSource", "prm st hist out params flags")


@implements(source_begin, EstimatedSource)
def _estimated_begin(source):
    pass


@implements(source_update, EstimatedSource)
def _estimated_update(source, t, dt, landed):
    prm = source.prm  # (one per statement: core.parts)
    st = source.st
    out = source.out
    st[QS.nav_est + ES.landed] = 1.0 if landed else 0.0  # the land detector
    if (st[QS.imu_out + imu.OUT.new] == 0.0 and st[QS.mag_out + mag.OUT.new] == 0.0
            and st[QS.gnss_out + gnss.OUT.new] == 0.0 and st[QS.baro_out + baro.OUT.new] == 0.0
            and out[EST.valid] > 0.0):
        quad_nav_age(t, st[QS.nav:QS.size], out)  # no sample: the estimate only ages
        return
    quad_nav_update(t, source.flags[EST_FLAGS.gnss_instant] != 0.0, prm[QP.nav_est + EST_PARAMS.imu_dt],
                    st[QS.imu_out:QS.mag], st[QS.mag_out:QS.gnss], st[QS.gnss_out:QS.baro], st[QS.baro_out:QS.nav],
                    prm[QP.nav:QP.size], st[QS.nav:QS.size], source.hist, out)


@implements(source_holds, EstimatedSource)
def _estimated_holds(source, t):  # navigation aligning (pre-flight, as a real vehicle on the pad)
    return source.out[EST.valid] == 0.0 or t < source.params[SOURCE_PARAMS.align]


@implements(source_measure, EstimatedSource)
def _estimated_measure(source, x):
    estimate_into(source.out, EST.p, EST.v, EST.q, EST.w, x[0:3], x[3:6], x[6:10], x[10:13])


@implements(source_log, EstimatedSource)
def _estimated_log(source, p, v, q):
    pose_into(source.out, EST.p, EST.v, EST.q, p, v, q)
    return source.out[EST.degraded]


@implements(source_estimate, EstimatedSource)
def _estimated_estimate(source, x, p, v, q, w):
    estimate_into(source.out, EST.p, EST.v, EST.q, EST.w, p, v, q, w)


# =====================================================================================================
# ground robot
# =====================================================================================================
# parameters: the simulated sensors', then the navigation's (navigation.ground_nav.PARAMS, from GP.nav on)
GP = concat("ground_estimator_params", imu=imu.PARAMS, mag=mag.PARAMS, gnss=gnss.PARAMS, enc=enc.PARAMS,
            nav=gnav.PARAMS)
# state: each sensor's state and sample record, then the navigation's (navigation.ground_nav.STATE, from GS.nav on)
GS = concat("ground_estimator_state", imu=imu.STATE, imu_out=imu.OUT, mag=mag.STATE, mag_out=mag.OUT,
            gnss=gnss.STATE, gnss_out=gnss.OUT, enc=enc.STATE, enc_out=enc.OUT, nav=gnav.STATE)


@dataclass
class GroundEstimatorConfig:
    """Sensors and filters of a ground robot on estimated state (IMU, magnetometer, GNSS, encoders).

    ``wheels`` is the odometry's geometry; None: taken from ``wheel_radius_m``/``track_m`` (the
    plant's) and the encoders' ticks and gear. ``attitude``/``odometry`` None: the filters' defaults
    with the site's declination and the GNSS period. ``use_magnetometer``: heading-only magnetometer
    correction in the attitude filter (§9: motors distort the field; k_m is lowered to 0.3).
    ``accel_compensation``: the accelerometer goes to the attitude filter minus the body-frame
    kinematic acceleration of a level robot, ``[v̇, v ω, 0]`` (FRD), from the encoder speed and the
    gyro, so that turning and speeding up do not tilt the estimate (and, through the inclined field,
    its heading)."""

    imu: imu.ImuParams = field(default_factory=imu.ImuParams)
    magnetometer: mag.MagnetometerParams = field(default_factory=mag.MagnetometerParams)
    gnss: gnss.GnssParams = field(default_factory=gnss.GnssParams)
    encoders: enc.EncoderParams = field(default_factory=enc.EncoderParams)
    wheel_radius_m: float = 0.05
    track_m: float = 0.30
    wheels: odo.WheelParams | None = None
    attitude: att.AttitudeFilterParams | None = None
    odometry: odo.OdometryFusionParams | None = None
    use_magnetometer: bool = True
    accel_compensation: bool = True
    readiness: rdy.ReadinessParams | None = None

    def readiness_params(self) -> rdy.ReadinessParams:
        """The ``nav_ready`` limits; None: the defaults with the receiver's accuracy (no height channel)."""
        if self.readiness is not None:
            return self.readiness
        return rdy.ReadinessParams.for_receiver(self.gnss)

    def wheel_params(self) -> odo.WheelParams:
        if self.wheels is not None:
            return self.wheels
        return odo.WheelParams(radius=self.wheel_radius_m, track=self.track_m,
                               ticks_per_rev=self.encoders.ticks_per_rev, gear=self.encoders.gear_ratio)

    def attitude_params(self) -> att.AttitudeFilterParams:
        if self.attitude is not None:
            return self.attitude
        m = self.magnetometer
        return att.AttitudeFilterParams(inclination=math.radians(m.inclination_deg),
                                        declination=math.radians(m.declination_deg), k_m=0.3,
                                        init_bias_from_rest=True)

    def odometry_params(self) -> odo.OdometryFusionParams:
        if self.odometry is not None:
            return self.odometry
        return odo.OdometryFusionParams(t_gnss=1.0 / self.gnss.rate_hz)


class GroundNavigation(_Readiness):
    """The packed arrays of one ground robot's estimated-state navigation (module docstring), its navigation
    regions set up from ``config`` for a source stepped at ``physics_rate_hz``.

    ``initial_pose`` (x, y NED m, ψ rad): where the robot was placed, its estimate until the fusion is seeded;
    None: the plant's pose at the first step (the same placement)."""

    _READY = slice(GS.nav_ready, GS.size)

    def __init__(self, config: GroundEstimatorConfig, physics_rate_hz: float, initial_pose=None):
        self.config = c = config
        self.physics_rate_hz = float(physics_rate_hz)
        self.decimations = imu_dec, mag_dec, gnss_dec, lat_steps = _common_decimations(c, physics_rate_hz)
        self.enc_decimation = sample_decimation(c.encoders.rate_hz, physics_rate_hz, "encoders.rate_hz")
        if c.gnss.latency_s * c.encoders.rate_hz > RING_SLOTS - 2:
            raise UserError("gnss.latency_s: longer than the odometry history kept for latency compensation")
        self.attitude_params = c.attitude_params()
        self.odometry_params = c.odometry_params()
        self.wheel_params = c.wheel_params()

        self.prm = np.zeros(GP.size)
        self.prm[GP.nav:GP.nav_wheel] = self.attitude_params.to_array()
        self.prm[GP.nav_wheel:GP.nav_odo] = self.wheel_params.to_array()
        self.prm[GP.nav_odo:GP.nav_att_moving] = self.odometry_params.to_array()
        self.prm[GP.nav_att_moving:GP.nav_est] = _without_rest_learning(self.attitude_params)
        e = self.prm[GP.nav_est:GP.size]
        e[GROUND_EST_PARAMS.dt] = 1.0 / physics_rate_hz
        e[GROUND_EST_PARAMS.enc_dt] = 1.0 / c.encoders.rate_hz
        e[GROUND_EST_PARAMS.use_mag] = 1.0 if c.use_magnetometer else 0.0
        e[GROUND_EST_PARAMS.latency] = lat_steps / physics_rate_hz
        e[GROUND_EST_PARAMS.imu_dt] = 1.0 / c.imu.rate_hz
        e[GROUND_EST_PARAMS.acc_comp] = 1.0 if c.accel_compensation else 0.0
        e[GROUND_EST_PARAMS.vdot_tau] = 0.2
        self.readiness_params = c.readiness_params()
        self.prm[GP.nav_ready:GP.size] = self.readiness_params.to_array()

        self.st = np.zeros(GS.size)
        self.st[GS.nav:GS.nav_odo] = att.new_state()
        self.st[GS.nav_odo:GS.nav_est] = odo.new_state()
        self.st[GS.nav_est + GE.t_fix] = -np.inf
        for k in range(RING_SLOTS):
            self.st[GS.nav_est + GE.ring + 3 * k] = -np.inf
        self.st[GS.nav_ready:GS.size] = rdy.new_state()
        self.out = np.zeros(EST.size)
        self.out[EST.q] = 1.0
        self.out[EST.nav_ready_t] = np.nan
        if initial_pose is not None:
            self.set_prior(initial_pose)

    def set_prior(self, pose) -> None:
        """The pose the robot was placed at (x, y NED m, ψ rad): its estimate until the fusion is seeded."""
        a = _finite_vector("navigation: initial_pose", pose, 3)
        self.st[GS.nav_est + GE.prior:GS.nav_est + GE.prior + 3] = a
        self.st[GS.nav_est + GE.prior_set] = 1.0
        write_ground_out(0.0, self.st[GS.nav:GS.size], self.out)


# =====================================================================================================
# navigation readiness of a fleet
# =====================================================================================================
@njit
def nav_ready_into(estimated, est_out, t, rows, ready, ready_time):
    """Row ``rows[j]`` of ``ready`` / ``ready_time`` for robot j of a fleet: its ``EST.nav_ready`` / ``EST.nav_ready_t``
    if it is on ``estimated`` state (``estimated[j]`` True; ``est_out[j]`` its estimator's ``out``), else (motion
    capture, truth) ready from t = 0. ``ready_time`` is NaN while not ready."""
    for j in range(est_out.shape[0]):
        r = rows[j]
        if estimated[j]:
            ready[r] = est_out[j, EST.nav_ready] > 0.0
            ready_time[r] = est_out[j, EST.nav_ready_t]
        else:
            ready[r] = t >= 0.0
            ready_time[r] = 0.0 if t >= 0.0 else np.nan


def nav_ready_flags(estimated, est_out, t: float = 0.0):
    """(ready (N,) bool, ready_time (N,) s) of N robots from their estimators' ``out`` rows ``est_out`` (N, EST.size)
    and ``estimated`` (N,) bool (False: motion capture or truth, ready from t = 0; their rows are not read)."""
    est_out = np.asarray(est_out, dtype=float).reshape(-1, EST.size)
    estimated = np.asarray(estimated, dtype=np.bool_).reshape(-1)
    if estimated.shape[0] != est_out.shape[0]:
        raise ValueError("nav_ready_flags: estimated and est_out differ in length")
    n = est_out.shape[0]
    ready = np.zeros(n, dtype=np.bool_)
    ready_time = np.full(n, np.nan)
    nav_ready_into(estimated, est_out, float(t), np.arange(n), ready, ready_time)
    return ready, ready_time
