"""Scenario files, the mission engine and the paper's missions end to end (issue: guidance and missions)."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from swarmgnc.core.errors import UserError
from swarmgnc.experiments.mission_run import run_scenario
from swarmgnc.mission.schema import load_scenario, parse_scenario, shipped_scenarios

TINY = {
    "name": "tiny",
    "robots": [
        {"id": "d1", "kind": "quadrotor", "preset": "aero", "initial": {"position": [0, 0, -1]}},
        {"id": "g1", "kind": "ground", "preset": "indoor_diffdrive", "initial": {"position": [3, 0, 0]}},
    ],
    "tasks": [
        {"type": "goto", "robot": "d1", "position": [2, 2, -1.5], "speed": 1.0},
        {"type": "waypoints", "robot": "g1", "waypoints": [[3, 3, 0], [0, 3, 0]], "speed": 0.8},
    ],
    "run": {"duration_s": 12},
}


def _swarmgnc(*args, **kw):
    return subprocess.run([sys.executable, "-m", "swarmgnc.cli", *args], capture_output=True, text=True, **kw)


def _broken(tmp_path, edit):
    doc = json.loads(json.dumps(TINY))
    edit(doc)
    path = tmp_path / "broken.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


@pytest.mark.parametrize("edit, expect", [
    (lambda d: d["robots"][0].update(presett="aero"), "robots.0.presett: unknown key"),
    (lambda d: d["robots"][0].update(overrides={"mass": -1.0}), "quadrotor.mass: must be a positive number"),
    (lambda d: d["run"].update(guidance_hz=300), "guidance_hz = 300 Hz does not divide physics_hz = 1000 Hz"),
    (lambda d: d["robots"][0].update(preset="nano"), "unknown preset 'nano'"),
    (lambda d: d["tasks"].append({"type": "survey", "robot": "d1", "polygon": [], "altitude_m": 30}),
     "tasks.2: the polygon is empty"),
    (lambda d: d["tasks"].append({"type": "track", "robot": "d1", "target": "nobody"}),
     "tasks[2].target: unknown robot 'nobody'"),
])
def test_bad_scenarios_are_refused_with_the_field_and_reason(tmp_path, edit, expect):
    path = _broken(tmp_path, edit)
    for command in ("validate", "run"):
        r = _swarmgnc(command, str(path), "--out", str(tmp_path / "out")) if command == "run" else \
            _swarmgnc(command, str(path))
        assert r.returncode == 2, r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and expect in lines[0] and str(path) in lines[0], r.stderr
    assert not (tmp_path / "out" / "metrics.json").exists()


def test_bad_yaml_and_missing_file(tmp_path):
    path = tmp_path / "x.yaml"
    path.write_text("name: [unclosed\n")
    r = _swarmgnc("validate", str(path))
    assert r.returncode == 2 and "not valid YAML" in r.stderr
    r = _swarmgnc("validate", str(tmp_path / "nope.yaml"))
    assert r.returncode == 2 and "no such scenario file" in r.stderr


def test_every_shipped_scenario_validates():
    names = set(shipped_scenarios())
    assert {"paper-indoor-gnc", "paper-leader-follower", "paper-survey-3", "paper-survey-1", "paper-ugv-patrol",
            "solar-farm-inspection"} <= names
    for name in names:
        load_scenario(name)
    r = _swarmgnc("scenarios")
    assert r.returncode == 0 and all(n in r.stdout for n in names)


def test_tiny_mission_completes_and_is_deterministic(tmp_path):
    sc = parse_scenario(TINY)
    rec1, m1, files = run_scenario(sc, tmp_path / "a")
    rec2, m2, _ = run_scenario(sc, tmp_path / "b")
    assert m1["mission"]["completed"] and m1["mission"]["collisions"] == 0
    assert m1 == m2  # same scenario, same seed, same numbers
    d1 = rec1.robots["d1"]
    assert np.linalg.norm(d1.p[-1] - [2, 2, -1.5]) < 0.35
    for name in ("metrics.json", "summary.md", "report.html", "log.mcap", "top_view.png"):
        assert (tmp_path / "a" / name).stat().st_size > 0
    _, m3, _ = run_scenario(sc, tmp_path / "c", seed=7)
    assert m3["seed"] == 7 and m3["robots"]["d1"]["mse_xy"] != m1["robots"]["d1"]["mse_xy"]


def _mcap_topics(path):
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f)
        return {ch.topic for ch in reader.get_summary().channels.values()}, \
            sum(1 for _ in make_reader(open(path, "rb")).iter_messages())


# The paper figures of the shipped scenarios at commit 9633a8b (drones starting in the air, no safety layer):
# ``swarmgnc run NAME`` there, metrics.json. Now the drones start on the ground and land where the paper's did,
# with the safety layer on: times within 10 % either way, tracking errors at most 10 % larger.
BASELINE_9633A8B = {
    "paper-indoor-gnc": {"tracker": {"mse_xy": 0.02940, "mse_z": 0.0006997, "mse_vxy": 0.03850}},
    "paper-leader-follower": {"mission_time_s": 141.45,
                              # formed this long after the follow task started (it started at 0 s there)
                              "follower1": {"formation_formed_s": 19.5, "formation_distance_dev_max_frac": 0.0965},
                              "follower2": {"formation_formed_s": 20.0, "formation_distance_dev_max_frac": 0.0985}},
    "paper-survey-1": {"mission_time_s": 321.05},
    "paper-survey-3": {"mission_time_s": 175.85},
    "paper-ugv-patrol": {"car1": {"mission_time_s": 354.9}, "car2": {"mission_time_s": 479.2}},
}


def _within(now, base, frac=0.10):
    return abs(now - base) <= frac * base


def _safe_and_grounded(record, payload, drones_on_ground=()):
    """The run succeeded with no collision, crash or ground contact below it, and every drone in
    ``drones_on_ground`` started on the ground and ended it landed and disarmed."""
    out = payload["outcome"]
    assert out["success"] and out["exit_status"] == 0, out["headline"]
    for key in ("collisions", "obstacle_collisions", "crashes", "below_ground", "blocked"):
        assert out[key] == 0, (key, out["headline"])
    assert payload["mission"]["completed"]
    for rid in drones_on_ground:
        r = record.robots[rid]
        assert abs(r.p[0][2]) < 0.05, (rid, "starts on the ground", r.p[0])
        assert abs(r.p[-1][2]) < 0.1, (rid, "ends on the ground", r.p[-1])
        kinds = [e.kind for e in record.events if e.robot_id == rid and e.kind in ("armed", "disarmed")]
        assert kinds[:1] == ["armed"] and kinds[-1:] == ["disarmed"], (rid, kinds)
        assert payload["robots"][rid]["completed"], rid


def _task_start(record, rid, kind):
    return min(e.t for e in record.events if e.robot_id == rid and e.kind == "task_start" and e.data["task"] == kind)


def test_paper_indoor_gnc(tmp_path):
    record, payload, _ = run_scenario(load_scenario("paper-indoor-gnc"), tmp_path)
    mission, tracker = payload["mission"], payload["robots"]["tracker"]
    _safe_and_grounded(record, payload)  # the paper's indoor flights start and end in the air
    # never closer than the sum of radii (clearance ≥ 0), but close enough that avoidance was needed
    assert 0.0 < mission["min_separation_m"] < 1.0
    # the tracking accuracy is reported beside the paper's and stays below it
    for key in BASELINE_9633A8B["paper-indoor-gnc"]["tracker"]:
        assert tracker[key] is not None and 0 < tracker[key] < tracker["paper_" + key], key
    assert tracker["tracks"] == "ugv"
    # repulsion is active around both encounters (t ≈ 20 s and t ≈ 38–42 s) and not in between
    starts = [e.t for e in record.events if e.kind == "repulsion_start" and e.robot_id == "tracker"]
    assert any(15 < t < 24 for t in starts) and any(35 < t < 46 for t in starts)
    assert not any(28 < t < 34 for t in starts)
    topics, n = _mcap_topics(tmp_path / "log.mcap")
    assert {"/robots/tracker/pose", "/events", "/scene", "/metrics", "/tf"} <= topics and n > 1000


def test_paper_indoor_gnc_tracking_within_10_percent_of_the_field_alone(tmp_path):
    _, payload, _ = run_scenario(load_scenario("paper-indoor-gnc"), tmp_path)
    tracker = payload["robots"]["tracker"]
    for key, base in BASELINE_9633A8B["paper-indoor-gnc"]["tracker"].items():
        assert tracker[key] <= 1.10 * base, (key, tracker[key], base)


def test_leader_follower_keeps_formation(tmp_path):
    record, payload, _ = run_scenario(load_scenario("paper-leader-follower"), tmp_path)
    base = BASELINE_9633A8B["paper-leader-follower"]
    _safe_and_grounded(record, payload, ("leader", "follower1", "follower2"))
    t = payload["mission"]["mission_time_s"]  # the leader's loop, takeoff and landings left out
    assert _within(t, base["mission_time_s"]) and 120 < t < 160, t  # the paper: 140 s
    for f in ("follower1", "follower2"):
        r = payload["robots"][f]
        formed = r["formation_formed_s"] - _task_start(record, f, "follow_leader")
        # from the takeoff's 2.5 m the followers now climb to their formation heights (35-40 m) inside this
        # time, which at 9633a8b they started at: the bound is the test's own from then, not the baseline's ±10 %
        assert formed < 40, (f, formed)
        assert r["formation_distance_dev_max_frac"] < 0.2  # within ±20 % of the set distance
        assert r["formation_distance_dev_max_frac"] <= 1.10 * base[f]["formation_distance_dev_max_frac"]


def test_interrupted_run_leaves_a_readable_log(tmp_path):
    out = tmp_path / "run"
    # a mission long enough (30 min, not stopping when done) that Ctrl-C lands in the engine, however fast it is
    doc = yaml.safe_load(shipped_scenarios()["paper-leader-follower"].read_text())
    doc["run"].update(duration_s=1800.0, stop_when_done=False)
    scenario = tmp_path / "long.yaml"
    scenario.write_text(yaml.safe_dump(doc))
    # SIGINT's default action in the child even under a parent that ignores it (a shell's background job)
    proc = subprocess.Popen([sys.executable, "-m", "swarmgnc.cli", "run", str(scenario), "--out",
                             str(out), "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    log = out / "log.mcap"
    deadline = time.time() + 240
    while time.time() < deadline and not (log.exists() and log.stat().st_size > 20_000):
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted" in err
    topics, n = _mcap_topics(log)
    assert "/robots/leader/pose" in topics and n > 10
    saved = json.loads((out / "metrics.json").read_text())
    assert saved["mission"]["interrupted"] is True and not saved["mission"]["completed"]


def _raise_in_guidance_at(engine, tick, exc):
    real_step, calls = engine.guidance.step, [0]

    def step(*a, **kw):
        calls[0] += 1
        if calls[0] == tick:
            raise exc
        return real_step(*a, **kw)

    engine.guidance.step = step


def test_ctrl_c_inside_compiled_code_is_an_interrupt_not_a_crash():
    # Ctrl-C that lands while a numba kernel calls back into Python surfaces as a SystemError chained to the
    # KeyboardInterrupt (seen on CI): the run must end as interrupted with its record, like a plain Ctrl-C
    from swarmgnc.sim.engine import MissionEngine

    try:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as ki:
            raise SystemError("returned a result with an exception set") from ki
    except SystemError as err:
        chained = err
    engine = MissionEngine(parse_scenario(TINY))
    _raise_in_guidance_at(engine, 101, chained)
    record = engine.run()
    assert record.interrupted and not record.completed
    assert record.robots["d1"].t[-1] == pytest.approx(99 * engine.dt)  # the ticks before the one interrupted
    # any other SystemError is a real failure and propagates
    engine = MissionEngine(parse_scenario(TINY))
    _raise_in_guidance_at(engine, 5, SystemError("a genuine bug"))
    with pytest.raises(SystemError, match="genuine bug"):
        engine.run()


def test_survey_three_drones_cover_the_area_faster_than_one(tmp_path):
    rec3, three, _ = run_scenario(load_scenario("paper-survey-3"), tmp_path / "3")
    rec1, one, _ = run_scenario(load_scenario("paper-survey-1"), tmp_path / "1")
    _safe_and_grounded(rec3, three, ("d1", "d2", "d3"))
    _safe_and_grounded(rec1, one, ("d1",))
    for m in (three["mission"], one["mission"]):
        assert m["coverage_fraction"] > 1 - 1e-9  # every point of the polygon inside a footprint
        assert abs(m["survey_area_m2"] - 87_000) < 200
        assert 15 <= m["photos"] <= 40
    t3, t1 = three["mission"]["mission_time_s"], one["mission"]["mission_time_s"]
    print(f"survey: three drones {t3:.0f} s, one drone {t1:.0f} s (paper: ~160 s vs ~330 s)")
    assert t3 < 0.65 * t1
    assert _within(t3, BASELINE_9633A8B["paper-survey-3"]["mission_time_s"]), t3
    assert _within(t1, BASELINE_9633A8B["paper-survey-1"]["mission_time_s"]), t1


def test_ugv_patrol_routes_completed(tmp_path):
    record, payload, _ = run_scenario(load_scenario("paper-ugv-patrol"), tmp_path)
    _safe_and_grounded(record, payload)  # ground robots only
    for rid, length, paper_time in (("car1", 1770, 390), ("car2", 2390, 490)):
        r = payload["robots"][rid]
        assert abs(r["route_length_m"] - length) < 0.03 * length
        assert r["cross_track_rmse_m"] < 1.0
        # 5 m/s plus launch, corners and return: within 15 % of the paper's time
        assert abs(r["mission_time_s"] - paper_time) < 0.15 * paper_time
        assert _within(r["mission_time_s"], BASELINE_9633A8B["paper-ugv-patrol"][rid]["mission_time_s"])


def test_solar_farm_inspection_is_safe_and_lands_every_drone(tmp_path):
    # our own scenario (no paper figures): drones and cars among panel rows, a truck and a crane, in wind
    record, payload, _ = run_scenario(load_scenario("solar-farm-inspection"), tmp_path)
    _safe_and_grounded(record, payload, ("survey1", "survey2", "inspector"))
    assert payload["mission"]["coverage_fraction"] > 0.999


def test_the_scenario_example_in_the_docs_validates_and_runs(tmp_path):
    text = (Path(__file__).resolve().parents[1] / "docs" / "scenarios.md").read_text()
    example = text.split("```yaml\n", 1)[1].split("```", 1)[0]
    path = tmp_path / "example.yaml"
    path.write_text(example)
    sc = load_scenario(str(path))
    sc.run.duration_s = 8.0  # a short piece of it is enough here
    _, payload, _ = run_scenario(sc, tmp_path / "out")
    assert payload["mission"]["collisions"] == 0 and payload["robots"]["drone"]["tracks"] == "ugv"


def test_a_slow_first_tick_says_that_kernels_compile_once(monkeypatch):
    import io
    import threading

    from swarmgnc.core import jit

    monkeypatch.setattr(jit, "_compile_notice_said", threading.Event())
    quiet = io.StringIO()
    with jit.compile_notice(after_s=5.0, stream=quiet):
        pass  # a warm cache: done long before the notice is due
    assert quiet.getvalue() == ""
    said = io.StringIO()
    for _ in range(2):
        with jit.compile_notice(after_s=0.05, stream=said):
            time.sleep(0.5)
    assert said.getvalue().count("compiling swarmgnc's kernels") == 1
    with jit.compile_notice(enabled=False, after_s=0.0, stream=quiet):
        time.sleep(0.2)
    assert quiet.getvalue() == ""
