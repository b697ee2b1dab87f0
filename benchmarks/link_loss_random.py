"""Radio links cut on missions nobody tuned (issue 12, item 5, "tried on inputs you did not write"): a seeded
generator writes each case's scenario — 2 to 8 drones far from the scenario's origin (up to 3 km, anywhere on
Earth), in a ring whose drones cross at its centre (symmetric), in parallel lanes or at random, a takeoff, one
to three waypoints each and a landing — and cuts the links of one to three of them: during the takeoff, on the
route or in the landing, two at the same instant in the symmetric cases, for good or for a while (a gap
shorter than the timeout must go unnoticed), with the return or the land action. Each case runs in one process (``swarmgnc run`` stands in for both ends of a link).

A case passes when nothing is unsafe (collisions, crashes, below the ground), every cut robot was noticed
``timeout_s`` after its cut and ended its failsafe landed (with ``return``: within 1.5 m of its launch point,
or of the spot beside it that a ``landing_moved`` event names when a teammate stood on it), a cut shorter than
the timeout went unnoticed, and every other robot completed its tasks. The table says what went wrong.

    NUMBA_NUM_THREADS=1 PYTHONPATH=src python benchmarks/link_loss_random.py [--cases N] [--seed S] [--json]

Exit status 1 if any case failed. ``tests/test_link_loss.py`` runs one generated case.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

SRC = str(Path(__file__).resolve().parents[1] / "src")
LAYOUTS = ("ring", "lanes", "random")
PHASES = ("takeoff", "route", "landing")


def generate(seed: int, case: int) -> dict:
    """Case ``case`` of ``seed``: the scenario as a dict (no faults yet) and how to cut its links."""
    rng = np.random.default_rng([seed, case])
    n = int(rng.integers(2, 9))
    layout = LAYOUTS[case % len(LAYOUTS)]
    far = rng.uniform(-3000.0, 3000.0, size=2)  # the team's centre, NE metres from the origin
    alt = float(rng.uniform(3.0, 15.0))
    speed = float(rng.uniform(2.0, 5.0))
    robots, routes = [], []
    for k in range(n):
        if layout == "ring":  # all cross the centre to the opposite side: a symmetric meeting
            r = float(rng.uniform(8.0, 25.0)) if k == 0 else robots[0]["_r"]
            a = 2 * np.pi * k / n
            start = far + r * np.array([np.cos(a), np.sin(a)])
            route = [far - r * np.array([np.cos(a), np.sin(a)])]
        elif layout == "lanes":
            start = far + np.array([0.0, 5.0 * (k - (n - 1) / 2)])
            route = [start + np.array([float(rng.uniform(20.0, 60.0)), 0.0])]
        else:
            start = far + rng.uniform(-20.0, 20.0, size=2)
            route = [far + rng.uniform(-40.0, 40.0, size=2) for _ in range(int(rng.integers(1, 4)))]
        robot = {"id": f"d{k + 1}", "kind": "quadrotor", "preset": "aero",
                 "initial": {"position": [round(float(start[0]), 3), round(float(start[1]), 3), 0.0]},
                 "state_source": "mocap" if rng.random() < 0.7 else "estimated"}
        if layout == "ring":
            robot["_r"] = r
        robots.append(robot)
        routes.append([[round(float(p[0]), 3), round(float(p[1]), 3), -alt] for p in route])
    for robot in robots:
        robot.pop("_r", None)
    ids = [r["id"] for r in robots]
    tasks = [{"type": "takeoff", "robots": ids, "altitude_m": round(alt, 2)}]
    tasks += [{"type": "waypoints", "robots": [rid], "speed": round(speed, 2), "waypoints": route}
              for rid, route in zip(ids, routes)]
    tasks.append({"type": "land", "robots": ids})
    origin = {"lat_deg": round(float(rng.uniform(-60.0, 60.0)), 6), "lon_deg": round(float(rng.uniform(-180, 180)), 6),
              "alt_m": round(float(rng.uniform(0.0, 2000.0)), 1)}
    scenario = {"name": f"link-loss-{seed}-{case}", "seed": int(seed), "world": {"origin": origin},
                "robots": robots, "tasks": tasks,
                "link_loss": {"action": "return" if rng.random() < 0.7 else "land",
                              "hold_s": round(float(rng.uniform(0.0, 6.0)), 1)},
                "run": {"duration_s": 400.0, "physics_hz": 500, "guidance_hz": 50, "log_hz": 10}}
    cuts = int(rng.integers(1, min(3, n) + 1))
    victims = [str(v) for v in rng.choice(ids, size=cuts, replace=False)]
    together = layout == "ring" and cuts >= 2  # a symmetric case: its cuts at one instant, in one phase
    phases = [PHASES[int(rng.integers(3))] for _ in victims]
    # a cut for good, or for a while: shorter than the 3 s timeout is no link loss at all (nobody may notice)
    for_s = [None if rng.random() < 0.6 else round(float(rng.choice([rng.uniform(0.5, 2.5), rng.uniform(3.5, 20.0)])), 1)
             for _ in victims]
    plan = {"victims": victims, "phase": phases[:1] * cuts if together else phases,
            "u": [float(rng.uniform(0.1, 0.9)) for _ in victims], "for_s": for_s, "together": together}
    return {"scenario": scenario, "plan": plan, "layout": layout}


def _phase_windows(record, rid) -> dict:
    """When robot ``rid`` was in its takeoff, on its route and landing, from a run without faults."""
    starts = {e.data["task"]: e.t for e in record.events if e.robot_id == rid and e.kind == "task_start"}
    ends = {e.data["task"]: e.t for e in record.events if e.robot_id == rid and e.kind == "task_done"}
    return {"takeoff": (0.0, ends.get("takeoff", 5.0)),
            "route": (starts.get("waypoints", 5.0), ends.get("waypoints", 10.0)),
            "landing": (starts.get("land", 10.0), ends.get("land", 12.0) - 0.2)}


def run_case(case: dict) -> dict:
    from swarmgnc.mission import metrics as mission_metrics
    from swarmgnc.mission.schema import Scenario
    from swarmgnc.sim.engine import MissionEngine

    sc = Scenario.model_validate(case["scenario"])
    engine = MissionEngine(sc)
    base = engine.run()
    base_m = mission_metrics.compute(engine, base)
    plan = case["plan"]
    faults, cut_at = [], {}
    for k, rid in enumerate(plan["victims"]):
        lo, hi = _phase_windows(base, rid)[plan["phase"][k]]
        u = plan["u"][0] if plan["together"] else plan["u"][k]
        at = round(lo + u * max(hi - lo, 0.0), 2)
        cut_at[rid] = at
        fault = {"type": "link_lost", "robot": rid, "at_s": at}
        if plan["for_s"][k] is not None:
            fault["for_s"] = plan["for_s"][k]
        faults.append(fault)
    if plan["together"]:  # the same instant for all: the first victim's
        first = cut_at[plan["victims"][0]]
        for f in faults:
            f["at_s"] = cut_at[f["robot"]] = first
    cut = Scenario.model_validate({**case["scenario"], "faults": faults,
                                   "run": {**case["scenario"]["run"],
                                           "duration_s": float(base_m["mission"]["simulated_s"]) + 120.0}})
    engine = MissionEngine(cut)
    record = engine.run()
    m = mission_metrics.compute(engine, record)
    moved = {e.robot_id: e.data["to"] for e in record.events if e.kind == "landing_moved"}  # the last, per robot
    end_xy = {rid: [float(x) for x in tr.p[-1, :2]] for rid, tr in record.robots.items()}
    return {"base": base_m, "cut": m, "faults": faults, "cut_at": cut_at, "moved": moved, "end_xy": end_xy,
            "timeout_s": cut.link_loss.timeout_s, "action": cut.link_loss.action}


def verdict(case: dict, got: dict) -> list[str]:
    """What went wrong in a case (empty: it passed)."""
    m, o = got["cut"], got["cut"]["outcome"]
    bad = []
    for key in ("collisions", "obstacle_collisions", "crashes", "below_ground"):
        if o[key]:
            bad.append(f"{o[key]} {key.replace('_', ' ')}")
    lost = m.get("robots_lost", {})
    brief = {f["robot"] for f in got["faults"] if f.get("for_s") is not None and f["for_s"] < got["timeout_s"]}
    for rid in brief:  # a gap shorter than the timeout: no failsafe, its own tasks done
        if rid in lost:
            bad.append(f"{rid}: lost over a {next(f['for_s'] for f in got['faults'] if f['robot'] == rid)} s gap")
        elif not m["robots"][rid]["completed"]:
            bad.append(f"{rid}: did not complete after a brief gap")
    for rid, at in got["cut_at"].items():
        if rid in brief:
            continue
        info = lost.get(rid)
        if info is None:
            bad.append(f"{rid}: its cut at {at} s was not noticed")
            continue
        if abs(info["t"] - (at + got["timeout_s"])) > 0.05:
            bad.append(f"{rid}: noticed at {info['t']:.2f} s, cut at {at} s")
        if info.get("crashed") or info.get("failsafe_phase") != "landed":
            bad.append(f"{rid}: failsafe ended {info.get('failsafe_phase')}" + (" (crashed)" if info.get("crashed") else ""))
        if (info.get("end_height_m") or 0.0) > 0.2:
            bad.append(f"{rid}: ended {info['end_height_m']:.2f} m up")
        home_m = info.get("end_from_launch_m") or 0.0
        if got["action"] == "return" and home_m > 1.5:
            # its launch point taken (a teammate landed there): it lands beside it instead (``landing_moved``)
            spot = got["moved"].get(rid)
            if spot is None or np.hypot(*(np.subtract(got["end_xy"][rid], spot))) > 1.5:
                bad.append(f"{rid}: landed {home_m:.2f} m from its launch point")
    for rid, r in m["robots"].items():
        if rid not in got["cut_at"] and not r["completed"]:
            bad.append(f"{rid} (not cut) did not complete")
    return bad


def _row(k: int, case: dict, got: dict, bad: list[str], wall: float) -> dict:
    m = got["cut"]
    return {"case": k, "layout": case["layout"], "robots": len(case["scenario"]["robots"]),
            "cuts": ", ".join(f"{f['robot']}@{f['at_s']}" + (f"+{f['for_s']}" if "for_s" in f else "")
                              for f in got["faults"]),
            "phases": ", ".join(case["plan"]["phase"]), "action": got["action"],
            "min_separation_m": round(m["mission"]["min_separation_m"], 2), "collisions": m["outcome"]["collisions"],
            "crashes": m["outcome"]["crashes"], "passed": not bad, "why": "; ".join(bad), "wall_s": round(wall, 1)}


def main(argv=None) -> int:
    sys.path.insert(0, SRC)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=12)
    ap.add_argument("--seed", type=int, default=14)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    rows = []
    keys = ("case", "layout", "robots", "cuts", "phases", "action", "min_separation_m", "collisions", "crashes",
            "passed", "why", "wall_s")
    if not args.json:
        print("| " + " | ".join(keys) + " |\n|" + "---|" * len(keys), flush=True)
    for k in range(args.cases):
        case = generate(args.seed, k)
        t0 = time.perf_counter()
        got = run_case(case)
        bad = verdict(case, got)
        rows.append(_row(k, case, got, bad, time.perf_counter() - t0))
        if not args.json:
            print("| " + " | ".join(str(rows[-1][key]) for key in keys) + " |", flush=True)
    failed = sum(not r["passed"] for r in rows)
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        print(f"\n{len(rows) - failed} of {len(rows)} cases passed")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
