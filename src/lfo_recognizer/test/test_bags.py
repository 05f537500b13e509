"""bags.py without DDS: write bags from synthetic messages, read them back with mcap, rosbags and
our reader; cut files, bad inputs, plain-Twist bags and out-of-order stamped messages."""

from __future__ import annotations

import math
import random
import shutil

import numpy as np
import pytest
import yaml

from lfo_recognizer.bags import (
    BagError,
    BagReader,
    BagWriter,
    message_definition,
    qos_dict,
    read_messages,
    read_traces,
)
from lfo_recognizer.observations import ACTION_VELOCITIES

pytest.importorskip("rclpy")
from builtin_interfaces.msg import Time  # noqa: E402
from geometry_msgs.msg import Twist, TwistStamped  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from sensor_msgs.msg import LaserScan  # noqa: E402
from std_msgs.msg import UInt8  # noqa: E402

BEAM_OF_BIT = {0: 1, 1: 3, 2: 2, 3: 0}     # bit (up, down, left, right) -> beam (0, π/2, π, 3π/2)


def make_scan(percept: int, stamp_ns: int) -> LaserScan:
    scan = LaserScan()
    scan.header.stamp = Time(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
    scan.header.frame_id = "base"
    scan.angle_min, scan.angle_increment = 0.0, math.pi / 2
    scan.angle_max = 3 * math.pi / 2
    scan.range_min, scan.range_max = 0.0, 10.0
    ranges = [5.0] * 4
    for bit, beam in BEAM_OF_BIT.items():
        if percept >> bit & 1:
            ranges[beam] = 1.0
    scan.ranges = ranges
    return scan


def make_twist(action: int, stamp_ns: int | None):
    vx, vy = ACTION_VELOCITIES[action]
    msg = Twist() if stamp_ns is None else TwistStamped()
    twist = msg if stamp_ns is None else msg.twist
    twist.linear.x, twist.linear.y = vx, vy
    if stamp_ns is not None:
        msg.header.stamp = Time(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
    return msg


def synthetic(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    return rng.integers(0, 16, n), rng.integers(0, 4, n)


def write_bag(path, percepts, actions, stamped=True, order=None, chunk_seconds=0.5,
              chunk_size=256 * 1024, extra=True, compression="zstd"):
    """A bag in lockstep order: scan_t, cmd_t (or the given (kind, index) order)."""
    t0 = 1_700_000_000 * 10**9
    order = order or [(k, i) for i in range(len(percepts)) for k in (0, 1)]
    with BagWriter(path, chunk_seconds=chunk_seconds, chunk_size=chunk_size,
                   compression=compression) as bag:
        bag.add_topic("/scan", "sensor_msgs/msg/LaserScan")
        bag.add_topic("/cmd_vel", "geometry_msgs/msg/TwistStamped" if stamped
                      else "geometry_msgs/msg/Twist")
        if extra:
            bag.add_topic("/obstacles", "std_msgs/msg/UInt8")
            bag.add_topic("/map", "nav_msgs/msg/OccupancyGrid",
                          [qos_dict("reliable", "transient_local", 1)])
        for n, (kind, i) in enumerate(order):
            stamp = t0 + i * 10**8
            if kind == 0:
                bag.write_message("/scan", make_scan(int(percepts[i]), stamp), t0 + n * 1000)
                if extra:
                    bag.write_message("/obstacles", UInt8(data=int(percepts[i])),
                                      t0 + n * 1000 + 1)
            else:
                bag.write_message("/cmd_vel", make_twist(int(actions[i]),
                                                         stamp if stamped else None),
                                  t0 + n * 1000)
    return path


def test_written_bag_layout_and_metadata(tmp_path):
    x, y = synthetic(50)
    bag = write_bag(tmp_path / "run", x, y)
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "run_0.mcap"]
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["ros_distro"] == "jazzy" and info["relative_file_paths"] == ["run_0.mcap"]
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert topics["/scan"]["message_count"] == 50 and info["message_count"] == 150
    qos = topics["/map"]["topic_metadata"]["offered_qos_profiles"]
    assert isinstance(qos, list) and qos[0]["durability"] == "transient_local"
    assert topics["/scan"]["topic_metadata"]["type_description_hash"].startswith("RIHS01_")


def test_mcap_reads_profile_schemas_channels_statistics(tmp_path):
    from mcap.reader import make_reader
    x, y = synthetic(40)
    bag = write_bag(tmp_path / "run", x, y)
    with open(bag / "run_0.mcap", "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary.statistics.message_count == 120
        schemas = {s.name: s for s in summary.schemas.values()}
        assert set(schemas) >= {"sensor_msgs/msg/LaserScan", "geometry_msgs/msg/TwistStamped"}
        assert all(s.encoding == "ros2msg" for s in schemas.values())
        text = schemas["geometry_msgs/msg/TwistStamped"].data.decode()
        assert "=" * 80 + "\nMSG: std_msgs/msg/Header\n" in text
        assert "MSG: geometry_msgs/msg/Vector3" in text
        assert "MSG: builtin_interfaces/msg/Time" in text
        for channel in summary.channels.values():
            assert channel.message_encoding == "cdr"
            qos = yaml.safe_load(channel.metadata["offered_qos_profiles"])
            assert isinstance(qos, list) and qos[0]["reliability"] == "reliable"
        meta = list(reader.iter_metadata())
        assert [m.name for m in meta] == ["rosbag2"]
        first = next(reader.iter_messages(topics=["/scan"]))
        got = deserialize_message(bytes(first[2].data), LaserScan)   # (CDR padding may vary)
        want = make_scan(int(x[0]), 1_700_000_000 * 10**9)
        assert list(got.ranges) == list(want.ranges) and got.header == want.header


def test_rosbags_reads_and_deserialises(tmp_path):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    x, y = synthetic(30)
    bag = write_bag(tmp_path / "run", x, y)
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(bag) as reader:
        assert reader.message_count == 90
        conns = {c.topic: c for c in reader.connections}
        assert conns["/map"].ext.offered_qos_profiles[0].durability.name == "TRANSIENT_LOCAL"
        scans = [store.deserialize_cdr(raw, c.msgtype)
                 for c, _, raw in reader.messages(connections=[conns["/scan"]])]
    assert len(scans) == 30 and list(scans[0].ranges) == list(make_scan(int(x[0]), 0).ranges)
    # rosbags also parses our ros2msg schema text
    from rosbags.typesys import get_types_from_msg
    types = get_types_from_msg(message_definition("sensor_msgs/msg/LaserScan").split("=" * 80)[0],
                               "sensor_msgs/msg/LaserScan")
    assert "sensor_msgs/msg/LaserScan" in types


def test_read_traces_round_trip(tmp_path):
    x, y = synthetic(200, seed=3)
    bag = write_bag(tmp_path / "run", x, y)
    traces, stats = read_traces(bag)
    assert len(traces) == 1 and stats[0].steps == 200 and stats[0].stamped
    np.testing.assert_array_equal(traces[0].percepts, x)
    np.testing.assert_array_equal(traces[0].actions, y)
    # the lone .mcap file and a directory of bags work too
    traces2, _ = read_traces(bag / "run_0.mcap")
    np.testing.assert_array_equal(traces2[0].percepts, x)
    write_bag(tmp_path / "run2", *synthetic(10))
    traces3, stats3 = read_traces(tmp_path)
    assert [len(t) for t in traces3] == [200, 10]


def test_plain_twist_bag_pairs_with_latest_scan(tmp_path):
    x, y = synthetic(80, seed=5)
    bag = write_bag(tmp_path / "twist", x, y, stamped=False, extra=False)
    traces, stats = read_traces(bag)
    assert not stats[0].stamped and stats[0].steps == 80
    np.testing.assert_array_equal(traces[0].percepts, x)
    np.testing.assert_array_equal(traces[0].actions, y)


def test_out_of_order_stamped_messages_pair_exactly(tmp_path):
    """Each topic keeps its own order (as DDS does) but commands overtake scans and lag."""
    x, y = synthetic(300, seed=7)
    rng = random.Random(1)
    delays = sorted(rng.uniform(-2.5, 3.5) for _ in range(300))
    cmd_times = np.maximum.accumulate([i + d for i, d in enumerate(rng.sample(delays, 300))])
    events = sorted([(float(i), 0, i) for i in range(300)]
                    + [(float(t), 1, i) for i, t in enumerate(cmd_times)])
    order = [(kind, i) for _, kind, i in events]
    early = sum(order.index((1, i)) < order.index((0, i)) for i in range(300))
    assert 20 < early < 280                       # many commands arrive before their scans
    bag = write_bag(tmp_path / "shuffled", x, y, order=order, extra=False)
    traces, stats = read_traces(bag)
    assert stats[0].steps == 300 and stats[0].pairing.unpaired_scans == 0
    np.testing.assert_array_equal(traces[0].percepts, x)
    np.testing.assert_array_equal(traces[0].actions, y)


def test_commands_logged_far_behind_their_scans_still_pair(tmp_path):
    """A lagging recorder may log commands hundreds of steps after their scans: offline the
    whole bag is at hand, so stamped pairing matches them all by stamp."""
    x, y = synthetic(800, seed=5)
    order = ([(0, i) for i in range(650)] + [(1, i) for i in range(150)]
             + [e for i in range(650, 800) for e in ((0, i), (1, i - 500))]
             + [(1, i) for i in range(300, 800)])
    assert sorted(order) == sorted([(0, i) for i in range(800)] + [(1, i) for i in range(800)])
    bag = write_bag(tmp_path / "lagging", x, y, order=order, extra=False)
    traces, stats = read_traces(bag)
    assert stats[0].steps == 800 and stats[0].pairing.unpaired_scans == 0
    np.testing.assert_array_equal(traces[0].percepts, x)
    np.testing.assert_array_equal(traces[0].actions, y)


def test_truncated_file_yields_complete_chunks(tmp_path):
    x, y = synthetic(2000, seed=9)
    bag = write_bag(tmp_path / "cut", x, y, chunk_size=4096, extra=False)
    mcap_file = bag / "cut_0.mcap"
    full = list(read_messages(bag))
    data = mcap_file.read_bytes()
    cut = tmp_path / "crash"
    cut.mkdir()
    for fraction in (0.3, 0.77):
        (cut / "crash_0.mcap").write_bytes(data[:int(len(data) * fraction)])
        reader = BagReader(cut)                      # no metadata.yaml: read the .mcap files
        got = list(reader.messages())
        assert reader.truncated and 0 < len(got) < len(full)
        assert [(m.topic, m.data) for m in got] == [(m.topic, m.data) for m in full[:len(got)]]
        # at most one 4 KiB chunk (about 40 messages) is lost at the cut
        kept_bytes = sum(len(m.data) for m in got)
        assert kept_bytes > int(len(data) * fraction) * 0.5
        traces, stats = read_traces(cut)
        assert stats[0].truncated and "cut short" in stats[0].summary()
        n = len(traces[0])
        np.testing.assert_array_equal(traces[0].percepts, x[:n])


def test_killed_writer_leaves_readable_bag(tmp_path):
    """Without close(): flushed chunks and the provisional metadata.yaml are on disk."""
    bag = BagWriter(tmp_path / "killed", chunk_seconds=0.01)
    bag.add_topic("/scan", "sensor_msgs/msg/LaserScan")
    bag.add_topic("/cmd_vel", "geometry_msgs/msg/TwistStamped")
    import time
    for i in range(20):
        bag.write_message("/scan", make_scan(i % 16, i * 10**8))
        bag.write_message("/cmd_vel", make_twist(i % 4, i * 10**8))
        time.sleep(0.002)
    time.sleep(0.02)
    bag.flush_if_due()
    bag._stream.flush()                 # what the OS has; no finish(), as after a SIGKILL
    copy = tmp_path / "copy"
    shutil.copytree(tmp_path / "killed", copy)
    (copy / "killed_0.mcap").rename(copy / "copy_0.mcap")
    (copy / "metadata.yaml").unlink()
    traces, stats = read_traces(copy)
    assert len(traces[0]) == 20 and stats[0].truncated


@pytest.mark.parametrize("make, message", [
    (lambda p: p / "nope", "no such bag"),
    (lambda p: (p / "x.mcap").write_bytes(b"hello world, not mcap") and p / "x.mcap",
     "not an MCAP file"),
    (lambda p: (p / "e.mcap").write_bytes(b"") or p / "e.mcap", "empty file"),
    (lambda p: (p / "d").mkdir() or p / "d", "not a bag"),
])
def test_bad_paths(tmp_path, make, message):
    path = make(tmp_path)
    with pytest.raises(BagError, match=message):
        read_traces(path)


def test_other_profile_is_rejected(tmp_path):
    from mcap.writer import Writer
    path = tmp_path / "ros1.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros1", library="test")
        w.finish()
    with pytest.raises(BagError, match="profile 'ros1', expected 'ros2'"):
        read_traces(path)


def test_missing_topic_lists_topics_and_wrong_type(tmp_path):
    bag = write_bag(tmp_path / "run", *synthetic(5))
    with pytest.raises(BagError, match=r"no topic 'laser'.*topics: /scan \(sensor_msgs"):
        read_traces(bag, scan_topic="laser")
    with pytest.raises(BagError, match="topic /obstacles has type std_msgs/msg/UInt8, expected "
                                       "sensor_msgs/msg/LaserScan"):
        read_traces(bag, scan_topic="obstacles")
    with pytest.raises(BagError, match="expected geometry_msgs/msg/TwistStamped or"):
        read_traces(bag, cmd_topic="/map")


def test_empty_bag_and_missing_metadata(tmp_path):
    with BagWriter(tmp_path / "empty") as bag:
        bag.add_topic("/scan", "sensor_msgs/msg/LaserScan")
        bag.add_topic("/cmd_vel", "geometry_msgs/msg/TwistStamped")
    with pytest.raises(BagError, match="empty bag"):
        read_traces(tmp_path / "empty")
    bag = write_bag(tmp_path / "run", *synthetic(5))
    (bag / "metadata.yaml").unlink()           # documented: still readable from its .mcap
    traces, _ = read_traces(bag)
    assert len(traces[0]) == 5
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  storage_identifier: "
                                       "sqlite3\n")
    with pytest.raises(BagError, match="storage 'sqlite3' is not supported"):
        read_traces(bag)


def test_writer_refuses_existing_bag(tmp_path):
    write_bag(tmp_path / "run", *synthetic(3))
    with pytest.raises(BagError, match="already exists"):
        BagWriter(tmp_path / "run")
    with pytest.raises(BagError, match="not added"):
        with BagWriter(tmp_path / "other") as bag:
            bag.write("/scan", b"\x00\x01\x00\x00")


def test_namespaced_topics_resolve_by_relative_name(tmp_path):
    with BagWriter(tmp_path / "ns") as bag:
        bag.add_topic("/r1/scan", "sensor_msgs/msg/LaserScan")
        bag.add_topic("/r1/cmd_vel", "geometry_msgs/msg/TwistStamped")
        for i in range(5):
            bag.write_message("/r1/scan", make_scan(i, i * 10**8))
            bag.write_message("/r1/cmd_vel", make_twist(i % 4, i * 10**8))
    traces, stats = read_traces(tmp_path / "ns")
    assert stats[0].scan_topic == "/r1/scan" and len(traces[0]) == 5
