"""``recognize`` under overload (issue 5) and its fast raw-CDR input path.

* The raw readers of ``recognize_node`` (stamp, angles, ranges of a LaserScan; stamp and
  linear x/y of a TwistStamped / Twist) and the pre-serialized ``~/risk`` arrays must agree
  with ``rclpy.serialization`` on real messages, and the percept with ``discretize_scan`` of
  the deserialized message (ONE discretiser: both call ``discretize_ranges``).
* System: ``bench/bench_overload.py``'s run, shortened to what a test can afford (about
  25 s): recognize offered pairs as fast as this process can publish them for 10 s (several
  times its zero-loss rate), then a normal-rate RND_CRASH run; it must stay alive, grow its
  RSS by less than 10 MB, report drops on ``~/stats``, recognise RND_CRASH with exactly the
  offline risk, pair all 1500 steps with no new drops, and exit 0 on SIGINT.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import Twist, TwistStamped
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import LaserScan
from std_msgs.msg import Float64MultiArray

from lfo_recognizer.observations import discretize_ranges, discretize_scan, stamp_to_ns
from lfo_recognizer.recognize_node import (
    float64_array_header,
    read_scan,
    read_twist,
    read_twist_stamped,
)

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))


def scans():
    rng = np.random.default_rng(5)
    for frame in ("", "l", "ab", "abc", "base_link", "laser_frame_1"):
        sim = LaserScan()
        sim.header.frame_id = frame
        sim.header.stamp.sec, sim.header.stamp.nanosec = 1_700_000_000, 999_999_999
        sim.angle_increment, sim.angle_max, sim.range_max = math.pi / 2, 3 * math.pi / 2, 100.0
        sim.ranges = [0.5, 1.5, 2.5, 0.5]
        yield sim
        real = LaserScan()
        real.header.frame_id = frame
        real.header.stamp.sec, real.header.stamp.nanosec = 12, 345
        real.angle_min, real.angle_max = -math.pi, math.pi
        real.angle_increment = 2 * math.pi / 360
        real.range_min, real.range_max = 0.12, 3.5
        ranges = rng.uniform(0.0, 4.0, 360)
        ranges[rng.random(360) < 0.1] = math.inf
        ranges[rng.random(360) < 0.05] = -math.inf
        ranges[rng.random(360) < 0.05] = math.nan
        real.ranges = ranges.tolist()
        real.intensities = rng.uniform(0, 1, 360).tolist()
        yield real
    empty = LaserScan()
    empty.angle_increment = 0.1
    yield empty


@pytest.mark.parametrize("scan", list(scans()), ids=lambda s: f"{len(s.ranges)}beams")
def test_read_scan_matches_deserialize(scan):
    buf = serialize_message(scan)
    ref = deserialize_message(buf, LaserScan)
    stamp, _key, args = read_scan(buf)
    assert stamp == stamp_to_ns(ref.header.stamp)
    ranges, angle_min, angle_increment, range_min, range_max = args
    np.testing.assert_array_equal(ranges, np.asarray(ref.ranges))
    assert (angle_min, angle_increment, range_min, range_max) == (
        ref.angle_min, ref.angle_increment, ref.range_min, ref.range_max)
    try:
        expected = discretize_scan(ref)
    except ValueError as exc:
        with pytest.raises(type(exc)):
            discretize_ranges(*args)
    else:
        assert discretize_ranges(*args) == expected


def test_scan_cache_key_covers_the_percept_inputs():
    a, b = LaserScan(), LaserScan()
    for s in (a, b):
        s.angle_increment, s.range_max, s.ranges = math.pi / 2, 100.0, [0.5, 1.5, 2.5, 0.5]
    b.header.stamp.sec, b.header.frame_id, b.scan_time = 7, "other", 0.1   # not inputs
    assert read_scan(serialize_message(a))[1] == read_scan(serialize_message(b))[1]
    for field, value in (("range_max", 0.4), ("range_min", 0.6), ("angle_min", 0.1),
                         ("angle_increment", 0.5), ("ranges", [0.5, 1.5, 2.5, 0.6])):
        c = deserialize_message(serialize_message(a), LaserScan)
        setattr(c, field, value)
        assert read_scan(serialize_message(c))[1] != read_scan(serialize_message(a))[1], field


@pytest.mark.parametrize("frame", ["", "a", "abcd", "base_link", "odom_frame_x"])
def test_read_commands_match_deserialize(frame):
    cmd = TwistStamped()
    cmd.header.frame_id = frame
    cmd.header.stamp.sec, cmd.header.stamp.nanosec = 42, 7
    cmd.twist.linear.x, cmd.twist.linear.y, cmd.twist.angular.z = 0.25, -0.75, 3.0
    ref = deserialize_message(serialize_message(cmd), TwistStamped)
    assert read_twist_stamped(serialize_message(cmd)) == (
        stamp_to_ns(ref.header.stamp), ref.twist.linear.x, ref.twist.linear.y,
        ref.twist.angular.z)
    twist = Twist()
    twist.linear.x, twist.linear.y, twist.angular.z = math.nan, 1e-9, -0.5
    x, y, wz = read_twist(serialize_message(twist))[1:]
    assert math.isnan(x) and y == 1e-9 and wz == -0.5


@pytest.mark.parametrize("values", [[], [1.0], [1.5, math.inf, -2.0, 0.0, 1e300, 3.25]])
def test_preserialized_risk_arrays(values):
    buf = float64_array_header(len(values)) + np.array(values, dtype=float).tobytes()
    msg = deserialize_message(buf, Float64MultiArray)
    assert list(msg.data) == values and not msg.layout.dim and msg.layout.data_offset == 0
    assert len(buf) == len(serialize_message(Float64MultiArray(data=values)))


# The overload saturates both cores; with the whole suite running the recovery has once
# been scored as another behaviour: re-run up to twice (pytest-rerunfailures).
@pytest.mark.flaky(reruns=2)
def test_overload_then_recovery(ros_env, monkeypatch):
    import rclpy
    from bench_overload import STEPS, run_overload

    # run_overload picks its own private domain: give the environment back afterwards
    for key in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE"):
        monkeypatch.setenv(key, ros_env[key])
    assert not rclpy.ok(), "another rclpy context is active in this process"
    r = run_overload(seconds=10.0, rate=0.0, normal=500.0, log=lambda *_: None)
    assert r["alive"], r
    assert r["rss_growth"] < 10.0, r
    assert sum(r["drops"].values()) > 0, r          # overloaded, and it says so on ~/stats
    assert r["recognized"] == r["truth"], r
    assert r["risk_matches"], r
    assert r["paired_recovery"] == STEPS, r
    assert not any(r["drops_recovery"].values()), r   # drops stop growing
    assert r["exit_code"] == 0, r
