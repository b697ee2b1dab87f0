"""``swarmgnc plan import`` and ``swarmgnc plan export``: QGC .plan and WPL files to and from scenarios."""

from __future__ import annotations

import math
import re
import sys
from pathlib import Path

import yaml

from swarmgnc.core.errors import UserError

# the run of an imported mission: time for its legs at their speeds, plus this margin
DURATION_MARGIN = 1.5
DURATION_EXTRA_S = 60.0
CLIMB_SPEED = 1.0  # m/s, a low guess for the climbs and descents of the duration estimate


def add_commands(sub) -> None:
    p = sub.add_parser("plan", help="import or export QGroundControl .plan and QGC WPL 110 mission files",
                       description="Convert mission files (QGroundControl .plan, QGC WPL 110 waypoints) to and "
                                   "from one robot's scenario tasks (docs/plan_files.md).")
    ps = p.add_subparsers(dest="plan_command", metavar="import|export", required=True)
    i = ps.add_parser("import", help="a .plan or .waypoints file → a runnable scenario",
                      description="Read a .plan or WPL file into tasks for one drone, placed landed at the plan's "
                                  "home; with --scenario the drone and its tasks are added to (or replace its own "
                                  "in) that scenario.")
    i.add_argument("file", metavar="FILE.plan|FILE.waypoints")
    i.add_argument("--robot", required=True, help="the drone's id")
    i.add_argument("--scenario", default=None, metavar="BASE.yaml", help="a scenario to add the drone to")
    i.add_argument("--out", required=True, metavar="SCENARIO.yaml")
    i.set_defaults(handler=import_cli)
    e = ps.add_parser("export", help="a scenario robot's tasks → a .plan or .waypoints file",
                      description="Write one drone's tasks as a QGroundControl .plan (by the suffix .plan) or a "
                                  "QGC WPL 110 file (any other suffix).")
    e.add_argument("scenario", metavar="NAME|FILE")
    e.add_argument("--robot", required=True)
    e.add_argument("--out", required=True, metavar="FILE.plan|FILE.waypoints")
    e.add_argument("--origin", default=None, metavar="LAT,LON,ALT",
                   help="the world origin, for a scenario without world.origin")
    e.set_defaults(handler=export_cli)


def _report(warnings, what: str) -> None:
    if warnings:
        sys.stderr.write(f"{what}: {len(warnings)} warning{'s' if len(warnings) > 1 else ''}\n")
        for w in warnings:
            sys.stderr.write(f"  {w}\n")


def _duration(tasks, home_ned, world) -> float:
    """A generous run length for the tasks: each leg at its speed, climbs and descents at CLIMB_SPEED."""
    import numpy as np

    here, t = np.array(home_ned, dtype=float), 0.0
    for task in tasks:
        if task.type == "takeoff":
            t += task.altitude_m / CLIMB_SPEED + task.ramp_s
            here = np.array([here[0], here[1], world.ground_z - task.altitude_m])
        elif task.type in ("goto", "waypoints"):
            pts = [world.point(task.position, task.position_lla)] if task.type == "goto" else \
                list(world.points(task.waypoints, task.waypoints_lla, task.waypoints_ll))
            for p in pts:
                t += float(np.linalg.norm(p - here)) / task.speed
                here = p
        elif task.type == "survey":
            from shapely.geometry import Polygon

            poly = Polygon(world.polygon(task.polygon, task.polygon_ll))
            width = 2 * task.altitude_m * math.tan(math.radians(task.camera.hfov_deg) / 2) * (1 - task.side_overlap)
            t += (poly.area / width + 2 * poly.length) / task.speed + 2 * task.altitude_m / CLIMB_SPEED
        elif task.type in ("land", "return_to_launch"):
            height = world.ground_z - here[2]
            target = home_ned if task.type == "return_to_launch" else \
                world.point(task.position, task.position_lla, task.position_ll)
            if target is not None:
                t += float(np.linalg.norm(np.asarray(target)[:2] - here[:2])) / task.speed
                here = np.array([target[0], target[1], here[2]])
            t += max(height, 0.0) / 0.5 + 5.0  # the descent slows to 0.3 m/s near the ground
            here = np.array([here[0], here[1], world.ground_z])
    return DURATION_MARGIN * t + DURATION_EXTRA_S


def scenario_from_mission(mission, robot: str, base: dict | None = None, name: str = "imported-plan",
                          source: str = "mission"):
    """(scenario dict, warnings): the mission's tasks for ``robot``, landed at the mission's home, in a new
    scenario or added to ``base`` (the robot's own tasks there are replaced)."""
    from swarmgnc.mission.plan_files import mission_tasks
    from swarmgnc.mission.schema import parse_scenario
    from swarmgnc.mission.world import World

    lat, lon, alt = mission.home
    data = dict(base) if base else {"name": name, "description": f"imported from {source}", "seed": 0,
                                    "world": {}, "robots": [], "tasks": [],
                                    "run": {"duration_s": 60, "physics_hz": 1000, "guidance_hz": 50, "log_hz": 10}}
    world = dict(data.get("world") or {})
    world.setdefault("origin", {"lat_deg": lat, "lon_deg": lon, "alt_m": alt})
    data["world"] = world
    ground_alt = float(world["origin"].get("alt_m", 0.0)) - float(world.get("ground_z_m", 0.0))
    tasks, warnings = mission_tasks(mission, robot, ground_alt, source)
    if not tasks:
        raise UserError(f"{source}: no item swarmgnc can fly ({len(warnings)} skipped)")
    robots = [dict(r) for r in data.get("robots", [])]
    mine = next((r for r in robots if r.get("id") == robot), None)
    if mine is None:
        mine = {"id": robot, "kind": "quadrotor", "preset": "aero", "controller": "bs"}
        robots.append(mine)
    elif mine.get("kind") != "quadrotor":
        raise UserError(f"--robot: {robot!r} in the base scenario is a {mine.get('kind')}, not a quadrotor")
    mine["initial"] = {"position_ll": [lat, lon], "yaw_deg": 0.0}  # landed at the home
    data["robots"] = robots
    kept = []
    for t in data.get("tasks", []):
        t = dict(t)
        names = t.pop("robot", None)
        names = [names] if names is not None else list(t.get("robots", []))
        if robot in names:
            names.remove(robot)
            warnings.append(f"{source}: {robot} taken out of the base's {t.get('type')} task "
                            f"({'kept for ' + ', '.join(names) if names else 'dropped'}): the file's tasks replace it")
        if names:
            t["robots"] = names
            kept.append(t)
    data["tasks"] = kept + tasks
    scenario = parse_scenario(data, source)
    w = World(scenario)
    home_ned = w.initial_pose(next(r for r in scenario.robots if r.id == robot))[0]
    mine_tasks = [t for t in scenario.tasks if robot in t.robots]
    run = dict(data["run"])
    run["duration_s"] = max(float(run.get("duration_s", 0)), math.ceil(_duration(mine_tasks, home_ned, w)))
    data["run"] = run
    parse_scenario(data, source)
    return data, warnings


def import_cli(args) -> int:
    from swarmgnc.mission.plan_files import read_mission_file

    path = Path(args.file)
    mission = read_mission_file(path)
    base = None
    if args.scenario:
        try:
            base = yaml.safe_load(Path(args.scenario).read_text())
        except (OSError, yaml.YAMLError) as exc:
            raise UserError(f"{args.scenario}: cannot read the base scenario: {' '.join(str(exc).split())}") from None
        if not isinstance(base, dict):
            raise UserError(f"{args.scenario}: not a scenario (expected a mapping)")
    name = re.sub(r"[^A-Za-z0-9_.-]", "-", path.stem).strip(".") or "imported-plan"
    data, warnings = scenario_from_mission(mission, args.robot, base, name=name, source=str(path))
    header = f"# imported from {path} by `swarmgnc plan import`\n"
    header += "".join(f"# warning: {w}\n" for w in warnings)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(header + yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=110))
    _report(warnings, str(path))
    n = sum(1 for t in data["tasks"] if args.robot in ([t["robot"]] if "robot" in t else t.get("robots", [])))
    print(f"{out}: {n} tasks for {args.robot} ({len(warnings)} warnings)")
    return 0


def _origin(text: str) -> dict:
    try:
        lat, lon, alt = (float(v) for v in text.split(","))
    except ValueError:
        raise UserError(f"--origin: expected LAT,LON,ALT (three numbers), got {text!r}") from None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180 and math.isfinite(alt)):
        raise UserError(f"--origin: latitude/longitude out of range: {text!r}")
    return {"lat_deg": lat, "lon_deg": lon, "alt_m": alt}


def export_cli(args) -> int:
    from swarmgnc.mission.plan_files import write_mission_file
    from swarmgnc.mission.schema import Origin, load_scenario

    scenario = load_scenario(args.scenario)
    if args.origin is not None:
        scenario.world.origin = Origin(**_origin(args.origin))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    warnings = write_mission_file(scenario, args.robot, out)
    _report(warnings, str(out))
    print(f"{out}: {args.robot}'s tasks written ({len(warnings)} warnings)")
    return 0
