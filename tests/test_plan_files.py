"""QGC .plan and QGC WPL 110 import/export (mission.plan_files, `swarmgnc plan`)."""

import copy
import json

import numpy as np
import pymap3d
import pytest

from swarmgnc.core.errors import UserError
from swarmgnc.guidance.coverage import CameraSpec, SurveySpec
from swarmgnc.mission import plan_files as pf
from swarmgnc.mission.plan_cli import scenario_from_mission
from swarmgnc.mission.schema import parse_scenario
from swarmgnc.mission.world import World

# PROTOCOLS §8's minimal example
MINIMAL = {"fileType": "Plan", "version": 1, "groundStation": "swarmgnc",
           "mission": {"version": 2, "firmwareType": 12, "vehicleType": 2, "cruiseSpeed": 15, "hoverSpeed": 5,
                       "globalPlanAltitudeMode": 1, "plannedHomePosition": [47.3977, 8.5456, 488.0], "items": [
                           {"type": "SimpleItem", "doJumpId": 1, "command": 22, "frame": 3, "autoContinue": True,
                            "params": [0, 0, 0, None, 47.3978, 8.5456, 20]},
                           {"type": "SimpleItem", "doJumpId": 2, "command": 16, "frame": 3, "autoContinue": True,
                            "params": [0, 2, 0, None, 47.3985, 8.5466, 20]},
                           {"type": "SimpleItem", "doJumpId": 3, "command": 20, "frame": 2, "autoContinue": True,
                            "params": [0, 0, 0, 0, 0, 0, 0]}]},
           "geoFence": {"version": 2, "polygons": [], "circles": []}, "rallyPoints": {"version": 2, "points": []}}

ORIGIN = {"lat_deg": 32.1030, "lon_deg": 36.1830, "alt_m": 580.0}
SURVEY = {"type": "survey", "robot": "d1", "polygon": [[20, -30], [160, -10], [150, 90], [30, 70]],
          "altitude_m": 30.0, "camera": {"hfov_deg": 60.0, "vfov_deg": 45.0}, "side_overlap": 0.3,
          "forward_overlap": 0.25, "speed": 4.0, "lane_heading_deg": 30.0}


def _scenario(tasks, start=(5.0, -3.0, 0.0)):
    return parse_scenario({"name": "rt", "world": {"origin": ORIGIN},
                           "robots": [{"id": "d1", "kind": "quadrotor", "preset": "aero",
                                       "initial": {"position": list(start)}}],
                           "tasks": tasks, "run": {"duration_s": 100}})


def _flown(scenario):
    """Each task of d1 as the engine sees it: its type, speed, tolerance and NED positions."""
    w = World(scenario)
    out = []
    for t in scenario.tasks:
        row = {"type": t.type, "speed": getattr(t, "speed", None), "tol": getattr(t, "tolerance_m", None)}
        if t.type == "goto":
            row["points"] = w.point(t.position, t.position_lla)[None]
        elif t.type == "waypoints":
            row["points"] = w.points(t.waypoints, t.waypoints_lla, t.waypoints_ll)
        elif t.type == "land":
            p = w.point(t.position, t.position_lla, t.position_ll)
            row["points"] = None if p is None else p[None, :2]  # a landing's down is the ground's
        elif t.type in ("takeoff", "survey"):
            row["altitude"] = t.altitude_m
        out.append(row)
    return out, w.initial_pose(scenario.robots[0])[0]


def _reimport(scenario, suffix, tmp_path):
    path = tmp_path / f"m{suffix}"
    warnings = pf.write_mission_file(scenario, "d1", path)
    mission = pf.read_mission_file(path)
    # imported into the same world (its origin), so NED positions compare directly
    base = {"name": "rt", "world": {"origin": ORIGIN}, "robots": [], "tasks": [], "run": {"duration_s": 100}}
    data, import_warnings = scenario_from_mission(mission, "d1", base, source=str(path))
    return parse_scenario(data), warnings, import_warnings, path


def test_minimal_example_imports_to_takeoff_goto_rtl_at_the_right_positions():
    mission = pf.read_plan(json.dumps(MINIMAL))
    data, warnings = scenario_from_mission(mission, "d1")
    sc = parse_scenario(data)
    assert [t.type for t in sc.tasks] == ["takeoff", "goto", "return_to_launch"]
    w = World(sc)
    home, _ = w.initial_pose(sc.robots[0])
    assert sc.starts_on_ground(sc.robots[0]) and np.allclose(home, 0.0, atol=1e-9)  # landed at the home
    assert sc.tasks[0].altitude_m == pytest.approx(20.0)
    goto = sc.tasks[1]
    expected = pymap3d.geodetic2ned(47.3985, 8.5466, 488.0 + 20.0, 47.3977, 8.5456, 488.0)
    assert np.allclose(w.point(goto.position, goto.position_lla), expected, atol=1e-6)
    assert expected[0] == pytest.approx(89.0, abs=1.0) and expected[1] == pytest.approx(75.5, abs=1.0)
    assert goto.tolerance_m == 2.0 and goto.speed == 5.0  # acceptance radius; the plan's hoverSpeed
    # the takeoff item is 11 m north of home: said, not silently dropped
    assert len(warnings) == 1 and "NAV_TAKEOFF" in warnings[0] and "11 m from the drone" in warnings[0]


ROUTE = [{"type": "takeoff", "robot": "d1", "altitude_m": 10.0},
         {"type": "goto", "robot": "d1", "position": [40.0, 25.0, -12.0], "speed": 3.0, "tolerance_m": 1.0},
         {"type": "waypoints", "robot": "d1", "waypoints": [[60, 0, -15], [80, -40, -15], [10, -40, -8.5]],
          "speed": 4.5, "tolerance_m": 0.8},
         {"type": "land", "robot": "d1", "position": [12.0, -41.0, 0.0]},
         {"type": "takeoff", "robot": "d1", "altitude_m": 6.0},
         {"type": "return_to_launch", "robot": "d1"}]


@pytest.mark.parametrize("suffix", [".plan", ".waypoints"])
def test_round_trip_gives_the_same_tasks(suffix, tmp_path):
    sc = _scenario(ROUTE)
    back, out_warnings, in_warnings, _ = _reimport(sc, suffix, tmp_path)
    assert out_warnings == [] and in_warnings == []
    before, launch = _flown(sc)
    after, launch_back = _flown(back)
    assert np.allclose(launch, launch_back, atol=1e-6)
    assert [r["type"] for r in after] == [r["type"] for r in before]
    for a, b in zip(before, after):
        assert (a["speed"], a["tol"], a.get("altitude")) == pytest.approx((b["speed"], b["tol"], b.get("altitude")))
        if a.get("points") is not None:
            # both formats carry full doubles: 1e-6 m after NED → lat/lon/alt → NED
            assert np.abs(a["points"] - b["points"]).max() < 1e-6


def test_survey_round_trip_keeps_polygon_angle_and_spacing(tmp_path):
    sc = _scenario([{"type": "takeoff", "robot": "d1", "altitude_m": 3.0}, SURVEY, {"type": "land", "robot": "d1"}])
    back, _, in_warnings, path = _reimport(sc, ".plan", tmp_path)
    assert in_warnings == []
    assert [t.type for t in back.tasks] == ["takeoff", "survey", "land"]
    s0, s1 = sc.tasks[1], back.tasks[1]
    w0, w1 = World(sc), World(back)
    assert np.abs(w0.polygon(s0.polygon, s0.polygon_ll) - w1.polygon(s1.polygon, s1.polygon_ll)).max() < 1e-6
    assert s1.lane_heading_deg == pytest.approx(30.0, abs=1e-9)
    assert (s1.altitude_m, s1.side_overlap, s1.forward_overlap, s1.speed) == pytest.approx((30.0, 0.3, 0.25, 4.0))

    def spacing(t):
        spec = SurveySpec(t.altitude_m, CameraSpec(t.camera.hfov_deg, t.camera.vfov_deg), t.side_overlap,
                          t.forward_overlap)
        return spec.lane_spacing, spec.photo_spacing
    assert spacing(s1) == pytest.approx(spacing(s0), rel=1e-9)
    # the file is what MAVSDK's importer takes, with the expanded items at the survey's height
    plan = json.loads(path.read_text())
    assert (plan["version"], plan["mission"]["version"], plan["geoFence"]["version"],
            plan["rallyPoints"]["version"]) == (1, 2, 2, 2)
    survey = next(e for e in plan["mission"]["items"] if e["type"] == "ComplexItem")
    assert survey["version"] == 5 and survey["angle"] == pytest.approx(30.0)
    items = survey["TransectStyleComplexItem"]["Items"]
    wps = [i for i in items if i["command"] == pf.NAV_WAYPOINT]
    assert len(wps) >= 6 and all(i["params"][6] == pytest.approx(30.0, abs=0.01) for i in wps)
    assert items[0]["command"] == pf.DO_SET_CAM_TRIGG_DIST
    assert items[0]["params"][0] == pytest.approx(spacing(s0)[1])
    ids = [i["doJumpId"] for e in plan["mission"]["items"] for i in e.get("TransectStyleComplexItem", {})
           .get("Items", [e])]
    assert ids == list(range(1, len(ids) + 1))


def test_survey_that_does_not_map_flies_its_items_and_skipped_items_are_listed():
    plan = copy.deepcopy(MINIMAL)
    items = plan["mission"]["items"]
    expanded = [{"type": "SimpleItem", "command": 206, "frame": 2, "params": [25, 0, 1, 0, 0, 0, 0]},
                {"type": "SimpleItem", "command": 16, "frame": 3, "params": [0, 0, 0, None, 47.3980, 8.5460, 40]},
                {"type": "SimpleItem", "command": 16, "frame": 3, "params": [0, 0, 0, None, 47.3990, 8.5460, 40]}]
    items[2:2] = [{"type": "SimpleItem", "command": 93, "frame": 2, "params": [5, -1, -1, -1, 0, 0, 0]},
                  {"type": "SimpleItem", "command": 2000, "frame": 2, "params": [0, 2, 0, 0, 0, 0, 0]},
                  {"type": "SimpleItem", "command": 178, "frame": 2, "params": [1, 7.0, -1, 0, 0, 0, 0]},
                  {"type": "ComplexItem", "complexItemType": "survey", "version": 4,
                   "TransectStyleComplexItem": {"Items": expanded}}]
    mission = pf.read_plan(json.dumps(plan))
    tasks, warnings = pf.mission_tasks(mission, "d1", 488.0)
    assert [t["type"] for t in tasks] == ["takeoff", "goto", "waypoints", "return_to_launch"]
    assert tasks[2]["speed"] == 7.0 and [p[2] for p in tasks[2]["waypoints_lla"]] == [528.0, 528.0]
    text = "\n".join(warnings)
    for what in ("NAV_TAKEOFF 22", "NAV_DELAY 93", "IMAGE_START_CAPTURE 2000", "survey version 4",
                 "DO_SET_CAM_TRIGG_DIST 206"):
        assert what in text
    assert len(warnings) == 5


def _plan_with(**changes):
    plan = copy.deepcopy(MINIMAL)
    for key, value in changes.items():
        if key == "item1_lat":
            plan["mission"]["items"][1]["params"][4] = value
        elif key == "item0_alt":
            plan["mission"]["items"][0]["params"][6] = value
        elif key == "mission_version":
            plan["mission"]["version"] = value
        else:
            plan[key] = value
    return json.dumps(plan)


@pytest.mark.parametrize("text, message", [
    ('{"fileType": "Plan", "version": 1,', "not valid JSON"),
    (_plan_with(fileType="Mission"), 'fileType must be "Plan"'),
    (_plan_with(version=2), "plan version 2 is not supported"),
    (_plan_with(mission_version=1), "mission version 1 is not supported"),
    (_plan_with(item1_lat=None), "mission.items[1] (NAV_WAYPOINT 16): latitude or longitude is NaN"),
    (_plan_with(item0_alt=0), "mission.items[0] (NAV_TAKEOFF 22): takeoff height 0 m is not above home"),
])
def test_malformed_plan_gives_one_line_error(text, message):
    with pytest.raises(UserError) as err:
        pf.mission_tasks(pf.read_plan(text, "x.plan"), "d1", 0.0, "x.plan")
    assert message in str(err.value) and "\n" not in str(err.value) and str(err.value).startswith("x.plan")


def test_wpl_reading_and_its_errors():
    good = ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.3977\t8.5456\t488\t1\n"
            "1\t0\t3\t22\t0\t0\t0\t0\t47.3977\t8.5456\t15\t1\n2\t0\t0\t16\t0\t1.5\t0\t0\t47.3980\t8.5456\t500\t1\n")
    mission = pf.read_wpl(good)
    assert mission.home == (47.3977, 8.5456, 488.0)
    tasks, warnings = pf.mission_tasks(mission, "d1", 100.0)
    # frame 0 is AMSL: 500 m is 12 m above the 488 m home, placed 12 m above this world's ground (100 m)
    assert [t["type"] for t in tasks] == ["takeoff", "goto"] and warnings == []
    assert tasks[0]["altitude_m"] == 15.0 and tasks[1]["position_lla"][2] == pytest.approx(112.0)
    for text, message in [(good.rsplit("\t", 3)[0] + "\n", "line 4: expected 12 tab-separated fields"),
                          ("QGC WPL 120\n", "line 1 must be 'QGC WPL 110'"),
                          (good.replace("47.3980", "nan"), "line 4 (NAV_WAYPOINT 16): latitude or longitude is NaN"),
                          (good.replace("\t1.5\t", "\tx\t"), "line 4: a field is not a number")]:
        with pytest.raises(UserError, match=None) as err:
            pf.mission_tasks(pf.read_wpl(text, "f.waypoints"), "d1", 0.0, "f.waypoints")
        assert message in str(err.value) and "\n" not in str(err.value)


def test_export_lists_what_a_mission_file_cannot_hold(tmp_path):
    sc = _scenario([{"type": "takeoff", "robot": "d1", "speed": 2.0},
                    {"type": "hover", "robot": "d1", "until_s": 20},
                    {"type": "return_to_launch", "robot": "d1", "altitude_m": 12}])
    warnings = pf.write_mission_file(sc, "d1", tmp_path / "x.plan")
    assert len(warnings) == 3
    assert "tasks[0] (takeoff): speed" in warnings[0] and "tasks[1] (hover): skipped" in warnings[1]
    assert "tasks[2] (return_to_launch): altitude_m" in warnings[2]
    with pytest.raises(UserError, match="no robot 'd9'"):
        pf.write_mission_file(sc, "d9", tmp_path / "y.plan")


def test_imported_plan_runs_as_a_mission(tmp_path):
    """A small hand-written plan, imported, flies to completion (compiles the kernels on a first run)."""
    from swarmgnc.cli import main

    plan = copy.deepcopy(MINIMAL)
    plan["mission"]["hoverSpeed"] = 3
    items = plan["mission"]["items"]
    items[0]["params"][4:7] = [47.3977, 8.5456, 3]
    items[1]["params"][4:7] = [47.39777, 8.5456, 3]  # 7.8 m north
    items[2] = {"type": "SimpleItem", "command": 21, "frame": 3, "params": [0, 0, 0, None, 47.39777, 8.5456, 0]}
    (tmp_path / "small.plan").write_text(json.dumps(plan))
    assert main(["plan", "import", str(tmp_path / "small.plan"), "--robot", "d1",
                 "--out", str(tmp_path / "small.yaml")]) == 0
    assert main(["run", str(tmp_path / "small.yaml"), "--out", str(tmp_path / "run"), "--quiet"]) == 0
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["mission"]["completed"] and metrics["mission"]["collisions"] == 0
    d1 = metrics["robots"]["d1"]
    assert d1["tasks"] == ["takeoff", "goto", "land"] and d1["completed"]
    north = pymap3d.geodetic2ned(47.39777, 8.5456, 491.0, 47.3977, 8.5456, 488.0)[0]
    assert d1["route_length_m"] == pytest.approx(north, abs=0.05)  # the goto's leg, from home to the waypoint


def test_paper_survey_3_exports_and_reimports_to_the_same_tasks(tmp_path):
    from swarmgnc.mission.schema import load_scenario

    sc = load_scenario("paper-survey-3")
    warnings = pf.write_mission_file(sc, "d1", tmp_path / "d1.plan")
    assert len(warnings) == 2 and "shared by 3 robots" in warnings[0] and "split" in warnings[1]
    data, in_warnings = scenario_from_mission(pf.read_mission_file(tmp_path / "d1.plan"), "d1",
                                              {"name": "b", "world": {"origin": sc.world.origin.model_dump()},
                                               "robots": [], "tasks": [], "run": {"duration_s": 100}})
    back = parse_scenario(data)
    assert in_warnings == [] and [t.type for t in back.tasks] == [t.type for t in sc.tasks]
    assert back.tasks[0].altitude_m == sc.tasks[0].altitude_m
    s0, s1 = sc.tasks[1], back.tasks[1]
    assert np.abs(np.array(s0.polygon_ll) - np.array(s1.polygon_ll)).max() < 1e-9  # degrees: < 0.1 mm
    assert (s1.altitude_m, s1.side_overlap, s1.forward_overlap, s1.speed) == \
        pytest.approx((s0.altitude_m, s0.side_overlap, s0.forward_overlap, s0.speed))
    assert (s1.camera.hfov_deg, s1.camera.vfov_deg) == pytest.approx((s0.camera.hfov_deg, s0.camera.vfov_deg))
    launch = World(back).initial_pose(back.robots[0])[0]
    assert np.allclose(launch, World(sc).initial_pose(sc.robots[0])[0], atol=1e-6)


def test_cli_import_of_a_malformed_file_is_a_one_line_error(tmp_path, capsys):
    from swarmgnc.cli import main

    (tmp_path / "bad.waypoints").write_text("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\n")
    assert main(["plan", "import", str(tmp_path / "bad.waypoints"), "--robot", "d1",
                 "--out", str(tmp_path / "x.yaml")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "line 2: expected 12 tab-separated fields" in err
    assert not (tmp_path / "x.yaml").exists()


def test_qgc_manual_camera_survey_keeps_its_spacings():
    """A survey as QGC writes it with a manual camera (CameraCalc 2: spacings, no overlaps), at AMSL height."""
    plan = copy.deepcopy(MINIMAL)
    polygon = [[47.3980, 8.5450], [47.3980, 8.5470], [47.3990, 8.5470], [47.3990, 8.5450]]
    plan["mission"]["items"][1:2] = [{
        "type": "ComplexItem", "complexItemType": "survey", "version": 5, "angle": 45, "polygon": polygon,
        "entryLocation": 0, "flyAlternateTransects": False, "splitConcavePolygons": False,
        "TransectStyleComplexItem": {"version": 2, "TurnAroundDistance": 5, "Items": [], "CameraCalc": {
            "version": 2, "CameraName": "Manual (no camera specs)", "DistanceMode": 2, "DistanceToSurface": 528,
            "AdjustedFootprintSide": 8, "AdjustedFootprintFrontal": 6}}}]
    tasks, warnings = pf.mission_tasks(pf.read_plan(json.dumps(plan)), "d1", 488.0)
    survey = parse_scenario({"name": "s", "world": {"origin": ORIGIN}, "run": {"duration_s": 10},
                             "robots": [{"id": "d1", "kind": "quadrotor", "preset": "aero",
                                         "initial": {"position": [0, 0, 0]}}], "tasks": tasks}).tasks[1]
    assert survey.type == "survey" and survey.polygon_ll == [tuple(p) for p in polygon]
    assert survey.altitude_m == pytest.approx(40.0) and survey.lane_heading_deg == 45.0  # 528 m AMSL − 488 m home
    spec = SurveySpec(survey.altitude_m, CameraSpec(survey.camera.hfov_deg, survey.camera.vfov_deg),
                      survey.side_overlap, survey.forward_overlap)
    assert (spec.lane_spacing, spec.photo_spacing) == pytest.approx((8.0, 6.0), rel=1e-9)
    assert len(warnings) == 1 and "NAV_TAKEOFF" in warnings[0]


def test_import_into_a_base_scenario_replaces_only_that_robots_tasks():
    import yaml

    from swarmgnc.mission.schema import resolve

    base = yaml.safe_load(resolve("paper-survey-3").read_text())
    data, warnings = scenario_from_mission(pf.read_plan(json.dumps(MINIMAL)), "d2", base, source="m.plan")
    sc = parse_scenario(data)
    assert sc.world.origin.lat_deg == base["world"]["origin"]["lat_deg"]  # the base's world is kept
    mine = [t.type for t in sc.tasks if "d2" in t.robots]
    assert mine == ["takeoff", "goto", "return_to_launch"]
    assert [t.robots for t in sc.tasks[:3]] == [["d1", "d3"]] * 3
    assert sum("d2 taken out of the base's" in w for w in warnings) == 3
    d2 = next(r for r in sc.robots if r.id == "d2")
    assert d2.initial.position_ll == (47.3977, 8.5456) and sc.starts_on_ground(d2)
    assert sc.run.duration_s >= base["run"]["duration_s"]
