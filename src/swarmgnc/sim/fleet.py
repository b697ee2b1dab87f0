"""Fleets: all robots of one kind advanced by one compiled call (DESIGN "The two loops", issue 6).

A fleet takes robots already built one by one (``QuadSim`` or ``GroundRobotSim``: they validate and pack their
parameters), stacks every state and parameter array of theirs into one struct-of-arrays block (robot index
first), and rebinds each robot's attributes to its row of that block, so the robot objects stay usable and
always show the fleet's current state. ``advance`` then calls the robots' own per-robot kernel
(``quad_advance`` / ``ground_loop.ground_advance``) for every robot inside one compiled loop — the same arithmetic, so
a fleet gives bit-identical results to advancing the robots one at a time, with no Python per robot. With
``threads > 1`` the loop over robots is a ``numba.prange``; robots share nothing and each draws from its own
random streams, so the result does not depend on the thread count either.

Robots can only share a block if their arrays have the same shapes; ``group_by_shape`` splits a list of robots
into such groups (a typical scenario gives one group per kind).

The vectorised views the mission engine needs (estimates, true states, applying guidance references) are
numpy over the fleet.
"""

from __future__ import annotations

import math

import numpy as np

from numba import prange

from swarmgnc.control.ugv_kanayama import OUT
from swarmgnc.core.jit import njit, njit_parallel
from swarmgnc.core.parts import entry_point, row_views, signature, stack
from swarmgnc.navigation.mocap_fusion import SOURCE
from swarmgnc.sim.estimated_state import EST
from swarmgnc.sim.ground_loop import LOG as GROUND_LOG, ground_fleet_advance, ground_fleet_advance_parallel
from swarmgnc.sim.quad_loop import SRC_ESTIMATED, SRC_TRUTH, borrowed, quad_advance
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


# ================================================================================================ quadrotors
# QuadSim's arrays in quad_advance's argument order (its scalars ctrl_every, src_kind, ctrl_kind, ref_kind are
# stacked into per-robot integer arrays; "est_arrays" is a tuple of five arrays)
QUAD_FIELDS = ("ctrl_every", "x", "P", "A", "W", "gust", "f_ext", "omega_cmd", "wrench", "sat_flags", "scratch",
               "wind_now", "spec_force", "src_kind", "mocap_par", "mocap_buf", "stream", "src", "src_par",
               "est_arrays", "ctrl_kind", "bs_gains", "bs_state", "pid_gains", "pid_state", "ref_kind",
               "path_table", "settings", "refm_state", "a_cmd", "refm_par", "yaw_ref", "ref_jet", "work", "rot",
               "path_jet", "gnd")
QUAD_SCALARS = ("ctrl_every", "src_kind", "ctrl_kind", "ref_kind")
QUAD_ARRAYS = tuple(f for f in QUAD_FIELDS if f not in QUAD_SCALARS and f != "est_arrays")
QUAD_TUPLES = ("est_arrays",)


# The tuple of arrays is unpacked once per call, not per robot, and quad_advance is called right here: a tuple or
# an array handed to a compiled function costs a reference count up and down per array, so a helper taking the
# tuple per robot cost more than the call (docs/dev/kernels.md has the figures). Hence the two loops below
# repeat the same call. The arrays are borrowed (quad_loop.borrowed): the row views and quad_advance inside then
# count no references, as in prange's body.
@njit
def quad_fleet_advance(n_steps, step0, dt, arrays):
    """Advance every quadrotor of a fleet by ``n_steps`` physics steps from step ``step0``."""
    (ctrl_every, x, P, A, W, gust, f_ext, omega_cmd, wrench, sat_flags, scratch, wind_now, spec_force, src_kind,
     mocap_par, mocap_buf, stream, src, src_par, est_prm, est_st, est_hist, est_streams, est_out, ctrl_kind,
     bs_gains, bs_state, pid_gains, pid_state, ref_kind, path_table, settings, refm_state, a_cmd, refm_par,
     yaw_ref, ref_jet, work, rot, path_jet, gnd, no_log) = borrowed(arrays)
    for i in range(x.shape[0]):
        quad_advance(n_steps, step0, dt, ctrl_every[i], 1,
                     x[i], P[i], A[i], W[i], gust[i], f_ext[i], omega_cmd[i], wrench[i], sat_flags[i], scratch[i],
                     wind_now[i], spec_force[i],
                     src_kind[i], mocap_par[i], mocap_buf[i], stream[i], src[i], src_par[i],
                     est_prm[i], est_st[i], est_hist[i], est_streams[i], est_out[i],
                     ctrl_kind[i], bs_gains[i], bs_state[i], pid_gains[i], pid_state[i],
                     ref_kind[i], path_table[i], settings[i], refm_state[i], a_cmd[i], refm_par[i], yaw_ref[i],
                     ref_jet[i], work[i], rot[i], path_jet[i], gnd[i], no_log, 0)


@njit_parallel
def quad_fleet_advance_parallel(n_steps, step0, dt, arrays):
    """The same, robots spread over numba's threads."""
    (ctrl_every, x, P, A, W, gust, f_ext, omega_cmd, wrench, sat_flags, scratch, wind_now, spec_force, src_kind,
     mocap_par, mocap_buf, stream, src, src_par, est_prm, est_st, est_hist, est_streams, est_out, ctrl_kind,
     bs_gains, bs_state, pid_gains, pid_state, ref_kind, path_table, settings, refm_state, a_cmd, refm_par,
     yaw_ref, ref_jet, work, rot, path_jet, gnd, no_log) = borrowed(arrays)
    for i in prange(x.shape[0]):
        quad_advance(n_steps, step0, dt, ctrl_every[i], 1,
                     x[i], P[i], A[i], W[i], gust[i], f_ext[i], omega_cmd[i], wrench[i], sat_flags[i], scratch[i],
                     wind_now[i], spec_force[i],
                     src_kind[i], mocap_par[i], mocap_buf[i], stream[i], src[i], src_par[i],
                     est_prm[i], est_st[i], est_hist[i], est_streams[i], est_out[i],
                     ctrl_kind[i], bs_gains[i], bs_state[i], pid_gains[i], pid_state[i],
                     ref_kind[i], path_table[i], settings[i], refm_state[i], a_cmd[i], refm_par[i], yaw_ref[i],
                     ref_jet[i], work[i], rot[i], path_jet[i], gnd[i], no_log, 0)


@njit
def quad_fleet_estimates(src_kind, x, src, est_out, rows, p, v, q, w):
    """Row ``rows[j]`` of (p, v, q, ω) = what quadrotor j's onboard computer believes (``QuadSim.estimate``)."""
    for j in range(x.shape[0]):
        r = rows[j]
        if src_kind[j] == SRC_ESTIMATED:
            a, o_p, o_v, o_q, o_w = est_out[j], EST.p, EST.v, EST.q, EST.w
        elif src_kind[j] == SRC_TRUTH or src[j, SOURCE.valid] == 0.0:
            a, o_p, o_v, o_q, o_w = x[j], 0, 3, 6, 10
        else:
            a, o_p, o_v, o_q, o_w = src[j], SOURCE.p, SOURCE.v, SOURCE.q, SOURCE.w
        for i in range(3):
            p[r, i] = a[o_p + i]
            v[r, i] = a[o_v + i]
            w[r, i] = a[o_w + i]
        for i in range(4):
            q[r, i] = a[o_q + i]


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
        block = {}
        for name in QUAD_FIELDS:
            if name in QUAD_SCALARS:
                block[name] = np.array([getattr(s, name) for s in self.sims], dtype=np.int64)
            elif name == "est_arrays":
                block[name] = tuple(_stack(self.sims, *_tuple_item(name, k)) for k in range(5))
            else:
                block[name] = _stack(self.sims, *_attr(name))
        self.block = block
        for s in self.sims:  # the estimator object reads the same rows as its simulator (its nav_ready, ...)
            if getattr(s, "estimator", None) is not None:
                s.estimator.prm, s.estimator.st, s.estimator.hist, s.estimator.streams, s.estimator.out = s.est_arrays
        packed = []
        for name in QUAD_FIELDS:
            packed.extend(block[name] if name == "est_arrays" else [block[name]])
        packed.append(np.zeros((0, 1)))  # no per-robot fast log: the engine records at the guidance rate
        self._arrays = tuple(packed)

    def _kernel_args(self):
        kernel = quad_fleet_advance_parallel if self.threads > 1 else quad_fleet_advance
        return kernel, (self.steps_per_period, self.step, self.dt, self._arrays)

    def compile(self) -> None:
        """Compile (or load) the fleet's kernel for its arrays, without running it."""
        kernel, args = self._kernel_args()
        entry_point(kernel, *args)

    def advance(self) -> None:
        """One guidance period for every robot."""
        kernel, args = self._kernel_args()
        kernel(*args)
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
        b = self.block
        quad_fleet_estimates(b["src_kind"], b["x"], b["src"], b["est_arrays"][4], rows, p, v, q, w)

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
        self._kernel = None  # the fleet kernel's compiled code for these parts (core.parts.entry_point)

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

    def _args(self):
        return (self.parts, self.refs, self.k, self.n_steps, self.dt, self.ctrl_div, self.ctrl_div, self.n_log, self.est)

    def compile(self) -> None:
        """Compile (or load) the fleet's kernel for its parts, without running it."""
        if self._kernel is None:
            self._kernel = entry_point(ground_fleet_advance_parallel if self.threads > 1 else ground_fleet_advance,
                                       *self._args())

    def advance(self) -> None:
        self.compile()
        self._kernel(*self._args())
        self.k += self.n_steps
        for s in self.sims:
            s.step_index = self.k
