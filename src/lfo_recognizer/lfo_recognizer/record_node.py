"""``ros2 run lfo_recognizer record``: record a robot's topics into a rosbag2 MCAP bag.

Parameters
    bag (string, default ``bag_<YYYYmmdd_HHMMSS>``): output bag directory.
    topics (string array, default scan, cmd_vel, obstacles, odom, map): topic names, relative
        names resolved in the node's namespace (``-r __ns:=/robot1`` records /robot1/scan ...).
    types (string array, default empty): optional ``pkg/msg/Type`` per topic, in the order of
        ``topics`` ('' = learn it from the graph). Known types are subscribed at once, before
        any publisher exists; others when their topic first appears in the graph.
    chunk_seconds (double, default 0.5): the open chunk is written to disk at least this often,
        so a SIGKILL loses at most about that much.
    compression (string, default zstd): chunk compression (zstd, lz4 or none).

Every topic gets a raw (serialised) subscription; the CDR bytes go straight into the bag,
never deserialised. QoS: ``map`` reliable + transient_local depth 1, others reliable depth
1000; a topic whose publishers all offer best effort is subscribed best effort (a reliable
subscription would not match them). The bag records the publishers' offered QoS, as
``ros2 bag record`` does. SIGINT/SIGTERM close the bag properly (summary, metadata.yaml), exit 0.
"""

from __future__ import annotations

import sys
import time

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from lfo_recognizer.bags import BagWriter, get_message, qos_to_dict
from roomba_sim.errors import LfoError
from roomba_sim.node_params import ParameterError, at_least, choice, declare_all, run_node

DEFAULT_TOPICS = ["scan", "cmd_vel", "obstacles", "odom", "map"]
LATCHED = {"map"}
PARAMETERS = {
    "bag": ("", "output bag directory (must not exist, or be empty); '' = bag_<YYYYmmdd_HHMMSS>"),
    "topics": (DEFAULT_TOPICS, "topics to record; relative names resolve in the node's "
                               "namespace"),
    "types": ([""], "optional pkg/msg/Type per topic, same order ('' = learn it from the "
                    "graph)"),
    "chunk_seconds": (0.5, "close + flush the open chunk at least this often (s)"),
    "compression": ("zstd", "zstd, lz4 or none"),
}
EXAMPLE = 'ros2 run lfo_recognizer record --ros-args -p bag:=run1 -p "topics:=[scan, cmd_vel]"'


class Recorder(Node):
    """Subscribes raw to each topic and appends every message to a BagWriter."""

    def __init__(self):
        super().__init__("record")
        # typed with one-line errors (node_params), never rclpy's traceback for -p x:=abc
        p = declare_all(self, PARAMETERS)
        bag = p["bag"] or time.strftime("bag_%Y%m%d_%H%M%S")
        names, types = p["topics"], p["types"]
        chunk_seconds = at_least("chunk_seconds", p["chunk_seconds"], 0.0, strict=True)
        compression = choice("compression", p["compression"], ("zstd", "lz4", "none"))
        if not names:
            raise ParameterError("parameter 'topics' is empty; give the topics to record, "
                                 "e.g. -p \"topics:=[scan, cmd_vel]\"")
        for type_name in types:
            if type_name:
                get_message(type_name)     # a bad type fails before the bag directory exists
        self.bag = BagWriter(bag, chunk_seconds=chunk_seconds, compression=compression)
        self._pending = {self.resolve_topic_name(n): (n.rsplit("/", 1)[-1] in LATCHED,
                                                      types[i] if i < len(types) else "")
                         for i, n in enumerate(names)}
        self._subscriptions_by_topic = {}
        self.get_logger().info(f"recording {', '.join(self._pending)} into {self.bag.path}/")
        self._subscribe_known()
        self._discovery_timer = self.create_timer(0.1, self._discover)
        self._flush_timer = self.create_timer(min(chunk_seconds / 2, 0.25),
                                              self.bag.flush_if_due)

    # -------------------------------------------------------------- subscribing
    def _subscribe_known(self) -> None:
        for topic, (latched, type_name) in list(self._pending.items()):
            if type_name:
                self._subscribe(topic, type_name, latched, publishers=[])

    def _discover(self) -> None:
        if not self._pending:
            return
        graph = dict(self.get_topic_names_and_types())
        for topic, (latched, _) in list(self._pending.items()):
            if topic in graph:
                types = graph[topic]
                if len(types) > 1:
                    self.get_logger().warning(f"{topic} has several types {types}; "
                                              f"recording {types[0]}")
                try:
                    self._subscribe(topic, types[0], latched,
                                    self.get_publishers_info_by_topic(topic))
                except LfoError as exc:
                    self.get_logger().error(f"not recording {topic}: {exc}")
                    self._pending.pop(topic, None)

    def _subscribe(self, topic: str, type_name: str, latched: bool, publishers) -> None:
        msg_type = get_message(type_name)
        qos = QoSProfile(depth=1 if latched else 1000)
        qos.reliability = ReliabilityPolicy.RELIABLE
        qos.durability = DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE
        offered = [p.qos_profile for p in publishers]
        if offered and all(p.reliability == ReliabilityPolicy.BEST_EFFORT for p in offered):
            qos.reliability = ReliabilityPolicy.BEST_EFFORT
        if offered and any(p.durability != DurabilityPolicy.TRANSIENT_LOCAL for p in offered):
            qos.durability = DurabilityPolicy.VOLATILE
        self.bag.add_topic(topic, type_name, [qos_to_dict(p) for p in offered]
                           or [qos_to_dict(qos)])
        write = self.bag.write
        self._subscriptions_by_topic[topic] = self.create_subscription(
            msg_type, topic, lambda data, topic=topic: write(topic, data), qos, raw=True)
        del self._pending[topic]
        self.get_logger().info(f"subscribed {topic} [{type_name}]")

    # ------------------------------------------------------------------ closing
    def close(self) -> None:
        if not self.bag.closed:
            self.bag.close()
            counts = ", ".join(f"{t.name} {t.count}" for t in self.bag._topics.values())
            # printed: after SIGINT/SIGTERM the context (and the rosout publisher) is gone
            print(f"[{self.get_logger().name}]: closed {self.bag.path}/: "
                  f"{self.bag.message_count} messages "
                  f"({counts or 'no topics seen'})", file=sys.stderr, flush=True)


def main(args=None) -> int:
    return run_node("record", Recorder, args, finish=lambda node: node.close(),
                    parameters=PARAMETERS, example=EXAMPLE)


if __name__ == "__main__":
    raise SystemExit(main())
