"""What a mission run produced, in memory: per-robot tracks, obstacles, photos, events and metrics.

The engine fills a ``RunRecord``; the outputs (``swarmgnc.io``: figures, report.html, log.mcap) read it.
While a run is going, the engine also streams to an optional *sink* with the methods of ``RunSink``, so
that an interrupted run still leaves a readable log of what it ran.

Frames and units: NED, SI, time in seconds since mission start; quaternions scalar-first body→world
(ground robots: a yaw-only quaternion).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from swarmgnc.comms.messages import Event


@dataclass
class RobotTrack:
    robot_id: str
    kind: str  # "quadrotor" | "ground"
    radius: float  # body radius for separation (m)
    t: np.ndarray  # (N,) s
    p: np.ndarray  # (N, 3) true position
    v: np.ndarray  # (N, 3) true velocity
    q: np.ndarray  # (N, 4) true attitude
    p_ref: np.ndarray  # (N, 3) the reference the controller tracked
    v_ref: np.ndarray  # (N, 3)
    p_est: np.ndarray  # (N, 3) onboard estimate
    repulsion: np.ndarray  # (N,) bool, potential-field repulsion active
    task: str = ""  # the task kind the robot ran


@dataclass
class ObstacleTrack:
    obstacle_id: str
    shape: str  # "circle" | "box" | "polygon"
    size: dict  # circle: {"radius"}; box: {"half_extents": (hx, hy)}; polygon: {"vertices": [(n, e), ...]}
    height: float  # vertical extent from the ground up (m); inf for a column
    t: np.ndarray  # (N,) s
    p: np.ndarray  # (N, 3) centre over time (constant rows for a static obstacle)


@dataclass
class Photo:
    t: float
    robot_id: str
    position: tuple  # NED (m) where it was taken
    footprint: np.ndarray  # (K, 2) polygon of the ground footprint, columns north, east (m)


@dataclass
class RunRecord:
    scenario: str
    seed: int
    description: str = ""
    robots: dict[str, RobotTrack] = field(default_factory=dict)
    obstacles: list[ObstacleTrack] = field(default_factory=list)
    photos: list[Photo] = field(default_factory=list)
    events: list[Event] = field(default_factory=list)
    separation_t: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (N,) s
    min_separation: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (N,) m, clearance of the closest pair
    survey_areas: list[np.ndarray] = field(default_factory=list)  # (K, 2) polygons north, east (m)
    planned_routes: dict[str, np.ndarray] = field(default_factory=dict)  # robot → (K, 3) waypoints
    metrics: dict = field(default_factory=dict)  # the metrics.json payload
    completed: bool = False
    interrupted: bool = False


class RunSink:
    """What the engine calls while running (all optional to override); ``io.mcap_log.McapSink`` writes MCAP."""

    def start(self, scenario: str, seed: int, robots: dict[str, str], obstacles: list[dict]) -> None:
        """``robots``: id → kind; ``obstacles``: dicts with id, shape, size, height."""

    def write_states(self, t: float, states: dict[str, dict]) -> None:
        """Per robot id: {"p", "v", "q", "p_ref", "v_ref", "p_est"} arrays at time t."""

    def write_obstacles(self, t: float, positions: dict[str, np.ndarray]) -> None:
        """Obstacle id → centre (3,) at time t."""

    def write_event(self, event: Event) -> None:
        pass

    def finish(self) -> None:
        pass
