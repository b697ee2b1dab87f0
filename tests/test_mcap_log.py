"""log.mcap: topics, Foxglove schemas, message counts, decoded content, the NED→z-up transform,
decimation, team mode and an interrupted run that still leaves a readable file."""

import json
import math
from collections import Counter

import numpy as np
import pytest
from mcap.reader import make_reader

from swarmgnc.comms.messages import Event
from swarmgnc.core.errors import UserError
from swarmgnc.core.rotations import quat_rotate, quat_to_rot
from swarmgnc.io.mcap_log import NED_TO_ENU_XYZW, McapSink, pose_in_frame_schema, write_record
from swarmgnc.mission.record import ObstacleTrack, Photo, RobotTrack, RunRecord


def _yaw_quat(yaw):
    return np.column_stack([np.cos(yaw / 2), np.zeros_like(yaw), np.zeros_like(yaw), np.sin(yaw / 2)])


def synthetic_record(duration=20.0, rate=20.0) -> RunRecord:
    """A drone circling at 2 m altitude, a ground robot on a 4 × 4 m square, a moving circular obstacle,
    a static box and polygon, three photos with footprints, a few events and their metrics."""
    t = np.arange(0.0, duration + 1e-9, 1.0 / rate)
    n = len(t)
    w = 2 * math.pi / 10.0  # one lap of the 3 m circle in 10 s
    p_drone = np.column_stack([3 * np.cos(w * t), 3 * np.sin(w * t), np.full(n, -2.0)])
    v_drone = np.column_stack([-3 * w * np.sin(w * t), 3 * w * np.cos(w * t), np.zeros(n)])
    drone = RobotTrack("d1", "quadrotor", 0.25, t, p_drone, v_drone, _yaw_quat(w * t + math.pi / 2),
                       p_drone + 0.05, v_drone, p_drone + 0.02, (t > 5) & (t < 7), task="waypoints")
    # ground robot: 1 m/s around the square (0,0)-(4,0)-(4,4)-(0,4), one lap in 16 s
    s = np.mod(t, 16.0)
    corners = np.array([[0, 0], [4, 0], [4, 4], [0, 4], [0, 0]], dtype=float)
    seg = np.minimum((s // 4).astype(int), 3)
    frac = (s - 4 * seg) / 4
    ne = corners[seg] + (corners[seg + 1] - corners[seg]) * frac[:, None]
    heading = np.arctan2(*(corners[seg + 1] - corners[seg]).T[::-1])
    vel = np.column_stack([np.cos(heading), np.sin(heading), np.zeros(n)])
    p_ground = np.column_stack([ne, np.zeros(n)])
    ground = RobotTrack("g1", "ground", 0.3, t, p_ground, vel, _yaw_quat(heading), p_ground, vel,
                        p_ground, np.zeros(n, dtype=bool), task="patrol")
    moving = ObstacleTrack("ob_moving", "circle", {"radius": 0.5}, 3.0, t,
                           np.column_stack([np.full(n, 6.0), -5 + 0.5 * t, np.zeros(n)]))
    box = ObstacleTrack("ob_box", "box", {"half_extents": (1.0, 0.5)}, math.inf, t[:1],
                        np.array([[-5.0, 5.0, 0.0]]))
    poly = ObstacleTrack("ob_poly", "polygon", {"vertices": [(8, 8), (10, 8), (9, 10)]}, 4.0, t[:1],
                         np.array([[9.0, 8.7, 0.0]]))
    photos = []
    for k, tk in enumerate(np.array([0.1, 0.2, 0.3]) * duration):
        i = int(tk * rate)
        c = p_drone[i, :2]
        fp = c + np.array([[-1.0, -1.5], [1.0, -1.5], [1.0, 1.5], [-1.0, 1.5]])
        photos.append(Photo(float(tk), "d1", tuple(p_drone[i]), fp))
    events = [Event(1.0, "d1", "waypoint_reached", {"index": 0}),
              Event(5.0, "d1", "repulsion_active", {"from": "ob_moving"}),
              Event(6.5, "d1", "emergency_region", {"distance": 0.8}),
              Event(9.0, "g1", "waypoint_reached", {"index": 2}),
              Event(12.0, "g1", "collision", {"with": "ob_moving", "distance": 0.7})]
    events += [Event(ph.t, "d1", "photo", {"position": list(ph.position), "footprint": ph.footprint.tolist()})
               for ph in photos]
    events.sort(key=lambda e: e.t)
    sep = np.linalg.norm(p_drone - p_ground, axis=1) - 0.55
    metrics = {"scenario": "synthetic", "seed": 7,
               "mission": {"mission_time_s": float(duration), "collisions": 1, "min_separation_m": float(sep.min()),
                           "photos": 3, "coverage_fraction": 0.8125, "completed": True},
               "robots": {"d1": {"kind": "quadrotor", "distance_m": 37.699, "mission_time_s": 20.0,
                                 "mse_xy": 0.173, "mse_z": 0.046, "mse_vxy": 0.125, "min_separation_m": 1.2345,
                                 "repulsion_active_s": 1.95},
                          "g1": {"kind": "ground", "distance_m": 20.0, "mission_time_s": 20.0,
                                 "mse_xy": None, "min_separation_m": 1.2345, "repulsion_active_s": 0.0}}}
    return RunRecord("synthetic", 7, "a drone circling and a ground robot on a square",
                     robots={"d1": drone, "g1": ground}, obstacles=[moving, box, poly], photos=photos,
                     events=events, separation_t=t, min_separation=sep,
                     survey_areas=[np.array([[-2.0, -2.0], [2.0, -2.0], [2.0, 2.0], [-2.0, 2.0]])],
                     planned_routes={"g1": np.column_stack([corners, np.zeros(5)])},
                     metrics=metrics, completed=True)


def _read(path):
    """All messages: list of (topic, schema name, log_time, decoded JSON), and the summary."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        out = [(ch.topic, sch.name, msg.log_time, json.loads(msg.data))
               for sch, ch, msg in reader.iter_messages(log_time_order=True)]
    return out, summary


def test_ned_to_enu_quaternion_maps_north_east_down_to_east_north_up():
    x, y, z, w = NED_TO_ENU_XYZW
    q = np.array([w, x, y, z])
    assert np.allclose(quat_to_rot(q), [[0, 1, 0], [1, 0, 0], [0, 0, -1]], atol=1e-12)
    # 5 m north, 2 m east, 3 m altitude (z_ned = -3) → ENU (2, 5, 3)
    assert np.allclose(quat_rotate(q, np.array([5.0, 2.0, -3.0])), [2.0, 5.0, 3.0], atol=1e-12)
    # A level drone heading east (yaw 90°) in NED: its nose (body x) points along world-ENU +x (east)
    q_body = np.array([math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)])
    from swarmgnc.core.rotations import quat_mul

    nose_enu = quat_rotate(quat_mul(q, q_body), np.array([1.0, 0.0, 0.0]))
    assert np.allclose(nose_enu, [1.0, 0.0, 0.0], atol=1e-12)
    # body z (down) of a level drone points to ENU -z
    assert np.allclose(quat_rotate(quat_mul(q, q_body), np.array([0.0, 0.0, 1.0])), [0, 0, -1], atol=1e-12)


def test_write_record_topics_schemas_counts_and_content(tmp_path):
    rec = synthetic_record()
    path = write_record(rec, tmp_path / "log.mcap")
    msgs, summary = _read(path)
    topics = {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()}
    for rid in ("d1", "g1"):
        assert topics[f"/robots/{rid}/pose"] == "foxglove.PoseInFrame"
        assert topics[f"/robots/{rid}/reference"] == "foxglove.PoseInFrame"
        assert topics[f"/robots/{rid}/estimate"] == "foxglove.PoseInFrame"
    assert topics["/scene"] == "foxglove.SceneUpdate"
    assert topics["/events"] == "foxglove.Log"
    assert topics["/tf"] == "foxglove.FrameTransforms"
    assert topics["/metrics"] == "swarmgnc.Metrics"
    for sch in summary.schemas.values():
        assert sch.encoding == "jsonschema"
        assert json.loads(sch.data)["title"] == sch.name
    for ch in summary.channels.values():
        assert ch.message_encoding == "json"

    count = Counter(m[0] for m in msgs)
    n = len(rec.robots["d1"].t)
    assert count["/robots/d1/pose"] == n and count["/robots/g1/estimate"] == n
    assert count["/metrics"] == 1 and count["/tf"] == 1
    assert count["/events"] == len(rec.events) + 1  # + the run-start line
    # statistics agree with what was read
    assert summary.statistics.message_count == len(msgs)

    # decoded pose: field names exactly as Foxglove's, values NED, quaternion reordered to x, y, z, w
    d1 = [m for m in msgs if m[0] == "/robots/d1/pose"]
    k = 37
    topic, _, log_time, body = d1[k]
    t = rec.robots["d1"].t[k]
    assert log_time == round(t * 1e9)
    assert body["timestamp"] == {"sec": int(log_time // 10**9), "nsec": int(log_time % 10**9)}
    assert body["frame_id"] == "ned"
    pos, ori = body["pose"]["position"], body["pose"]["orientation"]
    assert [pos["x"], pos["y"], pos["z"]] == pytest.approx(rec.robots["d1"].p[k], abs=1e-6)
    qw, qx, qy, qz = rec.robots["d1"].q[k]
    assert [ori["x"], ori["y"], ori["z"], ori["w"]] == pytest.approx([qx, qy, qz, qw], abs=1e-8)
    # reference is the tracked reference
    ref = [m for m in msgs if m[0] == "/robots/d1/reference"][k][3]["pose"]["position"]
    assert ref["x"] == pytest.approx(rec.robots["d1"].p_ref[k, 0], abs=1e-6)

    tf = next(m for m in msgs if m[0] == "/tf")[3]["transforms"][0]
    assert (tf["parent_frame_id"], tf["child_frame_id"]) == ("world", "ned")
    assert [tf["rotation"][c] for c in "xyzw"] == pytest.approx(NED_TO_ENU_XYZW)

    logs = [m[3] for m in msgs if m[0] == "/events"]
    collision = next(lg for lg in logs if "collision" in lg["message"])
    assert collision["level"] == 4 and collision["name"] == "g1"
    assert collision["timestamp"] == {"sec": 12, "nsec": 0}
    assert next(lg for lg in logs if "emergency" in lg["message"])["level"] == 3

    metrics = next(m for m in msgs if m[0] == "/metrics")[3]
    assert metrics["robots"]["d1"]["mse_xy"] == pytest.approx(0.173)
    assert metrics["robots"]["g1"]["mse_xy"] is None

    # scene: robots by kind, obstacles by shape, photo footprints, plan
    scene = [m[3]["entities"][0] for m in msgs if m[0] == "/scene"]
    by_id = {}
    for e in scene:
        by_id.setdefault(e["id"], []).append(e)
    robots = by_id["robots"][-1]
    assert len(robots["spheres"]) == 1 and len(robots["cubes"]) == 1
    assert robots["spheres"][0]["size"]["x"] == pytest.approx(0.5)
    assert len(by_id["robots"]) == 201  # 20 s at the 10 Hz scene rate, both ends included
    obstacles = by_id["obstacles"][-1]
    assert len(obstacles["cylinders"]) == 1 and len(obstacles["cubes"]) == 1 and len(obstacles["lines"]) == 3
    cyl = obstacles["cylinders"][0]
    assert cyl["size"]["z"] == pytest.approx(3.0) and cyl["pose"]["position"]["z"] == pytest.approx(-1.5)
    assert cyl["pose"]["position"]["y"] == pytest.approx(-5 + 0.5 * 20.0, abs=1e-6)  # moved with its track
    assert obstacles["cubes"][0]["size"]["z"] == pytest.approx(30.0)  # infinite column drawn 30 m tall
    photo_ids = [i for i in by_id if i.startswith("photo/")]
    assert len(photo_ids) == 3  # the photo events and record.photos are the same three photos
    fp = by_id[photo_ids[0]][0]["lines"][0]
    assert fp["type"] == 1 and len(fp["points"]) == 4
    assert len(by_id["plan"][0]["lines"]) == 2  # a route and a survey polygon


def test_rate_decimation_and_double_finish(tmp_path):
    path = tmp_path / "dec.mcap"
    sink = McapSink(path, rate_hz=5.0, scene_rate_hz=1.0)
    sink.start("dec", 1, {"d1": "quadrotor"}, [])
    p = np.zeros(3)
    for k in range(101):  # 2 s at 50 Hz
        sink.write_states(k * 0.02, {"d1": {"p": p + k, "v": p, "q": np.array([1.0, 0, 0, 0]),
                                            "p_ref": p, "v_ref": p, "p_est": p * np.nan}})
    sink.finish()
    sink.finish()  # a second call (e.g. from the engine's finally) is harmless
    sink.write_states(3.0, {"d1": {"p": p, "q": np.array([1.0, 0, 0, 0])}})  # after finish: ignored
    msgs, _ = _read(path)
    poses = [m for m in msgs if m[0] == "/robots/d1/pose"]
    assert len(poses) == 11  # 0, 0.2, …, 2.0 s
    assert [m[2] for m in poses] == [round(0.2 * j * 1e9) for j in range(11)]
    assert [m[3]["pose"]["position"]["x"] for m in poses] == pytest.approx([10.0 * j for j in range(11)])
    assert not any(m[0] == "/robots/d1/estimate" for m in msgs)  # NaN estimate: skipped, never invalid JSON
    assert sum(m[0] == "/scene" for m in msgs) == 3  # 0, 1, 2 s


def test_interrupted_run_leaves_a_readable_file(tmp_path):
    path = tmp_path / "interrupted.mcap"
    with pytest.raises(KeyboardInterrupt):
        with McapSink(path) as sink:
            sink.start("int", 3, {"d1": "quadrotor"}, [{"id": "o", "shape": "circle", "size": {"radius": 1.0},
                                                        "height": 2.0}])
            for k in range(30):
                sink.write_states(0.1 * k, {"d1": {"p": np.array([k, 0.0, -1.0]), "q": np.array([1.0, 0, 0, 0])}})
                sink.write_obstacles(0.1 * k, {"o": np.array([0.0, 5.0, 0.0])})
                if k == 20:
                    raise KeyboardInterrupt
    msgs, summary = _read(path)
    assert sum(m[0] == "/robots/d1/pose" for m in msgs) == 21
    assert sum(m[0] == "/scene" and m[3]["entities"][0]["id"] == "obstacles" for m in msgs) == 1  # static
    last = [m[3] for m in msgs if m[0] == "/events"][-1]
    assert "interrupted at t = 2.000 s" in last["message"] and last["level"] == 3
    assert summary.statistics.message_end_time == round(2.0 * 1e9)


def test_obstacle_with_a_start_position_is_drawn_at_once(tmp_path):
    path = tmp_path / "static.mcap"
    with McapSink(path) as sink:
        sink.start("s", 0, {}, [{"id": "b", "shape": "box", "size": {"half_extents": (2.0, 1.0)}, "height": 5.0,
                                 "position": (3.0, 4.0, 0.0)}])
    msgs, _ = _read(path)
    cube = [m[3]["entities"][0] for m in msgs if m[0] == "/scene"][0]["cubes"][0]
    assert cube["size"] == {"x": 4.0, "y": 2.0, "z": 5.0}
    assert cube["pose"]["position"] == {"x": 3.0, "y": 4.0, "z": -2.5}


def test_large_team_uses_team_topics(tmp_path):
    path = tmp_path / "team.mcap"
    n = 150
    ids = [f"r{i:03d}" for i in range(n)]
    with McapSink(path, per_robot_limit=100) as sink:
        sink.start("team", 0, {i: "quadrotor" for i in ids}, [])
        for k in range(3):
            sink.write_states(0.02 * k, {rid: {"p": np.array([i, k, -1.0]), "q": np.array([1.0, 0, 0, 0]),
                                               "p_ref": np.array([i, k, -1.0])} for i, rid in enumerate(ids)})
    msgs, summary = _read(path)
    topics = Counter(m[0] for m in msgs)
    assert topics["/team/poses"] == 3 and topics["/team/references"] == 3 and topics["/team/ids"] == 1
    assert not any(t.startswith("/robots/") and c for t, c in topics.items())
    last = [m[3] for m in msgs if m[0] == "/team/poses"][-1]
    assert len(last["poses"]) == n and last["poses"][149]["position"]["x"] == pytest.approx(149.0)
    assert next(m[3] for m in msgs if m[0] == "/team/ids")["ids"] == ids


def test_bad_options_are_refused(tmp_path):
    with pytest.raises(UserError, match="rate_hz"):
        McapSink(tmp_path / "a.mcap", rate_hz=0.0)
    with pytest.raises(UserError, match="compression"):
        McapSink(tmp_path / "b.mcap", compression="gzip")


def test_messages_validate_against_their_schemas(tmp_path):
    jsonschema = pytest.importorskip("jsonschema")
    path = write_record(synthetic_record(duration=2.0), tmp_path / "log.mcap")
    seen, validators = Counter(), {}
    with open(path, "rb") as f:
        for sch, ch, msg in make_reader(f).iter_messages():
            if seen[ch.topic] >= 5:  # a few of each topic are enough (they come from one template)
                continue
            if sch.name not in validators:
                schema = json.loads(sch.data)
                jsonschema.validators.validator_for(schema).check_schema(schema)
                validators[sch.name] = jsonschema.validators.validator_for(schema)(schema)
            validators[sch.name].validate(json.loads(msg.data))
            seen[ch.topic] += 1
    seen = set(validators)
    assert {"foxglove.PoseInFrame", "foxglove.SceneUpdate", "foxglove.Log", "foxglove.FrameTransforms",
            "swarmgnc.Velocity", "swarmgnc.Metrics"} <= seen
    # a wrong field type is caught by the same schema (the check can fail)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({"timestamp": {"sec": -1, "nsec": 0}}, pose_in_frame_schema())


def test_event_data_with_numpy_arrays_and_nan(tmp_path):
    path = tmp_path / "ev.mcap"
    with McapSink(path) as sink:
        sink.start("ev", 0, {"d1": "quadrotor"}, [])
        sink.write_event(Event(1.5, "d1", "photo", {"position": np.array([1.0, 2.0, -10.0]),
                                                    "footprint": np.array([[0, 0], [2, 0], [2, 3], [0, 3.0]]),
                                                    "quality": np.float64(np.nan)}))
    msgs, _ = _read(path)
    log = [m[3] for m in msgs if m[0] == "/events"][-1]
    assert '"footprint":[[0.0,0.0],[2.0,0.0]' in log["message"] and '"quality":null' in log["message"]
    photo = [m[3]["entities"][0] for m in msgs if m[0] == "/scene"][-1]
    assert photo["id"] == "photo/d1/1500000000"
    assert [(p["x"], p["y"]) for p in photo["lines"][0]["points"]] == [(0, 0), (2, 0), (2, 3), (0, 3)]
    assert len(photo["triangles"][0]["points"]) == 6  # two triangles fan the rectangle
    assert photo["spheres"][0]["pose"]["position"] == {"x": 1.0, "y": 2.0, "z": -10.0}


_CHILD = """
import sys, time
import numpy as np
from swarmgnc.io.mcap_log import McapSink
sink = McapSink(sys.argv[1], rate_hz=None)   # no with-block, no finally: the safety net is the finalizer
sink.start("sigint", 0, {"d1": "quadrotor"}, [])
k = 0
while True:
    sink.write_states(0.02 * k, {"d1": {"p": np.array([float(k), 0.0, -1.0]), "q": np.array([1.0, 0, 0, 0])}})
    if k == 10:
        print("ready", flush=True)
    k += 1
    time.sleep(0.002)
"""


def test_ctrl_c_in_a_real_process_leaves_a_readable_file(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    path = tmp_path / "sigint.mcap"
    # the default SIGINT action in the child, even when this test runs under a parent that ignores SIGINT
    # (a shell's background job): Python then raises KeyboardInterrupt as in a terminal
    child = subprocess.Popen([sys.executable, "-c", _CHILD, str(path)], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True,
                             preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        assert child.stdout.readline().strip() == "ready"
        time.sleep(0.2)
        child.send_signal(signal.SIGINT)
        _, err = child.communicate(timeout=30)
    finally:
        if child.poll() is None:
            child.kill()
    assert "KeyboardInterrupt" in err
    msgs, summary = _read(path)
    poses = [m[3]["pose"]["position"]["x"] for m in msgs if m[0] == "/robots/d1/pose"]
    assert len(poses) > 10 and poses == [float(k) for k in range(len(poses))]
    assert summary.statistics.message_count == len(msgs)


def test_ctrl_c_during_a_write_is_raised_after_the_record_is_complete():
    import os
    import signal

    from swarmgnc.core.errors import holds_ctrl_c

    steps = []

    @holds_ctrl_c
    def write_record():
        steps.append("header")
        os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C between the two halves of a record
        steps.append("body")

    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            write_record()
        assert steps == ["header", "body"]
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored
    finally:
        signal.signal(signal.SIGINT, previous)
