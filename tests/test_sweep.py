"""swarmgnc sweep: --set paths and their validation, aggregation rules, and small real sweeps on local processes
and on a Dask LocalCluster (identical aggregates whatever the executor and job count)."""

from __future__ import annotations

import csv
import math
import random

import numpy as np
import pytest

from swarmgnc.cli import main
from swarmgnc.core.errors import UserError
from swarmgnc.experiments import sweep

TINY = """\
name: tiny-goto
seed: 0
robots:
  - id: drone
    kind: quadrotor
    preset: aero
    initial: {position: [0.0, 0.0, -1.0]}
  - id: other
    kind: quadrotor
    preset: aero
    initial: {position: [2.0, 3.0, -1.0]}
tasks:
  - {type: goto, robot: drone, position: [2.0, 0.0, -1.0], speed: 1.0}
  - {type: hover, robot: other}
run:
  duration_s: 3
"""

GRID = "robots.drone.guidance.k_p_xy=1,2"


@pytest.fixture
def tiny(tmp_path):
    path = tmp_path / "tiny.yaml"
    path.write_text(TINY)
    return path


# ---------------------------------------------------------------------------------------------- paths


def test_parse_set_reads_yaml_values_and_keeps_lists_whole():
    s = sweep.parse_set("tasks.0.position=[1, 2, -1],[2,2,-1.5]")
    assert s.path == "tasks.0.position"
    assert s.values == ([1, 2, -1], [2, 2, -1.5])
    s = sweep.parse_set("robots.tracker.guidance.k_p_xy= 1, 2.5 ,3")
    assert s.values == (1, 2.5, 3) and isinstance(s.values[1], float)
    assert sweep.parse_set("run.stop_when_done=true,false").values == (True, False)
    assert sweep.parse_set("robots.drone.controller=bs,pid").values == ("bs", "pid")


@pytest.mark.parametrize("text, fragment", [
    ("run.duration_s", "expected path=value1"),
    ("=1,2", "empty key"),
    ("run..duration_s=1", "empty key"),
    ("run.duration_s=1,,2", "empty value"),
    ("seed=1,2", "--seeds"),
])
def test_parse_set_errors(text, fragment):
    with pytest.raises(UserError, match=fragment):
        sweep.parse_set(text)


def test_set_path_robots_by_id_tasks_by_index_and_new_keys():
    doc = {"robots": [{"id": "a", "guidance": {"eta": 0.5}}, {"id": "b"}],
           "tasks": [{"type": "goto", "speed": 1.0}, {"type": "hover"}], "run": {"duration_s": 3}}
    out = sweep.apply_overrides(doc, [("robots.b.guidance.k_p_xy", 2.0), ("robots.a.guidance.eta", 0.7),
                                      ("tasks.1.until_s", 5), ("run.physics_hz", 500), ("robots.1.preset", "x")])
    assert out["robots"][1]["guidance"] == {"k_p_xy": 2.0}  # a missing mapping is created
    assert out["robots"][0]["guidance"] == {"eta": 0.7}
    assert out["tasks"][1] == {"type": "hover", "until_s": 5}
    assert out["run"] == {"duration_s": 3, "physics_hz": 500}
    assert out["robots"][1]["preset"] == "x"  # an integer index works on robots too
    assert doc["robots"][0]["guidance"] == {"eta": 0.5} and "guidance" not in doc["robots"][1]  # a copy

    with pytest.raises(UserError, match=r"robots\.nobody: no item 'nobody' \(ids: a, b\)"):
        sweep.apply_overrides(doc, [("robots.nobody.guidance.eta", 1)])
    with pytest.raises(UserError, match=r"tasks\.5: index 5 is out of range \(0 to 1\)"):
        sweep.apply_overrides(doc, [("tasks.5.speed", 1)])
    with pytest.raises(UserError, match=r"run\.duration_s is 3, not a mapping"):
        sweep.apply_overrides(doc, [("run.duration_s.x", 1)])


def test_build_grid_is_the_full_product_in_order():
    grid = sweep.build_grid([sweep.parse_set("a.x=1,2"), sweep.parse_set("b=u,v,w")])
    assert len(grid) == 6
    assert grid[0] == (("a.x", 1), ("b", "u")) and grid[1] == (("a.x", 1), ("b", "v"))
    assert grid[-1] == (("a.x", 2), ("b", "w"))
    assert sweep.build_grid([]) == [()]
    with pytest.raises(UserError, match="given twice"):
        sweep.build_grid([sweep.parse_set("a=1"), sweep.parse_set("a=2")])


@pytest.mark.parametrize("setting, fragment", [
    ("run.durations=1", r"--set run.durations=1: run.durations: unknown key"),
    ("run.duration_s=5,-1", r"--set run.duration_s=-1: run.duration_s: .*greater than 0"),
    ("robots.drone.guidance.k_p_xy=-1", r"robots.drone.guidance: k_p_xy: must be > 0"),  # the engine's check
    ("robots.drone.guidance.k_pxy=1", r"robots.drone.guidance: .*k_pxy"),
    ("robots.ghost.preset=aero", r"robots.ghost: no item 'ghost'"),
    ("tasks.7.speed=1", r"tasks.7: index 7 is out of range"),
])
def test_bad_set_is_one_line_exit_2_before_anything_runs(tiny, tmp_path, capsys, setting, fragment):
    out = tmp_path / "out"
    with pytest.raises(UserError, match=fragment):
        sweep.load_plan(str(tiny), [sweep.parse_set(setting)], 2)
    code = main(["sweep", str(tiny), "--seeds", "2", "--set", setting, "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("swarmgnc: error: --set ")
    assert not out.exists()  # nothing ran, nothing written


def test_bad_set_syntax_is_an_argument_error(tiny, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["sweep", str(tiny), "--set", "seed=1,2"])
    assert exc.value.code == 2
    assert "--seeds" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------- aggregation


def _row(grid, seed, **metrics):
    return {"grid": grid, "seed": seed, "status": "ok", "error": "", "wall_s": random.random(), **metrics}


def test_aggregate_statistics_worst_rule_missing_and_failed():
    sep = [0.8, 0.3, 0.5, 0.9, 0.6]
    mse = [0.1, 0.4, 0.2, 0.3, 0.05]
    rows = [_row(0, s, **{"mission.min_separation_m": sep[s], "robots.d.mse_xy": mse[s],
                          "mission.completed": s != 1, "robots.d.min_obstacle_clearance_m": math.inf,
                          "mission.mission_time_s": 63.84,
                          "robots.d.paper_mse_xy": 0.17, "robots.d.kind": "quadrotor",
                          **({"mission.events.repulsion_start": 2} if s == 0 else {})})
            for s in range(5)]
    rows.append({"grid": 0, "seed": 5, "status": "error", "error": "RuntimeError: boom", "wall_s": 1.0})
    agg = {e["metric"]: e for e in sweep.aggregate(rows, [()])}

    a = agg["robots.d.mse_xy"]
    assert a["count"] == 5 and a["n_missing"] == 0 and a["n_failed"] == 1
    assert a["mean"] == pytest.approx(np.mean(mse))
    assert a["std"] == pytest.approx(np.std(mse, ddof=1))
    assert a["p5"] == pytest.approx(np.percentile(mse, 5)) and a["p95"] == pytest.approx(np.percentile(mse, 95))
    assert a["p50"] == pytest.approx(0.2)
    assert a["worst"] == 0.4  # a tracking error: the largest is the worst
    assert agg["mission.min_separation_m"]["worst"] == 0.3  # a separation: the smallest is the worst
    assert agg["mission.completed"]["mean"] == pytest.approx(0.8) and agg["mission.completed"]["worst"] == 0.0
    const = agg["mission.mission_time_s"]  # a constant metric: its exact value, no rounding noise
    assert const["mean"] == 63.84 and const["std"] == 0.0 and const["worst"] == 63.84
    inf = agg["robots.d.min_obstacle_clearance_m"]  # no obstacle: missing, not a number
    assert inf["count"] == 0 and inf["n_missing"] == 5 and inf["mean"] is None
    ev = agg["mission.events.repulsion_start"]  # an event kind absent from a run happened 0 times there
    assert ev["count"] == 5 and ev["mean"] == pytest.approx(0.4)
    assert "robots.d.paper_mse_xy" not in agg and "robots.d.kind" not in agg and "wall_s" not in agg

    shuffled = rows[:]
    random.Random(3).shuffle(shuffled)
    for r in shuffled:
        r["wall_s"] = random.random()  # wall time never enters the aggregate
    assert sweep.aggregate(shuffled, [()]) == sweep.aggregate(rows, [()])


def test_worst_rule():
    for key in ("mission.min_separation_m", "robots.a.min_obstacle_clearance_m", "mission.coverage_fraction",
                "mission.completed", "mission.photos"):
        assert sweep.worst_is_min(key)
    for key in ("robots.a.mse_xy", "mission.collisions", "mission.mission_time_s", "robots.a.cross_track_max_m"):
        assert not sweep.worst_is_min(key)


def test_failing_run_is_a_row_not_an_exception(tiny):
    import yaml

    doc = yaml.safe_load(tiny.read_text())
    row = sweep.run_one(doc, (("run.duration_s", -1.0),), seed=3, grid=1)
    assert row["status"] == "error" and row["grid"] == 1 and row["seed"] == 3
    assert "run.duration_s" in row["error"] and "\n" not in row["error"]


def test_interrupt_keeps_finished_rows_and_writes_them(tiny, tmp_path, monkeypatch):
    """Ctrl-C during the sweep: the rows finished so far are written, exit status 130."""
    def fake_local(plan, jobs, collect):
        collect(_row(0, 0, **{"mission.collisions": 0, "robots.drone.mse_xy": 0.01}))
        collect(_row(1, 0, **{"mission.collisions": 1, "robots.drone.mse_xy": 0.02}))
        raise KeyboardInterrupt

    monkeypatch.setattr(sweep, "_run_local", fake_local)
    out = tmp_path / "out"
    code = main(["sweep", str(tiny), "--seeds", "3", "--set", GRID, "--out", str(out), "--quiet"])
    assert code == 130
    runs = list(csv.DictReader(open(out / "runs.csv")))
    assert [(r["grid"], r["robots.drone.guidance.k_p_xy"]) for r in runs] == [("0", "1"), ("1", "2")]
    assert "interrupted" in (out / "summary.md").read_text()


# ---------------------------------------------------------------------------------------------- real sweeps


def _by_grid(agg, metric):
    return [e for e in agg if e["metric"] == metric]


@pytest.fixture(scope="module")
def local_two_jobs(tmp_path_factory):
    """The tiny scenario, 4 seeds × a 2-value grid, through the command on 2 local processes."""
    base = tmp_path_factory.mktemp("sweep")
    path = base / "tiny.yaml"
    path.write_text(TINY)
    # one run in this process first: it fills the compile cache once (the workers then load it rather than
    # compiling the same kernels side by side), and its row is the reference for the workers' rows
    import yaml

    reference = sweep.run_one(yaml.safe_load(TINY), (("robots.drone.guidance.k_p_xy", 2),), seed=12, grid=1)
    out = base / "local2"
    code = main(["sweep", str(path), "--seeds", "4", "--seed0", "10", "--set", GRID, "--jobs", "2",
                 "--out", str(out), "--quiet"])
    return path, out, code, reference


def test_local_sweep_writes_its_files_and_applies_the_grid(local_two_jobs):
    path, out, code, reference = local_two_jobs
    assert code == 0
    runs = list(csv.DictReader(open(out / "runs.csv")))
    # a worker process gives the very numbers of a run in this process
    worker_row = next(r for r in runs if r["grid"] == "1" and r["seed"] == "12")
    assert reference["status"] == "ok"
    for key, value in reference.items():
        if key not in ("wall_s", "grid", "seed", "status", "error"):
            assert worker_row[key] == str(sweep._cell(value)), key
    assert [(int(r["grid"]), int(r["seed"])) for r in runs] == [(g, s) for g in (0, 1) for s in range(10, 14)]
    assert all(r["status"] == "ok" for r in runs)
    # the override reached the runs: a stiffer attraction tracks the moving goto carrot much more closely
    mse = {g: [float(r["robots.drone.mse_xy"]) for r in runs if int(r["grid"]) == g] for g in (0, 1)}
    assert max(mse[1]) < 0.5 * min(mse[0])
    # seeds change the noise, so the runs of one grid point differ
    assert len(set(mse[0])) == 4
    agg = list(csv.DictReader(open(out / "aggregate.csv")))
    rows = [a for a in agg if a["metric"] == "robots.drone.mse_xy"]
    assert [a["robots.drone.guidance.k_p_xy"] for a in rows] == ["1", "2"]
    assert float(rows[0]["mean"]) == pytest.approx(np.mean(mse[0]), rel=1e-12)
    summary = (out / "summary.md").read_text()
    assert "robots.drone.guidance.k_p_xy=2" in summary and "robots.drone.mse_xy" in summary
    assert (out / "sweep.png").stat().st_size > 5000


def test_dask_local_cluster_and_job_counts_give_identical_aggregates(local_two_jobs, tmp_path):
    path, out, _, _ = local_two_jobs
    pytest.importorskip("distributed")
    plan = sweep.load_plan(str(path), [sweep.parse_set(GRID)], 4, seed0=10)

    dask = sweep.run_sweep(plan, executor="dask", jobs=2)
    assert not dask.failed and len(dask.rows) == 8
    sweep.write_outputs(dask, tmp_path / "dask", figure=False)
    assert (tmp_path / "dask" / "aggregate.csv").read_bytes() == (out / "aggregate.csv").read_bytes()

    # one local job, with a third grid point that fails in the worker: recorded, the others unaffected
    bad = (("robots.drone.guidance.k_p_xy", 1), ("run.duration_s", -1.0))
    with_bad = sweep.SweepPlan(plan.name, plan.doc, plan.sets, plan.seeds, grid=plan.grid + [bad])
    one = sweep.run_sweep(with_bad, executor="local", jobs=1)
    assert len(one.rows) == 12 and len(one.failed) == 4
    assert all(r["grid"] == 2 and "run.duration_s" in r["error"] for r in one.failed)
    agg_one = sweep.aggregate(one)
    assert [e for e in agg_one if e["grid"] < 2] == sweep.aggregate(dask)
    assert all(e["n_failed"] == 4 and e["count"] == 0 for e in agg_one if e["grid"] == 2)
    assert _by_grid(agg_one, "robots.drone.mse_xy")[0]["count"] == 4


def test_ctrl_c_in_a_local_pool_stops_it_and_keeps_what_finished(tiny):
    plan = sweep.load_plan(str(tiny), [], 6)

    def stop_after_first(row):
        raise KeyboardInterrupt

    result = sweep.run_sweep(plan, executor="local", jobs=1, on_row=stop_after_first)
    assert result.interrupted
    assert len(result.rows) == 1 and result.rows[0]["status"] == "ok"
