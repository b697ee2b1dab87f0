"""Fleets: all robots of one kind advanced by one compiled call (DESIGN "The two loops", issue 6).

A fleet takes robots already built one by one (``QuadSim`` or ``GroundRobotSim``: they validate and pack their
parameters), stacks every state and parameter array of theirs into one struct-of-arrays block (robot index
first), and rebinds each robot's attributes to its row of that block, so the robot objects stay usable and
always show the fleet's current state. ``advance`` then calls the robots' own per-robot kernel
(``quad_advance`` / ``ground_run_period``) for every robot inside one compiled loop — the same arithmetic, so
a fleet gives bit-identical results to advancing the robots one at a time, with no Python per robot. With
``threads > 1`` the loop over robots is a ``numba.prange``; robots share nothing and each draws from its own
random streams, so the result does not depend on the thread count either.

Robots can only share a block if their arrays have the same shapes; ``group_by_shape`` splits a list of robots
into such groups (a typical scenario gives one group per kind).

The vectorised views the mission engine needs (estimates, true states, applying guidance references) are
numpy over the fleet.
"""

from __future__ import annotations


import numpy as np

from numba import prange

from swarmgnc.core.jit import njit, njit_parallel
from swarmgnc.sim.ground_loop import L_NCOL, ground_run_period
from swarmgnc.sim.quad_loop import quad_advance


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
               "path_table", "settings", "refm_state", "a_cmd", "refm_par", "yaw_ref", "ref_jet")
QUAD_SCALARS = ("ctrl_every", "src_kind", "ctrl_kind", "ref_kind")
QUAD_ARRAYS = tuple(f for f in QUAD_FIELDS if f not in QUAD_SCALARS and f != "est_arrays")
QUAD_TUPLES = ("est_arrays",)


@njit
def _quad_one(i, n_steps, step0, dt, arrays):
    (ctrl_every, x, P, A, W, gust, f_ext, omega_cmd, wrench, sat_flags, scratch, wind_now, spec_force, src_kind,
     mocap_par, mocap_buf, stream, src, src_par, est_prm, est_st, est_hist, est_streams, est_out, ctrl_kind,
     bs_gains, bs_state, pid_gains, pid_state, ref_kind, path_table, settings, refm_state, a_cmd, refm_par,
     yaw_ref, ref_jet, no_log) = arrays
    quad_advance(n_steps, step0, dt, ctrl_every[i], 1,
                 x[i], P[i], A[i], W[i], gust[i], f_ext[i], omega_cmd[i], wrench[i], sat_flags[i], scratch[i],
                 wind_now[i], spec_force[i],
                 src_kind[i], mocap_par[i], mocap_buf[i], stream[i], src[i], src_par[i],
                 est_prm[i], est_st[i], est_hist[i], est_streams[i], est_out[i],
                 ctrl_kind[i], bs_gains[i], bs_state[i], pid_gains[i], pid_state[i],
                 ref_kind[i], path_table[i], settings[i], refm_state[i], a_cmd[i], refm_par[i], yaw_ref[i],
                 ref_jet[i], no_log, 0)


@njit
def quad_fleet_advance(n_steps, step0, dt, arrays):
    """Advance every quadrotor of a fleet by ``n_steps`` physics steps from step ``step0``."""
    for i in range(arrays[1].shape[0]):
        _quad_one(i, n_steps, step0, dt, arrays)


@njit_parallel
def quad_fleet_advance_parallel(n_steps, step0, dt, arrays):
    """The same, robots spread over numba's threads."""
    for i in prange(arrays[1].shape[0]):
        _quad_one(i, n_steps, step0, dt, arrays)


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
        packed = []
        for name in QUAD_FIELDS:
            packed.extend(block[name] if name == "est_arrays" else [block[name]])
        packed.append(np.zeros((0, 1)))  # no per-robot fast log: the engine records at the guidance rate
        self._arrays = tuple(packed)
        from swarmgnc.sim.quad_loop import SRC_ESTIMATED, SRC_TRUTH, S_VALID

        kind = block["src_kind"]
        self._estimated = kind == SRC_ESTIMATED
        self._truth = kind == SRC_TRUTH
        self._s_valid = S_VALID

    def advance(self) -> None:
        """One guidance period for every robot."""
        kernel = quad_fleet_advance_parallel if self.threads > 1 else quad_fleet_advance
        kernel(self.steps_per_period, self.step, self.dt, self._arrays)
        self.step += self.steps_per_period
        for s in self.sims:
            s.step = self.step

    def estimates(self):
        """(p, v, q, ω) arrays (n, 3/3/4/3): what each onboard computer believes (QuadSim.estimate, batched)."""
        from swarmgnc.sim import estimated_state as es
        from swarmgnc.sim.quad_loop import S_P, S_Q, S_V, S_W

        b = self.block
        x, src, out = b["x"], b["src"], b["est_arrays"][4]
        use_truth = (self._truth | (src[:, self._s_valid] == 0.0))[:, None]
        est = self._estimated[:, None]
        pick = lambda i_x, i_src, i_out, k: np.where(  # noqa: E731
            est, out[:, i_out:i_out + k], np.where(use_truth, x[:, i_x:i_x + k], src[:, i_src:i_src + k]))
        return (pick(0, S_P, es.E_P, 3), pick(3, S_V, es.E_V, 3), pick(6, S_Q, es.E_Q, 4),
                pick(10, S_W, es.E_W, 3))

    def truth(self):
        """True (p, v, q) arrays — for the record and collision checks only."""
        x = self.block["x"]
        return x[:, 0:3].copy(), x[:, 3:6].copy(), x[:, 6:10].copy()

    def apply(self, position, velocity, acceleration, k_p: float = 4.0, k_v: float = 4.0) -> None:
        """Guidance references (n, 3) each: QuadSim.set_reference for every robot at once."""
        m = self.block["refm_state"]
        self.block["a_cmd"][:] = (acceleration + k_p * (position - m[:, 0]) + k_v * (velocity - m[:, 1]))


# ============================================================================================== ground robots
GROUND_ARRAYS = ("state", "plant", "slip_stream", "gains", "mem", "mocap_params", "mocap_buf", "mocap_stream", "est",
                 "cmd")
GROUND_TUPLES = ("nav_arrays",)


@njit
def _ground_one(i, k0, n_steps, dt, arrays, n_log):
    (state, plant, slip_stream, ctrl_kind, gains, mem, ctrl_div, refs, source, mocap_params, mocap_buf,
     mocap_stream, est, cmd, log_div, log, nav_prm, nav_st, nav_streams, nav_out) = arrays
    n_log[i] = ground_run_period(k0, n_steps, dt, state[i], plant[i], slip_stream[i], ctrl_kind[i], gains[i],
                                 mem[i], ctrl_div[i], refs[i], source[i], mocap_params[i], mocap_buf[i],
                                 mocap_stream[i], est[i], cmd[i], log_div[i], log[i], 0, nav_prm[i], nav_st[i],
                                 nav_streams[i], nav_out[i])


@njit
def ground_fleet_advance(k0, n_steps, dt, arrays, n_log):
    """Advance every ground robot of a fleet by ``n_steps`` physics steps from step ``k0``."""
    for i in range(n_log.shape[0]):
        _ground_one(i, k0, n_steps, dt, arrays, n_log)


@njit_parallel
def ground_fleet_advance_parallel(k0, n_steps, dt, arrays, n_log):
    """The same, robots spread over numba's threads."""
    for i in prange(n_log.shape[0]):
        _ground_one(i, k0, n_steps, dt, arrays, n_log)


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
        self.log = np.full((self.n, self.ticks + 1, L_NCOL), np.nan)
        self.n_log = np.zeros(self.n, dtype=np.int64)
        ints = lambda name: np.array([getattr(s, name) for s in self.sims], dtype=np.int64)  # noqa: E731
        self._arrays = (b["state"], b["plant"], b["slip_stream"], ints("ctrl_kind"), b["gains"], b["mem"],
                        ints("ctrl_div"), self.refs, np.array([SOURCES[s.state_source] for s in self.sims]),
                        b["mocap_params"], b["mocap_buf"], b["mocap_stream"], b["est"], b["cmd"], ints("log_div"),
                        self.log, *b["nav_arrays"])
        self.block = b
        self.est = np.column_stack([poses, np.zeros(self.n)])  # x, y, ψ, ω as the robot believes them
        self.z = np.asarray(heights, dtype=float)

    def estimates(self):
        """(p, v, q, ω) arrays: the robot's own pose estimate; the velocity from the commanded speed (which
        the robot knows) along its estimated heading; the attitude is the heading only."""
        from swarmgnc.control.ugv_kanayama import OUT_V

        x, y, psi, w = self.est.T
        speed = self.block["cmd"][:, OUT_V]
        zero = np.zeros(self.n)
        p = np.column_stack([x, y, self.z])
        v = np.column_stack([speed * np.cos(psi), speed * np.sin(psi), zero])
        q = np.column_stack([np.cos(0.5 * psi), zero, zero, np.sin(0.5 * psi)])
        return p, v, q, np.column_stack([zero, zero, w])

    def truth(self):
        from swarmgnc.vehicles.ground_robot import S_PSI, S_V, S_X, S_Y

        s = self.block["state"]
        psi, speed = s[:, S_PSI], s[:, S_V]
        zero = np.zeros(self.n)
        p = np.column_stack([s[:, S_X], s[:, S_Y], self.z])
        v = np.column_stack([speed * np.cos(psi), speed * np.sin(psi), zero])
        return p, v, np.column_stack([np.cos(0.5 * psi), zero, zero, np.sin(0.5 * psi)])

    def apply(self, position, velocity, yaw, yaw_rate) -> None:
        """Guidance references for the next period (arrays over the fleet): per controller tick, the point
        moving from p_r along the circle (or line) of speed |v_r,xy| and turn rate ω_d."""
        dt_c = self.dt * self.ctrl_div
        v_d = np.hypot(velocity[:, 0], velocity[:, 1])[:, None]
        w_d = np.asarray(yaw_rate, dtype=float)[:, None]
        yaw = np.asarray(yaw, dtype=float)[:, None]
        tk = dt_c * np.arange(self.ticks)[None, :]
        psi = yaw + w_d * tk
        turning = np.abs(w_d) > 1e-9
        w_safe = np.where(turning, w_d, 1.0)
        x0, y0 = position[:, 0:1], position[:, 1:2]
        self.refs[:, :, 0] = np.where(turning, x0 + v_d / w_safe * (np.sin(psi) - np.sin(yaw)),
                                      x0 + v_d * np.cos(yaw) * tk)
        self.refs[:, :, 1] = np.where(turning, y0 - v_d / w_safe * (np.cos(psi) - np.cos(yaw)),
                                      y0 + v_d * np.sin(yaw) * tk)
        self.refs[:, :, 2] = np.arctan2(np.sin(psi), np.cos(psi))
        self.refs[:, :, 3] = v_d
        self.refs[:, :, 4] = w_d

    def advance(self) -> None:
        from swarmgnc.sim.ground_loop import L_PSIE, L_WE, L_XE, L_YE

        kernel = ground_fleet_advance_parallel if self.threads > 1 else ground_fleet_advance
        kernel(self.k, self.n_steps, self.dt, self._arrays, self.n_log)
        self.k += self.n_steps
        for s in self.sims:
            s.step_index = self.k
        has = self.n_log > 0
        rows = self.log[np.arange(self.n), np.maximum(self.n_log - 1, 0)]
        new = rows[:, [L_XE, L_YE, L_PSIE, L_WE]]
        ok = has & np.isfinite(rows[:, L_XE])
        self.est[ok] = new[ok]

