"""The ``navigation: estimated`` state source: sensors and navigation filters run inside the fast loop.

Called once per physics step with the TRUE plant signals, a kernel here samples the simulated sensors
(``swarmgnc.sensors``) when they are due, runs the navigation filters on their samples only, and writes
the estimated state that the onboard controller uses. Nothing but sensor samples reaches the filters.

Quadrotor (``quad_estimate_step``): IMU, magnetometer, GNSS and barometer, sampled here from the plant
(truth) each physics step; their sample records go to ``navigation.quad_nav.quad_nav_update`` (the attitude
filter, the position/velocity filter, the GNSS-aided tilt reference and readiness: described there), which
``swarmgnc replay ulog`` also runs on recorded samples. ``ES.landed`` (the navigation's land-detector input)
is written by ``QuadSim`` from its LANDED latch every physics step; the prior is the pose the vehicle was
placed at (``initial_position``/``initial_yaw``, else the plant's pose at the first step).

Ground robot (``ground_estimate_step``): IMU, magnetometer, GNSS and wheel encoders (MATH_SPEC §9); the
sensors alone are ``ground_sense_step`` (what the simulated ground robot samples before its onboard step).
  * every IMU sample: attitude filter, fed the accelerometer minus the kinematic acceleration of a
    level robot [v̇, v ω, 0] (encoder speed, gyro), so that turns do not tilt the estimate;
  * every encoder sample: the odometry fusion (``navigation.odometry``) predicts with the wheel
    distance and the attitude filter's heading increment (not the encoders' δψ, which slips);
  * every GNSS fix: moved forward by the odometry displacement since its measurement time (the
    latency), then the fusion's position / scale / track-heading correction.
  * Initialisation: the fusion starts at the first fix that passes the readiness gate and is confirmed by
    the good fixes before it (as on the quadrotor), with the
    attitude filter's heading (magnetometer); ``valid`` is 0 before, and the estimate is the pose the
    robot was placed at. Readiness as on the quadrotor (no height channel; the velocity check compares
    the GNSS velocity with the encoder speed along the fused heading). ``degraded``: the fusion's dropout flag.
  The plant gives wheel speeds; the kernel integrates them into the wheel angles the encoders read.
  A car-like robot passes its drive speed / r as both wheel speeds (heading comes from the IMU).
  If the plant already models wheel slip, set the encoders' ``slip_sigma`` to 0.

Array conventions: parameters ``prm`` and state ``st`` are flat float64 arrays packing the sensors' and
filters' own arrays at the offsets ``QP_*`` / ``QS_*`` (the quadrotor's navigation part, from ``QP.nav`` /
``QS.nav`` on, is ``navigation.quad_nav``'s ``NP_*`` / ``NS_*`` layout); ``hist`` is the position filter's ring buffer;
``streams`` is a (4, 4) uint64 array with one random stream per sensor (rows ``STREAM.imu``, …);
``out`` (``EST.size``) holds the estimate, indices ``E_*``.

Speed (no heap allocation per step; DESIGN): a step before the next sensor event (``ES.next_event`` /
``GE.next_event``: the next sample of any sensor or the next GNSS delivery, set after each full step)
only flags "no new sample" as the sensor kernels would and ages ``EST.t_since_fix``; a step with samples
but none reaching the filters keeps the last estimate. Both give exactly what the full path gives
(tests/test_nav_kernel_event_window.py, test_estimated_state_speed_equivalence.py).
"""

from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import dataclass, field

import numpy as np

from swarmgnc.core.errors import UserError
from swarmgnc.core.jit import njit
from swarmgnc.core.layout import Layout, concat
from swarmgnc.core.parts import borrow, implements
from swarmgnc.core.quad_steps import (
    estimate_into, pose_into, sensors_sample, source_begin, source_estimate, source_holds, source_log, source_measure,
    source_update)
from swarmgnc.core.rng import make_stream
from swarmgnc.navigation import attitude as att
from swarmgnc.navigation import ground_nav as gnav
from swarmgnc.navigation import odometry as odo
from swarmgnc.navigation import position as pos
from swarmgnc.navigation import quad_nav as qnav
from swarmgnc.navigation import readiness as rdy
from swarmgnc.navigation.mocap_fusion import SOURCE_PARAMS
from swarmgnc.navigation.ground_nav import (  # the ground navigation's own parameters and state (re-exported)
    GE, GROUND_EST_PARAMS, RING_SLOTS, ground_nav_update, nav_idle, write_ground_out)
from swarmgnc.navigation.quad_nav import (  # the estimate layout (shared with the ground robot) and the parts used here
    BARO_OFFSET_RATE, C_SLOTS, ES, EST, EST_PARAMS, FIX_SLOTS, _without_rest_learning, quad_nav_age, quad_nav_update)
from swarmgnc.sensors import barometer as baro
from swarmgnc.sensors import encoders as enc
from swarmgnc.sensors import gnss
from swarmgnc.sensors import imu
from swarmgnc.sensors import magnetometer as mag
from swarmgnc.sensors.imu import GRAVITY, sample_decimation
from swarmgnc.vehicles.ground_robot import level_quat

# ---- random streams: one per sensor (the ground robot has encoders where the quadrotor has a barometer) ---
STREAM = Layout("estimator_streams", imu=1, mag=1, gnss=1, baro_or_enc=1)

# ---- quadrotor packing: the sensors' parameters, then the navigation's (navigation.quad_nav.PARAMS, from QP.nav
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


def _sensor_streams(seed: int, name: str, fourth: str) -> np.ndarray:
    """One random stream per sensor: IMU, magnetometer, GNSS and the fourth (barometer or encoders)."""
    streams = np.zeros((STREAM.size, 4), dtype=np.uint64)
    for row, sensor in ((STREAM.imu, "imu"), (STREAM.mag, "magnetometer"), (STREAM.gnss, "gnss"), (STREAM.baro_or_enc, fourth)):
        streams[row] = make_stream(seed, f"{name}/{sensor}")
    return streams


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


class QuadEstimator(_Readiness):
    """The packed arrays of one quadrotor's estimated-state source, and Python access to them.

    The fast loop calls ``quad_estimate_step(step, t, p, v, q, omega, f_body, est.prm, est.st,
    est.hist, est.streams, est.out)`` every physics step; ``step``/``run`` do the same from Python.

    ``initial_position`` (NED m) / ``initial_yaw`` (rad): where the vehicle was placed (the scenario's initial
    pose), the estimate until the filters are seeded. None: the plant's pose at the first step, which is the
    same placement (the vehicle is put there before it starts)."""

    _READY = slice(QS.nav_ready, QS.size)

    def __init__(self, config: QuadEstimatorConfig, physics_rate_hz: float, seed: int = 0, name: str = "quad",
                 initial_position=None, initial_yaw: float | None = None):
        self.config = c = config
        self.physics_rate_hz = float(physics_rate_hz)
        imu_dec, mag_dec, gnss_dec, lat_steps = _common_decimations(c, physics_rate_hz)
        baro_dec = sample_decimation(c.barometer.rate_hz, physics_rate_hz, "barometer.rate_hz")
        if (c.tilt_baseline_s + c.gnss.latency_s) * c.gnss.rate_hz > C_SLOTS - 4:
            raise UserError("navigation.tilt_baseline_s: baseline plus latency too long for the buffer")
        self.attitude_params = c.attitude_params()
        self.position_params = c.position_params(physics_rate_hz)
        if self.position_params.hist_len < (c.gnss.latency_s + 0.1) * c.imu.rate_hz:
            raise UserError("navigation.position.hist_len: the history is shorter than the GNSS latency")

        self.prm = np.zeros(QP.size)
        self.prm[QP.imu:QP.mag] = c.imu.to_array()
        self.prm[QP.mag:QP.gnss] = c.magnetometer.to_array()
        self.prm[QP.gnss:QP.baro] = c.gnss.to_array()
        self.prm[QP.baro:QP.nav] = c.barometer.to_array()
        self.readiness_params = c.readiness_params()
        self.prm[QP.nav:QP.size] = qnav.quad_nav_params(
            self.attitude_params, self.position_params, self.readiness_params, imu_dt=1.0 / c.imu.rate_hz,
            latency=lat_steps / physics_rate_hz, tilt_aiding=c.tilt_aiding, tilt_baseline=c.tilt_baseline_s,
            tilt_hold=2.5 / c.gnss.rate_hz, use_gnss_velocity=c.use_gnss_velocity,
            tilt_freeze_max=c.tilt_freeze_max_s, level_accel=c.outage_level_accel, moving_speed=0.3,
            imu_decim=imu_dec, gnss_decim=gnss_dec)

        self.streams = _sensor_streams(seed, name, "barometer")

        self.st = np.zeros(QS.size)
        imu.imu_init(self.prm[QP.imu:QP.mag], self.st[QS.imu:QS.imu_out], self.streams[STREAM.imu], float(imu_dec))
        mag.mag_init(self.prm[QP.mag:QP.gnss], self.st[QS.mag:QS.mag_out], float(mag_dec))
        gnss.gnss_init(self.prm[QP.gnss:QP.baro], self.st[QS.gnss:QS.gnss_out], self.streams[STREAM.gnss],
                       float(gnss_dec), float(lat_steps))
        baro.baro_init(self.prm[QP.baro:QP.nav], self.st[QS.baro:QS.baro_out], float(baro_dec))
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
        every physics step). While it does, the height estimate is the ground's (module docstring)."""
        return bool(self.st[QS.nav_est + ES.landed] > 0.0)

    @landed.setter
    def landed(self, value: bool) -> None:
        self.st[QS.nav_est + ES.landed] = 1.0 if value else 0.0

    @property
    def ground_z(self) -> float:
        """NED height of the ground the estimator references its height to (NaN until it has rested on it)."""
        return float(self.st[QS.nav_est + ES.ground_z])

    def step(self, step: int, t: float, p, v, q, omega, f_body) -> None:
        quad_estimate_step(int(step), float(t), np.asarray(p, float), np.asarray(v, float), np.asarray(q, float),
                           np.asarray(omega, float), np.asarray(f_body, float), self.prm, self.st, self.hist,
                           self.streams, self.out)

    def run(self, step0: int, P, V, Q, W, F) -> np.ndarray:
        """Feed N physics steps of truth (arrays (N, 3) / (N, 4)); returns the estimates (N, EST.size)."""
        log = np.zeros((len(P), EST.size))
        quad_estimate_run(int(step0), 1.0 / self.physics_rate_hz, np.ascontiguousarray(P, float),
                          np.ascontiguousarray(V, float), np.ascontiguousarray(Q, float),
                          np.ascontiguousarray(W, float), np.ascontiguousarray(F, float), self.prm, self.st,
                          self.hist, self.streams, self.out, log)
        return log

    @property
    def true_gyro_bias(self) -> np.ndarray:
        """Simulator truth of the IMU's gyro bias (rad/s), for tests and plots."""
        return self.st[QS.imu + imu.STATE.gyro_bias:QS.imu + imu.STATE.gyro_bias + 3].copy()

    @property
    def gnss_error(self) -> np.ndarray:
        """Simulator truth of the GNSS slowly varying error (m, NED), for tests and plots."""
        return self.st[QS.gnss + gnss.STATE.gm:QS.gnss + gnss.STATE.gm + 3].copy()


# ---- quadrotor kernels: sample the sensors, then navigation.quad_nav ----------------------------------
@njit
def _next_sample(step, decim_value):
    """The first step after ``step`` that is a multiple of the decimation (a sensor's next sample)."""
    decim = int(decim_value)
    return float(step - step % decim + decim)


@njit
def quad_estimate_step(step, t, p, v, q, omega, f_body, prm, st, hist, streams, out):
    """One physics step (index ``step``, time ``t`` s) of the quadrotor's estimated-state source.

    Truth in: ``p``, ``v`` (NED m, m/s), ``q`` (body→NED), ``omega`` (body rad/s), ``f_body`` the
    specific force R^T(v̇ − g u3) (m/s², body). Estimate out: ``out`` (EST.size), indices E_*."""
    _prior_from_truth(st, p, q)
    if _no_event(st, step, out):
        # no sensor samples or delivers on this step (most physics steps): the estimate only ages
        quad_nav_age(t, st[QS.nav:QS.size], out)
        return
    gnss_instant = _quad_sensors(step, t, p, v, q, omega, f_body, prm, st, streams)
    quad_nav_update(t, gnss_instant, prm[QP.nav_est + EST_PARAMS.imu_dt], st[QS.imu_out:QS.mag], st[QS.mag_out:QS.gnss],
                    st[QS.gnss_out:QS.baro], st[QS.baro_out:QS.nav], prm[QP.nav:QP.size], st[QS.nav:QS.size], hist, out)
    _next_event(st, step)


@njit
def _prior_from_truth(st, p, q):
    """No pose given: the vehicle was placed where the plant starts (the scenario's initial pose)."""
    if st[QS.nav_est + ES.prior_set] == 0.0:
        b = QS.nav_est + ES.prior
        for i in range(3):
            st[b + i] = p[i]
        st[b + 3] = att.yaw_of_quat(q)
        st[QS.nav_est + ES.prior_set] = 1.0


@njit
def _no_event(st, step, out):
    """Before the next sensor event (and with a valid estimate): flag "no new sample" as the sensors' step
    kernels would, without calling them, and return True."""
    if st[QS.nav_est + ES.last_step] < step < st[QS.nav_est + ES.next_event] and out[EST.valid] > 0.0:
        st[QS.imu_out + imu.OUT.new] = 0.0
        st[QS.mag_out + mag.OUT.new] = 0.0
        st[QS.gnss_out + gnss.OUT.new] = 0.0
        st[QS.baro_out + baro.OUT.new] = 0.0
        st[QS.nav_est + ES.last_step] = step
        return True
    return False


@njit
def _next_event(st, step):
    st[QS.nav_est + ES.last_step] = step
    st[QS.nav_est + ES.next_event] = min(_next_sample(step, st[QS.imu + imu.STATE.decim]),
                                     _next_sample(step, st[QS.mag + mag.STATE.decim]),
                                     _next_sample(step, st[QS.baro + baro.STATE.decim]),
                                     gnss.gnss_next_event(st[QS.gnss:QS.gnss_out], step))


@njit
def _quad_sensors(step, t, p, v, q, omega, f_body, prm, st, streams):
    """The four sensors sampled from the truth into their records in ``st``; returns whether the receiver
    takes a fix on this IMU sample's physics steps (the tilt reference stores its integral then)."""
    imu.imu_step(prm[QP.imu:QP.mag], st[QS.imu:QS.imu_out], streams[STREAM.imu], step, t, omega, f_body,
                 st[QS.imu_out:QS.mag])
    mag.mag_step(prm[QP.mag:QP.gnss], st[QS.mag:QS.mag_out], streams[STREAM.mag], step, t, q, p, st[QS.mag_out:QS.gnss])
    gnss.gnss_step(prm[QP.gnss:QP.baro], st[QS.gnss:QS.gnss_out], streams[STREAM.gnss], step, t, p, v,
                   st[QS.gnss_out:QS.baro])
    baro.baro_step(prm[QP.baro:QP.nav], st[QS.baro:QS.baro_out], streams[STREAM.baro_or_enc], step, t, p[2],
                   st[QS.baro_out:QS.nav])
    ep = prm[QP.nav_est:QP.size]
    return step % int(ep[EST_PARAMS.gnss_decim]) < int(ep[EST_PARAMS.imu_decim])


@njit
def quad_estimate_run(step0, dt, P, V, Q, W, F, prm, st, hist, streams, out, log):
    """``quad_estimate_step`` over N physics steps of truth rows; row k of ``log`` = the estimate after step k."""
    for k in range(P.shape[0]):
        step = step0 + k
        quad_estimate_step(step, step * dt, P[k], V[k], Q[k], W[k], F[k], prm, st, hist, streams, out)
        for j in range(EST.size):
            log[k, j] = out[j]


# ---- as the quadrotor's parts (core.parts): the simulator's sensors, the onboard navigation -------------
# The sample records (what navigation reads) sit in ``st`` at QS.imu_out, QS.mag_out, QS.gnss_out, QS.baro_out
# (sensors.imu.OUT, magnetometer.OUT, gnss OUT_*, barometer.OUT), with ``flags`` (EST_FLAGS) beside them.
EST_FLAGS = Layout("estimated_source_flags",
                   gnss_instant=1)  # 1: the GNSS receiver takes a fix at this step's IMU sample
EstimatedSensors = namedtuple("EstimatedSensors", "prm st streams flags out")
EstimatedSource = namedtuple("EstimatedSource", "prm st hist out params flags")


@implements(sensors_sample, EstimatedSensors)
def _estimated_sensors_sample(sensors, x, spec_force, t, step, control_now):
    st = sensors.st
    _prior_from_truth(st, x[0:3], x[6:10])
    if _no_event(st, step, sensors.out):
        sensors.flags[EST_FLAGS.gnss_instant] = 0.0
        return
    gnss_instant = _quad_sensors(step, t, x[0:3], x[3:6], x[6:10], x[10:13], spec_force, sensors.prm, st, sensors.streams)
    sensors.flags[EST_FLAGS.gnss_instant] = 1.0 if gnss_instant else 0.0
    _next_event(st, step)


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


class GroundEstimator(_Readiness):
    """The packed arrays of one ground robot's estimated-state source.

    The fast loop calls ``ground_estimate_step(step, t, x, y, psi, v, omega, wheel_rate_r,
    wheel_rate_l, est.prm, est.st, est.streams, est.out)`` every physics step.

    ``initial_pose`` (x, y NED m, ψ rad): where the robot was placed, its estimate until the fusion is seeded;
    None: the plant's pose at the first step (the same placement)."""

    _READY = slice(GS.nav_ready, GS.size)

    def __init__(self, config: GroundEstimatorConfig, physics_rate_hz: float, seed: int = 0, name: str = "ugv",
                 initial_pose=None):
        self.config = c = config
        self.physics_rate_hz = float(physics_rate_hz)
        imu_dec, mag_dec, gnss_dec, lat_steps = _common_decimations(c, physics_rate_hz)
        enc_dec = sample_decimation(c.encoders.rate_hz, physics_rate_hz, "encoders.rate_hz")
        if c.gnss.latency_s * c.encoders.rate_hz > RING_SLOTS - 2:
            raise UserError("gnss.latency_s: longer than the odometry history kept for latency compensation")
        self.attitude_params = c.attitude_params()
        self.odometry_params = c.odometry_params()
        self.wheel_params = c.wheel_params()

        self.prm = np.zeros(GP.size)
        self.prm[GP.imu:GP.mag] = c.imu.to_array()
        self.prm[GP.mag:GP.gnss] = c.magnetometer.to_array()
        self.prm[GP.gnss:GP.enc] = c.gnss.to_array()
        self.prm[GP.enc:GP.nav] = c.encoders.to_array()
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

        self.streams = _sensor_streams(seed, name, "encoders")

        self.st = np.zeros(GS.size)
        imu.imu_init(self.prm[GP.imu:GP.mag], self.st[GS.imu:GS.imu_out], self.streams[STREAM.imu], float(imu_dec))
        mag.mag_init(self.prm[GP.mag:GP.gnss], self.st[GS.mag:GS.mag_out], float(mag_dec))
        gnss.gnss_init(self.prm[GP.gnss:GP.enc], self.st[GS.gnss:GS.gnss_out], self.streams[STREAM.gnss],
                       float(gnss_dec), float(lat_steps))
        enc.encoders_init(self.prm[GP.enc:GP.nav], self.st[GS.enc:GS.enc_out], float(enc_dec))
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

    def step(self, step: int, t: float, x: float, y: float, psi: float, v: float, omega: float,
             wheel_rate_r: float, wheel_rate_l: float) -> None:
        ground_estimate_step(int(step), float(t), float(x), float(y), float(psi), float(v), float(omega),
                             float(wheel_rate_r), float(wheel_rate_l), self.prm, self.st, self.streams, self.out)

    def run(self, step0: int, X) -> np.ndarray:
        """Feed N physics steps of truth rows ``X`` (N, 7) = x, y, ψ, v, ω, wheel rate R, L;
        returns the estimates (N, EST.size)."""
        log = np.zeros((len(X), EST.size))
        ground_estimate_run(int(step0), np.ascontiguousarray(X, float), self.prm, self.st, self.streams,
                            self.out, log)
        return log


@njit
def ground_estimate_step(step, t, x, y, psi, v, omega, wheel_rate_r, wheel_rate_l, prm, st, streams, out):
    """One physics step of the ground robot's estimated-state source: the simulated sensors
    (``ground_sense_step``), then the navigation on their sample records (``navigation.ground_nav``).

    Truth in: planar pose ``x``, ``y`` (NED m), heading ``psi`` (rad), forward speed ``v`` (m/s), yaw
    rate ``omega`` (rad/s, about z down), wheel speeds (rad/s, positive rolling forward)."""
    ground_sense_step(step, t, x, y, psi, v, omega, wheel_rate_r, wheel_rate_l, prm, st, streams, out)
    imu_s, mag_s, gnss_s, enc_s = ground_sample_records(st)
    if nav_idle(imu_s, mag_s, gnss_s, enc_s, out):  # most steps: the estimate only ages
        out[EST.t_since_fix] = t - st[GS.nav_est + GE.t_fix]
    else:
        ground_nav_update(t, imu_s, mag_s, gnss_s, enc_s, prm[GP.nav:GP.size], st[GS.nav:GS.size], out)


@njit
def ground_sample_records(st):
    """The sensors' sample records in the state (views): IMU, magnetometer, GNSS, encoders."""
    return st[GS.imu_out:GS.mag], st[GS.mag_out:GS.gnss], st[GS.gnss_out:GS.enc], st[GS.enc_out:GS.nav]


@njit
def ground_sense_step(step, t, x, y, psi, v, omega, wheel_rate_r, wheel_rate_l, prm, st, streams, out):
    """The simulated sensors of one physics step: each due sensor samples the truth into its record
    (``ground_sample_records``). The robot is level: the IMU sees ω_b = [0, 0, ω] and f_b = R^T(a − g u3)
    with a from v̇ and v ω. ``out`` is only read: before the next sensor event, with a valid estimate, the
    records are flagged "no new sample" without calling the sensors (the navigation then only ages the
    estimate, as the sensors' own steps would leave it)."""
    g = GS.nav_est
    dt = prm[GP.nav_est + GROUND_EST_PARAMS.dt]
    # truth -> sensor inputs: the wheel angles and the previous speed, every step
    if st[g + GE.started] == 0.0:
        st[g + GE.started] = 1.0
        st[g + GE.v_prev] = v
        if st[g + GE.prior_set] == 0.0:
            # no pose given: the robot was placed where the plant starts (the scenario's initial pose)
            st[g + GE.prior] = x
            st[g + GE.prior + 1] = y
            st[g + GE.prior + 2] = psi
            st[g + GE.prior_set] = 1.0
    else:
        st[g + GE.angle] += wheel_rate_r * dt
        st[g + GE.angle + 1] += wheel_rate_l * dt
    v_prev = st[g + GE.v_prev]
    st[g + GE.v_prev] = v
    if st[g + GE.last_step] < step < st[g + GE.next_event] and out[EST.valid] > 0.0:
        # no sensor samples or delivers on this step (most physics steps): do what their step kernels
        # would do (flag "no new sample") without calling them
        st[GS.imu_out + imu.OUT.new] = 0.0
        st[GS.mag_out + mag.OUT.new] = 0.0
        st[GS.gnss_out + gnss.OUT.new] = 0.0
        st[GS.enc_out + enc.OUT.new] = 0.0
        st[g + GE.last_step] = step
        return
    _ground_sensors(step, t, x, y, psi, v, omega, (v - v_prev) / dt, prm, st, streams)
    st[g + GE.last_step] = step
    st[g + GE.next_event] = min(_next_sample(step, st[GS.imu + imu.STATE.decim]),
                                _next_sample(step, st[GS.mag + mag.STATE.decim]),
                                _next_sample(step, st[GS.enc + enc.STATE.decim]),
                                gnss.gnss_next_event(st[GS.gnss:GS.gnss_out], step))


@njit
def _ground_sensors(step, t, x, y, psi, v, omega, vdot, prm, st, streams):
    """The sensors of ``ground_sense_step`` on a step where one may sample (``vdot``: the plant's v̇)."""
    ge = st[GS.nav_est:GS.size]
    # the sensors read the truth only at their sampling steps: on the others it is not formed
    attitude_due = step % int(st[GS.imu + imu.STATE.decim]) == 0 or step % int(st[GS.mag + mag.STATE.decim]) == 0
    c = 1.0
    s = 0.0
    if attitude_due or step % int(st[GS.gnss + gnss.STATE.decim]) == 0:
        c = math.cos(psi)
        s = math.sin(psi)
    q = (1.0, 0.0, 0.0, 0.0)
    f_b = (0.0, 0.0, 0.0)
    if attitude_due:
        # the IMU and the magnetometer need the attitude and the specific force
        # f_b = Rᵀ (a − g u3) (imu.specific_force_body's arithmetic)
        q = level_quat(psi)
        f_b = att.mat_t_vec(att.rot_tuple(q), (vdot * c - v * omega * s, vdot * s + v * omega * c, 0.0 - GRAVITY))
    w_b = (0.0, 0.0, omega)
    p = (x, y, 0.0)
    vw = (v * c, v * s, 0.0)

    imu_s, mag_s, gnss_s, enc_s = ground_sample_records(st)
    imu.imu_step(prm[GP.imu:GP.mag], st[GS.imu:GS.imu_out], streams[STREAM.imu], step, t, w_b, f_b, imu_s)
    mag.mag_step(prm[GP.mag:GP.gnss], st[GS.mag:GS.mag_out], streams[STREAM.mag], step, t, q, p, mag_s)
    gnss.gnss_step(prm[GP.gnss:GP.enc], st[GS.gnss:GS.gnss_out], streams[STREAM.gnss], step, t, p, vw, gnss_s)
    enc.encoders_step(prm[GP.enc:GP.nav], st[GS.enc:GS.enc_out], streams[STREAM.baro_or_enc], step, t,
                      ge[GE.angle], ge[GE.angle + 1], enc_s)


@njit
def ground_estimate_run(step0, X, prm, st, streams, out, log):
    """``ground_estimate_step`` over N rows of truth ``X`` (x, y, ψ, v, ω, wheel rate R, L)."""
    arrays = borrow((prm, st, streams, out))  # no reference counts on the steps' views (core.parts)
    prm = arrays[0]
    st = arrays[1]
    streams = arrays[2]
    out = arrays[3]
    dt = prm[GP.nav_est + GROUND_EST_PARAMS.dt]
    for k in range(X.shape[0]):
        step = step0 + k
        r = X[k]
        ground_estimate_step(step, step * dt, r[0], r[1], r[2], r[3], r[4], r[5], r[6], prm, st, streams, out)
        for j in range(EST.size):
            log[k, j] = out[j]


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
