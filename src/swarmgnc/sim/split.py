"""The simulator split at the robot's computer (issue 12, stage 1): a plant side and an onboard side that
exchange sensor samples and actuator commands, and together compute what the fused fleet kernel computes, bit
for bit.

The fused loop (``quad_loop.quad_advance``, ``ground_loop.ground_advance``) does, per physics step k: sample
the sensors from the plant → the onboard step on those samples → the plant step on the commands. The commands
change only at control ticks, so the two sides need to meet once per control period:

* the **plant side** (``QuadPlantSide``, ``GroundPlantSide``: the simulator's own robot, its plant, wind,
  ground model and sensors) takes the onboard reply of control tick c, steps the plant over c … c+e−1
  (sampling the sensors at c+1 … c+e−1 on the way) and samples tick c+e: the e records of ticks c+1 … c+e;
* the **onboard side** (``QuadOnboardSide``, ``GroundOnboardSide``: a copy of the robot's onboard parts, the
  ones ``swarmgnc.onboard`` runs) runs its onboard step on each record in turn; the last is control tick
  c+e, whose reply (rotor speeds or the ground robot's speed command) the plant needs next.

A guidance period ends between the onboard steps of its last physics tick and of the next period's first
(a control tick): the onboard side runs the e−1 records before it, reports its estimate, takes its guidance
reference, then runs the control tick. ``SplitTeam`` is the mission engine's ``Team`` on this split (one
process); the networked processes (``swarmgnc.net.processes``) carry the same records over Zenoh.

A record (one physics tick) is a flat float64 array: for a quadrotor ``QUAD_HEADER`` (the plant's LANDED
latch and crash flag, which the onboard step reads, and the plant's state — the truth the fused simulator
hands to a ``truth`` source, and to a ``mocap`` estimate before its first pose: nothing else reads it), then
the state source's samples (``MOCAP_SAMPLES``; the estimated source's four sensor records and its GNSS-instant
flag); for a ground robot its samples (``onboard.ground_sources.SAMPLES``) one after another. The arming
switch is the onboard side's (the mission's command), cleared when the plant reports a crash.
"""

from __future__ import annotations

import copy
import math

import numpy as np

from swarmgnc.control.ugv_kanayama import OUT as GOUT
from swarmgnc.core.errors import UserError
from swarmgnc.core.jit import njit
from swarmgnc.core.layout import Layout
from swarmgnc.core.parts import borrow, entry_point, implements, part_function
from swarmgnc.core.quad_steps import sensors_sample
from swarmgnc.core.rotations import quat_to_rot_into, rot_apply_t_into
from swarmgnc.navigation.mocap_fusion import MOCAP_SAMPLES, MocapSource
from swarmgnc.navigation.truth_source import TruthSource
from swarmgnc.onboard import ground_sources as gsrc
from swarmgnc.onboard.ground import ground_onboard_step
from swarmgnc.onboard.quadrotor import GROUND, ROT, WORK, onboard_begin, onboard_step, quad_onboard_estimate
from swarmgnc.sensors import barometer as baro
from swarmgnc.sensors import encoders as enc
from swarmgnc.sensors import gnss
from swarmgnc.sensors import imu
from swarmgnc.sensors import magnetometer as mag
from swarmgnc.sim import estimated_state as es
from swarmgnc.sim import quad_sensors
from swarmgnc.sim.agents import Team
from swarmgnc.sim.ground_sensing import sense, sensor_samples
from swarmgnc.sim.quad_loop import (
    _cached_gust_coefficients, _ground_step, _loss_of_control)
from swarmgnc.vehicles.ground_robot import ground_robot_step
from swarmgnc.vehicles.quadrotor import MAX_ROTORS, QP, quad_rk4_step
from swarmgnc.vehicles.wind import GUST_NONE, WIND, gust_step_cached, wind_at

# ============================================================================================== quadrotor
QUAD_HEADER = Layout("split_quad_header", landed=1, crashed=1, state=13)
# the onboard side's answer at a control tick: whether the controller ran, the arming switch, attitude
# recovery (on, count: the plant's loss-of-control watch reads it), the rotor speed commands (rad/s)
QUAD_REPLY = Layout("split_quad_reply", ran=1, armed=1, recover=1, recoveries=1, omega=MAX_ROTORS)
# the estimated source's sample records in its state array, and their width with the GNSS-instant flag
_EST_RECORDS = ((es.QS.imu_out, es.QS.mag), (es.QS.mag_out, es.QS.gnss), (es.QS.gnss_out, es.QS.baro),
                (es.QS.baro_out, es.QS.nav))
_EST_WIDTH = sum(hi - lo for lo, hi in _EST_RECORDS) + 1
QUAD_BODY = {"truth": 0, "mocap": MOCAP_SAMPLES.size, "estimated": _EST_WIDTH}


@part_function
def pack_samples(sensors, rec):
    """The samples the sensors part just wrote, into the record body ``rec`` (after ``QUAD_HEADER``)."""


@part_function
def unpack_samples(source, rec):
    """A whole record (header included) into the state source's sample arrays."""


@implements(pack_samples, quad_sensors.TruthSensors)
def _truth_pack(sensors, rec):
    pass  # the state is in the header


@implements(pack_samples, quad_sensors.MocapSensors)
def _mocap_pack(sensors, rec):
    smp = sensors.samples
    for i in range(MOCAP_SAMPLES.size):
        rec[i] = smp[i]


@implements(pack_samples, es.EstimatedSensors)
def _estimated_pack(sensors, rec):
    st = sensors.st
    flags = sensors.flags
    c = 0
    for lo, hi in _EST_RECORDS:
        for i in range(lo, hi):
            rec[c] = st[i]
            c += 1
    rec[c] = flags[es.EST_FLAGS.gnss_instant]


@implements(unpack_samples, TruthSource)
def _truth_unpack(source, rec):
    state = source.state
    for i in range(13):
        state[i] = rec[QUAD_HEADER.state + i]


@implements(unpack_samples, MocapSource)
def _mocap_unpack(source, rec):
    smp = source.samples
    for i in range(MOCAP_SAMPLES.size):
        smp[i] = rec[QUAD_HEADER.size + i]


@implements(unpack_samples, es.EstimatedSource)
def _estimated_unpack(source, rec):
    st = source.st
    flags = source.flags
    c = QUAD_HEADER.size
    for lo, hi in _EST_RECORDS:
        for i in range(lo, hi):
            st[i] = rec[c]
            c += 1
    flags[es.EST_FLAGS.gnss_instant] = rec[c]


@njit
def _quad_sample(robot, t, step, control_now, rec):
    """The sensors sampled from the plant at ``step`` into the record ``rec``."""
    sensors = robot.sensors
    plant = robot.plant
    x = plant.x
    gnd = plant.ground
    sensors_sample(sensors, x, plant.spec_force, t, step, control_now)
    rec[QUAD_HEADER.landed] = gnd[GROUND.landed]
    rec[QUAD_HEADER.crashed] = gnd[GROUND.crashed]
    for i in range(13):
        rec[QUAD_HEADER.state + i] = x[i]
    pack_samples(sensors, rec[QUAD_HEADER.size:])


@njit
def quad_plant_sample(robot, recs, step, dt):
    """Sample tick ``step`` into the last row of ``recs`` (the first tick of a run)."""
    robot = borrow(robot)
    ctrl_every = robot.rates[0]
    _quad_sample(robot, step * dt, step, step % ctrl_every == 0, recs[recs.shape[0] - 1])


@njit
def quad_plant_span(robot, reply, recs, step0, dt, period):
    """One control period of the plant from control tick ``step0``: the onboard reply of that tick applied,
    the plant stepped over ``recs.shape[0]`` ticks with the sensors sampled at every tick after the first;
    ``recs[k]`` = the record of tick step0 + 1 + k. ``period``: physics ticks per guidance period (what the
    fused kernel does once per call is done at those ticks). The same calls in the same order as
    ``quad_loop.quad_advance``."""
    robot = borrow(robot)
    onboard = robot.onboard
    plant = robot.plant
    allocator = onboard.allocator
    ctrl_every = robot.rates[0]
    x = plant.x
    P = plant.params
    W = plant.wind
    gust = plant.gust
    f_ext = plant.f_ext
    scratch = plant.scratch
    wind_now = plant.wind_now
    spec_force = plant.spec_force
    gnd = plant.ground
    stream = plant.stream
    omega_cmd = allocator.omega
    work = onboard.work
    R_true = onboard.rot[ROT.true]
    z_near = gnd[GROUND.near]
    _cached_gust_coefficients(W, dt, work)
    gusty = W[WIND.gust_model] != GUST_NONE
    steady_wind = not gusty and W[WIND.nfan] == 0.0
    if steady_wind and step0 % period == 0:
        wind_at(W, gust, (x[0], x[1], x[2]), wind_now)
    gust_coef = work[WORK.gust:WORK.gust + 6]
    # the onboard step of tick step0, as the fused loop follows it
    was_recovering = gnd[GROUND.recover] != 0.0
    gnd[GROUND.armed] = reply[QUAD_REPLY.armed]
    gnd[GROUND.recover] = reply[QUAD_REPLY.recover]
    gnd[GROUND.recoveries] = reply[QUAD_REPLY.recoveries]
    for i in range(omega_cmd.shape[0]):
        omega_cmd[i] = reply[QUAD_REPLY.omega + i]
    if reply[QUAD_REPLY.ran] != 0.0:
        _loss_of_control(step0 * dt, x, gnd, was_recovering)
    elif gnd[GROUND.armed] == 0.0:
        for i in range(omega_cmd.shape[0]):
            if abs(x[13 + i]) < 1e-3:
                x[13 + i] = 0.0
    n_steps = recs.shape[0]
    for k in range(n_steps):
        step = step0 + k
        t = step * dt
        if k > 0:
            _quad_sample(robot, t, step, step % ctrl_every == 0, recs[k - 1])
        if gusty:
            gust_step_cached(W, gust, math.sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5]), dt, stream, gust_coef)
        if not steady_wind:
            wind_at(W, gust, (x[0], x[1], x[2]), wind_now)
        quad_rk4_step(x, omega_cmd, wind_now, f_ext, P, dt, scratch)
        quat_to_rot_into((x[6], x[7], x[8], x[9]), R_true)
        rot_apply_t_into(R_true, (scratch[0, 3], scratch[0, 4], scratch[0, 5] - P[QP.gravity]), spec_force)
        if x[2] > z_near:
            _ground_step(t + dt, dt, x, P, gnd, spec_force)
    end = step0 + n_steps
    _quad_sample(robot, end * dt, end, end % ctrl_every == 0, recs[n_steps - 1])


@njit
def quad_onboard_run(ob, recs, i0, i1, step0, dt, ctrl_every, period, reply):
    """The onboard steps of records ``recs[i0:i1]``, record i being tick step0 + i; the reply of the last control
    tick among them into ``reply``. (``onboard_begin`` at the guidance periods' first ticks, as the fused loop
    calls it at the start of each call.)"""
    status = ob.status
    source = ob.source
    al = ob.allocator
    dt_c = dt * ctrl_every
    for i in range(i0, i1):
        step = step0 + i
        t = step * dt
        control_now = step % ctrl_every == 0
        rec = recs[i]
        if step % period == 0:
            onboard_begin(ob)
        status[GROUND.landed] = rec[QUAD_HEADER.landed]
        if rec[QUAD_HEADER.crashed] != 0.0:
            status[GROUND.armed] = 0.0  # the plant's crash disarms it for good
        unpack_samples(source, rec)
        ran, lyap = onboard_step(ob, t, dt, dt_c, control_now)
        if control_now:
            reply[QUAD_REPLY.ran] = 1.0 if ran else 0.0
            reply[QUAD_REPLY.armed] = status[GROUND.armed]
            reply[QUAD_REPLY.recover] = status[GROUND.recover]
            reply[QUAD_REPLY.recoveries] = status[GROUND.recoveries]
            omega = al.omega
            for j in range(omega.shape[0]):
                reply[QUAD_REPLY.omega + j] = omega[j]


@njit
def quad_onboard_reference(model, command, position, velocity, acceleration, k_p, k_v):
    """``QuadSim.set_reference`` on the onboard side's reference model (as ``fleet.quad_fleet_apply``)."""
    for i in range(3):
        command[i] = acceleration[i] + k_p * (position[i] - model[0, i]) + k_v * (velocity[i] - model[1, i])


# ============================================================================================== ground robot
GROUND_REPLY = Layout("split_ground_reply", out=GOUT.size)  # the controller's out: v, ω, mode, V


@part_function
def sample_views(source, rec):
    """The record as the tuple of sample arrays the ground robot's state source reads."""


@implements(sample_views, gsrc.TruthSource)
def _g_truth_views(source, rec):
    return (rec[0:gsrc.TRUTH_SAMPLE.size],)


@implements(sample_views, gsrc.MocapSource)
def _g_mocap_views(source, rec):
    return (rec[0:gsrc.MOCAP_SAMPLE.size],)


_G_IMU = imu.OUT.size
_G_MAG = _G_IMU + mag.OUT.size
_G_GNSS = _G_MAG + gnss.OUT.size
_G_ENC = _G_GNSS + enc.OUT.size


@implements(sample_views, gsrc.EstimatedSource)
def _g_estimated_views(source, rec):
    return (rec[0:_G_IMU], rec[_G_IMU:_G_MAG], rec[_G_MAG:_G_GNSS], rec[_G_GNSS:_G_ENC])


@njit
def _ground_sample(robot, k, t, tick, rec):
    sensors = robot.sensors
    source = robot.source
    sense(sensors, source, robot.plant, k, t, tick)
    c = 0
    for a in sensor_samples(sensors, source):
        for m in range(a.shape[0]):
            rec[c + m] = a[m]
        c += a.shape[0]


@njit
def ground_plant_sample(robot, recs, k, dt, ctrl_div):
    robot = borrow(robot)
    _ground_sample(robot, k, k * dt, k % ctrl_div == 0, recs[recs.shape[0] - 1])


@njit
def ground_plant_span(robot, reply, recs, k0, dt, ctrl_div):
    """One control period of a ground robot's plant from tick ``k0``: the controller's reply of that tick, the
    plant stepped over ``recs.shape[0]`` physics steps, ``recs[i]`` = the samples of step k0 + 1 + i (as
    ``ground_loop.ground_advance`` takes them)."""
    robot = borrow(robot)
    plant = robot.plant
    out = robot.controller.out
    for i in range(out.shape[0]):
        out[i] = reply[GROUND_REPLY.out + i]
    n_steps = recs.shape[0]
    for i in range(n_steps):
        k = k0 + i
        if i > 0:
            _ground_sample(robot, k, k * dt, k % ctrl_div == 0, recs[i - 1])
        ground_robot_step(plant.state, out[GOUT.v], out[GOUT.w], plant.params, dt, plant.slip_stream, plant.sat)
    end = k0 + n_steps
    _ground_sample(robot, end, end * dt, end % ctrl_div == 0, recs[n_steps - 1])


@njit
def ground_onboard_run(source, controller, recs, i0, i1, k0, dt, ctrl_div, refs, k_ref, reply):
    """The onboard steps of records ``recs[i0:i1]`` (record i: step k0 + i); ``refs`` one reference row per
    controller tick from step ``k_ref`` on; the controller's out after the last tick into ``reply``."""
    dt_ctrl = dt * ctrl_div
    for i in range(i0, i1):
        k = k0 + i
        tick = k % ctrl_div == 0
        j = (k - k_ref) // ctrl_div
        ground_onboard_step(source, controller, k * dt, tick, sample_views(source, recs[i]), refs, j, dt_ctrl)
    out = controller.out
    for i in range(out.shape[0]):
        reply[GROUND_REPLY.out + i] = out[i]


# ============================================================================================== the two sides
class QuadPlantSide:
    """The simulator's side of one quadrotor (its ``QuadSim``, in trajectory mode): ``first()`` samples tick 0;
    ``span(reply)`` runs one control period and returns its ``ctrl_every`` records (a view, rewritten next call)."""

    def __init__(self, sim, period: int):
        self.sim = sim
        self.kind = sim.config.state_source
        self.ctrl_every = int(sim.ctrl_every)
        self.period = int(period)
        if self.period % self.ctrl_every:
            raise UserError(f"{sim.config.name}: the guidance period must be a whole number of control periods")
        self.dt = sim.dt
        self.step = int(sim.step)
        self.recs = np.zeros((self.ctrl_every, QUAD_HEADER.size + QUAD_BODY[self.kind]))
        self._span = entry_point(quad_plant_span, sim.robot, np.zeros(QUAD_REPLY.size), self.recs, 0, 0.0, 1)
        self._first = entry_point(quad_plant_sample, sim.robot, self.recs, 0, 0.0)

    def first(self) -> np.ndarray:
        self._first(self.sim.robot, self.recs, self.step, self.dt)
        return self.recs

    def span(self, reply) -> np.ndarray:
        self._span(self.sim.robot, reply, self.recs, self.step, self.dt, self.period)
        self.step += self.ctrl_every
        self.sim.step = self.step
        return self.recs


class QuadOnboardSide:
    """The robot's side of one quadrotor: its onboard parts (a copy of a fresh ``QuadSim``'s, as
    ``onboard.QuadOnboard`` holds them). ``run(recs, i0, i1, step0)`` runs records; ``reply`` is the last control
    tick's answer."""

    def __init__(self, sim, period: int):
        self.parts = copy.deepcopy(sim.robot.onboard)
        self.kind = sim.config.state_source
        self.ctrl_every = int(sim.ctrl_every)
        self.period = int(period)
        self.dt = sim.dt
        self.reply = np.zeros(QUAD_REPLY.size)
        self.reply[QUAD_REPLY.armed] = self.parts.status[GROUND.armed]
        width = QUAD_HEADER.size + QUAD_BODY[self.kind]
        self._run = entry_point(quad_onboard_run, self.parts, np.zeros((1, width)), 0, 0, 0, 0.0, 1, 1, self.reply)
        self._estimate = np.zeros(13)

    def run(self, recs, i0: int, i1: int, step0: int) -> np.ndarray:
        self._run(self.parts, recs, i0, i1, step0, self.dt, self.ctrl_every, self.period, self.reply)
        return self.reply

    def set_armed(self, armed: bool) -> None:
        self.parts.status[GROUND.armed] = 1.0 if armed else 0.0

    def set_reference(self, position, velocity, acceleration, k_p: float = 4.0, k_v: float = 4.0) -> None:
        ref = self.parts.reference
        quad_onboard_reference(ref.model, ref.command, position, velocity, acceleration, k_p, k_v)

    def estimate(self, pending) -> np.ndarray:
        """(13,) p, v, q, ω: what the robot believes, ``pending`` the record of the tick it runs next (the truth
        the fused simulator falls back on: a truth source, a mocap source before its first pose)."""
        fallback = np.ascontiguousarray(pending[QUAD_HEADER.state:QUAD_HEADER.state + 13])
        if self.kind == "truth":
            self.parts.source.state[:13] = fallback
        quad_onboard_estimate(self.parts.source, fallback, self._estimate)
        return self._estimate

    @property
    def nav_out(self) -> np.ndarray:
        return self.parts.source.out if self.kind == "estimated" else np.zeros(es.EST.size)


class GroundPlantSide:
    """The simulator's side of one ground robot (its ``GroundRobotSim``'s plant and sensors)."""

    def __init__(self, sim):
        self.sim = sim
        self.ctrl_div = int(sim.ctrl_div)
        self.dt = sim.dt
        self.step = int(sim.step_index)
        width = sum(m for _, m in gsrc.SAMPLES[sim.state_source])
        self.recs = np.zeros((self.ctrl_div, width))
        self._span = entry_point(ground_plant_span, sim.parts, np.zeros(GROUND_REPLY.size), self.recs, 0, 0.0, 1)
        self._first = entry_point(ground_plant_sample, sim.parts, self.recs, 0, 0.0, 1)

    def first(self) -> np.ndarray:
        self._first(self.sim.parts, self.recs, self.step, self.dt, self.ctrl_div)
        return self.recs

    def span(self, reply) -> np.ndarray:
        self._span(self.sim.parts, reply, self.recs, self.step, self.dt, self.ctrl_div)
        self.step += self.ctrl_div
        self.sim.step_index = self.step
        return self.recs


class GroundOnboardSide:
    """The robot's side of one ground robot: a copy of its state source and controller parts."""

    def __init__(self, sim):
        self.source = copy.deepcopy(sim.parts.source)
        self.controller = copy.deepcopy(sim.parts.controller)
        self.kind = sim.state_source
        self.ctrl_div = int(sim.ctrl_div)
        self.dt = sim.dt
        self.reply = np.zeros(GROUND_REPLY.size)
        self.reply[:] = self.controller.out
        width = sum(m for _, m in gsrc.SAMPLES[self.kind])
        self._run = entry_point(ground_onboard_run, self.source, self.controller, np.zeros((1, width)), 0, 0, 0, 0.0,
                                1, np.zeros((1, 5)), 0, self.reply)

    def run(self, recs, i0: int, i1: int, k0: int, refs, k_ref: int) -> np.ndarray:
        self._run(self.source, self.controller, recs, i0, i1, k0, self.dt, self.ctrl_div, refs, k_ref, self.reply)
        return self.reply

    def pose4(self):
        """(x, y, ψ, ω) of its pose estimate, or None while it has none (NaN)."""
        pose = self.source.pose
        if not math.isfinite(pose[gsrc.POSE.x]):
            return None
        return pose[gsrc.POSE.x], pose[gsrc.POSE.y], pose[gsrc.POSE.psi], pose[gsrc.POSE.w]

    @property
    def nav_out(self) -> np.ndarray:
        return self.source.out if self.kind == "estimated" else np.zeros(es.EST.size)


# ============================================================================================== the team
class SplitTeam(Team):
    """The mission engine's ``Team`` with every robot split into its plant side and its onboard side (one
    process): the same numbers as ``Team``, bit for bit (tests/test_split.py). ``MissionEngine(...,
    team_class=SplitTeam)``."""

    def __init__(self, ids, kinds, sims, poses, threads: int = 1):
        # the onboard sides first: copies of the fresh robots' parts, before the fleets take their arrays
        self.onboard = [QuadOnboardSide(s, s.steps_per_period) if k == "quadrotor" else GroundOnboardSide(s)
                        for s, k in zip(sims, kinds)]
        super().__init__(ids, kinds, sims, poses, threads=1)
        self.sims = list(sims)
        self.plants = [QuadPlantSide(s, s.steps_per_period) if k == "quadrotor" else GroundPlantSide(s)
                       for s, k in zip(sims, kinds)]
        for p in self.plants:
            p.first()  # tick 0's records (once: sampling draws from the sensors' random streams)
        self._refs = {}  # ground robot index -> (its fleet's reference rows, its row)
        for fleet, kind, rows in self.fleets:
            if kind == "ground":
                for j, i in enumerate(rows):
                    self._refs[int(i)] = (fleet, j)

    def _nav_out(self, fleet, kind, rows):
        return np.stack([self.onboard[int(i)].nav_out for i in rows])

    def _fleet_rows(self, fleet) -> np.ndarray:
        """The team's robot indices of ``fleet``'s rows."""
        return next(rows for f, _, rows in self.fleets if f is fleet)

    def estimates(self, t: float):
        from swarmgnc.comms.messages import StateEstimates

        p, v, q, w = self._est
        for fleet, kind, rows in self.fleets:
            if kind == "ground":
                fleet.write_estimates(rows, *self._est)
                continue
            for i in rows:
                plant = self.plants[int(i)]
                e = self.onboard[int(i)].estimate(plant.recs[-1])
                p[i], v[i], q[i], w[i] = e[0:3], e[3:6], e[6:10], e[10:13]
        armed, landed, crashed = self._flags()
        ready, _ = self.nav_ready(t)
        return StateEstimates(self.ids, t, *self._est, armed=armed, landed=landed, crashed=crashed, nav_ready=ready)

    def set_armed(self, i: int, armed: bool) -> None:
        super().set_armed(i, armed)
        if self.kinds[int(i)] == "quadrotor":
            self.onboard[int(i)].set_armed(armed)

    def apply(self, refs) -> None:
        for fleet, kind, rows in self.fleets:
            if kind == "ground":
                fleet.apply(rows, refs)  # the reference rows of the period's ticks (guidance's side)
                continue
            for i in rows:
                self.onboard[int(i)].set_reference(refs.position[i], refs.velocity[i], refs.acceleration_command[i])

    def advance(self) -> None:
        for i, (plant, robot) in enumerate(zip(self.plants, self.onboard)):
            if self.kinds[i] == "quadrotor":
                run_period(plant, robot, plant.period)
            else:
                fleet, j = self._refs[i]
                run_period(plant, robot, fleet.n_steps, fleet.refs[j])
                pose = robot.pose4()
                if pose is not None:
                    fleet.est[j] = pose
        for fleet, kind, _ in self.fleets:
            if kind == "ground":
                fleet.k += fleet.n_steps
            else:
                fleet.step += fleet.steps_per_period

    def compile(self, kinds) -> None:
        """(The split's kernels are compiled when the team is built.)"""


def run_period(plant, robot, period: int, refs=None) -> None:
    """One guidance period of one robot split in two: the period's first tick (its reference given), then
    control period after control period; the onboard side stops before the next period's first tick."""
    e = plant.recs.shape[0]
    k_ref = plant.step

    def onboard(i0, i1):
        base = plant.step - e + 1
        if refs is None:
            return robot.run(plant.recs, i0, i1, base)
        return robot.run(plant.recs, i0, i1, base, refs, k_ref)

    reply = onboard(e - 1, e)
    n = period // e
    for j in range(n):
        plant.span(reply)
        reply = onboard(0, e if j < n - 1 else e - 1)
