"""Scenario files, the mission engine and the paper's missions end to end (issue: guidance and missions)."""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from swarmgnc.experiments.mission_run import run_scenario
from swarmgnc.mission.schema import load_scenario, parse_scenario, shipped_scenarios

from helpers_mission import mcap_topics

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
    topics, n = mcap_topics(log)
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
