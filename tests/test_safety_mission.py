"""The safety layer in whole missions (issue "Safety"): the same missions with the layer and with the paper's field
alone, so that what the layer changes is measured, not asserted."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarmgnc.mission.schema import parse_scenario
from swarmgnc.sim.engine import MissionEngine


def _swap(n, safety: bool, radius=15.0, speed=3.0):
    robots, tasks = [], []
    for i in range(n):
        a = 2 * math.pi * i / n
        p = [radius * math.cos(a), radius * math.sin(a), -10.0]
        robots.append({"id": f"d{i}", "kind": "quadrotor", "preset": "hummingbird", "initial": {"position": p}})
        tasks.append({"type": "goto", "robot": f"d{i}", "position": [-p[0], -p[1], p[2]], "speed": speed})
    return {"name": "swap", "robots": robots, "tasks": tasks, "safety": {} if safety else {"enabled": False},
            "run": {"duration_s": 40, "guidance_hz": 50, "log_hz": 10}}


def _run(doc):
    engine = MissionEngine(parse_scenario(doc))
    record = engine.run()
    return engine, record


def test_symmetric_swap_layer_against_field_alone():
    """The issue's case: 16 drones on a 15 m circle at 10 m each go to the opposite point at 3 m/s, exactly
    symmetric, on motion capture (the field alone: 5 collisions when this test was written)."""
    layer, rec = _run(_swap(16, True))
    assert layer.collisions == 0 and layer.crashes == 0
    assert rec.completed and layer.done_at < 25.0  # straight line 30 m at 3 m/s: 10 s
    assert float(np.min(rec.min_separation)) > 0.0
    alone, rec_alone = _run(_swap(16, False))
    assert alone.collisions > 0  # the field alone: the symmetric crowd touches


def _dive(safety: bool):
    return {"name": "dive", "safety": {} if safety else {"enabled": False},
            "robots": [{"id": "d", "kind": "quadrotor", "preset": "aero", "initial": {"position": [0.0, 0.0, -6.0]},
                        "guidance": {"v_lim_z": 3.0, "a_lim_z": 4.0}}],
            "tasks": [{"type": "goto", "robot": "d", "position": [4.0, 0.0, 2.0], "speed": 3.0}],
            "run": {"duration_s": 15, "guidance_hz": 50, "log_hz": 50}}


def test_goal_below_ground_crashes_without_the_layer_and_not_with_it():
    """A goto whose goal is 2 m below the ground: the field alone flies into the ground (a crash, the robot out);
    the layer's ground barrier holds it above its clearance and the run says the mission did not complete."""
    alone, rec = _run(_dive(False))
    assert alone.crashes == 1
    crash = next(e for e in rec.events if e.kind == "crash")
    assert crash.data.get("impact_vz", 0.0) > 1.0 or crash.data.get("impact_vh", 0.0) > 1.0
    assert np.nanmax(rec.robots["d"].p[:, 2]) <= 0.02  # and it never went below the ground
    layer, rec = _run(_dive(True))
    assert layer.crashes == 0 and layer.below_ground == 0
    z = rec.robots["d"].p[:, 2]
    assert np.nanmax(z) < -0.2  # kept its ground clearance (0.3 m, less the tracking error)
    assert not rec.completed


def test_far_from_origin_on_estimated_state_flies_from_where_it_is():
    """A drone 1 km from the scenario origin on its own navigation, starting on the ground: it waits for nav_ready
    (GNSS held 10 s, then the filter's innovations for 1 s), takes off from where it stands and flies its goto from
    there (route length = the straight line from its real position), then lands."""
    lat0, lon0 = 47.3977, 8.5456
    dlat = 1000.0 / 6_371_000.0 * 180.0 / math.pi  # ~1 km north
    doc = {"name": "far", "world": {"origin": {"lat_deg": lat0, "lon_deg": lon0, "alt_m": 400.0}},
           "robots": [{"id": "d", "kind": "quadrotor", "preset": "aero", "state_source": "estimated",
                       "initial": {"position_ll": [lat0 + dlat, lon0]}}],
           "tasks": [{"type": "takeoff", "robot": "d", "altitude_m": 5.0},
                     {"type": "goto", "robot": "d", "position_lla": [lat0 + dlat, lon0 + 0.0004, 406.0], "speed": 3.0},
                     {"type": "land", "robot": "d"}],
           "run": {"duration_s": 90, "guidance_hz": 50, "log_hz": 10}}
    engine, rec = _run(doc)
    ready = next(e for e in rec.events if e.kind == "nav_ready")
    assert 10.5 < ready.data["after_s"] < 14.0
    starts = [e.t for e in rec.events if e.kind == "task_start"]
    assert starts[0] >= ready.t  # the takeoff waited for the navigation
    assert engine.crashes == 0 and engine.below_ground == 0 and rec.completed
    p = rec.robots["d"].p
    assert abs(p[0, 0] - 1000.0) < 5.0  # it really stood 1 km north
    goto = next(tk for tk in engine._all_tasks("d") if tk.kind == "goto")
    straight = float(np.linalg.norm(goto.route.points[-1][:2] - p[0, :2]))
    assert goto.route.points[0][0] == pytest.approx(p[0, 0], abs=3.0)  # the route starts where it was, not at 0
    assert abs(goto.route.length - math.hypot(straight, goto.route.points[-1][2] - goto.route.points[0][2])) < 3.0
