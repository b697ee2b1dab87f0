"""The messages that cross the guidance ↔ robot boundary (DESIGN "Messages").

Small frozen dataclasses of plain floats and tuples, so that a networked bus (Zenoh, later) can serialise
exactly these. Nothing else is shared between guidance and a robot. Frames and units: NED, SI, quaternions
Hamilton scalar-first body→world, time in seconds since mission start.
"""

from __future__ import annotations

from dataclasses import dataclass, field

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


@dataclass(frozen=True)
class StateEstimate:
    """What a robot reports about itself: its onboard estimate (never the simulator's truth)."""

    robot_id: str
    t: float
    position: Vec3
    velocity: Vec3
    attitude: Quat
    rates: Vec3 = (0.0, 0.0, 0.0)
    healthy: bool = True  # navigation healthy (e.g. no GNSS dropout beyond its limit)
    degraded: bool = False  # dead reckoning / reduced accuracy


@dataclass(frozen=True)
class Reference:
    """What guidance asks of a robot for the next guidance period.

    ``acceleration_command`` drives the robot's onboard reference model (trajectory mode); position,
    velocity and acceleration are the guidance's virtual reference point (p_r, v_r, a_r) at ``t``, used by
    controllers that take a setpoint and for logging. Ground robots use the horizontal components and
    ``yaw`` / ``yaw_rate`` (heading of the reference velocity).
    """

    robot_id: str
    t: float
    position: Vec3
    velocity: Vec3
    acceleration: Vec3
    acceleration_command: Vec3
    yaw: float = 0.0
    yaw_rate: float = 0.0
    hold: bool = False  # stop and hold position


@dataclass(frozen=True)
class Event:
    """Something that happened: a photo, a waypoint reached, repulsion active, a collision, a fault."""

    t: float
    robot_id: str
    kind: str
    data: dict = field(default_factory=dict)
