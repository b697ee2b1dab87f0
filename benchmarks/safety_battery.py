"""The safety battery (issue 10): seeded missions in six families, each run with swarmgnc's safety layer and
with the paper's potential field alone, and ORCA (pyrvo) on the antipodal swaps beside swarmgnc.

    python benchmarks/safety_battery.py [--quick] [--runs N] [--jobs J] [--out DIR] [--no-peer]

The same as ``swarmgnc bench --only safety``; tables printed and written to DIR (default runs/bench-safety).
"""

from __future__ import annotations

import argparse

from swarmgnc.experiments.safety_battery import bench_safety


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a handful of missions per family")
    ap.add_argument("--runs", type=int, default=None, help="missions in all (default 1,000)")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes")
    ap.add_argument("--out", default="runs/bench-safety", help="folder for safety.md and safety.json")
    ap.add_argument("--no-peer", action="store_true", help="skip the ORCA peer")
    args = ap.parse_args(argv)
    bench_safety(quick=args.quick, runs=args.runs, jobs=args.jobs, out_dir=args.out, peer=not args.no_peer)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
