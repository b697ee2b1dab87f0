"""``swarmgnc sweep``: Monte Carlo over seeds and grids over scenario fields (see ``swarmgnc.experiments.sweep``)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from swarmgnc.core.errors import UserError


def _set_arg(text: str):
    from swarmgnc.experiments.sweep import parse_set

    try:
        return parse_set(text)
    except UserError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_commands(sub) -> None:
    from swarmgnc.core.argtypes import nonnegative_int, positive_int

    p = sub.add_parser(
        "sweep", help="Monte Carlo over seeds and grids over scenario fields, aggregated",
        description="Run a scenario over seeds (Monte Carlo) and over a grid of field values (--set), in local "
                    "processes or on Dask, and write runs.csv, aggregate.csv (mean, std, p5/p50/p95, worst of every "
                    "metric per grid point), summary.md and sweep.png. No per-run files. Exit status: 0 all runs ran, 1 some "
                    "failed (listed in summary.md), 2 a bad option or field (nothing ran), 130 interrupted (what "
                    "finished is written).")
    p.add_argument("scenario", metavar="NAME|FILE", help="a shipped scenario (see `swarmgnc scenarios`) or a YAML file")
    p.add_argument("--seeds", type=positive_int, default=10, help="seeds per grid point (default 10)")
    p.add_argument("--seed0", type=nonnegative_int, default=None,
                   help="first seed; the seeds are seed0, seed0+1, ... (default: the scenario's seed)")
    p.add_argument("--set", dest="sets", type=_set_arg, action="append", default=[], metavar="PATH=V1,V2,...",
                   help="grid over a scenario field, e.g. robots.tracker.guidance.k_p_xy=1,2,3 (robots by id, "
                        "tasks by index: tasks.2.speed=0.5,1); several --set make a full grid")
    p.add_argument("--jobs", type=positive_int, default=None, help="worker processes (default: the core count)")
    p.add_argument("--executor", choices=("local", "dask"), default="local",
                   help="local processes (default) or Dask distributed")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="Dask scheduler address (tcp://host:8786); without it a LocalCluster on 127.0.0.1")
    p.add_argument("--out", default=None, help="output folder (default: runs/sweep-<scenario name>)")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary on the terminal")
    p.set_defaults(handler=sweep_cli)


def sweep_cli(args) -> int:
    from swarmgnc.core.paths import prepare_out_dir
    from swarmgnc.experiments import sweep

    if args.scheduler and args.executor != "dask":
        raise UserError("--scheduler: only with --executor dask")
    plan = sweep.load_plan(args.scenario, args.sets, args.seeds, args.seed0)  # every grid point checked here
    out_dir = prepare_out_dir(args.out if args.out is not None else Path("runs") / f"sweep-{plan.name}")
    if not args.quiet:
        print(f"{plan.name}: {len(plan.grid)} grid point(s) × {len(plan.seeds)} seed(s) = {plan.n_runs} runs "
              + (f"on the Dask cluster at {args.scheduler}" if args.scheduler else
                 f"on {args.jobs or sweep.default_jobs()} {'Dask' if args.executor == 'dask' else 'local'} worker(s)"))
    result, finished = None, []
    try:
        result = sweep.run_sweep(plan, executor=args.executor, jobs=args.jobs, scheduler=args.scheduler,
                                 progress=not args.quiet, on_row=finished.append)
    finally:
        # whatever finished is kept, also when the sweep stopped on an error of its own (a lost scheduler)
        if result is None and finished:
            partial = sweep.SweepResult(plan, sorted(finished, key=lambda r: (r["grid"], r["seed"])),
                                        interrupted=True, executor=args.executor, jobs=args.jobs or 0)
            sweep.write_outputs(partial, out_dir)
    files = sweep.write_outputs(result, out_dir)
    if not args.quiet:
        print(Path(files[2]).read_text().split("\n## Failed runs")[0].strip())
        print("wrote " + ", ".join(str(f) for f in files))
    if result.failed:
        first = result.failed[0]
        sys.stderr.write(f"swarmgnc: {len(result.failed)} of {len(result.rows)} runs failed "
                         f"(first: grid {first['grid']} seed {first['seed']}: {first['error']}); "
                         f"see {out_dir / 'summary.md'}\n")
    if result.interrupted:
        sys.stderr.write(f"swarmgnc: interrupted after {len(result.rows)} of {plan.n_runs} runs; "
                         f"{out_dir} holds them\n")
        return 130
    return 1 if result.failed else 0
