"""The safety battery (issue 10): seeded missions in six families, each run with swarmgnc's safety layer and
with the paper's potential field alone, and ORCA (pyrvo) on the antipodal swaps beside swarmgnc.

    python benchmarks/safety_battery.py [--quick] [--runs N] [--jobs J] [--seed0 S] [--families F,...]
                                        [--out DIR] [--no-peer]

The same as ``swarmgnc bench --only safety``; tables printed and written to DIR (default runs/bench-safety).
"""

from __future__ import annotations

import argparse

from swarmgnc.experiments.safety_battery import FAMILIES, bench_safety


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a handful of missions per family")
    ap.add_argument("--runs", type=int, default=None, help="missions in all (default 1,000)")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes")
    ap.add_argument("--seed0", type=int, default=0, help="first seed of every family (fresh missions: another value)")
    ap.add_argument("--families", default=",".join(FAMILIES), help="comma-separated subset of " + ", ".join(FAMILIES))
    ap.add_argument("--out", default="runs/bench-safety", help="folder for safety.md and safety.json")
    ap.add_argument("--no-peer", action="store_true", help="skip the ORCA peer")
    args = ap.parse_args(argv)
    families = tuple(f.strip() for f in args.families.split(",") if f.strip())
    bench_safety(quick=args.quick, runs=args.runs, jobs=args.jobs, out_dir=args.out, peer=not args.no_peer,
                 seed0=args.seed0, families=families)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
