"""A TurtleBot-style robot (issue 9, part 6): a 360-beam LaserScan and an unstamped Twist
(``linear.x``, ``angular.z``) at 10 Hz, recognised live with the ``diff_drive`` alphabet.

Training data: a differential-drive run of every strategy in three seeded rooms
(:mod:`diff_drive_world`: a 0.2 m-radius robot, a 360° lidar cast against walls and boxes,
scripted WALL / CRASH / WANDER drivers), written as rosbag2 MCAP bags with ``scan``
(LaserScan) and ``cmd_vel`` (plain Twist) as a TurtleBot recording would hold them, and
trained with ``train --alphabet diff_drive`` (the real record -> train pipeline). Then a test
node replays a held-out room's run of each strategy at 10 Hz to three ``recognize`` nodes
(``-p alphabet:=diff_drive -p stamped_cmd_vel:=false``, one namespace per robot), which must
each name the right strategy, with exactly the risks the core computes offline for the same
stream (one pipeline).
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from conftest import Processes, wait_for
from diff_drive_world import (
    ANGLE_INCREMENT,
    ANGLE_MIN,
    RANGE_MAX,
    RANGE_MIN,
    STRATEGIES,
    simulate,
)
from geometry_msgs.msg import Twist
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import LaserScan
from test_live_recognition import RecognizerListener, rclpy_node  # noqa: F401  (fixture)

from lfo_recognizer.alphabets import load_alphabet
from lfo_recognizer.bags import BagWriter
from lfo_recognizer.pfa import PFA
from lfo_recognizer.traces import Trace

TRAIN_WORLDS = (1, 2, 3)
TRAIN_STEPS = 1200
TEST_WORLD = 107              # a held-out room (training rooms: 1-3)
STEPS = 150                    # 15 s at 10 Hz
MEMORY_MODEL = 2
PERIOD = 0.1                   # 10 Hz


def scan_message(ranges: np.ndarray, stamp) -> LaserScan:
    scan = LaserScan()
    scan.header.frame_id = "base_scan"
    scan.header.stamp = stamp
    scan.angle_min, scan.angle_increment = ANGLE_MIN, ANGLE_INCREMENT
    scan.angle_max = ANGLE_MIN + ANGLE_INCREMENT * (len(ranges) - 1)
    scan.range_min, scan.range_max = RANGE_MIN, RANGE_MAX
    scan.scan_time = PERIOD
    scan.ranges = ranges.tolist()
    return scan


def twist_message(v: float, w: float) -> Twist:
    cmd = Twist()
    cmd.linear.x, cmd.angular.z = float(v), float(w)
    return cmd


def write_bag(path, run) -> None:
    """The run as a TurtleBot recording: /scan then the /cmd_vel Twist answering it."""
    t0 = 1_700_000_000 * 10**9
    with BagWriter(path) as bag:
        bag.add_topic("/scan", "sensor_msgs/msg/LaserScan")
        bag.add_topic("/cmd_vel", "geometry_msgs/msg/Twist")
        for t, (ranges, (v, w)) in enumerate(zip(run.ranges, run.commands)):
            ns = t0 + t * 100_000_000
            stamp = Time(sec=ns // 10**9, nanosec=ns % 10**9)
            bag.write_message("/scan", scan_message(ranges, stamp), ns)
            bag.write_message("/cmd_vel", twist_message(v, w), ns + 2_000_000)


@pytest.fixture(scope="module")
def diff_models(tmp_path_factory, ros_env):
    """One Model-2 PFA per strategy, trained by ``train --alphabet diff_drive`` from bags."""
    root = tmp_path_factory.mktemp("turtlebot")
    out = root / "models"
    procs = Processes(ros_env, root)
    for strategy in STRATEGIES:
        bags = []
        for world in TRAIN_WORLDS:
            bag = root / "bags" / f"{strategy}_{world}"
            write_bag(bag, simulate(strategy, world, TRAIN_STEPS, seed=world))
            bags.append(str(bag))
        result = procs.run("lfo_recognizer", "train", *bags, "--label", strategy, "--out",
                           str(out), "--model", str(MEMORY_MODEL), "--alphabet", "diff_drive",
                           "--quiet")
        assert result.returncode == 0, result.stderr
        assert "alphabet diff_drive" in result.stdout, result.stdout
        assert f"{TRAIN_STEPS * len(TRAIN_WORLDS)} steps" in result.stdout, result.stdout
    return out


def offline_risks(models_dir, run) -> dict[str, float]:
    """The joint risk of every model on the run, from the core alone (no ROS)."""
    alphabet = load_alphabet("diff_drive")
    as_sent = [float(np.float32(v)) for v in (ANGLE_MIN, ANGLE_INCREMENT, RANGE_MIN, RANGE_MAX)]
    x = [alphabet.percept(r, *as_sent) for r in run.ranges]      # LaserScan fields are float32
    y = [alphabet.action(v, 0.0, w) for v, w in run.commands]
    trace = Trace(np.array(x), np.array(y), alphabet.n_percepts, alphabet.n_actions)
    return {p.stem.split(".")[0]: PFA.load(p).risk(trace) for p in models_dir.glob("*.json")}


def test_turtlebot_scan_and_twist_recognised_live(processes, diff_models,
                                                  rclpy_node):  # noqa: F811
    node = rclpy_node
    qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
    runs = {s: simulate(s, TEST_WORLD, STEPS, seed=TEST_WORLD) for s in STRATEGIES}
    diff = load_alphabet("diff_drive")
    for s, run in runs.items():                  # each replay turns as well as drives
        assert len({diff.action(v, 0.0, w) for v, w in run.commands}) >= 2, s
    robots = {s: f"/tb_{s.lower()}" for s in STRATEGIES}
    pubs = {s: (node.create_publisher(LaserScan, f"{ns}/scan", qos),
                node.create_publisher(Twist, f"{ns}/cmd_vel", qos)) for s, ns in robots.items()}
    listeners = {s: RecognizerListener(node, ns) for s, ns in robots.items()}
    try:
        recognizers = {s: processes.start("lfo_recognizer", "recognize", ros_args=[
            "-p", f"models:={diff_models}", "-p", "alphabet:=diff_drive",
            "-p", "stamped_cmd_vel:=false", "-p", "log_every:=50", "-r", f"__ns:={ns}"])
            for s, ns in robots.items()}
        for s, listener in listeners.items():
            listener.wait_ready()
            scan_pub, cmd_pub = pubs[s]
            wait_for(lambda a=scan_pub, b=cmd_pub: a.get_subscription_count()
                     and b.get_subscription_count(), what=f"{s}'s recognize to subscribe")
        tick = time.monotonic()
        for t in range(STEPS):                      # 10 Hz: a scan, then the Twist answering it
            stamp = node.get_clock().now().to_msg()
            for s, (scan_pub, cmd_pub) in pubs.items():
                scan_pub.publish(scan_message(runs[s].ranges[t], stamp))
                cmd_pub.publish(twist_message(*runs[s].commands[t]))
            tick += PERIOD
            time.sleep(max(0.0, tick - time.monotonic()))
        for s, listener in listeners.items():
            listener.wait_steps(STEPS, timeout=30)
            log = processes.output(recognizers[s])
            assert listener.final_label() == s, log
            assert "alphabet diff_drive" in log, log
            expected = offline_risks(diff_models, runs[s])
            live = dict(zip(listener.labels, listener.risks[-1]))
            assert sorted(live) == sorted(expected)
            for name, value in expected.items():           # the exact same stream
                assert live[name] == pytest.approx(value, rel=1e-9, abs=1e-12), (s, name)
            margin = sorted(live.values())[1] - live[s]
            assert margin > 0.1, (s, live)                 # not a near tie
        for proc in recognizers.values():
            assert processes.interrupt(proc) == 0
            assert f"paired {STEPS}" in processes.output(proc), processes.output(proc)
    finally:
        for listener in listeners.values():
            listener.close()
        for scan_pub, cmd_pub in pubs.values():
            node.destroy_publisher(scan_pub)
            node.destroy_publisher(cmd_pub)


def test_a_grid_alphabet_cannot_read_the_turtlebot(diff_models):
    """Why the alphabet matters: under the grid rule every forward command is RIGHT, turns in
    place and stops are dropped, so the stream loses most of what tells the drivers apart."""
    alphabet = load_alphabet("grid")
    run = simulate("CRASH", TEST_WORLD, 600, seed=TEST_WORLD)
    actions = []
    for v, w in run.commands:
        try:
            actions.append(alphabet.action(v, 0.0, w))
        except ValueError:
            actions.append(None)
    assert set(actions) <= {3, None} and actions.count(None) > 10        # RIGHT or dropped
    diff = load_alphabet("diff_drive")
    assert {diff.action(v, 0.0, w) for v, w in run.commands} == {1, 3}   # forward, turn_left
