"""What a drone must provide to be served as a MAVLink vehicle (the `Vehicle` interface).

The endpoint speaks the protocol; a `Vehicle` flies. Positions are world NED (m) from the home point and
LLA (deg, deg, m AMSL); the attitude is a Hamilton scalar-first quaternion body(FRD)→world(NED).
"""
from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Protocol, Sequence

import numpy as np

from swarmgnc.mavlink.modes import Mode


class LandedState(enum.IntEnum):
    """MAV_LANDED_STATE."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class MissionState(enum.IntEnum):
    """MISSION_STATE (MISSION_CURRENT.mission_state)."""

    UNKNOWN = 0
    NO_MISSION = 1
    NOT_STARTED = 2
    ACTIVE = 3
    PAUSED = 4
    COMPLETE = 5


@dataclass
class VehicleState:
    position_ned: np.ndarray          # m, from home
    velocity_ned: np.ndarray          # m/s
    lla: tuple[float, float, float]   # deg, deg, m AMSL
    home_lla: tuple[float, float, float]
    quaternion: np.ndarray            # w, x, y, z body→world
    rates_frd: np.ndarray             # rad/s
    armed: bool
    landed: LandedState
    mode: Mode
    battery_voltage: float            # V
    battery_current: float            # A
    battery_remaining: float          # 0..1
    battery_consumed_mah: float = 0.0
    mission_seq: int = 0              # the item the vehicle flies to (or would start from)
    mission_state: MissionState = MissionState.NO_MISSION
    failsafe: bool = False


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT as stored: x, y in deg·1e7 for global frames, z in m in `frame`."""

    seq: int
    frame: int
    command: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    autocontinue: int = 1
    current: int = 0
    mission_type: int = 0


@dataclass(frozen=True)
class Setpoint:
    """An offboard setpoint in local NED; None = ignored by the type mask."""

    position: np.ndarray | None = None
    velocity: np.ndarray | None = None
    acceleration: np.ndarray | None = None
    yaw: float | None = None
    yaw_rate: float | None = None


@dataclass(frozen=True)
class Param:
    name: str
    value: float
    mav_type: int  # MAV_PARAM_TYPE: 6 INT32, 9 REAL32 (the two PX4 uses)


@dataclass
class VehicleEvent:
    """Something the vehicle reports once: an item reached, or a line of text for STATUSTEXT."""

    kind: str                       # "reached" or "text"
    seq: int = -1
    text: str = ""
    severity: int = 6               # MAV_SEVERITY, 6 INFO


class Vehicle(Protocol):
    """A simulated (or bound) drone. Commands return True when taken, False when refused."""

    def state(self) -> VehicleState: ...
    def events(self) -> list[VehicleEvent]: ...          # drained by the endpoint each poll

    def arm(self, force: bool = False) -> bool: ...
    def disarm(self, force: bool = False) -> bool: ...
    def takeoff(self, alt_amsl: float) -> bool: ...
    def land(self) -> bool: ...
    def return_to_launch(self) -> bool: ...
    def hold(self) -> bool: ...
    def reposition(self, lat: float, lon: float, alt_amsl: float, speed: float | None) -> bool: ...
    def set_speed(self, speed: float) -> bool: ...

    def set_mission(self, items: Sequence[MissionItem]) -> None: ...
    def start_mission(self, seq: int | None = None) -> bool: ...
    def set_mission_current(self, seq: int) -> bool: ...

    def start_offboard(self) -> bool: ...
    def offboard_setpoint(self, sp: Setpoint) -> None: ...

    def parameters(self) -> list[Param]: ...
    def set_parameter(self, name: str, value: float) -> bool: ...


@dataclass
class ParamTable:
    """An ordered name→Param store a Vehicle can keep its gains in."""

    params: dict[str, Param] = field(default_factory=dict)

    def add(self, name: str, value: float, mav_type: int = 9) -> None:
        if len(name) > 16:
            raise ValueError(f"parameter name {name!r} is longer than 16 characters")
        self.params[name] = Param(name, float(value), mav_type)

    def get(self, name: str) -> float:
        return self.params[name].value

    def set(self, name: str, value: float) -> bool:
        p = self.params.get(name)
        if p is None or not np.isfinite(value):
            return False
        self.params[name] = Param(name, float(int(value)) if p.mav_type != 9 else float(np.float32(value)), p.mav_type)
        return True
