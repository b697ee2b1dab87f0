"""``swarmgnc bench [--quick] [--json] [--only NAME ...] [--out DIR]``: the benchmark suite.

Prints each figure with its setup as it arrives, then the machine; with ``--json`` prints only
``{"machine": {...}, "results": [...]}`` on stdout (progress goes to stderr). The results are also written
to ``DIR/bench.json`` and the scaling figure to ``DIR/scaling.png``.
"""

from __future__ import annotations

import sys


def add_commands(sub) -> None:
    from swarmgnc.experiments.benchmarks import BENCHMARKS

    p = sub.add_parser("bench", help="speed benchmarks (RotorPy side by side, scaling, start-up)",
                       description="Speed benchmarks: medians over repeated runs after a warm-up. "
                                   "RotorPy is compared if installed (pip install 'swarmgnc[bench]').")
    p.add_argument("--quick", action="store_true", help="small teams and short runs (about a minute)")
    p.add_argument("--json", action="store_true", help="print the results as JSON only")
    p.add_argument("--only", action="append", choices=BENCHMARKS, metavar="NAME",
                   help=f"run only this benchmark (repeatable; one of {', '.join(BENCHMARKS)})")
    p.add_argument("--out", default="runs/bench", help="folder for bench.json and scaling.png (default: runs/bench)")
    p.set_defaults(handler=run_cli)


def run_cli(args) -> int:
    from swarmgnc.core.paths import prepare_out_dir
    from swarmgnc.experiments.benchmarks import dumps, format_machine, format_result, run_benchmarks

    out = prepare_out_dir(args.out)
    stream = sys.stderr if args.json else sys.stdout

    def show(row):
        print(format_result(row), file=stream, flush=True)

    payload = run_benchmarks(args.only, quick=args.quick, out_dir=out, on_result=show)
    text = dumps(payload)
    (out / "bench.json").write_text(text + "\n")
    if args.json:
        print(text)
    else:
        print(format_machine(payload["machine"]))
        print(f"results: {out / 'bench.json'}")
    failed = [r["name"] for r in payload["results"] if r["setup"].startswith("failed:")]
    return 1 if failed else 0
