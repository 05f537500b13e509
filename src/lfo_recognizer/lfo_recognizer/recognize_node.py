"""``ros2 run lfo_recognizer recognize``: live behaviour recognition by minimum risk.

Loads one model per behaviour (``models``: a directory or a comma-separated list of files):
with ``method:=context`` (the default) the adaptive context models ``NAME.context.json``
(:mod:`lfo_recognizer.context`), with ``method:=pfa`` the paper's PFAs ``NAME.model{N}.json``
of memory model ``model:=N`` (``score:=joint|policy``). It subscribes ``scan``
(sensor_msgs/LaserScan) and ``cmd_vel`` (geometry_msgs/TwistStamped, or Twist with
``stamped_cmd_vel:=false``), pairs them with :class:`lfo_recognizer.observations.
ObservationPairer` and discretises with ``discretize_ranges`` (the very code ``train`` uses on
bags), and for every paired observation updates a :class:`~lfo_recognizer.recognition.
RiskStream` (O(number of PFAs)) and publishes:

* ``~/risk`` (std_msgs/Float64MultiArray): the whole-run risk, one value per PFA;
* ``~/window_risk`` (same type): the risk over the last ``window`` observations (published
  only while something subscribes to it);
* ``~/labels`` (std_msgs/String, reliable + transient_local): the PFA names, comma-separated,
  in the order of the risk arrays;
* ``~/recognized`` (std_msgs/String, reliable + transient_local): the label of the smallest
  whole-run risk, published when it changes (and with every log line);
* ``~/switch`` (std_msgs/String, reliable + transient_local): ``"FROM->TO at STAMP"`` when the
  CUSUM rule of :mod:`lfo_recognizer.switching` detects a change of behaviour
  (``switch_threshold`` nats; STAMP is the observation's stamp in seconds);
* ``~/stats`` (std_msgs/String, reliable + transient_local): compact JSON of what could not be
  used, ``{"paired": n, "unpaired_scans": n, "unpaired_commands": n, "duplicates": n,
  "late": n, "invalid": n, "lost": n}`` (``lost``: messages the middleware reported lost
  before they reached the node, e.g. a queue overflow under overload); published every
  ``log_every`` observations and, at most once a second, when a count changed (when a drop
  count grew, also a warning line, at most every 5 s).

After ``stale_after`` seconds without messages it warns and starts a new trace (the risks
restart), so steps on both sides of a gap are never joined.

Throughput: the subscriptions are ``raw`` (serialized CDR); the few fields needed (stamp,
angles, range limits, ranges; linear x/y) are read with ``struct`` (anything unexpected falls
back to ``rclpy.serialization.deserialize_message``), the percept of a scan is memoised on
exactly the bytes ``discretize_ranges`` depends on, the risk arrays are published
pre-serialized, and each callback goes on taking whatever else is queued on both
subscriptions (merged in stamp order, or publication order for plain Twist; up to
``DRAIN_LIMIT`` messages, and at most ``RUN_AHEAD`` of one kind while the other queue is
empty) before returning to the executor, so the executor's per-message overhead is paid
once per burst rather than once per message.
"""

from __future__ import annotations

import json
import struct
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
from geometry_msgs.msg import Twist, TwistStamped
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import LaserScan
from std_msgs.msg import Float64MultiArray, String

from lfo_recognizer.context import ContextStream, load_context_models
from lfo_recognizer.observations import (
    DEFAULT_OBSTACLE_RANGE,
    ObservationError,
    ObservationPairer,
    discretize_ranges,
    stamp_to_ns,
    velocity_to_action,
)
from lfo_recognizer.pfa import SCORES, ModelFileError, load_models
from lfo_recognizer.recognition import RiskStream
from lfo_recognizer.switching import DEFAULT_THRESHOLD, SwitchDetector
from lfo_recognizer.traces import MEMORY_MODELS
from roomba_sim.node_params import at_least, choice, declare_all, run_node

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
METHODS = ("context", "pfa")
PARAMETERS = {
    "models": ("", "directory of model files (NAME.context.json, NAME.model{N}.json), or "
                   "comma-separated model files"),
    "method": ("context", "context (adaptive context model) or pfa (the paper's PFA)"),
    "model": (1, "pfa: memory model N (1, 2 or 3): from a directory, the *.model{N}.json files"),
    "switch_threshold": (DEFAULT_THRESHOLD, "nats of evidence for a ~/switch (CUSUM)"),
    "window": (100, "steps of the sliding-window risk"),
    "log_every": (100, "log a line (and publish ~/stats) every this many observations "
                       "(0 = never)"),
    "score": ("joint", "pfa: joint (Eq. 5, P(alpha, pi)) or policy (actions given states)"),
    "obstacle_range": (DEFAULT_OBSTACLE_RANGE, "a sector reading at most this (m) is an "
                                               "obstacle"),
    "stamped_cmd_vel": (True, "true: TwistStamped paired by stamp; false: Twist paired with "
                              "the latest scan"),
    "stale_after": (2.0, "seconds of silence before a warning and a new trace (0 = never)"),
    "qos_depth": (1000, "depth of the reliable scan and cmd_vel subscriptions"),
    "best_effort": (False, "subscribe best effort (for sensor-data publishers)"),
}
#: messages a callback takes from the queues before it lets the executor run timers again
DRAIN_LIMIT = 2000
#: messages of one kind fed while the other queue is empty before yielding to the executor
RUN_AHEAD = 4
#: distinct scans whose percept is memoised (the cache is emptied when it is full)
PERCEPT_CACHE = 4096
DROP_KEYS = ("unpaired_scans", "unpaired_commands", "duplicates", "late", "invalid", "lost")

# ---------------------------------------------------------------- CDR (XCDR1) reading
# A serialized message is a 4-byte encapsulation header (0x0000 big-endian CDR, 0x0001
# little-endian CDR; options 0) and the body; primitives are aligned to their size relative
# to the start of the body (offset 4 of the buffer).
_ORDER = {b"\x00\x01": "<", b"\x00\x00": ">"}
_U32 = {o: struct.Struct(o + "I") for o in "<>"}
_STAMP = {o: struct.Struct(o + "iI") for o in "<>"}
_SCAN_FIELDS = {o: struct.Struct(o + "7fI") for o in "<>"}   # angle_min .. range_max, len
_XY = {o: struct.Struct(o + "dd") for o in "<>"}


class RawFormatError(ValueError):
    """A serialized message this module's reader does not handle (the caller falls back)."""


def _order(buf: bytes) -> str:
    order = _ORDER.get(bytes(buf[:2]))
    if order is None:
        raise RawFormatError(f"encapsulation {bytes(buf[:4]).hex()} is not plain CDR")
    return order


def _header(buf: bytes, order: str) -> tuple[int, int]:
    """(stamp ns, offset after header.frame_id) of a std_msgs/Header at the body start."""
    sec, nanosec = _STAMP[order].unpack_from(buf, 4)
    length = _U32[order].unpack_from(buf, 12)[0]
    end = 16 + length
    if end > len(buf):
        raise RawFormatError("frame_id runs past the end of the message")
    return sec * 1_000_000_000 + nanosec, end


def _align(offset: int, size: int) -> int:
    return 4 + (offset - 4 + size - 1) // size * size


def read_scan(buf: bytes) -> tuple[int, bytes, tuple]:
    """(stamp ns, cache key, discretize_ranges arguments) of a serialized LaserScan.

    The key is the bytes of exactly the fields the percept depends on (angle_min,
    angle_increment, range_min, range_max, ranges), so equal keys give equal percepts.
    """
    order = _order(buf)
    stamp, offset = _header(buf, order)
    offset = _align(offset, 4)
    (angle_min, _angle_max, angle_increment, _time_increment, _scan_time, range_min,
     range_max, n) = _SCAN_FIELDS[order].unpack_from(buf, offset)
    start = offset + 32
    end = start + 4 * n
    if end > len(buf):
        raise RawFormatError("ranges run past the end of the message")
    key = b"".join((buf[offset:offset + 4], buf[offset + 8:offset + 12],
                    buf[offset + 20:end]))
    ranges = np.frombuffer(buf, dtype=order + "f4", count=n, offset=start)
    return stamp, key, (ranges, angle_min, angle_increment, range_min, range_max)


def read_twist_stamped(buf: bytes) -> tuple[int, float, float]:
    """(stamp ns, linear.x, linear.y) of a serialized geometry_msgs/TwistStamped."""
    order = _order(buf)
    stamp, offset = _header(buf, order)
    x, y = _XY[order].unpack_from(buf, _align(offset, 8))
    return stamp, x, y


def read_twist(buf: bytes) -> tuple[None, float, float]:
    """(None, linear.x, linear.y) of a serialized geometry_msgs/Twist."""
    x, y = _XY[_order(buf)].unpack_from(buf, 4)
    return None, x, y


def float64_array_header(count: int, order: str = "<" if sys.byteorder == "little" else ">"
                         ) -> bytes:
    """The CDR bytes of a std_msgs/Float64MultiArray (empty layout) up to its ``count``
    doubles, which follow in ``order`` (native by default: ``ndarray.tobytes()``)."""
    encapsulation = b"\x00\x01\x00\x00" if order == "<" else b"\x00\x00\x00\x00"
    # layout.dim (sequence length 0), layout.data_offset 0, data length; then pad to 8
    return encapsulation + struct.pack(order + "III", 0, 0, count) + b"\x00" * 4


def model_paths(spec: str, method: str = "pfa", model: int = 1) -> list[Path]:
    """The model files named by the ``models`` parameter: a directory gives those of
    ``method`` (``*.context.json``; for pfa ``*.model{N}.json`` of memory model ``model``, or
    any other ``*.json`` if it holds none), a comma-separated list the files themselves."""
    spec = spec.strip()
    if not spec:
        raise ModelFileError("parameter 'models' is empty; give a directory of .json model "
                             "files or a comma-separated list of files (-p models:=DIR)")
    path = Path(spec)
    if "," not in spec and path.is_dir():
        pattern = "*.context.json" if method == "context" else f"*.model{model}.json"
        files = sorted(path.glob(pattern))
        if not files and method == "pfa":          # PFA files named otherwise
            files = [f for f in sorted(path.glob("*.json"))
                     if not f.name.endswith(".context.json")]
        if not files:
            raise ModelFileError(f"model directory {spec!r} holds no {pattern} model files; "
                                 f"train some with 'ros2 run lfo_recognizer train'")
        return files
    return [Path(part.strip()) for part in spec.split(",") if part.strip()]


def file_method(path: Path) -> str | None:
    """'context' or 'pfa' from a model file's ``format`` field (None if unreadable: the
    loader then gives the one-line error)."""
    try:
        head = path.read_text(encoding="utf-8")[:200]
    except (OSError, UnicodeDecodeError):
        return None
    return "context" if '"lfo-context"' in head else "pfa" if '"lfo-pfa"' in head else None


def make_stream(p: dict, window: int, warn=print) -> tuple[RiskStream | ContextStream, str]:
    """The risk stream the parameters ask for, and a description for the log.

    ``method`` picks the files of a directory; files named one by one say what they are (their
    ``format``). A directory with PFA files only, under the default method, is read as PFAs
    (with a warning), so directories trained before the context model still work.
    """
    method = choice("method", p["method"], METHODS)
    model = int(choice("model", p["model"], MEMORY_MODELS))
    spec = p["models"].strip()
    directory = bool(spec) and "," not in spec and Path(spec).is_dir()
    if directory and method == "context" and not any(Path(spec).glob("*.context.json")) \
            and any(Path(spec).glob("*.json")):
        warn(f"model directory {spec!r} holds no *.context.json files; using its PFA files "
             f"(method:=pfa, model:={model})")
        method = "pfa"
    paths = model_paths(spec, method, model)
    if not directory:
        found = {file_method(path) for path in paths} - {None}
        if len(found) > 1:
            raise ModelFileError("the model files mix context models and PFAs; pass one kind")
        method = found.pop() if found else method
    if method == "context":
        models = load_context_models(paths)
        return (ContextStream(models, window=window),
                f"{len(models)} context models ({' < '.join(models[0].contexts)})")
    score = choice("score", p["score"], SCORES)
    pfas = load_models(paths, model=model if directory else None)
    return (RiskStream(pfas, window=window, score=score),
            f"{len(pfas)} PFAs of memory model {pfas[0].model}, score {score}")


class RecognizeNode(Node):
    """Streams each PFA's risk for the observed robot."""

    def __init__(self):
        super().__init__("recognize")
        p = declare_all(self, PARAMETERS)
        window = at_least("window", p["window"], 1)
        self.log_every = at_least("log_every", p["log_every"], 0)
        self.obstacle_range = at_least("obstacle_range", p["obstacle_range"], 0.0, strict=True)
        self.stale_after = at_least("stale_after", p["stale_after"], 0.0)
        depth = at_least("qos_depth", p["qos_depth"], 1)
        self.stamped = p["stamped_cmd_vel"]
        self.stream, described = make_stream(p, window, self.get_logger().warning)
        self.labels = self.stream.labels
        self.switch = SwitchDetector(self.labels, at_least(
            "switch_threshold", p["switch_threshold"], 0.0, strict=True))
        self.pairer = ObservationPairer(stamped=self.stamped)
        self.last_observation = self.last_activity = time.monotonic()
        self.newest_scan = self.newest_command = -1  # stamps: activity is a new one
        self.observed_before_gaps = 0              # observations of traces ended by a gap
        self.gap_handled = False                   # the current silence was dealt with
        self.current: str | None = None
        self.invalid = 0
        self.lost = 0
        self.percepts: dict[bytes, int] = {}
        self.cmd_type = TwistStamped if self.stamped else Twist
        self.read_command = read_twist_stamped if self.stamped else read_twist
        self.array_header = float64_array_header(len(self.labels))

        self.risk_pub = self.create_publisher(Float64MultiArray, "~/risk", depth)
        self.window_pub = self.create_publisher(Float64MultiArray, "~/window_risk", depth)
        self.labels_pub = self.create_publisher(String, "~/labels", LATCHED)
        self.recognized_pub = self.create_publisher(String, "~/recognized", LATCHED)
        self.stats_pub = self.create_publisher(String, "~/stats", LATCHED)
        self.switch_pub = self.create_publisher(String, "~/switch", LATCHED)
        qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.BEST_EFFORT
                         if p["best_effort"] else ReliabilityPolicy.RELIABLE)
        self.scan_sub = self.create_subscription(
            LaserScan, "scan", self.on_scan, qos, raw=True,
            event_callbacks=SubscriptionEventCallbacks(message_lost=self.on_lost))
        self.cmd_sub = self.create_subscription(
            self.cmd_type, "cmd_vel", self.on_command, qos, raw=True,
            event_callbacks=SubscriptionEventCallbacks(message_lost=self.on_lost))
        if self.stale_after > 0:
            self.timer = self.create_timer(min(self.stale_after / 4, 0.5), self.on_timer)
        self.stats_timer = self.create_timer(1.0, self.on_stats_timer)
        self.published: tuple | None = None        # the stats last published on ~/stats
        self.published_drops: tuple = (0,) * len(DROP_KEYS)
        self.labels_pub.publish(String(data=",".join(self.labels)))
        self.get_logger().info(
            f"{described} ({', '.join(self.labels)}), window {window}, "
            f"{'TwistStamped by stamp' if self.stamped else 'Twist with latest scan'}")

    # ----------------------------------------------------------------- callbacks
    def on_scan(self, buf: bytes, info: dict):
        self.drain(scan=self.parse_scan(buf, info))

    def on_command(self, buf: bytes, info: dict):
        self.drain(cmd=self.parse_command(buf, info))

    def on_lost(self, info):
        self.lost += info.total_count_change

    def on_timer(self):
        """Staleness: no new observation and no message with a new stamp for ``stale_after``
        s (re-sent scans of a lockstep sim whose driver died do not count). Complete pairs
        still held behind a missing message are scored first; then the trace ends, so
        nothing joins the two sides."""
        quiet = time.monotonic() - max(self.last_observation, self.last_activity)
        if self.gap_handled or quiet <= self.stale_after:
            return
        for obs in self.pairer.flush():
            self.observe(obs.percept, obs.action, obs.stamp_ns)
        if not self.stream.steps:
            return                        # no trace to end yet: keep watching
        self.gap_handled = True           # once per gap: later messages pair afresh
        self.get_logger().warning(
            f"no new observation for {self.stale_after:g} s after {self.stream.steps} "
            f"observations (recognized {self.current}); the next observation starts a "
            f"new trace. Pairing: {self.pairing()}")
        self.observed_before_gaps += self.stream.steps
        self.pairer.reset()
        self.stream.reset()
        self.switch.reset()

    def on_stats_timer(self):
        stats = self.stats()
        if tuple(stats.values()) == self.published:
            return
        drops = tuple(stats[k] for k in DROP_KEYS)
        if drops != self.published_drops and any(drops):
            self.get_logger().warning(
                "dropped: " + ", ".join(f"{k} {stats[k]}" for k in DROP_KEYS if stats[k])
                + f" (paired {stats['paired']})", throttle_duration_sec=5.0)
        self.publish_stats(stats)

    # ------------------------------------------------------------------- input
    def drain(self, scan=None, cmd=None):
        """Feed the pairer with ``scan``/``cmd`` and whatever else is queued on both
        subscriptions, merged in stamp order (in receive order: source timestamp, for plain
        Twist); never more than ``RUN_AHEAD`` of one kind while the other queue is empty, so
        the pairer's reorder window is not overrun by one topic's burst."""
        take_scan = self.scan_sub.handle.take_message
        take_cmd = self.cmd_sub.handle.take_message
        cmd_type = self.cmd_type
        one_sided = 0
        for _ in range(DRAIN_LIMIT):
            while scan is None:
                got = take_scan(LaserScan, True)
                if got is None:
                    break
                scan = self.parse_scan(*got)
            while cmd is None:
                got = take_cmd(cmd_type, True)
                if got is None:
                    break
                cmd = self.parse_command(*got)
            if scan is None and cmd is None:
                return
            if scan is None or cmd is None:
                one_sided += 1
                if one_sided > RUN_AHEAD:
                    break
            else:
                one_sided = 0
            if cmd is None or (scan is not None and scan[0] <= cmd[0]):
                self.feed_scan(scan)
                scan = None
            else:
                self.feed_command(cmd)
                cmd = None
        for item, feed in sorted(((scan, self.feed_scan), (cmd, self.feed_command)),
                                 key=lambda pair: pair[0][0] if pair[0] else 0):
            if item is not None:
                feed(item)

    def parse_scan(self, buf: bytes, info: dict) -> tuple[int, int, int] | None:
        """(merge key, stamp ns, percept) of a serialized scan; None if it is rejected."""
        try:
            stamp, key, args = read_scan(buf)
            percept = self.percepts.get(key)
            if percept is None:
                percept = discretize_ranges(*args, obstacle_range=self.obstacle_range)
                if len(self.percepts) >= PERCEPT_CACHE:
                    self.percepts.clear()
                self.percepts[key] = percept
        except ObservationError as exc:
            self.reject(exc)
            return None
        except (RawFormatError, struct.error, ValueError):
            scan = deserialize_message(buf, LaserScan)
            stamp = stamp_to_ns(scan.header.stamp)
            try:
                percept = discretize_ranges(scan.ranges, scan.angle_min, scan.angle_increment,
                                            scan.range_min, scan.range_max,
                                            self.obstacle_range)
            except ObservationError as exc:
                self.reject(exc)
                return None
        return (stamp if self.stamped else info["source_timestamp"]), stamp, percept

    def parse_command(self, buf: bytes, info: dict) -> tuple[int, int | None, int] | None:
        """(merge key, stamp ns or None, action) of a serialized command; None if rejected."""
        try:
            stamp, x, y = self.read_command(buf)
        except (RawFormatError, struct.error):
            msg = deserialize_message(buf, self.cmd_type)
            stamp = stamp_to_ns(msg.header.stamp) if self.stamped else None
            twist = msg.twist if self.stamped else msg
            x, y = twist.linear.x, twist.linear.y
        try:
            action = velocity_to_action(x, y)
        except ObservationError as exc:
            self.reject(exc)
            return None
        return (stamp if self.stamped else info["source_timestamp"]), stamp, action

    def feed_scan(self, item: tuple[int, int, int]):
        if item[1] > self.newest_scan:          # a re-sent scan (same stamp) is no activity
            self.newest_scan, self.last_activity = item[1], time.monotonic()
        for obs in self.pairer.add_scan(item[2], item[1]):
            self.observe(obs.percept, obs.action, obs.stamp_ns)

    def feed_command(self, item: tuple[int, int | None, int]):
        if item[0] > self.newest_command:
            self.newest_command, self.last_activity = item[0], time.monotonic()
        for obs in self.pairer.add_command(item[2], item[1]):
            self.observe(obs.percept, obs.action, obs.stamp_ns)

    # ------------------------------------------------------------------- helpers
    def observe(self, percept: int, action: int, stamp_ns: int = 0):
        self.last_observation = time.monotonic()
        self.gap_handled = False
        stream = self.stream
        stream.update(percept, action)
        switch = self.switch.update(stream.last_log_proba)
        if switch is not None:
            text = switch.message(f"{stamp_ns // 1_000_000_000}.{stamp_ns % 1_000_000_000:09d}")
            self.switch_pub.publish(String(data=text))
            self.get_logger().info(f"switch: {text} (step {stream.steps})")
        risk = stream.risk
        self.risk_pub.publish(self.array_header + risk.tobytes())
        if self.window_pub.get_subscription_count():    # a publish costs more than the PFAs
            self.window_pub.publish(self.array_header + stream.window_risk.tobytes())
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
            self.publish_stats(self.stats())

    def reject(self, exc: Exception):
        self.invalid += 1
        self.get_logger().warning(f"{exc} ({self.invalid} messages rejected so far)",
                                  throttle_duration_sec=1.0)

    def stats(self) -> dict[str, int]:
        """The pairing and drop counts published on ``~/stats``."""
        s = self.pairer.stats
        return {"paired": s.paired, "unpaired_scans": s.unpaired_scans,
                "unpaired_commands": s.unpaired_commands,
                "duplicates": s.duplicate_scans + s.duplicate_commands, "late": s.late,
                "invalid": self.invalid, "lost": self.lost}

    def publish_stats(self, stats: dict[str, int]):
        self.published = tuple(stats.values())
        self.published_drops = tuple(stats[k] for k in DROP_KEYS)
        self.stats_pub.publish(String(data=json.dumps(stats, separators=(",", ":"))))

    def pairing(self) -> str:
        stats = {k: v for k, v in self.pairer.stats.as_dict().items() if v}
        if self.invalid:
            stats["invalid"] = self.invalid
        if self.lost:
            stats["lost"] = self.lost
        return ", ".join(f"{k} {v}" for k, v in stats.items()) or "nothing yet"


def summarize(node: RecognizeNode) -> None:
    # not the node's logger: its rosout publisher is gone once a signal shut us down
    rclpy.logging.get_logger("recognize.summary").info(
        f"{node.observed_before_gaps + node.stream.steps} observations, recognized "
        f"{node.current}; pairing: {node.pairing()}")


def main(args=None) -> int:
    return run_node("recognize", RecognizeNode, args, finish=summarize)


if __name__ == "__main__":
    raise SystemExit(main())
