"""The scenario file: a pydantic schema for worlds, robots, tasks and the run (DESIGN "Scenarios").

Positions are NED metres about the scenario's origin (``[north, east, down]``; a ground robot's down is
ignored) unless given in latitude/longitude, in fields whose names end in ``_lla``
(``[lat_deg, lon_deg, alt_m]``) or ``_ll`` (``[lat_deg, lon_deg]``); those are converted once, at load time,
about ``world.origin`` with pymap3d. Angles in fields ending in ``_deg`` are degrees. Unknown keys are
errors (a typo is never silently ignored).

``load_scenario(path_or_name)`` returns a validated ``Scenario`` or raises ``UserError`` naming the field's
path and the reason.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Annotated, Literal, Union

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from swarmgnc import robot_kinds
from swarmgnc.core.errors import UserError

SCENARIO_DIR = Path(__file__).resolve().parent.parent / "scenarios"

Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]


class Strict(BaseModel):
    # NaN and ±inf are errors in every number (a NaN position would fly the robot nowhere, an infinite duration
    # never end); the few fields where inf means "none" say so
    model_config = ConfigDict(extra="forbid", frozen=False, allow_inf_nan=False)


def _finite(values, name):
    arr = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite numbers")
    return values


# ---------------------------------------------------------------------------------------------- world


class Origin(Strict):
    lat_deg: float = Field(ge=-90, le=90)
    lon_deg: float = Field(ge=-180, le=180)
    alt_m: float = 0.0


class MovingPath(Strict):
    """An obstacle moving along waypoints at a constant speed (looping or back and forth)."""

    waypoints: list[Vec3] | None = None
    waypoints_ll: list[Vec2] | None = None
    speed: float = Field(gt=0)
    mode: Literal["loop", "back_and_forth", "once"] = "loop"
    start_s: float = Field(default=0.0, ge=0)

    @model_validator(mode="after")
    def _one_kind(self):
        if (self.waypoints is None) == (self.waypoints_ll is None):
            raise ValueError("give exactly one of waypoints or waypoints_ll")
        n = len(self.waypoints if self.waypoints is not None else self.waypoints_ll)
        if n < 2:
            raise ValueError("a moving path needs at least 2 waypoints")
        return self


class Obstacle(Strict):
    id: str
    shape: Literal["circle", "box", "polygon"] = "circle"
    position: Vec3 | None = None  # centre (circle, box)
    position_ll: Vec2 | None = None
    radius: float | None = Field(default=None, gt=0)  # circle (a vertical cylinder)
    size: Vec2 | None = None  # box: (length north, width east) in m
    yaw_deg: float = 0.0  # box
    vertices: list[Vec2] | None = None  # polygon, (north, east)
    vertices_ll: list[Vec2] | None = None
    height: float = Field(default=math.inf, gt=0, allow_inf_nan=True)  # from the ground up (m); inf = a column
    path: MovingPath | None = None  # moving obstacle

    @model_validator(mode="after")
    def _geometry(self):
        if self.shape == "circle":
            if self.radius is None:
                raise ValueError("a circle needs a radius")
        if self.shape == "box" and (self.size is None or min(self.size) <= 0):
            raise ValueError("a box needs a positive size [length, width]")
        if self.shape in ("circle", "box") and self.position is None and self.position_ll is None \
                and self.path is None:
            raise ValueError("needs a position (or a path)")
        if self.shape == "polygon":
            verts = self.vertices if self.vertices is not None else self.vertices_ll
            if not verts or len(verts) < 3:
                raise ValueError("a polygon needs at least 3 vertices")
        return self


class FanSpec(Strict):
    position: Vec3
    direction: Vec3 = (0.0, 1.0, 0.0)
    speed: float = Field(default=5.0, ge=0)
    diameter: float = Field(default=0.5, gt=0)
    width: float = Field(default=0.25, gt=0)


class WindSpec(Strict):
    mean: Vec3 = (0.0, 0.0, 0.0)
    gust_model: Literal["none", "gauss_markov", "dryden"] = "none"
    gust_sigma: Vec3 = (0.0, 0.0, 0.0)
    gust_scale: Vec3 = (2.0, 2.0, 2.0)
    fans: list[FanSpec] = []


class World(Strict):
    origin: Origin | None = None
    obstacles: list[Obstacle] = []
    wind: WindSpec = WindSpec()
    # every world has a ground: NED z of the (flat) terrain, metres (0 = the origin's altitude)
    ground_z_m: float = 0.0


# ---------------------------------------------------------------------------------------------- robots


class InitialPose(Strict):
    position: Vec3 | None = None
    position_lla: Vec3 | None = None
    position_ll: Vec2 | None = None  # ground robots / drones on the ground
    yaw_deg: float = 0.0

    @model_validator(mode="after")
    def _one(self):
        given = [x for x in (self.position, self.position_lla, self.position_ll) if x is not None]
        if len(given) != 1:
            raise ValueError("give exactly one of position, position_lla or position_ll")
        return self


class MocapSpec(Strict):
    rate_hz: float = Field(default=120.0, gt=0)
    position_sigma_m: float = Field(default=1e-3, ge=0)
    attitude_sigma_deg: float = Field(default=0.2, ge=0)
    latency_s: float = Field(default=0.01, ge=0)


class RobotLink(Strict):
    """An external MAVLink vehicle the robot is bound to (companion mode, docs/mavlink.md): ``mavlink`` is its
    URL (``comms.mavlink_url``); no HEARTBEAT for ``heartbeat_timeout_s`` wall seconds loses the link."""

    mavlink: str
    heartbeat_timeout_s: float = Field(default=3.0, gt=0)

    @field_validator("mavlink")
    @classmethod
    def _url(cls, v):
        from swarmgnc.comms.mavlink_url import parse

        parse(v)
        return v


class Robot(Strict):
    id: str
    kind: str  # a registered robot kind (swarmgnc.robot_kinds): quadrotor | ground
    preset: str
    overrides: dict[str, object] = {}
    initial: InitialPose
    controller: str = "bs"  # one of the kind's controllers (swarmgnc.robot_kinds)
    gains: dict[str, object] = {}
    state_source: Literal["truth", "mocap", "estimated"] = "mocap"
    mocap: MocapSpec = MocapSpec()
    control_hz: int = Field(default=0, ge=0)  # 0 = the kind's default (robot_kinds: quadrotor 500, ground 100)
    guidance: dict[str, object] = {}  # potential-field parameter overrides (guidance.potential_field)
    link: RobotLink | None = None  # bound to an external MAVLink vehicle (companion mode)

    @field_validator("id")
    @classmethod
    def _id(cls, v):
        if not v or not v.replace("_", "").replace("-", "").isalnum():
            raise ValueError("ids are letters, digits, '_' and '-'")
        return v

    @field_validator("kind")
    @classmethod
    def _kind(cls, v):
        if v not in robot_kinds.names():
            raise ValueError(f"unknown robot kind {v!r} (known: {', '.join(robot_kinds.names())})")
        return v

    @property
    def kind_info(self):
        return robot_kinds.kind(self.kind)

    @model_validator(mode="after")
    def _preset_and_controller(self):
        info = self.kind_info
        presets = info.preset_names()
        if self.preset not in presets:
            raise ValueError(f"unknown preset {self.preset!r} for a {self.kind} (known: {', '.join(presets)})")
        if self.controller not in info.controllers:
            raise ValueError(f"unknown controller {self.controller!r} for a {self.kind} "
                             f"(known: {', '.join(info.controllers)})")
        if self.state_source not in info.state_sources:
            raise ValueError(f"state_source {self.state_source!r} is not available on a {self.kind} "
                             f"(known: {', '.join(info.state_sources)})")
        if self.link is not None and not info.flies:
            raise ValueError(f"link: only a drone can be bound to a MAVLink vehicle, not a {self.kind}")
        try:
            self.vehicle_params()
        except UserError as exc:
            raise ValueError(f"overrides: {exc}") from None
        except TypeError as exc:
            raise ValueError(f"overrides: {exc}") from None
        return self

    def unknown_parameter(self) -> str | None:
        """The reason the first key of gains or guidance that its class lacks is wrong, or None."""
        for name, given, class_of in (("gains", self.gains, self._gains_class),
                                      ("guidance", self.guidance, _guidance_class)):
            if given:  # the classes are imported only when there is something to check
                known = {f.name for f in dataclasses.fields(class_of())}
                unknown = sorted(set(given) - known)
                if unknown:
                    return f"{name}: unknown parameter {unknown[0]!r} (known: {', '.join(sorted(known))})"
        return None

    def _gains_class(self):
        return self.kind_info.controller(self.controller).gains_class()

    def vehicle_params(self):
        """The plant parameters: the preset with the overrides applied (validated)."""
        return self.kind_info.build_params(self.preset, dict(self.overrides))

    def motion(self):
        """How this robot moves, for guidance (robot_kinds.Motion)."""
        return self.kind_info.motion(self.vehicle_params())


def _guidance_class():
    from swarmgnc.guidance.potential_field import PotentialFieldParams

    return PotentialFieldParams


# ---------------------------------------------------------------------------------------------- tasks


class TaskBase(Strict):
    robots: list[str] = []
    robot: str | None = None
    start_s: float = Field(default=0.0, ge=0)  # the task starts no earlier than this
    until_s: float | None = Field(default=None, gt=0, allow_inf_nan=True)  # and ends no later than this

    @model_validator(mode="after")
    def _robots(self):
        if self.until_s is not None and self.until_s <= self.start_s:
            raise ValueError(f"until_s = {self.until_s:g} s must be after start_s = {self.start_s:g} s")
        if self.robot is not None:
            if self.robots:
                raise ValueError("give robot or robots, not both")
            self.robots = [self.robot]
            self.robot = None
        if not self.robots:
            raise ValueError("names no robot (robot: ID or robots: [ID, ...])")
        return self


class HoverTask(TaskBase):
    type: Literal["hover"]
    position: Vec3 | None = None  # default: where the robot is when the task starts
    position_lla: Vec3 | None = None


class GotoTask(TaskBase):
    type: Literal["goto"]
    position: Vec3 | None = None
    position_lla: Vec3 | None = None
    speed: float = Field(default=1.0, gt=0)
    tolerance_m: float = Field(default=0.3, gt=0)

    @model_validator(mode="after")
    def _target(self):
        if (self.position is None) == (self.position_lla is None):
            raise ValueError("give exactly one of position or position_lla")
        return self


class WaypointsTask(TaskBase):
    type: Literal["waypoints"]
    waypoints: list[Vec3] | None = None
    waypoints_lla: list[Vec3] | None = None
    waypoints_ll: list[Vec2] | None = None  # ground robots
    speed: float = Field(default=1.0, gt=0)
    loop: bool = False
    laps: int = Field(default=1, ge=1)  # when loop is true
    tolerance_m: float = Field(default=0.5, gt=0)
    corner_radius_m: float = Field(default=0.0, ge=0)  # round the corners of the route (ground robots)

    @model_validator(mode="after")
    def _wps(self):
        given = [x for x in (self.waypoints, self.waypoints_lla, self.waypoints_ll) if x is not None]
        if len(given) != 1:
            raise ValueError("give exactly one of waypoints, waypoints_lla or waypoints_ll")
        if len(given[0]) < 1:
            raise ValueError("needs at least one waypoint")
        return self


class TrackTask(TaskBase):
    type: Literal["track"]
    target: str  # the id of the robot to follow
    offset: Vec3 = (0.0, 0.0, -1.2)  # NED offset from the target (default 1.2 m above)


class FollowLeaderTask(TaskBase):
    type: Literal["follow_leader"]
    leader: str
    offsets: list[Vec3]  # one per follower, in the leader's heading frame (forward, right, down)
    heading_frame: bool = True  # False: offsets in NED


class CameraSpecModel(Strict):
    hfov_deg: float = Field(default=73.7, gt=0, lt=180)
    vfov_deg: float = Field(default=53.1, gt=0, lt=180)


class SurveyTask(TaskBase):
    type: Literal["survey"]
    polygon: list[Vec2] | None = None  # (north, east) m
    polygon_ll: list[Vec2] | None = None  # (lat, lon) deg
    altitude_m: float = Field(gt=0)
    camera: CameraSpecModel = CameraSpecModel()
    side_overlap: float = Field(default=0.2, ge=0, lt=1)
    forward_overlap: float = Field(default=0.2, ge=0, lt=1)
    speed: float = Field(default=5.0, gt=0)
    # equal_area; speed (area ∝ each drone's speed); balanced (areas adjusted until every drone's whole route,
    # transit included, takes the same time)
    split: Literal["equal_area", "speed", "balanced"] = "equal_area"
    lane_heading_deg: float | None = None
    photo_tolerance_m: float = Field(default=2.0, gt=0)
    # lanes are planned over the area grown by this margin, so that photos taken a little off their trigger
    # points (real flight) still cover the area's edges
    coverage_margin_m: float = Field(default=3.0, ge=0)

    @model_validator(mode="after")
    def _poly(self):
        if (self.polygon is None) == (self.polygon_ll is None):
            raise ValueError("give exactly one of polygon or polygon_ll")
        verts = self.polygon if self.polygon is not None else self.polygon_ll
        if len(verts) < 3:
            raise ValueError("the polygon is empty: it needs at least 3 vertices")
        return self


class PatrolTask(TaskBase):
    type: Literal["patrol"]
    route: list[Vec3] | None = None
    route_ll: list[Vec2] | None = None
    routes: list[list[Vec3]] | None = None  # one route per robot (allocated by nearest start)
    routes_ll: list[list[Vec2]] | None = None
    speed: float = Field(default=5.0, gt=0)
    return_to_start: bool = True
    corner_radius_m: float = Field(default=3.0, ge=0)
    tolerance_m: float = Field(default=2.0, gt=0)

    @model_validator(mode="after")
    def _route(self):
        given = [x for x in (self.route, self.route_ll, self.routes, self.routes_ll) if x is not None]
        if len(given) != 1:
            raise ValueError("give exactly one of route, route_ll, routes or routes_ll")
        if self.routes is None and self.routes_ll is None:
            if not given[0]:
                raise ValueError("route: needs at least one point")
            return self
        if not given[0]:
            raise ValueError("routes: needs at least one route")
        for i, route in enumerate(given[0]):
            if not route:
                raise ValueError(f"routes[{i}]: a route needs at least one point")
        return self


class TakeoffTask(TaskBase):
    """Climb vertically from where the drone is to altitude_m above the ground (PX4's takeoff: speed ramped in
    over ramp_s); a drone starting on the ground waits, disarmed, for its navigation to be ready."""

    type: Literal["takeoff"]
    altitude_m: float = Field(default=2.5, gt=0)
    speed: float = Field(default=1.5, gt=0)  # climb speed, m/s
    ramp_s: float = Field(default=3.0, ge=0)


class LandTask(TaskBase):
    """Land where the drone is, or at position / position_lla / position_ll (its north and east; flown to at
    the current height first): PX4's descent profile, done once landed for 1 s, then disarmed."""

    type: Literal["land"]
    position: Vec3 | None = None  # its down is ignored: the drone lands on the ground
    position_lla: Vec3 | None = None
    position_ll: Vec2 | None = None
    speed: float = Field(default=2.0, gt=0)  # horizontal, to above the landing point
    descent_speed: float = Field(default=1.5, gt=0)  # above 10 m; 0.7 m/s below 5 m, 0.3 m/s below 1 m

    @model_validator(mode="after")
    def _one_place(self):
        if sum(x is not None for x in (self.position, self.position_lla, self.position_ll)) > 1:
            raise ValueError("give at most one of position, position_lla or position_ll")
        return self


class ReturnToLaunchTask(TaskBase):
    """Climb to altitude_m above the ground if lower, fly to above the launch point (the robot's initial
    position) at speed, and land there."""

    type: Literal["return_to_launch"]
    altitude_m: float = Field(default=30.0, gt=0)
    speed: float = Field(default=5.0, gt=0)
    descent_speed: float = Field(default=1.5, gt=0)


FLIGHT_TASK_TYPES = ("takeoff", "land", "return_to_launch")


Task = Annotated[Union[HoverTask, GotoTask, WaypointsTask, TrackTask, FollowLeaderTask, SurveyTask, PatrolTask,
                       TakeoffTask, LandTask, ReturnToLaunchTask],
                 Field(discriminator="type")]


# ---------------------------------------------------------------------------------------------- run


class RunSpec(Strict):
    duration_s: float = Field(gt=0)
    physics_hz: int = Field(default=1000, gt=0, le=100_000)  # above 100 kHz a run would never end
    guidance_hz: int = Field(default=50, gt=0)
    log_hz: int = Field(default=50, gt=0)
    stop_when_done: bool = True
    # memory for the in-memory record of the run (MB): a run whose record at log_hz would not fit is
    # recorded at a lower rate (an integer fraction of log_hz), said by a "record_decimated" event
    record_mb: float = Field(default=1024.0, gt=0)

    @model_validator(mode="after")
    def _rates(self):
        for name in ("guidance_hz", "log_hz"):
            rate = getattr(self, name)
            if self.physics_hz % rate:
                raise ValueError(f"{name} = {rate} Hz does not divide physics_hz = {self.physics_hz} Hz")
        if self.log_hz > self.guidance_hz or self.guidance_hz % self.log_hz:
            raise ValueError(f"log_hz = {self.log_hz} Hz must divide guidance_hz = {self.guidance_hz} Hz")
        return self


class RobotLostFault(Strict):
    """A fault injected at a time: robot ``robot``'s companion computer (its ``swarmgnc robot`` process) is gone
    from ``at_s`` on (``swarmgnc run``: the mission reacts at that tick; ``swarmgnc launch``: the robot's
    process kills itself then). docs/network.md, Failover."""

    type: Literal["robot_lost"]
    robot: str
    at_s: float = Field(ge=0)


class LinkLostFault(Strict):
    """A fault injected at a time: robot ``robot``'s radio link to the coordinator is cut, both ways, from
    ``at_s`` for ``for_s`` seconds (to the end of the run if not given). The robot notices once it has heard
    nothing for ``link_loss.timeout_s`` and flies its link-loss failsafe itself; the coordinator notices as long
    after its last estimate and gives its work to the others (mission.failsafe, docs/network.md). Real time
    only among the processes (``swarmgnc launch --realtime``: lockstep waits for every message);
    ``swarmgnc run`` stands in for both ends at ``at_s + timeout_s``."""

    type: Literal["link_lost"]
    robot: str
    at_s: float = Field(ge=0)
    for_s: float | None = Field(default=None, gt=0)


class LinkLossSpec(Strict):
    """What a robot does once it has heard nothing from the coordinator for ``timeout_s`` (mission.failsafe):
    brake and hold for ``hold_s``, then ``action``: ``return`` (to its launch point at ``return_altitude_m``
    or higher, and land there) or ``land`` where it is; a ground robot stops."""

    timeout_s: float = Field(default=3.0, gt=0)
    hold_s: float = Field(default=5.0, ge=0)
    action: Literal["return", "land"] = "return"
    return_altitude_m: float = Field(default=10.0, gt=0)


class CompanionLossSpec(Strict):
    """What a body does once its companion is gone (mission.failsafe): hold, then land; a ground robot stops."""

    hold_s: float = Field(default=5.0, ge=0)
    brake_mps2: float = Field(default=3.0, gt=0)
    descent_speed: float = Field(default=1.5, gt=0)


class Scenario(Strict):
    name: str  # also the default output folder's name: runs/<name>
    description: str = ""
    seed: int = Field(default=0, ge=0)
    world: World = World()
    robots: list[Robot]
    tasks: list[Task] = []
    run: RunSpec
    # the paper's published figures, printed beside ours: {"mission": {metric: value}, ROBOT_ID: {metric: value}}
    paper: dict[str, dict[str, float]] = {}
    # the safety layer under the guidance (guidance.safety_filter.SafetyParams): {enabled: false} runs the
    # paper's potential field alone
    safety: dict[str, object] = {}
    # faults injected during the run, and what a body does once its companion is gone (docs/network.md, Failover)
    faults: list[Annotated[Union[RobotLostFault, LinkLostFault], Field(discriminator="type")]] = []
    companion_loss: CompanionLossSpec = CompanionLossSpec()
    link_loss: LinkLossSpec = LinkLossSpec()
    # the links of the networked processes in real time (comms.impairments.NetworkConfig): latency_ms, jitter_ms,
    # loss, seed, topics; the processes read it, `swarmgnc run` does not
    network: dict[str, object] = {}

    @field_validator("network")
    @classmethod
    def _network(cls, v):
        from swarmgnc.core.errors import UserError
        from swarmgnc.comms.impairments import NetworkConfig

        try:
            NetworkConfig.from_dict(v)
        except UserError as exc:
            raise ValueError(str(exc)) from None
        return v

    @field_validator("name")
    @classmethod
    def _name(cls, v):
        if not v or v.startswith(".") or not v.replace("_", "").replace("-", "").replace(".", "").isalnum():
            raise ValueError("a name is letters, digits, '_', '-' and '.' (it names the output folder runs/<name>)")
        return v

    @model_validator(mode="after")
    def _references(self):
        ids = [r.id for r in self.robots]
        if not ids:
            raise ValueError("robots: at least one robot is needed")
        dup = {i for i in ids if ids.count(i) > 1}
        if dup:
            raise ValueError(f"robots: duplicate id {sorted(dup)[0]!r}")
        kinds = {r.id: r.kind for r in self.robots}
        for k, task in enumerate(self.tasks):
            for rid in task.robots:
                if rid not in kinds:
                    raise ValueError(f"tasks[{k}].robots: unknown robot {rid!r}")
            for key in ("target", "leader"):
                other = getattr(task, key, None)
                if other is not None and other not in kinds:
                    raise ValueError(f"tasks[{k}].{key}: unknown robot {other!r}")
            if isinstance(task, TrackTask) and task.target in task.robots:
                raise ValueError(f"tasks[{k}].target: robot {task.target!r} cannot track itself")
            if isinstance(task, FollowLeaderTask) and task.leader in task.robots:
                raise ValueError(f"tasks[{k}].leader: robot {task.leader!r} cannot follow itself")
            if isinstance(task, FollowLeaderTask) and len(task.offsets) != len(task.robots):
                raise ValueError(f"tasks[{k}].offsets: {len(task.offsets)} offsets for {len(task.robots)} followers")
            if isinstance(task, SurveyTask) and not all(robot_kinds.kind(kinds[r]).takes_photos for r in task.robots):
                raise ValueError(f"tasks[{k}].robots: a survey needs robots that take photos (quadrotors)")
            if task.type in FLIGHT_TASK_TYPES:
                ground = [r for r in task.robots if not robot_kinds.kind(kinds[r]).flies]
                if ground:
                    raise ValueError(f"tasks[{k}].robots: {task.type} is for quadrotors; {ground[0]!r} is a ground "
                                     f"robot")
        for k, fault in enumerate(self.faults):
            if fault.robot not in kinds:
                raise ValueError(f"faults[{k}].robot: unknown robot {fault.robot!r}")
        self._ground_starts()
        for r in self.robots:
            unknown = r.unknown_parameter()
            if unknown:
                raise ValueError(f"robots.{r.id}.{unknown}")
            if r.control_hz and self.run.physics_hz % r.control_hz:
                raise ValueError(f"robots.{r.id}.control_hz: {r.control_hz} Hz does not divide physics_hz = "
                                 f"{self.run.physics_hz} Hz")
        dump = self.model_dump()
        if _uses_geodetic(dump) and self.world.origin is None:
            raise ValueError("world.origin: needed to convert the latitude/longitude fields")
        bad = _bad_lat_lon(dump)
        if bad:
            raise ValueError(f"{bad[0]}: latitude must be in [-90, 90] and longitude in [-180, 180] degrees, "
                             f"got {list(bad[1])}")
        return self


    def _ground_starts(self):
        """A drone is not started below the ground; one started on it (initial altitude 0) takes off first."""
        ground_z = self.world.ground_z_m
        for r in self.robots:
            if r.kind != "quadrotor":
                continue
            ini = r.initial
            if ini.position is not None and ini.position[2] > ground_z + GROUND_TOLERANCE_M:
                raise ValueError(f"robots.{r.id}.initial.position: down = {ini.position[2]:g} m is below the ground "
                                 f"(world.ground_z_m = {ground_z:g} m)")
            if ini.position_lla is not None and self.world.origin is not None and \
                    ini.position_lla[2] < self.world.origin.alt_m - ground_z - GROUND_TOLERANCE_M:
                raise ValueError(f"robots.{r.id}.initial.position_lla: altitude {ini.position_lla[2]:g} m is below "
                                 f"the ground ({self.world.origin.alt_m - ground_z:g} m)")
            if not self.starts_on_ground(r):
                continue
            first = next(((k, t) for k, t in enumerate(self.tasks) if r.id in t.robots), None)
            if first is not None and first[1].type not in FLIGHT_TASK_TYPES:
                raise ValueError(f"tasks[{first[0]}]: robot {r.id!r} starts on the ground (initial altitude 0): its "
                                 f"first task must be a takeoff, not a {first[1].type}")

    def starts_on_ground(self, robot) -> bool:
        """True for a quadrotor whose initial position is on the ground (down = world.ground_z_m, a
        position_ll, or a position_lla at the ground's altitude): it starts landed and disarmed."""
        if robot.kind != "quadrotor":
            return False
        ini, ground_z = robot.initial, self.world.ground_z_m
        if ini.position_ll is not None:
            return True
        if ini.position is not None:
            return abs(ini.position[2] - ground_z) <= GROUND_TOLERANCE_M
        origin_alt = self.world.origin.alt_m if self.world.origin is not None else 0.0
        return abs(ini.position_lla[2] - (origin_alt - ground_z)) <= GROUND_TOLERANCE_M


# a drone's initial down within this of the ground's counts as on the ground
GROUND_TOLERANCE_M = 0.05


def _uses_geodetic(data) -> bool:
    if isinstance(data, dict):
        return any((k.endswith("_lla") or k.endswith("_ll")) and v is not None for k, v in data.items()) or \
            any(_uses_geodetic(v) for v in data.values())
    if isinstance(data, list):
        return any(_uses_geodetic(v) for v in data)
    return False


def _points(v):
    """The points in a point, a list of points or a list of routes of points."""
    if isinstance(v, (list, tuple)) and v and isinstance(v[0], (int, float)):
        yield v
    elif isinstance(v, (list, tuple)):
        for item in v:
            yield from _points(item)


def _bad_lat_lon(data, where=""):
    """(field path, point) of the first [lat, lon, ...] point out of range in a ``*_ll``/``*_lla`` field."""
    if isinstance(data, dict):
        for k, v in data.items():
            path = f"{where}.{k}" if where else str(k)
            if k.endswith("_ll") or k.endswith("_lla"):
                for p in _points(v):
                    if not (-90 <= p[0] <= 90 and -180 <= p[1] <= 180):
                        return path, p
            else:
                found = _bad_lat_lon(v, path)
                if found:
                    return found
    elif isinstance(data, list):
        for i, v in enumerate(data):
            found = _bad_lat_lon(v, f"{where}.{i}")
            if found:
                return found
    return None


# ---------------------------------------------------------------------------------------------- loading


def _format_error(err: ValidationError, source: str) -> str:
    first = err.errors()[0]
    loc = ".".join(str(p) for p in first["loc"] if not (isinstance(p, str) and p in _TASK_TAGS))
    msg = first["msg"]
    if first["type"] == "extra_forbidden":
        msg = "unknown key (a typo?)"
    msg = msg.removeprefix("Value error, ")
    more = len(err.errors()) - 1
    tail = f" (and {more} more problem{'s' if more > 1 else ''})" if more else ""
    return f"{source}: {loc + ': ' if loc else ''}{msg}{tail}"


_TASK_TAGS = {"hover", "goto", "waypoints", "track", "follow_leader", "survey", "patrol", "takeoff", "land",
              "return_to_launch"}


def shipped_scenarios() -> dict[str, Path]:
    return {p.stem: p for p in sorted(SCENARIO_DIR.glob("*.yaml"))}


def resolve(name_or_path: str) -> Path:
    path = Path(name_or_path)
    shipped = shipped_scenarios()
    # a shipped name wins over a folder of the same name (an output folder, say); a file path is a file
    if path.is_file():
        return path
    if path.suffix in (".yaml", ".yml") or len(path.parts) > 1:
        raise UserError(f"{name_or_path}: no such scenario file")
    if name_or_path in shipped:
        return shipped[name_or_path]
    raise UserError(f"{name_or_path}: not a file and not a shipped scenario (see `swarmgnc scenarios`)")


def parse_scenario(data, source: str = "scenario") -> Scenario:
    if not isinstance(data, dict):
        raise UserError(f"{source}: expected a mapping of keys (name, robots, tasks, run, ...), got {type(data).__name__}")
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        raise UserError(_format_error(exc, source)) from None


def load_scenario(name_or_path: str) -> Scenario:
    path = resolve(str(name_or_path))
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        problem = " ".join(str(getattr(exc, "problem", None) or exc).split())  # one line
        raise UserError(f"{path}: not valid YAML{where}: {problem}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: cannot read: {exc}") from None
    return parse_scenario(data, str(path))
