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


def loop_main(doc: str, name: str, build, steps_of, controllers, setup: str, argv=None) -> int:
    """The command line of the one-robot loop scripts: median physics steps/s of ``build(controller, seed)``
    runs after a warm-up that compiles the kernels; ``steps_of(sim)`` reads the physics steps a run took;
    ``setup`` is formatted with ``controller``, ``seconds`` and ``repeats``."""
    import statistics
    import time

    ap = argparse.ArgumentParser(description=doc.strip().splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--controller", default="bs", choices=list(controllers))
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    build(args.controller).run(1.0)  # compile / load the cache
    rates = []
    for seed in range(args.repeats):
        sim = build(args.controller, seed)
        t0 = time.perf_counter()
        sim.run(args.seconds)
        rates.append(steps_of(sim) / (time.perf_counter() - t0))
    value = statistics.median(rates)
    row = result(f"{name}_{args.controller}", value, "physics steps/s", 1,
                 setup.format(controller=args.controller.upper(), seconds=args.seconds, repeats=args.repeats),
                 real_time_factor=value / 1000.0, runs=rates)
    if args.json:
        print(dumps({"machine": machine_info(), "results": [row]}))
    else:
        print(row["setup"])
        print(f"  {value:,.0f} physics steps/s  (real-time factor {value / 1000.0:.0f}×)")
    return 0
