"""``ros2 run roomba_sim sim``: the grid world (or, with ``world:=diff_drive``, the continuous
differential-drive world of :mod:`roomba_sim.diff_drive`, run by IR-SIM) as a ROS 2 node.

``world:=diff_drive``: ``scan`` has 360 beams, 1° apart from -π (REP 117: ``+inf`` = no return
within 8 m), ``odom`` the continuous pose, ``map`` a 0.1 m OccupancyGrid of the 30 × 20 m
room and its walls (origin (-0.2, -0.2)), ``cmd_vel`` is read as (``linear.x``,
``angular.z``) and a lockstep command drives one 0.1 s step; ``seed``/``obstacles`` pick the
room, ``start`` the robot's pose in it (``random``: seeded, 1 m clear); ``backend:=numpy``
runs the vectorised engine instead of IR-SIM (the same runs, faster); no ``obstacles`` topic.
Collisions (the step's translation undone) are counted and logged.

Publishes ``scan`` (sensor_msgs/LaserScan: 4 beams at 0, π/2, π, 3π/2 = right, up, left,
down), ``obstacles`` (std_msgs/UInt8, the 4 bits of :mod:`roomba_sim.world`), ``odom``
(nav_msgs/Odometry, the grid pose) and ``map`` (nav_msgs/OccupancyGrid, latched); subscribes
``cmd_vel`` (geometry_msgs/TwistStamped, or Twist with ``stamped_cmd_vel:=false``).

Frames (REP 103): frame ``map``, x = column, y = 39 - row (so +x is east/right, +y north/up,
cell centres at integer metres, the OccupancyGrid origin at (-0.5, -0.5)); the robot never
turns, its ``base_link`` (and the scan) stays aligned with ``map``.

Modes: ``lockstep`` (default) publishes one scan and waits for the command answering it (in
stamped mode: the TwistStamped whose stamp equals the scan's; other commands are counted as
stale and ignored), then steps and publishes the next scan. Until a command arrives the
current scan is republished (same stamp, so the answer is the same) every
``republish_period`` s, which also recovers from a command lost before discovery. ``rate``
steps at ``rate_hz`` holding the last command. Every new scan has a new, strictly increasing
stamp from the node clock. ``max_steps`` (0 = unlimited) ends the node cleanly (exit code 0),
once every scan subscriber acknowledged every scan (at most ``ACK_TIMEOUT`` s).

Stepping ahead (``speculate``, lockstep with IR-SIM): once a scan is out, and the last two
commands were the same, the sim takes the next step with that command while the strategy
answers (:meth:`roomba_sim.sim_worlds.DiffDriveSimWorld.speculate`). An answer that differs
undoes it and takes its own step. Either way each step is the one the answer asks for, so a
run is the same with or without it; the IR-SIM step, about half of a lockstep step, overlaps
the DDS round trip instead of following it.
"""

from __future__ import annotations

import math
import time
from array import array

from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import OccupancyGrid, Odometry
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from sensor_msgs.msg import LaserScan
from std_msgs.msg import UInt8

from roomba_sim.diff_drive import DEFAULT_OBSTACLES as DD_OBSTACLES
from roomba_sim.node_params import ParameterError, at_least, choice, declare_all, run_node
from roomba_sim.sensors import ObservationError
from roomba_sim.sim_worlds import WORLDS, DiffDriveSimWorld, GridSimWorld
from roomba_sim.world import DEFAULT_OBSTACLES

MODES = ("lockstep", "rate")
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
#: scan / obstacles / odom: a deep writer history, so a subscriber that lags (a recorder
#: with several sessions on the machine) is sent every message instead of losing the
#: ones the writer overwrote (reliable keep-last drops the oldest unacknowledged sample).
PUBLISHED = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)

PARAMETERS = {
    "world": ("grid", "grid (the paper's 40x60 grid) or diff_drive (continuous, IR-SIM)"),
    "backend": ("irsim", "diff_drive: irsim, or numpy (the experiments' vectorised engine)"),
    "map": ("random", "training-map name, 'random' or the path of a map file"),
    "seed": (0, "seed of the random map"),
    "obstacles": (-1, "obstacles of a random map (-1: the world's default, "
                      f"{DEFAULT_OBSTACLES} cells or {DD_OBSTACLES} rectangles)"),
    "start": ("", "diff_drive: the start pose: '' (1, 19, east), 'random' (seeded by seed, "
                  "1 m clear of obstacles) or 'X,Y,YAW' (m, m, rad)"),
    "mode": ("lockstep", "lockstep: one step per command; rate: steps at rate_hz"),
    "rate_hz": (10.0, "steps per second in rate mode"),
    "max_steps": (0, "stop after this many steps (0 = unlimited)"),
    "stamped_cmd_vel": (True, "cmd_vel is TwistStamped (true) or Twist (false)"),
    "wait_subscribers": (0, "publish the first scan only once scan has this many subscribers"),
    "start_delay": (0.5, "with wait_subscribers: start once no reader joined scan, obstacles "
                         "or odom for this many seconds (the readers' side of discovery "
                         "completes too)"),
    "speculate": (True, "lockstep, world:=diff_drive with IR-SIM: while one command "
                        "repeats, take the next step with it before its answer arrives "
                        "(undone if the answer differs: the run is the same either way)"),
    "republish_period": (0.5, "lockstep: republish the waiting scan after this many seconds"),
    "frame_id": ("base_link", "frame of scan and child frame of odom"),
    "ack_timeout": (5.0, "at max_steps: wait up to this many seconds until every reliable "
                         "subscriber has acknowledged every message, then exit"),
}
EXAMPLE = "ros2 run roomba_sim sim --ros-args -p map:=office -p seed:=3 -p max_steps:=1500"


class SimNode(Node):
    """The grid world: one robot, one map."""

    def __init__(self):
        super().__init__("sim")
        p = declare_all(self, PARAMETERS)
        self.mode = choice("mode", p["mode"], MODES)
        self.max_steps = at_least("max_steps", p["max_steps"], 0)
        self.stamped = p["stamped_cmd_vel"]
        self.wait_subscribers = at_least("wait_subscribers", p["wait_subscribers"], 0)
        self.start_delay = at_least("start_delay", p["start_delay"], 0.0)
        self.ready_since: float | None = None
        self.ready_counts: tuple[int, ...] = ()
        self.republish_ns = int(at_least("republish_period", p["republish_period"], 0.0,
                                         strict=True) * 1e9)
        rate_hz = at_least("rate_hz", p["rate_hz"], 0.0, strict=True)
        self.frame_id = p["frame_id"]
        speculate = p["speculate"]
        seed = at_least("seed", p["seed"], 0)
        self.ack_timeout = at_least("ack_timeout", p["ack_timeout"], 0.0)
        world = choice("world", p["world"], WORLDS)
        if world == "grid":
            if p["start"].strip():
                raise ParameterError("parameter 'start' is for world:=diff_drive; a grid map "
                                     "has its own start cell")
            obstacles = DEFAULT_OBSTACLES if p["obstacles"] == -1 else p["obstacles"]
            map_name = "random" if p["map"].lower() == "random" else p["map"]
            self.world = GridSimWorld(map_name, seed, at_least("obstacles", obstacles, 0))
        else:
            obstacles = DD_OBSTACLES if p["obstacles"] == -1 else p["obstacles"]
            self.world = DiffDriveSimWorld(seed, at_least("obstacles", obstacles, 0),
                                           choice("backend", p["backend"], ("irsim", "numpy")),
                                           p["start"])
        self.speculative = (speculate and self.mode == "lockstep"
                            and getattr(self.world, "can_speculate", False))
        self.steps = 0
        self.stale_commands = 0
        self.bad_commands = 0
        self.held_action: int | None = None      # rate mode: the command being held
        self.previous_command = None
        self.started = False
        self.t_start = 0.0
        self.last_stamp_ns = 0
        self.last_publish = 0
        self.done = Future()

        self.scan_pub = self.create_publisher(LaserScan, "scan", PUBLISHED)
        self.obstacles_pub = (self.create_publisher(UInt8, "obstacles", PUBLISHED)
                              if self.world.has_obstacle_bits else None)
        self.odom_pub = self.create_publisher(Odometry, "odom", PUBLISHED)
        self.map_pub = self.create_publisher(OccupancyGrid, "map", LATCHED)
        self.cmd_sub = self.create_subscription(
            TwistStamped if self.stamped else Twist, "cmd_vel",
            self.on_command_lockstep if self.mode == "lockstep" else self.on_command_rate,
            RELIABLE)
        self.scan = LaserScan()
        self.scan.header.frame_id = self.frame_id
        (self.scan.angle_min, self.scan.angle_max, self.scan.angle_increment,
         self.scan.range_min, self.scan.range_max) = self.world.scan_layout
        self.odom = Odometry()
        self.odom.header.frame_id = "map"
        self.odom.child_frame_id = self.frame_id
        self.odom.pose.pose.orientation.w = 1.0
        self.map_pub.publish(self.occupancy_grid())
        if self.mode == "lockstep":
            self.timer = self.create_timer(0.05, self.on_lockstep_timer)
        else:
            self.timer = self.create_timer(1.0 / rate_hz, self.on_rate_timer)
        self.get_logger().info(
            f"{self.world.describe()}, mode {self.mode}"
            + (f" {rate_hz:g} Hz" if self.mode == "rate" else "")
            + (f", max_steps {self.max_steps}" if self.max_steps else ""))

    # ----------------------------------------------------------------- callbacks
    def on_lockstep_timer(self):
        if not self.started:
            if self.subscribers_ready():
                self.started = True
                self.t_start = time.monotonic()
                self.publish_state()
        elif time.monotonic_ns() - self.last_publish > self.republish_ns:
            self.scan_pub.publish(self.scan)              # same stamp: same answer expected
            self.last_publish = time.monotonic_ns()

    def on_command_lockstep(self, msg):
        if not self.started:
            self.stale_commands += 1
            return
        if self.stamped:
            stamp = msg.header.stamp
            if stamp.sec * 1_000_000_000 + stamp.nanosec != self.last_stamp_ns:
                self.stale_commands += 1                  # answers an earlier scan
                return
        self.step(self.parse(msg))

    def on_command_rate(self, msg):
        try:
            self.held_action = self.world.parse(msg)
        except ObservationError as exc:
            self.warn_bad(exc)
            if "zero" in str(exc):
                self.held_action = None                   # stop; NaN/inf is ignored

    def on_rate_timer(self):
        if not self.started:
            if not self.subscribers_ready():
                return
            self.started = True
            self.t_start = time.monotonic()
            self.publish_state()
            return
        self.step(self.held_action)

    # ------------------------------------------------------------------- helpers
    def wait_for_readers(self):
        """Block until every matched reliable reader acknowledged every sample (so a reader
        that lags, e.g. a recorder on a loaded machine, still gets the last steps before
        the writer is destroyed), at most ``ack_timeout`` s in all; warn if it timed out."""
        deadline = time.monotonic() + self.ack_timeout
        for pub in (self.scan_pub, self.obstacles_pub, self.odom_pub, self.map_pub):
            if pub is None:
                continue
            left = max(0.0, deadline - time.monotonic())
            if not pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
                self.get_logger().warning(
                    f"{pub.topic_name}: not every subscriber acknowledged every message "
                    f"within ack_timeout {self.ack_timeout:g} s; a slow reader may miss the "
                    f"last steps")

    def subscribers_ready(self) -> bool:
        """``wait_subscribers`` matched on scan, and no reader joined any streamed topic for
        ``start_delay`` s. A writer sees a reader match before that reader has matched the
        writer; samples sent in between never reach it (volatile), which once cost a
        recorder the first 54 steps of a session. A recorder that learns a topic's type from
        the graph subscribes obstacles and odom only once this sim's publishers appear: on a
        loaded machine that came after the first ~150 steps (1349 /odom of 1500), so a new
        reader on any of them restarts the wait."""
        counts = tuple(pub.get_subscription_count()
                       for pub in (self.scan_pub, self.obstacles_pub, self.odom_pub)
                       if pub is not None)
        if counts[0] < self.wait_subscribers:
            self.ready_since = None
            return False
        if self.wait_subscribers == 0:
            return True
        now = time.monotonic()
        if self.ready_since is None or counts != self.ready_counts:
            self.ready_since, self.ready_counts = now, counts
        return now - self.ready_since >= self.start_delay

    def parse(self, msg):
        try:
            return self.world.parse(msg)
        except ObservationError as exc:
            self.warn_bad(exc)
            return None

    def warn_bad(self, exc: Exception):
        self.bad_commands += 1
        self.get_logger().warning(f"{exc} (staying put; {self.bad_commands} bad commands so "
                                  f"far)", throttle_duration_sec=1.0)

    def step(self, command):
        collisions = self.world.collisions
        self.world.step(command)
        if self.world.collisions > collisions:
            self.get_logger().warning(
                f"collision at step {self.steps} (pose {self.pose_text()}); "
                f"{self.world.collisions} so far", throttle_duration_sec=1.0)
        self.steps += 1
        if self.max_steps and self.steps >= self.max_steps:
            if not self.done.done():
                elapsed = time.monotonic() - self.t_start
                self.get_logger().info(
                    f"max_steps {self.max_steps} reached at {self.pose_text()} "
                    f"in {elapsed:.3f} s ({self.steps / elapsed:.0f} steps/s); "
                    f"{self.stale_commands} stale and {self.bad_commands} bad commands, "
                    f"{self.world.collisions} collisions"
                    + (f", {self.world.speculation_hits} of {self.world.speculated} "
                       f"steps taken ahead" if self.speculative else "") + "; exiting")
                self.wait_for_readers()
                self.done.set_result(self.steps)
            return
        self.publish_state()
        if self.speculative and command == self.previous_command:
            self.world.speculate(command)       # a run of one command goes on, most likely
        self.previous_command = command

    def publish_state(self):
        now = self.get_clock().now().nanoseconds
        stamp_ns = now if now > self.last_stamp_ns else self.last_stamp_ns + 1
        self.last_stamp_ns = stamp_ns
        stamp = self.scan.header.stamp
        stamp.sec, stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        ranges = self.world.ranges()
        # a float32 numpy array goes in as its bytes (rclpy checks a list item by item)
        self.scan.ranges = (array("f", ranges.tobytes()) if hasattr(ranges, "tobytes")
                            else ranges)
        self.scan_pub.publish(self.scan)
        self.last_publish = time.monotonic_ns()
        if self.obstacles_pub is not None:
            self.obstacles_pub.publish(UInt8(data=self.world.obstacle_bits()))
        self.odom.header.stamp = stamp
        x, y, theta = self.world.pose()
        pose = self.odom.pose.pose
        pose.position.x, pose.position.y = x, y
        pose.orientation.z, pose.orientation.w = math.sin(theta / 2), math.cos(theta / 2)
        self.odom_pub.publish(self.odom)

    def pose_text(self) -> str:
        if isinstance(self.world, GridSimWorld):
            return f"(row {self.world.row}, col {self.world.col})"
        x, y, theta = self.world.pose()
        return f"({x:.2f}, {y:.2f}, {theta:.2f})"

    def occupancy_grid(self) -> OccupancyGrid:
        msg = OccupancyGrid()
        msg.header.frame_id = "map"
        msg.header.stamp = self.get_clock().now().to_msg()
        rows, resolution, (x0, y0) = self.world.occupancy()
        msg.info.resolution = resolution
        msg.info.height, msg.info.width = rows.shape
        msg.info.origin.position.x, msg.info.origin.position.y = x0, y0
        msg.info.origin.orientation.w = 1.0
        msg.data = (rows.astype("int8") * 100).ravel().tolist()
        return msg


def main(args=None) -> int:
    return run_node("sim", SimNode, args, until=lambda node: node.done, parameters=PARAMETERS,
                    example=EXAMPLE)


if __name__ == "__main__":
    raise SystemExit(main())

