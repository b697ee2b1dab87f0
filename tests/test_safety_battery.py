"""The safety battery: deterministic, valid generators; the free-path check; a one-mission-per-family battery
whose tables come from real runs; the ORCA peer."""

import json
import math

import pytest

from swarmgnc.experiments import safety_battery as sb
from swarmgnc.mission.schema import parse_scenario


@pytest.mark.parametrize("family", sb.FAMILIES)
def test_generators_are_deterministic_and_valid(family):
    a, b, c = sb.generate(family, 5), sb.generate(family, 5), sb.generate(family, 6)
    assert json.dumps(a.scenario, sort_keys=True) == json.dumps(b.scenario, sort_keys=True)
    assert json.dumps(a.scenario, sort_keys=True) != json.dumps(c.scenario, sort_keys=True)
    assert a.straight_s > 0 and a.scenario["run"]["duration_s"] > 2 * a.straight_s
    problem = sb.schema_problem(a)
    if problem is None:
        sc = parse_scenario(sb.with_safety(a.scenario, False))
        assert sc.safety == {"enabled": False} and len(sc.robots) == len(a.scenario["robots"])
    else:  # only the takeoff-survey-land family may wait for the schema's flight tasks
        assert family == "flight" and problem.startswith(sb.NEEDS_FLIGHT_TASKS)


def test_swap_is_antipodal_on_layers():
    m = sb.gen_swap(0, n=8, layers=2, jitter=False, speed=2.0)
    starts = {r["id"]: r["initial"]["position"] for r in m.scenario["robots"]}
    for task in m.scenario["tasks"]:
        p0, p1 = starts[task["robot"]], task["position"]
        assert p1[0] == pytest.approx(-p0[0]) and p1[1] == pytest.approx(-p0[1]) and p1[2] == p0[2]
    assert {p[2] for p in starts.values()} == {-10.0, -13.0}
    assert m.straight_s == pytest.approx(2 * m.params["radius_m"] / 2.0)


def test_free_path_rejects_a_blocked_map():
    bounds = (-2.0, 22.0, -10.0, 10.0)
    wall = [{"id": "w", "shape": "box", "position": [10.0, 0.0, 0.0], "size": [0.4, 30.0]}]
    assert not sb.free_path(wall, (0, 0), (20, 0), 0.3, bounds)
    # a 1 m gap passes a robot of radius 0.3 (it needs 0.6 m) and stops one of 0.6
    gapped = [{"id": "w", "shape": "box", "position": [10.0, -8.0, 0.0], "size": [0.4, 15.0]},
              {"id": "e", "shape": "box", "position": [10.0, 8.0, 0.0], "size": [0.4, 15.0]}]
    assert sb.free_path(gapped, (0, 0), (20, 0), 0.3, bounds, cell=0.1)
    assert not sb.free_path(gapped, (0, 0), (20, 0), 0.6, bounds, cell=0.1)
    pillar = [{"id": "p", "shape": "circle", "position": [0.0, 0.0, 0.0], "radius": 1.0}]
    assert not sb.free_path(pillar, (0, 0.5), (20, 0), 0.3, bounds)  # a start inside an obstacle


def test_generated_fields_keep_a_free_path():
    for seed in range(4):
        m = sb.gen_pillars(seed)
        obstacles = m.scenario["world"]["obstacles"]
        starts = {r["id"]: r["initial"]["position"] for r in m.scenario["robots"]}
        for task in m.scenario["tasks"]:
            assert sb.free_path(obstacles, starts[task["robot"]], task["position"], 0.3, (-3, 45, -14, 14))


@pytest.fixture(scope="module")
def battery():
    return sb.run_battery({f: 1 for f in sb.FAMILIES}, jobs=1, progress=False)


def test_quick_battery_tables_from_real_runs(battery):
    text = sb.battery_markdown(battery)
    headers = [h for _, h, _ in sb.COLUMNS]
    for fam in sb.FAMILIES:
        entry = battery["families"][fam]
        assert f"### {fam}" in text
        if entry["summary"] is None:
            assert fam == "flight" and entry["skipped"].startswith(sb.NEEDS_FLIGHT_TASKS)
            continue
        rows = entry["rows"]
        assert len(rows) == 2 and {r["layer"] for r in rows} == {True, False}
        assert all("error" not in r for r in rows), [r.get("error") for r in rows]
        for key, layer, _ in sb.VARIANTS:
            s, r = entry["summary"][key], next(r for r in rows if r["layer"] == layer)
            assert s["runs"] == 1
            for col in ("collisions", "obstacle_collisions", "crashes", "below_ground", "blocked"):
                assert s[col] == r[col] and s[col] >= 0
            assert s["completion_pct"] == (100.0 if r["completed"] else 0.0)
            assert s["time_ratio_median"] == r["time_ratio"]
            if r["completed"]:
                # a mission cannot finish faster than its slowest robot flying straight at its speed
                assert r["time_ratio"] > 0.9 and r["mission_time_s"] <= r["simulated_s"]
            if r["min_separation_m"] is not None:
                assert s["min_separation_p5_m"] == pytest.approx(r["min_separation_m"])
                assert -1.0 < r["min_separation_m"] < 100.0
    table = sb.family_table("swap", battery["families"]["swap"])
    assert all(h in table.splitlines()[2] for h in headers)
    assert "swarmgnc (safety layer)" in table and "paper's field alone" in table


def test_orca_peer_completes_a_swap_of_four_with_separation():
    out = sb.orca_swap(4, radius=0.3, speed=2.0, circle_radius=6.0)
    assert out["completed"]
    assert 6.0 <= out["completion_s"] < 1.5 * 12.0 / 2.0  # the straight line is 6 s; ORCA detours a little
    assert out["min_separation_m"] >= -0.01 and math.isfinite(out["min_separation_m"])


def test_climb_and_descent_follow_px4_profiles():
    # 12 m: climb 8 s at 1.5 m/s; descent 2 m at 1.5, 5 m blending 1.5 -> 0.7 (ln(1.5/0.7) x 5/0.8 s),
    # 4 m at 0.7, 1 m at 0.3; and the 1 s landed hold
    want = 12 / 1.5 + 2 / 1.5 + 5 / 0.8 * math.log(1.5 / 0.7) + 4 / 0.7 + 1 / 0.3 + 1.0
    assert sb.climb_descent_s(12.0) == pytest.approx(want, rel=1e-4)
    m = sb.gen_flight(3)
    assert m.straight_s > sb.climb_descent_s(m.params["altitude_m"])


class _Ev:
    def __init__(self, t, kind, data=None):
        self.t, self.kind, self.data = t, kind, data or {}


class _Engine:
    def __init__(self, events, completed=True, done_at=30.0):
        self.events, self.completed, self.done_at = events, completed, done_at


def test_completion_means_every_task_done_and_time_from_first_start():
    clean = {"crashes": 0, "blocked": 0}
    events = [_Ev(11.0, "task_start"), _Ev(12.5, "task_start"), _Ev(29.0, "task_done", {"reason": "complete"})]
    assert sb.mission_result(_Engine(events), clean) == (True, 11.0, pytest.approx(19.0))
    # a crashed robot's task ends too: the engine may call the run complete, the battery does not
    crashed = events + [_Ev(20.0, "task_done", {"reason": "crashed"})]
    assert sb.mission_result(_Engine(crashed), dict(clean, crashes=1)) == (False, 11.0, None)
    assert sb.mission_result(_Engine(events), dict(clean, blocked=1))[0] is False
    assert sb.mission_result(_Engine(events, completed=False, done_at=None), clean) == (False, 11.0, None)


def test_bench_refuses_an_unknown_family():
    from swarmgnc.core.errors import UserError

    with pytest.raises(UserError, match="unknown family 'swaps'"):
        sb.bench_safety(families=("swaps",), peer=False, printer=None, progress=False)
