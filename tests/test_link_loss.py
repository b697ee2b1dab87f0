"""A robot's radio link to the coordinator lost mid-mission (issue 12, item 5; mission/failsafe.py LinkLossTask,
net/link_loss.py): the robot holds, returns to its launch point and lands on its own computer, its remaining
lanes go to a teammate — in one process (`swarmgnc run`) and among real-time processes (`launch --realtime`)."""

import json
from pathlib import Path

import numpy as np
import pytest

from helpers_net import cli
from swarmgnc.core.errors import UserError
from swarmgnc.mission import metrics as mission_metrics
from swarmgnc.mission.failsafe import CompanionLoss, stopping_point
from swarmgnc.mission.schema import load_scenario
from swarmgnc.sim.engine import MissionEngine
from test_failover import mini_survey


def link_survey(path: Path, at_s: float, duration: float, extra: str = "") -> Path:
    mini_survey(path, lost_at=None, duration=duration)
    path.write_text(path.read_text().replace(
        "run:", f"faults:\n  - {{type: link_lost, robot: d2, at_s: {at_s}}}\n{extra}run:"))
    return path


def test_one_process_holds_then_returns_home_and_lands_and_hands_its_lanes_over(tmp_path):
    engine = MissionEngine(load_scenario(str(link_survey(tmp_path / "s.yaml", 6.0, 45.0))))
    record = engine.run()
    m = mission_metrics.compute(engine, record)
    lost = m["robots_lost"]["d2"]
    assert lost["failsafe"] == "link_loss" and lost["t"] == pytest.approx(9.0)  # 3 s of silence (the default)
    assert lost["reassigned"] and lost["reassigned"][0]["to"] in ("d1", "d3")
    assert m["outcome"]["collisions"] == 0 and m["outcome"]["crashes"] == 0 and not lost["crashed"]
    # home: it started at (-5, 0) 15 m up; it lands there, disarmed
    assert lost["failsafe_done"] and lost["failsafe_phase"] == "landed"
    assert lost["end_from_launch_m"] < 1.0 and lost["end_height_m"] < 0.1
    tr = record.robots["d2"]  # braked to its stopping point and held there for hold_s (5 s) before the return
    k0 = int(np.searchsorted(tr.t, 9.0))
    hold = stopping_point(tr.p[k0], tr.v[k0], CompanionLoss().brake_mps2)
    during = (tr.t > 12.5) & (tr.t < 14.0)
    assert np.max(np.linalg.norm(tr.p[during] - hold, axis=1)) < 1.0
    phases = [e.data["phase"] for e in record.events if e.robot_id == "d2" and e.kind == "flight_phase"
              and e.data["task"] == "link_loss"]
    assert phases[:2] == ["hold", "return"] and phases[-1] == "landed"


def test_a_land_action_lands_where_it_is_and_bad_settings_are_refused(tmp_path):
    path = link_survey(tmp_path / "s.yaml", 6.0, 30.0, "link_loss: {timeout_s: 0.5, hold_s: 2.0, action: land}\n")
    engine = MissionEngine(load_scenario(str(path)))
    record = engine.run()
    lost = mission_metrics.compute(engine, record)["robots_lost"]["d2"]
    assert lost["t"] == pytest.approx(6.5) and lost["failsafe_phase"] == "landed" and not lost["crashed"]
    assert lost["end_from_launch_m"] > 10.0  # came down where it held, not at home
    for bad, word in (("link_loss: {timeout_s: 0}\n", "timeout_s"), ("link_loss: {action: fly_on}\n", "action")):
        with pytest.raises(UserError, match=word):
            load_scenario(str(link_survey(tmp_path / "b.yaml", 6.0, 30.0, bad)))


def test_a_cut_shorter_than_the_timeout_is_no_link_loss(tmp_path):
    """The link heard again within timeout_s (3 s): nobody notices, d2 flies its own lane to the end."""
    path = link_survey(tmp_path / "s.yaml", 6.0, 120.0)
    path.write_text(path.read_text().replace("at_s: 6.0}", "at_s: 6.0, for_s: 2.5}"))
    engine = MissionEngine(load_scenario(str(path)))
    m = mission_metrics.compute(engine, engine.run())
    assert "robots_lost" not in m and m["outcome"]["status"] == "ok" and m["robots"]["d2"]["completed"]


def test_a_generated_ring_with_two_links_cut_at_once_fails_safe():
    """One case of benchmarks/link_loss_random.py (seed 14, case 3): six drones 2.3 km from the origin in a
    ring, crossing at its centre; d1's and d3's links cut at the same instant in the takeoff. Both return to
    their launch points, which are two teammates' destinations: those land beside them (``landing_moved``),
    where they used to hover above them for ever."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import link_loss_random as battery

    case = battery.generate(14, 3)
    assert case["layout"] == "ring" and len(case["scenario"]["robots"]) == 6 and case["plan"]["together"]
    got = battery.run_case(case)
    assert battery.verdict(case, got) == []
    assert sorted(got["cut_at"]) == ["d1", "d3"] and len(set(got["cut_at"].values())) == 1


def test_lockstep_processes_refuse_a_link_loss_in_one_line(tmp_path):
    path = link_survey(tmp_path / "s.yaml", 6.0, 10.0)
    got = cli("launch", str(path), "--quiet", "--out", str(tmp_path / "run"), "--timeout", "30", timeout=120)
    assert got.returncode == 2, got.stderr
    assert "link_lost fault needs --realtime" in got.stderr and "Traceback" not in got.stderr


def test_in_real_time_a_killed_process_and_a_cut_link_at_once_both_fail_safe(tmp_path):
    """`launch --realtime`, two faults at 6 s: d2's process killed (the simulator notices its token go, flies its
    body: brake, hold, land, and speaks for it), d3's link to the coordinator cut (both ends notice after 3 s
    of silence; d3 holds then returns on its own computer). The coordinator gives both shares to d1. The
    figures of a loaded machine differ from lockstep's (held replies): only the failsafes' are asserted."""
    path = link_survey(tmp_path / "s.yaml", 6.0, 16.0)
    path.write_text(path.read_text().replace("robot: d2, at_s: 6.0}", "robot: d3, at_s: 6.0}\n"
                                             "  - {type: robot_lost, robot: d2, at_s: 6.0}"))
    got = cli("launch", str(path), "--realtime", "--quiet", "--out", str(tmp_path / "rt"), "--timeout", "60")
    assert got.returncode == 4, got.stderr  # cut short, nothing unsafe
    assert "launch: robot d2 exited with status -9" in got.stderr
    m = json.loads((tmp_path / "rt" / "metrics.json").read_text())
    assert m["outcome"]["collisions"] == 0 and m["outcome"]["crashes"] == 0
    killed, cut = m["robots_lost"]["d2"], m["robots_lost"]["d3"]
    # the same hand-overs as in one process: d2's lanes to d3 (whose cut nobody knows of for 3 s), then all of
    # d3's share, d2's lanes with it, to d1
    engine = MissionEngine(load_scenario(str(path)))
    alone = mission_metrics.compute(engine, engine.run())["robots_lost"]
    for rid, lost in (("d2", killed), ("d3", cut)):
        assert [r["to"] for r in lost["reassigned"]] == [r["to"] for r in alone[rid]["reassigned"]]
        assert not lost["crashed"]
    assert [r["to"] for r in cut["reassigned"]] == ["d1"] * len(cut["reassigned"])
    # the killed one: noticed by its token at once, its body held then landing on the simulator's autopilot
    assert killed["by"] == "liveliness" and 6.0 <= killed["takeover_t"] < 6.5 and killed["silent_s"] < 2.0
    assert killed["failsafe_phase"] in ("hold", "land") and killed["end_height_m"] > 5.0
    procs = json.loads((tmp_path / "rt" / "realtime.json").read_text())["processes"]
    sim = procs["sim"]
    assert [t["robot"] for t in sim["takeovers"]] == ["d2"]
    assert sim["flown"]["d2"] >= 0.9 * (16.0 - killed["takeover_t"]) * 500  # every control period from then on
    # the cut one: 3 s of silence at both ends, then its own failsafe (its guidance and safety layer on)
    assert cut["by"] == "link_loss" and cut["failsafe"] == "link_loss" and 8.9 <= cut["t"] < 9.6
    robot = procs["robot d3"]
    assert 8.9 <= robot["link_lost_t"] < 9.6 and robot["link_cut_messages"] > 100  # 20 Hz from 6 s on
    assert robot["link_failsafe_phase"] in ("hold", "return")
    assert procs["robot d1"]["link_lost_t"] is None and procs["robot d1"]["link_cut_messages"] == 0


def test_heartbeats_keep_a_stalled_process_linked_and_stop_while_the_link_is_cut(tmp_path):
    """The link's own pulse (net.link_loss.Heartbeat, from a thread): a coordinator whose main loop sends no
    guidance for a while (a kernel compiled mid-run) is still heard, so no robot flies its failsafe for it; while
    a link_lost fault cuts the link, the robot neither hears the coordinator's beats nor sends its own."""
    zenoh = pytest.importorskip("zenoh")
    import time

    from swarmgnc.net.link_loss import BEAT_PERIOD_S, BeatListener, Heartbeat, LinkWatch

    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"peer"')
    cfg.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(cfg)
    try:
        engine = MissionEngine(load_scenario(str(link_survey(tmp_path / "s.yaml", 6.0, 30.0))))
        watch = LinkWatch(engine, engine.team.ids.index("d2"))
        watch.connect(session)
        coordinator = Heartbeat(session, "coordinator")
        robot_beats = BeatListener(session, "d2")
        time.sleep(20 * BEAT_PERIOD_S)  # the coordinator's main loop says nothing
        assert watch.arrived(5.0, None) is None and watch.heard_t == 5.0
        assert robot_beats.take() and robot_beats.received >= 10
        assert watch.arrived(5.5, np.zeros(30)) is not None and watch.heard_t == 5.5
        assert watch.arrived(6.5, np.zeros(30)) is None and watch.cut_messages == 1  # cut from 6 s on
        time.sleep(4 * BEAT_PERIOD_S)
        robot_beats.take()  # (one may have been on its way)
        time.sleep(10 * BEAT_PERIOD_S)
        assert watch.arrived(7.0, None) is None and watch.heard_t == 5.5  # its beats do not get through the cut
        assert not robot_beats.take()  # nor do its own go out
        coordinator.close()
        sent = coordinator.sent
        time.sleep(4 * BEAT_PERIOD_S)
        assert coordinator.sent == sent >= 20
        robot_beats.close()
        watch.close()
    finally:
        session.close()
