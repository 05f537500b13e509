"""``recognize``'s highest sustained observation rate with zero loss, beside a raw rclpy
subscriber's ceiling in the same run, and the latency from ``cmd_vel`` publish to ``~/risk``.

This process publishes rounds of N (LaserScan, TwistStamped) pairs with equal stamps at a
fixed rate (reliable, depth 1000), with a pause between rounds. The receiver, a separate
process, is first a raw rclpy subscriber to both topics (reliable, depth 1000, the same
SingleThreadedExecutor ``rclpy.spin``) that only counts, then ``install/.../recognize``
(6 Model-1 PFAs); each reports per round how many pairs it got (recognize: its observations,
logged when the pause exceeds ``stale_after``). The highest rate at which every pair of a
round arrived (and, for recognize, was paired and scored; a lossy round is retried once)
is the sustained rate; the ratio
is recognize / raw (target >= 0.8). Latency: at 200 pairs/s this process also subscribes
``recognize/risk`` and times cmd_vel publish -> risk receipt (an upper bound of the
publish -> publish latency: it includes one more DDS hop). Usage:
``python bench/bench_recognize.py [--pairs N]`` (after ``make``; under a minute).
"""

from __future__ import annotations

import argparse
import math
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RATES = (500, 1000, 1500, 2000, 2500, 3000, 3500, 4000, 5000, 6000, 8000)
GAP = 0.6            # s between rounds; the receivers close a round after 0.3 s of silence

RAW_RECEIVER = r'''
import time
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from geometry_msgs.msg import TwistStamped
from sensor_msgs.msg import LaserScan
qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
rclpy.init()
node = Node("raw_receiver")
count = {"scan": 0, "cmd": 0, "last": time.monotonic()}
def on(kind):
    def cb(msg):
        count[kind] += 1
        count["last"] = time.monotonic()
    return cb
node.create_subscription(LaserScan, "scan", on("scan"), qos)
node.create_subscription(TwistStamped, "cmd_vel", on("cmd"), qos)
def check():
    if (count["scan"] or count["cmd"]) and time.monotonic() - count["last"] > 0.3:
        print(f"ROUND {min(count['scan'], count['cmd'])}", flush=True)
        count["scan"] = count["cmd"] = 0
node.create_timer(0.05, check)
try:
    rclpy.spin(node)
except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
    pass
rclpy.try_shutdown()
'''


def exe(package: str, name: str) -> str:
    for path in (ROOT / "install" / package / "lib" / package / name,
                 ROOT / "install" / "lib" / package / name):
        if path.exists():
            return str(path)
    sys.exit(f"bench_recognize: {name} not built; run `make` first")


class Bench:
    def __init__(self):
        import rclpy
        from geometry_msgs.msg import TwistStamped
        from rclpy.node import Node
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import LaserScan

        rclpy.init()
        self.rclpy = rclpy
        self.node = Node("bench_recognize")
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.scan_pub = self.node.create_publisher(LaserScan, "scan", qos)
        self.cmd_pub = self.node.create_publisher(TwistStamped, "cmd_vel", qos)
        self.scan = LaserScan()
        self.scan.angle_increment = math.pi / 2
        self.scan.angle_max = 3 * math.pi / 2
        self.scan.range_max = 100.0
        self.cmd = TwistStamped()
        self.stamp_ns = time.time_ns()
        self.pattern = [([0.5, 1.5, 2.5, 3.5], 1.0, 0.0), ([1.5, 0.5, 4.5, 1.5], 0.0, -1.0),
                        ([2.5, 3.5, 0.5, 0.5], -1.0, 0.0), ([0.5, 0.5, 1.5, 2.5], 0.0, 1.0)]

    def publish_pair(self, i: int) -> float:
        self.stamp_ns += 1000
        sec, nsec = divmod(self.stamp_ns, 1_000_000_000)
        ranges, vx, vy = self.pattern[i % 4 if i % 7 else (i // 7) % 4]
        self.scan.header.stamp.sec = self.cmd.header.stamp.sec = sec
        self.scan.header.stamp.nanosec = self.cmd.header.stamp.nanosec = nsec
        self.scan.ranges = ranges
        self.cmd.twist.linear.x, self.cmd.twist.linear.y = vx, vy
        self.scan_pub.publish(self.scan)
        t = time.perf_counter()
        self.cmd_pub.publish(self.cmd)
        return t

    def round(self, rate: float, pairs: int, spin=None) -> tuple[float, list[float]]:
        """Publish ``pairs`` pairs at ``rate``; return the achieved rate and publish times."""
        times = []
        t0 = time.perf_counter()
        for i in range(pairs):
            target = t0 + i / rate
            while time.perf_counter() < target:
                if spin:
                    spin()
            times.append(self.publish_pair(i))
        achieved = pairs / max(time.perf_counter() - t0, 1e-9) if pairs > 1 else rate
        return achieved, times

    def wait_matched(self, timeout=20.0):
        deadline = time.monotonic() + timeout
        while not (self.scan_pub.get_subscription_count() and
                   self.cmd_pub.get_subscription_count()):
            if time.monotonic() > deadline:
                sys.exit("bench_recognize: the receiver never subscribed")
            time.sleep(0.02)
        time.sleep(0.3)          # let the matching settle on the receiver's side too


def read_rounds(log_path: Path, pattern: str, expected: int, timeout: float = 10.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        found = [int(m) for m in re.findall(pattern, log_path.read_text())]
        if len(found) >= expected:
            return found
        time.sleep(0.05)
    return [int(m) for m in re.findall(pattern, log_path.read_text())]


def sweep(bench: Bench, cmd: list[str], env, pattern: str, pairs: int, label: str):
    log = Path(tempfile.mkstemp(prefix="bench_recognize_", suffix=".log")[1])
    with open(log, "w") as out:
        proc = subprocess.Popen(cmd, env=env, stdout=out, stderr=subprocess.STDOUT,
                                start_new_session=True)
    try:
        bench.wait_matched()
        best, results = 0.0, []
        k = 0
        for rate in RATES:
            for _attempt in range(2):           # a loss is retried once (machine noise)
                achieved, _ = bench.round(rate, pairs)
                time.sleep(GAP)
                got = read_rounds(log, pattern, k + 1)
                n = got[k] if len(got) > k else 0
                k = max(k + 1, len(got))
                results.append((rate, achieved, n))
                print(f"  {label:9s} offered {rate:5d} pairs/s (achieved {achieved:6.0f}): "
                      f"{n}/{pairs} {'ok' if n == pairs else 'LOSS'}", flush=True)
                if n == pairs:
                    break
            if n == pairs:
                best = max(best, achieved)
            else:
                break
        return best, proc, log
    except BaseException:
        proc.terminate()
        raise


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=3000, help="pairs per round (3000)")
    args = parser.parse_args()
    domain = str(os.getpid() % 100 + 20)
    os.environ.update(ROS_DOMAIN_ID=domain, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env = dict(os.environ, PYTHONUNBUFFERED="1")

    models = Path(tempfile.mkdtemp(prefix="bench_models_"))
    from lfo_recognizer.pfa import PFA
    from lfo_recognizer.recognition import training_traces
    for name, traces in training_traces().items():
        PFA(model=1, label=name).fit(traces).save(models / f"{name}.json")

    bench = Bench()
    print(f"rounds of {args.pairs} (LaserScan, TwistStamped) pairs, rates {RATES[0]}.."
          f"{RATES[-1]} pairs/s, stop at the first loss", flush=True)
    raw_best, raw_proc, _ = sweep(bench, [sys.executable, "-c", RAW_RECEIVER], env,
                                  r"ROUND (\d+)", args.pairs, "raw")
    raw_proc.terminate()
    raw_proc.wait(timeout=10)
    rec_cmd = [exe("lfo_recognizer", "recognize"), "--ros-args", "-p", f"models:={models}",
               "-p", "score:=policy", "-p", "log_every:=0", "-p", "stale_after:=0.3"]
    rec_best, rec_proc, rec_log = sweep(bench, rec_cmd, env,
                                        r"no scan/cmd_vel for 0.3 s after (\d+) observations",
                                        args.pairs, "recognize")

    # latency at a moderate rate: cmd_vel publish -> ~/risk receipt in this process
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray
    arrivals: list[float] = []
    sub = bench.node.create_subscription(
        Float64MultiArray, "recognize/risk", lambda m: arrivals.append(time.perf_counter()),
        QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE))
    deadline = time.monotonic() + 10
    while sub.get_publisher_count() == 0 and time.monotonic() < deadline:
        time.sleep(0.02)
    time.sleep(0.3)

    def spin():
        bench.rclpy.spin_once(bench.node, timeout_sec=0)
    n_lat = 1000
    _, published = bench.round(200, n_lat, spin=spin)
    end = time.monotonic() + 3
    while len(arrivals) < n_lat and time.monotonic() < end:
        bench.rclpy.spin_once(bench.node, timeout_sec=0.01)
    latencies = sorted((a - p) * 1e3 for a, p in zip(arrivals, published))
    rec_proc.send_signal(2)
    rec_proc.wait(timeout=10)
    bench.node.destroy_node()
    bench.rclpy.try_shutdown()

    ratio = rec_best / raw_best if raw_best else float("nan")
    print(f"raw rclpy subscriber ceiling: {raw_best:8.0f} pairs/s with zero loss")
    print(f"recognize sustained:          {rec_best:8.0f} observations/s with zero loss")
    print(f"ratio: {ratio:.2f} (target >= 0.80) {'OK' if ratio >= 0.8 else 'BELOW TARGET'}")
    if latencies:
        p50 = latencies[len(latencies) // 2]
        p99 = latencies[min(len(latencies) - 1, int(len(latencies) * 0.99))]
        print(f"latency cmd_vel publish -> ~/risk received (200 pairs/s, {len(latencies)} "
              f"samples): p50 {p50:.2f} ms, p99 {p99:.2f} ms")
    print(f"(recognize log: {rec_log})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
