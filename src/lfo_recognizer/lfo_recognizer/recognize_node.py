"""``ros2 run lfo_recognizer recognize``: live behaviour recognition by minimum risk.

Loads one PFA per behaviour (``models``: a directory of ``*.json`` model files or a
comma-separated list of files, all of one memory model), subscribes ``scan``
(sensor_msgs/LaserScan) and ``cmd_vel`` (geometry_msgs/TwistStamped, or Twist with
``stamped_cmd_vel:=false``), pairs them with :class:`lfo_recognizer.observations.
ObservationPairer` and discretises with ``discretize_scan`` (the very code ``train`` uses on
bags), and for every paired observation updates a :class:`~lfo_recognizer.recognition.
RiskStream` (O(number of PFAs)) and publishes:

* ``~/risk`` (std_msgs/Float64MultiArray): the whole-run risk, one value per PFA;
* ``~/window_risk`` (same type): the risk over the last ``window`` observations (published
  only while something subscribes to it);
* ``~/labels`` (std_msgs/String, reliable + transient_local): the PFA names, comma-separated,
  in the order of the risk arrays;
* ``~/recognized`` (std_msgs/String, reliable + transient_local): the label of the smallest
  whole-run risk, published when it changes (and with every log line).

After ``stale_after`` seconds without messages it warns and starts a new trace (the risks
restart), so steps on both sides of a gap are never joined.
"""

from __future__ import annotations

import time
from pathlib import Path

import rclpy
from geometry_msgs.msg import Twist, TwistStamped
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import LaserScan
from std_msgs.msg import Float64MultiArray, String

from lfo_recognizer.observations import (
    DEFAULT_OBSTACLE_RANGE,
    ObservationError,
    ObservationPairer,
    discretize_scan,
    stamp_to_ns,
    twist_to_action,
)
from lfo_recognizer.pfa import SCORES, ModelFileError, load_models
from lfo_recognizer.recognition import RiskStream
from roomba_sim.errors import LfoError
from roomba_sim.node_params import at_least, choice, declare_all, spin

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
PARAMETERS = {
    "models": ("", "directory of *.json model files, or comma-separated model files"),
    "window": (100, "steps of the sliding-window risk"),
    "log_every": (100, "log a line every this many observations (0 = never)"),
    "score": ("joint", "joint (Eq. 5, P(alpha, pi)) or policy (actions given states)"),
    "obstacle_range": (DEFAULT_OBSTACLE_RANGE, "a sector reading at most this (m) is an "
                                               "obstacle"),
    "stamped_cmd_vel": (True, "true: TwistStamped paired by stamp; false: Twist paired with "
                              "the latest scan"),
    "stale_after": (2.0, "seconds of silence before a warning and a new trace (0 = never)"),
    "qos_depth": (1000, "depth of the reliable scan and cmd_vel subscriptions"),
    "best_effort": (False, "subscribe best effort (for sensor-data publishers)"),
}


def model_paths(spec: str) -> list[Path]:
    """The model files named by the ``models`` parameter."""
    spec = spec.strip()
    if not spec:
        raise ModelFileError("parameter 'models' is empty; give a directory of .json model "
                             "files or a comma-separated list of files (-p models:=DIR)")
    path = Path(spec)
    if "," not in spec and path.is_dir():
        files = sorted(path.glob("*.json"))
        if not files:
            raise ModelFileError(f"model directory {spec!r} holds no .json model files; "
                                 f"train some with 'ros2 run lfo_recognizer train'")
        return files
    return [Path(part.strip()) for part in spec.split(",") if part.strip()]


class RecognizeNode(Node):
    """Streams each PFA's risk for the observed robot."""

    def __init__(self):
        super().__init__("recognize")
        p = declare_all(self, PARAMETERS)
        score = choice("score", p["score"], SCORES)
        window = at_least("window", p["window"], 1)
        self.log_every = at_least("log_every", p["log_every"], 0)
        self.obstacle_range = at_least("obstacle_range", p["obstacle_range"], 0.0, strict=True)
        self.stale_after = at_least("stale_after", p["stale_after"], 0.0)
        depth = at_least("qos_depth", p["qos_depth"], 1)
        self.stamped = p["stamped_cmd_vel"]
        pfas = load_models(model_paths(p["models"]))
        self.stream = RiskStream(pfas, window=window, score=score)
        self.labels = self.stream.labels
        self.pairer = ObservationPairer(stamped=self.stamped)
        self.last_message = time.monotonic()
        self.current: str | None = None
        self.invalid = 0

        self.risk_pub = self.create_publisher(Float64MultiArray, "~/risk", depth)
        self.window_pub = self.create_publisher(Float64MultiArray, "~/window_risk", depth)
        self.labels_pub = self.create_publisher(String, "~/labels", LATCHED)
        self.recognized_pub = self.create_publisher(String, "~/recognized", LATCHED)
        qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.BEST_EFFORT
                         if p["best_effort"] else ReliabilityPolicy.RELIABLE)
        self.scan_sub = self.create_subscription(LaserScan, "scan", self.on_scan, qos)
        self.cmd_sub = self.create_subscription(TwistStamped if self.stamped else Twist,
                                                "cmd_vel", self.on_command, qos)
        if self.stale_after > 0:
            self.timer = self.create_timer(min(self.stale_after / 4, 0.5), self.on_timer)
        self.labels_pub.publish(String(data=",".join(self.labels)))
        self.risk_msg = Float64MultiArray()
        self.window_msg = Float64MultiArray()
        self.get_logger().info(
            f"{len(pfas)} PFAs of memory model {self.stream.model} ({', '.join(self.labels)}), "
            f"score {score}, window {window}, "
            f"{'TwistStamped by stamp' if self.stamped else 'Twist with latest scan'}")

    # ----------------------------------------------------------------- callbacks
    def on_scan(self, scan: LaserScan):
        self.last_message = time.monotonic()
        try:
            percept = discretize_scan(scan, self.obstacle_range)
        except ObservationError as exc:
            self.reject(exc)
            return
        for obs in self.pairer.add_scan(percept, stamp_to_ns(scan.header.stamp)):
            self.observe(obs.percept, obs.action)

    def on_command(self, msg):
        self.last_message = time.monotonic()
        try:
            action = twist_to_action(msg)
        except ObservationError as exc:
            self.reject(exc)
            return
        stamp = stamp_to_ns(msg.header.stamp) if self.stamped else None
        for obs in self.pairer.add_command(action, stamp):
            self.observe(obs.percept, obs.action)

    def on_timer(self):
        if self.stream.steps and time.monotonic() - self.last_message > self.stale_after:
            self.get_logger().warning(
                f"no scan/cmd_vel for {self.stale_after:g} s after {self.stream.steps} "
                f"observations (recognized {self.current}); the next observation starts a "
                f"new trace. Pairing: {self.pairing()}")
            for obs in self.pairer.flush():
                self.observe(obs.percept, obs.action)
            self.pairer.reset()
            self.stream.reset()

    # ------------------------------------------------------------------- helpers
    def observe(self, percept: int, action: int):
        stream = self.stream
        stream.update(percept, action)
        risk = stream.risk
        self.risk_msg.data = risk.tolist()
        self.risk_pub.publish(self.risk_msg)
        if self.window_pub.get_subscription_count():    # a publish costs more than the PFAs
            self.window_msg.data = stream.window_risk.tolist()
            self.window_pub.publish(self.window_msg)
        label = self.labels[int(risk.argmin())]
        logged = self.log_every and stream.steps % self.log_every == 0
        if label != self.current or logged:
            self.current = label
            self.recognized_pub.publish(String(data=label))
        if logged:
            ranked = sorted(zip(risk.tolist(), self.labels))
            self.get_logger().info(
                f"step {stream.steps}: " + " ".join(f"{n}={r:.3f}" for r, n in ranked)
                + f" -> {label} (window: {stream.recognized(windowed=True)})")

    def reject(self, exc: Exception):
        self.invalid += 1
        self.get_logger().warning(f"{exc} ({self.invalid} messages rejected so far)",
                                  throttle_duration_sec=1.0)

    def pairing(self) -> str:
        stats = {k: v for k, v in self.pairer.stats.as_dict().items() if v}
        return ", ".join(f"{k} {v}" for k, v in stats.items()) or "nothing yet"


def main(args=None) -> int:
    rclpy.init(args=args)
    node = None
    try:
        node = RecognizeNode()
        spin(node)
    except LfoError as exc:
        rclpy.logging.get_logger("recognize").error(str(exc))
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            # not the node's logger: its rosout publisher is gone once a signal shut us down
            rclpy.logging.get_logger("recognize.summary").info(
                f"{node.stream.steps} observations, recognized {node.current}; pairing: "
                f"{node.pairing()}")
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
