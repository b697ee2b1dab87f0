"""The ground robot's fast loop: plant, state source, controller and log in one compiled function that
advances a robot by one guidance period (DESIGN "The two loops").

Per physics step k (t = k dt): the motion-capture sensor takes a sample when one is due; at a controller
tick the state source gives the pose (``truth``, or the latest delayed noisy ``mocap`` sample with a yaw
rate from differenced mocap headings, low-passed; or ``estimated``: IMU, magnetometer, GNSS and wheel encoders
through the odometry fusion of ``sim.estimated_state``, the robot standing still until it is initialised, or
with ``hold_until_nav_ready`` (missions) until its navigation is ready), the
controller (``bs``, ``kanayama`` or ``pid``)
computes (v_c, ω_c) against the reference of that tick, a log row is written at the log ticks (a
multiple of the controller period, so the reference in the log is the exact one at that time); then the
plant advances by dt with the held command.

``GroundRobotSim`` wraps it: ``.run(duration) -> dict of arrays``. Same seed ⇒ identical numbers.
"""

from __future__ import annotations

import math

import numpy as np

from swarmgnc.control import ugv_backstepping, ugv_kanayama, ugv_pid
from swarmgnc.control.ugv_backstepping import backstepping_control
from swarmgnc.control.ugv_controllers import UGV_PARAMS
from swarmgnc.control.ugv_kanayama import MEAS, MEM_SIZE, OUT, REF, kanayama_control
from swarmgnc.control.ugv_pid import pid_control
from swarmgnc.core import rng
from swarmgnc.core.errors import UserError
from swarmgnc.core.jit import njit
from swarmgnc.core.layout import Layout
from swarmgnc.core.rotations import wrap_angle
from swarmgnc.guidance import ground_reference
from swarmgnc.navigation.attitude import yaw_of_quat
from swarmgnc.sensors.mocap import MocapParams, mocap_read, mocap_update, new_buffer
from swarmgnc.sim import estimated_state as es
from swarmgnc.vehicles import ground_robot as gr
from swarmgnc.vehicles.ground_robot import (
    KIND_CAR,
    GroundRobotParams,
    ground_robot_step,
    initial_state,
    level_quat,
)

CTRL_BS = 0
CTRL_KANAYAMA = 1
CTRL_PID = 2
_CTRL_KINDS = {ugv_backstepping.NAME: CTRL_BS, ugv_kanayama.NAME: CTRL_KANAYAMA, ugv_pid.NAME: CTRL_PID}
CONTROLLERS = {name: (_CTRL_KINDS[name], params) for name, params in UGV_PARAMS.items()}  # name -> (kind, params)

SOURCE_TRUTH = 0
SOURCE_MOCAP = 1
SOURCE_ESTIMATED = 2
SOURCES = {"truth": SOURCE_TRUTH, "mocap": SOURCE_MOCAP, "estimated": SOURCE_ESTIMATED}

# log columns: one row per controller tick (GroundRobotSim.log() names them by these fields)
LOG = Layout("ground_loop_log", t=1, x=1, y=1, psi=1, vx=1, vy=1, v=1, omega=1, x_d=1, y_d=1, psi_d=1, v_d=1,
               omega_d=1, v_cmd=1, omega_cmd=1, mode=1, lyapunov=1, x_est=1, y_est=1, psi_est=1, omega_est=1, v_est=1,
               degraded=1)
LOG_NAMES = LOG.field_names()

# estimator memory (mocap source)
MOCAP_EST = Layout(
    "ground_loop_mocap_est",
    have=1,
    psi=1,
    t=1,
    w=1,
    qw=4,  # last quaternion seen (to detect a new sample), 4 values
)

_YAW_RATE_CUTOFF_HZ = 15.0  # low-pass on the differenced mocap heading


@njit
def _run_controller(kind, meas, ref, gains, mem, dt, out):
    if kind == CTRL_BS:
        backstepping_control(meas, ref, gains, mem, dt, out)
    elif kind == CTRL_KANAYAMA:
        kanayama_control(meas, ref, gains, mem, dt, out)
    else:
        pid_control(meas, ref, gains, mem, dt, out)


@njit
def _mocap_estimate(t, mocap_params, mocap_buf, est, meas, p3, q4):
    """Pose from the latest delayed mocap sample; yaw rate from successive samples. False before any."""
    if not mocap_read(t, mocap_params, mocap_buf, p3, q4):
        return False
    new = est[MOCAP_EST.have] == 0.0
    for i in range(4):
        if q4[i] != est[MOCAP_EST.qw + i]:
            new = True
    if new:
        psi = yaw_of_quat(q4)
        if est[MOCAP_EST.have] != 0.0 and t > est[MOCAP_EST.t]:
            rate = wrap_angle(psi - est[MOCAP_EST.psi]) / (t - est[MOCAP_EST.t])
            alpha = 1.0 - math.exp(-2.0 * math.pi * _YAW_RATE_CUTOFF_HZ * (t - est[MOCAP_EST.t]))
            est[MOCAP_EST.w] += alpha * (rate - est[MOCAP_EST.w])
        est[MOCAP_EST.have] = 1.0
        est[MOCAP_EST.psi] = psi
        est[MOCAP_EST.t] = t
        for i in range(4):
            est[MOCAP_EST.qw + i] = q4[i]
    meas[MEAS.x] = p3[0]
    meas[MEAS.y] = p3[1]
    meas[MEAS.psi] = est[MOCAP_EST.psi]
    meas[MEAS.w] = est[MOCAP_EST.w]
    return True


@njit
def ground_run_period(k0, n_steps, dt, state, plant, slip_stream, ctrl_kind, gains, mem, ctrl_div, refs,
                      source, mocap_params, mocap_buf, mocap_stream, est, cmd, log_div, log, n_log,
                      nav_prm, nav_st, nav_streams, nav_out):
    """Advance one robot by n_steps physics steps of dt (s) from step index k0.

    ``refs`` holds one reference row per controller tick in [k0, k0 + n_steps) (ticks at k % ctrl_div
    == 0, in order); ``cmd`` (OUT.size,) carries the held command across calls; log rows are written
    from ``n_log`` at the log ticks (log_div a multiple of ctrl_div). Returns the new log count.
    """
    meas = np.zeros(MEAS.size)
    p3 = np.zeros(3)
    q4 = np.zeros(4)
    q_true = np.zeros(4)  # the true attitude for the mocap sensor
    sat = np.zeros(2)
    dt_ctrl = dt * ctrl_div
    j = 0
    for i in range(n_steps):
        k = k0 + i
        t = k * dt
        if source == SOURCE_MOCAP:
            p3[0] = state[gr.STATE.x]
            p3[1] = state[gr.STATE.y]
            p3[2] = 0.0
            q = level_quat(state[gr.STATE.psi])
            for c in range(4):
                q_true[c] = q[c]
            mocap_update(t, p3, q_true, mocap_params, mocap_buf, mocap_stream)
        elif source == SOURCE_ESTIMATED:
            if plant[gr.PLANT.kind] == KIND_CAR:  # one drive speed: both "wheels" turn at v / r
                w_r = state[gr.STATE.act1] / plant[gr.PLANT.wheel_radius_m]
                w_l = w_r
            else:
                w_r = state[gr.STATE.act1]
                w_l = state[gr.STATE.act2]
            es.ground_estimate_step(k, t, state[gr.STATE.x], state[gr.STATE.y], state[gr.STATE.psi],
                                    state[gr.STATE.v], state[gr.STATE.w], w_r, w_l,
                                    nav_prm, nav_st, nav_streams, nav_out)
        if k % ctrl_div == 0:
            ref = refs[j]
            j += 1
            have = True
            if source == SOURCE_MOCAP:
                have = _mocap_estimate(t, mocap_params, mocap_buf, est, meas, p3, q4)
            elif source == SOURCE_ESTIMATED:
                have = nav_out[es.EST.valid] != 0.0
                if nav_prm[es.GP_EST + es.GROUND_EST_PARAMS.hold_until_ready] != 0.0:
                    # in a mission: still until navigation is ready (creeping on a fresh, noisy fix drove loops)
                    have = nav_out[es.EST.nav_ready] != 0.0
                meas[MEAS.x] = nav_out[es.EST.p]
                meas[MEAS.y] = nav_out[es.EST.p + 1]
                meas[MEAS.psi] = nav_out[es.EST.psi]
                meas[MEAS.w] = nav_out[es.EST.w + 2]
            else:
                meas[MEAS.x] = state[gr.STATE.x]
                meas[MEAS.y] = state[gr.STATE.y]
                meas[MEAS.psi] = state[gr.STATE.psi]
                meas[MEAS.w] = state[gr.STATE.w]
            if have:
                _run_controller(ctrl_kind, meas, ref, gains, mem, dt_ctrl, cmd)
            else:  # no pose yet: stand still
                cmd[OUT.v] = 0.0
                cmd[OUT.w] = 0.0
                cmd[OUT.mode] = -1.0
                cmd[OUT.lyap] = np.nan
            if k % log_div == 0 and n_log < log.shape[0]:
                row = log[n_log]
                row[LOG.t] = t
                row[LOG.x] = state[gr.STATE.x]
                row[LOG.y] = state[gr.STATE.y]
                row[LOG.psi] = state[gr.STATE.psi]
                row[LOG.vx] = state[gr.STATE.v] * math.cos(state[gr.STATE.psi])
                row[LOG.vy] = state[gr.STATE.v] * math.sin(state[gr.STATE.psi])
                row[LOG.v] = state[gr.STATE.v]
                row[LOG.omega] = state[gr.STATE.w]
                for c in range(REF.size):
                    row[LOG.x_d + c] = ref[c]
                row[LOG.v_cmd] = cmd[OUT.v]
                row[LOG.omega_cmd] = cmd[OUT.w]
                row[LOG.mode] = cmd[OUT.mode]
                row[LOG.lyapunov] = cmd[OUT.lyap]
                row[LOG.x_est] = meas[MEAS.x]
                row[LOG.y_est] = meas[MEAS.y]
                row[LOG.psi_est] = meas[MEAS.psi]
                row[LOG.omega_est] = meas[MEAS.w]
                row[LOG.v_est] = nav_out[es.EST.speed] if source == SOURCE_ESTIMATED else np.nan
                row[LOG.degraded] = nav_out[es.EST.degraded] if source == SOURCE_ESTIMATED else 0.0
                n_log += 1
        ground_robot_step(state, cmd[OUT.v], cmd[OUT.w], plant, dt, slip_stream, sat)
    return n_log


def make_controller_params(name: str, robot: GroundRobotParams, **overrides):
    """Default gains of controller ``name`` (bs, kanayama, pid) with the robot's v_max and ω_max."""
    if name not in CONTROLLERS:
        raise UserError(f"controller: unknown controller {name!r}; known: {sorted(CONTROLLERS)}")
    cls = CONTROLLERS[name][1]
    fields = {"v_max_mps": robot.v_max_mps, "omega_max_radps": robot.omega_max_radps}
    if name == ugv_backstepping.NAME and robot.kind == "car":
        fields["turn_in_place"] = False  # a car cannot turn in place
    fields.update(overrides)
    return cls(**fields)


def _controller_name(params) -> str:
    for name, (_, cls) in CONTROLLERS.items():
        if isinstance(params, cls):
            return name
    raise UserError(f"controller: expected one of {sorted(CONTROLLERS)} or its params, got {type(params).__name__}")


class GroundRobotSim:
    """One ground robot following a reference with its compiled fast loop.

    ``robot``: ``GroundRobotParams`` (see ``vehicles.ground_robot`` presets); ``controller``: a name
    (``bs``, ``kanayama``, ``pid``) or a params object of one; ``reference``: any object with
    ``sample(t) -> (N, 5)`` rows [x_d, y_d, ψ_d, v_d, ω_d] (e.g. ``guidance.ground_reference.GroundReference``);
    ``pose0``: initial (x, y, ψ) (m, m, rad), default the reference's pose at t = 0; rates in Hz (the
    controller and log rates must divide the physics rate, the log rate the controller rate);
    ``state_source``: ``truth``, ``mocap`` or ``estimated`` (``navigation``: its sensors and filters, a
    ``sim.estimated_state.GroundEstimatorConfig``; default: the robot's wheel geometry and typical sensors);
    ``hold_until_nav_ready`` (estimated source): the robot stands still until its navigation is ready
    (``E_NAV_READY``), not only initialised — what a mission robot does (a car creeping on a fresh fix for the
    ~11 s before readiness drove loops).
    """

    def __init__(self, robot: GroundRobotParams, controller="bs", reference=None, pose0=None, *,
                 physics_hz: float = 1000.0, control_hz: float = 100.0, guidance_hz: float = 50.0,
                 log_hz: float = 100.0, state_source: str = "truth", mocap: MocapParams | None = None,
                 navigation: "es.GroundEstimatorConfig | None" = None, seed: int = 0, name: str = "ugv0",
                 hold_until_nav_ready: bool = False):
        if reference is None or not hasattr(reference, "sample"):
            raise UserError("reference: expected an object with sample(t) -> (N, 5) rows (x, y, psi, v, omega)")
        if state_source not in SOURCES:
            raise UserError(f"state_source: must be one of {sorted(SOURCES)}, got {state_source!r}")
        self.ctrl_div = self._divisor(physics_hz, control_hz, "control_hz")
        self.guidance_div = self._divisor(physics_hz, guidance_hz, "guidance_hz")
        self.log_div = self._divisor(physics_hz, log_hz, "log_hz")
        if self.log_div % self.ctrl_div:
            raise UserError(f"log_hz: must divide control_hz ({control_hz} Hz), got {log_hz}")
        self.dt = 1.0 / physics_hz
        self.robot = robot
        self.controller_params = (make_controller_params(controller, robot) if isinstance(controller, str)
                                  else controller)
        self.controller_name = _controller_name(self.controller_params)
        self.ctrl_kind = CONTROLLERS[self.controller_name][0]
        self.reference = reference
        self.state_source = state_source
        self.mocap = mocap or MocapParams()
        self.navigation = navigation
        self.hold_until_nav_ready = bool(hold_until_nav_ready)
        self.physics_hz = physics_hz
        self.seed = int(seed)
        self.name = name
        if pose0 is None:
            r0 = np.asarray(reference.sample(np.array([0.0])))[0]
            pose0 = (r0[0], r0[1], r0[2])
        self.pose0 = tuple(float(v) for v in pose0)
        self.reset()

    @staticmethod
    def _divisor(physics_hz, rate, name) -> int:
        if not (rate > 0 and math.isfinite(rate)):
            raise UserError(f"{name}: must be a positive number of Hz, got {rate}")
        div = physics_hz / rate
        if abs(div - round(div)) > 1e-9 or round(div) < 1:
            raise UserError(f"{name}: {rate} Hz must divide the physics rate {physics_hz} Hz")
        return int(round(div))

    def reset(self) -> None:
        """Back to t = 0: initial pose, zero controller memory, fresh seeded streams."""
        self.state = initial_state(*self.pose0)
        self.plant = self.robot.to_array()
        self.gains = self.controller_params.to_array()
        self.mem = np.zeros(MEM_SIZE)
        self.cmd = np.zeros(OUT.size)
        self.est = np.zeros(MOCAP_EST.size)
        self.mocap_params = self.mocap.to_array()
        self.mocap_buf = new_buffer(self.mocap)
        self.slip_stream = rng.make_stream(self.seed, f"{self.name}/slip")
        self.mocap_stream = rng.make_stream(self.seed, f"{self.name}/mocap")
        if self.state_source == "estimated":
            cfg = self.navigation or es.GroundEstimatorConfig(wheel_radius_m=self.robot.wheel_radius_m,
                                                              track_m=self.robot.track_m)
            nav = es.GroundEstimator(cfg, self.physics_hz, seed=self.seed, name=self.name, initial_pose=self.pose0)
            nav.prm[es.GP_EST + es.GROUND_EST_PARAMS.hold_until_ready] = 1.0 if self.hold_until_nav_ready else 0.0
            self.nav_arrays = (nav.prm, nav.st, nav.streams, nav.out)
        else:
            self.nav_arrays = (np.zeros(1), np.zeros(1), np.zeros((es.N_STREAMS, 4), np.uint64), np.zeros(es.EST.size))
        self.step_index = 0

    @property
    def time(self) -> float:
        return self.step_index * self.dt

    def run(self, duration: float) -> dict:
        """Simulate ``duration`` seconds from the current time; returns the log as a dict of 1-D arrays."""
        n_total = int(round(duration / self.dt))
        if n_total <= 0:
            raise UserError(f"duration: must be at least one physics step ({self.dt} s), got {duration}")
        k0 = self.step_index
        ticks = np.arange(k0, k0 + n_total)
        ctrl_ticks = ticks[ticks % self.ctrl_div == 0]
        refs = np.ascontiguousarray(self.reference.sample(ctrl_ticks * self.dt), dtype=float)
        if refs.shape != (ctrl_ticks.size, REF.size) or not np.all(np.isfinite(refs)):
            raise UserError("reference: sample(t) must return finite (N, 5) rows")
        log = np.full((int(np.count_nonzero(ticks % self.log_div == 0)), LOG.size), np.nan)
        n_log = 0
        j = 0
        k = k0
        end = k0 + n_total
        while k < end:
            n = min(self.guidance_div - (k % self.guidance_div), end - k)
            c = self.ctrl_div
            n_ctrl = (k + n + c - 1) // c - (k + c - 1) // c  # controller ticks in [k, k + n)
            n_log = ground_run_period(k, n, self.dt, self.state, self.plant, self.slip_stream, self.ctrl_kind,
                                      self.gains, self.mem, self.ctrl_div, refs[j:j + n_ctrl],
                                      SOURCES[self.state_source], self.mocap_params, self.mocap_buf,
                                      self.mocap_stream, self.est, self.cmd, self.log_div, log, n_log,
                                      *self.nav_arrays)
            j += n_ctrl
            k += n
        self.step_index = end
        out = {name: log[:n_log, i].copy() for i, name in enumerate(LOG_NAMES)}
        out["mode"] = out["mode"].astype(int)
        return out
