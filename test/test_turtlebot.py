"""A TurtleBot-style robot (issue 9, part 6): a 360-beam LaserScan and an unstamped Twist
(``linear.x``, ``angular.z``) at 10 Hz, recognised live with the ``diff_drive`` alphabet.

Training data: a differential-drive run of every strategy in three seeded rooms
(:mod:`diff_drive_world`: a 0.2 m-radius robot, a 360° lidar cast against walls and boxes,
scripted WALL / CRASH / WANDER drivers), written as rosbag2 MCAP bags with ``scan``
(LaserScan) and ``cmd_vel`` (plain Twist) as a TurtleBot recording would hold them, and
trained with ``train --alphabet diff_drive`` (the real record -> train pipeline: context
models and PFAs). Then a test node replays a held-out room's run of each strategy at 10 Hz,
three robots at once, to ``recognize -p alphabet:=diff_drive -p stamped_cmd_vel:=false
-p method:=pfa -p model:=2`` (one process watching the three robots), which must name every
robot's strategy, with exactly the risks the core computes offline for the same stream (one
pipeline).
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
from std_msgs.msg import Float64MultiArray, String
from test_live_recognition import LATCHED, rclpy_node  # noqa: F401  (fixture)

from lfo_recognizer.alphabets import load_alphabet
from lfo_recognizer.bags import BagWriter
from lfo_recognizer.pfa import PFA
from lfo_recognizer.run_grams import RunGramClassifier, RunGramStream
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
    """Per strategy a Model-2 PFA (``method:=pfa``, what this test checks exactly) and a context
    model, trained by ``train --alphabet diff_drive`` from bags."""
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
    # one run n-gram classifier of the three drivers (method:=run_grams), from the same bags
    behaviours = [arg for s in STRATEGIES for arg in
                  ("--behaviour", s, *(str(root / "bags" / f"{s}_{w}") for w in TRAIN_WORLDS))]
    result = procs.run("lfo_recognizer", "train_classifier", *behaviours, "--out",
                       str(out / "drivers.run_grams.json"), "--alphabet", "diff_drive", "--quiet")
    assert result.returncode == 0, result.stderr
    assert f"{', '.join(sorted(STRATEGIES))}" in result.stdout, result.stdout
    return out


def offline_risks(models_dir, run) -> dict[str, dict[str, float]]:
    """Per method, the risk of every model on the run, from the core alone (no ROS)."""
    alphabet = load_alphabet("diff_drive")
    as_sent = [float(np.float32(v)) for v in (ANGLE_MIN, ANGLE_INCREMENT, RANGE_MIN, RANGE_MAX)]
    x = [alphabet.percept(r, *as_sent) for r in run.ranges]      # LaserScan fields are float32
    y = [alphabet.action(v, 0.0, w) for v, w in run.commands]
    trace = Trace(np.array(x), np.array(y), alphabet.n_percepts, alphabet.n_actions)
    classifier = RunGramClassifier.load(models_dir / "drivers.run_grams.json")
    stream = RunGramStream(classifier)
    for percept, action in zip(x, y):
        stream.update(percept, action)
    return {"pfa": {p.stem.split(".")[0]: PFA.load(p).risk(trace)
                    for p in models_dir.glob(f"*.model{MEMORY_MODEL}.json")},
            "run_grams": dict(zip(stream.labels, stream.risk.tolist()))}


class Listener:
    """What one robot's recogniser publishes under ``base`` (e.g. /tb_wall/recognize)."""

    def __init__(self, node, base: str):
        deep = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
        self.node, self.risks, self.labels, self.recognized = node, [], [], None
        self.subs = [
            node.create_subscription(Float64MultiArray, f"{base}/risk",
                                     lambda m: self.risks.append(list(m.data)), deep),
            node.create_subscription(String, f"{base}/labels",
                                     lambda m: setattr(self, "labels", m.data.split(",")),
                                     LATCHED),
            node.create_subscription(String, f"{base}/recognized",
                                     lambda m: setattr(self, "recognized", m.data), LATCHED)]

    def final(self) -> tuple[str, dict[str, float]]:
        """(~/recognized once it agrees with the argmin of the last ~/risk, that risk)."""
        wait_for(lambda: len(self.risks) >= STEPS and self.recognized
                 == self.labels[int(np.argmin(self.risks[-1]))], timeout=30,
                 what=f"{STEPS} risks and ~/recognized (got {len(self.risks)})")
        return self.recognized, dict(zip(self.labels, self.risks[-1]))

    def close(self):
        for sub in self.subs:
            self.node.destroy_subscription(sub)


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
    # one recognize per method, each watching the three robots (outputs NS/<node name>/...).
    # Only the PFA: the context model's default contexts (chosen on the grid) tell WANDER
    # from WALL on this stream in 7 of 20 held-out rooms after 150 steps (PFA: 20 of 20).
    # And the run n-gram classifier: its risk is -log2 P(driver | the runs completed so far).
    methods = {"pfa": ["-p", "method:=pfa", "-p", f"model:={MEMORY_MODEL}"],
               "run_grams": ["-p", "method:=run_grams", "-r", "__node:=recognize_grams"]}
    node_names = {"pfa": "recognize", "run_grams": "recognize_grams"}
    listeners = {(m, s): Listener(node, f"{ns}/{node_names[m]}")
                 for m in methods for s, ns in robots.items()}
    try:
        recognizers = {m: processes.start("lfo_recognizer", "recognize", ros_args=[
            "-p", f"models:={diff_models}", "-p", "alphabet:=diff_drive",
            "-p", "stamped_cmd_vel:=false", "-p", "log_every:=50",
            "-p", f"robots:=[{', '.join(robots.values())}]", *extra])
            for m, extra in methods.items()}
        for key, listener in listeners.items():
            wait_for(lambda li=listener: li.labels and li.subs[0].get_publisher_count(),
                     what=f"recognize's outputs for {key}")
        for s, (scan_pub, cmd_pub) in pubs.items():
            wait_for(lambda a=scan_pub, b=cmd_pub: a.get_subscription_count() >= len(methods)
                     and b.get_subscription_count() >= len(methods),
                     what=f"the recognizers on {s}")
        tick = time.monotonic()
        for t in range(STEPS):                      # 10 Hz: a scan, then the Twist answering it
            stamp = node.get_clock().now().to_msg()
            for s, (scan_pub, cmd_pub) in pubs.items():
                scan_pub.publish(scan_message(runs[s].ranges[t], stamp))
                cmd_pub.publish(twist_message(*runs[s].commands[t]))
            tick += PERIOD
            time.sleep(max(0.0, tick - time.monotonic()))
        for (method, s), listener in listeners.items():
            log = processes.output(recognizers[method])
            label, live = listener.final()
            assert label == s, (method, log)
            assert "alphabet diff_drive" in log, log
            expected = offline_risks(diff_models, runs[s])[method]
            assert sorted(live) == sorted(expected)
            for name, value in expected.items():           # the exact same stream
                assert live[name] == pytest.approx(value, rel=1e-9, abs=1e-12), (method, s)
            # not a near tie: the runner-up's log-likelihood is > 3 nats (20:1) lower; the
            # classifier's posterior is > 2:1 (its 150 steps are a few runs)
            margin = (sorted(live.values())[1] - live[s]) * (STEPS if method == "pfa" else 1)
            assert margin > (3.0 if method == "pfa" else 1.0), (method, s, live)
        for proc in recognizers.values():
            assert processes.interrupt(proc) == 0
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


def test_clone_drives_a_turtlebot(processes, diff_models, rclpy_node):  # noqa: F811
    """``clone`` with a diff_drive model answers each 360-beam scan with the (v, ω) of the
    action the same policy draws offline with the same seed."""
    from lfo_cloner.policies import load_policy
    node = rclpy_node
    qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
    model = diff_models / f"WALL.model{MEMORY_MODEL}.json"
    run = simulate("WALL", TEST_WORLD, 40, seed=TEST_WORLD)
    scan_pub = node.create_publisher(LaserScan, "/tb_clone/scan", qos)
    commands: list[Twist] = []
    sub = node.create_subscription(Twist, "/tb_clone/cmd_vel", commands.append, qos)
    try:
        clone = processes.start("lfo_cloner", "clone", ros_args=[
            "-p", f"model:={model}", "-p", "alphabet:=diff_drive", "-p", "stamped_cmd_vel:=false",
            "-p", "seed:=3", "-p", "start_delay:=0", "-r", "__ns:=/tb_clone"])
        wait_for(lambda: scan_pub.get_subscription_count() and sub.get_publisher_count(),
                 what="clone to match scan and cmd_vel")
        # What this process sees matched, the clone may not yet: its scan reader may match our
        # writer later, and its cmd_vel writer our reader (then it leaves the scan unanswered).
        # So a scan is re-sent, same stamp, until answered, as the lockstep sim does; the clone
        # answers one stamp once (plain Twist), so every scan gets exactly one command.
        for t, ranges in enumerate(run.ranges):
            scan = scan_message(ranges, node.get_clock().now().to_msg())
            sent = [-1.0]

            def answered(n=t + 1, scan=scan, sent=sent):
                if len(commands) >= n:
                    return True
                if time.monotonic() - sent[0] > 0.5:
                    scan_pub.publish(scan)
                    sent[0] = time.monotonic()
                return False
            wait_for(answered, timeout=10, interval=0.002, what=f"the clone's command {t + 1}")
        alphabet = load_alphabet("diff_drive")
        as_sent = [float(np.float32(v)) for v in (ANGLE_MIN, ANGLE_INCREMENT, RANGE_MIN,
                                                  RANGE_MAX)]
        policy = load_policy(model).policy()
        policy.reset(1)
        rng = np.random.default_rng(3)
        expected = [alphabet.command(int(policy.act(
            np.array([alphabet.percept(r, *as_sent)]), np.array([rng.random()]))[0]))
            for r in run.ranges]
        got = [(c.linear.x, c.linear.y, c.angular.z) for c in commands]
        assert got == expected
        assert len({alphabet.action(*c) for c in got}) >= 2          # not one constant command
        assert processes.interrupt(clone) == 0
    finally:
        node.destroy_subscription(sub)
        node.destroy_publisher(scan_pub)
