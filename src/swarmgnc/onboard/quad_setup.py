"""One quadrotor's onboard arrays and parts, set up from its config and placed where the config places it.

``QuadSetup(config)`` is what the simulator's ``sim.quad_loop.QuadSim`` (which adds the plant, the wind and the
sensors on top) and a robot's ``onboard.quadrotor.QuadOnboard`` both start from, so that the two fly the very
same parts from the very same initial values. The placement: the config's initial state, else hovering at its
path's start (or 1 m above the origin); a drone placed within ``ON_GROUND_TOL`` of the ground rests level on
it (``vehicles.quad_ground.freeze_level``), landed, disarmed unless the config arms it.

The registries ``CONTROLLERS`` and ``SOURCES`` name the controllers and state sources a ``QuadSimConfig`` can
choose (``SOURCES``: a name → its code and the builder of its state source part on a setup's arrays).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from swarmgnc.control import backstepping as bs
from swarmgnc.control import geometric as geo
from swarmgnc.control import pid
from swarmgnc.control.mixer import SAT, Allocator
from swarmgnc.core.errors import UserError
from swarmgnc.guidance.reference_model import TrajectoryReference
from swarmgnc.navigation import estimated_source as es
from swarmgnc.navigation.mocap_fusion import MOCAP_SAMPLES, SOURCE, MocapSource
from swarmgnc.navigation.truth_source import TruthSource
from swarmgnc.onboard.quadrotor import QuadOnboardParts, new_work
from swarmgnc.sensors.mocap import MocapParams
from swarmgnc.vehicles.quad_ground import GROUND, ON_GROUND_TOL, freeze_level, new_ground_state
from swarmgnc.vehicles.quadrotor import GRAVITY, QuadrotorParams, hover_state
from swarmgnc.vehicles.wind import WindParams

# the state source and reference kinds, for the Python side (the loop's parts are chosen by class)
SRC_TRUTH = 0
SRC_MOCAP = 1
SRC_ESTIMATED = 2
REF_PATH = 0
REF_TRAJECTORY = 1


def _truth_source(setup):
    return TruthSource(setup.x)


def _mocap_source(setup):
    return MocapSource(setup.src, setup.src_par, setup.mocap_samples, setup.src_rot, setup.src_vec)


def _estimated_source(setup):
    return es.EstimatedSource(setup.est_prm, setup.est_st, setup.est_hist, setup.est_out, setup.src_par,
                              setup.est_flags)


# the registries: a name in a scenario → (its code, its state source part's builder) / its controller's builder
SOURCES = {"truth": (SRC_TRUTH, _truth_source), "mocap": (SRC_MOCAP, _mocap_source),
           "estimated": (SRC_ESTIMATED, _estimated_source)}
CONTROLLERS = {"bs": bs.quad_controller, "pid": pid.quad_controller, "se3": geo.quad_controller}


@dataclass
class QuadSimConfig:
    """Everything one quadrotor needs: the vehicle and its onboard GNC (what ``QuadOnboard`` flies), and for
    the simulator its wind, ground and random streams. Rates in Hz must divide ``physics_hz``."""

    preset: str = "aero"
    overrides: dict = field(default_factory=dict)  # QuadrotorParams fields to change
    controller: str = "bs"  # "bs" | "pid" | "se3"
    bs_gains: "bs.BacksteppingGains | None" = None
    bs_estimator: bool = True  # the disturbance-force estimator (k_d > 0)
    bs_drag_feedforward: bool = True  # feed the preset's rotor drag at the reference velocity forward (BS, SE(3))
    pid_gains: "pid.PidGains | None" = None
    pid_acceleration_ff: bool = True
    se3_gains: "geo.Se3Gains | None" = None
    path: object = None  # a guidance.paths.Path; None = trajectory mode driven by set_acceleration_command
    speed: float = 1.0  # v_ref along the path (m/s)
    speed_ramp_s: float = 2.0  # v_ref ramps from 0 over this time
    yaw: float = 0.0  # constant heading reference (rad)
    yaw_mode: str = "constant"  # "constant" | "heading" (of the path / reference velocity)
    initial_state: object = None  # (13 + N)-state; default: hovering at the path's start (or the origin, 1 m up)
    state_source: str = "mocap"
    mocap: MocapParams = field(default_factory=MocapParams)
    mocap_filter_bandwidth: float = 4.0  # ω_c of the mocap source's complementary filter (rad/s)
    gyro_noise: float = 0.003  # per-sample gyro noise of the mocap source (rad/s)
    accel_noise: float = 0.03  # per-sample accelerometer noise of the mocap source (m/s²)
    navigation: "es.QuadEstimatorConfig | None" = None  # sensors and filters of the `estimated` source
    navigation_align_s: float = 3.0  # `estimated`: rotor commands held (hover) this long while navigation aligns
    wind: WindParams = field(default_factory=WindParams)
    reference_model_omega: float = 8.0  # ω_f of the trajectory-mode reference model (rad/s)
    physics_hz: int = 1000
    control_hz: int = 500
    guidance_hz: int = 50
    log_hz: int = 100
    seed: int = 0
    name: str = "quad"
    ground_z: "float | None" = 0.0  # NED height of the flat ground (m); a drone built on it starts landed and
    # disarmed. None: no ground at all (controller-only studies; nothing stops a fall)
    armed: "bool | None" = None  # None: armed when built in the air, disarmed when built on the ground

    def validate(self) -> None:
        if self.controller not in CONTROLLERS:
            raise UserError(f"controller: unknown controller {self.controller!r} (known: {', '.join(CONTROLLERS)})")
        if self.state_source not in SOURCES:
            raise UserError(f"state_source: unknown source {self.state_source!r} (known: {', '.join(SOURCES)})")
        for key in ("physics_hz", "control_hz", "guidance_hz", "log_hz"):
            value = getattr(self, key)
            if not isinstance(value, (int, np.integer)) or value <= 0:
                raise UserError(f"{key}: must be a positive integer, got {value!r}")
            if self.physics_hz % value:
                raise UserError(f"{key}: {value} Hz does not divide the physics rate of {self.physics_hz} Hz")
        if not self.speed > 0:
            raise UserError(f"speed: must be positive, got {self.speed}")
        if self.speed_ramp_s < 0:
            raise UserError(f"speed_ramp_s: must be >= 0, got {self.speed_ramp_s}")
        if self.ground_z is not None and (not isinstance(self.ground_z, (int, float, np.integer, np.floating))
                                          or isinstance(self.ground_z, bool) or not math.isfinite(self.ground_z)):
            raise UserError(f"ground_z: must be a finite number or None (no ground), got {self.ground_z!r}")


class QuadSetup:
    """One quadrotor's onboard arrays set up from ``config`` (validated), placed where it places the vehicle,
    and its onboard parts on them (``onboard``: a ``QuadOnboardParts``). ``x`` is the placed state (p, v, q, ω
    and the rotor speeds); the simulator steps it as its plant's state."""

    def __init__(self, config: QuadSimConfig):
        config.validate()
        self.config = c = config
        self.params = QuadrotorParams.preset(c.preset, **c.overrides)
        self.P = self.params.to_array()
        self.A = self.params.allocator_array()
        self.dt = 1.0 / c.physics_hz
        self.ctrl_every = c.physics_hz // c.control_hz
        self.omega_cmd = np.zeros(self.params.n_rotors)
        self.wrench = np.zeros(4)
        self.sat_flags = np.zeros(SAT.size)
        self.ref_jet = np.zeros((5, 3))
        self.yaw_ref = np.array([c.yaw, 0.0, 0.0])
        # reference
        self.ref_kind = REF_PATH if c.path is not None else REF_TRAJECTORY
        self.path_table = c.path.to_array() if c.path is not None else np.zeros(8)
        t0 = c.navigation_align_s if c.state_source == "estimated" else 0.0
        self.settings = bs.path_settings(c.speed, c.speed_ramp_s, t0, c.yaw_mode, c.yaw)
        self.a_cmd = np.zeros(3)
        self.refm_par = np.array([c.reference_model_omega, 1.0])
        self._place()
        self.omega_cmd[:] = self.x[13:]
        self.refm_state = np.zeros((4, 3))
        self.refm_state[0] = self.x[0:3]
        self.refm_state[1] = self.x[3:6]
        # controller
        gains = c.bs_gains or bs.BacksteppingGains()
        drag = gains.drag
        if c.bs_drag_feedforward and not any(drag):
            drag = self.params.rotor_drag  # the controller's nominal model knows the rotor drag
        gains = replace(gains, t_min=self.params.min_thrust, t_max=self.params.max_thrust,
                        k_d=gains.k_d if c.bs_estimator else 0.0, drag=drag if c.bs_drag_feedforward else (0.0,) * 3)
        self.bs_gains = gains.to_array()
        # the controller state also carries the path parameter's chain, used by either controller
        self.bs_state = bs.init_controller_state(self.path_table if c.path is not None else None, self.x[0:3], c.yaw)
        self.ctrl_kind = c.controller
        # state source
        self.src_kind = SOURCES[c.state_source][0]
        self.src = np.zeros(SOURCE.size)
        self.src_rot = np.zeros((3, 3))
        self.src_vec = np.zeros(3)
        self.mocap_samples = np.zeros(MOCAP_SAMPLES.size)
        align = c.navigation_align_s if self.src_kind == SRC_ESTIMATED else 0.0
        self.src_par = np.array([c.mocap_filter_bandwidth, c.gyro_noise, c.accel_noise, align])
        self.est_flags = np.zeros(es.EST_FLAGS.size)
        if self.src_kind == SRC_ESTIMATED:
            # the estimate is the placement before the first step; resting on the ground, its height is the ground's
            est = self._navigation(c.navigation or es.QuadEstimatorConfig(), initial_position=self.x[0:3],
                                   initial_yaw=es.att.yaw_of_quat(self.x[6:10]))
            est.landed = bool(self.gnd[GROUND.landed])
            self.est_prm, self.est_st, self.est_hist, self.est_out = est.prm, est.st, est.hist, est.out
            self.estimator = est
        else:
            self.est_prm, self.est_st, self.est_hist = np.zeros(1), np.zeros(1), np.zeros((1, 1))
            self.est_out = np.zeros(es.EST.size)
            self.estimator = None
        self.work = new_work()
        self.rot = np.zeros((3, 3, 3))
        self.path_jet = np.zeros((5, 3))
        self.onboard = self._onboard_parts()

    def _place(self) -> None:
        """``x`` and the ground status ``gnd`` where the config places the vehicle (module docstring)."""
        c = self.config
        n_state = 13 + self.params.n_rotors
        if c.initial_state is not None:
            self.x = np.array(c.initial_state, dtype=float)
            if self.x.shape != (n_state,):
                raise UserError(f"initial_state: needs {n_state} numbers, got shape {self.x.shape}")
        elif c.path is not None:
            g0 = c.path.gamma_range[0]
            self.x = hover_state(c.path.jet(g0)[0], c.yaw, self.params)
        else:
            self.x = hover_state((0.0, 0.0, -1.0), c.yaw, self.params)
        gz = math.inf if c.ground_z is None else float(c.ground_z)  # (inf: never near it)
        on_ground = bool(self.x[2] >= gz - ON_GROUND_TOL)
        armed = (not on_ground) if c.armed is None else bool(c.armed)
        self.gnd = new_ground_state(gz, armed=armed, landed=on_ground, arm_length=self.params.arm_length)
        if on_ground:
            # built on the ground: resting level on it, rotors still unless armed (then at hover speed)
            self.x[3:6] = 0.0
            self.x[10:13] = 0.0
            freeze_level(self.x, self.gnd, np.array([0.0, 0.0, -GRAVITY]), True)
            if not armed:
                self.x[13:] = 0.0

    def _navigation(self, config: es.QuadEstimatorConfig, initial_position, initial_yaw):
        """The ``estimated`` source's navigation arrays (the simulator's adds its sensors' regions)."""
        return es.QuadNavigation(config, self.config.physics_hz, initial_position=initial_position,
                                 initial_yaw=initial_yaw)

    def _onboard_parts(self) -> QuadOnboardParts:
        c = self.config
        controller = CONTROLLERS[c.controller](c, self.params, self.bs_gains, self.bs_state)
        source = SOURCES[c.state_source][1](self)
        if self.ref_kind == REF_PATH:
            reference = bs.PathReference(self.path_table, self.settings, self.yaw_ref, self.ref_jet, self.path_jet,
                                         self.bs_gains, self.bs_state)
        else:
            reference = TrajectoryReference(self.refm_state, self.a_cmd, self.refm_par, self.yaw_ref, self.settings,
                                            self.ref_jet)
        return QuadOnboardParts(source, reference, controller,
                                Allocator(self.A, self.wrench, self.omega_cmd, self.sat_flags), self.P, self.gnd,
                                self.work, self.rot)
