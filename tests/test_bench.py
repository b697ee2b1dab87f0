"""`swarmgnc bench`: the JSON shape of the issue (machine, results with name/value/unit/n_robots/setup, and
peer/peer_value/ratio on side-by-side rows), the scenario builders and the helpers. No timing asserts:
speed targets live in benchmarks/, not in tests."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from swarmgnc.experiments import benchmarks as B
from swarmgnc.mission.schema import parse_scenario

ROW_KEYS = {"name", "value", "unit", "n_robots", "setup"}
PEER_KEYS = {"peer", "peer_value", "ratio"}


@pytest.fixture(scope="module")
def quick_payload(tmp_path_factory):
    """One `swarmgnc bench --quick --json` run (vs_rotorpy and scaling; startup has its own test)."""
    out = tmp_path_factory.mktemp("bench")
    proc = subprocess.run([sys.executable, "-m", "swarmgnc.cli", "bench", "--quick", "--json", "--only", "vs_rotorpy",
                           "--only", "scaling", "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    payload = json.loads(proc.stdout)  # stdout is the JSON and nothing else
    return payload, out


def _by_name(payload):
    return {r["name"]: r for r in payload["results"]}


def test_quick_json_shape(quick_payload):
    payload, out = quick_payload
    assert set(payload) == {"machine", "results"}
    m = payload["machine"]
    assert m["logical_cores"] >= 1 and m["usable_cores"] >= 1 and m["python"] and m["numba"]
    assert payload["results"], "no results"
    for row in payload["results"]:
        assert ROW_KEYS <= set(row), row
        assert isinstance(row["name"], str) and isinstance(row["unit"], str) and isinstance(row["setup"], str)
        assert isinstance(row["n_robots"], int)
        assert not row["setup"].startswith("failed:"), row["setup"]
        if "peer" in row:
            assert PEER_KEYS <= set(row)
            if row["value"] is not None and row["peer_value"]:
                assert row["ratio"] == pytest.approx(row["value"] / row["peer_value"], rel=1e-9)
    # the file copy is the same payload
    assert json.loads((out / "bench.json").read_text()) == payload


def test_quick_vs_rotorpy_rows(quick_payload):
    rows = _by_name(quick_payload[0])
    rtf = rows["vs_rotorpy_real_time_factor"]
    assert rtf["value"] > 1.0  # a compiled 1 kHz loop runs faster than real time even on a loaded core
    truth = rows["vs_rotorpy_tracking_rmse_truth"]
    # a 2 s flight from rest on the circle: the tracking error is centimetres, not zero and not metres
    assert 1e-4 < truth["value"] < 0.2
    # the reference lies on the circle, so the distance to the circle never exceeds the tracking error
    assert truth["circle_rmse"] <= truth["value"] + 1e-12
    if B.rotorpy_version() is None:
        assert rtf["peer_value"] is None and rtf["ratio"] is None and "not installed" in rtf["peer"]
    else:
        assert rtf["peer"].startswith("RotorPy")
        assert rtf["peer_value"] > 0 and rtf["ratio"] > 0
        # RotorPy's SE3 controller on its true state tracks the circle to centimetres
        assert 1e-4 < truth["peer_value"] < 0.2


def test_quick_scaling_rows(quick_payload):
    payload, out = quick_payload
    rows = _by_name(payload)
    for n in B.SCALING_N_QUICK:
        row = rows[f"scaling_robot_steps_N{n}"]
        assert row["n_robots"] == n
        assert row["value"] > 0 and row["real_time_factor"] > 0 and row["peak_rss_mb"] > 10
        # robot-steps per second and the real-time factor are the same measurement: rsps = N · 1000 · RTF
        assert row["value"] == pytest.approx(n * 1000.0 * row["real_time_factor"], rel=1e-6)
        assert row["collisions"] == 0  # separate cells: nobody comes near anybody
    slope = rows["scaling_cost_slope"]
    # well below 2 (measured 0.5-0.8): a kernel compiling inside the timed run of the largest team (cold cache,
    # a code path the warm-up missed) put it at 3. That is what this guards against, from above: on a loaded
    # machine the small teams' timings swell and both slopes came out negative (−0.4 wall, −0.8 CPU)
    assert math.isfinite(slope["value"]) and slope["value"] < 2.0
    assert math.isfinite(slope["slope_cpu"]) and slope["slope_cpu"] < 2.0
    assert (out / "scaling.png").stat().st_size > 5000


def test_startup_quick_rows():
    rows = {r["name"]: r for r in B.bench_startup(quick=True)}
    imp = rows["startup_import_swarmgnc"]
    assert 0.0 < imp["value"] < 30.0 and len(imp["runs"]) == 3
    assert rows["startup_import_engine"]["value"] >= imp["value"] * 0.5  # the whole stack imports more
    warm = rows["startup_run_warm_cache"]
    assert warm["value"] > 0 and warm["n_robots"] == 3
    assert rows["startup_run_cold_cache"]["value"] is None  # skipped in quick mode, and says so
    assert "skipped" in rows["startup_run_cold_cache"]["setup"]


def test_team_scenarios_are_valid_and_shaped():
    mixed = parse_scenario(B.mixed_team_scenario(10, 1.0))
    kinds = [r.kind for r in mixed.robots]
    assert kinds.count("quadrotor") == 5 and kinds.count("ground") == 5
    assert parse_scenario(B.mixed_team_scenario(1, 1.0)).robots[0].kind == "quadrotor"
    sky = B.sky_grid_scenario(1000, 1.0)
    sc = parse_scenario(sky)
    assert len(sc.robots) == 1000 and {r.kind for r in sc.robots} == {"quadrotor"}
    assert B.team_scenario(1000, 1.0)["name"].startswith("bench-sky-grid")
    # crossing paths: a north-flier and the east-flier one row north, one column west meet at one point
    cols = math.ceil(math.sqrt(1000))
    start = {r["id"]: np.array(r["initial"]["position"]) for r in sky["robots"]}
    goal = {t["robot"]: np.array(t["position"]) for t in sky["tasks"]}
    a, b = "d0", f"d{cols - 1 + cols}"  # (row 0, col cols-1) flies north; (row 1, col cols-2) flies east
    da, db = goal[a] - start[a], goal[b] - start[b]
    assert da[0] > 0 and da[1] == 0 and db[1] > 0 and db[0] == 0
    a, b = "d1", f"d{cols}"  # (0, 1) north; (1, 0) east: both reach (5, 5) after 5 m
    meet = start[a] + B.SKY_SPACING_M * da / np.linalg.norm(da)
    assert np.allclose(meet, start[b] + B.SKY_SPACING_M * db / np.linalg.norm(db))


def test_helpers():
    calls = []
    t = B.time_repeats(lambda: len(calls), lambda k: calls.append(k) or k, repeats=3, warmup=2)
    assert calls == [0, 1, 2, 3, 4] and t.outputs == [2, 3, 4]
    assert len(t.wall) == 3 and t.median_wall >= 0 and t.median_cpu >= 0
    with pytest.raises(ValueError):
        B.time_repeats(lambda: 0, lambda k: k, repeats=0)
    assert B.log_log_slope([100, 1000], [2.0, 20.0]) == pytest.approx(1.0)
    assert B.log_log_slope([10, 100, 1000], [1.0, 100.0, 10000.0]) == pytest.approx(2.0)
    assert B.NLOGN_SLOPE_100_1000 == pytest.approx(math.log10(10 * 1.5))
    row = B.side_by_side("x", 4.0, 2.0, "u", 1, "s", "peer")
    assert row["ratio"] == 2.0 and B.side_by_side("x", 4.0, None, "u", 1, "s", "peer")["ratio"] is None
    assert json.loads(B.dumps({"a": [np.float64(np.nan), np.int64(3)]})) == {"a": [None, 3]}
    assert B.peak_rss_mb() > 10


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="VmHWM is Linux's")
def test_a_team_process_reports_its_own_peak_memory_not_its_parents():
    held = np.ones(25_000_000)  # 200 MB resident in this (the parent) process
    child = subprocess.run([sys.executable, "-c", "from swarmgnc.experiments.benchmarks import peak_rss_mb; "
                            "print(peak_rss_mb())"], capture_output=True, text=True, check=True)
    assert held.sum() == 25_000_000
    assert 5.0 < float(child.stdout) < 150.0  # numpy and swarmgnc's top module, not the parent's 200 MB
