"""The shipped scenarios flown whole, against the paper's figures (issue: guidance and missions). Apart from
tests/test_mission.py so that the two test workers (``--dist loadfile``) share the long runs."""

from swarmgnc.experiments.mission_run import run_scenario
from swarmgnc.mission.schema import load_scenario

from helpers_mission import mcap_topics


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
    topics, n = mcap_topics(tmp_path / "log.mcap")
    assert {"/robots/tracker/pose", "/events", "/scene", "/metrics", "/tf"} <= topics and n > 1000
    # tracking within 10 % of the field alone (9633a8b, no safety layer)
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


