"""rosbag2 (Jazzy) MCAP bags: writing, reading, and extracting (x, y) traces.

The one module of the project that knows CDR and the MCAP/rosbag2 layout (see docs/bags.md).

Writing (:class:`BagWriter`): a bag directory ``<bag>/<bag>_0.mcap`` + ``metadata.yaml``
(version 9, storage ``mcap``, ``ros_distro: jazzy``). Inside the file: profile ``ros2``, one
``ros2msg`` schema per type (the .msg text, every nested dependency after a line of 80 ``=``
and ``MSG: pkg/msg/Type``), channel encoding ``cdr`` with channel metadata
``offered_qos_profiles`` (and ``topic_type_hash``), zstd chunks closed at least every
``chunk_seconds`` and flushed to the OS (so a SIGKILL loses at most that much), and on close
the summary, a Statistics record, a ``rosbag2`` Metadata record and the final
``metadata.yaml``. ``metadata.yaml`` is also rewritten (atomically) about once a second while
recording, so even a killed recording leaves a bag directory that tools can find.

Reading (:class:`BagReader`, :func:`read_messages`): a bag directory (with or without
``metadata.yaml``: without it, the directory's ``*.mcap`` files are read in split order, as
``ros2 bag reindex`` would) or a lone ``.mcap`` file. Files are streamed record by record, so a
file cut short by a crash (no summary, partial last chunk) yields every message of its complete
chunks and is flagged ``truncated``, not rejected.

Traces (:func:`read_traces`): one trace per bag, built with the shared observation pipeline
(an :class:`~lfo_recognizer.alphabets.Alphabet`, ``grid`` by default: ``discretize_scan``,
``twist_to_action``;
:class:`~lfo_recognizer.observations.ObservationPairer`): for ``geometry_msgs/msg/TwistStamped``
command topics the whole bag's scans and commands are paired by stamp
(:func:`~lfo_recognizer.observations.pair_by_stamp`, however late a command was logged); for
plain ``geometry_msgs/msg/Twist`` a command pairs with the latest scan before it in the bag's
receive order. The kind is chosen from the topic's type in the bag. Messages are deserialised
with rclpy; results are memoised on the message bytes after the stamp (the pipeline does not
look at stamps or frame ids), which changes nothing but the speed.
"""

from __future__ import annotations

import functools
import io
import json
import os
import re
import struct
import time
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from lfo_recognizer.alphabets import Alphabet, load_alphabet
from lfo_recognizer.observations import (
    DEFAULT_OBSTACLE_RANGE,
    ObservationError,
    ObservationPairer,
    PairingStats,
    observations_to_trace,
    pair_by_stamp,
)
from lfo_recognizer.traces import Trace
from roomba_sim.errors import LfoError
from roomba_sim.interrupts import uninterrupted

SCAN_TYPE = "sensor_msgs/msg/LaserScan"
TWIST_STAMPED_TYPE = "geometry_msgs/msg/TwistStamped"
TWIST_TYPE = "geometry_msgs/msg/Twist"
COMMAND_TYPES = (TWIST_STAMPED_TYPE, TWIST_TYPE)
METADATA_VERSION = 9
DEFAULT_CHUNK_SECONDS = 0.5
DEFAULT_CHUNK_SIZE = 256 * 1024
PRIMITIVE_TYPES = frozenset(
    "bool byte char float32 float64 int8 uint8 int16 uint16 int32 uint32 int64 uint64 "
    "string wstring".split())
_MEMO_LIMIT = 1 << 16
_MEMOS: dict[tuple, dict[bytes, int | None]] = {}
_YAML_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class BagError(LfoError):
    """A bag cannot be written or read (missing, not MCAP, wrong profile, topic or type)."""


# --------------------------------------------------------------------------- schemas / QoS
def _msg_file(type_name: str) -> Path:
    pkg, _, name = _split_type(type_name)
    candidates = []
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
        try:
            candidates.append(Path(get_package_share_directory(pkg)))
        except (PackageNotFoundError, ValueError, LookupError):
            pass
    except ImportError:  # pragma: no cover - ament_index_python ships with the ROS wheels
        pass
    import sys
    candidates.append(Path(sys.prefix) / "share" / pkg)
    for share in candidates:
        path = share / "msg" / f"{name}.msg"
        if path.is_file():
            return path
    raise BagError(f"no .msg definition found for {type_name}; is the package {pkg} installed "
                   f"(share/{pkg}/msg/{name}.msg on AMENT_PREFIX_PATH)?")


def _split_type(type_name: str) -> tuple[str, str, str]:
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(parts):
        raise BagError(f"bad message type name {type_name!r}; expected pkg/msg/Type")
    return parts[0], parts[1], parts[2]


def _dependencies(text: str, package: str) -> list[str]:
    deps = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        base = re.sub(r"\[.*\]$", "", line.split()[0]).split("<=")[0]   # drop [N], <=N
        if base in PRIMITIVE_TYPES:
            continue
        if "/" in base:
            pkg, name = base.split("/", 1)[0], base.rsplit("/", 1)[-1]
        elif base == "Header":
            pkg, name = "std_msgs", "Header"
        else:
            pkg, name = package, base
        deps.append(f"{pkg}/msg/{name}")
    return deps


@functools.cache
def message_definition(type_name: str) -> str:
    """The ``ros2msg`` schema text of a type: its .msg file, then every nested dependency."""
    pkg, _, name = _split_type(type_name)
    full = f"{pkg}/msg/{name}"
    main = _msg_file(full).read_text()
    parts, seen, todo = [main], {full}, _dependencies(main, pkg)
    while todo:
        dep = todo.pop(0)
        if dep in seen:
            continue
        seen.add(dep)
        text = _msg_file(dep).read_text()
        parts.append("=" * 80 + f"\nMSG: {dep}\n" + text)
        todo += _dependencies(text, dep.split("/")[0])
    return "\n".join(p.rstrip("\n") for p in parts) + "\n"


def get_message(type_name: str):
    """The Python message class of ``pkg/msg/Type`` (what rosidl_runtime_py would give)."""
    import importlib
    pkg, sub, name = _split_type(type_name)
    try:
        return getattr(importlib.import_module(f"{pkg}.{sub}"), name)
    except (ImportError, AttributeError):
        raise BagError(f"message type {type_name} is not installed; cannot deserialise it"
                       ) from None


@functools.cache
def type_hash(type_name: str) -> str:
    """The RIHS01 type hash of a type from its installed type description, or ''."""
    try:
        path = _msg_file(type_name).with_suffix(".json")
        return json.loads(path.read_text())["type_hashes"][0]["hash_string"]
    except (BagError, OSError, KeyError, IndexError, ValueError):
        return ""


_TIME_KEYS = ("deadline", "lifespan", "liveliness_lease_duration")


def qos_dict(reliability: str = "reliable", durability: str = "volatile", depth: int = 1000,
             history: str = "keep_last") -> dict:
    """An ``offered_qos_profiles`` entry (rosbag2 v9 spelling; zero durations = default)."""
    entry = {"history": history, "depth": int(depth), "reliability": reliability,
             "durability": durability}
    for key in _TIME_KEYS:
        entry[key] = {"sec": 0, "nsec": 0}
    entry["liveliness"] = "automatic"
    entry["avoid_ros_namespace_conventions"] = False
    return {k: entry[k] for k in ("history", "depth", "reliability", "durability", "deadline",
                                  "lifespan", "liveliness", "liveliness_lease_duration",
                                  "avoid_ros_namespace_conventions")}


def qos_to_dict(profile) -> dict:
    """An rclpy ``QoSProfile`` as an ``offered_qos_profiles`` entry."""
    def policy(value) -> str:
        name = getattr(value, "name", str(value))
        return name.lower()

    def duration(value) -> dict:
        ns = int(getattr(value, "nanoseconds", 0))
        return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}

    entry = qos_dict(policy(profile.reliability), policy(profile.durability),
                     int(profile.depth), policy(profile.history))
    for key in _TIME_KEYS:
        entry[key] = duration(getattr(profile, key))
    entry["liveliness"] = policy(profile.liveliness)
    entry["avoid_ros_namespace_conventions"] = bool(profile.avoid_ros_namespace_conventions)
    return entry


# --------------------------------------------------------------------------- writing
@dataclass
class _Topic:
    name: str
    type: str
    channel_id: int
    qos: list[dict]
    hash: str
    count: int = 0


class BagWriter:
    """Writes a rosbag2-compatible MCAP bag directory; see the module docstring.

    ``add_topic`` once per topic, then ``write(topic, cdr_bytes, log_time_ns)`` (or
    ``write_message`` for message objects); ``close()`` (or the context manager) finishes it.
    """

    def __init__(self, path: str | os.PathLike, chunk_seconds: float = DEFAULT_CHUNK_SECONDS,
                 chunk_size: int = DEFAULT_CHUNK_SIZE, compression: str = "zstd"):
        from mcap.writer import CompressionType, Writer
        self.path = Path(path)
        if self.path.suffix == ".mcap":
            raise BagError(f"{self.path}: give a bag directory name, not a .mcap file name")
        if self.path.exists() and (not self.path.is_dir() or any(self.path.iterdir())):
            raise BagError(f"{self.path} already exists; choose another bag name or remove it")
        if not (chunk_seconds > 0):
            raise BagError("chunk_seconds must be positive")
        kinds = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                 "none": CompressionType.NONE, "": CompressionType.NONE}
        if compression not in kinds:
            raise BagError(f"unknown compression {compression!r}; choose zstd, lz4 or none")
        self.file_name = f"{self.path.name}_0.mcap"
        self.chunk_seconds = float(chunk_seconds)
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            self._stream = open(self.path / self.file_name, "wb")
        except OSError as exc:
            raise BagError(f"{self.path}: cannot create the bag ({exc.strerror or exc}); "
                           f"choose a writable location") from None
        self._writer = Writer(self._stream, chunk_size=chunk_size,
                              compression=kinds[compression])
        self._writer.start(profile="ros2", library="lfo_recognizer.bags")
        self._stream.flush()
        self._topics: dict[str, _Topic] = {}
        self._schemas: dict[str, int] = {}
        self._chunk_opened: float | None = None
        self._last_metadata = 0.0
        self._metadata_dirty = False
        self._start: int | None = None
        self._end = 0
        self.closed = False
        self._write_metadata()

    # ------------------------------------------------------------------ topics
    def add_topic(self, name: str, type_name: str, qos: Sequence[dict] | None = None) -> None:
        """Declare a topic: its full name, its type (pkg/msg/Type) and offered QoS profiles."""
        if name in self._topics:
            if self._topics[name].type != type_name:
                raise BagError(f"topic {name} already added with type {self._topics[name].type}")
            return
        pkg, _, tname = _split_type(type_name)
        type_name = f"{pkg}/msg/{tname}"
        if type_name not in self._schemas:
            self._schemas[type_name] = self._writer.register_schema(
                type_name, "ros2msg", message_definition(type_name).encode())
        qos = [dict(q) for q in (qos if qos is not None else [qos_dict()])]
        digest = type_hash(type_name)
        metadata = {"offered_qos_profiles": _dump_yaml(qos) if qos else ""}
        if digest:
            metadata["topic_type_hash"] = digest
        cid = self._writer.register_channel(name, "cdr", self._schemas[type_name], metadata)
        self._topics[name] = _Topic(name, type_name, cid, qos, digest)

    @property
    def topics(self) -> dict[str, str]:
        return {t.name: t.type for t in self._topics.values()}

    # ---------------------------------------------------------------- messages
    def write(self, topic: str, data: bytes, log_time_ns: int | None = None,
              publish_time_ns: int | None = None) -> None:
        """Append one serialised (CDR) message received at ``log_time_ns`` (default: now)."""
        entry = self._topics.get(topic)
        if entry is None:
            raise BagError(f"topic {topic} was not added to the bag; call add_topic first")
        if self.closed:
            raise BagError(f"bag {self.path} is closed")
        t = time.time_ns() if log_time_ns is None else int(log_time_ns)
        with uninterrupted():          # a Ctrl-C mid-record would leave half of it in the file
            self._writer.add_message(entry.channel_id, t, bytes(data),
                                     t if publish_time_ns is None else int(publish_time_ns),
                                     sequence=entry.count)
            entry.count += 1
            self._metadata_dirty = True
            self._start = t if self._start is None else min(self._start, t)
            self._end = max(self._end, t)
            now = time.monotonic()
            if self._chunk_opened is None:
                self._chunk_opened = now
            elif now - self._chunk_opened >= self.chunk_seconds:
                self.flush()

    def write_message(self, topic: str, msg, log_time_ns: int | None = None) -> None:
        """Serialise a message object with rclpy and append it."""
        from rclpy.serialization import serialize_message
        self.write(topic, serialize_message(msg), log_time_ns)

    def flush_if_due(self) -> None:
        """Close the open chunk if it is older than ``chunk_seconds`` (call from a timer)."""
        if self.closed:
            return
        now = time.monotonic()
        with uninterrupted():
            if self._chunk_opened is not None and now - self._chunk_opened >= self.chunk_seconds:
                self.flush()
            elif self._metadata_dirty and now - self._last_metadata >= 1.0:
                self._write_metadata()

    def flush(self) -> None:
        """Close the open chunk and hand everything written so far to the OS."""
        if self.closed:
            return
        finalize = getattr(self._writer, "_Writer__finalize_chunk", None)   # mcap 1.x
        with uninterrupted():
            if finalize is not None:
                finalize()
            self._stream.flush()
            self._chunk_opened = None
            if time.monotonic() - self._last_metadata >= 1.0:
                self._write_metadata()

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self._topics.values())

    # ------------------------------------------------------------------- close
    def close(self) -> None:
        """Write the summary, Statistics, footer and the final metadata.yaml."""
        if self.closed:
            return
        with uninterrupted():
            info = self._bag_info()
            self._writer.add_metadata("rosbag2", {"serialized_metadata": _dump_yaml(info)})
            self._writer.finish()
            self._stream.close()
            self.closed = True
            self._write_metadata()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _bag_info(self) -> dict:
        start = self._start or 0
        duration = max(0, self._end - start)
        count = self.message_count
        return {
            "version": METADATA_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {"topic_metadata": {"name": t.name, "type": t.type,
                                    "serialization_format": "cdr",
                                    "offered_qos_profiles": t.qos,
                                    "type_description_hash": t.hash},
                 "message_count": t.count}
                for t in self._topics.values()],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [self.file_name],
            "files": [{"path": self.file_name,
                       "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration},
                       "message_count": count}],
            "custom_data": {},
            "ros_distro": "jazzy",
        }

    def _write_metadata(self) -> None:
        self._last_metadata = time.monotonic()
        self._metadata_dirty = False
        tmp = self.path / "metadata.yaml.tmp"
        tmp.write_text(_dump_yaml({"rosbag2_bagfile_information": self._bag_info()}))
        os.replace(tmp, self.path / "metadata.yaml")


def _dump_yaml(data) -> str:
    return yaml.safe_dump(data, default_flow_style=False, sort_keys=False)


# --------------------------------------------------------------------------- reading
@dataclass
class TopicInfo:
    """A topic found in a bag."""

    name: str
    type: str
    message_count: int = 0


@dataclass
class RawMessage:
    """One message as stored: topic, type, receive/publish time (ns) and CDR bytes."""

    topic: str
    type: str
    log_time: int
    publish_time: int
    data: bytes


def _index_of(path: Path) -> tuple[int, str]:
    m = re.search(r"_(\d+)\.mcap$", path.name)
    return (int(m.group(1)) if m else -1, path.name)


class BagReader:
    """Reads a bag directory or a lone .mcap file; see the module docstring."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.truncated = False
        self.has_metadata = False
        if not self.path.exists():
            raise BagError(f"{self.path}: no such bag (expected a bag directory or a .mcap file)")
        if self.path.is_dir():
            meta = self.path / "metadata.yaml"
            if meta.is_file():
                self.has_metadata = True
                self.files = self._files_from_metadata(meta)
            else:
                # Decision (docs/bags.md): no metadata.yaml (a killed recorder, a copied file)
                # is not an error; read the directory's .mcap files in split order.
                self.files = sorted(self.path.glob("*.mcap"), key=_index_of)
                if not self.files:
                    raise BagError(f"{self.path}: not a bag: no metadata.yaml and no .mcap file")
        else:
            self.files = [self.path]
        self._topics: dict[str, TopicInfo] | None = None

    def _files_from_metadata(self, meta: Path) -> list[Path]:
        try:
            info = yaml.load(meta.read_text(), Loader=_YAML_LOADER)[
                "rosbag2_bagfile_information"]
        except (yaml.YAMLError, KeyError, TypeError) as exc:
            raise BagError(f"{meta}: not a rosbag2 metadata file ({exc.__class__.__name__})"
                           ) from None
        storage = info.get("storage_identifier", "")
        if storage != "mcap":
            raise BagError(f"{self.path}: storage {storage!r} is not supported, only mcap; "
                           f"convert it with `ros2 bag convert`")
        if info.get("compression_mode"):
            raise BagError(f"{self.path}: file-compressed bags ({info.get('compression_format')}"
                           f") are not supported; decompress with `ros2 bag convert`")
        files = [self.path / p for p in info.get("relative_file_paths") or []]
        missing = [str(f) for f in files if not f.is_file()]
        if missing:
            raise BagError(f"{self.path}: metadata.yaml lists missing file(s) "
                           f"{', '.join(missing)}")
        if not files:
            raise BagError(f"{self.path}: metadata.yaml lists no files")
        return files

    # ------------------------------------------------------------------ topics
    @property
    def topics(self) -> dict[str, TopicInfo]:
        """Every topic of the bag with its type and message count (summary, else a scan)."""
        if self._topics is None:
            topics: dict[str, TopicInfo] = {}
            for path in self.files:
                summary = self._summary(path)
                if summary is None:
                    for channel, *_ in self._stream(path, None):
                        info = topics.setdefault(channel[0], TopicInfo(*channel))
                        info.message_count += 1
                    continue
                counts = summary.statistics.channel_message_counts if summary.statistics else {}
                for cid, channel in summary.channels.items():
                    schema = summary.schemas.get(channel.schema_id)
                    info = topics.setdefault(channel.topic, TopicInfo(
                        channel.topic, schema.name if schema else ""))
                    info.message_count += counts.get(cid, 0)
            self._topics = topics
        return self._topics

    def _summary(self, path: Path):
        from mcap.exceptions import McapError
        from mcap.reader import SeekingReader
        with open(path, "rb") as f:
            self._check_magic(path, f)
            try:
                reader = SeekingReader(f)
                self._check_profile(path, reader.get_header().profile)
                return reader.get_summary()
            except BagError:
                raise
            except (McapError, struct.error, ValueError, OSError, EOFError):
                return None

    @staticmethod
    def _check_magic(path: Path, f) -> None:
        head = f.read(8)
        f.seek(0)
        if head != b"\x89MCAP0\r\n":
            if not head:
                raise BagError(f"{path}: empty file (0 bytes); not an MCAP bag")
            raise BagError(f"{path}: not an MCAP file (bad magic); only rosbag2 MCAP bags "
                           f"are supported")

    @staticmethod
    def _check_profile(path: Path, profile: str) -> None:
        if profile != "ros2":
            raise BagError(f"{path}: MCAP profile {profile!r}, expected 'ros2' (a ROS 2 bag)")

    # ---------------------------------------------------------------- messages
    def resolve(self, topic: str) -> TopicInfo:
        """The bag topic a (possibly relative) name denotes: exact, '/name', or one '*/name'."""
        topics = self.topics
        if topic in topics:
            return topics[topic]
        if not topic.startswith("/"):
            if "/" + topic in topics:
                return topics["/" + topic]
            matches = [t for t in topics if t.endswith("/" + topic)]
            if len(matches) == 1:
                return topics[matches[0]]
            if len(matches) > 1:
                raise BagError(f"{self.path}: topic name {topic!r} is ambiguous "
                               f"({', '.join(sorted(matches))}); give the full name")
        listing = ", ".join(f"{t.name} ({t.type})" for t in topics.values()) or "none"
        raise BagError(f"{self.path}: no topic {topic!r} in the bag; topics: {listing}")

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[RawMessage]:
        """Every message (of ``topics``, resolved as in :meth:`resolve`) in file order."""
        wanted = None if topics is None else {self.resolve(t).name for t in topics}
        for path in self.files:
            for (topic, type_name), log_time, publish_time, data in self._stream(path, wanted):
                yield RawMessage(topic, type_name, log_time, publish_time, data)

    def _stream(self, path: Path, wanted: set[str] | None, with_messages: bool = True):
        """((topic, type), log_time, publish_time, data) of every message in file order.

        Records are parsed here (index and summary records skipped, chunks decompressed with
        zstandard/lz4, schema and channel records decoded by mcap's record classes), which
        is several times faster than mcap's per-record objects. A file cut short yields every
        message whose bytes are complete (a cut chunk is decompressed as far as it goes) and
        sets ``truncated``.
        """
        import lz4.frame
        import zstandard
        from mcap.records import Channel, Schema

        schemas: dict[int, str] = {}
        channels: dict[int, tuple[str, str] | None] = {}
        header_seen = footer_seen = False
        unpack_header = struct.Struct("<BQ").unpack
        unpack_message = struct.Struct("<HIQQ").unpack_from

        def on_schema(record) -> None:
            schemas[record.id] = record.name

        def on_channel(record) -> None:
            if record.message_encoding != "cdr":
                raise BagError(f"{path}: topic {record.topic} is encoded as "
                               f"{record.message_encoding!r}; only cdr is supported")
            channels[record.id] = ((record.topic, schemas.get(record.schema_id, ""))
                                   if wanted is None or record.topic in wanted else None)

        def chunk_messages(chunk):
            data = chunk.data
            complete = True
            if chunk.compression == "zstd":
                try:
                    data = zstandard.ZstdDecompressor().decompress(
                        data, max_output_size=chunk.uncompressed_size)
                except zstandard.ZstdError:
                    data = zstandard.ZstdDecompressor().decompressobj().decompress(data)
            elif chunk.compression == "lz4":
                try:
                    data = lz4.frame.decompress(data)
                except RuntimeError:
                    data = lz4.frame.LZ4FrameDecompressor().decompress(data)
            elif chunk.compression:
                raise BagError(f"{path}: chunk compression {chunk.compression!r} is not "
                               f"supported (zstd, lz4 or none)")
            if len(data) < chunk.uncompressed_size:
                complete = False
            view, off, end = memoryview(data), 0, len(data)
            unpack_record = struct.Struct("<BQ").unpack_from
            while off + 9 <= end:
                opcode, length = unpack_record(data, off)
                body = off + 9
                if body + length > end:
                    complete = False
                    break
                if opcode == 0x05:                               # Message
                    cid, _, log_time, publish_time = unpack_message(data, body)
                    channel = channels.get(cid)
                    if channel is not None:
                        yield channel, log_time, publish_time, bytes(view[body + 22:
                                                                          body + length])
                elif opcode in (0x03, 0x04):                     # Schema, Channel
                    from mcap.data_stream import ReadDataStream
                    sub = ReadDataStream(io.BytesIO(data[body:body + length]))
                    (on_schema if opcode == 0x03 else on_channel)(
                        (Schema if opcode == 0x03 else Channel).read(sub))
                off = body + length
            if not complete:
                self.truncated = True

        from mcap.exceptions import McapError
        corrupt = (struct.error, UnicodeDecodeError, ValueError, EOFError, IndexError,
                   KeyError, McapError, zstandard.ZstdError,
                   RuntimeError)                                        # lz4 raises RuntimeError
        with open(path, "rb") as f:
            self._check_magic(path, f)
            file_size = os.fstat(f.fileno()).st_size
            f.seek(8)
            read, tell = f.read, f.tell
            try:
                while True:
                    head = read(9)
                    if len(head) < 9:
                        if not header_seen:
                            raise BagError(f"{path}: truncated or corrupt MCAP file before its "
                                           f"header")
                        if head or not footer_seen:
                            self.truncated = True
                        break
                    opcode, length = unpack_header(head)
                    if not header_seen and opcode != 0x01:
                        raise BagError(f"{path}: corrupt MCAP file: no header record first")
                    if opcode in _SKIPPED_OPCODES:         # indexes, summary: not needed here
                        if length > file_size - tell():
                            self.truncated = True          # runs past the end: cut short
                            break
                        f.seek(length, os.SEEK_CUR)
                        continue
                    # a length past the end of the file: a cut (or corrupt) file; never
                    # allocate more than the file holds
                    body = read(min(length, max(0, file_size - tell())))
                    if opcode == 0x06:                     # Chunk
                        if len(body) < 41:
                            self.truncated = True
                            break
                        _, _, size, _, clen = struct.unpack_from("<QQQII", body)
                        compression = body[32:32 + clen].decode()
                        (dlen,) = struct.unpack_from("<Q", body, 32 + clen)
                        data = body[40 + clen:40 + clen + dlen]
                        yield from chunk_messages(_RawChunk(compression, data, size))
                        if len(body) < length or len(data) < dlen:
                            self.truncated = True
                            break
                        continue
                    if len(body) < length:
                        if not header_seen:
                            raise BagError(f"{path}: truncated or corrupt MCAP file before "
                                           f"its header")
                        self.truncated = True
                        break
                    if opcode == 0x01:                     # Header
                        (plen,) = struct.unpack_from("<I", body)
                        self._check_profile(path, body[4:4 + plen].decode(errors="replace"))
                        header_seen = True
                    elif opcode in (0x03, 0x04):           # Schema, Channel
                        from mcap.data_stream import ReadDataStream
                        sub = ReadDataStream(io.BytesIO(body))
                        (on_schema if opcode == 0x03 else on_channel)(
                            (Schema if opcode == 0x03 else Channel).read(sub))
                    elif opcode == 0x05:                   # Message outside chunks
                        cid, _, log_time, publish_time = unpack_message(body, 0)
                        channel = channels.get(cid)
                        if channel is not None:
                            yield channel, log_time, publish_time, body[22:]
                    elif opcode == 0x02:                   # Footer
                        footer_seen = True
                        break
            except corrupt as exc:
                raise BagError(f"{path}: corrupt MCAP file near byte {tell()} "
                               f"({exc.__class__.__name__}); it cannot be read as a rosbag2 "
                               f"bag (re-record or re-copy it)") from None


@dataclass
class _RawChunk:
    compression: str
    data: bytes
    uncompressed_size: int


#: Message index, chunk index, attachment (index), statistics, metadata (index), summary
#: offset, data end: records that message streaming does not need.
_SKIPPED_OPCODES = frozenset({0x07, 0x08, 0x09, 0x0A, 0x0B, 0x0C, 0x0D, 0x0E, 0x0F})


def read_messages(bag_path: str | os.PathLike,
                  topics: Iterable[str] | None = None) -> Iterator[RawMessage]:
    """Every message of a bag directory or lone .mcap (optionally only ``topics``)."""
    return BagReader(bag_path).messages(topics)


# --------------------------------------------------------------------------- traces
@dataclass
class BagTraceStats:
    """What extracting one bag's trace saw."""

    path: str
    scan_topic: str
    cmd_topic: str
    cmd_type: str
    scans: int = 0
    commands: int = 0
    truncated: bool = False
    undecodable: int = 0            # messages whose CDR bytes do not decode (counted invalid)
    pairing: PairingStats = field(default_factory=PairingStats)

    @property
    def steps(self) -> int:
        return self.pairing.paired

    def summary(self) -> str:
        p = self.pairing
        text = (f"{self.path}: {p.paired} steps from {self.scans} scans + {self.commands} "
                f"{self.cmd_type.rsplit('/', 1)[-1]} ({'stamped' if self.stamped else 'latest'}"
                f" pairing); unpaired {p.unpaired_scans} scans / {p.unpaired_commands} commands"
                f", duplicates {p.duplicate_scans + p.duplicate_commands}, late {p.late}, "
                f"invalid {p.invalid}"
                + (f" ({self.undecodable} undecodable)" if self.undecodable else ""))
        return text + (" [file cut short: read up to the last complete chunk]"
                       if self.truncated else "")

    @property
    def stamped(self) -> bool:
        return self.cmd_type == TWIST_STAMPED_TYPE


#: memo value of a message whose bytes do not deserialise
_UNDECODABLE = object()


def _stamp_reader(data: bytes):
    """(sec, nanosec) of a message that starts with a std_msgs/Header (CDR after 4-byte head)."""
    return struct.unpack_from("<iI" if data[1] & 1 else ">iI", data, 4)


def expand_bag_paths(paths: Iterable[str | os.PathLike]) -> list[Path]:
    """Bags named by ``paths``: bag directories, .mcap files, or directories of bags."""
    out: list[Path] = []
    for p in map(Path, paths):
        if not p.exists():
            raise BagError(f"{p}: no such bag or directory")
        if p.is_file() or (p / "metadata.yaml").is_file() or any(p.glob("*.mcap")):
            out.append(p)
            continue
        subs = sorted(d for d in p.iterdir()
                      if d.is_dir() and ((d / "metadata.yaml").is_file() or any(d.glob("*.mcap"))))
        if not subs:
            raise BagError(f"{p}: not a bag, nor a directory of bags (no metadata.yaml or "
                           f".mcap file in it or its subdirectories)")
        out += subs
    return out


def extract_observations(bag: str | os.PathLike | BagReader, scan_topic: str = "scan",
                         cmd_topic: str = "cmd_vel",
                         obstacle_range: float = DEFAULT_OBSTACLE_RANGE,
                         alphabet: Alphabet | str | None = None):
    """(observations, BagTraceStats) of one bag, in receive order; see the module docstring.

    ``alphabet`` (default ``grid``, whose threshold ``obstacle_range`` sets) discretises.
    """
    from rclpy.serialization import deserialize_message

    alphabet = load_alphabet(alphabet, obstacle_range)
    alphabet_key = json.dumps(alphabet.to_dict(), sort_keys=True)
    reader = bag if isinstance(bag, BagReader) else BagReader(bag)
    scan = reader.resolve(scan_topic)
    cmd = reader.resolve(cmd_topic)
    if scan.type != SCAN_TYPE:
        raise BagError(f"{reader.path}: topic {scan.name} has type {scan.type}, expected "
                       f"{SCAN_TYPE}; choose the scan topic with --scan-topic")
    if cmd.type not in COMMAND_TYPES:
        raise BagError(f"{reader.path}: topic {cmd.name} has type {cmd.type}, expected "
                       f"{' or '.join(COMMAND_TYPES)}; choose it with --cmd-topic")
    if scan.name == cmd.name:
        raise BagError(f"{reader.path}: scan and command topics are both {scan.name}")
    stamped = cmd.type == TWIST_STAMPED_TYPE
    stats = BagTraceStats(str(reader.path), scan.name, cmd.name, cmd.type)
    # whole-bag pairing: no timeout, no bound (both streams are at hand, in stamp order)
    pairer = ObservationPairer(stamped=stamped, pair_timeout=None, max_pending=None,
                               stats=stats.pairing)
    scan_cls, cmd_cls = get_message(SCAN_TYPE), get_message(cmd.type)
    # memos shared by every bag read in this process: (setting, CDR endianness) -> bytes -> value
    percept_memos = [_MEMOS.setdefault(("scan", alphabet_key, e), {}) for e in (0, 1)]
    action_memos = [_MEMOS.setdefault((cmd.type, alphabet_key, e), {}) for e in (0, 1)]
    observations = []
    stamped_scans: list[tuple[int, int]] = []      # stamped: paired by stamp after reading
    stamped_commands: list[tuple[int, int]] = []

    undecodable = _UNDECODABLE

    def percept_of(data: bytes):
        try:
            return alphabet.percept_of_scan(deserialize_message(data, scan_cls))
        except ObservationError:
            return None
        except RuntimeError:                # rclpy's RMWError: not valid CDR of the type
            return undecodable

    def action_of(data: bytes):
        try:
            return alphabet.action_of_twist(deserialize_message(data, cmd_cls))
        except ObservationError:
            return None
        except RuntimeError:
            return undecodable

    missing = object()
    try:
        for path in reader.files:
            for (topic, _), _, _, data in reader._stream(path, {scan.name, cmd.name}):
                if topic == scan.name:
                    stats.scans += 1
                    key = data[12:]                 # everything after the header's stamp
                    percepts = percept_memos[data[1] & 1]
                    percept = percepts.get(key, missing)
                    if percept is missing:
                        percept = percept_of(data)
                        if len(percepts) < _MEMO_LIMIT:
                            percepts[key] = percept
                    if percept is None or percept is undecodable:
                        stats.pairing.invalid += 1
                        stats.undecodable += percept is undecodable
                        continue
                    sec, nsec = _stamp_reader(data)
                    if stamped:
                        stamped_scans.append((sec * 1_000_000_000 + nsec, percept))
                    else:
                        observations += pairer.add_scan(percept, sec * 1_000_000_000 + nsec)
                else:
                    stats.commands += 1
                    key = data[12:] if stamped else data[4:]
                    actions = action_memos[data[1] & 1]
                    action = actions.get(key, missing)
                    if action is missing:
                        action = action_of(data)
                        if len(actions) < _MEMO_LIMIT:
                            actions[key] = action
                    if action is None or action is undecodable:
                        stats.pairing.invalid += 1
                        stats.undecodable += action is undecodable
                        continue
                    if stamped:
                        sec, nsec = _stamp_reader(data)
                        stamped_commands.append((sec * 1_000_000_000 + nsec, action))
                    else:
                        observations += pairer.add_command(action)
    except struct.error:
        raise BagError(f"{reader.path}: a message on {scan.name} or {cmd.name} is too short "
                       f"to be valid CDR") from None
    observations += (pair_by_stamp(stamped_scans, stamped_commands, pairer) if stamped
                     else pairer.flush())
    stats.truncated = reader.truncated
    if stats.scans == 0 and stats.commands == 0:
        raise BagError(f"{reader.path}: the bag holds no messages on {scan.name} or {cmd.name}"
                       f" (empty bag)")
    if stats.undecodable and not observations:
        raise BagError(f"{reader.path}: {stats.undecodable} message(s) on {scan.name} / "
                       f"{cmd.name} do not decode as {scan.type} / {cmd.type} (corrupt data or "
                       f"another definition of the type) and no step is left; re-record the bag")
    return observations, stats


def read_traces(paths: str | os.PathLike | Iterable[str | os.PathLike],
                scan_topic: str = "scan", cmd_topic: str = "cmd_vel",
                obstacle_range: float = DEFAULT_OBSTACLE_RANGE,
                alphabet: Alphabet | str | None = None
                ) -> tuple[list[Trace], list[BagTraceStats]]:
    """One (x, y) trace per bag of ``paths`` (bags, .mcap files or directories of bags), over
    ``alphabet`` (default ``grid``; ``obstacle_range`` is its threshold)."""
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    alphabet = load_alphabet(alphabet, obstacle_range)
    traces, stats = [], []
    for path in expand_bag_paths(paths):
        observations, st = extract_observations(path, scan_topic, cmd_topic, alphabet=alphabet)
        traces.append(observations_to_trace(observations, alphabet))
        stats.append(st)
    return traces, stats
