"""The registry of robot kinds: what each kind is built from, which controllers and state sources it accepts,
and what guidance must know of how it moves.

The scenario schema, the engine, guidance and the docs read this table instead of asking "is it a ground
robot?". A new vehicle kind is one ``register(RobotKind(...))``; a new controller for a kind is one entry in its
``controllers``. Classes and functions are named as ``"module:attribute"`` and imported when first used, so
reading the registry (``swarmgnc validate``) compiles nothing.
"""

from __future__ import annotations

import importlib
import math
from dataclasses import dataclass
from typing import Callable

from swarmgnc.core.errors import UserError


def _resolve(ref: str):
    module, _, path = ref.partition(":")
    obj = importlib.import_module(module)
    for attr in path.split("."):
        obj = getattr(obj, attr)
    return obj


@dataclass(frozen=True)
class Motion:
    """A robot's turning and speed limits, from its parameters, as guidance needs them."""

    min_speed_mps: float = 0.0  # slowest speed it can hold while moving (0: it can stop and turn in place)
    min_turn_radius_m: float = 0.0  # tightest turn (0: turns in place)
    max_turn_rate_radps: float = math.inf


@dataclass(frozen=True)
class Controller:
    """A controller a kind accepts: its gains class and the reference it wants from guidance."""

    gains: str  # "module:Class" of its gains dataclass
    smooth_reference: bool = False  # guidance drives it through the 4th-order reference model (it needs a jet)

    def gains_class(self):
        return _resolve(self.gains)


@dataclass(frozen=True)
class RobotKind:
    name: str
    summary: str
    planar: bool  # moves on the ground plane: no vertical command, its height is the ground's
    flies: bool  # leaves the ground: armed/landed states, take-off and landing, the ground barrier
    presets: str  # "module:DICT" of named parameter sets
    params: str  # "module:function(preset_name, **overrides) -> parameters", validating the overrides
    simulator: str  # "module:function(spec, position, yaw, world, seed, run) -> (sim, radius)"
    controllers: dict[str, Controller]
    default_controller: str
    state_sources: tuple[str, ...]
    default_control_hz: int
    motion: Callable[[object], Motion]  # of the robot's parameters
    takes_photos: bool = False  # can fly a survey's photo lanes

    def preset_names(self) -> list[str]:
        return sorted(_resolve(self.presets))

    def build_params(self, preset: str, overrides: dict):
        return _resolve(self.params)(preset, **overrides)

    def build_sim(self, spec, position, yaw, world, seed, run):
        """The robot's simulator (its compiled loop) and body radius, for a scenario entry."""
        return _resolve(self.simulator)(spec, position, yaw, world, seed, run)

    def controller(self, name: str) -> Controller:
        if name not in self.controllers:
            raise UserError(f"unknown controller {name!r} for a {self.name} (known: {', '.join(self.controllers)})")
        return self.controllers[name]


_KINDS: dict[str, RobotKind] = {}


def register(kind: RobotKind) -> RobotKind:
    if kind.default_controller not in kind.controllers:
        raise ValueError(f"{kind.name}: default controller {kind.default_controller!r} is not one of its own")
    _KINDS[kind.name] = kind
    return kind


def kind(name: str) -> RobotKind:
    if name not in _KINDS:
        raise UserError(f"unknown robot kind {name!r} (known: {', '.join(_KINDS)})")
    return _KINDS[name]


def names() -> tuple[str, ...]:
    return tuple(_KINDS)


def table() -> str:
    """The registry as a Markdown table (``swarmgnc kinds``; docs/scenarios.md holds a copy, checked by a test)."""
    rows = ["| kind | what | presets | controllers (first: default) | state sources | control rate |",
            "|---|---|---|---|---|---|"]
    for k in _KINDS.values():
        ctrls = [k.default_controller] + [c for c in k.controllers if c != k.default_controller]
        rows.append(f"| `{k.name}` | {k.summary} | {', '.join(k.preset_names())} | {', '.join(ctrls)} | "
                    f"{', '.join(k.state_sources)} | {k.default_control_hz} Hz |")
    return "\n".join(rows)


def _quadrotor_motion(params) -> Motion:
    return Motion()


def _ground_motion(params) -> Motion:
    return Motion(min_turn_radius_m=params.min_turn_radius_m(),
                  max_turn_rate_radps=params.omega_max_radps)


register(RobotKind(
    name="quadrotor",
    summary="6-DOF multirotor (X quadrotor, or N rotors as data; motor lag, rotor and body drag, the ground)",
    planar=False,
    flies=True,
    presets="swarmgnc.vehicles.quadrotor:PRESETS",
    params="swarmgnc.vehicles.quadrotor:QuadrotorParams.preset",
    simulator="swarmgnc.sim.agents:build_quadrotor",
    controllers={"bs": Controller("swarmgnc.control.backstepping:BacksteppingGains", smooth_reference=True),
                 "pid": Controller("swarmgnc.control.pid:PidGains"),
                 "se3": Controller("swarmgnc.control.geometric:Se3Gains", smooth_reference=True)},
    default_controller="bs",
    state_sources=("truth", "mocap", "estimated"),
    default_control_hz=500,
    motion=_quadrotor_motion,
    takes_photos=True,
))

register(RobotKind(
    name="ground",
    summary="wheeled ground robot, differential drive or car (wheel lag, slip, steering limits)",
    planar=True,
    flies=False,
    presets="swarmgnc.vehicles.ground_robot:PRESETS",
    params="swarmgnc.vehicles.ground_robot:preset",
    simulator="swarmgnc.sim.agents:build_ground_robot",
    controllers={"bs": Controller("swarmgnc.control.ugv_backstepping:BacksteppingUGVParams"),
                 "kanayama": Controller("swarmgnc.control.ugv_kanayama:KanayamaParams"),
                 "pid": Controller("swarmgnc.control.ugv_pid:PIDUGVParams")},
    default_controller="bs",
    state_sources=("truth", "mocap", "estimated"),
    default_control_hz=100,
    motion=_ground_motion,
))
