"""Honest outcomes: a run with a collision, crash, robot below ground or blocked robot is not a success; the
console line, summary.md, report.html and metrics.json lead with it and ``swarmgnc run`` exits 3 or 4."""

import json
from types import SimpleNamespace

import pytest
import yaml

from swarmgnc.cli import main
from swarmgnc.comms.messages import Event
from swarmgnc.mission import metrics
from swarmgnc.mission.record import RunRecord

# the potential field turned off entirely, so that nothing but a safety layer could keep them apart
WEAK = {"eta": 0.0, "eta_static": 0.0, "emergency_side_gain": 0.0, "vortex_gain": 0.0}


def _scenario(tmp_path, name, d2_start, d2_goal, safety):
    data = {
        "name": name, "seed": 1, "safety": {"enabled": safety},
        "robots": [
            {"id": "d1", "kind": "quadrotor", "preset": "aero", "initial": {"position": [0, 0, -2]},
             "state_source": "mocap", "guidance": dict(WEAK)},
            {"id": "d2", "kind": "quadrotor", "preset": "aero", "initial": {"position": d2_start},
             "state_source": "mocap", "guidance": dict(WEAK)},
        ],
        "tasks": [{"type": "goto", "robot": "d1", "position": [8, 0, -2], "speed": 2},
                  {"type": "goto", "robot": "d2", "position": d2_goal, "speed": 2}],
        "run": {"duration_s": 12, "physics_hz": 1000, "guidance_hz": 50, "log_hz": 10},
    }
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_head_on_collision_exits_3_and_says_so_first(tmp_path, capsys):
    path = _scenario(tmp_path, "headon", [8, 0, -2], [0, 0, -2], safety=False)
    out = tmp_path / "out"
    status = main(["run", str(path), "--out", str(out)])
    console = capsys.readouterr().out.splitlines()
    assert status == metrics.EXIT_UNSAFE == 3
    assert console[0].startswith("headon: UNSAFE: ") and "collision" in console[0] and "d1–d2" in console[0]
    first = (out / "summary.md").read_text().splitlines()[0]
    assert first.startswith("UNSAFE: ") and "collision" in first
    verdict = json.loads((out / "metrics.json").read_text())["outcome"]
    assert verdict["success"] is False and verdict["status"] == "unsafe" and verdict["exit_status"] == 3
    assert verdict["collisions"] >= 1
    for key in ("obstacle_collisions", "crashes", "below_ground", "blocked", "completed"):
        assert key in verdict
    page = (out / "report.html").read_text()
    banner = page.index('class="note unsafe"')
    assert banner < page.index("<h2>Mission</h2>") and "UNSAFE: " in page[banner:banner + 300]


def test_clean_run_exits_0(tmp_path, capsys):
    # parallel lanes 4 m apart: nothing to avoid
    path = _scenario(tmp_path, "lanes", [0, 4, -2], [8, 4, -2], safety=False)
    out = tmp_path / "out"
    status = main(["run", str(path), "--out", str(out)])
    console = capsys.readouterr().out.splitlines()
    assert status == 0
    assert console[0].startswith("lanes: OK: completed in ")
    verdict = json.loads((out / "metrics.json").read_text())["outcome"]
    assert verdict["success"] is True and verdict["collisions"] == 0 and verdict["completed"] is True
    assert (out / "summary.md").read_text().startswith("OK: completed in ")


def _fake(events, collisions=0, obstacle_collisions=0, completed=True, **extra):
    engine = SimpleNamespace(collisions=collisions, obstacle_collisions=obstacle_collisions, completed=completed,
                             interrupted=False, done_at=20.0, _has_finite=True, **extra)
    record = RunRecord(scenario="x", seed=0, events=events, completed=completed)
    return engine, record


def test_crash_and_below_ground_are_unsafe():
    engine, record = _fake([Event(30.1, "d5", "crash", {"impact_speed_m_s": 4.2})], below_ground=1)
    v = metrics.outcome(engine, record)
    assert v["status"] == "unsafe" and v["exit_status"] == 3 and v["crashes"] == 1 and v["below_ground"] == 1
    assert v["headline"] == "UNSAFE: 1 crash (d5 at 30.1 s, 4.2 m/s), 1 robot below ground"


def test_crash_speed_from_the_engine_s_impact_components():
    data = {"time": 6.4, "cause": "horizontal_speed", "impact_vz": 0.6, "impact_vh": 0.8, "tilt_deg": 26.5}
    engine, record = _fake([Event(6.4, "d4", "crash", data)], crashes=1)
    assert metrics.outcome(engine, record)["headline"] == "UNSAFE: 1 crash (d4 at 6.4 s, 1.0 m/s, horizontal speed)"


def test_obstacle_collision_is_unsafe_even_when_completed():
    engine, record = _fake([Event(7.25, "d1", "collision", {"with": "obstacle", "clearance_m": -0.2})],
                           obstacle_collisions=1)
    v = metrics.outcome(engine, record)
    assert v["success"] is False and v["obstacle_collisions"] == 1 and v["completed"] is True
    assert v["headline"] == "UNSAFE: 1 obstacle collision (d1 at 7.2 s, -0.20 m)"


@pytest.mark.parametrize("events,completed", [
    ([Event(12.0, "g1", "blocked", {"where": [1, 2, 0], "why": "no free path"})], True),
    ([], False),
])
def test_blocked_or_not_completed_fails_with_4(events, completed):
    engine, record = _fake(events, completed=completed)
    v = metrics.outcome(engine, record)
    assert v["status"] == "failed" and v["exit_status"] == 4 and not v["success"]
    if events:
        assert v["blocked"] == 1 and "g1 at 12.0 s: no free path" in v["headline"]
    else:
        assert v["headline"] == "FAILED: not completed"


def test_absent_counts_are_zero_and_a_run_without_finite_tasks_can_succeed():
    engine, record = _fake([], completed=False)
    engine._has_finite = False  # hover/track only: nothing to complete
    v = metrics.outcome(engine, record)
    assert v["success"] is True and v["completed"] is None and v["crashes"] == 0 and v["below_ground"] == 0


def test_a_companion_run_behind_the_wall_clock_says_so_in_its_headline():
    """A run with bound vehicles whose clock slipped (mavlink.companion): still ok, the slip named after the
    safety counts and kept in metrics.json."""
    slips = [Event(8.0, "", "behind_wall_clock", {"behind_s": 0.7, "total_s": 0.7}),
             Event(9.5, "", "behind_wall_clock", {"behind_s": 1.6, "total_s": 2.3})]
    engine, record = _fake(slips)
    v = metrics.outcome(engine, record)
    assert v["status"] == "ok" and v["behind_wall_clock_s"] == 2.3
    assert v["headline"] == ("OK: completed in 20.0 s, 0 collisions, 0 crashes; behind the wall clock 2 times "
                             "(2.3 s slipped: the bound vehicles flew on)")
    assert "behind_wall_clock_s" not in metrics.outcome(*_fake([]))


def test_the_wall_pacer_counts_the_time_it_gave_up():
    import time

    from swarmgnc.mavlink.pacing import WallPacer

    pacer = WallPacer(speed=2.0, max_lag_s=0.1)
    pacer.wait(0.0, [], None)            # anchors
    pacer.wait(0.1, [], None)            # due 0.05 s later: waits for it
    assert pacer.overruns == 0
    time.sleep(0.4)                      # a stall: 0.2 (simulated) was due 0.1 s after the anchor
    pacer.wait(0.2, [], None)
    assert pacer.overruns == 1 and 0.25 < pacer.slipped_s < 1.0
