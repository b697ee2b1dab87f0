"""Monte Carlo and grid sweeps over a scenario (issue #6, "Sweeps").

A sweep takes one scenario document (the YAML as a dict), a grid of overrides (every combination of the
``--set path=v1,v2,...`` values) and a list of seeds. Each grid point × each seed is one run: the worker applies
the overrides, validates the scenario, runs ``MissionEngine`` with no output files and returns the run's
metrics flattened into one row of plain numbers and strings (``mission.collisions``, ``robots.tracker.mse_xy``,
…). Runs go to local processes (``ProcessPoolExecutor``) or to a Dask distributed cluster; nothing compiled
crosses a process boundary, only the document, the overrides, the seed and the row.

Reproducibility: the rows are sorted by (grid point, seed) before aggregating and every run is deterministic
in (scenario, seed), so the same seeds give bit-identical aggregates whatever the executor and job count. The
same seeds are used at every grid point (common random numbers), so differences between grid points are not
blurred by different noise draws.

Aggregation per grid point and metric (``aggregate``): count of runs with a number, count missing (None, NaN
or ±inf — e.g. an obstacle clearance with no obstacles), mean, sample standard deviation (ddof = 1; none for a
single value), the 5th/50th/95th percentiles (numpy's linear interpolation) and the worst case. Worst is the
maximum, except for metrics where lower is worse (``worst_is_min``: separations, clearances, coverage,
completion, photos), where it is the minimum. Booleans count as 0/1 (the mean of ``completed`` is the success
rate). A missing event count (``mission.events.<kind>``) is 0, not missing. The scenario's published figures
(``paper_*``) are constants, kept in ``runs.csv`` but not aggregated; failed runs are excluded from the
aggregates and listed.
"""

from __future__ import annotations

import copy
import csv
import itertools
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

from swarmgnc.core.errors import UserError
from swarmgnc.core.paths import prepare_out_dir

# Metric-name fragments for which a smaller value is the worse one (the worst case is the minimum).
LOWER_IS_WORSE = ("separation", "clearance", "coverage", "completed", "photos")

# Columns of runs.csv written before the metrics.
RUN_COLUMNS = ("grid", "seed", "status", "error", "wall_s")

# The statistics of aggregate.csv, in order.
STATS = ("count", "n_missing", "mean", "std", "p5", "p50", "p95", "worst")

# Key metrics for summary.md and the figure, in order of preference (robot-level ones per robot id).
KEY_MISSION_METRICS = ("completed", "mission_time_s", "collisions", "obstacle_collisions", "min_separation_m",
                       "min_obstacle_clearance_m", "coverage_fraction", "photos")
KEY_ROBOT_METRICS = ("mse_xy", "mse_z", "mse_vxy", "cross_track_rmse_m", "formation_distance_dev_rms_frac")
SUMMARY_MAX_ROBOTS = 10


# ---------------------------------------------------------------------------------------------- --set paths


@dataclass(frozen=True)
class SetSpec:
    """One ``--set``: a dotted path into the scenario document and the values it takes in the grid."""

    path: str
    values: tuple


def split_values(text: str) -> list[str]:
    """Split ``v1,v2,...`` on the commas outside brackets, so that list values (``[1,2,0]``) stay whole."""
    parts, depth, current = [], 0, []
    for ch in text:
        if ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        if ch == "," and depth == 0:
            parts.append("".join(current))
            current = []
        else:
            current.append(ch)
    parts.append("".join(current))
    return [p.strip() for p in parts]


def parse_set(text: str) -> SetSpec:
    """Parse ``path=v1,v2,...``. Each value is read as YAML (``1`` an int, ``0.5`` a float, ``true`` a bool,
    ``[1, 2, 0]`` a list, anything else a string)."""
    import yaml

    if "=" not in text:
        raise UserError(f"--set {text}: expected path=value1,value2,...")
    path, _, rhs = text.partition("=")
    path = path.strip()
    keys = path.split(".")
    if not path or any(not k.strip() for k in keys):
        raise UserError(f"--set {text}: empty key in the path {path!r}")
    if keys[0] == "seed":
        raise UserError(f"--set {text}: the seeds are given by --seeds and --seed0, not --set")
    raw = split_values(rhs)
    if any(not r for r in raw):
        raise UserError(f"--set {text}: empty value (give path=v1,v2,...)")
    values = []
    for r in raw:
        try:
            values.append(yaml.safe_load(r))
        except yaml.YAMLError:
            raise UserError(f"--set {text}: cannot read the value {r!r}") from None
    return SetSpec(path, tuple(values))


def _step(node, key: str, where: str, create: bool):
    """The child of ``node`` at ``key``: a list is indexed by an integer (``tasks.0``) or, for a list of
    mappings with ``id`` (robots, obstacles), by the id."""
    if isinstance(node, list):
        for item in node:
            if isinstance(item, dict) and item.get("id") == key:
                return item
        try:
            index = int(key)
        except ValueError:
            ids = [str(item["id"]) for item in node if isinstance(item, dict) and "id" in item]
            known = f" (ids: {', '.join(ids)})" if ids else f" (indices 0 to {len(node) - 1})"
            raise UserError(f"{where}: no item {key!r}{known}") from None
        if not 0 <= index < len(node):
            raise UserError(f"{where}: index {index} is out of range (0 to {len(node) - 1})")
        return node[index]
    if isinstance(node, dict):
        if key not in node or node[key] is None:
            if not create:
                raise UserError(f"{where}: no key {key!r}")
            node[key] = {}
        return node[key]
    raise UserError(f"{where}: {where.rsplit('.', 1)[0]} is {node!r}, not a mapping or a list")


def set_path(doc: dict, path: str, value) -> None:
    """Set ``value`` at the dotted ``path`` of ``doc`` in place. Missing mappings on the way are created
    (the schema then says whether the key is allowed); list items must exist."""
    keys = path.split(".")
    node = doc
    for depth, key in enumerate(keys[:-1]):
        node = _step(node, key, ".".join(keys[: depth + 1]), create=True)
    last = keys[-1]
    if isinstance(node, list):
        target = _step(node, last, path, create=False)
        node[next(i for i, item in enumerate(node) if item is target)] = value
    elif isinstance(node, dict):
        node[last] = value
    else:
        raise UserError(f"{path}: {'.'.join(keys[:-1])} is {node!r}, not a mapping")


def apply_overrides(doc: dict, overrides) -> dict:
    """A deep copy of ``doc`` with each ``(path, value)`` of ``overrides`` set."""
    out = copy.deepcopy(doc)
    for path, value in overrides:
        set_path(out, path, value)
    return out


def build_grid(sets: list[SetSpec]) -> list[tuple]:
    """Every combination of the sets' values, as tuples of ``(path, value)``; one empty point without sets."""
    if not sets:
        return [()]
    paths = [s.path for s in sets]
    if len(set(paths)) != len(paths):
        dup = next(p for p in paths if paths.count(p) > 1)
        raise UserError(f"--set {dup}: given twice (put all its values in one --set)")
    return [tuple(zip(paths, combo)) for combo in itertools.product(*(s.values for s in sets))]


def point_label(point) -> str:
    return ", ".join(f"{p}={v}" for p, v in point) if point else "(base)"


def build_scenario(doc: dict, overrides, source: str = "scenario"):
    """The validated ``Scenario`` of ``doc`` with ``overrides``; errors name the --set and the field."""
    from swarmgnc.mission.schema import parse_scenario

    where = f"--set {point_label(overrides)}" if overrides else source
    try:
        data = apply_overrides(doc, overrides)
    except UserError as exc:
        raise UserError(f"--set {exc}") from None
    return parse_scenario(data, where)


def validate_grid(doc: dict, grid, source: str = "scenario") -> None:
    """Check every grid point before anything runs: the schema, then the engine's own checks (gains,
    guidance parameters, presets), which building a ``MissionEngine`` performs without running."""
    from swarmgnc.sim.engine import MissionEngine

    for point in grid:
        scenario = build_scenario(doc, point, source)
        try:
            MissionEngine(scenario)
        except UserError as exc:
            raise UserError(f"--set {point_label(point)}: {exc}" if point else f"{source}: {exc}") from None


# ---------------------------------------------------------------------------------------------- one run


def _plain(value):
    """numpy scalars to Python; lists of strings joined (runs.csv has one cell per metric)."""
    if isinstance(value, (list, tuple)):
        return ",".join(str(v) for v in value)
    if hasattr(value, "item") and not isinstance(value, (str, bytes)):
        return value.item()
    return value


def flatten_metrics(payload: dict) -> dict:
    """The metrics payload ``{"mission": {...}, "robots": {id: {...}}}`` as one flat dict with dotted keys
    (``mission.collisions``, ``mission.events.task_done``, ``robots.tracker.mse_xy``)."""
    row = {}

    def walk(prefix, node):
        for key, value in node.items():
            name = f"{prefix}.{key}"
            if isinstance(value, dict):
                walk(name, value)
            else:
                row[name] = _plain(value)

    walk("mission", payload["mission"])
    for rid, metrics in payload["robots"].items():
        walk(f"robots.{rid}", metrics)
    return row


def _single_threaded():
    """One process per core is the sweep's parallelism: compiled batched kernels then use one thread each
    (which also keeps their reductions, and so the numbers, independent of the executor)."""
    for var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


def _one_numba_thread():
    """For workers started elsewhere (an existing Dask cluster) whose environment the sweep does not set.
    Only then: launching numba's thread pool in a worker that does not need it delays its shutdown."""
    try:
        import numba

        if numba.config.NUMBA_NUM_THREADS > 1:
            numba.set_num_threads(1)
    except (ImportError, ValueError, RuntimeError):
        pass


def _worker_init():
    import signal

    _single_threaded()
    # Ctrl-C is the parent's to handle: it cancels what is pending and stops the workers
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_one(doc: dict, overrides, seed: int, grid: int = 0) -> dict:
    """Run one grid point with one seed, no files; returns the row: ``grid``, ``seed``, ``status``
    (``ok`` or ``error``), ``error`` (the message), ``wall_s`` and the flattened metrics. Never raises for a
    failing run (its error goes into the row)."""
    t0 = time.perf_counter()
    row = {"grid": int(grid), "seed": int(seed), "status": "ok", "error": ""}
    try:
        from swarmgnc.mission import metrics as mission_metrics
        from swarmgnc.sim.engine import MissionEngine

        scenario = build_scenario(doc, overrides)
        engine = MissionEngine(scenario, seed=seed)
        record = engine.run(progress=False)
        if record.interrupted:
            raise RuntimeError("interrupted")
        row.update(flatten_metrics(mission_metrics.compute(engine, record)))
    except Exception as exc:  # a failing run is recorded, the sweep goes on
        row["status"] = "error"
        row["error"] = f"{type(exc).__name__}: {exc}".splitlines()[0]
    row["wall_s"] = time.perf_counter() - t0
    return row


def worker_task(doc: dict, overrides, seed: int, grid: int = 0) -> dict:
    """``run_one`` as a sweep worker runs it: single-threaded compiled code (the cores belong to the other
    workers)."""
    _single_threaded()
    _one_numba_thread()
    return run_one(doc, overrides, seed, grid)


# ---------------------------------------------------------------------------------------------- the sweep


@dataclass
class SweepPlan:
    """What to run: the scenario document, its grid and the seeds."""

    name: str
    doc: dict
    sets: list[SetSpec]
    seeds: list[int]
    grid: list[tuple] = field(default_factory=list)

    def __post_init__(self):
        if not self.grid:
            self.grid = build_grid(self.sets)
        if not self.seeds:
            raise UserError("--seeds: at least one seed is needed")

    @property
    def n_runs(self) -> int:
        return len(self.grid) * len(self.seeds)

    def tasks(self):
        """(grid index, overrides, seed) of every run, grid-major."""
        for g, point in enumerate(self.grid):
            for seed in self.seeds:
                yield g, point, seed


@dataclass
class SweepResult:
    plan: SweepPlan
    rows: list[dict]  # sorted by (grid, seed)
    interrupted: bool = False
    wall_s: float = 0.0
    executor: str = "local"
    jobs: int = 1

    @property
    def failed(self) -> list[dict]:
        return [r for r in self.rows if r["status"] != "ok"]


def load_plan(name_or_path: str, sets: list[SetSpec], n_seeds: int, seed0: int | None = None) -> SweepPlan:
    """Read and validate the scenario and every grid point (raises ``UserError`` before anything runs)."""
    import yaml

    from swarmgnc.mission.schema import load_scenario, resolve

    base = load_scenario(name_or_path)  # the file's own errors, as `swarmgnc run` reports them
    path = resolve(str(name_or_path))
    doc = yaml.safe_load(path.read_text())
    first = base.seed if seed0 is None else int(seed0)
    plan = SweepPlan(base.name, doc, list(sets), list(range(first, first + int(n_seeds))))
    validate_grid(doc, plan.grid, str(path))
    return plan


def default_jobs() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def run_sweep(plan: SweepPlan, executor: str = "local", jobs: int | None = None, scheduler: str | None = None,
              progress: bool = False, on_row=None) -> SweepResult:
    """Run every (grid point, seed) of ``plan`` and return the rows sorted by (grid, seed).

    ``executor`` is ``local`` (``jobs`` processes) or ``dask`` (the cluster at ``scheduler``, or a
    LocalCluster of ``jobs`` single-threaded worker processes on 127.0.0.1). ``on_row(row)`` is called as
    each run finishes. A Ctrl-C stops the sweep and returns the rows finished so far, marked ``interrupted``.
    """
    jobs = int(jobs or default_jobs())
    if executor not in ("local", "dask"):
        raise UserError(f"--executor: unknown executor {executor!r} (local or dask)")
    rows: list[dict] = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=plan.n_runs, unit="run", leave=False)

    def collect(row):
        rows.append(row)
        if bar is not None:
            bar.update(1)
            if row["status"] != "ok":
                bar.write(f"run grid {row['grid']} seed {row['seed']} failed: {row['error']}")
        if on_row is not None:
            on_row(row)

    t0 = time.perf_counter()
    interrupted = False
    try:
        if executor == "local":
            _run_local(plan, jobs, collect)
        else:
            _run_dask(plan, jobs, scheduler, collect)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if bar is not None:
            bar.close()
    rows.sort(key=lambda r: (r["grid"], r["seed"]))
    return SweepResult(plan, rows, interrupted, time.perf_counter() - t0, executor, jobs)


def _failed_row(g, seed, exc) -> dict:
    return {"grid": g, "seed": seed, "status": "error", "error": f"{type(exc).__name__}: {exc}".splitlines()[0],
            "wall_s": float("nan")}


def _run_local(plan: SweepPlan, jobs: int, collect) -> None:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    # spawn: a fresh interpreter per worker, never a fork of a process that has loaded compiled kernels
    pool = ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_worker_init)
    futures = {}
    try:
        for g, point, seed in plan.tasks():
            futures[pool.submit(worker_task, plan.doc, point, seed, g)] = (g, seed)
        for fut in as_completed(futures):
            try:
                collect(fut.result())
            except Exception as exc:  # the worker itself died (killed, out of memory)
                collect(_failed_row(*futures[fut], exc))
    except KeyboardInterrupt:
        # workers ignore SIGINT; stop the ones this sweep started. The pool then marks every pending future
        # broken by itself (cancelling them first makes CPython 3.11's pool manager thread fail on them).
        for proc in list(getattr(pool, "_processes", {}).values()):
            proc.terminate()
        pool.shutdown(wait=True)
        raise
    pool.shutdown(wait=True)


def _run_dask(plan: SweepPlan, jobs: int, scheduler: str | None, collect) -> None:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise UserError("--executor dask: needs dask distributed (pip install 'swarmgnc[cluster]')") from None

    cluster = None
    if scheduler:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError, ValueError) as exc:  # ValueError: not an address (no port, say)
            raise UserError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
    else:
        cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address="127.0.0.1:0",  # any free port: sweeps may run side by side
                               env={"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
                                    "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"})
        client = Client(cluster)
    futures = {}
    try:
        [doc] = client.scatter([plan.doc], broadcast=True)  # one copy per worker, not one per run
        for g, point, seed in plan.tasks():
            fut = client.submit(worker_task, doc, point, seed, g, pure=False)
            futures[fut] = (g, seed)
        for fut in as_completed(list(futures)):
            try:
                collect(fut.result())
            except Exception as exc:  # lost worker, cancelled task
                collect(_failed_row(*futures[fut], exc))
    except KeyboardInterrupt:
        client.cancel(list(futures))
        raise
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


# ---------------------------------------------------------------------------------------------- aggregation


def worst_is_min(metric: str) -> bool:
    """True where a smaller value is worse (separations, clearances, coverage, completion, photos)."""
    last = metric.rsplit(".", 1)[-1]
    return any(token in last for token in LOWER_IS_WORSE)


def _number(value):
    """A finite float, or None for anything else (None, NaN, ±inf, strings)."""
    if isinstance(value, bool):
        return float(value)
    if isinstance(value, (int, float)):
        v = float(value)
        return v if math.isfinite(v) else None
    return None


def numeric_metrics(rows: list[dict]) -> list[str]:
    """The metric columns with a number in at least one successful row, in first-seen order."""
    names = {}
    for row in rows:
        if row["status"] != "ok":
            continue
        for key, value in row.items():
            if key in RUN_COLUMNS or key in names or key.rsplit(".", 1)[-1].startswith("paper_"):
                continue
            if isinstance(value, (bool, int, float)):
                names[key] = None
    return list(names)


def summarize(values: list, metric: str) -> dict:
    """The statistics of one metric over runs (``values`` may hold None/NaN/inf: counted as missing)."""
    import numpy as np

    numbers = [v for v in (_number(x) for x in values) if v is not None]
    out = {"count": len(numbers), "n_missing": len(values) - len(numbers)}
    if not numbers:
        out.update({k: None for k in STATS[2:]})
        return out
    arr = np.asarray(numbers, dtype=float)
    p5, p50, p95 = np.percentile(arr, [5, 50, 95])
    # about the first value: fewer rounding errors, and a constant metric gets its exact mean and std 0
    shifted = arr - arr[0]
    out.update({
        "mean": float(arr[0] + np.mean(shifted)),
        "std": float(np.std(shifted, ddof=1)) if len(arr) > 1 else None,
        "p5": float(p5), "p50": float(p50), "p95": float(p95),
        "worst": float(np.min(arr) if worst_is_min(metric) else np.max(arr)),
    })
    return out


def aggregate(result_or_rows, grid=None) -> list[dict]:
    """One dict per (grid point, metric): ``grid``, the --set values, ``metric`` and ``STATS``; rows sorted by
    (grid, seed) first, failed runs left out (their number is ``n_failed``)."""
    if isinstance(result_or_rows, SweepResult):
        rows, grid = result_or_rows.rows, result_or_rows.plan.grid
    else:
        rows = result_or_rows
    rows = sorted(rows, key=lambda r: (r["grid"], r["seed"]))
    grid = grid if grid is not None else [()] * (max((r["grid"] for r in rows), default=-1) + 1)
    metrics = numeric_metrics(rows)
    out = []
    for g, point in enumerate(grid):
        mine = [r for r in rows if r["grid"] == g]
        ok = [r for r in mine if r["status"] == "ok"]
        for metric in metrics:
            default = 0 if metric.startswith("mission.events.") else None
            entry = {"grid": g, **{p: v for p, v in point}, "metric": metric, "n_failed": len(mine) - len(ok)}
            entry.update(summarize([r.get(metric, default) for r in ok], metric))
            out.append(entry)
    return out


# ---------------------------------------------------------------------------------------------- outputs


def _cell(value):
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    return value


def write_runs_csv(result: SweepResult, path: Path) -> Path:
    set_paths = [s.path for s in result.plan.sets]
    metric_cols = []
    seen = set()
    for row in result.rows:
        for key in row:
            if key not in RUN_COLUMNS and key not in seen:
                seen.add(key)
                metric_cols.append(key)
    columns = [*RUN_COLUMNS[:2], *set_paths, *RUN_COLUMNS[2:], *metric_cols]
    with open(path, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(columns)
        for row in result.rows:
            point = dict(result.plan.grid[row["grid"]])
            writer.writerow([_cell(point[c]) if c in point and c in set_paths else _cell(row.get(c))
                             for c in columns])
    return path


def write_aggregate_csv(result: SweepResult, agg: list[dict], path: Path) -> Path:
    columns = ["grid", *[s.path for s in result.plan.sets], "metric", "n_failed", *STATS]
    with open(path, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(columns)
        for entry in agg:
            writer.writerow([_cell(entry.get(c)) for c in columns])
    return path


def key_metrics(metrics: list[str]) -> list[str]:
    """The metrics of summary.md and the figure: mission-level ones, then each robot's tracking errors
    (robots beyond the first ``SUMMARY_MAX_ROBOTS`` are in aggregate.csv only)."""
    keys = [f"mission.{m}" for m in KEY_MISSION_METRICS if f"mission.{m}" in metrics]
    robots = []
    for m in metrics:
        if m.startswith("robots."):
            rid = m.split(".")[1]
            if rid not in robots:
                robots.append(rid)
    for rid in robots[:SUMMARY_MAX_ROBOTS]:
        keys += [f"robots.{rid}.{m}" for m in KEY_ROBOT_METRICS if f"robots.{rid}.{m}" in metrics]
    return keys


def _fmt(v):
    if v is None:
        return "–"
    if isinstance(v, int):
        return str(v)
    return f"{v:.4g}"


def write_summary(result: SweepResult, agg: list[dict], path: Path) -> Path:
    plan = result.plan
    keys = key_metrics(numeric_metrics(result.rows))
    seeds = f"{plan.seeds[0]}–{plan.seeds[-1]}" if len(plan.seeds) > 1 else str(plan.seeds[0])
    lines = [f"# Sweep of {plan.name}", "",
             f"{len(plan.grid)} grid point(s) × {len(plan.seeds)} seed(s) ({seeds}) = {plan.n_runs} runs; "
             f"{len(result.rows)} finished, {len(result.failed)} failed"
             + (", **interrupted**" if result.interrupted else "")
             + f"; executor {result.executor}, {result.jobs} job(s), {result.wall_s:.1f} s wall.", "",
             "Worst = maximum, or minimum for separations, clearances, coverage, completion and photos. "
             "Every metric is in aggregate.csv, every run in runs.csv.", ""]
    by_point = {}
    for entry in agg:
        by_point.setdefault(entry["grid"], {})[entry["metric"]] = entry
    for g, point in enumerate(plan.grid):
        stats = by_point.get(g, {})
        if len(plan.grid) > 1 or point:
            lines += [f"## Grid point {g}: {point_label(point)}", ""]
        lines += ["| metric | n | mean | std | p5 | p50 | p95 | worst | missing |", "|---" * 9 + "|"]
        for key in keys:
            e = stats.get(key)
            if e is None:
                continue
            lines.append(f"| {key} | {e['count']} | " + " | ".join(_fmt(e[s]) for s in STATS[2:])
                         + f" | {e['n_missing']} |")
        lines.append("")
    if result.failed:
        lines += ["## Failed runs", "", "| grid | seed | error |", "|---|---|---|"]
        lines += [f"| {r['grid']} | {r['seed']} | {r['error'].replace('|', '/')} |" for r in result.failed]
        lines.append("")
    path.write_text("\n".join(lines))
    return path


def _short_label(point, g: int, n_grid: int) -> str:
    """A tick label: the values for small grids (the axis names their keys), the grid index otherwise."""
    if not point or n_grid > 8:
        return str(g)
    return "\n".join(str(v) for _, v in point)


def _axis_label(plan) -> str:
    if not plan.sets or len(plan.grid) > 8:
        return "grid point" if len(plan.grid) > 1 else ""
    return "\n".join(s.path.rsplit(".", 1)[-1] for s in plan.sets)


def write_figure(result: SweepResult, path: Path, max_metrics: int = 4) -> Path | None:
    """Box plots of a few key metrics (the ones that vary), one box per grid point."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in result.rows if r["status"] == "ok"]
    chosen = []
    for key in key_metrics(numeric_metrics(ok)):
        values = [_number(r.get(key)) for r in ok]
        values = [v for v in values if v is not None]
        if len(values) > 1 and max(values) > min(values):
            chosen.append(key)
        if len(chosen) == max_metrics:
            break
    if not chosen:
        return None
    n_grid = len(result.plan.grid)
    fig, axes = plt.subplots(1, len(chosen), figsize=(3.2 * len(chosen) + 0.8, 3.6), squeeze=False)
    for ax, key in zip(axes[0], chosen):
        data, labels = [], []
        for g in range(n_grid):
            vals = [_number(r.get(key)) for r in ok if r["grid"] == g]
            data.append([v for v in vals if v is not None] or [float("nan")])
            labels.append(_short_label(result.plan.grid[g], g, n_grid))
        ax.boxplot(data, showmeans=True)
        ax.set_xticks(range(1, n_grid + 1), labels, fontsize=8)
        ax.set_xlabel(_axis_label(result.plan), fontsize=8)
        ax.set_title(key.replace("robots.", ""), fontsize=9)
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"{result.plan.name}: {len(result.plan.seeds)} seeds per grid point", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_outputs(result: SweepResult, out_dir: Path, figure: bool = True) -> list[Path]:
    """runs.csv, aggregate.csv, summary.md and sweep.png (when a key metric varies) in ``out_dir``."""
    out_dir = prepare_out_dir(out_dir)
    agg = aggregate(result)
    files = [write_runs_csv(result, out_dir / "runs.csv"), write_aggregate_csv(result, agg, out_dir / "aggregate.csv"),
             write_summary(result, agg, out_dir / "summary.md")]
    if figure:
        fig = write_figure(result, out_dir / "sweep.png")
        if fig is not None:
            files.append(fig)
    return files
