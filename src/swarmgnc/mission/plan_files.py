"""QGroundControl ``.plan`` and ``QGC WPL 110`` mission files, to and from one robot's scenario tasks.

Formats: QGC's plan file (fileType "Plan" 1, mission 2, survey ComplexItem 5: qgroundcontrol
``docs/en/qgc-dev-guide/file_formats/plan.md``) and the plain MAVLink waypoint file (mavlink.io "File
Formats"); the items are MAVLink's (common.xml). Reading keeps what swarmgnc can fly — takeoff, waypoints
(grouped into ``goto``/``waypoints`` tasks at one speed and acceptance radius), speed changes, survey,
land, return to launch — and lists every item it skips. Writing follows MAVSDK's importer rules (plan 1,
mission 2, fence 2, rally 2, survey 5), with a survey as its ComplexItem and its expanded items.

Altitudes: relative frames (3, 6) are heights above the plan's home; AMSL frames (0, 5) are converted with
the home's altitude. Imported tasks are in latitude/longitude (``position_lla`` at the world ground's
altitude plus the relative height), so they fly the same above a scenario's flat ground wherever its origin.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from swarmgnc.core.errors import UserError

NAV_WAYPOINT, NAV_RTL, NAV_LAND, NAV_TAKEOFF, NAV_DELAY = 16, 20, 21, 22, 93
DO_CHANGE_SPEED, DO_SET_CAM_TRIGG_DIST = 178, 206
COMMAND_NAMES = {16: "NAV_WAYPOINT", 17: "NAV_LOITER_UNLIM", 19: "NAV_LOITER_TIME", 20: "NAV_RETURN_TO_LAUNCH",
                 21: "NAV_LAND", 22: "NAV_TAKEOFF", 93: "NAV_DELAY", 177: "DO_JUMP", 178: "DO_CHANGE_SPEED",
                 201: "DO_SET_ROI", 203: "DO_DIGICAM_CONTROL", 205: "DO_MOUNT_CONTROL",
                 206: "DO_SET_CAM_TRIGG_DIST", 214: "DO_SET_CAM_TRIGG_INTERVAL", 530: "SET_CAMERA_MODE",
                 1000: "DO_GIMBAL_MANAGER_PITCHYAW", 1001: "DO_GIMBAL_MANAGER_CONFIGURE",
                 2000: "IMAGE_START_CAPTURE", 2001: "IMAGE_STOP_CAPTURE", 2500: "VIDEO_START_CAPTURE",
                 2501: "VIDEO_STOP_CAPTURE"}
GLOBAL_AMSL, MISSION_FRAME, GLOBAL_RELATIVE = 0, 2, 3
ALT_MODE_RELATIVE, ALT_MODE_AMSL = 1, 2  # QGC's altitude modes (globalPlanAltitudeMode, CameraCalc.DistanceMode)
AMSL_FRAMES, RELATIVE_FRAMES, TERRAIN_FRAMES = (0, 5), (3, 6), (10, 11)
TAKEOFF_OFFSET_M = 1.0  # a takeoff item further than this from home gets a warning (its position is not flown)
EARTH_RADIUS_M = 6_371_000.0
DEFAULT_SPEED = 5.0  # m/s when a plan gives no hoverSpeed (QGC's multirotor default)
# the camera a swarmgnc survey is written with: any focal length works, the fields of view fix the sensor
FOCAL_MM, IMAGE_WIDTH_PX = 10.0, 4000


def command_name(cmd: int) -> str:
    return f"{COMMAND_NAMES.get(cmd, 'command')} {cmd}"


@dataclass
class Item:
    """One MAVLink mission item: command, frame, params 1–7 (5–7 are lat, lon, alt; NaN = unset)."""

    command: int
    frame: int
    params: list
    where: str  # names the item in messages: "mission.items[3]", "line 4"
    autocontinue: bool = True

    @property
    def label(self) -> str:
        return f"{self.where} ({command_name(self.command)})"


@dataclass
class Survey:
    """A survey ComplexItem: its JSON and its expanded items (flown as they are when it does not map)."""

    data: dict
    items: list
    where: str


@dataclass
class Mission:
    """A mission file read: the home [lat, lon, alt AMSL], the default speed, its entries and the warnings."""

    home: tuple
    speed: float
    entries: list
    warnings: list = field(default_factory=list)


# ---------------------------------------------------------------------------------------------- reading


def _number(value, what: str) -> float:
    if value is None:
        return math.nan
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise UserError(f"{what}: expected a number, got {value!r}")
    return float(value)


def _simple_item(data: dict, where: str) -> Item:
    try:
        command, frame, params = data["command"], data["frame"], data["params"]
    except (KeyError, TypeError) as exc:
        raise UserError(f"{where}: a SimpleItem needs command, frame and params (missing {exc})") from None
    if not isinstance(params, list) or len(params) != 7:
        raise UserError(f"{where}: params must be a list of 7 numbers")
    if not isinstance(command, int) or not isinstance(frame, int):
        raise UserError(f"{where}: command and frame must be integers")
    values = [_number(v, f"{where}.params[{i}]") for i, v in enumerate(params)]
    return Item(command, frame, values, where, bool(data.get("autoContinue", True)))


def _plan_entries(items, where: str) -> list:
    if not isinstance(items, list):
        raise UserError(f"{where}: expected a list of items")
    out = []
    for i, data in enumerate(items):
        at = f"{where}[{i}]"
        kind = data.get("type") if isinstance(data, dict) else None
        if kind == "SimpleItem":
            out.append(_simple_item(data, at))
        elif kind == "ComplexItem":
            transect = data.get("TransectStyleComplexItem")
            inner = transect.get("Items") if isinstance(transect, dict) else None
            if inner is None:
                raise UserError(f"{at}: a ComplexItem needs TransectStyleComplexItem.Items (its expanded items)")
            out.append(Survey(data, _plan_entries(inner, f"{at}.TransectStyleComplexItem.Items"), at))
        else:
            raise UserError(f"{at}: type must be SimpleItem or ComplexItem, got {kind!r}")
    return out


def read_plan(text: str, source: str = "plan") -> Mission:
    """A QGC ``.plan`` (JSON) read into a Mission; a malformed file is a one-line UserError naming the item."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise UserError(f"{source}: not valid JSON at line {exc.lineno} column {exc.colno}: {exc.msg}") from None
    if not isinstance(data, dict) or data.get("fileType") != "Plan":
        raise UserError(f"{source}: fileType must be \"Plan\" (a QGroundControl plan file)")
    if data.get("version") != 1:
        raise UserError(f"{source}: plan version {data.get('version')!r} is not supported (only 1)")
    mission = data.get("mission")
    if not isinstance(mission, dict) or mission.get("version") != 2:
        version = mission.get("version") if isinstance(mission, dict) else None
        raise UserError(f"{source}: mission version {version!r} is not supported (only 2)")
    home = mission.get("plannedHomePosition")
    if not isinstance(home, list) or len(home) != 3:
        raise UserError(f"{source}: mission.plannedHomePosition must be [lat, lon, alt]")
    home = tuple(_number(v, f"{source}: mission.plannedHomePosition") for v in home)
    if not all(math.isfinite(v) for v in home):
        raise UserError(f"{source}: mission.plannedHomePosition has a NaN")
    speed = _number(mission.get("hoverSpeed", DEFAULT_SPEED), f"{source}: mission.hoverSpeed")
    entries = _plan_entries(mission.get("items", []), "mission.items")
    warnings = []
    for key in ("geoFence", "rallyPoints"):
        section = data.get(key) or {}
        if section.get("polygons") or section.get("circles") or section.get("points"):
            warnings.append(f"{key}: not imported (swarmgnc has no geofence or rally points)")
    return Mission(home, speed if math.isfinite(speed) and speed > 0 else DEFAULT_SPEED, entries, warnings)


def read_wpl(text: str, source: str = "waypoints") -> Mission:
    """A ``QGC WPL 110`` file read into a Mission. Line 0 with NAV_WAYPOINT is the home (ArduPilot, QGC)."""
    lines = text.splitlines()
    if not lines or not lines[0].strip().startswith("QGC WPL 110"):
        raise UserError(f"{source}: line 1 must be 'QGC WPL 110' (a MAVLink waypoint file)")
    items, home, warnings = [], None, []
    for n, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        fields = line.strip().split("\t")
        if len(fields) != 12:
            fields = line.split()
        where = f"line {n}"
        if len(fields) != 12:
            raise UserError(f"{source}: {where}: expected 12 tab-separated fields (INDEX CURRENT FRAME COMMAND "
                            f"P1..P4 LAT LON ALT AUTOCONTINUE), got {len(fields)}")
        try:
            index, _, frame, command = (int(f) for f in fields[:4])
            values = [float(f) for f in fields[4:11]]
            autocontinue = bool(int(fields[11]))
        except ValueError:
            raise UserError(f"{source}: {where}: a field is not a number") from None
        item = Item(command, frame, values, where, autocontinue)
        if index == 0 and command == NAV_WAYPOINT and home is None and not items:
            home = tuple(values[4:7])
            if not all(math.isfinite(v) for v in home):
                raise UserError(f"{source}: {where} (home): latitude, longitude or altitude is NaN")
            continue
        items.append(item)
    if home is None:
        first = next((it for it in items if all(math.isfinite(v) for v in it.params[4:6])
                      and it.params[4:6] != [0.0, 0.0]), None)
        if first is None:
            raise UserError(f"{source}: no home (line 0) and no item with a position")
        home = (first.params[4], first.params[5], 0.0)
        warnings.append(f"no home line: home taken at {first.where}'s position, on the ground")
    return Mission(home, DEFAULT_SPEED, items, warnings)


def read_mission_file(path) -> Mission:
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: cannot read: {exc}") from None
    if path.suffix == ".plan":
        return read_plan(text, str(path))
    if text.lstrip().startswith("QGC WPL"):
        return read_wpl(text, str(path))
    raise UserError(f"{path}: not a .plan file nor a 'QGC WPL 110' waypoint file")


# ---------------------------------------------------------------------------------------------- items → tasks


class _Importer:
    """Turns a Mission's items into task dicts for one robot; positions at ``ground_alt`` + height."""

    def __init__(self, mission: Mission, robot: str, ground_alt: float, source: str):
        self.m, self.robot, self.ground_alt, self.source = mission, robot, ground_alt, source
        self.speed = mission.speed
        self.tasks, self.run = [], []  # run: the waypoints being grouped, (lla, speed, tolerance)
        self.here = list(mission.home[:2])  # where the drone is, [lat, lon], for the takeoff's check
        self.warnings = list(mission.warnings)

    def skip(self, label: str, why: str):
        self.warnings.append(f"{label}: skipped ({why})")

    def height(self, item: Item) -> float:
        alt = item.params[6]
        if not math.isfinite(alt):
            raise UserError(f"{self.source}: {item.label}: altitude is NaN")
        if item.frame in AMSL_FRAMES:
            return alt - self.m.home[2]
        if item.frame in TERRAIN_FRAMES:
            self.warnings.append(f"{item.label}: terrain frame {item.frame} read as above home (flat ground)")
        return alt

    def lat_lon(self, item: Item, needed: bool = True):
        lat, lon = item.params[4], item.params[5]
        if not (math.isfinite(lat) and math.isfinite(lon)) or (lat == 0.0 and lon == 0.0):
            if needed:
                raise UserError(f"{self.source}: {item.label}: latitude or longitude is NaN (or both 0: unset)")
            return None
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            raise UserError(f"{self.source}: {item.label}: latitude/longitude out of range: {lat}, {lon}")
        return [lat, lon]

    def position_frame(self, item: Item) -> bool:
        if item.frame in AMSL_FRAMES + RELATIVE_FRAMES + TERRAIN_FRAMES:
            return True
        self.skip(item.label, f"frame {item.frame} is not a global frame")
        return False

    def flush(self):
        if not self.run:
            return
        points = [p for p, _, _ in self.run]
        _, speed, tol = self.run[0]
        task = {"type": "goto", "robot": self.robot, "position_lla": points[0]} if len(points) == 1 else \
            {"type": "waypoints", "robot": self.robot, "waypoints_lla": points}
        task["speed"] = speed
        if tol is not None:
            task["tolerance_m"] = tol
        self.tasks.append(task)
        self.run = []

    def add(self, task: dict):
        self.flush()
        self.tasks.append(task)

    def item(self, it: Item):
        p = it.params
        if not it.autocontinue:
            self.warnings.append(f"{it.label}: autoContinue off ignored (swarmgnc goes on to the next task)")
        if it.command == NAV_WAYPOINT:
            if not self.position_frame(it):
                return
            point = [*self.lat_lon(it), self.ground_alt + self.height(it)]
            if p[0] > 0:
                self.warnings.append(f"{it.label}: hold time {p[0]:g} s ignored (flown through)")
            if math.isfinite(p[3]) and p[3] != 0:  # 0 as well as NaN: WPL writers put 0 for "unset"
                self.warnings.append(f"{it.label}: yaw {p[3]:g} deg ignored")
            tol = p[1] if math.isfinite(p[1]) and p[1] > 0 else None
            self.here = point[:2]
            if self.run and (self.run[0][1], self.run[0][2]) != (self.speed, tol):
                self.flush()
            self.run.append((point, self.speed, tol))
        elif it.command == NAV_TAKEOFF:
            if self.position_frame(it):
                height = self.height(it)
                if height <= 0:
                    raise UserError(f"{self.source}: {it.label}: takeoff height {height:g} m is not above home")
                self.add({"type": "takeoff", "robot": self.robot, "altitude_m": height})
                ll = self.lat_lon(it, needed=False)
                if ll is not None and _distance_m(ll, self.here) > TAKEOFF_OFFSET_M:
                    self.warnings.append(f"{it.label}: its position ({_distance_m(ll, self.here):.0f} m from "
                                         f"the drone) ignored: a takeoff climbs vertically where the drone is")
        elif it.command == NAV_LAND:
            task = {"type": "land", "robot": self.robot}
            ll = self.lat_lon(it, needed=False)
            if ll is not None:
                task["position_ll"] = ll
                self.here = ll
            self.add(task)
        elif it.command == NAV_RTL:
            self.add({"type": "return_to_launch", "robot": self.robot})
            self.here = list(self.m.home[:2])
        elif it.command == DO_CHANGE_SPEED:
            if p[0] in (2.0, 3.0):
                self.skip(it.label, "climb/descent speeds are not set by a mission")
            elif math.isfinite(p[1]) and p[1] > 0:
                self.speed = p[1]
            elif p[1] != -1:
                self.skip(it.label, f"speed {p[1]:g} m/s")
        else:
            why = {NAV_DELAY: "no timed wait between tasks"}.get(it.command) or \
                ("photos are taken by a survey task" if it.command in (203, 206, 214, 2000, 2001) else
                 "no swarmgnc meaning")
            self.skip(it.label, why)

    def survey(self, s: Survey):
        task, why = survey_task(s.data, self.robot, self.m.home[2], self.speed)
        if task is None:
            self.warnings.append(f"{s.where}: {why}: its expanded items are flown instead")
            for entry in s.items:
                self.entry(entry)
            return
        self.add(task)
        self.here = list(self.m.home[:2])  # a swarmgnc survey ends above its launch point

    def entry(self, e):
        if isinstance(e, Survey):
            self.survey(e)
        else:
            self.item(e)


def _distance_m(a, b) -> float:
    """Ground distance between two [lat, lon] points (equirectangular: good to well under 1 % over a few km)."""
    dlat = math.radians(b[0] - a[0])
    dlon = math.radians(b[1] - a[1]) * math.cos(math.radians(0.5 * (a[0] + b[0])))
    return EARTH_RADIUS_M * math.hypot(dlat, dlon)


def survey_task(data: dict, robot: str, home_alt: float, speed: float):
    """(a swarmgnc survey task dict, None) for a QGC survey ComplexItem, or (None, why it does not map)."""
    if data.get("complexItemType") != "survey":
        return None, f"{data.get('complexItemType')!r} complex item"
    if data.get("version") != 5:
        return None, f"survey version {data.get('version')!r} (only 5 maps)"
    camera = (data.get("TransectStyleComplexItem") or {}).get("CameraCalc") or {}
    try:
        polygon = [[float(lat), float(lon)] for lat, lon in data["polygon"]]
        h = float(camera["DistanceToSurface"])
        # a manual camera ("Manual (no camera specs)") has no overlaps: its footprints are the spacings
        side, front = float(camera.get("SideOverlap", 0)) / 100.0, float(camera.get("FrontalOverlap", 0)) / 100.0
        lane, shot = float(camera["AdjustedFootprintSide"]), float(camera["AdjustedFootprintFrontal"])
        angle = float(data.get("angle", 0.0))
    except (KeyError, TypeError, ValueError) as exc:
        return None, f"survey without a usable polygon or CameraCalc ({exc})"
    values = [h, side, front, lane, shot, angle, *(c for p in polygon for c in p)]
    if len(polygon) < 3 or not all(math.isfinite(v) for v in values):
        return None, "survey polygon or CameraCalc has a NaN or fewer than 3 vertices"
    # CameraCalc 1 says DistanceToSurfaceRelative, 2 a DistanceMode (QGC's altitude modes; terrain ones are
    # above the flat ground here, as relative)
    if camera.get("DistanceToSurfaceRelative") is False or camera.get("DistanceMode") == ALT_MODE_AMSL:
        h -= home_alt
    if not (h > 0 and 0 <= side < 1 and 0 <= front < 1 and lane > 0 and shot > 0):
        return None, "survey altitude, overlaps or spacings out of range"
    hfov = 2.0 * math.degrees(math.atan(lane / (1.0 - side) / (2.0 * h)))
    vfov = 2.0 * math.degrees(math.atan(shot / (1.0 - front) / (2.0 * h)))
    return {"type": "survey", "robot": robot, "polygon_ll": polygon, "altitude_m": h,
            "camera": {"hfov_deg": hfov, "vfov_deg": vfov}, "side_overlap": side, "forward_overlap": front,
            "speed": speed, "lane_heading_deg": angle % 360.0}, None


def mission_tasks(mission: Mission, robot: str, ground_alt: float, source: str = "mission"):
    """(task dicts for ``robot``, warnings): the items a swarmgnc robot can fly, the others listed as skipped.
    Positions are ``_lla`` at ``ground_alt`` (the world ground's altitude AMSL) + the item's height."""
    imp = _Importer(mission, robot, ground_alt, source)
    for entry in mission.entries:
        imp.entry(entry)
    imp.flush()
    return imp.tasks, imp.warnings


# ---------------------------------------------------------------------------------------------- tasks → items


EXPORTED_TASKS = ("takeoff", "goto", "waypoints", "survey", "land", "return_to_launch")


class _Exporter:
    """Turns one robot's scenario tasks into plan entries (SimpleItem dicts and survey ComplexItem dicts)."""

    def __init__(self, scenario, robot_id: str, world):
        import pymap3d

        self.sc, self.rid, self.w, self.geo = scenario, robot_id, world, pymap3d
        robot = next((r for r in scenario.robots if r.id == robot_id), None)
        if robot is None:
            raise UserError(f"--robot: no robot {robot_id!r} in the scenario "
                            f"(robots: {', '.join(r.id for r in scenario.robots)})")
        self.robot = robot
        o = world.origin
        self.ground_alt = o.alt_m - world.ground_z
        self.launch = world.initial_pose(robot)[0]
        self.here = self.launch.copy()
        self.home = self.lla([self.launch[0], self.launch[1], world.ground_z])
        self.speed = DEFAULT_SPEED
        self.entries, self.warnings = [], []

    def lla(self, ned):
        o = self.w.origin
        lat, lon, alt = self.geo.ned2geodetic(float(ned[0]), float(ned[1]), float(ned[2]),
                                              o.lat_deg, o.lon_deg, o.alt_m)
        return [float(lat), float(lon), float(alt)]

    def simple(self, command, frame, params):
        return {"type": "SimpleItem", "command": command, "frame": frame, "autoContinue": True,
                "params": [None if isinstance(v, float) and math.isnan(v) else v for v in params]}

    def waypoint(self, ned, tolerance):
        lat, lon, alt = self.lla(ned)
        self.here = ned
        return self.simple(NAV_WAYPOINT, GLOBAL_RELATIVE, [0, tolerance, 0, math.nan, lat, lon,
                                                           alt - self.ground_alt])

    def set_speed(self, speed, out):
        if speed != self.speed:
            out.append(self.simple(DO_CHANGE_SPEED, MISSION_FRAME, [1, speed, -1, 0, 0, 0, 0]))
            self.speed = speed

    def lost(self, k, task, names):
        """Warn about the fields set away from their defaults that a mission file cannot hold."""
        model = type(task).model_fields
        changed = [n for n in names if getattr(task, n) != model[n].default]
        if changed:
            self.warnings.append(f"tasks[{k}] ({task.type}): {', '.join(changed)} not written (no plan field)")

    def task(self, k, t):
        w, out = self.w, self.entries
        if t.type not in EXPORTED_TASKS:
            self.warnings.append(f"tasks[{k}] ({t.type}): skipped (no mission-file item flies it)")
            return
        self.lost(k, t, ["start_s", "until_s"])
        if t.type == "takeoff":
            lat, lon, _ = self.lla(self.here)
            out.append(self.simple(NAV_TAKEOFF, GLOBAL_RELATIVE, [0, 0, 0, math.nan, lat, lon, t.altitude_m]))
            self.here = [self.here[0], self.here[1], w.ground_z - t.altitude_m]
            self.lost(k, t, ["speed", "ramp_s"])
        elif t.type in ("goto", "waypoints"):
            pts = [w.point(t.position, t.position_lla)] if t.type == "goto" else \
                list(w.points(t.waypoints, t.waypoints_lla, t.waypoints_ll))
            if t.type == "waypoints" and t.loop:
                pts = (pts + [pts[0]]) * t.laps
                self.warnings.append(f"tasks[{k}] (waypoints): loop of {t.laps} laps written out lap by lap")
            if t.type == "waypoints":
                self.lost(k, t, ["corner_radius_m"])
            self.set_speed(t.speed, out)
            out.extend(self.waypoint(p, t.tolerance_m) for p in pts)
        elif t.type == "survey":
            self.set_speed(t.speed, out)
            out.append(self.survey(k, t))
            self.lost(k, t, ["split", "photo_tolerance_m", "coverage_margin_m"])
        elif t.type == "land":
            pos = w.point(t.position, t.position_lla, t.position_ll)
            lat, lon = self.lla(pos)[:2] if pos is not None else (math.nan, math.nan)
            out.append(self.simple(NAV_LAND, GLOBAL_RELATIVE, [0, 0, 0, math.nan, lat, lon, 0]))
            where = pos if pos is not None else self.here
            self.here = [where[0], where[1], w.ground_z]
            self.lost(k, t, ["speed", "descent_speed"])
        elif t.type == "return_to_launch":
            out.append(self.simple(NAV_RTL, MISSION_FRAME, [0] * 7))
            self.here = self.launch
            self.lost(k, t, ["altitude_m", "speed", "descent_speed"])

    def survey(self, k, t):
        from swarmgnc.guidance.coverage import CameraSpec, SurveySpec, plan_survey, survey_polygon

        verts = self.w.polygon(t.polygon, t.polygon_ll)
        grown = survey_polygon(verts, f"tasks[{k}].polygon")
        if t.coverage_margin_m > 0:  # planned as the engine plans it
            grown = grown.buffer(t.coverage_margin_m, join_style="mitre")
        spec = SurveySpec(altitude_m=t.altitude_m, camera=CameraSpec(t.camera.hfov_deg, t.camera.vfov_deg),
                          side_overlap=t.side_overlap, forward_overlap=t.forward_overlap,
                          lane_heading_deg=t.lane_heading_deg)
        try:
            plan = plan_survey(list(grown.exterior.coords)[:-1], self.launch, spec)
        except UserError as exc:
            raise UserError(f"tasks[{k}]: {exc}") from None
        if len(t.robots) > 1:
            self.warnings.append(f"tasks[{k}] (survey): shared by {len(t.robots)} robots; written as the whole "
                                 f"area, its items planned for {self.rid} alone")
        lanes = plan.drones[0].waypoints[1:-1]  # without the legs from and back to the launch point
        items = [self.simple(DO_SET_CAM_TRIGG_DIST, MISSION_FRAME, [plan.photo_spacing, 0, 1, 0, 0, 0, 0])]
        items += [self.waypoint(p, 1.0) for p in lanes]
        items.append(self.simple(DO_SET_CAM_TRIGG_DIST, MISSION_FRAME, [0, 0, 1, 0, 0, 0, 0]))
        self.here = self.launch.copy()
        self.here[2] = -t.altitude_m + self.w.ground_z
        hfov, vfov = (math.radians(a) for a in (t.camera.hfov_deg, t.camera.vfov_deg))
        sensor_w, sensor_h = 2 * FOCAL_MM * math.tan(hfov / 2), 2 * FOCAL_MM * math.tan(vfov / 2)
        camera = {"version": 2, "CameraName": "Custom Camera", "DistanceToSurface": t.altitude_m,
                  "DistanceMode": ALT_MODE_RELATIVE, "FocalLength": FOCAL_MM, "SensorWidth": sensor_w,
                  "SensorHeight": sensor_h, "ImageWidth": IMAGE_WIDTH_PX,
                  "ImageHeight": round(IMAGE_WIDTH_PX * sensor_h / sensor_w), "Landscape": True,
                  "FixedOrientation": False, "SideOverlap": 100 * t.side_overlap,
                  "FrontalOverlap": 100 * t.forward_overlap, "AdjustedFootprintSide": plan.lane_spacing,
                  "AdjustedFootprintFrontal": plan.photo_spacing, "ValueSetIsDistance": False,
                  "MinTriggerInterval": 0}
        polygon = [self.lla([n, e, self.w.ground_z])[:2] for n, e in verts]
        first = self.lla(lanes[0])
        return {"type": "ComplexItem", "complexItemType": "survey", "version": 5, "polygon": polygon,
                "angle": math.degrees(plan.heading) % 360.0, "entryLocation": 0, "flyAlternateTransects": False,
                "splitConcavePolygons": False,
                "TransectStyleComplexItem": {"version": 2, "CameraCalc": camera, "CameraTriggerInTurnAround": True,
                                             "HoverAndCapture": False, "Refly90Degrees": False,
                                             "TurnAroundDistance": 0, "CameraShots": len(plan.drones[0].photo_points),
                                             "VisualTransectPoints": [first[:2], self.lla(lanes[-1])[:2]],
                                             "Items": items}}


def export_entries(scenario, robot_id: str):
    """(plan entries, home [lat, lon, alt AMSL], warnings) for one robot's tasks in a validated scenario."""
    from swarmgnc.mission.world import World

    if scenario.world.origin is None:
        raise UserError("world.origin: needed to write latitude/longitude (give --origin LAT,LON,ALT)")
    ex = _Exporter(scenario, robot_id, World(scenario))
    if ex.robot.kind != "quadrotor":
        raise UserError(f"--robot: {robot_id!r} is not a quadrotor (kind {ex.robot.kind}); mission files "
                        f"are written for drones")
    for k, t in enumerate(scenario.tasks):
        if robot_id in t.robots:
            ex.task(k, t)
    return ex.entries, ex.home, ex.warnings


def _numbered(entries):
    n = 0
    for e in entries:
        inner = e.get("TransectStyleComplexItem", {}).get("Items")
        if inner is not None:
            for it in inner:
                n += 1
                it["doJumpId"] = n
        else:
            n += 1
            e["doJumpId"] = n
    return entries


def plan_json(entries, home, ground_station: str = "swarmgnc") -> str:
    """The .plan text: MAVSDK reads plan 1, mission 2, fence 2, rally 2, survey 5; PX4 multicopter."""
    plan = {"fileType": "Plan", "version": 1, "groundStation": ground_station,
            "mission": {"version": 2, "firmwareType": 12, "vehicleType": 2, "cruiseSpeed": 15,
                        "hoverSpeed": DEFAULT_SPEED, "globalPlanAltitudeMode": 1, "plannedHomePosition": home,
                        "items": _numbered(entries)},
            "geoFence": {"version": 2, "polygons": [], "circles": []},
            "rallyPoints": {"version": 2, "points": []}}
    return json.dumps(plan, indent=2) + "\n"


def wpl_text(entries, home) -> str:
    """The ``QGC WPL 110`` text: line 0 the home (AMSL), then every item with a survey's expanded items."""
    rows = [[0, 1, GLOBAL_AMSL, NAV_WAYPOINT, 0, 0, 0, 0, *home, 1]]
    for e in entries:
        for it in e.get("TransectStyleComplexItem", {}).get("Items") or [e]:
            params = [0.0 if v is None else v for v in it["params"]]
            rows.append([len(rows), 0, it["frame"], it["command"], *params, 1])
    return "QGC WPL 110\n" + "".join("\t".join(repr(v) if isinstance(v, float) else str(v) for v in r) + "\n"
                                     for r in rows)


def write_mission_file(scenario, robot_id: str, path) -> list:
    """Write a robot's tasks as a .plan (by its suffix) or a WPL file (.waypoints, .txt); returns the warnings."""
    path = Path(path)
    entries, home, warnings = export_entries(scenario, robot_id)
    text = plan_json(entries, home) if path.suffix == ".plan" else wpl_text(entries, home)
    path.write_text(text)
    return warnings
