"""The safety battery (issue 10, SAFETY_SPEC §8): seeded missions nobody tuned, run with the safety layer and
with the paper's potential field alone, side by side, and an ORCA peer (``pyrvo``) on the antipodal swaps.

Each family is a generator ``seed -> Mission``: a scenario dict in the documented YAML schema (checked with
``mission.schema.parse_scenario``), the straight-line time of its slowest robot, and the parameters drawn.
The families:

* ``swap``: N = 2–64 drones on a circle each fly to the antipodal point; one altitude or two layers.
* ``pillars``: drones and ground robots cross a random field of vertical cylinders (0.02–0.1 per m²); a
  field is kept only if a grid BFS on the map inflated by the robot's radius finds a path for every robot.
* ``wall_gap``: a wall with one gap 2–5 robot diameters wide, with or without a pillar behind it.
* ``intersection``: cars and drones cross one intersection while an obstacle moves across it.
* ``far_start``: a mixed team starting 0.1–5 km from the scenario origin, positions in latitude/longitude,
  on its own navigation (``state_source: estimated``) in gusty wind.
* ``flight``: drones start on the ground, take off, survey an area and land (tasks ``takeoff``, ``survey``,
  ``land``); skipped with a "needs flight tasks" line while the schema does not know them.

Every mission runs twice: ``safety: {enabled: true}`` (swarmgnc with its layer) and ``{enabled: false}`` (the
paper's field alone). A family's table has, per variant: runs, robot–robot collisions, robot–obstacle
collisions, crashes, robots below ground, blocked robots, completion %, mission time over straight-line
time (median and 95th percentile, over completed runs) and the smallest separation (robot–robot clearance,
centre distance minus radii; 5th percentile over runs).
"""

from __future__ import annotations

import copy
import json
import math
import sys
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from swarmgnc.core.errors import UserError

FAMILIES = ("swap", "pillars", "wall_gap", "intersection", "far_start", "flight")
VARIANTS = (("layer", True, "swarmgnc (safety layer)"), ("field", False, "paper's field alone"))
# missions per family: the full run (1,000 in all) and --quick
FULL_COUNTS = {"swap": 250, "pillars": 250, "wall_gap": 200, "intersection": 150, "far_start": 100, "flight": 50}
QUICK_COUNTS = {"swap": 2, "pillars": 2, "wall_gap": 2, "intersection": 1, "far_start": 1, "flight": 1}
DRONE_R = 0.3  # the aero preset's body radius (m)
GROUND_R = {"indoor_diffdrive": 0.2, "outdoor_car": 0.5}
RATES = {"physics_hz": 1000, "guidance_hz": 50, "log_hz": 10}
COLUMNS = [("variant", "variant", ""), ("runs", "runs", ""), ("collisions", "robot–robot collisions", ""),
           ("obstacle_collisions", "robot–obstacle collisions", ""), ("crashes", "crashes", ""),
           ("below_ground", "robots below ground", ""), ("blocked", "blocked robots", ""),
           ("completion_pct", "completed %", ".1f"), ("time_ratio_median", "T / T_straight median", ".2f"),
           ("time_ratio_p95", "T / T_straight p95", ".2f"), ("min_separation_p5_m", "smallest separation p5 (m)", ".3f")]
NEEDS_FLIGHT_TASKS = "needs flight tasks"


@dataclass
class Mission:
    family: str
    seed: int
    scenario: dict
    straight_s: float  # the slowest robot's straight-line distance over its speed
    params: dict = field(default_factory=dict)


def _rng(family: str, seed: int) -> np.random.Generator:
    return np.random.default_rng([FAMILIES.index(family), int(seed)])


def _run_spec(duration: float) -> dict:
    return dict(RATES, duration_s=float(math.ceil(duration)), stop_when_done=True)


def _drone(rid, pos, source="mocap", yaw_deg=0.0, key="position"):
    return {"id": rid, "kind": "quadrotor", "preset": "aero", "initial": {key: [float(x) for x in pos],
            "yaw_deg": float(yaw_deg)}, "controller": "bs", "state_source": source}


def _ground(rid, pos, preset="indoor_diffdrive", source="mocap", yaw_deg=0.0, key="position"):
    return {"id": rid, "kind": "ground", "preset": preset, "initial": {key: [float(x) for x in pos],
            "yaw_deg": float(yaw_deg)}, "controller": "bs", "state_source": source}


def _goto(rid, pos, speed, key="position"):
    return {"type": "goto", "robot": rid, key: [float(x) for x in pos], "speed": float(round(speed, 3))}


def _heading_deg(a, b) -> float:
    return math.degrees(math.atan2(b[1] - a[1], b[0] - a[0]))


# ------------------------------------------------------------------------------------------- free path
def occupancy(obstacles: list[dict], bounds, inflate: float, cell: float = 0.25):
    """Boolean grid (north rows, east columns) of cells within ``inflate`` of a static circle or box
    (yaw 0), over ``bounds`` = (n_min, n_max, e_min, e_max); returns (grid, n_axis, e_axis)."""
    n0, n1, e0, e1 = bounds
    ns = np.arange(n0, n1 + 1e-9, cell)
    es = np.arange(e0, e1 + 1e-9, cell)
    N, E = np.meshgrid(ns, es, indexing="ij")
    grid = np.zeros(N.shape, dtype=bool)
    for o in obstacles:
        if o.get("path") is not None:
            continue  # moving: not part of the static map
        c = o["position"]
        if o.get("shape", "circle") == "circle":
            grid |= np.hypot(N - c[0], E - c[1]) <= o["radius"] + inflate
        elif o["shape"] == "box":
            hn, he = o["size"][0] / 2.0, o["size"][1] / 2.0
            dn = np.maximum(np.abs(N - c[0]) - hn, 0.0)
            de = np.maximum(np.abs(E - c[1]) - he, 0.0)
            grid |= np.hypot(dn, de) <= inflate
    return grid, ns, es


def free_path(obstacles: list[dict], start, goal, inflate: float, bounds, cell: float = 0.25) -> bool:
    """Whether a robot of radius ``inflate`` can get from ``start`` to ``goal`` (north, east) among the static
    obstacles: breadth-first search over the 8-connected free cells of the inflated occupancy grid."""
    grid, ns, es = occupancy(obstacles, bounds, inflate, cell)

    def cell_of(p):
        return int(round((p[0] - ns[0]) / cell)), int(round((p[1] - es[0]) / cell))

    s, g = cell_of(start), cell_of(goal)
    rows, cols = grid.shape
    for i, j in (s, g):
        if not (0 <= i < rows and 0 <= j < cols) or grid[i, j]:
            return False
    seen = np.zeros_like(grid)
    seen[s] = True
    queue = deque([s])
    steps = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]
    while queue:
        i, j = queue.popleft()
        if (i, j) == g:
            return True
        for di, dj in steps:
            a, b = i + di, j + dj
            # a diagonal step needs both side cells free, so that the path does not squeeze between corners
            if 0 <= a < rows and 0 <= b < cols and not grid[a, b] and not seen[a, b] \
                    and not (di and dj and (grid[i, b] or grid[a, j])):
                seen[a, b] = True
                queue.append((a, b))
    return False


# ------------------------------------------------------------------------------------------- families
def gen_swap(seed: int, n: int | None = None, layers: int | None = None, jitter: bool = True,
             speed: float | None = None) -> Mission:
    """N drones on a circle 10 m up each fly to the antipodal point (two layers: alternate drones 3 m higher)."""
    rng = _rng("swap", seed)
    n = int(n if n is not None else rng.choice([2, 4, 6, 8, 12, 16, 24, 32, 48, 64],
                                               p=[.12, .14, .12, .14, .12, .12, .08, .07, .05, .04]))
    layers = int(layers if layers is not None else rng.integers(1, 3))
    speed = float(speed if speed is not None else rng.uniform(1.5, 3.0))
    radius = max(6.0, 0.55 * n) * (rng.uniform(1.0, 1.3) if jitter else 1.0)
    phase = rng.uniform(0, 2 * math.pi) if jitter else 0.0
    robots, tasks = [], []
    for k in range(n):
        a = phase + 2 * math.pi * k / n + (rng.normal(0, 0.02) if jitter else 0.0)
        z = -10.0 - (3.0 if layers == 2 and k % 2 else 0.0)
        p0 = [radius * math.cos(a), radius * math.sin(a), z]
        p1 = [-p0[0], -p0[1], z]
        robots.append(_drone(f"d{k}", p0, yaw_deg=_heading_deg(p0, p1)))
        tasks.append(_goto(f"d{k}", p1, speed))
    straight = 2 * radius / speed
    sc = {"name": f"safety-swap-{seed}", "seed": int(seed), "robots": robots, "tasks": tasks,
          "run": _run_spec(3 * straight + 20)}
    return Mission("swap", seed, sc, straight, {"n": n, "layers": layers, "radius_m": radius, "speed": speed})


def _poisson_pillars(rng, box, density, r_range, min_gap):
    """Pillars in ``box`` = (n0, n1, e0, e1) by dart throwing: about ``density`` per m², kept apart by min_gap."""
    n0, n1, e0, e1 = box
    want = int(round(density * (n1 - n0) * (e1 - e0)))
    out = []
    for _ in range(30 * want):
        if len(out) >= want:
            break
        c = (rng.uniform(n0, n1), rng.uniform(e0, e1))
        r = rng.uniform(*r_range)
        if all(math.hypot(c[0] - o[0], c[1] - o[1]) >= r + o[2] + min_gap for o in out):
            out.append((c[0], c[1], r))
    return [{"id": f"p{i}", "shape": "circle", "position": [round(n, 3), round(e, 3), 0.0], "radius": round(r, 3)}
            for i, (n, e, r) in enumerate(out)]


def gen_pillars(seed: int) -> Mission:
    """Drones (3 m up) and ground robots cross a random pillar field from its south edge to its north edge."""
    rng = _rng("pillars", seed)
    for attempt in range(50):
        length, width = rng.uniform(25, 40), rng.uniform(16, 24)
        density = rng.uniform(0.02, 0.1)
        obstacles = _poisson_pillars(rng, (5.0, length - 5.0, -width / 2, width / 2), density, (0.2, 0.6), 1.6)
        n_drones, n_ground = int(rng.integers(1, 4)), int(rng.integers(1, 3))
        robots, tasks, legs = [], [], []
        lanes = rng.permutation(np.linspace(-width / 2 + 2, width / 2 - 2, n_drones + n_ground))
        goals = rng.permutation(lanes)
        ok = True
        bounds = (-2.0, length + 2.0, -width / 2 - 1.0, width / 2 + 1.0)
        for k in range(n_drones + n_ground):
            drone = k < n_drones
            rid = f"d{k}" if drone else f"g{k}"
            r = DRONE_R if drone else GROUND_R["indoor_diffdrive"]
            p0 = [0.0, float(lanes[k]), -3.0 if drone else 0.0]
            p1 = [length, float(goals[k]), p0[2]]
            if not free_path(obstacles, p0, p1, r + 0.1, bounds):
                ok = False
                break
            speed = rng.uniform(1.5, 3.0) if drone else rng.uniform(0.5, 1.2)
            robots.append(_drone(rid, p0, yaw_deg=_heading_deg(p0, p1)) if drone
                          else _ground(rid, p0, yaw_deg=_heading_deg(p0, p1)))
            tasks.append(_goto(rid, p1, speed))
            legs.append(math.dist(p0[:2], p1[:2]) / speed)
        if ok:
            break
    else:
        raise RuntimeError(f"pillars seed {seed}: no field with a free path in 50 draws")
    straight = max(legs)
    sc = {"name": f"safety-pillars-{seed}", "seed": int(seed), "world": {"obstacles": obstacles},
          "robots": robots, "tasks": tasks, "run": _run_spec(3 * straight + 20)}
    return Mission("pillars", seed, sc, straight, {"pillars": len(obstacles), "density_per_m2": density,
                                                   "drones": n_drones, "ground": n_ground, "attempts": attempt + 1})


def gen_wall_gap(seed: int) -> Mission:
    """A wall across the way with one gap 2–5 diameters of the largest robot wide; a pillar 3–6 m behind the
    gap in half of the missions. A drone or two and a ground robot go from one side to the other."""
    rng = _rng("wall_gap", seed)
    n_drones = int(rng.integers(1, 3))
    r_max = max(DRONE_R, GROUND_R["indoor_diffdrive"])
    for attempt in range(50):
        gap = rng.uniform(2.0, 5.0) * 2 * r_max
        gap_e = rng.uniform(-5, 5)
        wall_n, half, thick = 10.0, 15.0, 0.4
        obstacles = [
            {"id": "wall_w", "shape": "box", "position": [wall_n, round((-half + gap_e - gap / 2) / 2, 3), 0.0],
             "size": [thick, round(gap_e - gap / 2 + half, 3)]},
            {"id": "wall_e", "shape": "box", "position": [wall_n, round((half + gap_e + gap / 2) / 2, 3), 0.0],
             "size": [thick, round(half - gap_e - gap / 2, 3)]},
        ]
        behind = bool(rng.integers(0, 2))
        if behind:
            obstacles.append({"id": "pillar", "shape": "circle", "radius": round(rng.uniform(0.3, 0.8), 3),
                              "position": [round(wall_n + rng.uniform(3, 6), 3), round(gap_e + rng.uniform(-0.5, 0.5), 3),
                                           0.0]})
        robots, tasks, legs = [], [], []
        bounds = (-2.0, 22.0, -half - 3, half + 3)
        ok = True
        for k in range(n_drones + 1):
            drone = k < n_drones
            rid = f"d{k}" if drone else "g0"
            r = DRONE_R if drone else GROUND_R["indoor_diffdrive"]
            p0 = [0.0, rng.uniform(-8, 8), -2.0 if drone else 0.0]
            p1 = [20.0, rng.uniform(-8, 8), p0[2]]
            if not free_path(obstacles, p0, p1, r + 0.05, bounds, cell=0.1):
                ok = False
                break
            speed = rng.uniform(1.0, 2.5) if drone else rng.uniform(0.5, 1.0)
            robots.append(_drone(rid, p0, yaw_deg=_heading_deg(p0, p1)) if drone
                          else _ground(rid, p0, yaw_deg=_heading_deg(p0, p1)))
            tasks.append(_goto(rid, p1, speed))
            legs.append(math.dist(p0[:2], p1[:2]) / speed)
        if ok and min(math.dist(robots[a]["initial"]["position"][:2], robots[b]["initial"]["position"][:2])
                      for a in range(len(robots)) for b in range(a)) > 1.5:
            break
    else:
        raise RuntimeError(f"wall_gap seed {seed}: no layout with a free path in 50 draws")
    straight = max(legs)
    sc = {"name": f"safety-wall-gap-{seed}", "seed": int(seed), "world": {"obstacles": obstacles},
          "robots": robots, "tasks": tasks, "run": _run_spec(4 * straight + 30)}
    return Mission("wall_gap", seed, sc, straight, {"gap_m": gap, "gap_diameters": gap / (2 * r_max),
                                                    "pillar_behind": behind, "drones": n_drones})


def gen_intersection(seed: int) -> Mission:
    """Two cars and two drones (5 m up) cross one intersection at right angles, timed to meet there, while an
    obstacle (a vehicle, as tall as a column or 3 m) drives back and forth through it along the diagonal."""
    rng = _rng("intersection", seed)
    robots, tasks, legs = [], [], []
    meet = rng.uniform(6, 10)  # when each would reach the centre flying straight
    for k, (kind, axis) in enumerate((("car", 0), ("car", 1), ("drone", 0), ("drone", 1))):
        speed = rng.uniform(1.5, 3.0)
        dist = speed * meet
        sign = 1.0 if rng.integers(0, 2) else -1.0
        lane = rng.uniform(1.0, 2.0) * (1 if axis == 0 else -1)  # keep right of the centre line
        z = -5.0 if kind == "drone" else 0.0
        p0 = [-sign * dist, lane, z] if axis == 0 else [lane, -sign * dist, z]
        p1 = [sign * dist, lane, z] if axis == 0 else [lane, sign * dist, z]
        rid = f"c{k}" if kind == "car" else f"d{k}"
        robots.append(_ground(rid, p0, preset="outdoor_car", yaw_deg=_heading_deg(p0, p1)) if kind == "car"
                      else _drone(rid, p0, yaw_deg=_heading_deg(p0, p1)))
        tasks.append(_goto(rid, p1, speed))
        legs.append(2 * dist / speed)
    reach = rng.uniform(12, 18)
    tall = bool(rng.integers(0, 2))
    obstacle = {"id": "vehicle", "shape": "circle", "radius": round(rng.uniform(0.8, 1.5), 3),
                "path": {"waypoints": [[-reach, reach, 0.0], [reach, -reach, 0.0]],
                         "speed": round(rng.uniform(1.0, 2.5), 3), "mode": "back_and_forth"}}
    if not tall:
        obstacle["height"] = 3.0
    straight = max(legs)
    sc = {"name": f"safety-intersection-{seed}", "seed": int(seed), "world": {"obstacles": [obstacle]},
          "robots": robots, "tasks": tasks, "run": _run_spec(3 * straight + 20)}
    return Mission("intersection", seed, sc, straight, {"meet_s": meet, "obstacle_tall": tall})


def gen_far_start(seed: int) -> Mission:
    """Two to four cars and one or two drones starting 0.1–5 km from the origin (latitude/longitude), on their
    own navigation in gusty wind; each goes 30–60 m."""
    import pymap3d

    rng = _rng("far_start", seed)
    lat0, lon0 = rng.uniform(-60, 60), rng.uniform(-170, 170)
    dist, bearing = rng.uniform(100, 5000), rng.uniform(0, 2 * math.pi)
    cn, ce = dist * math.cos(bearing), dist * math.sin(bearing)
    n_cars, n_drones = int(rng.integers(2, 5)), int(rng.integers(1, 3))
    robots, tasks, legs = [], [], []
    heading = rng.uniform(0, 2 * math.pi)
    for k in range(n_cars + n_drones):
        car = k < n_cars
        rid = f"c{k}" if car else f"d{k}"
        alt = 0.0 if car else rng.uniform(5, 10)
        side = (k - (n_cars + n_drones - 1) / 2) * 4.0  # 4 m apart across the direction of travel
        p0 = [cn - side * math.sin(heading), ce + side * math.cos(heading), -alt]
        go = rng.uniform(30, 60)
        p1 = [p0[0] + go * math.cos(heading), p0[1] + go * math.sin(heading), p0[2]]
        lla0 = [float(x) for x in pymap3d.ned2geodetic(*p0, lat0, lon0, 0.0)]
        lla1 = [float(x) for x in pymap3d.ned2geodetic(*p1, lat0, lon0, 0.0)]
        speed = rng.uniform(1.5, 3.0) if car else rng.uniform(2.0, 4.0)
        yaw = math.degrees(heading)
        robots.append(_ground(rid, lla0[:2], preset="outdoor_car", source="estimated", yaw_deg=yaw, key="position_ll")
                      if car else _drone(rid, lla0, source="estimated", yaw_deg=yaw, key="position_lla"))
        tasks.append(_goto(rid, lla1, speed, key="position_lla"))
        legs.append(go / speed)
    mean = rng.uniform(0, 3.0)
    wind_dir = rng.uniform(0, 2 * math.pi)
    sigma = rng.uniform(0.3, 1.2)
    world = {"origin": {"lat_deg": lat0, "lon_deg": lon0, "alt_m": 0.0},
             "wind": {"mean": [mean * math.cos(wind_dir), mean * math.sin(wind_dir), 0.0], "gust_model": "dryden",
                      "gust_sigma": [sigma, sigma, 0.5 * sigma], "gust_scale": [20.0, 20.0, 10.0]}}
    straight = max(legs)
    sc = {"name": f"safety-far-start-{seed}", "seed": int(seed), "world": world, "robots": robots, "tasks": tasks,
          "run": _run_spec(3 * straight + 40)}
    return Mission("far_start", seed, sc, straight, {"distance_m": dist, "cars": n_cars, "drones": n_drones,
                                                     "wind_mean_mps": mean, "gust_sigma_mps": sigma})


def climb_descent_s(alt: float) -> float:
    """The least time of a takeoff to ``alt`` and a landing from it: the climb at PX4's takeoff speed, the
    descent along the land task's profile (mission.flight_tasks.descent_speed_at: 1.5 m/s high up, 0.7 m/s
    below 5 m, 0.3 m/s below 1 m) and the landed hold before the task is done."""
    from swarmgnc.mission import flight_tasks as F

    hs = np.linspace(0.0, alt, 2001)
    speeds = np.array([F.descent_speed_at(float(h)) for h in hs])
    descent = float(np.sum(0.5 * (1 / speeds[1:] + 1 / speeds[:-1]) * np.diff(hs)))
    return alt / F.TAKEOFF_SPEED + descent + F.LANDED_HOLD_S


def gen_flight(seed: int) -> Mission:
    """Two or three drones on the ground 3 m apart take off, survey a 40–80 m × 30–60 m area 10–15 m up
    together and land."""
    rng = _rng("flight", seed)
    n = int(rng.integers(2, 4))
    ln, we = rng.uniform(40, 80), rng.uniform(30, 60)
    off = (rng.uniform(10, 20), rng.uniform(-10, 10))
    poly = [[off[0], off[1]], [off[0] + ln, off[1]], [off[0] + ln, off[1] + we], [off[0], off[1] + we]]
    alt = rng.uniform(10, 15)
    speed = rng.uniform(3.0, 5.0)
    ids = [f"d{k}" for k in range(n)]
    robots = [_drone(rid, [0.0, 3.0 * k, 0.0]) for k, rid in enumerate(ids)]
    tasks = [{"type": "takeoff", "robots": ids, "altitude_m": round(alt, 2)},
             {"type": "survey", "robots": ids, "polygon": [[round(a, 2), round(b, 2)] for a, b in poly],
              "altitude_m": round(alt, 2), "speed": round(speed, 2), "split": "balanced"},
             {"type": "land", "robots": ids}]
    # straight-line time: a lawnmower over each drone's share at the camera's lane spacing, plus the way there
    # and back, the climb and the descent (climb_descent_s)
    hfov = math.radians(73.7)
    lane = 2 * alt * math.tan(hfov / 2) * 0.8
    share = ln * we / n
    straight = share / lane / speed + 2 * math.hypot(*off) / speed + climb_descent_s(alt)
    sc = {"name": f"safety-flight-{seed}", "seed": int(seed), "robots": robots, "tasks": tasks,
          "run": _run_spec(3 * straight + 60)}
    return Mission("flight", seed, sc, straight, {"drones": n, "area_m2": ln * we, "altitude_m": alt})


GENERATORS = {"swap": gen_swap, "pillars": gen_pillars, "wall_gap": gen_wall_gap, "intersection": gen_intersection,
              "far_start": gen_far_start, "flight": gen_flight}


def generate(family: str, seed: int) -> Mission:
    return GENERATORS[family](seed)


def with_safety(scenario: dict, enabled: bool) -> dict:
    data = copy.deepcopy(scenario)
    data["safety"] = dict(data.get("safety", {}), enabled=bool(enabled))
    return data


def schema_problem(mission: Mission) -> str | None:
    """Why the schema refuses the mission (None if it parses); for ``flight`` while the schema has no
    takeoff/land tasks, a line starting with "needs flight tasks"."""
    from swarmgnc.mission.schema import parse_scenario

    try:
        parse_scenario(with_safety(mission.scenario, True), mission.scenario["name"])
    except UserError as exc:
        if mission.family == "flight":
            return f"{NEEDS_FLIGHT_TASKS}: takeoff, survey, land ({exc})"
        return str(exc)
    return None


# ------------------------------------------------------------------------------------------- running
def mission_result(engine, verdict) -> tuple[bool, float | None, float | None]:
    """(completed, start, mission time) of a finished run. Completed: every robot's every task done for its own
    reason (a crashed robot's task ends too, with reason "crashed": that is not a completed mission), nobody
    crashed or blocked. The time runs from the first task start (a robot on its own navigation waits for
    nav_ready first: the wait is not part of the route) to the last task's end; for ``flight`` it includes the
    takeoff and the landing, which its straight-line time includes too."""
    starts = [ev.t for ev in engine.events if ev.kind == "task_start"]
    failed = any(ev.kind == "task_done" and (ev.data or {}).get("reason") in ("crashed", "blocked")
                 for ev in engine.events)
    completed = bool(engine.completed) and not failed and verdict["crashes"] == 0 and verdict["blocked"] == 0
    start = min(starts) if starts else None
    done = engine.done_at - start if completed and engine.done_at is not None and start is not None else None
    return completed, start, done


def run_mission(mission: Mission, layer: bool) -> dict:
    """Run one mission with the safety layer on or off; one row of results (counts from the engine's outcome)."""
    from swarmgnc.mission.metrics import outcome
    from swarmgnc.mission.schema import parse_scenario
    from swarmgnc.sim.engine import MissionEngine

    row = {"family": mission.family, "seed": mission.seed, "layer": bool(layer), "params": mission.params,
           "straight_s": mission.straight_s}
    t0 = time.perf_counter()
    try:
        sc = parse_scenario(with_safety(mission.scenario, layer), mission.scenario["name"])
        engine = MissionEngine(sc)
        record = engine.run()
    except Exception as exc:  # noqa: BLE001 - one broken mission is a row, not the end of the battery
        row.update(error=f"{type(exc).__name__}: {' '.join(str(exc).split())}", wall_s=time.perf_counter() - t0)
        return row
    verdict = outcome(engine, record)
    n = len(engine.ids)
    completed, start, done = mission_result(engine, verdict)
    row.update({k: verdict[k] for k in ("collisions", "obstacle_collisions", "crashes", "below_ground", "blocked",
                                       "deadlocks", "success", "status")})
    row.update(completed=completed, engine_completed=bool(engine.completed), start_s=start, mission_time_s=done,
               time_ratio=(done / mission.straight_s) if done is not None else None,
               min_separation_m=float(np.min(engine.min_clear_robot)) if n > 1 else None,
               min_obstacle_clearance_m=(float(np.min(engine.min_clear_obstacle))
                                         if engine.world.obstacle_specs else None),
               n_robots=n, simulated_s=float(engine.end_t), wall_s=time.perf_counter() - t0)
    return row


def _job(args):
    mission, layer = args
    return run_mission(mission, layer)


def _percentile(values, q):
    v = [x for x in values if x is not None and math.isfinite(x)]
    return float(np.percentile(v, q)) if v else None


def summarise(rows: list[dict]) -> dict:
    """Per variant of one family's rows: the table's numbers."""
    out = {}
    for key, layer, label in VARIANTS:
        mine = [r for r in rows if r["layer"] == layer and "error" not in r]
        errors = [r for r in rows if r["layer"] == layer and "error" in r]
        out[key] = {
            "variant": label, "runs": len(mine), "errors": len(errors),
            **{k: int(sum(r[k] for r in mine)) for k in ("collisions", "obstacle_collisions", "crashes", "below_ground",
                                                        "blocked")},
            "runs_with_contact": int(sum(1 for r in mine if r["collisions"] + r["obstacle_collisions"] > 0)),
            "completion_pct": 100.0 * sum(r["completed"] for r in mine) / len(mine) if mine else None,
            "success_pct": 100.0 * sum(r["success"] for r in mine) / len(mine) if mine else None,
            "time_ratio_median": _percentile([r["time_ratio"] for r in mine], 50),
            "time_ratio_p95": _percentile([r["time_ratio"] for r in mine], 95),
            "min_separation_p5_m": _percentile([r["min_separation_m"] for r in mine], 5),
            "min_separation_min_m": _percentile([r["min_separation_m"] for r in mine], 0),
        }
    return out


def run_battery(counts: dict | None = None, quick: bool = False, jobs: int = 1, seed0: int = 0,
                progress: bool = True, families=FAMILIES) -> dict:
    """Generate and run the missions (``counts`` per family; default the full or the quick plan) through a
    process pool of ``jobs``; returns {"families": {family: {"summary", "rows", "skipped"}}, ...}."""
    plan = dict(counts or (QUICK_COUNTS if quick else FULL_COUNTS))
    missions, skipped = [], {}
    for fam in families:
        n = plan.get(fam, 0)
        for s in range(seed0, seed0 + n):
            m = generate(fam, s)
            problem = schema_problem(m)
            if problem is not None:
                skipped.setdefault(fam, problem)
                continue
            missions.append(m)
    jobs_list = [(m, layer) for m in missions for _, layer, _ in VARIANTS]
    # big teams first, so that the pool does not end on one long mission
    jobs_list.sort(key=lambda j: -len(j[0].scenario["robots"]) * j[0].straight_s)
    t0 = time.perf_counter()
    rows = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(jobs_list), unit="run", desc="safety battery", file=sys.stderr, leave=False)
    if jobs > 1 and len(jobs_list) > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as pool:
            futures = [pool.submit(_job, j) for j in jobs_list]
            for f in as_completed(futures):
                rows.append(f.result())
                if bar is not None:
                    bar.update(1)
    else:
        for j in jobs_list:
            rows.append(_job(j))
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    rows.sort(key=lambda r: (FAMILIES.index(r["family"]), r["seed"], not r["layer"]))
    result = {"plan": plan, "quick": quick, "jobs": jobs, "seed0": seed0, "missions": len(missions),
              "runs": len(rows), "wall_s": time.perf_counter() - t0, "families": {}}
    for fam in families:
        fam_rows = [r for r in rows if r["family"] == fam]
        result["families"][fam] = {"summary": summarise(fam_rows) if fam_rows else None, "rows": fam_rows,
                                   "skipped": skipped.get(fam)}
    layer_rows = [r for r in rows if r["layer"] and "error" not in r]
    result["overall"] = summarise(rows) if rows else None
    result["overall_missions_layer"] = len(layer_rows)
    return result


# ------------------------------------------------------------------------------------------- ORCA peer
ORCA_TAU_S = 2.0  # time horizon: with 5 s, exact swaps of 4-16 agents stalled in a symmetric deadlock
ORCA_PERTURB_MPS = 0.1  # RVO2's examples perturb the preferred velocity; their 1e-4 m/s left N = 16 stalled
ORCA_MARGIN_M = 0.02  # added to the agents' radius: ORCA's velocities lie on ∂ORCA and graze at r_A + r_B


def orca_swap(n: int, radius: float, speed: float, circle_radius: float, dt: float = 0.05, t_max: float = 120.0,
              tolerance: float = 0.3, seed: int = 0) -> dict:
    """The antipodal swap for RVO2's ORCA (``pyrvo``): holonomic agents of ``radius`` (+ ORCA_MARGIN_M in the
    solver) at ``speed``; preferred velocity towards the goal (slowing inside the last step), perturbed by
    ORCA_PERTURB_MPS in a seeded direction. Completion: every agent within ``tolerance`` of its goal
    (swarmgnc's goto tolerance). Separation: the smallest clearance, centre distance − 2 × radius."""
    import pyrvo

    rng = np.random.default_rng(seed)
    sim = pyrvo.RVOSimulator()
    sim.set_time_step(dt)
    # neighbour distance, max neighbours, time horizon (agents), time horizon (obstacles), radius, max speed
    sim.set_agent_defaults(15.0, 10, ORCA_TAU_S, ORCA_TAU_S, radius + ORCA_MARGIN_M, speed)
    goals = []
    for k in range(n):
        a = 2 * math.pi * k / n
        p = (circle_radius * math.cos(a), circle_radius * math.sin(a))
        sim.add_agent(p)
        goals.append((-p[0], -p[1]))
    goals = np.array(goals)
    min_clear = math.inf
    done_t = None
    steps = int(round(t_max / dt))
    for k in range(steps + 1):
        pos = np.array([sim.get_agent_position(i).to_tuple() for i in range(n)])
        if n > 1:
            d = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=2)
            d[np.diag_indices(n)] = np.inf
            min_clear = min(min_clear, float(d.min()) - 2 * radius)
        gap = np.linalg.norm(goals - pos, axis=1)
        if np.all(gap <= tolerance):
            done_t = k * dt
            break
        if k == steps:
            break
        for i in range(n):
            to = goals[i] - pos[i]
            dist = gap[i]
            v = to / dist * min(speed, dist / dt) if dist > 1e-9 else np.zeros(2)
            ang = rng.uniform(0, 2 * math.pi)
            v = v + ORCA_PERTURB_MPS * np.array([math.cos(ang), math.sin(ang)])
            sim.set_agent_pref_velocity(i, (float(v[0]), float(v[1])))
        sim.do_step()
    return {"completion_s": done_t, "min_separation_m": min_clear if n > 1 else None, "completed": done_t is not None}


def run_peer(ns=(8, 16, 32), speed: float = 2.0, jobs: int = 1, progress: bool = True) -> list[dict]:
    """ORCA beside swarmgnc (layer on and off) on the exact antipodal swaps (one layer, no jitter) of N drones."""
    rows = []
    missions = [gen_swap(0, n=n, layers=1, jitter=False, speed=speed) for n in ns]
    jobs_list = [(m, layer) for m in missions for _, layer, _ in VARIANTS]
    if jobs > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as pool:
            runs = list(pool.map(_job, jobs_list))
    else:
        runs = [_job(j) for j in jobs_list]
    for m in missions:
        n, r_circle = m.params["n"], m.params["radius_m"]
        on = next(r for r in runs if r["params"]["n"] == n and r["layer"])
        off = next(r for r in runs if r["params"]["n"] == n and not r["layer"])
        orca = orca_swap(n, DRONE_R, speed, r_circle)
        t_on = on.get("mission_time_s")
        rows.append({"n": n, "circle_radius_m": r_circle, "speed": speed, "straight_s": m.straight_s,
                     "layer_time_s": t_on, "layer_min_separation_m": on.get("min_separation_m"),
                     "layer_collisions": on.get("collisions"),
                     "field_time_s": off.get("mission_time_s"), "field_min_separation_m": off.get("min_separation_m"),
                     "field_collisions": off.get("collisions"),
                     "orca_time_s": orca["completion_s"], "orca_min_separation_m": orca["min_separation_m"],
                     "time_over_orca": (t_on / orca["completion_s"]) if t_on and orca["completion_s"] else None})
        if progress:
            print(f"  peer N = {n}: done", file=sys.stderr, flush=True)
    return rows


PEER_COLUMNS = [("n", "N", ""), ("straight_s", "straight-line s", ".1f"), ("layer_time_s", "swarmgnc (layer) s", ".1f"),
                ("layer_min_separation_m", "swarmgnc sep m", ".3f"), ("layer_collisions", "swarmgnc collisions", ""),
                ("field_time_s", "field alone s", ".1f"), ("field_min_separation_m", "field sep m", ".3f"),
                ("field_collisions", "field collisions", ""), ("orca_time_s", "ORCA s", ".1f"),
                ("orca_min_separation_m", "ORCA sep m", ".3f"), ("time_over_orca", "swarmgnc / ORCA time", ".2f")]


# ------------------------------------------------------------------------------------------- output
def family_table(fam: str, entry: dict) -> str:
    from swarmgnc.io.tables import markdown_table

    if entry["summary"] is None:
        return f"### {fam}\n\nskipped: {entry['skipped'] or 'no missions'}\n"
    rows = [entry["summary"][key] for key, _, _ in VARIANTS]
    text = f"### {fam}\n\n" + markdown_table(rows, COLUMNS) + "\n"
    errors = sum(r["errors"] for r in rows)
    if errors:
        text += f"\n{errors} runs failed to run (see safety.json, rows with \"error\").\n"
    if entry["skipped"]:
        text += f"\nsome missions skipped: {entry['skipped']}\n"
    return text


def battery_markdown(result: dict, peer: list[dict] | None = None) -> str:
    from swarmgnc.io.tables import markdown_table

    lines = ["# Safety battery", "",
             f"{result['missions']} missions × 2 variants = {result['runs']} runs "
             f"({'quick' if result['quick'] else 'full'} plan, seeds from {result['seed0']}, {result['jobs']} jobs, "
             f"{result['wall_s']:.0f} s wall). Time ratio: mission time (first task start to last task end) over the "
             "slowest robot's straight-line time (distance / commanded speed; flight: with the climb and the "
             "landing profile), completed runs only (completed: every task done, no crash, nobody blocked). Separation: robot–robot clearance (centre distance − radii), the run's minimum; "
             "p5 over runs.", ""]
    for fam, entry in result["families"].items():
        lines.append(family_table(fam, entry))
    if result.get("overall"):
        lines += ["### all families", "", markdown_table([result["overall"][k] for k, _, _ in VARIANTS], COLUMNS), ""]
    if peer:
        lines += ["## ORCA peer (antipodal swaps, one layer, exact)", "",
                  "ORCA: RVO2 via pyrvo, holonomic agents of the drones' radius at the same speed, dt = 0.05 s, "
                  f"time horizon {ORCA_TAU_S:g} s, radius + {ORCA_MARGIN_M:g} m in the solver, preferred velocity "
                  f"perturbed by {ORCA_PERTURB_MPS:g} m/s; completion when every agent is within 0.3 m of its goal.", "",
                  markdown_table(peer, PEER_COLUMNS), ""]
    return "\n".join(lines)


def write_outputs(result: dict, peer, out_dir: Path) -> list[Path]:
    from swarmgnc.core.serialize import json_safe

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    md = out_dir / "safety.md"
    md.write_text(battery_markdown(result, peer) + "\n")
    js = out_dir / "safety.json"
    js.write_text(json.dumps(json_safe({"battery": result, "orca_peer": peer}), indent=1) + "\n")
    return [md, js]


def bench_safety(quick: bool = False, runs: int | None = None, jobs: int = 1, out_dir: Path | None = None,
                 peer: bool = True, progress: bool = True, printer=print, seed0: int = 0,
                 families=FAMILIES) -> tuple[list[dict], dict, list]:
    """``swarmgnc bench --only safety``: the battery (``runs`` missions in all, spread over the families in the
    full plan's proportions; default 1,000, or the quick plan), the ORCA peer, tables printed and written to
    ``out_dir`` (runs/bench-safety); ``seed0``: the first seed of every family (fresh missions: any other
    value); ``families``: a subset. Returns (bench result rows, battery result, peer rows)."""
    from swarmgnc.experiments.benchmarks import result as bench_row

    if runs is not None:
        total = sum(FULL_COUNTS.values())
        counts = {f: max(1, round(runs * c / total)) for f, c in FULL_COUNTS.items()}
    else:
        counts = None
    unknown = [f for f in families if f not in FAMILIES]
    if unknown:
        raise UserError(f"safety battery: unknown family {unknown[0]!r} (known: {', '.join(FAMILIES)})")
    res = run_battery(counts, quick=quick, jobs=jobs, seed0=int(seed0), progress=progress, families=tuple(families))
    peer_rows = run_peer((4, 8) if quick else (8, 16, 32), jobs=jobs, progress=progress) if peer else None
    out_dir = Path(out_dir or "runs/bench-safety")
    files = write_outputs(res, peer_rows, out_dir)
    if printer is not None:
        printer(battery_markdown(res, peer_rows))
        printer("wrote " + ", ".join(str(f) for f in files))
    rows = []
    for fam, entry in res["families"].items():
        if entry["summary"] is None:
            rows.append(bench_row(f"safety_{fam}", None, "", 0, f"skipped: {entry['skipped']}"))
            continue
        for key, _, label in VARIANTS:
            s = entry["summary"][key]
            contacts = s["collisions"] + s["obstacle_collisions"] + s["crashes"] + s["below_ground"]
            rows.append(bench_row(f"safety_{fam}_{key}", contacts, "contacts", 0,
                                  f"{label}: {s['runs']} runs, {s['collisions']} robot-robot + "
                                  f"{s['obstacle_collisions']} robot-obstacle collisions, {s['crashes']} crashes, "
                                  f"{s['below_ground']} below ground; "
                                  + (f"{s['completion_pct']:.1f} % completed" if s["runs"] else "no run ran")
                                  + (f"; {s['errors']} runs failed to run" if s["errors"] else ""),
                                  **{k: v for k, v in s.items() if k != "variant"}))
    for p in peer_rows or []:
        rows.append(bench_row("safety_swap_vs_orca", p["layer_time_s"], "s", p["n"],
                              f"antipodal swap of {p['n']} drones: swarmgnc (layer) completion time; ORCA beside",
                              peer="ORCA (pyrvo)", peer_value=p["orca_time_s"], ratio=p["time_over_orca"],
                              **{k: v for k, v in p.items() if k not in ("n",)}))
    return rows, res, peer_rows
