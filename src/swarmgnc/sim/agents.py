"""Robots as the mission engine sees them.

Each robot is built on its own from its scenario entry (``build_quadrotor`` / ``build_ground_robot``: the
kind's simulator validates and packs its parameters); the ``Team`` then gathers robots of a kind whose arrays
share shapes into fleets (``sim.fleet``), each advanced by one compiled call per guidance period, and offers
the engine four operations over the whole team, as arrays in the scenario's robot order: report the onboard
estimates, take the guidance references, advance one guidance period, and tell the true states (for the
record and collision checks only; guidance never reads them).
"""

from __future__ import annotations

import numpy as np

from swarmgnc import robot_kinds
from swarmgnc.comms.messages import References, StateEstimates
from swarmgnc.core.errors import UserError
from swarmgnc.sensors.mocap import MocapParams


def _mocap(spec) -> MocapParams:
    m = spec.mocap
    return MocapParams(rate_hz=m.rate_hz, position_sigma_m=m.position_sigma_m,
                       attitude_sigma_deg=m.attitude_sigma_deg, latency_s=m.latency_s)


def build_quadrotor(spec, position, yaw, world, seed, run):
    """(QuadSim in trajectory mode, body radius m) for a scenario's quadrotor entry in ``world`` (its wind and
    ground) at ``run``'s rates. A drone whose initial position is on the ground (within
    ``quad_loop.ON_GROUND_TOL``) is built resting there, landed and disarmed."""
    wind, ground_z = world.wind, world.ground_z
    physics_hz, guidance_hz, log_hz = run.physics_hz, run.guidance_hz, run.log_hz
    from swarmgnc.sim.quad_loop import QuadSim, QuadSimConfig
    from swarmgnc.vehicles.quadrotor import hover_state

    params = spec.vehicle_params()
    try:  # the controller's gains class from the registry; QuadSimConfig holds it as "<controller>_gains"
        gains = {f"{spec.controller}_gains": spec.kind_info.controller(spec.controller).gains_class()(**spec.gains)}
    except (TypeError, UserError) as exc:
        raise UserError(f"robots.{spec.id}.gains: {exc}") from None
    cfg = QuadSimConfig(
        preset=spec.preset, overrides=dict(spec.overrides), controller=spec.controller, **gains,
        path=None, yaw=yaw, initial_state=hover_state(position, yaw, params),
        state_source=spec.state_source, mocap=_mocap(spec), wind=wind, physics_hz=physics_hz,
        control_hz=spec.control_hz or spec.kind_info.default_control_hz, guidance_hz=guidance_hz, log_hz=log_hz,
        seed=seed, name=spec.id, ground_z=float(ground_z))
    return QuadSim(cfg), params.radius


class _Hold:
    """A reference that keeps a pose (what a ground robot tracks before its first guidance reference)."""

    def __init__(self, x, y, psi):
        self.row = np.array([x, y, psi, 0.0, 0.0])

    def sample(self, t):
        return np.tile(self.row, (np.size(t), 1))


def build_ground_robot(spec, position, yaw, world, seed, run):
    """(GroundRobotSim logging at its controller rate, body radius m) for a scenario's ground-robot entry."""
    physics_hz, guidance_hz = run.physics_hz, run.guidance_hz
    from swarmgnc.sim.ground_loop import GroundRobotSim, make_controller_params

    params = spec.vehicle_params()
    try:
        ctrl = make_controller_params(spec.controller, params, **dict(spec.gains))
    except TypeError as exc:
        raise UserError(f"robots.{spec.id}.gains: {exc}") from None
    control_hz = spec.control_hz or spec.kind_info.default_control_hz
    sim = GroundRobotSim(params, ctrl, reference=_Hold(position[0], position[1], yaw),
                         pose0=(position[0], position[1], yaw), physics_hz=physics_hz, control_hz=control_hz,
                         guidance_hz=guidance_hz, log_hz=control_hz, state_source=spec.state_source,
                         mocap=_mocap(spec), seed=seed, name=spec.id, hold_until_nav_ready=True)
    return sim, params.radius_m


class Team:
    """All robots of a mission, in fleets. ``kinds[i]`` is "quadrotor" or "ground"; ``sims[i]`` the robot's
    simulator; ``poses[i]`` its initial (position (3,), yaw)."""

    def __init__(self, ids, kinds, sims, poses, threads: int = 1):
        from swarmgnc.sim.fleet import (
            GROUND_ARRAYS, GROUND_TUPLES, QUAD_ARRAYS, QUAD_TUPLES, GroundFleet, QuadFleet, group_by_shape)

        self.ids = tuple(ids)
        self.kinds = list(kinds)
        self.n = len(self.ids)
        self.fleets = []  # (fleet, kind, robot indices)
        for kind, names, tuples in (("quadrotor", QUAD_ARRAYS, QUAD_TUPLES), ("ground", GROUND_ARRAYS, GROUND_TUPLES)):
            members = [i for i in range(self.n) if self.kinds[i] == kind]
            groups = group_by_shape([sims[i] for i in members], names, tuples)
            for g in groups:
                idx = np.array([members[j] for j in g], dtype=np.int64)
                if kind == "quadrotor":
                    fleet = QuadFleet([sims[i] for i in idx], threads=threads)
                else:
                    fleet = GroundFleet([sims[i] for i in idx], heights=[poses[i][0][2] for i in idx],
                                        poses=[(poses[i][0][0], poses[i][0][1], poses[i][1]) for i in idx],
                                        threads=threads)
                self.fleets.append((fleet, kind, idx))

        # the team's arrays, filled row by row by each fleet's kernels
        self._est = tuple(np.zeros((self.n, w)) for w in (3, 3, 4, 3))
        self._truth = tuple(np.zeros((self.n, w)) for w in (3, 3, 4))
        # per quadrotor fleet: its rotor count and each drone's c_q (the battery's load, rotor_shaft_power)
        self._torque_coeffs = {id(f): (f.sims[0].params.n_rotors, np.array([s.params.torque_coeff for s in f.sims]))
                               for f, kind, _ in self.fleets if kind == "quadrotor"}
        self._where = {}  # robot index → (fleet, row in the fleet)
        for fleet, _, rows in self.fleets:
            for j, i in enumerate(rows):
                self._where[int(i)] = (fleet, j)

    def estimates(self, t: float) -> StateEstimates:
        """Every robot's onboard estimate, as one batch message, with its armed / landed / crashed flags (the
        landed flag is the robot's LANDED latch)."""
        for fleet, _, rows in self.fleets:
            fleet.write_estimates(rows, *self._est)
        armed, landed, crashed = self._flags()
        ready, _ = self.nav_ready(t)
        return StateEstimates(self.ids, t, *self._est, armed=armed, landed=landed, crashed=crashed, nav_ready=ready)

    def _flags(self):
        """(armed, landed, crashed) (n,) bool arrays, numpy over each fleet (no Python per robot)."""
        from swarmgnc.sim.quad_loop import GROUND

        armed, landed, crashed = np.ones(self.n, bool), np.zeros(self.n, bool), np.zeros(self.n, bool)
        for fleet, kind, rows in self.fleets:
            if kind == "quadrotor":
                g = fleet.block["gnd"]
                armed[rows] = g[:, GROUND.armed] != 0.0
                landed[rows] = g[:, GROUND.landed] != 0.0
                crashed[rows] = g[:, GROUND.crashed] != 0.0
        return armed, landed, crashed

    def nav_ready(self, t: float):
        """(ready (n,) bool, ready_time (n,) s, NaN while not ready) in robot order: a robot on ``estimated`` state
        is ready when its navigation says so (``estimated_state.nav_ready_into``) and, a quadrotor, once its rotor
        commands are no longer held for the alignment (``navigation_align_s``); motion capture and truth: from
        t = 0."""
        from swarmgnc.sim import estimated_state as es
        from swarmgnc.sim.quad_loop import SOURCE_PARAMS, SRC_ESTIMATED

        ready, when = np.zeros(self.n, bool), np.full(self.n, np.nan)
        for fleet, kind, rows in self.fleets:
            b = fleet.block
            if kind == "quadrotor":
                estimated = b["src_kind"] == SRC_ESTIMATED
                es.nav_ready_into(estimated, self._nav_out(fleet, kind, rows), float(t), rows, ready, when)
                held = estimated & (float(t) < b["src_par"][:, SOURCE_PARAMS.align])
                ready[rows[held]] = False
                when[rows[held]] = np.nan
            else:
                es.nav_ready_into(fleet.estimated, self._nav_out(fleet, kind, rows), float(t), rows, ready, when)
        return ready, when

    def _nav_out(self, fleet, kind, rows):
        """The navigation outputs (EST layout) of a fleet's robots, stacked (where the onboard computers keep them)."""
        return fleet.block["est_arrays"][4] if kind == "quadrotor" else fleet.nav_out

    def set_armed(self, i: int, armed: bool) -> None:
        """Arm or disarm robot ``i`` (scenario order). Ground robots are always armed: disarming one is refused."""
        if not 0 <= int(i) < self.n:
            raise UserError(f"set_armed: no robot {i} (the team has {self.n})")
        if not robot_kinds.kind(self.kinds[int(i)]).flies:
            if not armed:
                raise UserError(f"{self.ids[int(i)]}: a {self.kinds[int(i)]} robot cannot be disarmed")
            return
        fleet, j = self._where[int(i)]
        fleet.set_armed(j, armed)

    def sim(self, i: int):
        """Robot ``i``'s simulator object (scenario order), bound to its fleet's rows: its parts' arrays are the
        ones the fleet's compiled loop reads."""
        fleet, j = self._where[int(i)]
        return fleet.sims[j]

    def status(self) -> dict:
        """(n,) arrays in robot order: ``armed``, ``landed``, ``crashed``, ``crash_time`` (NaN if none),
        ``below_ground_clamps``, ``recovering`` (attitude recovery active), ``recoveries``, ``loss_of_control``
        (episodes); ``crash_info``: robot id → crash record (``quad_loop.ground_crash_info``) for the crashed
        ones. Ground robots: armed, never landed or crashed."""
        out = {"armed": np.ones(self.n, bool), "landed": np.zeros(self.n, bool), "crashed": np.zeros(self.n, bool),
               "crash_time": np.full(self.n, np.nan), "below_ground_clamps": np.zeros(self.n, np.int64),
               "recovering": np.zeros(self.n, bool), "recoveries": np.zeros(self.n, np.int64),
               "loss_of_control": np.zeros(self.n, np.int64)}
        info = {}
        for fleet, kind, rows in self.fleets:
            if kind != "quadrotor":
                continue
            st = fleet.status()
            for key, arr in out.items():
                arr[rows] = st[key]
            for j, rec in enumerate(st["crash_info"]):
                if rec is not None:
                    info[self.ids[int(rows[j])]] = rec
        out["crash_info"] = info
        return out

    def status_at(self, t: float) -> dict:
        """``status()`` with ``nav_ready`` and ``nav_ready_time`` (the navigation's readiness needs the time)."""
        out = self.status()
        out["nav_ready"], out["nav_ready_time"] = self.nav_ready(t)
        return out

    def rotor_shaft_power(self) -> np.ndarray:
        """(n,) the rotors' shaft power Σ c_q Ω³ of each drone now (W; 0 for ground robots), from the plants'
        rotor speeds (the battery model's load)."""
        from swarmgnc.vehicles.battery import shaft_power

        out = np.zeros(self.n)
        for fleet, kind, rows in self.fleets:
            if kind == "quadrotor":
                n_rot, c_q = self._torque_coeffs[id(fleet)]
                out[rows] = shaft_power(fleet.block["x"][:, 13:13 + n_rot], 1.0) * c_q
        return out

    def truth(self):
        """True (p, v, q) arrays (n, 3/3/4) — for the record and the safety metrics only."""
        for fleet, _, rows in self.fleets:
            fleet.write_truth(rows, *self._truth)
        return tuple(a.copy() for a in self._truth)

    def allow_reverse(self) -> None:
        """Let the ground robots drive their references backwards (the safety layer's references may back away
        from a hazard; the paper's field alone keeps its forward-only commands)."""
        for fleet, kind, _ in self.fleets:
            if kind == "ground":
                fleet.allow_reverse = True

    def apply(self, refs: References) -> None:
        for fleet, _, rows in self.fleets:
            fleet.apply(rows, refs)

    def advance(self) -> None:
        for fleet, _, _ in self.fleets:
            fleet.advance()

    def compile(self, kinds) -> None:
        """Compile (or load from the cache) the fleet kernels of the robot kinds ``kinds`` without running them."""
        for fleet, kind, _ in self.fleets:
            if kind in kinds:
                fleet.compile()
