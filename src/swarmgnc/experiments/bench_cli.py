"""``swarmgnc bench [--quick] [--json] [--only NAME ...] [--out DIR] [--runs N] [--jobs J]``: the benchmark suite.

Prints each figure with its setup as it arrives, then the machine; with ``--json`` prints only
``{"machine": {...}, "results": [...]}`` on stdout (progress goes to stderr). The results are also written
to ``DIR/bench.json`` and the scaling figure to ``DIR/scaling.png``.

``--only safety`` (never part of the default set) runs the safety battery instead
(``experiments.safety_battery``): seeded missions in six families, each with the safety layer and with the
paper's field alone, and the ORCA peer on the antipodal swaps; its tables are printed and written to
``runs/bench-safety/`` (``safety.md``, ``safety.json``; ``--out DIR`` writes them to DIR).
"""

from __future__ import annotations

import sys


def add_commands(sub) -> None:
    from swarmgnc.core.argtypes import positive_int
    from swarmgnc.experiments.benchmarks import BENCHMARKS, EXTRA_BENCHMARKS

    p = sub.add_parser("bench", help="speed benchmarks (RotorPy side by side, scaling, start-up) and the safety "
                                     "battery (--only safety)",
                       description="Speed benchmarks: medians over repeated runs after a warm-up. "
                                   "RotorPy is compared if installed (pip install 'swarmgnc[bench]'). "
                                   "--only safety runs the safety battery: 1,000 seeded missions (--quick: a "
                                   "handful per family) with the safety layer and with the paper's field alone, "
                                   "and ORCA (pyrvo) on the antipodal swaps; tables in runs/bench-safety/.")
    p.add_argument("--quick", action="store_true", help="small teams and short runs (about a minute)")
    p.add_argument("--json", action="store_true", help="print the results as JSON only")
    names = BENCHMARKS + EXTRA_BENCHMARKS
    p.add_argument("--only", action="append", choices=names, metavar="NAME",
                   help=f"run only this benchmark (repeatable; one of {', '.join(names)}; safety only when named)")
    p.add_argument("--out", default=None, help="folder for bench.json and scaling.png (default: runs/bench; the "
                                               "safety battery's tables: runs/bench-safety)")
    p.add_argument("--runs", type=positive_int, default=None,
                   help="safety battery: missions in all, spread over the families (default 1,000; --quick: 9)")
    p.add_argument("--jobs", type=positive_int, default=1, help="safety battery: worker processes (default 1)")
    p.add_argument("--seed0", type=int, default=0, help="safety battery: first seed of each family (default 0; "
                                                        "another range gives missions never run before)")
    p.add_argument("--families", default=None, help="safety battery: only these families, comma-separated")
    p.set_defaults(handler=run_cli)


def run_cli(args) -> int:
    from swarmgnc.core.paths import prepare_out_dir
    from swarmgnc.experiments.benchmarks import dumps, format_machine, format_result, run_benchmarks

    from pathlib import Path

    only = list(args.only or [])
    safety = "safety" in only
    speed = [n for n in only if n != "safety"]
    out = prepare_out_dir(args.out if args.out is not None else ("runs/bench-safety" if safety and not speed
                                                                 else "runs/bench"))
    stream = sys.stderr if args.json else sys.stdout

    def show(row):
        print(format_result(row), file=stream, flush=True)

    if speed or not safety:
        payload = run_benchmarks(speed or None, quick=args.quick, out_dir=out, on_result=show)
    else:
        from swarmgnc.experiments.benchmarks import machine_info

        payload = {"machine": machine_info(), "results": []}
    if safety:
        from swarmgnc.experiments.benchmarks import bench_safety

        safety_out = out if args.out is not None or not speed else prepare_out_dir(Path("runs/bench-safety"))
        families = tuple(f.strip() for f in args.families.split(",") if f.strip()) if args.families else None
        payload["results"] += bench_safety(quick=args.quick, out_dir=safety_out, runs=args.runs, jobs=args.jobs,
                                           printer=lambda text: print(text, file=stream, flush=True),
                                           seed0=args.seed0, families=families)
    text = dumps(payload)
    (out / "bench.json").write_text(text + "\n")
    if args.json:
        print(text)
    else:
        print(format_machine(payload["machine"]))
        print(f"results: {out / 'bench.json'}")
    failed = [r["name"] for r in payload["results"] if r["setup"].startswith("failed:")]
    return 1 if failed else 0
