"""A robot lost mid-mission (issue 12, item 5; mission/reassign.py, mission/failsafe.py, net/failover.py): its
body fails safe (hold, then land), its remaining survey lanes go to a teammate, the run goes on — in one process
(a scenario fault) and with the robot's process killed under `swarmgnc launch`."""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from helpers_net import cli, env
from swarmgnc.mission import metrics as mission_metrics
from swarmgnc.mission import reassign
from swarmgnc.mission.failsafe import CompanionLoss, stopping_point
from swarmgnc.mission.schema import load_scenario
from swarmgnc.sim.engine import MissionEngine

_env, _cli = env, cli


def mini_survey(path: Path, lost_at: float | None, duration: float = 120.0) -> Path:
    """Three motion-capture drones in the air at 15 m surveying a 60 m × 90 m field at 4 m/s (one lane each)."""
    fault = f"faults:\n  - {{type: robot_lost, robot: d2, at_s: {lost_at}}}\n" if lost_at is not None else ""
    robots = "\n".join(f"  - {{id: d{k + 1}, kind: quadrotor, preset: aero, initial: {{position: [-5.0, {6.0 * (k - 1)},"
                       f" -15.0]}}, controller: bs, state_source: mocap}}" for k in range(3))
    path.write_text(f"name: mini-survey\nseed: 1\nrobots:\n{robots}\ntasks:\n"
                    "  - {type: survey, robots: [d1, d2, d3], altitude_m: 15.0, speed: 4.0,"
                    " polygon: [[0, 0], [60, 0], [60, 90], [0, 90]]}\n"
                    f"{fault}run: {{duration_s: {duration}, physics_hz: 1000, guidance_hz: 20, log_hz: 10}}\n")
    return path


def _run(path):
    engine = MissionEngine(load_scenario(str(path)))
    record = engine.run()
    return engine, record, mission_metrics.compute(engine, record)


def test_a_drone_lost_mid_survey_hands_its_lanes_over_and_lands(tmp_path):
    engine, record, m = _run(mini_survey(tmp_path / "s.yaml", lost_at=12.0))
    lost = [e for e in record.events if e.kind == "robot_lost"]
    moved = [e for e in record.events if e.kind == "work_reassigned"]
    assert [(e.robot_id, e.t) for e in lost] == [("d2", 12.0)]
    assert len(moved) == 1 and moved[0].data["from"] == "d2" and moved[0].data["to"] in ("d1", "d3")
    d2_photos = sum(1 for p in record.photos if p.robot_id == "d2")
    assert d2_photos + moved[0].data["photos"] == 8  # its share: 8 photos, the ones not taken handed over
    # the whole field photographed all the same, nobody hit anything, the mission completed
    assert m["mission"]["coverage_fraction"] > 0.999
    assert m["outcome"]["collisions"] == 0 and m["outcome"]["crashes"] == 0 and m["mission"]["completed"]
    assert m["robots_lost"]["d2"]["reassigned"][0]["to"] == moved[0].data["to"]
    # its body: brakes and holds near its stopping point for hold_s, then lands and disarms
    tr = record.robots["d2"]
    k0 = int(np.searchsorted(tr.t, 12.0))
    hold = stopping_point(tr.p[k0], tr.v[k0], CompanionLoss().brake_mps2)
    during = (tr.t > 14.0) & (tr.t < 12.0 + CompanionLoss().hold_s)
    assert np.max(np.linalg.norm(tr.p[during] - hold, axis=1)) < 1.0
    assert tr.p[-1, 2] > -0.2 and np.linalg.norm(tr.v[-1]) < 0.05  # on the ground, at rest
    assert any(e.kind == "disarmed" and e.robot_id == "d2" for e in record.events)


def test_no_teammate_with_the_endurance_gets_nothing_and_it_is_said(tmp_path, monkeypatch):
    monkeypatch.setattr(reassign, "endurance_left_s", lambda engine, i: 30.0)
    engine, record, m = _run(mini_survey(tmp_path / "s.yaml", lost_at=12.0))
    failed = [e for e in record.events if e.kind == "reassign_failed"]
    assert len(failed) == 1 and failed[0].data["photos"] > 0
    assert "d1 needs" in failed[0].data["why"] and "30 s of endurance" in failed[0].data["why"]
    assert not any(e.kind == "work_reassigned" for e in record.events)
    assert m["mission"]["coverage_fraction"] < 0.9  # d2's lane is missing, and the report says so
    assert m["outcome"]["collisions"] == 0 and m["outcome"]["crashes"] == 0


def test_launch_with_the_robots_process_lost_flies_on_and_reassigns_as_run(tmp_path):
    """The scenario's fault kills d2's process at 6 s: the simulator's failover flies its body, the coordinator
    hands its lanes to the teammate `swarmgnc run` chose; a 14 s run (cut short: status 4)."""
    path = mini_survey(tmp_path / "s.yaml", lost_at=6.0, duration=14.0)
    run = _cli("run", str(path), "--quiet", "--out", str(tmp_path / "run"))
    launch = _cli("launch", str(path), "--quiet", "--out", str(tmp_path / "launch"), "--timeout", "60")
    assert launch.returncode == run.returncode == 4, launch.stderr
    assert "launch: robot d2 exited with status -9" in launch.stderr
    a = json.loads((tmp_path / "run" / "metrics.json").read_text())
    b = json.loads((tmp_path / "launch" / "metrics.json").read_text())
    lost = b["robots_lost"]["d2"]
    assert lost["by"] == "liveliness" and lost["takeover_t"] == 6.0 and lost["silent_s"] < 2.0
    assert lost["t"] == pytest.approx(6.05)  # the next guidance tick
    assert lost["reassigned"] == a["robots_lost"]["d2"]["reassigned"]
    assert b["outcome"]["collisions"] == 0 and b["outcome"]["crashes"] == 0
    # the simulator's autopilot holds the body as the one-process failsafe does (the same stopping point)
    assert b["robots"]["d2"]["distance_m"] == pytest.approx(a["robots"]["d2"]["distance_m"], abs=0.5)


def test_a_killed_robot_process_is_flown_by_the_simulator_then_rejoins(tmp_path):
    """SIGKILL the tracker drone's process 2 s into paper-indoor-gnc: noticed within 2 s, the simulator flies its
    body; a new `swarmgnc robot tracker` takes its body back and the run ends normally."""
    import socket

    from swarmgnc.net.failover import PlantClock

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        hub = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    me = [sys.executable, "-m", "swarmgnc.cli"]
    common = ["--duration", "20", "--timeout", "60"]
    robot = [*me, "robot", "tracker", "--scenario", "paper-indoor-gnc", "--connect", hub, *common]
    cmds = {"sim": [*me, "sim", "serve", "paper-indoor-gnc", "--listen", hub, *common]}
    for rid in ("ugv", "tracker", "traveller"):
        cmds[rid] = [*me, "robot", rid, "--scenario", "paper-indoor-gnc", "--connect", hub, *common]
    cmds["coordinator"] = [*me, "coordinator", "paper-indoor-gnc", "--out", str(tmp_path / "run"), "--connect", hub,
                           "--quiet", *common]
    procs, clock = {}, None

    def start(name, cmd):
        procs[name] = subprocess.Popen(cmd, env=_env(), stdout=subprocess.DEVNULL,
                                       stderr=open(tmp_path / f"{name}.log", "w"))

    try:
        for name, cmd in cmds.items():
            start(name, cmd)
            if name == "sim":
                time.sleep(0.3)
        clock = PlantClock(hub, 1000.0)
        deadline = time.monotonic() + 900  # as --start-timeout: the processes may compile their robots first
        while clock.t < 2.0:  # 2 s simulated: every process in its loop
            assert time.monotonic() < deadline and procs["coordinator"].poll() is None
            time.sleep(0.05)
        assert all(p.poll() is None for p in procs.values())
        t_kill = time.time()
        procs["tracker"].send_signal(signal.SIGKILL)
        while "tracker's process is gone" not in (tmp_path / "sim.log").read_text():
            assert time.time() - t_kill < 30
            time.sleep(0.1)
        start("tracker again", robot)
        assert procs["coordinator"].wait(timeout=240) in (0, 3, 4)
        assert procs["sim"].wait(timeout=30) == 0 and procs["tracker again"].wait(timeout=30) == 0
    finally:
        if clock is not None:
            clock.close()
        for p in procs.values():
            if p.poll() is None:
                p.kill()
            p.wait()
    sim_log = (tmp_path / "sim.log").read_text()
    assert "robot tracker's process is gone; its autopilot flies it" in sim_log
    assert "robot tracker's process is back; it flies its body from step" in sim_log
    assert sim_log.count("is gone") == 1  # the others ending with the run are not lost robots
    assert "rejoined the run at step" in (tmp_path / "tracker again.log").read_text()
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    lost = m["robots_lost"]["tracker"]
    assert 0.0 < lost["detected_unix_s"] - t_kill < 2.0
    assert lost["t"] < lost["rejoined_t"]
    assert m["outcome"]["crashes"] == 0 and m["outcome"]["collisions"] == 0
    assert m["mission"]["events"]["robot_lost"] == 1 and m["mission"]["events"]["robot_rejoined"] == 1


@pytest.mark.parametrize("case", range(2))
def test_seeded_losses_of_any_drone_at_any_time_still_cover_the_field(tmp_path, case):
    """Which drone dies and when (10–90 % of the mission, about 60 s without a loss) drawn from a seeded
    generator, not chosen."""
    rng = np.random.default_rng([12, case])
    rid, at = f"d{int(rng.integers(1, 4))}", round(float(rng.uniform(6.0, 54.0)), 2)
    path = mini_survey(tmp_path / "s.yaml", lost_at=None)
    path.write_text(path.read_text().replace("run:", f"faults:\n  - {{type: robot_lost, robot: {rid}, at_s: {at}}}\nrun:"))
    engine, record, m = _run(path)
    lost = m["robots_lost"][rid]
    assert lost["t"] == pytest.approx(at, abs=0.05)
    assert m["outcome"]["collisions"] == 0 and m["outcome"]["crashes"] == 0 and m["mission"]["completed"]
    assert m["mission"]["coverage_fraction"] > 0.999, (rid, at, lost)
    assert lost["failsafe_done"] and not lost["crashed"] and lost["end_height_m"] < 0.2


def test_a_fault_on_an_unknown_robot_is_a_one_line_error(tmp_path):
    from swarmgnc.core.errors import UserError

    path = mini_survey(tmp_path / "s.yaml", lost_at=3.0)
    path.write_text(path.read_text().replace("robot: d2, at_s", "robot: d9, at_s"))
    with pytest.raises(UserError, match=r"faults\[0\]\.robot: unknown robot 'd9'$"):
        load_scenario(str(path))
