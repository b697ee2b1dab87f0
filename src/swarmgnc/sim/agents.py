"""Robots as the mission engine sees them: each wraps its kind's compiled fast loop and offers the same
four operations — report a ``StateEstimate``, take a ``Reference``, advance one guidance period, and
tell its true state (for the record and collision checks only; guidance never reads it).
"""

from __future__ import annotations

import math

import numpy as np

from swarmgnc.comms.messages import Reference, StateEstimate
from swarmgnc.core.errors import UserError
from swarmgnc.sensors.mocap import MocapParams


def _mocap(spec) -> MocapParams:
    m = spec.mocap
    return MocapParams(rate_hz=m.rate_hz, position_sigma_m=m.position_sigma_m,
                       attitude_sigma_deg=m.attitude_sigma_deg, latency_s=m.latency_s)


class QuadAgent:
    kind = "quadrotor"

    def __init__(self, spec, position, yaw, wind, seed, physics_hz, guidance_hz, log_hz):
        from swarmgnc.control.backstepping import BacksteppingGains
        from swarmgnc.control.pid import PidGains
        from swarmgnc.sim.quad_loop import QuadSim, QuadSimConfig
        from swarmgnc.vehicles.quadrotor import hover_state

        self.id = spec.id
        params = spec.vehicle_params()
        self.radius = params.radius
        gains = dict(spec.gains)
        try:
            bs_gains = BacksteppingGains(**gains) if spec.controller == "bs" else None
            pid_gains = PidGains(**gains) if spec.controller == "pid" else None
        except TypeError as exc:
            raise UserError(f"robots.{spec.id}.gains: {exc}") from None
        except UserError as exc:
            raise UserError(f"robots.{spec.id}.gains: {exc}") from None
        cfg = QuadSimConfig(
            preset=spec.preset, overrides=dict(spec.overrides), controller=spec.controller, bs_gains=bs_gains,
            pid_gains=pid_gains, path=None, yaw=yaw, initial_state=hover_state(position, yaw, params),
            state_source=spec.state_source, mocap=_mocap(spec), wind=wind, physics_hz=physics_hz,
            control_hz=spec.control_hz or 500, guidance_hz=guidance_hz, log_hz=log_hz, seed=seed, name=spec.id)
        self.sim = QuadSim(cfg)

    def estimate(self, t: float) -> StateEstimate:
        p, v, q, w = self.sim.estimate()
        return StateEstimate(self.id, t, tuple(p), tuple(v), tuple(q), tuple(w))

    def truth(self):
        x = self.sim.x
        return x[0:3].copy(), x[3:6].copy(), x[6:10].copy()

    def apply(self, ref: Reference) -> None:
        # the same acceleration command that drives guidance's own reference model, plus a correction
        # toward guidance's reference (for its resets): the onboard model then replicates guidance's
        self.sim.set_reference(ref.position, ref.velocity, ref.acceleration_command)

    def advance(self) -> None:
        self.sim.advance()


class _Hold:
    """A reference that keeps a pose (what a ground robot tracks before its first guidance reference)."""

    def __init__(self, x, y, psi):
        self.row = np.array([x, y, psi, 0.0, 0.0])

    def sample(self, t):
        return np.tile(self.row, (np.size(t), 1))


class GroundAgent:
    kind = "ground"

    def __init__(self, spec, position, yaw, seed, physics_hz, guidance_hz):
        from swarmgnc.sim.ground_loop import L_NCOL, GroundRobotSim, make_controller_params

        self.id = spec.id
        params = spec.vehicle_params()
        self.radius = params.radius_m
        try:
            ctrl = make_controller_params(spec.controller, params, **dict(spec.gains))
        except TypeError as exc:
            raise UserError(f"robots.{spec.id}.gains: {exc}") from None
        control_hz = spec.control_hz or 100
        self.sim = GroundRobotSim(params, ctrl, reference=_Hold(position[0], position[1], yaw),
                                  pose0=(position[0], position[1], yaw), physics_hz=physics_hz,
                                  control_hz=control_hz, guidance_hz=guidance_hz, log_hz=control_hz,
                                  state_source=spec.state_source, mocap=_mocap(spec), seed=seed, name=spec.id)
        self.n_steps = self.sim.guidance_div
        self.ticks = self.n_steps // self.sim.ctrl_div + 1
        self.refs = np.tile(np.array([position[0], position[1], yaw, 0.0, 0.0]), (self.ticks, 1))
        self.log = np.full((self.ticks + 1, L_NCOL), np.nan)
        self.est = np.array([position[0], position[1], yaw, 0.0])
        self.z = float(position[2]) if len(position) > 2 else 0.0

    def estimate(self, t: float) -> StateEstimate:
        from swarmgnc.control.ugv_kanayama import OUT_V

        x, y, psi, w = self.est
        speed = self.sim.cmd[OUT_V]  # the commanded speed, which the robot knows (no truth is read)
        q = (math.cos(0.5 * psi), 0.0, 0.0, math.sin(0.5 * psi))  # yaw only
        return StateEstimate(self.id, t, (x, y, self.z), (speed * math.cos(psi), speed * math.sin(psi), 0.0),
                             tuple(q), (0.0, 0.0, w))

    def truth(self):
        from swarmgnc.vehicles.ground_robot import S_PSI, S_V, S_X, S_Y

        s = self.sim.state
        p = np.array([s[S_X], s[S_Y], self.z])
        v = np.array([s[S_V] * math.cos(s[S_PSI]), s[S_V] * math.sin(s[S_PSI]), 0.0])
        return p, v, np.array([math.cos(0.5 * s[S_PSI]), 0.0, 0.0, math.sin(0.5 * s[S_PSI])])

    def apply(self, ref: Reference) -> None:
        """Per controller tick of the next period: the reference point moving at (v_d, ω_d) from p_r."""
        dt_c = self.sim.dt * self.sim.ctrl_div
        v_d = math.hypot(ref.velocity[0], ref.velocity[1])
        w_d = ref.yaw_rate
        k = np.arange(self.ticks)
        psi = ref.yaw + w_d * dt_c * k
        if abs(w_d) > 1e-9:
            x = ref.position[0] + v_d / w_d * (np.sin(psi) - math.sin(ref.yaw))
            y = ref.position[1] - v_d / w_d * (np.cos(psi) - math.cos(ref.yaw))
        else:
            x = ref.position[0] + v_d * math.cos(ref.yaw) * dt_c * k
            y = ref.position[1] + v_d * math.sin(ref.yaw) * dt_c * k
        self.refs[:, 0] = x
        self.refs[:, 1] = y
        self.refs[:, 2] = np.arctan2(np.sin(psi), np.cos(psi))
        self.refs[:, 3] = v_d
        self.refs[:, 4] = w_d

    def advance(self) -> None:
        from swarmgnc.sim.ground_loop import L_PSIE, L_WE, L_XE, L_YE, SOURCES, ground_run_period

        s = self.sim
        k0 = s.step_index
        n_log = ground_run_period(k0, self.n_steps, s.dt, s.state, s.plant, s.slip_stream, s.ctrl_kind, s.gains,
                                  s.mem, s.ctrl_div, self.refs, SOURCES[s.state_source], s.mocap_params,
                                  s.mocap_buf, s.mocap_stream, s.est, s.cmd, s.log_div, self.log, 0, *s.nav_arrays)
        s.step_index = k0 + self.n_steps
        if n_log > 0:
            row = self.log[n_log - 1]
            if np.isfinite(row[L_XE]):
                self.est[:] = (row[L_XE], row[L_YE], row[L_PSIE], row[L_WE])
