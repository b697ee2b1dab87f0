"""`swarmgnc launch` against `swarmgnc run` on missions nobody tuned: the safety battery's seeded generators
(`experiments.safety_battery`: antipodal swaps, pillar fields, wall gaps, intersections with a moving obstacle,
mixed teams kilometres from the origin on their own navigation in gusty wind, take-off–survey–land flights),
written as scenario files and run both ways; metrics.json must be equal (issue 12's lockstep, tried on inputs
the processes were not written for). Slow: whole missions, one process per robot.

    NUMBA_NUM_THREADS=1 PYTHONPATH=src python benchmarks/launch_vs_run_generated.py [--seeds N] [--seed0 S]
        [--families swap,far_start,...] [--max-robots N] [--keep DIR] [--json]

Missions with more robots than ``--max-robots`` are skipped (a launch starts a process per robot, each building
the whole scenario). Exit status 0 when every compared mission is equal.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from launch_vs_run import SRC, compare  # noqa: E402


def missions(families, seeds: int, seed0: int, max_robots: int):
    """(label, scenario dict) of each generated mission with at most ``max_robots`` robots."""
    sys.path.insert(0, SRC)
    from swarmgnc.experiments.safety_battery import FAMILIES, generate, schema_problem

    for family in families:
        if family not in FAMILIES:
            raise SystemExit(f"--families: unknown family {family!r} (known: {', '.join(FAMILIES)})")
        for seed in range(seed0, seed0 + seeds):
            mission = generate(family, seed)
            if schema_problem(mission) or len(mission.scenario["robots"]) > max_robots:
                continue
            yield f"{family}-{seed}", mission.scenario


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=2, help="missions per family (default 2)")
    ap.add_argument("--seed0", type=int, default=1000, help="first seed (default 1000: not the battery's own)")
    ap.add_argument("--families", default="swap,pillars,wall_gap,intersection,far_start,flight")
    ap.add_argument("--max-robots", type=int, default=8)
    ap.add_argument("--keep", type=Path, default=None, help="write the scenario files and run folders here")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        root = args.keep or Path(tmp)
        root.mkdir(parents=True, exist_ok=True)
        paths = []
        for label, scenario in missions(args.families.split(","), args.seeds, args.seed0, args.max_robots):
            path = root / f"{label}.yaml"
            path.write_text(yaml.safe_dump(scenario, sort_keys=False))
            paths.append(str(path))
        if not paths:
            raise SystemExit("no mission to compare (every one was over --max-robots)")
        rows = compare(paths, [], root, progress=not args.json)
    if args.json:
        print(json.dumps(rows, indent=2))
    return 0 if all(r["metrics_equal"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
