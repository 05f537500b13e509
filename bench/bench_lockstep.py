"""Lockstep steps/s of ``sim`` <-> ``strategy`` across processes, beside a raw rclpy ping-pong.

Both measurements run in this one invocation on a private ROS_DOMAIN_ID (localhost only):

1. raw: two minimal rclpy processes, "ping" publishes a 4-beam LaserScan, "pong" answers each
   with a TwistStamped carrying its stamp, ping sends the next on receipt (round trips/s);
2. the real nodes: ``install/.../sim`` (lockstep, ``max_steps``) and ``strategy``; the sim
   logs its own steps/s from its first scan to its last step.

Target: sim <-> strategy >= 0.6 x the raw round trips/s, the median over ``--rounds`` (3)
interleaved pairs. Usage: ``python bench/bench_lockstep.py [--steps N] [--rounds 3]``
(after ``make``; takes well under a minute).
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

PING_PONG = r'''
import sys, time
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from geometry_msgs.msg import TwistStamped
from sensor_msgs.msg import LaserScan
role, n = sys.argv[1], int(sys.argv[2])
qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
rclpy.init()
node = Node(role)
if role == "pong":
    pub = node.create_publisher(TwistStamped, "bench_cmd", qos)
    def on_scan(scan):
        msg = TwistStamped()
        msg.header.stamp = scan.header.stamp
        msg.twist.linear.x = 1.0
        pub.publish(msg)
    node.create_subscription(LaserScan, "bench_scan", on_scan, qos)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
else:
    pub = node.create_publisher(LaserScan, "bench_scan", qos)
    state = {"i": 0, "t0": None}
    scan = LaserScan()
    scan.angle_increment = 1.5707963267948966
    scan.range_max = 100.0
    def send():
        scan.header.stamp.nanosec = state["i"]
        scan.ranges = [0.5, 1.5, 2.5, 0.5]
        pub.publish(scan)
    def on_cmd(msg):
        if msg.header.stamp.nanosec != state["i"]:
            return
        state["i"] += 1
        if state["i"] == 1:
            state["t0"] = time.perf_counter()
        if state["i"] > n:
            dt = time.perf_counter() - state["t0"]
            print(f"RESULT {n / dt:.1f}", flush=True)
            raise SystemExit(0)
        send()
    node.create_subscription(TwistStamped, "bench_cmd", on_cmd, qos)
    while pub.get_subscription_count() == 0:
        rclpy.spin_once(node, timeout_sec=0.05)
    deadline = time.monotonic() + 30
    while state["i"] == 0 and time.monotonic() < deadline:   # resend until the pong answers
        send()
        rclpy.spin_once(node, timeout_sec=0.2)
    try:
        rclpy.spin(node)
    except SystemExit:
        pass
    rclpy.try_shutdown()
'''


def exe(package: str, name: str) -> str:
    for path in (ROOT / "install" / package / "lib" / package / name,
                 ROOT / "install" / "lib" / package / name):
        if path.exists():
            return str(path)
    sys.exit(f"bench_lockstep: {name} not built; run `make` first")


def stop(proc: subprocess.Popen) -> None:
    """SIGTERM, then SIGKILL if it has not exited within 20 s (a loaded machine is slow)."""
    proc.terminate()
    try:
        proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=10)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000, help="round trips / steps to time")
    parser.add_argument("--rounds", type=int, default=3,
                        help="raw, lockstep, raw, lockstep, ... this many pairs; the median of "
                             "their ratios is judged (one pair swings 0.4-0.75 here)")
    args = parser.parse_args()
    env = dict(os.environ, ROS_DOMAIN_ID=str(os.getpid() % 100 + 120),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")

    rounds = []
    for _ in range(max(1, args.rounds)):          # raw, lockstep, raw, lockstep, ...
        rounds.append((raw_round_trips(env, args.steps), lockstep_steps(env, args.steps)))
    ratios = [steps / raw for raw, steps in rounds]
    for (raw, steps), ratio in zip(rounds, ratios):
        print(f"raw rclpy ping-pong (LaserScan -> TwistStamped): {raw:8.0f} round trips/s; "
              f"sim <-> strategy lockstep: {steps:8.0f} steps/s; ratio {ratio:.2f}")
    ratio = float(np.median(ratios))
    print(f"ratio, median of {len(ratios)} interleaved pairs: {ratio:.2f} (target >= 0.60) "
          f"{'OK' if ratio >= 0.6 else 'BELOW TARGET'}")
    return 0 if ratio >= 0.6 else 1


def raw_round_trips(env: dict, steps: int) -> float:
    pong = subprocess.Popen([sys.executable, "-c", PING_PONG, "pong", "0"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        out = subprocess.run([sys.executable, "-c", PING_PONG, "ping", str(steps)], env=env,
                             capture_output=True, text=True, timeout=90).stdout
    finally:
        stop(pong)
    result = re.search(r"RESULT ([\d.]+)", out)
    if result is None:
        sys.exit("bench_lockstep: the raw ping-pong did not finish")
    return float(result.group(1))


def lockstep_steps(env: dict, steps: int) -> float:
    strategy = subprocess.Popen([exe("roomba_sim", "strategy"), "--ros-args", "-p",
                                 "strategy:=RND_WALK", "-p", "seed:=1"], env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        sim = subprocess.run([exe("roomba_sim", "sim"), "--ros-args", "-p", "seed:=1", "-p",
                              f"max_steps:={steps}", "-p", "wait_subscribers:=1"],
                             env=env, capture_output=True, text=True, timeout=90)
    finally:
        stop(strategy)
    match = re.search(r"\(([\d.]+) steps/s\)", sim.stdout + sim.stderr)
    if sim.returncode != 0 or not match:
        sys.exit(f"bench_lockstep: sim failed (exit {sim.returncode}): {sim.stderr[-500:]}")
    return float(match.group(1))


if __name__ == "__main__":
    raise SystemExit(main())
