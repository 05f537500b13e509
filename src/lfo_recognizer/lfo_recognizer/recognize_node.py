"""``ros2 run lfo_recognizer recognize``: live behaviour recognition by minimum risk.

Loads one model per behaviour (``models``: a directory or a comma-separated list of files):
with ``method:=context`` (the default) the adaptive context models ``NAME.context.json``
(:mod:`lfo_recognizer.context`), with ``method:=pfa`` the paper's PFAs ``NAME.model{N}.json``
of memory model ``model:=N`` (``score:=joint|policy``), with ``method:=run_grams`` one run
n-gram classifier ``NAME.run_grams.json`` of every behaviour (``train_classifier``,
:mod:`lfo_recognizer.run_grams`: its risk is -log2 P(behaviour | the runs completed so far),
its window risk the same, and it has no ``~/switch``). It subscribes ``scan``
(sensor_msgs/LaserScan) and ``cmd_vel`` (geometry_msgs/TwistStamped, or Twist with
``stamped_cmd_vel:=false``), pairs them with :class:`lfo_recognizer.observations.
ObservationPairer` and discretises with the ``alphabet`` (``grid``, ``diff_drive`` or a
YAML/JSON file; the very code ``train`` uses on bags; a model trained with another alphabet is
refused), and for every paired observation updates a :class:`~lfo_recognizer.recognition.
RiskStream` (O(number of PFAs)) and publishes:

* ``~/risk`` (std_msgs/Float64MultiArray): the whole-run risk, one value per PFA;
* ``~/window_risk`` (same type): the risk over the last ``window`` observations (published
  only while something subscribes to it);
* ``~/labels`` (std_msgs/String, reliable + transient_local): the PFA names, comma-separated,
  in the order of the risk arrays;
* ``~/recognized`` (std_msgs/String, reliable + transient_local): the label of the smallest
  whole-run risk, published when it changes (and with every log line);
* ``~/switch`` (std_msgs/String, reliable + transient_local): ``"FROM->TO at STAMP"`` when the
  CUSUM rule of :mod:`lfo_recognizer.switching` detects a change of behaviour, or corrects
  the label of the last one (``switch_threshold`` nats of the models' fixed, non-adaptive
  evidence; the new segment named by the adaptive models restarted at the change point;
  STAMP is the observation's stamp in seconds). With
  ``method:=context`` only: the rule needs calibrated per-step action probabilities, and the
  PFA's (smoothed towards uniform, and with the map's dynamics in the joint score) make it
  flap between similar behaviours;
* ``~/stats`` (std_msgs/String, reliable + transient_local): compact JSON of what could not be
  used, ``{"paired": n, "unpaired_scans": n, "unpaired_commands": n, "duplicates": n,
  "late": n, "invalid": n, "lost": n}`` (``lost``: messages the middleware reported lost
  before they reached the node, e.g. a queue overflow under overload); published every
  ``log_every`` observations and, at most once a second, when a count changed (when a drop
  count grew, also a warning line, at most every 5 s).

After ``stale_after`` seconds without messages it warns and starts a new trace (the risks
restart), so steps on both sides of a gap are never joined. A stamped scan waits for its
command (and a command for its scan) up to ``pair_timeout`` seconds after its arrival, however
far one topic runs ahead; at most ``max_pending`` entries are held per robot. With
``in_order`` (each topic has one publisher, so arrives in stamp order) a scan the driver never
answered is given up as soon as a later command arrives, so it does not hold back what follows.

Many robots in one process: ``robots:="[/robot1, /robot2]"`` runs one :class:`RobotStream`
per namespace NS (subscribing ``NS/scan`` and ``NS/cmd_vel``, publishing the outputs above as
``NS/recognize/risk`` etc., exactly what a single-robot node started with ``__ns:=NS``
publishes); ``robots:=auto`` adds a stream for every NS whose ``NS/scan`` and ``NS/cmd_vel``
appear in the ROS graph (looked at every ``DISCOVERY_PERIOD`` s).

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

import gc
import json
import struct
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
from geometry_msgs.msg import Twist, TwistStamped
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.exceptions import InvalidNamespaceException, InvalidTopicNameException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import LaserScan
from std_msgs.msg import Float64MultiArray, String

from lfo_recognizer.alphabets import check_alphabet, load_alphabet
from lfo_recognizer.context import ContextStream, load_context_models, open_stream
from lfo_recognizer.observations import (
    DEFAULT_OBSTACLE_RANGE,
    ObservationError,
    ObservationPairer,
    stamp_to_ns,
)
from lfo_recognizer.pfa import SCORES, ModelFileError, load_models
from lfo_recognizer.recognition import RiskStream
from lfo_recognizer.run_grams import RunGramClassifier, RunGramStream
from lfo_recognizer.switching import (
    DEFAULT_CONFIRM,
    DEFAULT_THRESHOLD,
    StreamNamer,
    SwitchDetector,
)
from lfo_recognizer.traces import MEMORY_MODELS
from roomba_sim.node_params import ParameterError, at_least, choice, declare_all, run_node

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
METHODS = ("context", "pfa", "run_grams")
#: the file name of a run n-gram classifier (``train_classifier``) in a ``models`` directory
RUN_GRAMS_PATTERN = "*.run_grams.json"
PARAMETERS = {
    "models": ("", "directory of model files (NAME.context.json, NAME.model{N}.json, "
                   "NAME.run_grams.json), or comma-separated model files"),
    "method": ("context", "context (adaptive context model), pfa (the paper's PFA) or "
                          "run_grams (one run n-gram classifier file of every behaviour)"),
    "model": (1, "pfa: memory model N (1, 2 or 3): from a directory, the *.model{N}.json files"),
    "switch_threshold": (DEFAULT_THRESHOLD, "method context: nats of evidence for a ~/switch "
                                            "(CUSUM)"),
    "switch_confirm": (DEFAULT_CONFIRM, "method context: observations a ~/switch waits for the "
                                        "new segment's name to hold (0 = none)"),
    "window": (100, "steps of the sliding-window risk"),
    "log_every": (100, "log a line (and publish ~/stats) every this many observations "
                       "(0 = never)"),
    "score": ("joint", "pfa: joint (Eq. 5, P(alpha, pi)) or policy (actions given states)"),
    "alphabet": ("grid", "observation alphabet: grid, diff_drive or a YAML/JSON file; must be "
                         "the models'"),
    "obstacle_range": (DEFAULT_OBSTACLE_RANGE, "a sector reading at most this (m) is an "
                                               "obstacle"),
    "stamped_cmd_vel": (True, "true: TwistStamped paired by stamp; false: Twist paired with "
                              "the latest scan"),
    "stale_after": (2.0, "seconds of silence before a warning and a new trace (0 = never)"),
    "qos_depth": (1000, "depth of the reliable scan and cmd_vel subscriptions"),
    "best_effort": (False, "subscribe best effort (for sensor-data publishers)"),
    "pair_timeout": (10.0, "seconds a stamped scan waits for its command, and a command for "
                           "its scan, from its arrival; then it is counted unpaired"),
    "in_order": (True, "scan and cmd_vel each arrive in stamp order (one publisher each): "
                       "a message gives up at once what of the other topic waits with an "
                       "earlier stamp; false: it waits pair_timeout"),
    "max_pending": (10000, "most messages and pairs held waiting for a partner, per robot; "
                           "beyond, the oldest waiting message is counted unpaired"),
    "robots": ("", "recognise these robots in one process: [/robot1, /robot2] (NS/scan + "
                   "NS/cmd_vel each, outputs NS/recognize/...), or auto (every */scan + "
                   "*/cmd_vel pair, found as they appear); empty: this node's scan/cmd_vel"),
}
#: messages a callback takes from the queues before it lets the executor run timers again
DRAIN_LIMIT = 2000
#: messages of one kind fed while the other queue is empty before yielding to the executor
RUN_AHEAD = 4
#: distinct scans whose percept is memoised (the cache is emptied when it is full)
PERCEPT_CACHE = 4096
DROP_KEYS = ("unpaired_scans", "unpaired_commands", "duplicates", "late", "invalid", "lost")
#: seconds between looks at the ROS graph for new robots (``robots:=auto``)
DISCOVERY_PERIOD = 1.0
#: per robot, what it publishes: name -> (message type, QoS; None = reliable, ``qos_depth``)
OUTPUTS = {
    "risk": (Float64MultiArray, None),
    "window_risk": (Float64MultiArray, None),
    "labels": (String, LATCHED),
    "recognized": (String, LATCHED),
    "stats": (String, LATCHED),
    "switch": (String, LATCHED),
}
SCAN_TYPE_NAME = "sensor_msgs/msg/LaserScan"
COMMAND_TYPE_NAMES = {TwistStamped: "geometry_msgs/msg/TwistStamped",
                      Twist: "geometry_msgs/msg/Twist"}

# ---------------------------------------------------------------- CDR (XCDR1) reading
# A serialized message is a 4-byte encapsulation header (0x0000 big-endian CDR, 0x0001
# little-endian CDR; options 0) and the body; primitives are aligned to their size relative
# to the start of the body (offset 4 of the buffer).
_ORDER = {b"\x00\x01": "<", b"\x00\x00": ">"}
_U32 = {o: struct.Struct(o + "I") for o in "<>"}
_STAMP = {o: struct.Struct(o + "iI") for o in "<>"}
_SCAN_FIELDS = {o: struct.Struct(o + "7fI") for o in "<>"}   # angle_min .. range_max, len
_TWIST = {o: struct.Struct(o + "6d") for o in "<>"}     # linear x, y, z, angular x, y, z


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


def read_twist_stamped(buf: bytes) -> tuple[int, float, float, float]:
    """(stamp ns, linear.x, linear.y, angular.z) of a serialized geometry_msgs/TwistStamped."""
    order = _order(buf)
    stamp, offset = _header(buf, order)
    x, y, _, _, _, wz = _TWIST[order].unpack_from(buf, _align(offset, 8))
    return stamp, x, y, wz


def read_twist(buf: bytes) -> tuple[None, float, float, float]:
    """(None, linear.x, linear.y, angular.z) of a serialized geometry_msgs/Twist."""
    x, y, _, _, _, wz = _TWIST[_order(buf)].unpack_from(buf, 4)
    return None, x, y, wz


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
        pattern = {"context": "*.context.json", "run_grams": RUN_GRAMS_PATTERN}.get(
            method, f"*.model{model}.json")
        files = sorted(path.glob(pattern))
        if not files and method == "pfa":          # PFA files named otherwise
            files = [f for f in sorted(path.glob("*.json"))
                     if not f.name.endswith((".context.json", ".run_grams.json"))]
        if not files:
            tool = "train_classifier" if method == "run_grams" else "train"
            raise ModelFileError(f"model directory {spec!r} holds no {pattern} model files; "
                                 f"train some with 'ros2 run lfo_recognizer {tool}'")
        return files
    return [Path(part.strip()) for part in spec.split(",") if part.strip()]


def file_method(path: Path) -> str | None:
    """'context', 'pfa' or 'run_grams' from a model file's ``format`` field (None if
    unreadable: the loader then gives the one-line error)."""
    try:
        head = path.read_text(encoding="utf-8")[:200]
    except (OSError, UnicodeDecodeError):
        return None
    for method, fmt in (("context", "lfo-context"), ("pfa", "lfo-pfa"),
                        ("run_grams", "lfo-run-grams")):
        if f'"{fmt}"' in head:
            return method
    return None


def load_recognizer_models(p: dict, warn=print) -> tuple[str, list, str, str]:
    """(method, models, PFA score, description for the log) that the parameters ask for.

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
        if any(Path(spec).glob(RUN_GRAMS_PATTERN)):
            warn(f"model directory {spec!r} holds no *.context.json files; using its run "
                 f"n-gram classifier (method:=run_grams)")
            method = "run_grams"
        else:
            warn(f"model directory {spec!r} holds no *.context.json files; using its PFA "
                 f"files (method:=pfa, model:={model})")
            method = "pfa"
    paths = model_paths(spec, method, model)
    if not directory:
        found = {file_method(path) for path in paths} - {None}
        if len(found) > 1:
            raise ModelFileError("the model files mix kinds (context models, PFAs, run "
                                 "n-gram classifiers); pass one kind")
        method = found.pop() if found else method
    if method == "run_grams":
        if len(paths) != 1:
            raise ModelFileError(f"method run_grams takes one classifier file (it holds every "
                                 f"behaviour), not {len(paths)}: "
                                 f"{', '.join(p.name for p in paths)}")
        classifier = RunGramClassifier.load(paths[0])
        return method, [classifier], "", (f"a run n-gram classifier (n <= {classifier.n_max}, "
                                          f"{len(classifier.vocabulary_)} n-grams)")
    if method == "context":
        models = load_context_models(paths)
        shape = (f"chain mixtures of {len(models[0].chains)} chains"
                 if hasattr(models[0], "chains") else " < ".join(models[0].contexts))
        return method, models, "", f"{len(models)} context models ({shape})"
    score = choice("score", p["score"], SCORES)
    pfas = load_models(paths, model=model if directory else None)
    return method, pfas, score, f"{len(pfas)} PFAs of memory model {pfas[0].model}, score {score}"


def new_stream(method: str, models: list, window: int, score: str = ""
               ) -> RiskStream | ContextStream:
    """A fresh risk stream over ``models`` (what :func:`load_recognizer_models` gave)."""
    if method == "context":
        return open_stream(models, window=window)
    if method == "run_grams":
        return RunGramStream(models[0], window=window)
    return RiskStream(models, window=window, score=score)


def make_stream(p: dict, window: int, warn=print) -> tuple[RiskStream | ContextStream, str]:
    """The risk stream the parameters ask for, and its description for the log."""
    method, models, score, described = load_recognizer_models(p, warn)
    return new_stream(method, models, window, score), described


class RobotStream:
    """One robot's recognition in a :class:`RecognizeNode`: its two subscriptions, pairer,
    risk stream, outputs (``OUTPUTS``, one publisher each) and drop counts.

    ``ns`` None: the node's own robot (relative ``scan``/``cmd_vel``, outputs ``~/NAME``);
    otherwise a robot namespace ("" for the root): ``NS/scan``, ``NS/cmd_vel`` and outputs
    ``NS/<node name>/NAME``, as a single-robot node started under ``__ns:=NS`` publishes.
    """

    def __init__(self, node: RecognizeNode, ns: str | None):
        self.node = node
        self.ns = ns
        self.stream = node.create_stream()
        self.switch = (SwitchDetector(node.labels, node.switch_threshold,
                                      namer=StreamNamer(self.stream.models, self.stream),
                                      confirm=node.switch_confirm)
                       if node.method == "context" else None)
        self.pairer = ObservationPairer(stamped=node.stamped, pair_timeout=node.pair_timeout,
                                        max_pending=node.max_pending, in_order=node.in_order)
        self.last_observation = self.last_activity = time.monotonic()
        self.newest_scan = self.newest_command = -1  # stamps: activity is a new one
        self.observed_before_gaps = 0              # observations of traces ended by a gap
        self.gap_handled = False                   # the current silence was dealt with
        self.current: str | None = None
        self.invalid = 0
        self.lost = 0
        self.published: tuple | None = None        # the stats last published on stats
        self.matched = False                       # both subscriptions have had a publisher
        self.published_drops: tuple = (0,) * len(DROP_KEYS)
        self.tag = "" if ns is None else f"{ns or '/'}: "    # log prefix
        inputs = "" if ns is None else f"{ns}/"
        outputs = "~/" if ns is None else f"{ns}/{node.get_name()}/"
        self.outputs = {name: node.create_publisher(kind, outputs + name, qos or node.depth)
                        for name, (kind, qos) in OUTPUTS.items()}
        self.risk_pub = self.outputs["risk"]
        self.window_pub = self.outputs["window_risk"]
        self.recognized_pub = self.outputs["recognized"]
        self.scan_sub = node.create_subscription(
            LaserScan, inputs + "scan", self.on_scan, node.input_qos, raw=True,
            event_callbacks=SubscriptionEventCallbacks(message_lost=self.on_lost))
        self.cmd_sub = node.create_subscription(
            node.cmd_type, inputs + "cmd_vel", self.on_command, node.input_qos, raw=True,
            event_callbacks=SubscriptionEventCallbacks(message_lost=self.on_lost))
        self.outputs["labels"].publish(String(data=",".join(node.labels)))

    @property
    def observations(self) -> int:
        return self.observed_before_gaps + self.stream.steps

    # ----------------------------------------------------------------- callbacks
    def on_scan(self, buf: bytes, info: dict):
        self.drain(scan=self.parse_scan(buf, info))

    def on_command(self, buf: bytes, info: dict):
        self.drain(cmd=self.parse_command(buf, info))

    def on_lost(self, info):
        self.lost += info.total_count_change

    def on_timer(self, now: float):
        """Pairs no longer held by a message that waited ``pair_timeout`` are scored.
        Staleness: no new observation and no message with a new stamp for ``stale_after``
        s (re-sent scans of a lockstep sim whose driver died do not count). Complete pairs
        still held behind a missing message are scored first; then the trace ends, so
        nothing joins the two sides."""
        for obs in self.pairer.expire(now):
            self.observe(obs.percept, obs.action, obs.stamp_ns)
        if not self.matched and self.scan_sub.get_publisher_count() and \
                self.cmd_sub.get_publisher_count():
            self.matched = True
            if self.ns is not None:
                self.node.get_logger().info(f"{self.tag}scan and cmd_vel matched")
        stale_after = self.node.stale_after
        quiet = now - max(self.last_observation, self.last_activity)
        if stale_after <= 0 or self.gap_handled or quiet <= stale_after:
            return
        for obs in self.pairer.flush():
            self.observe(obs.percept, obs.action, obs.stamp_ns)
        if not self.stream.steps:
            return                        # no trace to end yet: keep watching
        self.gap_handled = True           # once per gap: later messages pair afresh
        self.node.get_logger().warning(
            f"{self.tag}no new observation for {stale_after:g} s after {self.stream.steps} "
            f"observations (recognized {self.current}); the next observation starts a "
            f"new trace. Pairing: {self.pairing()}")
        self.observed_before_gaps += self.stream.steps
        self.pairer.reset()
        self.stream.reset()
        if self.switch is not None:
            self.switch.reset()

    def on_stats_timer(self):
        stats = self.stats()
        if tuple(stats.values()) == self.published:
            return
        drops = tuple(stats[k] for k in DROP_KEYS)
        if drops != self.published_drops and any(drops):
            self.node.get_logger().warning(
                f"{self.tag}dropped: "
                + ", ".join(f"{k} {stats[k]}" for k in DROP_KEYS if stats[k])
                + f" (paired {stats['paired']})", throttle_duration_sec=5.0)
        self.publish_stats(stats)

    # ------------------------------------------------------------------- input
    def drain(self, scan=None, cmd=None):
        """Feed the pairer with ``scan``/``cmd`` and whatever else is queued on both
        subscriptions, merged in stamp order (in receive order: source timestamp, for plain
        Twist); never more than ``RUN_AHEAD`` of one kind while the other queue is empty, so
        one topic's burst does not keep the other (and the timers) waiting."""
        take_scan = self.scan_sub.handle.take_message
        take_cmd = self.cmd_sub.handle.take_message
        cmd_type = self.node.cmd_type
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
        node = self.node
        try:
            stamp, key, args = read_scan(buf)
            percept = node.percepts.get(key)
            if percept is None:
                percept = node.alphabet.percept(*args)
                if len(node.percepts) >= PERCEPT_CACHE:
                    node.percepts.clear()
                node.percepts[key] = percept
        except ObservationError as exc:
            self.reject(exc)
            return None
        except (RawFormatError, struct.error, ValueError):
            scan = deserialize_message(buf, LaserScan)
            stamp = stamp_to_ns(scan.header.stamp)
            try:
                percept = node.alphabet.percept_of_scan(scan)
            except ObservationError as exc:
                self.reject(exc)
                return None
        return (stamp if node.stamped else info["source_timestamp"]), stamp, percept

    def parse_command(self, buf: bytes, info: dict) -> tuple[int, int | None, int] | None:
        """(merge key, stamp ns or None, action) of a serialized command; None if rejected."""
        node = self.node
        try:
            stamp, x, y, wz = node.read_command(buf)
        except (RawFormatError, struct.error):
            msg = deserialize_message(buf, node.cmd_type)
            stamp = stamp_to_ns(msg.header.stamp) if node.stamped else None
            twist = msg.twist if node.stamped else msg
            x, y, wz = twist.linear.x, twist.linear.y, twist.angular.z
        try:
            action = node.alphabet.action(x, y, wz)
        except ObservationError as exc:
            self.reject(exc)
            return None
        return (stamp if node.stamped else info["source_timestamp"]), stamp, action

    def feed_scan(self, item: tuple[int, int, int]):
        now = time.monotonic()
        if item[1] > self.newest_scan:          # a re-sent scan (same stamp) is no activity
            self.newest_scan, self.last_activity = item[1], now
        order = None if self.node.stamped else item[0]      # source timestamp (Twist mode)
        for obs in self.pairer.add_scan(item[2], item[1], now, order):
            self.observe(obs.percept, obs.action, obs.stamp_ns)

    def feed_command(self, item: tuple[int, int | None, int]):
        now = time.monotonic()
        if item[0] > self.newest_command:
            self.newest_command, self.last_activity = item[0], now
        order = None if self.node.stamped else item[0]
        for obs in self.pairer.add_command(item[2], item[1], now, order):
            self.observe(obs.percept, obs.action, obs.stamp_ns)

    # ------------------------------------------------------------------- output
    def observe(self, percept: int, action: int, stamp_ns: int = 0):
        self.last_observation = time.monotonic()
        self.gap_handled = False
        stream = self.stream
        stream.update(percept, action)
        switch = (None if self.switch is None else
                  self.switch.update(stream.last_fixed_log_proba, percept, action))
        if switch is not None:
            text = switch.message(f"{stamp_ns // 1_000_000_000}.{stamp_ns % 1_000_000_000:09d}")
            self.outputs["switch"].publish(String(data=text))
            self.node.get_logger().info(f"{self.tag}switch: {text} (step {stream.steps})")
        risk = stream.risk
        header = self.node.array_header
        self.risk_pub.publish(header + risk.tobytes())
        if self.window_pub.get_subscription_count():    # a publish costs more than the PFAs
            self.window_pub.publish(header + stream.window_risk.tobytes())
        labels = self.node.labels
        label = labels[int(risk.argmin())]
        log_every = self.node.log_every
        logged = log_every and stream.steps % log_every == 0
        if label != self.current or logged:
            self.current = label
            self.recognized_pub.publish(String(data=label))
        if logged:
            ranked = sorted(zip(risk.tolist(), labels))
            self.node.get_logger().info(
                f"{self.tag}step {stream.steps}: "
                + " ".join(f"{n}={r:.3f}" for r, n in ranked)
                + f" -> {label} (window: {stream.recognized(windowed=True)})")
            self.publish_stats(self.stats())

    def reject(self, exc: Exception):
        self.invalid += 1
        self.node.get_logger().warning(
            f"{self.tag}{exc} ({self.invalid} messages rejected so far)",
            throttle_duration_sec=1.0)

    def stats(self) -> dict[str, int]:
        """The pairing and drop counts published on ``stats``."""
        s = self.pairer.stats
        return {"paired": s.paired, "unpaired_scans": s.unpaired_scans,
                "unpaired_commands": s.unpaired_commands,
                "duplicates": s.duplicate_scans + s.duplicate_commands, "late": s.late,
                "invalid": self.invalid, "lost": self.lost}

    def publish_stats(self, stats: dict[str, int]):
        self.published = tuple(stats.values())
        self.published_drops = tuple(stats[k] for k in DROP_KEYS)
        self.outputs["stats"].publish(String(data=json.dumps(stats, separators=(",", ":"))))

    def pairing(self) -> str:
        stats = {k: v for k, v in self.pairer.stats.as_dict().items() if v}
        if self.invalid:
            stats["invalid"] = self.invalid
        if self.lost:
            stats["lost"] = self.lost
        if self.pairer.pending:            # held for a partner (at most pair_timeout)
            stats["pending"] = self.pairer.pending
        return ", ".join(f"{k} {v}" for k, v in stats.items()) or "nothing yet"

    def summary(self) -> str:
        return (f"{self.tag}{self.observations} observations, recognized {self.current}; "
                f"pairing: {self.pairing()}")


class RecognizeNode(Node):
    """Streams each PFA's risk for the observed robot, or for each of ``robots``."""

    def __init__(self):
        super().__init__("recognize")
        p = declare_all(self, PARAMETERS)
        window = at_least("window", p["window"], 1)
        self.log_every = at_least("log_every", p["log_every"], 0)
        self.obstacle_range = at_least("obstacle_range", p["obstacle_range"], 0.0, strict=True)
        self.stale_after = at_least("stale_after", p["stale_after"], 0.0)
        self.pair_timeout = at_least("pair_timeout", p["pair_timeout"], 0.0, strict=True)
        self.max_pending = at_least("max_pending", p["max_pending"], 1)
        self.depth = at_least("qos_depth", p["qos_depth"], 1)
        self.stamped = p["stamped_cmd_vel"]
        self.in_order = p["in_order"]
        robots = robot_namespaces(p["robots"], self.get_namespace())
        self.alphabet = load_alphabet(p["alphabet"], self.obstacle_range)
        self.method, self.models, self.score, described = load_recognizer_models(
            p, self.get_logger().warning)
        for model in self.models:
            check_alphabet(getattr(model, "alphabet_", None), self.alphabet,
                           f"model {getattr(model, 'label', None) or '?'!r}",
                           (model.n_percepts_, model.n_actions_))
        self.window = window
        self.switch_threshold = at_least("switch_threshold", p["switch_threshold"], 0.0,
                                         strict=True)
        self.switch_confirm = at_least("switch_confirm", p["switch_confirm"], 0)
        model_stream = self.create_stream()
        self.labels = model_stream.labels
        # the models live as long as the node; a classifier's stream tables alone are ~10^5
        # tracked objects, and one full pass of the cyclic GC over them took 0.23 s (measured
        # on the bench's grid classifier), long enough to drop observations at 10k/s. Freeze
        # them out of its reach (gc.freeze, as distributed.py does for a Dask worker's models)
        gc.collect()
        gc.freeze()
        self.percepts: dict[bytes, int] = {}       # shared by every robot (one discretiser)
        self.cmd_type = TwistStamped if self.stamped else Twist
        self.read_command = read_twist_stamped if self.stamped else read_twist
        self.array_header = float64_array_header(len(self.labels))
        self.input_qos = QoSProfile(depth=self.depth, reliability=ReliabilityPolicy.BEST_EFFORT
                                    if p["best_effort"] else ReliabilityPolicy.RELIABLE)
        self.robots: dict[str | None, RobotStream] = {}
        self.discover = robots == "auto"
        for ns in ([None] if robots is None else [] if self.discover else robots):
            self.add_robot(ns)
        periods = [self.pair_timeout / 4, 0.5] + ([self.stale_after / 4]
                                                  if self.stale_after > 0 else [])
        self.timer = self.create_timer(min(periods), self.on_timer)
        self.stats_timer = self.create_timer(1.0, self.on_stats_timer)
        if self.discover:
            self.discovery_timer = self.create_timer(DISCOVERY_PERIOD, self.on_discovery)
        self.get_logger().info(
            f"{described} ({', '.join(self.labels)}), "
            f"alphabet {self.alphabet.name}, window {window}, "
            f"{'TwistStamped by stamp' if self.stamped else 'Twist with latest scan'}"
            + ("" if robots is None else
               ", robots: every */scan + */cmd_vel pair found" if self.discover else
               f", robots: {', '.join(ns or '/' for ns in robots)}"))

    def create_stream(self) -> RiskStream | ContextStream:
        """A new risk stream over the loaded models (one per robot)."""
        return new_stream(self.method, self.models, self.window, self.score)

    def add_robot(self, ns: str | None) -> RobotStream:
        try:
            robot = self.robots[ns] = RobotStream(self, ns)
        except (InvalidTopicNameException, InvalidNamespaceException) as exc:
            reason = str(exc).splitlines()[0].rstrip(":")
            raise ParameterError(f"parameter 'robots': {ns!r} is not a valid namespace "
                                 f"({reason})") from None
        return robot

    # ----------------------------------------------------------------- callbacks
    def on_timer(self):
        now = time.monotonic()
        for robot in list(self.robots.values()):
            robot.on_timer(now)

    def on_stats_timer(self):
        for robot in list(self.robots.values()):
            robot.on_stats_timer()

    def on_discovery(self):
        """``robots:=auto``: a robot for every NS with NS/scan and NS/cmd_vel of our types."""
        cmd_type = COMMAND_TYPE_NAMES[self.cmd_type]
        scans, commands = set(), set()
        for name, types in self.get_topic_names_and_types():
            if name.endswith("/scan") and SCAN_TYPE_NAME in types:
                scans.add(name[:-len("/scan")])
            elif name.endswith("/cmd_vel") and cmd_type in types:
                commands.add(name[:-len("/cmd_vel")])
        for ns in sorted((scans & commands) - set(self.robots)):
            self.add_robot(ns)
            self.get_logger().info(f"found robot {ns or '/'} ({ns}/scan + {ns}/cmd_vel)")


def robot_namespaces(spec: str, node_namespace: str) -> list[str] | str | None:
    """The ``robots`` parameter: None (the node's own robot), "auto", or absolute
    namespaces (a relative one is taken inside the node's namespace)."""
    spec = spec.strip().strip("[]").strip()
    if not spec:
        return None
    if spec == "auto":
        return spec
    base = node_namespace.rstrip("/")
    robots = []
    for part in spec.split(","):
        name = part.strip().strip("'\"").rstrip("/")
        if not name and part.strip() not in ("/", "'/'", '"/"'):
            raise ParameterError(f"parameter 'robots' has an empty entry: {spec!r}; give "
                                 f"namespaces like [/robot1, /robot2], or auto")
        ns = name if name.startswith("/") or not name else f"{base}/{name}"
        if ns in robots:
            raise ParameterError(f"parameter 'robots' names {ns or '/'} twice")
        robots.append(ns)
    return robots


def summarize(node: RecognizeNode) -> None:
    # not the node's logger: its rosout publisher is gone once a signal shut us down
    logger = rclpy.logging.get_logger(f"{node.get_logger().name}.summary")
    if not node.robots:
        logger.info("no robot found")
    for robot in node.robots.values():
        logger.info(robot.summary())


def main(args=None) -> int:
    return run_node("recognize", RecognizeNode, args, finish=summarize, parameters=PARAMETERS,
                    example="ros2 run lfo_recognizer recognize --ros-args -p models:="
                            "models/CRASH.model1.json,models/WALK.model1.json -p score:=policy")


if __name__ == "__main__":
    raise SystemExit(main())
