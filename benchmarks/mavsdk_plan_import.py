"""Interop check: the mission files ``swarmgnc plan export`` writes, read by MAVSDK's own importers.

Needs MAVSDK-Python 4 (the native binding) next to swarmgnc, in a separate venv so the main environment's
packages stay as they are::

    python -m venv --system-site-packages /tmp/mavsdk-venv && /tmp/mavsdk-venv/bin/pip install mavsdk==4.1.0
    PYTHONPATH=src /tmp/mavsdk-venv/bin/python benchmarks/mavsdk_plan_import.py

For each file it compares MAVSDK's MissionRaw items (``import_qgroundcontrol_mission`` for a .plan,
``import_mission_planner_mission`` for a WPL file, whose line 0, the home, MAVSDK also reads as an item) with
the items swarmgnc reads back: the same commands,
frames and positions (lat/lon at MAVLink's 1e-7 degree, altitude to 1 mm). MissionRaw needs a connected
system: a MAVSDK instance configured as an autopilot on a local UDP port stands in for the vehicle.
Exit status 1 on any difference.
"""

from __future__ import annotations

import math
import sys
import tempfile
from pathlib import Path

from swarmgnc.mission import plan_files as pf
from swarmgnc.mission.schema import load_scenario, parse_scenario

PORT = 14655
ROUTE = {"name": "route", "world": {"origin": {"lat_deg": 47.3977, "lon_deg": 8.5456, "alt_m": 488.0}},
         "robots": [{"id": "d1", "kind": "quadrotor", "preset": "aero", "initial": {"position": [0, 0, 0]}}],
         "tasks": [{"type": "takeoff", "robot": "d1", "altitude_m": 10},
                   {"type": "waypoints", "robot": "d1", "waypoints": [[60, 0, -15], [80, -40, -15]], "speed": 4},
                   {"type": "land", "robot": "d1", "position": [10, -40, 0]},
                   {"type": "takeoff", "robot": "d1", "altitude_m": 5},
                   {"type": "return_to_launch", "robot": "d1"}],
         "run": {"duration_s": 100}}


def flat_items(mission):
    for e in mission.entries:
        yield from (e.items if isinstance(e, pf.Survey) else [e])


def mission_raw():
    from mavsdk.component_type import ComponentType
    from mavsdk.mavsdk import Configuration, Mavsdk
    from mavsdk.plugins.mission_raw.mission_raw import MissionRaw

    vehicle = Mavsdk(Configuration.create_with_component_type(ComponentType.AUTOPILOT))
    vehicle.add_any_connection(f"udpout://127.0.0.1:{PORT}")
    gcs = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    gcs.add_any_connection(f"udpin://0.0.0.0:{PORT}")
    system = gcs.first_autopilot(10.0)
    if system is None:
        raise SystemExit("no MAVSDK autopilot seen on the local port")
    return MissionRaw(system), (vehicle, gcs)


def compare(ours, theirs) -> list[str]:
    problems = []
    if len(ours) != len(theirs):
        problems.append(f"{len(ours)} items here, {len(theirs)} in MAVSDK")
    for a, b in zip(ours, theirs):
        lat, lon, alt = a.params[4:7]
        x = 0 if not math.isfinite(lat) else round(lat * 1e7)
        y = 0 if not math.isfinite(lon) else round(lon * 1e7)
        same = (a.command, a.frame) == (b.command, b.frame) and abs(x - b.x) <= 1 and abs(y - b.y) <= 1 and \
            (not math.isfinite(alt) or abs(alt - b.z) < 1e-3)
        if not same:
            problems.append(f"{a.where}: here {a.command}/{a.frame} {x} {y} {alt:.3f}; "
                            f"MAVSDK {b.command}/{b.frame} {b.x} {b.y} {b.z:.3f}")
    return problems


def main() -> int:
    raw, _keep = mission_raw()
    cases = [(load_scenario("paper-survey-3"), "d1"), (parse_scenario(ROUTE), "d1")]
    failed = 0
    with tempfile.TemporaryDirectory() as tmp:
        for scenario, robot in cases:
            for suffix in (".plan", ".waypoints"):
                path = Path(tmp) / f"{scenario.name}-{robot}{suffix}"
                pf.write_mission_file(scenario, robot, path)
                ours = list(flat_items(pf.read_mission_file(path)))
                if suffix == ".plan":
                    theirs = raw.import_qgroundcontrol_mission(str(path)).mission_items
                else:  # MAVSDK reads line 0, the home, as an item too (ArduPilot's convention)
                    theirs = raw.import_mission_planner_mission(str(path)).mission_items
                    home = pf.read_mission_file(path).home
                    if theirs and (theirs[0].command, round(theirs[0].x - home[0] * 1e7)) == (pf.NAV_WAYPOINT, 0):
                        theirs = theirs[1:]
                problems = compare(ours, theirs)
                failed += bool(problems)
                print(f"{path.name:28} {len(ours):3} items here, {len(theirs):3} in MAVSDK: "
                      f"{'same' if not problems else 'DIFFERENT'}")
                for p in problems[:5]:
                    print(f"    {p}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
