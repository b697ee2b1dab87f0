"""The lockstep exchange on the wire (net/lockstep.py): every key is an rmw_zenoh data key of a
std_msgs/Float64MultiArray topic, every sample decodes with rosbags as that type and carries rmw_zenoh's
attachment, and every publisher is announced by rmw_zenoh's node and entity liveliness tokens."""

import time

import numpy as np

from swarmgnc.net import lockstep as ls
from swarmgnc.net import ros2_messages as rm
from swarmgnc.net.attachment import Attachment
from swarmgnc.net.failover import failover_estimate_key
from swarmgnc.net.loopback import locator, open_peer
from swarmgnc.net.ros2_names import data_key, dds_type_name, mangle

TOPICS = {  # every lockstep key, and the ROS topic it must be
    ls.records_key("d1"): "/sim/d1/records",
    ls.reply_key("d1"): "/d1/swarmgnc/reply",
    ls.estimate_key("car_2"): "/car_2/swarmgnc/estimate",
    ls.guidance_key(): "/coordinator/guidance",
    ls.plant_key(): "/sim/plant",
    ls.stop_key(): "/coordinator/stop",
    failover_estimate_key("d1"): "/sim/d1/estimate",
}


def _wait(cond, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while not cond() and time.monotonic() < deadline:
        time.sleep(0.02)
    return cond()


def test_every_lockstep_sample_is_a_ros2_float64_multi_array_on_its_rmw_zenoh_key():
    sender = open_peer()
    listener = open_peer([locator(sender)])
    got = []
    sub = listener.declare_subscriber("0/**", lambda s: got.append(
        (str(s.key_expr), bytes(s.payload), None if s.attachment is None else bytes(s.attachment))))
    try:
        time.sleep(0.5)
        pubs = {key: ls.publisher(sender, key) for key in TOPICS}
        sent = {}
        for i, (key, pub) in enumerate(pubs.items()):
            sent[key] = (i - 3, np.arange(i, dtype=float) / 7.0)  # ticks -3.. (before the first step too)
            pub.put(ls.encode(*sent[key]))
        assert _wait(lambda: len(got) == len(TOPICS), 5.0), [k for k, _, _ in got]
        for key, raw, attachment in got:
            topic = TOPICS[key]
            assert key == data_key(0, topic, rm.FLOAT64_MULTI_ARRAY, rm.type_hash(rm.FLOAT64_MULTI_ARRAY))
            assert key.split("/")[-2] == "std_msgs::msg::dds_::Float64MultiArray_"
            msg = rm.TYPESTORE.deserialize_cdr(raw, rm.FLOAT64_MULTI_ARRAY)  # rosbags, as its declared type
            tick, values = sent[key]
            assert msg.data[0] == tick and np.array_equal(msg.data[1:], values)
            assert [d.label for d in msg.layout.dim] == ["tick,values"]
            att = Attachment.decode(attachment)
            assert att.sequence_number == 1 and att.gid == pubs[key].gid
            assert abs(att.source_timestamp_ns - time.time_ns()) < 60e9
        tokens = {str(r.ok.key_expr) for r in listener.liveliness().get("@ros2_lv/**", timeout=3.0) if r.ok is not None}
        zid = str(sender.zid())
        for key, pub in pubs.items():
            chunks = pub.token_key.split("/")
            assert pub.token_key in tokens
            owner = TOPICS[key].split("/")[1]
            assert chunks[:3] == ["@ros2_lv", "0", zid] and chunks[5] == "MP"
            assert chunks[7:12] == [f"%{owner}", "lockstep", mangle(TOPICS[key]),
                                    dds_type_name(rm.FLOAT64_MULTI_ARRAY), rm.type_hash(rm.FLOAT64_MULTI_ARRAY)]
            node = "/".join(chunks[:4] + [chunks[3], "NN"] + chunks[6:9])
            assert node in tokens  # its node /<owner>/lockstep, declared once per owner
        assert len({p.token_key.split("/")[3] for p in pubs.values()}) == 4  # /sim, /d1, /car_2, /coordinator: one node per owner
    finally:
        sub.undeclare()
        listener.close()
        sender.close()


def test_a_sample_that_is_not_a_ticked_array_is_refused():
    assert ls.decode(b"") is None
    assert ls.decode(rm.encode(rm.string_msg("hello"))) is None
    good = ls.encode(5, [1.0, 2.0])
    assert ls.decode(good)[0] == 5
    assert ls.decode(good[:-4]) is None
