"""The ground robot's fast loop, built from parts (issue 11, item 2): one compiled function that advances a
robot by one guidance period (DESIGN "The two loops").

The robot is a ``GroundRobot`` named tuple of parts, each a named tuple of its own class holding its arrays
(``core.parts``): the plant (``GroundPlant``), the state source's simulated sensors (``sim.ground_sensing``),
the state source's onboard part (``onboard.ground_sources``), the controller (``control.ugv_part``) and the log
(``GroundLog``). The loop calls each part's code through a stub that numba resolves by the part's class when
it types the loop, so a robot compiles only the parts it has (a backstepping robot on mocap never types the
ground estimator nor the other controllers).

Per physics step k (t = k dt): the sensors sample the plant (``sense``: mocap samples when due, the
estimated source's IMU, magnetometer, GNSS and encoders; on controller ticks (k % ctrl_div == 0) the sample
the onboard part reads); the onboard step runs (``onboard.ground.ground_onboard_step``: navigation on the
samples, on ticks the controller against that tick's reference — the same compiled step ``GroundOnboard``
runs outside the simulator); a log row is written at the log ticks (a multiple of the controller period,
so the reference in the log is the exact one at that time); then the plant advances by dt with the held
command. ``GroundRobotSim`` wraps it: ``.run(duration) -> dict of arrays``. Same seed ⇒ identical numbers.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

from swarmgnc.control.ugv_kanayama import OUT, REF
from swarmgnc.core import rng
from swarmgnc.core.errors import UserError
from swarmgnc.core.jit import njit
from swarmgnc.core.layout import Layout
from swarmgnc.core.parts import borrow, rows, tree_map
from swarmgnc.onboard.ground import controller_name, ground_onboard_step, make_controller_params, rate_divisor
from swarmgnc.onboard.ground_sources import POSE, SAMPLES, make_source
from swarmgnc.sensors.mocap import MocapParams
from swarmgnc.sim import estimated_state as es
from swarmgnc.sim.ground_sensing import make_sensors, sense, sensor_samples
from swarmgnc.vehicles import ground_robot as gr
from swarmgnc.vehicles.ground_robot import GroundRobotParams, ground_robot_step, initial_state

__all__ = ["GroundRobotSim", "ground_advance", "ground_fleet_advance",
           "make_controller_params", "LOG", "LOG_NAMES", "SOURCES"]

SOURCES = tuple(SAMPLES)  # the state sources: truth, mocap, estimated

# log columns: one row per log tick (GroundRobotSim.log() names them by these fields)
LOG = Layout("ground_loop_log", t=1, x=1, y=1, psi=1, vx=1, vy=1, v=1, omega=1, x_d=1, y_d=1, psi_d=1, v_d=1,
               omega_d=1, v_cmd=1, omega_cmd=1, mode=1, lyapunov=1, x_est=1, y_est=1, psi_est=1, omega_est=1, v_est=1,
               degraded=1)
LOG_NAMES = LOG.field_names()

GroundPlant = namedtuple("GroundPlant", "state params slip_stream sat")  # sat (2,): the plant's scratch
# rows (N, LOG.size) from row n_log on; samples (M, S): every physics step's samples, flattened (M = 0: none)
GroundLog = namedtuple("GroundLog", "rows samples")
GroundRobot = namedtuple("GroundRobot", "plant sensors source controller log")


@njit
def _record_samples(rec, r, samples):
    c = 0
    for a in samples:
        for m in range(a.shape[0]):
            rec[r, c + m] = a[m]
        c += a.shape[0]


@njit
def _log_row(row, t, state, ref, cmd, pose):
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
    row[LOG.x_est] = pose[POSE.x]
    row[LOG.y_est] = pose[POSE.y]
    row[LOG.psi_est] = pose[POSE.psi]
    row[LOG.omega_est] = pose[POSE.w]
    row[LOG.v_est] = pose[POSE.v]
    row[LOG.degraded] = pose[POSE.degraded]


@njit
def ground_advance(robot, k0, n_steps, dt, ctrl_div, log_div, refs, n_log, rec0):
    """Advance one robot (a ``GroundRobot``) by n_steps physics steps of dt (s) from step index k0.

    ``refs`` holds one reference row per controller tick in [k0, k0 + n_steps) (ticks at k % ctrl_div == 0,
    in order); the controller part's ``out`` carries the held command across calls; log rows are written from
    ``n_log`` at the log ticks (log_div a multiple of ctrl_div), the samples (if recorded) from row ``rec0``.
    Returns the new log count."""
    # borrowed here, although a fleet's rows come borrowed: the arrays' owners are then known to be none in
    # this function, and the compiler drops the reference counts of its views and calls (docs/dev/kernels.md)
    robot = borrow(robot)
    refs = borrow(refs)
    # the parts by attribute, one per statement (core.parts)
    plant = robot.plant
    sensors = robot.sensors
    source = robot.source
    controller = robot.controller
    log = robot.log
    dt_ctrl = dt * ctrl_div
    recording = log.samples.shape[0] > 0
    j = -1  # the reference row of the last tick
    for i in range(n_steps):
        k = k0 + i
        t = k * dt
        tick = k % ctrl_div == 0
        if tick:
            j += 1
        sense(sensors, source, plant, k, t, tick)
        samples = sensor_samples(sensors, source)
        if recording:
            _record_samples(log.samples, rec0 + i, samples)
        ground_onboard_step(source, controller, t, tick, samples, refs, j, dt_ctrl)
        if tick and k % log_div == 0 and n_log < log.rows.shape[0]:
            _log_row(log.rows[n_log], t, plant.state, refs[j], controller.out, source.pose)
            n_log += 1
        ground_robot_step(plant.state, controller.out[OUT.v], controller.out[OUT.w], plant.params, dt,
                          plant.slip_stream, plant.sat)
    return n_log


@njit
def ground_fleet_advance(fleet, refs, n_log, est4, k0, n_steps, dt, ctrl_div, log_div):
    """Advance every robot of a block (a GroundRobot of arrays stacked robot first: a fleet, or one robot) by
    ``n_steps`` physics steps from step ``k0``; ``refs`` (n, ticks, 5); log rows from 0, the count into ``n_log``
    (n,); ``est4`` (n, 4) receives each robot's navigation output (x, y, ψ, ω) of its last logged tick. (Threads:
    ``sim.fleet`` runs it on slices.)"""
    # robot i's parts are row i of each of the block's arrays, borrowed (core.parts.rows: no reference counts)
    for i in range(n_log.shape[0]):
        robot = rows(fleet, i)
        n = ground_advance(robot, k0, n_steps, dt, ctrl_div, log_div, rows(refs, i), 0, 0)
        n_log[i] = n
        # the robot's pose estimate: from the log row of its last controller tick (if navigation gave one)
        if n > 0:
            row = robot.log.rows[n - 1]
            if math.isfinite(row[LOG.x_est]):
                est4[i, 0], est4[i, 1], est4[i, 2], est4[i, 3] = row[LOG.x_est], row[LOG.y_est], row[LOG.psi_est], row[LOG.omega_est]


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
        self.ctrl_div = rate_divisor(physics_hz, control_hz, "control_hz")
        self.guidance_div = rate_divisor(physics_hz, guidance_hz, "guidance_hz")
        self.log_div = rate_divisor(physics_hz, log_hz, "log_hz")
        if self.log_div % self.ctrl_div:
            raise UserError(f"log_hz: must divide control_hz ({control_hz} Hz), got {log_hz}")
        self.dt = 1.0 / physics_hz
        self.robot = robot
        self.controller_params = (make_controller_params(controller, robot) if isinstance(controller, str)
                                  else controller)
        self.controller_name = controller_name(self.controller_params)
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

    def reset(self) -> None:
        """Back to t = 0: initial pose, zero controller memory, fresh seeded streams."""
        plant = GroundPlant(initial_state(*self.pose0), self.robot.to_array(),
                            rng.make_stream(self.seed, f"{self.name}/slip"), np.zeros(2))
        source, self.estimator = make_source(self.state_source, self.robot, self.physics_hz, self.navigation,
                                             self.pose0, self.hold_until_nav_ready)
        sensors = make_sensors(self.state_source, self.mocap, self.estimator, self.seed, self.name)
        width = sum(m for _, m in SAMPLES[self.state_source])
        self.parts = GroundRobot(plant, sensors, source, self.controller_params.part(),
                                 GroundLog(np.zeros((0, LOG.size)), np.zeros((0, width))))
        self.step_index = 0

    # the parts' arrays under the names tests and tools read
    state = property(lambda self: self.parts.plant.state)
    plant = property(lambda self: self.parts.plant.params)
    gains = property(lambda self: self.parts.controller.gains)
    mem = property(lambda self: self.parts.controller.mem)
    cmd = property(lambda self: self.parts.controller.out)
    pose = property(lambda self: self.parts.source.pose, doc="the onboard estimate (onboard.ground_sources.POSE)")

    @property
    def nav_arrays(self) -> tuple:
        """The estimated source's (prm, st, streams, out); placeholders for the other sources."""
        if self.state_source == "estimated":
            src = self.parts.source
            return src.prm, src.st, self.parts.sensors.streams, src.out
        return np.zeros(1), np.zeros(1), np.zeros((es.STREAM.size, 4), np.uint64), np.zeros(es.EST.size)

    @property
    def time(self) -> float:
        return self.step_index * self.dt

    def run(self, duration: float, record_samples: bool = False) -> dict:
        """Simulate ``duration`` seconds from the current time; returns the log as a dict of 1-D arrays, and with
        ``record_samples`` also ``samples`` (n_steps, S): each physics step's samples as fed to the onboard step
        (``onboard.ground_sources.SAMPLES``' arrays one after another)."""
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
        width = self.parts.log.samples.shape[1]
        rec = np.zeros((n_total if record_samples else 0, width))
        # one compiled call for the whole run (every array the loop keeps across calls is in the parts), through
        # the fleet kernel on a block of one robot: the same code as in a fleet, on borrowed rows
        block = tree_map(lambda a: a[None], self.parts._replace(log=GroundLog(log, rec)))
        counts = np.zeros(1, dtype=np.int64)
        ground_fleet_advance(block, refs[None], counts, np.zeros((1, 4)), k0, n_total, self.dt, self.ctrl_div,
                             self.log_div)
        n_log = int(counts[0])
        end = k0 + n_total
        self.step_index = end
        out = {name: log[:n_log, i].copy() for i, name in enumerate(LOG_NAMES)}
        out["mode"] = out["mode"].astype(int)
        if record_samples:
            out["samples"] = rec
        return out
