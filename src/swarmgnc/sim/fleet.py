"""Fleets: all robots of one kind advanced by one compiled call (DESIGN "The two loops", issue 6).

A fleet takes robots already built one by one (``QuadSim`` or ``GroundRobotSim``: they validate and pack their
parameters), stacks every state and parameter array of theirs into one struct-of-arrays block (robot index
first), and rebinds each robot's attributes to its row of that block, so the robot objects stay usable and
always show the fleet's current state. ``advance`` then calls the robots' own per-robot kernel
(``quad_advance`` / ``ground_run_period``) for every robot inside one compiled loop — the same arithmetic, so
a fleet gives bit-identical results to advancing the robots one at a time, with no Python per robot. With
``threads > 1`` the robots are spread over threads (ground robots: a ``numba.prange``; quadrotors: the same
kernel on a contiguous slice of the fleet per thread, the kernels releasing the GIL); robots share nothing and
each draws from its own random streams, so the result does not depend on the thread count either.

Quadrotors: the robot is a named tuple of parts (``quad_loop.QuadRobot``, core.parts); the fleet stacks each
part's arrays generically (``core.parts.stack_parts``: the same classes holding (n, ...) arrays) and one
kernel body loops over robots, calling ``quad_advance`` on each robot's row (``core.parts.part_row``).

Robots can only share a block if their arrays have the same shapes; ``group_by_shape`` splits a list of robots
into such groups (a typical scenario gives one group per kind).

The vectorised views the mission engine needs (estimates, true states, applying guidance references) are
numpy over the fleet.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor


import numpy as np

from numba import prange

from swarmgnc.control.ugv_kanayama import OUT
from swarmgnc.core.jit import compiled_entry, njit, njit_parallel
from swarmgnc.core.parts import part_row, source_estimate, stack_parts
from swarmgnc.sim.ground_loop import LOG as GROUND_LOG, ground_run_period
from swarmgnc.sim.quad_loop import borrowed, quad_advance
from swarmgnc.vehicles import ground_robot as gr


def _stack(objs, get, set_):
    """Stack ``get(obj)`` of every object into one C-contiguous array and point each object at its row."""
    block = np.ascontiguousarray(np.stack([np.asarray(get(o)) for o in objs]))
    for i, o in enumerate(objs):
        set_(o, block[i])
    return block


def _attr(name):
    return (lambda o: getattr(o, name)), (lambda o, v: setattr(o, name, v))


def _tuple_item(name, k):
    def set_(o, v):
        items = list(getattr(o, name))
        items[k] = v
        setattr(o, name, tuple(items))

    return (lambda o: getattr(o, name)[k]), set_


def _signature(obj, names, tuples) -> tuple:
    sig = [(np.shape(getattr(obj, n)), np.asarray(getattr(obj, n)).dtype.str) for n in names]
    for name in tuples:
        sig += [(np.shape(a), np.asarray(a).dtype.str) for a in getattr(obj, name)]
    sig.append(getattr(obj, "fleet_signature", ()))  # a robot built from parts: their classes and shapes
    return tuple(sig)


def group_by_shape(objs, names, tuples=()) -> list[list[int]]:
    """Indices of ``objs`` grouped so that the arrays ``names`` (and the items of the tuples ``tuples``) have
    the same shapes and dtypes within a group; groups in order of first appearance."""
    groups: dict[tuple, list[int]] = {}
    for i, o in enumerate(objs):
        groups.setdefault(_signature(o, names, tuples), []).append(i)
    return list(groups.values())


# ================================================================================================ quadrotors
# grouping (agents.Team, group_by_shape): a QuadSim's parts and their shapes (its ``fleet_signature``)
QUAD_ARRAYS = ()
QUAD_TUPLES = ()
# arrays of a QuadSim the Python side reads over a fleet (``block``), stacked even where no part holds them
_QUAD_VIEWS = ("x", "gnd", "src", "src_par", "refm_state", "a_cmd", "est_prm", "est_st", "est_hist", "est_streams",
               "est_out")


@njit
def quad_fleet_advance(n_steps, step0, dt, ctrl_every, robots, no_log):
    """Advance every quadrotor of a fleet (``robots``: a stacked ``QuadRobot``) by ``n_steps`` physics steps from
    step ``step0``."""
    robots = borrowed(robots)  # the row views and quad_advance inside then count no references
    for i in range(ctrl_every.shape[0]):
        quad_advance(n_steps, step0, dt, ctrl_every[i], 1, part_row(robots, i), no_log, 0)


def _part_slice(part, lo: int, hi: int):
    """Robots lo..hi-1 of a stacked part (views)."""
    if isinstance(part, np.ndarray):
        return part[lo:hi]
    return type(part)(*(_part_slice(f, lo, hi) for f in part))


_POOLS: dict[int, ThreadPoolExecutor] = {}


def _pool(threads: int) -> ThreadPoolExecutor:
    """One thread pool per thread count, shared by the fleets (the kernels release the GIL: nogil)."""
    if threads not in _POOLS:
        _POOLS[threads] = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="swarmgnc-fleet")
    return _POOLS[threads]


@njit
def quad_fleet_estimates(robots, rows, p, v, q, w):
    """Row ``rows[j]`` of (p, v, q, ω) = what quadrotor j's onboard computer believes (``QuadSim.estimate``)."""
    robots = borrowed(robots)
    x = robots.plant.x
    for j in range(x.shape[0]):
        r = rows[j]
        source_estimate(part_row(robots.onboard.source, j), x[j], p[r], v[r], q[r], w[r])


def _leaf_rows(part, stacked, j, out):
    """id(array of robot j's part) → its row of the fleet's stacked part."""
    if isinstance(part, np.ndarray):
        out[id(part)] = stacked[j]
        return
    for a, b in zip(part, stacked):
        _leaf_rows(a, b, j, out)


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
        kinds = self.sims[0].fleet_signature
        if any(s.fleet_signature != kinds for s in self.sims):
            raise ValueError("QuadFleet: robots must have the same parts (state source, controller) and shapes")
        robots = [s.robot for s in self.sims]
        self.robot = stack_parts(robots)
        self.ctrl_every = np.array([s.ctrl_every for s in self.sims], dtype=np.int64)
        # every robot's arrays become rows of the fleet's: its parts, and its attributes that are those arrays
        block = {}
        for j, s in enumerate(self.sims):
            rows = {}
            _leaf_rows(robots[j], self.robot, j, rows)
            for name in _QUAD_VIEWS:
                if id(getattr(s, name)) not in rows:  # an array no part holds: stacked for the Python side
                    stack = block.get(name)
                    if stack is None:
                        stack = block[name] = np.ascontiguousarray(np.stack([getattr(o, name) for o in self.sims]))
                    rows[id(getattr(s, name))] = stack[j]
            for name, value in list(vars(s).items()):
                if isinstance(value, np.ndarray) and id(value) in rows:
                    setattr(s, name, rows[id(value)])
            s.robot = part_row(self.robot, j)
            if getattr(s, "estimator", None) is not None:  # the estimator object reads its simulator's rows
                s.estimator.prm, s.estimator.st, s.estimator.hist, s.estimator.streams, s.estimator.out = s.est_arrays
        for name in _QUAD_VIEWS:
            if name not in block:
                first = getattr(self.sims[0], name)
                block[name] = first.base if first.base is not None and first.base.shape[0] == self.n else first
        block["src_kind"] = np.array([s.src_kind for s in self.sims], dtype=np.int64)
        block["est_arrays"] = tuple(block[n] for n in ("est_prm", "est_st", "est_hist", "est_streams", "est_out"))
        self.block = block
        self._no_log = np.zeros((0, 1))  # no per-robot fast log: the engine records at the guidance rate
        self._kernel = None
        # threads > 1: the same kernel on contiguous slices of the fleet, one per thread
        cuts = np.linspace(0, self.n, min(self.threads, self.n) + 1).astype(int)
        self._slices = [(self.ctrl_every[lo:hi], _part_slice(self.robot, lo, hi)) for lo, hi in zip(cuts[:-1], cuts[1:])]

    def advance(self) -> None:
        """One guidance period for every robot."""
        n, step, dt, no_log = int(self.steps_per_period), int(self.step), float(self.dt), self._no_log
        if self._kernel is None:  # (called by its entry point: numba's typing of the parts' tuple is Python's)
            self._kernel = compiled_entry(quad_fleet_advance, n, step, dt, self.ctrl_every, self.robot, no_log)
        if len(self._slices) > 1:
            jobs = [_pool(len(self._slices)).submit(self._kernel, n, step, dt, ce, part, no_log)
                    for ce, part in self._slices]
            for job in jobs:
                job.result()
        else:
            self._kernel(n, step, dt, self.ctrl_every, self.robot, no_log)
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
        quad_fleet_estimates(self.robot, rows, p, v, q, w)

    def write_truth(self, rows, p, v, q) -> None:
        """The true (p, v, q) into rows ``rows`` — for the record and collision checks only."""
        quad_fleet_truth(self.block["x"], rows, p, v, q)

    def apply(self, rows, refs, k_p: float = 4.0, k_v: float = 4.0) -> None:
        """Rows ``rows`` of a ``References`` batch: ``QuadSim.set_reference`` for every robot at once."""
        quad_fleet_apply(self.block["refm_state"], self.block["a_cmd"], rows, refs.position, refs.velocity,
                         refs.acceleration_command, k_p, k_v)


# ============================================================================================== ground robots
GROUND_ARRAYS = ("state", "plant", "slip_stream", "gains", "mem", "mocap_params", "mocap_buf", "mocap_stream", "est",
                 "cmd")
GROUND_TUPLES = ("nav_arrays",)


@njit
def _ground_one(i, k0, n_steps, dt, arrays, n_log, est4):
    (state, plant, slip_stream, ctrl_kind, gains, mem, ctrl_div, refs, source, mocap_params, mocap_buf,
     mocap_stream, est, cmd, log_div, log, nav_prm, nav_st, nav_streams, nav_out) = arrays
    n_log[i] = ground_run_period(k0, n_steps, dt, state[i], plant[i], slip_stream[i], ctrl_kind[i], gains[i],
                                 mem[i], ctrl_div[i], refs[i], source[i], mocap_params[i], mocap_buf[i],
                                 mocap_stream[i], est[i], cmd[i], log_div[i], log[i], 0, nav_prm[i], nav_st[i],
                                 nav_streams[i], nav_out[i])
    # the robot's pose estimate: from the log row of its last controller tick (if navigation gave one)
    if n_log[i] > 0:
        row = log[i, n_log[i] - 1]
        if math.isfinite(row[GROUND_LOG.x_est]):
            est4[i, 0], est4[i, 1], est4[i, 2], est4[i, 3] = row[GROUND_LOG.x_est], row[GROUND_LOG.y_est], row[GROUND_LOG.psi_est], row[GROUND_LOG.omega_est]


@njit
def ground_fleet_advance(k0, n_steps, dt, arrays, n_log, est4):
    """Advance every ground robot of a fleet by ``n_steps`` physics steps from step ``k0``; ``est4`` (n, 4)
    receives each robot's navigation output (x, y, ψ, ω)."""
    arrays, (n_log, est4) = borrowed(arrays), borrowed((n_log, est4))  # no reference counts (see quad_fleet_advance)
    for i in range(n_log.shape[0]):
        _ground_one(i, k0, n_steps, dt, arrays, n_log, est4)


@njit_parallel
def ground_fleet_advance_parallel(k0, n_steps, dt, arrays, n_log, est4):
    """The same, robots spread over numba's threads."""
    arrays, (n_log, est4) = borrowed(arrays), borrowed((n_log, est4))
    for i in prange(n_log.shape[0]):
        _ground_one(i, k0, n_steps, dt, arrays, n_log, est4)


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
        from swarmgnc.sim.ground_loop import SOURCES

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
        b = {name: _stack(self.sims, *_attr(name)) for name in GROUND_ARRAYS}
        b["nav_arrays"] = tuple(_stack(self.sims, *_tuple_item("nav_arrays", k)) for k in range(4))
        poses = np.asarray(poses, dtype=float).reshape(self.n, 3)
        # before the first guidance reference: hold the initial pose
        self.refs = np.zeros((self.n, self.ticks, 5))
        self.refs[:, :, 0:3] = poses[:, None, :]
        self.log = np.full((self.n, self.ticks + 1, GROUND_LOG.size), np.nan)
        self.n_log = np.zeros(self.n, dtype=np.int64)
        ints = lambda name: np.array([getattr(s, name) for s in self.sims], dtype=np.int64)  # noqa: E731
        self._arrays = (b["state"], b["plant"], b["slip_stream"], ints("ctrl_kind"), b["gains"], b["mem"],
                        ints("ctrl_div"), self.refs, np.array([SOURCES[s.state_source] for s in self.sims]),
                        b["mocap_params"], b["mocap_buf"], b["mocap_stream"], b["est"], b["cmd"], ints("log_div"),
                        self.log, *b["nav_arrays"])
        self.block = b
        self.est = np.column_stack([poses, np.zeros(self.n)])  # x, y, ψ, ω as the robot believes them
        self.reverse = np.zeros(self.n, dtype=np.bool_)  # driving its reference backwards (allow_reverse)
        self.allow_reverse = False
        self.z = np.asarray(heights, dtype=float)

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

    def advance(self) -> None:
        kernel = ground_fleet_advance_parallel if self.threads > 1 else ground_fleet_advance
        kernel(self.k, self.n_steps, self.dt, self._arrays, self.n_log, self.est)
        self.k += self.n_steps
        for s in self.sims:
            s.step_index = self.k
