"""The shared shell of every node that drives a robot (``strategy``, ``lfo_cloner clone``).

A driver subscribes ``scan`` (sensor_msgs/LaserScan, any number of beams, discretised with
:func:`roomba_sim.sensors.discretize_scan`) and answers every scan with one ``cmd_vel``
(geometry_msgs/TwistStamped whose ``header.stamp`` is the scan's stamp; plain Twist with
``stamped_cmd_vel:=false``): a unit velocity along the chosen action (REP 103). Subclasses
choose the action (``choose(percept, uniform) -> action``) and may discretise and command
another way (``percept_of(scan)``, ``velocity(action) -> (linear.x, linear.y, angular.z)``;
the clone node does, for its model's alphabet). A driver of the continuous world overrides
``answer(scan) -> (linear.x, linear.y, angular.z)`` instead.

Uniforms come from ``numpy.random.default_rng(seed).random()``, one per answered scan, so a run
reproduces the batch agent (:mod:`roomba_sim.batch`) with the same map, policy and seed. A scan
repeated with the stamp just answered (the lockstep simulator re-sends a scan until it gets its
command) is answered again with the same command in stamped mode, without drawing a new
uniform, and skipped in plain-Twist mode (where a second answer would be taken for the next
step). Scans arriving while ``cmd_vel`` has fewer than ``wait_subscribers`` subscribers
(default 1: the simulator; 2 with a recorder or recogniser that must see every step), or
fewer than ``start_delay`` seconds after they matched, are not answered (the lockstep
simulator re-sends them), so no step is lost to discovery: a writer sees a reader match
before that reader has matched the writer, and commands sent in between never reach it (a
strategy restarted under a running recogniser lost its first 5 commands to this).
"""

from __future__ import annotations

import sys
import time

import numpy as np
from geometry_msgs.msg import Twist, TwistStamped
from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import LaserScan

from roomba_sim.commands import ACTION_VELOCITIES
from roomba_sim.node_params import at_least, declare_all
from roomba_sim.sensors import DEFAULT_OBSTACLE_RANGE, ObservationError, discretize_scan

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
#: cmd_vel: a deep writer history so a lagging recorder/recognizer misses no command
PUBLISHED = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
DRIVER_PARAMETERS = {
    "seed": (0, "seed of the uniforms (numpy default_rng), one per answered scan"),
    "obstacle_range": (DEFAULT_OBSTACLE_RANGE, "a sector reading at most this (m) is an "
                                               "obstacle"),
    "stamped_cmd_vel": (True, "publish TwistStamped (true) or Twist (false)"),
    "frame_id": ("base_link", "header.frame_id of the TwistStamped"),
    "wait_subscribers": (1, "answer scans only once cmd_vel has this many subscribers"),
    "start_delay": (0.5, "with wait_subscribers: answer this many seconds after they "
                         "matched, so the readers' side of discovery completes too"),
    "ack_timeout": (5.0, "on shutdown: wait up to this many seconds until every reliable "
                         "subscriber has acknowledged every command"),
}


def driver_parameters(parameters: dict) -> dict:
    """The whole parameter spec of a driver: its own ``parameters``, then the shared ones."""
    return {**parameters, **DRIVER_PARAMETERS}


class DriverNode(Node):
    """Answers each scan with one command; subclasses implement :meth:`choose`."""

    def __init__(self, name: str, parameters: dict):
        super().__init__(name)
        self.params = p = declare_all(self, driver_parameters(parameters))
        self.rng = np.random.default_rng(at_least("seed", p["seed"], 0))
        self.ack_timeout = at_least("ack_timeout", p["ack_timeout"], 0.0)
        self.obstacle_range = at_least("obstacle_range", p["obstacle_range"], 0.0, strict=True)
        self.stamped = p["stamped_cmd_vel"]
        self.frame_id = p["frame_id"]
        self.wait_subscribers = at_least("wait_subscribers", p["wait_subscribers"], 0)
        self.start_delay = at_least("start_delay", p["start_delay"], 0.0)
        self.ready_since: float | None = None
        self.last_stamp: tuple[int, int] | None = None
        self.last_command = None
        self.answered = self.repeated = self.unanswered = 0
        # the matched event starts the start_delay clock when the readers match, not at the
        # first scan (which would then go unanswered and be re-sent by the lockstep sim)
        self.cmd_pub = self.create_publisher(
            TwistStamped if self.stamped else Twist, "cmd_vel", PUBLISHED,
            event_callbacks=PublisherEventCallbacks(matched=self.on_matched))
        self.scan_sub = self.create_subscription(LaserScan, "scan", self.on_scan, RELIABLE)

    def wait_for_readers(self) -> None:
        """Before the writer goes: wait (at most ``ack_timeout`` s) until every matched
        reliable reader acknowledged every command; warn if it timed out."""
        try:
            acked = self.cmd_pub.wait_for_all_acked(
                Duration(nanoseconds=int(self.ack_timeout * 1e9)))
        except Exception:       # noqa: BLE001  (the context may already be shut down)
            return
        if not acked:
            print(f"[{self.get_logger().name}]: {self.cmd_pub.topic_name}: not every "
                  f"subscriber acknowledged every command within ack_timeout "
                  f"{self.ack_timeout:g} s", file=sys.stderr, flush=True)

    def choose(self, percept: int, uniform: float) -> int:
        """The action answering ``percept``; ``uniform`` is this step's random number."""
        raise NotImplementedError

    def on_matched(self, info) -> None:
        if info.current_count < self.wait_subscribers:
            self.ready_since = None
        elif self.ready_since is None:
            self.ready_since = time.monotonic()

    def subscribers_ready(self) -> bool:
        """``wait_subscribers`` matched, ``start_delay`` ago (as the sim's start)."""
        if self.cmd_pub.get_subscription_count() < self.wait_subscribers:
            self.ready_since = None
            return False
        if self.wait_subscribers == 0 or self.start_delay == 0:
            return True
        now = time.monotonic()
        if self.ready_since is None:
            self.ready_since = now
        return now - self.ready_since >= self.start_delay

    def on_scan(self, scan: LaserScan):
        if not self.subscribers_ready():
            self.unanswered += 1
            return
        key = (scan.header.stamp.sec, scan.header.stamp.nanosec)
        if key == self.last_stamp:
            self.repeated += 1
            if self.stamped:
                self.cmd_pub.publish(self.last_command)
            return
        try:
            velocity = self.answer(scan)
        except ObservationError as exc:
            self.get_logger().warning(f"{exc}; scan not answered", throttle_duration_sec=1.0)
            return
        msg = self.command(velocity, scan)
        self.cmd_pub.publish(msg)
        self.last_stamp, self.last_command = key, msg
        self.answered += 1

    def answer(self, scan: LaserScan) -> tuple[float, float, float]:
        """(linear.x, linear.y, angular.z) answering ``scan``: the velocity of the action chosen
        for its percept. Raises ObservationError for a scan that cannot be discretised (then
        no uniform is drawn)."""
        return self.velocity(self.choose(self.percept_of(scan), self.rng.random()))

    def percept_of(self, scan: LaserScan) -> int:
        """The percept of a scan (the grid's 4 obstacle bits)."""
        return discretize_scan(scan, self.obstacle_range)

    def velocity(self, action: int) -> tuple[float, float, float]:
        """(linear.x, linear.y, angular.z) of ``action`` (a unit grid move)."""
        vx, vy = ACTION_VELOCITIES[action]
        return vx, vy, 0.0

    def command(self, velocity: tuple[float, float, float], scan: LaserScan):
        """The cmd_vel message of ``velocity``, stamped with ``scan``'s stamp when stamped."""
        vx, vy, wz = velocity
        if self.stamped:
            msg = TwistStamped()
            msg.header.stamp = scan.header.stamp
            msg.header.frame_id = self.frame_id
            twist = msg.twist
        else:
            msg = twist = Twist()
        twist.linear.x, twist.linear.y, twist.angular.z = vx, vy, wz
        return msg
