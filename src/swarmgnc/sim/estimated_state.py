"""The ``navigation: estimated`` state source in the simulator: its simulated sensors, sampled from the plant.

Called once per physics step with the TRUE plant signals, a kernel here samples the simulated sensors
(``swarmgnc.sensors``) when they are due and hands their sample records to the navigation filters, which see
nothing else, for the estimated state the onboard controller uses. The navigation's arrays, layouts,
configurations and onboard part are ``navigation.estimated_source``'s (re-exported here); this module adds the
sensors' regions of those arrays (``QuadEstimator``, ``GroundEstimator``, ``add_ground_sensors``) and the
kernels that sample them.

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
filters' own arrays at the layouts ``QP`` / ``QS`` (``GP`` / ``GS``; ``navigation.estimated_source``: the
navigation's part, from ``QP.nav`` / ``QS.nav`` on, is ``navigation.quad_nav``'s layout); ``hist`` is the position
filter's ring buffer;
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

import numpy as np

from swarmgnc.core.jit import njit
from swarmgnc.core.layout import Layout
from swarmgnc.core.parts import borrow, implements
from swarmgnc.core.quad_steps import sensors_sample
from swarmgnc.core.rng import make_stream
from swarmgnc.navigation import attitude as att
from swarmgnc.navigation import quad_nav as qnav  # noqa: F401 (re-exported)
from swarmgnc.navigation.estimated_source import (  # noqa: F401 (the navigation's arrays, layouts, part: re-exported)
    EST_FLAGS, GP, GS, QP, QS, EstimatedSource, GroundEstimatorConfig, GroundNavigation, QuadEstimatorConfig,
    QuadNavigation, nav_ready_flags, nav_ready_into)
from swarmgnc.navigation.ground_nav import (  # noqa: F401 (the ground navigation's parameters and state: re-exported)
    GE, GROUND_EST_PARAMS, ground_nav_update, nav_idle, write_ground_out)
from swarmgnc.navigation.quad_nav import (  # the estimate layout (shared with the ground robot) and the parts used here
    ES, EST, EST_PARAMS, quad_nav_age, quad_nav_update)
from swarmgnc.sensors import barometer as baro
from swarmgnc.sensors import encoders as enc
from swarmgnc.sensors import gnss
from swarmgnc.sensors import imu
from swarmgnc.sensors import magnetometer as mag
from swarmgnc.sensors.imu import GRAVITY
from swarmgnc.vehicles.ground_robot import level_quat

# ---- random streams: one per sensor (the ground robot has encoders where the quadrotor has a barometer) ---
STREAM = Layout("estimator_streams", imu=1, mag=1, gnss=1, baro_or_enc=1)
# the sensors' part of the quadrotor's estimated source, on the navigation's arrays (prm, st: their regions)
EstimatedSensors = namedtuple("EstimatedSensors", "prm st streams flags out")


def _sensor_streams(seed: int, name: str, fourth: str) -> np.ndarray:
    """One random stream per sensor: IMU, magnetometer, GNSS and the fourth (barometer or encoders)."""
    streams = np.zeros((STREAM.size, 4), dtype=np.uint64)
    for row, sensor in ((STREAM.imu, "imu"), (STREAM.mag, "magnetometer"), (STREAM.gnss, "gnss"), (STREAM.baro_or_enc, fourth)):
        streams[row] = make_stream(seed, f"{name}/{sensor}")
    return streams


class QuadEstimator(QuadNavigation):
    """The packed arrays of one quadrotor's estimated-state source with its simulated sensors, and Python access
    to them: ``navigation.estimated_source.QuadNavigation``'s arrays, the sensors' regions set up too (their
    parameters, their state, one random stream each, named by ``seed`` and ``name``).

    The fast loop calls ``quad_estimate_step(step, t, p, v, q, omega, f_body, est.prm, est.st,
    est.hist, est.streams, est.out)`` every physics step; ``step``/``run`` do the same from Python."""

    def __init__(self, config: QuadEstimatorConfig, physics_rate_hz: float, seed: int = 0, name: str = "quad",
                 initial_position=None, initial_yaw: float | None = None):
        super().__init__(config, physics_rate_hz, initial_position, initial_yaw)
        c = config
        imu_dec, mag_dec, gnss_dec, lat_steps = self.decimations
        self.prm[QP.imu:QP.mag] = c.imu.to_array()
        self.prm[QP.mag:QP.gnss] = c.magnetometer.to_array()
        self.prm[QP.gnss:QP.baro] = c.gnss.to_array()
        self.prm[QP.baro:QP.nav] = c.barometer.to_array()
        self.streams = _sensor_streams(seed, name, "barometer")
        imu.imu_init(self.prm[QP.imu:QP.mag], self.st[QS.imu:QS.imu_out], self.streams[STREAM.imu], float(imu_dec))
        mag.mag_init(self.prm[QP.mag:QP.gnss], self.st[QS.mag:QS.mag_out], float(mag_dec))
        gnss.gnss_init(self.prm[QP.gnss:QP.baro], self.st[QS.gnss:QS.gnss_out], self.streams[STREAM.gnss],
                       float(gnss_dec), float(lat_steps))
        baro.baro_init(self.prm[QP.baro:QP.nav], self.st[QS.baro:QS.baro_out], float(self.baro_decimation))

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


# =====================================================================================================
# ground robot
# =====================================================================================================
class GroundEstimator(GroundNavigation):
    """The packed arrays of one ground robot's estimated-state source with its simulated sensors:
    ``navigation.estimated_source.GroundNavigation``'s arrays, the sensors' regions set up too (their parameters,
    their state, one random stream each, named by ``seed`` and ``name``).

    The fast loop calls ``ground_estimate_step(step, t, x, y, psi, v, omega, wheel_rate_r,
    wheel_rate_l, est.prm, est.st, est.streams, est.out)`` every physics step."""

    def __init__(self, config: GroundEstimatorConfig, physics_rate_hz: float, seed: int = 0, name: str = "ugv",
                 initial_pose=None):
        super().__init__(config, physics_rate_hz, initial_pose)
        add_ground_sensors(self, seed, name)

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


def add_ground_sensors(nav: GroundNavigation, seed: int, name: str) -> None:
    """Set up the simulated sensors' regions of a ground robot's navigation arrays (their parameters and state)
    and give it ``streams``, one random stream per sensor named by ``seed`` and ``name``."""
    c = nav.config
    imu_dec, mag_dec, gnss_dec, lat_steps = nav.decimations
    prm, st = nav.prm, nav.st
    prm[GP.imu:GP.mag] = c.imu.to_array()
    prm[GP.mag:GP.gnss] = c.magnetometer.to_array()
    prm[GP.gnss:GP.enc] = c.gnss.to_array()
    prm[GP.enc:GP.nav] = c.encoders.to_array()
    nav.streams = _sensor_streams(seed, name, "encoders")
    imu.imu_init(prm[GP.imu:GP.mag], st[GS.imu:GS.imu_out], nav.streams[STREAM.imu], float(imu_dec))
    mag.mag_init(prm[GP.mag:GP.gnss], st[GS.mag:GS.mag_out], float(mag_dec))
    gnss.gnss_init(prm[GP.gnss:GP.enc], st[GS.gnss:GS.gnss_out], nav.streams[STREAM.gnss], float(gnss_dec),
                   float(lat_steps))
    enc.encoders_init(prm[GP.enc:GP.nav], st[GS.enc:GS.enc_out], float(nav.enc_decimation))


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
