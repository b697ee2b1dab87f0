"""Shared pieces of the benchmark scripts in this folder.

The machinery lives in the package (``swarmgnc.experiments.benchmarks``: machine facts, median-of-repeats
timing, peak memory, result rows, JSON) so that ``swarmgnc bench`` can use it from an installed package;
this module re-exports it and gives each script the same command line:

    python benchmarks/NAME.py [--quick] [--json] [--out DIR]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from swarmgnc.experiments.benchmarks import (  # noqa: F401 - re-exported for the scripts
    Timing, dumps, format_machine, format_result, machine_info, peak_rss_mb, result, run_benchmarks,
    side_by_side, time_repeats)


def main(name: str, doc: str | None, argv=None) -> int:
    """Run the benchmark ``name`` and print its figures (text, or JSON with ``--json``)."""
    ap = argparse.ArgumentParser(description=(doc or name).strip().splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small teams and short runs")
    ap.add_argument("--json", action="store_true", help='print {"machine": ..., "results": [...]}')
    ap.add_argument("--out", default="runs/bench", help="folder for figures (default: runs/bench)")
    args = ap.parse_args(argv)
    show = None if args.json else (lambda row: print(format_result(row), flush=True))
    payload = run_benchmarks([name], quick=args.quick, out_dir=Path(args.out), on_result=show)
    if args.json:
        print(dumps(payload))
    else:
        print(format_machine(payload["machine"]))
    return 0
