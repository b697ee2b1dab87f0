"""The cold-cache compile on two processes (sim/warmup.py): when it is used, and that a run compiled that way
gives the numbers of a run without it (only the on-disk cache is shared)."""

import json

import yaml

from swarmgnc.core import jit
from swarmgnc.experiments.mission_run import run_scenario
from swarmgnc.mission.schema import parse_scenario, resolve
from swarmgnc.sim import warmup


def test_wanted_follows_the_cache_and_the_override(tmp_path, monkeypatch):
    monkeypatch.setattr(jit, "CACHE_DIR", tmp_path)
    monkeypatch.setattr(warmup, "_free_cores", lambda: 2)
    monkeypatch.delenv(warmup.ENV_JOBS, raising=False)
    assert jit.cache_is_cold() and warmup.wanted()
    (tmp_path / "sim").mkdir()
    (tmp_path / "sim" / "fleet.quad_fleet_advance-1.py311.nbi").write_bytes(b"")
    assert not jit.cache_is_cold() and not warmup.wanted()  # warm: nothing to share
    monkeypatch.setenv(warmup.ENV_JOBS, "2")
    assert warmup.wanted()
    monkeypatch.setenv(warmup.ENV_JOBS, "1")
    assert not warmup.wanted()
    monkeypatch.setenv(warmup.ENV_JOBS, "two")
    assert not warmup.wanted()
    monkeypatch.setattr(warmup, "_free_cores", lambda: 1)
    monkeypatch.delenv(warmup.ENV_JOBS)
    (tmp_path / "sim" / "fleet.quad_fleet_advance-1.py311.nbi").unlink()
    assert not warmup.wanted()  # one core: a second process would only compete with this one


def _short(name: str, seconds: float):
    data = yaml.safe_load(resolve(name).read_text())
    data["run"]["duration_s"] = seconds
    return parse_scenario(data)


def test_a_run_with_the_second_process_gives_the_same_numbers(tmp_path, monkeypatch):
    # paper-leader-follower: quadrotors and a ground robot, so the child also compiles the ground fleet
    scenario = _short("paper-leader-follower", 4.0)
    monkeypatch.setenv(warmup.ENV_JOBS, "1")
    _, alone, _ = run_scenario(scenario, tmp_path / "alone")
    monkeypatch.setenv(warmup.ENV_JOBS, "2")
    calls = []
    real = warmup.CompileAlongside.wait
    monkeypatch.setattr(warmup.CompileAlongside, "wait", lambda self: calls.append(real(self)) or calls[-1])
    _, shared, _ = run_scenario(scenario, tmp_path / "shared")
    assert calls == [True]  # the second process ran the scenario's guidance tick and exited cleanly
    assert json.dumps(alone, sort_keys=True, default=str) == json.dumps(shared, sort_keys=True, default=str)


def test_a_failing_second_process_only_costs_time(tmp_path, monkeypatch):
    scenario = _short("paper-indoor-gnc", 2.0)
    monkeypatch.setenv(warmup.ENV_JOBS, "2")
    monkeypatch.setattr(warmup.CompileAlongside, "__init__", _broken_init)
    _, metrics, _ = run_scenario(scenario, tmp_path / "run")
    assert metrics["mission"]["simulated_s"] > 1.9


def _broken_init(self, scenario, seed, ground):
    import subprocess
    import sys

    self._file = type("F", (), {"name": "/nonexistent/swarmgnc-warmup.json"})()
    self.proc = subprocess.Popen([sys.executable, "-c", "import sys; sys.exit('no scenario')"],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
