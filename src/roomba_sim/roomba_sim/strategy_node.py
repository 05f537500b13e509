"""``ros2 run roomba_sim strategy``: one of the six strategies of §3.2 driving a robot.

Subscribes ``scan`` (sensor_msgs/LaserScan, any number of beams: discretised with
:func:`roomba_sim.sensors.discretize_scan`) and answers every scan with one ``cmd_vel``
(geometry_msgs/TwistStamped whose ``header.stamp`` is the scan's stamp; plain Twist with
``stamped_cmd_vel:=false``): a unit velocity along the chosen action (REP 103).

Uniforms come from ``numpy.random.default_rng(seed).random()``, one per answered scan, so a
run reproduces the :mod:`roomba_sim.batch` agent with the same map, strategy and seed. A scan
repeated with the stamp just answered (the lockstep simulator re-sends a scan until it gets
its command) is answered again with the same command in stamped mode, without drawing a new
uniform, and skipped in plain-Twist mode (where a second answer would be taken for the next
step). Scans arriving while ``cmd_vel`` has fewer than ``wait_subscribers`` subscribers
(default 1: the simulator; 2 with a recorder or recogniser that must see every step) are not
answered (the lockstep simulator re-sends them), so no step is lost to discovery.
"""

from __future__ import annotations

import numpy as np
import rclpy
from geometry_msgs.msg import Twist, TwistStamped
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import LaserScan

from roomba_sim import node_params
from roomba_sim.commands import ACTION_VELOCITIES
from roomba_sim.errors import LfoError
from roomba_sim.node_params import at_least, declare_all, spin
from roomba_sim.sensors import DEFAULT_OBSTACLE_RANGE, ObservationError, discretize_scan
from roomba_sim.strategies import make_strategy

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
#: cmd_vel: a deep writer history so a lagging recorder/recognizer misses no command
PUBLISHED = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
PARAMETERS = {
    "strategy": ("RND_WALK", "one of WALK, RND_WALK, CRASH, RND_CRASH, ZIGZAG, RND_ZIGZAG"),
    "seed": (0, "seed of the strategy's uniforms (numpy default_rng)"),
    "obstacle_range": (DEFAULT_OBSTACLE_RANGE, "a sector reading at most this (m) is an "
                                               "obstacle"),
    "stamped_cmd_vel": (True, "publish TwistStamped (true) or Twist (false)"),
    "frame_id": ("base_link", "header.frame_id of the TwistStamped"),
    "wait_subscribers": (1, "answer scans only once cmd_vel has this many subscribers"),
}


class StrategyNode(Node):
    """Answers each scan with the strategy's command."""

    def __init__(self):
        super().__init__("strategy")
        p = declare_all(self, PARAMETERS)
        self.strategy = make_strategy(p["strategy"])
        self.strategy.reset(1)
        self.rng = np.random.default_rng(p["seed"])
        self.obstacle_range = at_least("obstacle_range", p["obstacle_range"], 0.0, strict=True)
        self.stamped = p["stamped_cmd_vel"]
        self.frame_id = p["frame_id"]
        self.wait_subscribers = at_least("wait_subscribers", p["wait_subscribers"], 0)
        self.last_stamp: tuple[int, int] | None = None
        self.last_command = None
        self.answered = self.repeated = self.unanswered = 0
        self.cmd_pub = self.create_publisher(TwistStamped if self.stamped else Twist,
                                             "cmd_vel", PUBLISHED)
        self.scan_sub = self.create_subscription(LaserScan, "scan", self.on_scan, RELIABLE)
        self.get_logger().info(f"strategy {self.strategy.name}, seed {p['seed']}")

    def on_scan(self, scan: LaserScan):
        if self.cmd_pub.get_subscription_count() < self.wait_subscribers:
            self.unanswered += 1
            return
        key = (scan.header.stamp.sec, scan.header.stamp.nanosec)
        if key == self.last_stamp:
            self.repeated += 1
            if self.stamped:
                self.cmd_pub.publish(self.last_command)
            return
        try:
            percept = discretize_scan(scan, self.obstacle_range)
        except ObservationError as exc:
            self.get_logger().warning(f"{exc}; scan not answered", throttle_duration_sec=1.0)
            return
        uniform = self.rng.random()
        action = int(self.strategy.act(np.array([percept]), np.array([uniform]))[0])
        vx, vy = ACTION_VELOCITIES[action]
        if self.stamped:
            msg = TwistStamped()
            msg.header.stamp = scan.header.stamp
            msg.header.frame_id = self.frame_id
            twist = msg.twist
        else:
            msg = twist = Twist()
        twist.linear.x, twist.linear.y = vx, vy
        self.cmd_pub.publish(msg)
        self.last_stamp, self.last_command = key, msg
        self.answered += 1


def main(args=None) -> int:
    if not node_params.init("strategy", args):
        return 2
    node = None
    try:
        node = StrategyNode()
        spin(node)
    except LfoError as exc:
        rclpy.logging.get_logger("strategy").error(str(exc))
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
