"""Robots lost at seeded random times (issue 12, item 5, "tried on inputs you did not write"): for each case a
seeded generator picks which robot dies and when (uniform over 10–90 % of the mission as `swarmgnc run` flies
it without a fault), and the scenario runs in one process with that ``robot_lost`` fault. Reported per case:
who got the work (or why nobody did), coverage, collisions, crashes, how the lost body's failsafe ended.

    NUMBA_NUM_THREADS=1 PYTHONPATH=src python benchmarks/failover_random.py [--cases N] [--seed S] [--json] [NAME ...]

Default scenarios: paper-survey-3 (three drones, a survey split three ways) and paper-ugv-patrol (two cars, a
patrol route each).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

SRC = str(Path(__file__).resolve().parents[1] / "src")


def run_case(sc, faults):
    from swarmgnc.mission import metrics as mission_metrics
    from swarmgnc.sim.engine import MissionEngine

    sc = sc.model_copy(update={"faults": faults})
    engine = MissionEngine(sc)
    record = engine.run()
    return mission_metrics.compute(engine, record)


def main(argv=None) -> int:
    sys.path.insert(0, SRC)
    from swarmgnc.mission.schema import RobotLostFault, load_scenario

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", default=["paper-survey-3", "paper-ugv-patrol"])
    ap.add_argument("--cases", type=int, default=5)
    ap.add_argument("--seed", type=int, default=12)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    rows = []
    for name in args.names:
        sc = load_scenario(name)
        t0 = time.perf_counter()
        base = run_case(sc, [])
        span = base["mission"]["simulated_s"]
        rows.append({"scenario": name, "case": "no fault", "robot": "", "at_s": None,
                     **_outcome(base, None), "wall_s": round(time.perf_counter() - t0, 1)})
        rng = np.random.default_rng([args.seed, len(name)])
        ids = [r.id for r in sc.robots]
        for k in range(args.cases):
            rid = ids[int(rng.integers(len(ids)))]
            at = round(float(rng.uniform(0.1, 0.9) * span), 2)
            t0 = time.perf_counter()
            m = run_case(sc, [RobotLostFault(type="robot_lost", robot=rid, at_s=at)])
            rows.append({"scenario": name, "case": k, "robot": rid, "at_s": at, **_outcome(m, rid),
                         "wall_s": round(time.perf_counter() - t0, 1)})
            if not args.json:
                print(_line(rows[-1]), flush=True)
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        print("\n| scenario | case | robot lost | at (s) | work to | coverage | collisions | crashes | failsafe | "
              "end height (m) | completed | simulated (s) |")
        print("|---|---|---|---|---|---|---|---|---|---|---|---|")
        for r in rows:
            print(_line(r))
    return 0


def _outcome(m, rid) -> dict:
    lost = m.get("robots_lost", {}).get(rid, {}) if rid else {}
    moved = lost.get("reassigned", [])
    to = ", ".join(f"{x['to']} ({x.get('photos', x['waypoints'])})" if "to" in x else f"none: {x['why']}"
                   for x in moved) or ("–" if rid else "")
    cov = m["mission"].get("coverage_fraction")
    return {"to": to, "coverage": None if cov is None else round(cov, 4), "collisions": m["outcome"]["collisions"],
            "crashes": m["outcome"]["crashes"], "failsafe": lost.get("failsafe_phase", ""),
            "end_height_m": None if not rid else round(lost.get("end_height_m") or 0.0, 2),
            "completed": m["mission"]["completed"], "simulated_s": round(m["mission"]["simulated_s"], 1)}


def _line(r) -> str:
    keys = ("scenario", "case", "robot", "at_s", "to", "coverage", "collisions", "crashes", "failsafe", "end_height_m",
            "completed", "simulated_s")
    return "| " + " | ".join("–" if r[k] is None else str(r[k]) for k in keys) + " |"


if __name__ == "__main__":
    raise SystemExit(main())
