"""A foreign robot: a 360-beam LaserScan and plain Twist stream from a test node is
discretised and recognised (``recognize`` with ``stamped_cmd_vel:=false``).

The stream replays a simulated RND_CRASH run as a real robot would send it: a scan from
-π to π with 360 beams, range_min 0.12 m, NaN and +inf beams (REP 117), obstacles 0.3-0.9 m
away in their 90° sector, free space 1.5-3 m or no return, then a Twist (REP 103 velocity
along the move, with a small cross-axis component). The test paces itself on ~/risk, as a
10 Hz robot would be paced by time.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import wait_for
from geometry_msgs.msg import Twist
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import LaserScan
from test_live_recognition import (  # noqa: F401  (fixtures)
    STEPS,
    RecognizerListener,
    models,
    offline_policy_risk,
    rclpy_node,
)

from roomba_sim.commands import ACTION_VELOCITIES

STRATEGY, SEED = "RND_CRASH", 7
BEAMS = 360
#: sector centre of each percept bit (up, down, left, right) in the scan frame
CENTRES = (math.pi / 2, -math.pi / 2, math.pi, 0.0)


def realistic_ranges(percept: int, rng: np.random.Generator) -> list[float]:
    angles = -math.pi + 2 * math.pi * np.arange(BEAMS) / BEAMS
    ranges = rng.uniform(1.5, 3.0, BEAMS)
    ranges[rng.random(BEAMS) < 0.1] = math.inf                # no return
    for bit, centre in enumerate(CENTRES):
        offset = np.abs(np.mod(angles - centre + math.pi, 2 * math.pi) - math.pi)
        near = offset < math.radians(40)
        if percept >> bit & 1:
            ranges[near] = rng.uniform(0.3, 0.9, int(near.sum()))
    ranges[rng.random(BEAMS) < 0.05] = math.nan               # invalid readings
    ranges[rng.random(BEAMS) < 0.02] = 0.05                   # below range_min: ignored
    return ranges.tolist()


def test_foreign_robot_360_beams_plain_twist(processes, models, rclpy_node):  # noqa: F811
    node = rclpy_node
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    scan_pub = node.create_publisher(LaserScan, "scan", qos)
    cmd_pub = node.create_publisher(Twist, "cmd_vel", qos)
    listener = RecognizerListener(node)
    try:
        recognize = processes.start("lfo_recognizer", "recognize", ros_args=[
            "-p", f"models:={models}", "-p", "score:=policy", "-p", "stamped_cmd_vel:=false",
            "-p", "log_every:=500"])
        listener.wait_ready()
        wait_for(lambda: scan_pub.get_subscription_count() and cmd_pub.get_subscription_count(),
                 what="recognize to subscribe scan and cmd_vel")
        _, result = offline_policy_risk(models, STRATEGY, SEED)
        percepts, actions = result.percepts[0], result.actions[0]
        rng = np.random.default_rng(0)
        scan = LaserScan()
        scan.header.frame_id = "laser"
        scan.angle_min, scan.angle_increment = -math.pi, 2 * math.pi / BEAMS
        scan.angle_max = math.pi - scan.angle_increment
        scan.range_min, scan.range_max = 0.12, 12.0
        for t in range(STEPS):
            scan.header.stamp = node.get_clock().now().to_msg()
            scan.ranges = realistic_ranges(int(percepts[t]), rng)
            scan_pub.publish(scan)
            vx, vy = ACTION_VELOCITIES[int(actions[t])]
            cmd = Twist()
            cmd.linear.x, cmd.linear.y = 0.3 * vx + 0.02 * vy, 0.3 * vy - 0.02 * vx
            cmd_pub.publish(cmd)
            wait_for(lambda step=t: len(listener.risks) > step, timeout=10,
                     interval=0.0005, what=f"the risk of step {t + 1}")
        assert listener.final_label() == STRATEGY, processes.output(recognize)
        expected, _ = offline_policy_risk(models, STRATEGY, SEED)
        live = dict(zip(listener.labels, listener.risks[-1]))
        for name, value in expected.items():                   # the exact same trace
            assert live[name] == pytest.approx(value, rel=1e-9, abs=1e-12)
        assert processes.interrupt(recognize) == 0
        assert f"paired {STEPS}" in processes.output(recognize)
    finally:
        listener.close()
        node.destroy_publisher(scan_pub)
        node.destroy_publisher(cmd_pub)
