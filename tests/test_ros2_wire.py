"""swarmgnc.net against rmw_zenoh's wire format (PROTOCOLS.md §9 worked example) and rosbags' CDR."""

import dataclasses
import json

import numpy as np
import pytest

from swarmgnc.comms.messages import StateEstimate
from swarmgnc.core.errors import UserError
from swarmgnc.core.rotations import quat_to_rot
from swarmgnc.net import frames
from swarmgnc.net import ros2_messages as rm
from swarmgnc.net.attachment import Attachment, AttachmentError
from swarmgnc.net.ros2_names import (BEST_EFFORT, LATCHED, RELIABLE_10, SENSOR_DATA, NodeName, QoS, data_key,
                                     gid, mangle)
from swarmgnc.net.ros2_node import Ros2Context, SampleReader

# PROTOCOLS.md §9 worked example: sensor_msgs/Imu on /robot_a1/imu, node sim_bridge in /robot_a1
ZID = "aac3178e146ba6f1fc6e6a4085e77f21"
IMU_HASH = "RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b"
KEY = f"0/robot_a1/imu/sensor_msgs::msg::dds_::Imu_/{IMU_HASH}"
NODE_TOKEN = f"@ros2_lv/0/{ZID}/0/0/NN/%/%robot_a1/sim_bridge"
PUB_TOKEN = (f"@ros2_lv/0/{ZID}/0/1/MP/%/%robot_a1/sim_bridge/%robot_a1%imu/sensor_msgs::msg::dds_::Imu_/"
             f"{IMU_HASH}/2::,5:,:,:,,")
GID = bytes.fromhex("7ebb47f315454ac1fbbe1e996e8119b9")
ATTACHMENT = bytes.fromhex("0100000000000000" "15cd55f551728618" "10" "7ebb47f315454ac1fbbe1e996e8119b9")
T_NS = 1767225600123456789


def test_worked_example_names_byte_for_byte():
    assert rm.type_hash(rm.IMU) == IMU_HASH
    assert data_key(0, "/robot_a1/imu", rm.IMU, IMU_HASH) == KEY
    node = NodeName(0, ZID, 0, "/robot_a1", "sim_bridge")
    assert node.node_token() == NODE_TOKEN
    assert node.entity_token(1, "MP", "/robot_a1/imu", rm.IMU, IMU_HASH, SENSOR_DATA) == PUB_TOKEN
    assert gid(PUB_TOKEN) == GID
    assert Attachment(1, T_NS, GID).encode() == ATTACHMENT
    assert Attachment.decode(ATTACHMENT) == Attachment(1, T_NS, GID)


def test_worked_example_cdr_length_and_header():
    raw = rm.encode(rm.imu_msg(T_NS, "robot_a1/imu_link", [0.0, 0.0, 0.0], [0.0, 0.0, -9.81], [1.0, 0.0, 0.0, 0.0]))
    assert len(raw) == 332
    assert raw[:4] == bytes.fromhex("00010000")
    assert raw[4:8] == bytes.fromhex("00b95569") and raw[8:12] == bytes.fromhex("15cd5b07")  # sec, nanosec LE
    assert raw[12:16] == (18).to_bytes(4, "little") and raw[16:34] == b"robot_a1/imu_link\0"
    assert raw[34:36] == b"\0\0"  # pad to the quaternion's 8-byte alignment (counted after the header)


def test_std_msgs_string_hash_equals_rmw_zenoh_design_doc():
    assert rm.type_hash(rm.STRING).startswith("RIHS01_df668c74")
    assert rm.type_hash(rm.STRING) == "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"


def test_qos_strings_and_mangling():
    assert RELIABLE_10.key() == "::,10:,:,:,,"
    assert SENSOR_DATA.key() == "2::,5:,:,:,,"
    assert QoS().key() == "::,:,:,:,,"
    assert LATCHED.key() == ":1:,1:,:,:,,"
    assert QoS(reliability=BEST_EFFORT, depth=1, deadline=(0, 100_000_000)).key() == "2::,1:0,100000000:,:,,"
    assert mangle("/") == "%" and mangle("") == "%" and mangle("/robot_a1/x") == "%robot_a1%x"
    with_enclave = NodeName(3, ZID, 7, "/", "coordinator", enclave="/swarm").node_token()
    assert with_enclave == f"@ros2_lv/3/{ZID}/7/7/NN/%swarm/%/coordinator"


@pytest.mark.parametrize("bad, message", [
    (dict(topic="robot_a1/imu"), "must start with '/'"), (dict(topic="/robot a1/imu"), "not a valid ROS 2 name"),
    (dict(topic="/robot_a1//imu"), "not a valid ROS 2 name"), (dict(ros_type="sensor_msgs/Imu"), "package/msg/Type"),
    (dict(type_hash="RIHS01_xyz"), "64 lowercase hex"), (dict(domain=-1), "domain id"),
])
def test_bad_names_are_refused_with_a_clear_error(bad, message):
    args = dict(domain=0, topic="/robot_a1/imu", ros_type=rm.IMU, type_hash=IMU_HASH) | bad
    with pytest.raises(UserError, match=message):
        data_key(**args)


def test_the_gid_is_xxh3_128_of_the_token_and_differs_per_entity():
    node = NodeName(0, ZID, 0, "/robot_a1", "sim_bridge")
    tokens = [node.entity_token(e, "MP", "/robot_a1/imu", rm.IMU, IMU_HASH, SENSOR_DATA) for e in (1, 2)]
    assert gid(tokens[0]) != gid(tokens[1]) and all(len(gid(t)) == 16 for t in tokens)


def _xyz(v):
    return np.array([v.x, v.y, v.z])


# ---- frames --------------------------------------------------------------------------------------------
def _random_quat(rng):
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


def test_attitude_conversion_is_m_r_b_and_its_own_inverse():
    rng = np.random.default_rng(5)
    for _ in range(50):
        q = _random_quat(rng)
        x, y, z, w = frames.quat_ned_frd_to_enu_flu(q)
        expected = frames.NED_TO_ENU @ quat_to_rot(q) @ frames.FRD_TO_FLU
        np.testing.assert_allclose(quat_to_rot(np.array([w, x, y, z])), expected, atol=1e-12)
        np.testing.assert_allclose(frames.quat_enu_flu_to_ned_frd([x, y, z, w]), q, atol=1e-12)


def test_known_orientations_map_as_rep_103_says():
    # nose north, level (identity in NED/FRD) is yaw +90° in ENU; nose east is the ENU identity
    np.testing.assert_allclose(frames.quat_ned_frd_to_enu_flu([1, 0, 0, 0]), [0, 0, np.sqrt(0.5), np.sqrt(0.5)],
                               atol=1e-15)
    yaw_east = [np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)]  # +90° about down: nose east
    x, y, z, w = frames.quat_ned_frd_to_enu_flu(yaw_east)
    assert abs(abs(w) - 1.0) < 1e-12
    np.testing.assert_allclose(frames.ned_to_enu([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])
    np.testing.assert_allclose(frames.frd_to_flu([1.0, 2.0, 3.0]), [1.0, -2.0, -3.0])


def test_a_known_ned_state_to_enu_and_back():
    rng = np.random.default_rng(11)
    q = _random_quat(rng)
    p, v, w = np.array([12.0, -3.5, -8.0]), np.array([1.5, 0.25, -0.4]), np.array([0.1, -0.2, 0.05])
    odo = rm.decode(rm.encode(rm.odometry_msg(5 * 10**9, "odom", "robot_a1/base_link", p, v, q, w)), rm.ODOMETRY)
    np.testing.assert_allclose(_xyz(odo.pose.pose.position), [-3.5, 12.0, 8.0], atol=1e-12)  # ENU, up = 8 m
    R_enu = quat_to_rot(np.array([odo.pose.pose.orientation.w, odo.pose.pose.orientation.x,
                                  odo.pose.pose.orientation.y, odo.pose.pose.orientation.z]))
    # the twist is in the body (FLU): rotated back to the world it is the NED velocity in ENU
    np.testing.assert_allclose(R_enu @ _xyz(odo.twist.twist.linear), frames.ned_to_enu(v), atol=1e-12)
    back = rm.odometry_fields(odo)
    for k, expected in (("position", p), ("velocity", v), ("attitude", q), ("rates", w)):
        np.testing.assert_allclose(back[k], expected, atol=1e-12, err_msg=k)


# ---- CDR round trips of every type -----------------------------------------------------------------------
def _spd(rng, n):
    a = rng.normal(size=(n, n))
    return a @ a.T


def _cases(rng):
    q = _random_quat(rng)
    return {
        rm.IMU: (rm.imu_msg, rm.imu_fields, dict(
            t_ns=T_NS, frame_id="robot_a1/imu_link", gyro=rng.normal(size=3), accel=rng.normal(size=3), attitude=q,
            gyro_cov=_spd(rng, 3), accel_cov=_spd(rng, 3), attitude_cov=_spd(rng, 3))),
        rm.MAGNETIC_FIELD: (rm.magnetic_field_msg, rm.magnetic_field_fields, dict(
            t_ns=17, frame_id="robot_a1/mag_link", field=rng.normal(size=3) * 4e-5, field_cov=_spd(rng, 3) * 1e-13)),
        rm.NAV_SAT_FIX: (rm.nav_sat_fix_msg, rm.nav_sat_fix_fields, dict(
            t_ns=2 * 10**9, frame_id="robot_a1/gnss_link", latitude=32.1, longitude=36.2, altitude=580.5, fix=True,
            position_cov=_spd(rng, 3))),
        rm.FLUID_PRESSURE: (rm.fluid_pressure_msg, rm.fluid_pressure_fields, dict(
            t_ns=3, frame_id="robot_a1/baro_link", pressure=94321.5, variance=1.44)),
        rm.POSE_STAMPED: (rm.pose_stamped_msg, rm.pose_stamped_fields, dict(
            t_ns=4, frame_id="map", position=rng.normal(size=3), attitude=q)),
        rm.TWIST_STAMPED: (rm.twist_stamped_msg, rm.twist_stamped_fields, dict(
            t_ns=5, frame_id="robot_g1/base_link", linear=rng.normal(size=3), angular=rng.normal(size=3))),
        rm.WRENCH_STAMPED: (rm.wrench_stamped_msg, rm.wrench_stamped_fields, dict(
            t_ns=6, frame_id="robot_a1/base_link", force=[0.0, 0.0, -14.7], torque=rng.normal(size=3))),
        rm.ODOMETRY: (rm.odometry_msg, rm.odometry_fields, dict(
            t_ns=7, frame_id="odom", child_frame_id="robot_a1/base_link", position=rng.normal(size=3),
            velocity=rng.normal(size=3), attitude=q, rates=rng.normal(size=3), pose_cov=_spd(rng, 6),
            twist_cov=_spd(rng, 6))),
        rm.CLOCK: (rm.clock_msg, rm.clock_fields, dict(t_ns=123_456_789_012)),
        rm.STRING: (rm.string_msg, rm.string_fields, dict(data=json.dumps({"robot": "robot_a1", "healthy": True}))),
        rm.FLOAT64_MULTI_ARRAY: (rm.ticked_array_msg, rm.ticked_array_fields,
                                 dict(tick=2 ** 40 + 7, values=np.r_[rng.normal(size=40), np.nan, -np.inf])),
    }


def _assert_same(a, b, path="msg"):
    if dataclasses.is_dataclass(a):
        assert type(a) is type(b), path
        for f in dataclasses.fields(a):
            _assert_same(getattr(a, f.name), getattr(b, f.name), f"{path}.{f.name}")
    elif isinstance(a, np.ndarray):
        np.testing.assert_array_equal(a, b, err_msg=path)
    else:
        assert a == b or (a != a and b != b), path  # NaN equals NaN here


@pytest.mark.parametrize("ros_type", rm.TYPES)
def test_every_type_round_trips_through_cdr_and_back_to_swarmgnc_frames(ros_type):
    build, fields, given = _cases(np.random.default_rng(3))[ros_type]
    msg = build(**given)
    assert msg.__msgtype__ == ros_type
    raw = rm.encode(msg)
    decoded = rm.decode(raw, ros_type)
    _assert_same(msg, decoded)  # rosbags: encode → decode → equal, bit for bit
    back = fields(decoded)
    for k, v in given.items():
        if isinstance(v, str | int):
            assert back[k] == v, k
        else:
            np.testing.assert_allclose(np.asarray(back[k], dtype=float).reshape(np.shape(v)), v, rtol=0, atol=1e-12,
                                       err_msg=k)


def test_imu_without_attitude_says_so_and_no_fix_carries_nan():
    m = rm.decode(rm.encode(rm.imu_msg(1, "a/imu_link", [0, 0, 0], [0, 0, -9.8])), rm.IMU)
    assert m.orientation_covariance[0] == -1.0 and rm.imu_fields(m)["attitude"] is None
    np.testing.assert_allclose(_xyz(m.linear_acceleration), [0, 0, 9.8])  # specific force +g up in FLU
    f = rm.decode(rm.encode(rm.nav_sat_fix_msg(1, "a/gnss_link", 0, 0, 0, fix=False)), rm.NAV_SAT_FIX)
    assert f.status.status == -1 and np.isnan(f.latitude) and not rm.nav_sat_fix_fields(f)["fix"]


def test_gnss_from_ned_about_the_origin_and_back():
    origin = (32.1030, 36.1830, 580.0)  # paper-survey-3's origin
    m = rm.decode(rm.encode(rm.nav_sat_fix_from_ned(1, "d1/gnss_link", [100.0, -50.0, -20.0], origin)), rm.NAV_SAT_FIX)
    assert 0.0008 < m.latitude - origin[0] < 0.0010  # 100 m north ≈ 0.0009°
    assert -0.0006 < m.longitude - origin[1] < -0.0004 and abs(m.altitude - 600.0) < 0.01
    np.testing.assert_allclose(rm.ned_of_nav_sat_fix(m, origin), [100.0, -50.0, -20.0], atol=1e-6)
    no_fix = rm.nav_sat_fix_from_ned(1, "d1/gnss_link", [np.nan] * 3, origin, fix=False)
    assert np.isnan(rm.ned_of_nav_sat_fix(no_fix, origin)).all()


def test_estimate_to_odometry_uses_the_robot_frames():
    est = StateEstimate("robot_a1", 2.5, (1.0, 2.0, -3.0), (0.5, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.1))
    m = rm.odometry_from_estimate(est, rm.seconds_to_ns(est.t))
    assert (m.header.frame_id, m.child_frame_id, m.header.stamp.sec, m.header.stamp.nanosec) == \
        ("odom", "robot_a1/base_link", 2, 500_000_000)
    np.testing.assert_allclose(_xyz(m.twist.twist.linear), [0.5, 0.0, 0.0], atol=1e-15)  # nose north: forward
    np.testing.assert_allclose(_xyz(m.twist.twist.angular), [0.0, 0.0, -0.1], atol=1e-15)  # yaw right = −z FLU


# ---- malformed input ----------------------------------------------------------------------------------------
def test_truncated_or_garbage_cdr_is_a_clear_error_never_a_crash():
    raw = rm.encode(rm.imu_msg(T_NS, "robot_a1/imu_link", [0, 0, 0], [0, 0, -9.81], [1, 0, 0, 0]))
    for n in range(len(raw)):
        with pytest.raises(rm.MessageError, match="sensor_msgs/msg/Imu"):
            rm.decode(raw[:n], rm.IMU)
    rng = np.random.default_rng(0)
    for _ in range(200):
        junk = rm.CDR_LE_HEADER + rng.integers(0, 256, size=int(rng.integers(0, 400)), dtype=np.uint8).tobytes()
        for t in (rm.IMU, rm.NAV_SAT_FIX, rm.STRING, rm.ODOMETRY):
            try:
                rm.decode(junk, t)
            except rm.MessageError:
                pass
    with pytest.raises(rm.MessageError, match="header"):
        rm.decode(b"\x00\x00\x00\x00" + raw[4:], rm.IMU)  # big-endian/other encapsulation


def test_bad_attachments_are_refused():
    for bad in (ATTACHMENT[:32], ATTACHMENT + b"\0", ATTACHMENT[:16] + b"\x08" + ATTACHMENT[17:], b""):
        with pytest.raises(AttachmentError):
            Attachment.decode(bad)
    with pytest.raises(AttachmentError, match="16 bytes"):
        Attachment(1, 0, b"short")


def test_reader_drops_and_counts_malformed_samples():
    raw = rm.encode(rm.string_msg("ok"))
    reader = SampleReader(rm.STRING)
    assert reader.read(raw[:9], ATTACHMENT) is None
    assert reader.read(raw, None) is None and "without an attachment" in reader.last_error
    assert reader.read(raw, ATTACHMENT[:-1]) is None
    msg, att = reader.read(raw, ATTACHMENT)
    assert msg.data == "ok" and att.sequence_number == 1
    assert (reader.received, reader.dropped) == (1, 3)


# ---- the publisher helper on a recording session --------------------------------------------------------------
class _Recorder:
    """A Zenoh-like session that records what is declared and put."""

    def __init__(self):
        self.log = []

    def zid(self):
        return ZID

    def liveliness(self):
        return self

    def declare_token(self, key):
        self.log.append(("token", key))
        return _Handle(self.log, key)

    def declare_publisher(self, key):
        self.log.append(("publisher", key))
        return _Handle(self.log, key)


class _Handle:
    def __init__(self, log, key):
        self.log, self.key = log, key

    def put(self, payload, attachment=None):
        self.log.append(("put", self.key, bytes(payload), bytes(attachment)))

    def undeclare(self):
        self.log.append(("undeclare", self.key))


def test_helper_declares_the_worked_example_and_numbers_samples():
    session = _Recorder()
    clock = iter([T_NS, T_NS + 10_000_000])
    ctx = Ros2Context(session, clock=lambda: next(clock))
    node = ctx.node("/robot_a1", "sim_bridge")
    pub = node.publisher("/robot_a1/imu", rm.IMU, SENSOR_DATA)
    msg = rm.imu_msg(T_NS, "robot_a1/imu_link", [0, 0, 0], [0, 0, -9.81], [1, 0, 0, 0])
    pub.publish(msg)
    pub.publish(msg)
    assert ("token", NODE_TOKEN) in session.log and ("token", PUB_TOKEN) in session.log
    puts = [e for e in session.log if e[0] == "put"]
    assert [p[1] for p in puts] == [KEY, KEY] and puts[0][2] == rm.encode(msg)
    assert puts[0][3] == ATTACHMENT
    assert Attachment.decode(puts[1][3]) == Attachment(2, T_NS + 10_000_000, GID)
    with pytest.raises(UserError, match="publisher of sensor_msgs/msg/Imu given a std_msgs/msg/String"):
        pub.publish(rm.string_msg("x"))
    ctx.close()
    assert {("undeclare", NODE_TOKEN), ("undeclare", PUB_TOKEN), ("undeclare", KEY)} <= set(session.log)


# ---- two real Zenoh peers on loopback ---------------------------------------------------------------------------
def _peer(zenoh, **endpoints):
    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"peer"')
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("adminspace/enabled", "true")  # to read back the port the listener was given
    for k, v in endpoints.items():
        cfg.insert_json5(f"{k}/endpoints", json.dumps(v))
    return zenoh.open(cfg)


def test_imu_sample_and_tokens_cross_two_zenoh_peers():
    zenoh = pytest.importorskip("zenoh")
    import threading
    import time

    a = _peer(zenoh, listen=["tcp/127.0.0.1:0"])
    b = None
    try:
        info = [r.ok for r in a.get(f"@/{a.zid()}/peer", timeout=5.0) if r.ok]
        locator = json.loads(bytes(info[0].payload))["locators"][0]
        b = _peer(zenoh, connect=[locator], listen=["tcp/127.0.0.1:0"])
        samples, tokens, got = [], [], threading.Event()
        reader = SampleReader(rm.IMU)

        def on_sample(s):
            samples.append(reader.read(s.payload, s.attachment))
            got.set()

        sub = b.declare_subscriber("0/robot_a1/imu/**", on_sample)
        tok_sub = b.liveliness().declare_subscriber("@ros2_lv/0/**", lambda s: tokens.append((str(s.kind), str(s.key_expr))),
                                                    history=True)
        ctx = Ros2Context(a)
        node = ctx.node("/robot_a1", "sim_bridge")
        pub = node.publisher("/robot_a1/imu", rm.IMU, SENSOR_DATA)
        msg = rm.imu_msg(T_NS, "robot_a1/imu_link", [0.01, -0.02, 0.03], [0.1, 0.2, -9.8], [1, 0, 0, 0])
        deadline = time.monotonic() + 10.0
        while not got.wait(0.05) and time.monotonic() < deadline:
            pub.publish(msg)  # best effort: the route may need a few tries to come up
        for _ in range(100):  # the tokens may arrive after the first sample
            if len(tokens) >= 2:  # (kind, key) of each liveliness change
                break
            time.sleep(0.05)
        assert samples and samples[0] is not None, "no sample crossed the two peers"
        got_msg, att = samples[0]
        _assert_same(msg, got_msg)
        assert att.gid == pub.gid and 1 <= att.sequence_number <= pub.sequence_number
        assert abs(att.source_timestamp_ns - time.time_ns()) < 60 * 10**9
        alive = {k for kind, k in tokens if "PUT" in kind}
        assert pub.token_key in alive and node.token_key in alive
        zid = str(a.zid())
        assert pub.token_key.startswith(f"@ros2_lv/0/{zid}/0/1/MP/%/%robot_a1/sim_bridge/%robot_a1%imu/")
        ctx.close()  # peers see the tokens go: a DELETE each
        for _ in range(100):
            if sum("DELETE" in kind for kind, _ in tokens) >= 2:
                break
            time.sleep(0.05)
        assert {k for kind, k in tokens if "DELETE" in kind} == {pub.token_key, node.token_key}
        tok_sub.undeclare()
        sub.undeclare()
    finally:
        if b is not None:
            b.close()
        a.close()


def test_ticked_arrays_keep_negative_ticks_and_refuse_other_layouts():
    back = rm.ticked_array_fields(rm.decode(rm.encode(rm.ticked_array_msg(-9, [1.0, 2.0])), rm.FLOAT64_MULTI_ARRAY))
    assert back["tick"] == -9 and back["values"].tolist() == [1.0, 2.0]
    plain = rm.TYPESTORE.types[rm.FLOAT64_MULTI_ARRAY](
        layout=rm.TYPESTORE.types["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0), data=np.array([3.0, 1.0]))
    assert rm.ticked_array_fields(plain) is None  # a Float64MultiArray of someone else's
    half = rm.ticked_array_msg(3, [1.0])
    half.data[0] = 2.5
    assert rm.ticked_array_fields(half) is None
