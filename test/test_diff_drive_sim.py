"""System test: ``sim`` with ``world:=diff_drive`` (IR-SIM) driven by ``strategy`` over DDS.

Checks the topics (360-beam REP 117 LaserScan, Odometry, latched OccupancyGrid) and that the
run equals the batch engine's run of the same world, strategy and seed.
"""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest
from conftest import wait_for
from nav_msgs.msg import OccupancyGrid, Odometry
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import LaserScan
from test_live_recognition import rclpy_node  # noqa: F401  (fixture)

from lfo_recognizer.observations import stamp_to_ns
from roomba_sim import diff_drive as dd
from roomba_sim.diff_batch import simulate_continuous

pytest.importorskip("irsim")
STEPS = 200


@pytest.mark.parametrize(("start", "speculate"), [("", True), ("random", True), ("", False)])
def test_diff_drive_sim_topics_and_run(processes, rclpy_node, start, speculate):  # noqa: F811
    scans, odoms, maps = [], [], []
    deep = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    subs = [rclpy_node.create_subscription(LaserScan, "scan", scans.append, deep),
            rclpy_node.create_subscription(Odometry, "odom", odoms.append, deep),
            rclpy_node.create_subscription(OccupancyGrid, "map", maps.append, latched)]
    try:
        strategy = processes.start("roomba_sim", "strategy", ros_args=[
            "-p", "world:=diff_drive", "-p", "strategy:=CRASH", "-p", "seed:=5"])
        sim = processes.start("roomba_sim", "sim", ros_args=[
            "-p", "world:=diff_drive", "-p", "seed:=3", "-p", f"max_steps:={STEPS}",
            "-p", "wait_subscribers:=2", "-p", f"speculate:={str(speculate).lower()}"]
            + (["-p", f"start:={start}"] if start else []))
        assert sim.wait(timeout=60) == 0, processes.output(sim)
        wait_for(lambda: len({stamp_to_ns(s.header.stamp) for s in scans}) >= STEPS
                 and len(odoms) >= STEPS and maps,
                 timeout=15, what="every scan, odom and the map")
        log = processes.output(sim)
        assert f"max_steps {STEPS} reached" in log and "0 collisions" in log
        # CRASH holds one command for most steps: most steps were taken while it answered
        ahead = re.search(r"(\d+) of (\d+) steps taken ahead", log)
        assert (ahead is not None) == speculate, log
        if speculate:
            assert int(ahead[2]) >= int(ahead[1]) > STEPS // 2, log
        assert processes.interrupt(strategy) == 0
    finally:
        for sub in subs:
            rclpy_node.destroy_subscription(sub)

    scan = scans[-1]
    assert len(scan.ranges) == 360 and math.isclose(scan.range_min, 0.1, rel_tol=1e-6)
    assert scan.range_max == 8.0
    assert math.isclose(scan.angle_min, -math.pi, rel_tol=1e-6)      # float32 fields
    assert math.isclose(scan.angle_increment, math.radians(1), rel_tol=1e-6)
    ranges = np.array(scan.ranges)
    assert np.isposinf(ranges).any() and (ranges[np.isfinite(ranges)] >= 0.1).all()
    # a scan the strategy did not answer in republish_period (its start_delay, on a busy
    # machine) is re-sent with its stamp: every new scan has a later one
    stamps = [stamp_to_ns(s.header.stamp) for s in scans]
    assert all(b >= a for a, b in zip(stamps, stamps[1:])) and len(set(stamps)) == STEPS

    grid = maps[0]
    assert (grid.info.width, grid.info.height, grid.info.resolution) == (304, 204,
                                                                          pytest.approx(0.1))
    cells = np.array(grid.data).reshape(204, 304)
    assert (cells[0] == 100).all() and (cells[:, -1] == 100).all()     # walls all round
    assert np.array_equal(cells == 100, dd.occupancy(dd.random_world(3)))

    world = dd.random_world(3)
    world = dataclasses.replace(world, start=dd.parse_start(start, world, seed=3))
    assert (world.start == dd.START) == (not start)
    reference = simulate_continuous([world], ["CRASH"], STEPS, [5],
                                    lambda r, v, w: (np.zeros(1, int), np.zeros(1, int)))
    odom_xy = np.array([(o.pose.pose.position.x, o.pose.pose.position.y)
                        for o in odoms[:STEPS]])
    assert np.allclose(odom_xy, reference.poses[0, :, :2], atol=1e-4)
    q = odoms[STEPS - 1].pose.pose.orientation
    assert math.isclose(2 * math.atan2(q.z, q.w), reference.poses[0, -1, 2], abs_tol=1e-4)
    assert np.hypot(*(odom_xy[-1] - odom_xy[0])) > 3                  # it drove
