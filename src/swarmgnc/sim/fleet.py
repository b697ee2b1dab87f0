"""Fleets: all robots of one kind advanced by one compiled call (DESIGN "The two loops", issue 6).

A fleet takes robots already built one by one (``QuadSim`` or ``GroundRobotSim``: they validate and pack their
parameters), stacks every state and parameter array of theirs into one struct-of-arrays block (robot index
first), and rebinds each robot's attributes to its row of that block, so the robot objects stay usable and
always show the fleet's current state. ``advance`` then calls the robots' own per-robot kernel
(``quad_advance`` / ``ground_loop.ground_advance``) for every robot inside one compiled loop — the same arithmetic, so
a fleet gives bit-identical results to advancing the robots one at a time, with no Python per robot. With
``threads > 1`` the same kernel runs on contiguous chunks of the fleet, which the calling thread and helper
threads take in turn (``FleetCall``: the kernels release the GIL; numba's prange cannot hand a gufunc a tuple of
arrays); robots share nothing and each draws from its own random streams, so the result does not depend on the
thread count either.

The robot of either kind is a named tuple of parts (``quad_loop.QuadRobot``, ``ground_loop.GroundRobot``;
core.parts): the fleet stacks its robots' parts generically (``core.parts.stack``: the same classes holding
(n, ...) arrays) and its kernel reads robot i as ``core.parts.rows(block, i)``, borrowed row views.

Robots can only share a block if their arrays have the same shapes; ``group_by_shape`` splits a list of robots
into such groups (a typical scenario gives one group per kind).

The vectorised views the mission engine needs (estimates, true states, applying guidance references) are
numpy over the fleet.
"""

from __future__ import annotations

import itertools
import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from swarmgnc.control.ugv_kanayama import OUT
from swarmgnc.core.jit import njit
from swarmgnc.core.parts import entry_point, leaves, row_views, rows as block_rows, signature, stack, tree_map
from swarmgnc.core.quad_steps import source_estimate
from swarmgnc.sim.estimated_state import EST
from swarmgnc.sim.ground_loop import LOG as GROUND_LOG, ground_fleet_advance
from swarmgnc.sim.quad_loop import quad_fleet_advance
from swarmgnc.vehicles import ground_robot as gr


def _signature(obj, names, tuples) -> tuple:
    # an attribute that is a tree of parts (a named tuple) signs with its classes too (core.parts.signature)
    sig = [signature(getattr(obj, n)) for n in names]
    for name in tuples:
        sig += [(np.shape(a), np.asarray(a).dtype.str) for a in getattr(obj, name)]
    return tuple(sig)


def group_by_shape(objs, names, tuples=()) -> list[list[int]]:
    """Indices of ``objs`` grouped so that the arrays ``names`` (and the items of the tuples ``tuples``) have
    the same shapes and dtypes within a group; groups in order of first appearance."""
    groups: dict[tuple, list[int]] = {}
    for i, o in enumerate(objs):
        groups.setdefault(_signature(o, names, tuples), []).append(i)
    return list(groups.values())


_POOLS: dict[int, ThreadPoolExecutor] = {}  # helper threads, by their number
CHUNKS_PER_THREAD = 4  # with threads > 1: the fleet is cut in this many chunks per thread, taken in turn


class FleetCall:
    """A fleet kernel ``kernel(*per_robot, *scalars)`` called by its entry point (core.parts), on ``threads``
    threads at once: ``per_robot`` the arguments with the robots on their leading axis (a block of parts,
    arrays), cut once here into contiguous chunks (views: the chunks write into the fleet's arrays).

    With ``threads > 1`` the calling thread and ``threads - 1`` helper threads take the chunks in turn from a
    shared counter (the kernel releases the GIL), and a helper that has not started when the chunks are done
    is cancelled: a thread that the machine schedules late does fewer chunks instead of holding the call up.
    (Two pool threads each running half, the caller waiting, gained nothing on the shared 2-core machine:
    docs/dev/kernels.md, "Two threads".) Robots share nothing, so which thread runs a chunk changes no number."""

    def __init__(self, kernel, per_robot: tuple, scalars: tuple, n: int, threads: int):
        self.per_robot = per_robot
        self.call = entry_point(kernel, *per_robot, *scalars)
        threads = max(1, min(int(threads), n))
        cuts = np.linspace(0, n, min(n, threads * CHUNKS_PER_THREAD) + 1).astype(int) if threads > 1 else [0, n]
        self.chunks = [tuple(tree_map(lambda a, lo=lo, hi=hi: a[lo:hi], x) for x in per_robot)
                       for lo, hi in zip(cuts[:-1], cuts[1:])]
        self.helpers = threads - 1
        if self.helpers and self.helpers not in _POOLS:
            _POOLS[self.helpers] = ThreadPoolExecutor(self.helpers, thread_name_prefix="swarmgnc-fleet")

    def _take_chunks(self, counter, scalars) -> None:
        for i in counter:  # (next() of an itertools.count is atomic under the GIL)
            if i >= len(self.chunks):
                return
            self.call(*self.chunks[i], *scalars)

    def __call__(self, *scalars) -> None:
        if not self.helpers:
            self.call(*self.per_robot, *scalars)
            return
        counter = itertools.count()
        jobs = [_POOLS[self.helpers].submit(self._take_chunks, counter, scalars) for _ in range(self.helpers)]
        try:
            self._take_chunks(counter, scalars)
        finally:
            for job in jobs:
                if not job.cancel():  # started: it may be running a chunk
                    job.result()


# ================================================================================================ quadrotors
QUAD_ARRAYS = ("robot",)  # a QuadSim's parts (sim.quad_loop.QuadRobot): grouped by class, shape and sharing
QUAD_TUPLES = ()
# arrays of a QuadSim the Python side reads over a fleet (``block``), stacked too where no part holds them
_QUAD_VIEWS = ("x", "gnd", "src", "src_par", "refm_state", "a_cmd", "est_prm", "est_st", "est_hist", "est_streams", "est_out")


@njit
def _robot_estimate(source, x, p, v, q, w):
    # (a call of its own: the part code reads its part from an argument, not from block_rows' result)
    source_estimate(source, x, p, v, q, w)


@njit
def quad_fleet_estimates(sources, x, rows, p, v, q, w):
    """Row ``rows[j]`` of (p, v, q, ω) = what quadrotor j's onboard computer believes (``QuadSim.estimate``):
    ``sources`` the fleet's stacked state source part, ``x`` (n, 13 + N) the plant states."""
    for j in range(x.shape[0]):
        r = rows[j]
        _robot_estimate(block_rows(sources, j), x[j], p[r], v[r], q[r], w[r])


@njit
def quad_fleet_truth(x, rows, p, v, q):
    for j in range(x.shape[0]):
        r = rows[j]
        for i in range(3):
            p[r, i] = x[j, i]
            v[r, i] = x[j, 3 + i]
        for i in range(4):
            q[r, i] = x[j, 6 + i]


@njit
def quad_fleet_apply(refm_state, a_cmd, rows, position, velocity, acceleration, k_p, k_v):
    """``QuadSim.set_reference`` for every robot: a = a_ref + k_p (p_ref − p_m) + k_v (v_ref − v_m)."""
    for j in range(a_cmd.shape[0]):
        r = rows[j]
        for i in range(3):
            a_cmd[j, i] = (acceleration[r, i] + k_p * (position[r, i] - refm_state[j, 0, i])
                           + k_v * (velocity[r, i] - refm_state[j, 1, i]))


class QuadFleet:
    """Quadrotors (``QuadSim`` in trajectory mode, same physics rate, arrays of the same shapes) advanced by
    one compiled call per guidance period."""

    def __init__(self, sims, threads: int = 1):
        from swarmgnc.sim.quad_loop import REF_TRAJECTORY

        self.sims = list(sims)
        if not self.sims:
            raise ValueError("QuadFleet: no robots")
        first = self.sims[0]
        for s in self.sims:
            if s.ref_kind != REF_TRAJECTORY or s.dt != first.dt or s.steps_per_period != first.steps_per_period:
                raise ValueError("QuadFleet: robots must be in trajectory mode with the same rates")
        self.n = len(self.sims)
        self.dt = first.dt
        self.steps_per_period = first.steps_per_period
        self.step = first.step
        self.threads = int(threads)
        robots = [s.robot for s in self.sims]
        if any(signature(r) != signature(robots[0]) for r in robots):
            raise ValueError("QuadFleet: robots must have the same parts (state source, controller) and shapes")
        self.robot = stack(robots)
        # every robot's arrays become rows of the fleet's: its parts, and its attributes that are those arrays
        self.block = {}
        for j, s in enumerate(self.sims):
            moved = {id(a): b[j] for a, b in zip(leaves(robots[j]), leaves(self.robot))}
            for name in _QUAD_VIEWS:
                if id(getattr(s, name)) not in moved:  # an array no part holds: stacked for the Python side
                    if name not in self.block:
                        self.block[name] = np.ascontiguousarray(np.stack([getattr(o, name) for o in self.sims]))
                    moved[id(getattr(s, name))] = self.block[name][j]
            for name, value in list(vars(s).items()):
                if isinstance(value, np.ndarray) and id(value) in moved:
                    setattr(s, name, moved[id(value)])
            s.robot = row_views(self.robot, j)
            if getattr(s, "estimator", None) is not None:  # the estimator object reads its simulator's rows
                s.estimator.prm, s.estimator.st, s.estimator.hist, s.estimator.streams, s.estimator.out = s.est_arrays
        for name in _QUAD_VIEWS:
            if name not in self.block:
                self.block[name] = getattr(self.sims[0], name).base  # the row's base: the stacked array
        self.block["src_kind"] = np.array([s.src_kind for s in self.sims], dtype=np.int64)
        self.block["est_arrays"] = tuple(self.block[n] for n in ("est_prm", "est_st", "est_hist", "est_streams",
                                                                 "est_out"))
        self._logs = np.zeros((self.n, 0, 1))  # no per-robot fast log: the engine records at the guidance rate
        self._log_rows = np.zeros(self.n, dtype=np.int64)
        self._kernel = None  # a FleetCall of quad_fleet_advance on these parts

    def _scalars(self):
        return int(self.steps_per_period), int(self.step), float(self.dt)

    def compile(self) -> None:
        """Compile (or load) the fleet's kernel for its parts, without running it."""
        if self._kernel is None:
            self._kernel = FleetCall(quad_fleet_advance, (self.robot, self._logs, self._log_rows), self._scalars(),
                                     self.n, self.threads)

    def advance(self) -> None:
        """One guidance period for every robot."""
        self.compile()
        self._kernel(*self._scalars())
        self.step += self.steps_per_period
        for s in self.sims:
            s.step = self.step

    def set_armed(self, j: int, armed: bool) -> None:
        """Arm or disarm the fleet's robot ``j`` (``QuadSim.set_armed``)."""
        self.sims[j].set_armed(armed)

    def status(self) -> dict:
        """(n,) arrays over the fleet's robots: armed, landed, crashed, crash_time (NaN if none),
        below_ground_clamps, recovering, recoveries, loss_of_control; ``crash_info``: a list (None where none)."""
        from swarmgnc.sim.quad_loop import GROUND, ground_crash_info

        g = self.block["gnd"]
        return {"armed": g[:, GROUND.armed] != 0.0, "landed": g[:, GROUND.landed] != 0.0, "crashed": g[:, GROUND.crashed] != 0.0,
                "crash_time": g[:, GROUND.crash_t].copy(), "below_ground_clamps": g[:, GROUND.clamps].astype(np.int64),
                "recovering": g[:, GROUND.recover] != 0.0, "recoveries": g[:, GROUND.recoveries].astype(np.int64),
                "loss_of_control": g[:, GROUND.loc_count].astype(np.int64),
                "crash_info": [ground_crash_info(row) for row in g]}

    def write_estimates(self, rows, p, v, q, w) -> None:
        """Rows ``rows`` of the team's (p, v, q, ω) arrays = what each onboard computer believes."""
        quad_fleet_estimates(self.robot.onboard.source, self.robot.plant.x, rows, p, v, q, w)

    def write_truth(self, rows, p, v, q) -> None:
        """The true (p, v, q) into rows ``rows`` — for the record and collision checks only."""
        quad_fleet_truth(self.block["x"], rows, p, v, q)

    def apply(self, rows, refs, k_p: float = 4.0, k_v: float = 4.0) -> None:
        """Rows ``rows`` of a ``References`` batch: ``QuadSim.set_reference`` for every robot at once."""
        quad_fleet_apply(self.block["refm_state"], self.block["a_cmd"], rows, refs.position, refs.velocity,
                         refs.acceleration_command, k_p, k_v)


# ============================================================================================== ground robots
GROUND_ARRAYS = ("parts",)  # a GroundRobotSim's parts (sim.ground_loop.GroundRobot): grouped by class and shape
GROUND_TUPLES = ()


@njit
def ground_fleet_estimates(est, cmd, z, rows, p, v, q, w):
    for j in range(est.shape[0]):
        r = rows[j]
        psi = est[j, 2]
        speed = cmd[j, OUT.v]
        p[r, 0], p[r, 1], p[r, 2] = est[j, 0], est[j, 1], z[j]
        v[r, 0], v[r, 1], v[r, 2] = speed * math.cos(psi), speed * math.sin(psi), 0.0
        q[r, 0], q[r, 1], q[r, 2], q[r, 3] = math.cos(0.5 * psi), 0.0, 0.0, math.sin(0.5 * psi)
        w[r, 0], w[r, 1], w[r, 2] = 0.0, 0.0, est[j, 3]


@njit
def ground_fleet_truth(state, z, rows, p, v, q):
    for j in range(state.shape[0]):
        r = rows[j]
        psi = state[j, gr.STATE.psi]
        speed = state[j, gr.STATE.v]
        p[r, 0], p[r, 1], p[r, 2] = state[j, gr.STATE.x], state[j, gr.STATE.y], z[j]
        v[r, 0], v[r, 1], v[r, 2] = speed * math.cos(psi), speed * math.sin(psi), 0.0
        q[r, 0], q[r, 1], q[r, 2], q[r, 3] = math.cos(0.5 * psi), 0.0, 0.0, math.sin(0.5 * psi)


# a ground robot drives its reference backwards when the reference moves against its heading (cosine below
# -REVERSE_COS), and forwards again above +REVERSE_COS; in between it keeps its direction (hysteresis)
REVERSE_COS = 0.3
REVERSE_MIN_SPEED = 0.05  # [m/s] below this the direction is kept (the heading is held anyway)


@njit
def ground_fleet_references(rows, position, velocity, yaw, yaw_rate, dt_c, refs, heading, reverse, allow_reverse):
    """refs[j, k] = the guidance reference of robot rows[j] moved on by k controller ticks: along the circle of
    speed v_d = |v_r,xy| and turn rate ω_d (a straight line when ω_d ≈ 0).

    With ``allow_reverse`` (the safety layer's references, which may back away from a hazard) a robot whose
    reference moves against its estimated ``heading`` (j,) drives it in reverse: ψ_d = ψ_r + π and v_d < 0, the
    same point path (SAFETY_SPEC §1: a unicycle backs away instead of turning round); ``reverse`` (j,) holds
    each robot's direction between ticks."""
    for j in range(refs.shape[0]):
        r = rows[j]
        v_d = math.hypot(velocity[r, 0], velocity[r, 1])
        w_d = yaw_rate[r]
        psi0 = yaw[r]
        if allow_reverse:
            if v_d > REVERSE_MIN_SPEED:
                c = (velocity[r, 0] * math.cos(heading[j]) + velocity[r, 1] * math.sin(heading[j])) / v_d
                if c < -REVERSE_COS:
                    reverse[j] = True
                elif c > REVERSE_COS:
                    reverse[j] = False
            if reverse[j]:
                psi0 = psi0 + math.pi
        x0, y0 = position[r, 0], position[r, 1]
        # the point moves at |v_r| along ψ_r either way; backwards, the robot's heading is ψ_r + π and v_d < 0
        sgn = -1.0 if (allow_reverse and reverse[j]) else 1.0
        for k in range(refs.shape[1]):
            tk = dt_c * k
            psi = psi0 + w_d * tk
            if abs(w_d) > 1e-9:
                refs[j, k, 0] = x0 + sgn * v_d / w_d * (math.sin(psi) - math.sin(psi0))
                refs[j, k, 1] = y0 - sgn * v_d / w_d * (math.cos(psi) - math.cos(psi0))
            else:
                refs[j, k, 0] = x0 + sgn * v_d * math.cos(psi0) * tk
                refs[j, k, 1] = y0 + sgn * v_d * math.sin(psi0) * tk
            refs[j, k, 2] = math.atan2(math.sin(psi), math.cos(psi))
            refs[j, k, 3] = sgn * v_d
            refs[j, k, 4] = w_d


class GroundFleet:
    """Ground robots (``GroundRobotSim``, same rates) driven by guidance references, one compiled call per
    guidance period. Each guidance reference (a point moving at (v_d, ω_d) from p_r) is expanded into one
    reference row per controller tick of the period; the robot's navigation output is read from the log row
    of its last controller tick (the log runs at the controller rate)."""

    def __init__(self, sims, heights, poses, threads: int = 1):
        from swarmgnc.sim.ground_loop import GroundLog

        self.sims = list(sims)
        if not self.sims:
            raise ValueError("GroundFleet: no robots")
        first = self.sims[0]
        for s in self.sims:
            if (s.dt, s.guidance_div, s.ctrl_div) != (first.dt, first.guidance_div, first.ctrl_div) \
                    or s.log_div != s.ctrl_div:
                raise ValueError("GroundFleet: robots must share their rates and log at the controller rate")
        self.n = len(self.sims)
        self.dt = first.dt
        self.n_steps = first.guidance_div
        self.ctrl_div = first.ctrl_div
        self.ticks = self.n_steps // self.ctrl_div + 1
        self.threads = int(threads)
        self.k = first.step_index
        poses = np.asarray(poses, dtype=float).reshape(self.n, 3)
        # before the first guidance reference: hold the initial pose
        self.refs = np.zeros((self.n, self.ticks, 5))
        self.refs[:, :, 0:3] = poses[:, None, :]
        self.log = np.full((self.n, self.ticks + 1, GROUND_LOG.size), np.nan)
        self.n_log = np.zeros(self.n, dtype=np.int64)
        width = first.parts.log.samples.shape[1]
        parts = stack([s.parts for s in self.sims])
        self.parts = parts._replace(log=GroundLog(self.log, np.zeros((self.n, 0, width))))
        for i, s in enumerate(self.sims):  # the robot objects see (and keep) the fleet's rows
            s.parts = row_views(self.parts, i)._replace(log=s.parts.log)
            if s.estimator is not None:
                src = s.parts.source
                s.estimator.prm, s.estimator.st, s.estimator.streams, s.estimator.out = (
                    src.prm, src.st, s.parts.sensors.streams, src.out)
        self.estimated = np.array([s.state_source == "estimated" for s in self.sims])
        self.block = {"state": self.parts.plant.state, "cmd": self.parts.controller.out}
        self.nav_out = (self.parts.source.out if first.state_source == "estimated"
                        else np.zeros((self.n, EST.size)))  # each robot's navigation estimate (EST layout)
        self.est = np.column_stack([poses, np.zeros(self.n)])  # x, y, ψ, ω as the robot believes them
        self.reverse = np.zeros(self.n, dtype=np.bool_)  # driving its reference backwards (allow_reverse)
        self.allow_reverse = False
        self.z = np.asarray(heights, dtype=float)
        self._kernel = None  # a FleetCall of ground_fleet_advance on these parts

    def write_estimates(self, rows, p, v, q, w) -> None:
        """Rows ``rows`` of the team's (p, v, q, ω): the robot's own pose estimate; the velocity from the
        commanded speed (which the robot knows) along its estimated heading; the attitude is the heading only."""
        ground_fleet_estimates(self.est, self.block["cmd"], self.z, rows, p, v, q, w)

    def write_truth(self, rows, p, v, q) -> None:
        ground_fleet_truth(self.block["state"], self.z, rows, p, v, q)

    def apply(self, rows, refs) -> None:
        """Rows ``rows`` of a ``References`` batch: per controller tick of the next period, the point moving
        from p_r along the circle (or line) of speed |v_r,xy| and turn rate ω_d."""
        ground_fleet_references(rows, refs.position, refs.velocity, refs.yaw, refs.yaw_rate, self.dt * self.ctrl_div,
                                self.refs, self.est[:, 2], self.reverse, self.allow_reverse)

    def _scalars(self):
        return int(self.k), int(self.n_steps), float(self.dt), int(self.ctrl_div), int(self.ctrl_div)

    def compile(self) -> None:
        """Compile (or load) the fleet's kernel for its parts, without running it."""
        if self._kernel is None:
            self._kernel = FleetCall(ground_fleet_advance, (self.parts, self.refs, self.n_log, self.est),
                                     self._scalars(), self.n, self.threads)

    def advance(self) -> None:
        self.compile()
        self._kernel(*self._scalars())
        self.k += self.n_steps
        for s in self.sims:
            s.step_index = self.k
