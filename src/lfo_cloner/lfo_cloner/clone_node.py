"""``ros2 run lfo_cloner clone``: a cloned behaviour driving a robot.

A drop-in replacement for ``ros2 run roomba_sim strategy``: it subscribes ``scan``
(sensor_msgs/LaserScan, any number of beams, discretised by the shared observation pipeline)
and answers every scan with one ``cmd_vel`` (geometry_msgs/TwistStamped stamped with the scan's
stamp; plain Twist with ``stamped_cmd_vel:=false``), choosing the action from a trained policy
file (parameter ``model``: an lfo-pfa model file or an lfo-cloner learner file). Uniforms come
from ``numpy.random.default_rng(seed)``, one per answered scan, as in the batch rollouts.
"""

from __future__ import annotations

import numpy as np
import rclpy
from geometry_msgs.msg import Twist, TwistStamped
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import LaserScan

from lfo_cloner.policies import load_policy
from roomba_sim import node_params
from roomba_sim.commands import ACTION_VELOCITIES
from roomba_sim.errors import LfoError
from roomba_sim.node_params import ParameterError, at_least, declare_all, spin
from roomba_sim.sensors import DEFAULT_OBSTACLE_RANGE, ObservationError, discretize_scan

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
#: cmd_vel: a deep writer history so a lagging recorder/recognizer misses no command
PUBLISHED = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
PARAMETERS = {
    "model": ("", "policy file: an lfo-pfa model (train) or an lfo-cloner learner (fit)"),
    "seed": (0, "seed of the policy's uniforms (numpy default_rng)"),
    "greedy": (False, "act by the most probable action instead of sampling"),
    "obstacle_range": (DEFAULT_OBSTACLE_RANGE, "a sector reading at most this (m) is an "
                                               "obstacle"),
    "stamped_cmd_vel": (True, "publish TwistStamped (true) or Twist (false)"),
    "frame_id": ("base_link", "header.frame_id of the TwistStamped"),
}


class CloneNode(Node):
    """Answers each scan with the cloned behaviour's command."""

    def __init__(self):
        super().__init__("clone")
        p = declare_all(self, PARAMETERS)
        if not p["model"]:
            raise ParameterError("parameter 'model' is empty; pass -p model:=FILE (a model file "
                                 "from 'lfo_recognizer train' or a learner from 'lfo_cloner fit')")
        loaded = load_policy(p["model"])
        self.policy = loaded.policy(greedy=p["greedy"])
        self.policy.reset(1)
        self.rng = np.random.default_rng(p["seed"])
        self.obstacle_range = at_least("obstacle_range", p["obstacle_range"], 0.0, strict=True)
        self.stamped = p["stamped_cmd_vel"]
        self.frame_id = p["frame_id"]
        self.last_stamp: tuple[int, int] | None = None
        self.last_command = None
        self.answered = 0
        self.cmd_pub = self.create_publisher(TwistStamped if self.stamped else Twist,
                                             "cmd_vel", PUBLISHED)
        self.scan_sub = self.create_subscription(LaserScan, "scan", self.on_scan, RELIABLE)
        self.get_logger().info(f"cloning with {loaded.name} (Model {loaded.model}) from "
                               f"{p['model']}, seed {p['seed']}")

    def on_scan(self, scan: LaserScan):
        if self.cmd_pub.get_subscription_count() == 0:
            return                       # the simulator re-sends its scan until answered
        key = (scan.header.stamp.sec, scan.header.stamp.nanosec)
        if key == self.last_stamp:       # a re-sent scan: same answer, no new step
            if self.stamped:
                self.cmd_pub.publish(self.last_command)
            return
        try:
            percept = discretize_scan(scan, self.obstacle_range)
        except ObservationError as exc:
            self.get_logger().warning(f"{exc}; scan not answered", throttle_duration_sec=1.0)
            return
        action = int(self.policy.act(np.array([percept]), np.array([self.rng.random()]))[0])
        self.cmd_pub.publish(self.command(action, scan))
        self.answered += 1

    def command(self, action: int, scan: LaserScan):
        vx, vy = ACTION_VELOCITIES[action]
        if self.stamped:
            msg = TwistStamped()
            msg.header.stamp = scan.header.stamp
            msg.header.frame_id = self.frame_id
            twist = msg.twist
        else:
            msg = twist = Twist()
        twist.linear.x, twist.linear.y = vx, vy
        self.last_stamp = (scan.header.stamp.sec, scan.header.stamp.nanosec)
        self.last_command = msg
        return msg


def main(args=None) -> int:
    if not node_params.init("clone", args):
        return 2
    node = None
    try:
        node = CloneNode()
        spin(node)
    except LfoError as exc:
        rclpy.logging.get_logger("clone").error(str(exc))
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
