"""Bad input (issue 5, "Bad input"): each gives one clear line naming the problem and what to
do, a non-zero exit for tools and for nodes that cannot start, never a traceback; nodes that
are running keep running, count what they reject, and still work on good input afterwards.

* Bags given to ``train``, ``plot`` and ``fit`` (no DDS): truncated files, random bytes, an
  MCAP with another profile, missing or broken ``metadata.yaml``, a bag without the topics,
  a topic of the wrong type, an empty bag, undecodable CDR.
* Files and parameters of the nodes: malformed map files, unknown map / strategy names,
  model files of another version, truncated or tampered, models of different memory orders
  together, non-numeric or unparseable ``-p`` values.
* Messages, from a test node, to a running ``recognize``, ``strategy``, ``clone`` and
  ``sim``: LaserScans with NaN / ±inf / negative / empty ranges and broken angles, Twists
  with NaN, inf or all zeros, a command with no matching scan.
"""

from __future__ import annotations

import json
import math
import random
import shutil
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from conftest import wait_for
from geometry_msgs.msg import TwistStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import LaserScan
from std_msgs.msg import Float64MultiArray, String
from test_live_recognition import (  # noqa: F401  (fixtures)
    models,
    offline_policy_risk,
    rclpy_node,
)

from lfo_recognizer.bags import BagWriter
from lfo_recognizer.pfa import PFA
from lfo_recognizer.recognition import RiskStream, training_traces
from lfo_recognizer.run_grams import RunGramClassifier
from lfo_recognizer.traces import Trace
from roomba_sim.commands import ACTION_VELOCITIES

T0 = 1_700_000_000 * 10**9
DEEP = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
BEAMS_OF_BITS = (3, 0, 2, 1)        # the sim's 4 beams (right, up, left, down) -> percept bit


def error_lines(text: str) -> list[str]:
    return [line for line in text.splitlines()
            if "[ERROR]" in line or "[FATAL]" in line or " error: " in line
            or line.startswith("Traceback")]


def stamp(ns: int) -> Time:
    return Time(sec=ns // 10**9, nanosec=ns % 10**9)


def make_scan(stamp_ns: int, percept: int = 0, ranges=None, angle_min=0.0,
              angle_increment=math.pi / 2, angle_max=None) -> LaserScan:
    scan = LaserScan()
    scan.header.stamp = stamp(stamp_ns)
    scan.header.frame_id = "base_link"
    scan.angle_min, scan.angle_increment = angle_min, angle_increment
    scan.angle_max = 3 * math.pi / 2 if angle_max is None else angle_max
    scan.range_min, scan.range_max = 0.0, 100.0
    scan.ranges = ([0.5 if percept >> bit & 1 else 5.0 for bit in BEAMS_OF_BITS]
                   if ranges is None else [float(r) for r in ranges])
    return scan


def make_cmd(stamp_ns: int, action: int | None = None, x: float = 0.0,
             y: float = 0.0) -> TwistStamped:
    msg = TwistStamped()
    msg.header.stamp = stamp(stamp_ns)
    if action is not None:
        x, y = ACTION_VELOCITIES[action]
    msg.twist.linear.x, msg.twist.linear.y = x, y
    return msg


# ======================================================================== bags, CLI tools
def _good_bag(path: Path, n: int = 200, **kwargs) -> Path:
    rng = random.Random(0)
    with BagWriter(path, chunk_size=4096, **kwargs) as bag:
        bag.add_topic("/scan", "sensor_msgs/msg/LaserScan")
        bag.add_topic("/cmd_vel", "geometry_msgs/msg/TwistStamped")
        for i in range(n):
            t = T0 + i * 10**8
            bag.write_message("/scan", make_scan(t, rng.randrange(16)), t)
            bag.write_message("/cmd_vel", make_cmd(t, rng.randrange(4)), t + 1)
    return path


@pytest.fixture(scope="module")
def bad_bags(tmp_path_factory) -> dict[str, Path]:
    """name -> a bad bag (directory or .mcap file), all made from scratch here."""
    from mcap.writer import Writer
    root = tmp_path_factory.mktemp("bad_bags")
    good = _good_bag(root / "good")
    data = (good / "good_0.mcap").read_bytes()
    bags = {"good": good}

    def copy(name: str, content: bytes | None = None, meta: bool = True) -> Path:
        shutil.copytree(good, root / name)
        if content is not None:
            (root / name / "good_0.mcap").write_bytes(content)
        if not meta:
            (root / name / "metadata.yaml").unlink()
        bags[name] = root / name
        return root / name

    copy("cut in the middle", data[:len(data) // 2])
    copy("cut before the header", data[:12])
    copy("no metadata.yaml", meta=False)
    (copy("broken metadata.yaml") / "metadata.yaml").write_text(": : [\n")
    (copy("sqlite3 metadata.yaml") / "metadata.yaml").write_text(
        "rosbag2_bagfile_information:\n  storage_identifier: sqlite3\n")
    copy("zero bytes", b"")
    rand = random.Random(1)
    copy("random bytes", bytes(rand.randrange(256) for _ in range(5000)))
    copy("MCAP magic then random bytes",
         data[:8] + bytes(rand.randrange(256) for _ in range(5000)))
    (root / "ros1").mkdir()
    with open(root / "ros1" / "ros1_0.mcap", "wb") as f:
        writer = Writer(f)
        writer.start(profile="ros1", library="test")
        writer.finish()
    bags["another profile (ros1)"] = root / "ros1"
    with BagWriter(root / "odom_only") as bag:
        bag.add_topic("/odom", "nav_msgs/msg/Odometry")
    bags["without the topics"] = root / "odom_only"
    with BagWriter(root / "wrong_type") as bag:
        bag.add_topic("/scan", "std_msgs/msg/String")
        bag.add_topic("/cmd_vel", "geometry_msgs/msg/TwistStamped")
        bag.write_message("/scan", String(data="not a scan"), T0)
    bags["scan topic of the wrong type"] = root / "wrong_type"
    with BagWriter(root / "empty") as bag:
        bag.add_topic("/scan", "sensor_msgs/msg/LaserScan")
        bag.add_topic("/cmd_vel", "geometry_msgs/msg/TwistStamped")
    bags["empty bag"] = root / "empty"
    with BagWriter(root / "garbage_cdr") as bag:
        bag.add_topic("/scan", "sensor_msgs/msg/LaserScan")
        bag.add_topic("/cmd_vel", "geometry_msgs/msg/TwistStamped")
        for i in range(5):
            bag.write("/scan", b"\x00\x01\x00\x00" + bytes(rand.randrange(256)
                                                           for _ in range(60)), T0 + i)
            bag.write("/cmd_vel", b"\x00\x01\x00\x00" + b"\x07" * 3, T0 + i)
    bags["undecodable CDR"] = root / "garbage_cdr"
    return bags


#: bad bag -> a fragment of the one error line
BAG_ERRORS = {
    "cut before the header": "truncated or corrupt MCAP file before its header",
    "broken metadata.yaml": "not a rosbag2 metadata file",
    "sqlite3 metadata.yaml": "storage 'sqlite3' is not supported, only mcap; convert it",
    "zero bytes": "empty file (0 bytes)",
    "random bytes": "not an MCAP file (bad magic)",
    "MCAP magic then random bytes": "corrupt MCAP file",
    "another profile (ros1)": "MCAP profile 'ros1', expected 'ros2'",
    "without the topics": "no topic 'scan' in the bag; topics: /odom (nav_msgs/msg/Odometry)",
    "scan topic of the wrong type": "has type std_msgs/msg/String, expected "
                                    "sensor_msgs/msg/LaserScan; choose the scan topic with "
                                    "--scan-topic",
    "empty bag": "(empty bag)",
    "undecodable CDR": "do not decode as sensor_msgs/msg/LaserScan",
}


def run_tool(processes, tool: str, bag: Path, tmp_path: Path):
    pkg, args = {
        "train": ("lfo_recognizer", ["--label", "X", "--out", str(tmp_path / "models")]),
        "plot": ("lfo_recognizer", ["--out", str(tmp_path / "plot.png")]),
        "fit": ("lfo_cloner", ["--out", str(tmp_path / "learner.json")]),
    }[tool]
    started = time.monotonic()
    result = processes.run(pkg, tool, str(bag), *args, timeout=60)
    return result, time.monotonic() - started


@pytest.mark.parametrize("tool", ["train", "plot", "fit"])
@pytest.mark.parametrize("case", sorted(BAG_ERRORS))
def test_bad_bag_is_one_line_and_exit_2(processes, bad_bags, tmp_path, tool, case):
    result, elapsed = run_tool(processes, tool, bad_bags[case], tmp_path)
    out = result.stdout + result.stderr
    assert "Traceback" not in out, out
    assert result.returncode == 2, out
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, out
    assert lines[0].startswith(f"{tool}: error: ") and BAG_ERRORS[case] in lines[0], lines[0]
    assert elapsed < 10


@pytest.mark.parametrize("tool", ["train", "plot"])
def test_bags_that_still_read(processes, bad_bags, tmp_path, tool):
    """Documented decisions: no metadata.yaml is read from the .mcap (as `ros2 bag reindex`
    would); a file cut short gives every complete chunk and says so."""
    result, _ = run_tool(processes, tool, bad_bags["no metadata.yaml"], tmp_path)
    assert result.returncode == 0 and "200 steps" in result.stdout, result.stderr
    result, _ = run_tool(processes, tool, bad_bags["cut in the middle"], tmp_path)
    out = result.stdout + result.stderr
    assert result.returncode == 0 and "Traceback" not in out, out
    steps = int(out.split(" steps")[0].rsplit(" ", 1)[-1])
    assert 50 < steps < 200, out
    if tool == "train":
        assert "cut short" in out


#: bad arguments of train_classifier -> a fragment of its one error line
CLASSIFIER_ERRORS = {
    "one behaviour": (["--behaviour", "A", "{bag}"], "at least two behaviours"),
    "a name without bags": (["--behaviour", "A", "{bag}", "--behaviour", "B"],
                            "give its bags after the name"),
    "a behaviour twice": (["--behaviour", "A", "{bag}", "--behaviour", "A", "{bag}"],
                          "is given twice"),
    "a bad name": (["--behaviour", "A/B", "{bag}", "--behaviour", "C", "{bag}"],
                   "a name of letters, digits"),
    "not a .json": (["--behaviour", "A", "{bag}", "--behaviour", "B", "{bag}", "--out",
                     "{tmp}/model.txt"], "the file name must end in .json"),
    "n-max 0": (["--behaviour", "A", "{bag}", "--behaviour", "B", "{bag}", "--n-max", "0"],
                "--n-max 0: give at least 1"),
    "run-cap 0": (["--behaviour", "A", "{bag}", "--behaviour", "B", "{bag}", "--run-cap", "0"],
                  "--run-cap 0: give at least 1"),
    "a bad bag": (["--behaviour", "A", "{bad}", "--behaviour", "B", "{bag}"],
                  "corrupt MCAP file"),
}


@pytest.mark.parametrize("case", sorted(CLASSIFIER_ERRORS))
def test_train_classifier_bad_arguments_are_one_line(processes, bad_bags, tmp_path, case):
    args, fragment = CLASSIFIER_ERRORS[case]
    values = {"bag": str(bad_bags["no metadata.yaml"]), "tmp": str(tmp_path),
              "bad": str(bad_bags["MCAP magic then random bytes"])}
    args = [a.format_map(values) for a in args]
    if "--out" not in args:
        args += ["--out", str(tmp_path / "out" / "m.run_grams.json")]
    result = processes.run("lfo_recognizer", "train_classifier", *args, timeout=60)
    out = result.stdout + result.stderr
    assert "Traceback" not in out and result.returncode == 2, out
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("train_classifier: error: "), out
    assert fragment in lines[0], lines[0]
    assert not (tmp_path / "out").exists()


# ================================================================== node files / parameters
@pytest.fixture(scope="module")
def bad_files(tmp_path_factory, models) -> dict[str, str]:  # noqa: F811
    root = tmp_path_factory.mktemp("bad_files")
    good = (models / "RND_WALK.json").read_text()
    files = {}

    def write(name: str, text: str) -> str:
        (root / name).write_text(text)
        key = name.replace(".map", "_map").removesuffix(".json")
        files[key] = str(root / name)
        return files[key]

    write("short.map", "#####\n#...#\n#####\n")
    rows = ["#" * 60] + ["#" + "." * 58 + "#"] * 38 + ["#" * 60]
    write("letters.map", "\n".join(rows[:5] + ["#" + "x" * 58 + "#"] + rows[6:]) + "\n")
    write("open.map", "\n".join(rows[:5] + ["." * 60] + rows[6:]) + "\n")
    write("truncated.json", good[:len(good) // 2])
    document = json.loads(good)
    document["state_counts"][0][1] += 1                    # not re-signed: checksum fails
    write("tampered.json", json.dumps(document))
    document = json.loads(good)
    document["version"] = 2
    write("v2.json", json.dumps(document))
    write("pickle.json", "\x80\x04\x95\x05\x00\x00\x00\x00\x00\x00\x00K\x05.")
    PFA(model=3, label="RND_WALK").fit(training_traces(steps=300)["RND_WALK"]).save(
        root / "model3.json")
    rng = np.random.default_rng(0)
    PFA(model=1, label="TURTLE", alphabet="diff_drive").fit(
        Trace(rng.integers(0, 24, 300), rng.integers(0, 7, 300), 24, 7)).save(root / "diff.json")
    files["diff"] = str(root / "diff.json")
    # run n-gram classifiers: two of the grid (one file is all a recogniser takes), tampered
    grid = [Trace(rng.integers(0, 16, 200), rng.integers(0, 4, 200)) for _ in range(4)]
    for name in ("a", "b"):
        RunGramClassifier(n_max=2).fit(grid, ["P", "Q"] * 2).save(root / f"{name}.run_grams.json")
        files[f"grams_{name}"] = str(root / f"{name}.run_grams.json")
    document = json.loads((root / "a.run_grams.json").read_text())
    document["coef"][0][0] += 1.0
    (root / "tampered.run_grams.json").write_text(json.dumps(document))
    files["grams_tampered"] = str(root / "tampered.run_grams.json")
    files["models_dir"] = str(models)
    files["model1"] = str(models / "RND_WALK.json")
    files["model3"] = str(root / "model3.json")
    files["proc"] = "/proc/lfo_cannot_create_this"
    return files


NODE_CASES = {
    # id: (package, executable, [-p ...], fragment of the ERROR line)
    "sim unknown map": ("roomba_sim", "sim", ["map:=atlantis"],
                        "no map 'atlantis': give one of empty, messy_room"),
    "sim map too short": ("roomba_sim", "sim", ["map:={short_map}"],
                          "has 3 rows; a map needs exactly 40 rows"),
    "sim map bad character": ("roomba_sim", "sim", ["map:={letters_map}"],
                              "unknown character 'x'"),
    "sim map not closed": ("roomba_sim", "sim", ["map:={open_map}"], "is not closed"),
    "sim seed abc": ("roomba_sim", "sim", ["seed:=abc"], "'seed' must be an integer"),
    "sim rate_hz abc": ("roomba_sim", "sim", ["rate_hz:=abc"], "'rate_hz' must be a number"),
    "sim unknown mode": ("roomba_sim", "sim", ["mode:=warp"], "choose one of lockstep, rate"),
    "sim start on the grid": ("roomba_sim", "sim", ["start:=random"],
                              "'start' is for world:=diff_drive"),
    "sim start in a wall": ("roomba_sim", "sim", ["world:=diff_drive", "backend:=numpy",
                                                  "start:=0.1,5,0"], "outside the room"),
    "sim start not a pose": ("roomba_sim", "sim", ["world:=diff_drive", "backend:=numpy",
                                                   "start:=north"], "is not '', 'random'"),
    "sim unparseable -p": ("roomba_sim", "sim", ["seed:=[1,"], "cannot parse the command line"),
    "strategy unknown": ("roomba_sim", "strategy", ["strategy:=MOONWALK"],
                         "unknown strategy 'MOONWALK'; choose one of WALK"),
    "strategy seed abc": ("roomba_sim", "strategy", ["seed:=abc"], "'seed' must be an integer"),
    "strategy range nan": ("roomba_sim", "strategy", ["obstacle_range:=.nan"],
                           "'obstacle_range' must be a number"),
    "recognize model version 2": ("lfo_recognizer", "recognize", ["models:={v2}"],
                                  "has model file version 2; this lfo_recognizer reads "
                                  "version 1"),
    "recognize truncated model": ("lfo_recognizer", "recognize", ["models:={truncated}"],
                                  "is not valid JSON (truncated?)"),
    "recognize tampered model": ("lfo_recognizer", "recognize", ["models:={tampered}"],
                                 "fails its checksum"),
    "recognize pickle bytes": ("lfo_recognizer", "recognize", ["models:={pickle}"],
                               "not valid JSON"),
    "recognize mixed memory models": ("lfo_recognizer", "recognize",
                                      ["models:={model1},{model3}"],
                                      "mix memory models [1, 3]"),
    "recognize window abc": ("lfo_recognizer", "recognize",
                             ["models:={model1}", "window:=abc"],
                             "'window' must be an integer"),
    "recognize unknown score": ("lfo_recognizer", "recognize",
                                ["models:={model1}", "score:=vibes"], "choose one of"),
    "recognize robot twice": ("lfo_recognizer", "recognize",
                              ["models:={model1}", "robots:=[/r1, /r1]"], "names /r1 twice"),
    "recognize bad robot namespace": ("lfo_recognizer", "recognize",
                                      ["models:={model1}", "robots:=[/robot 1]"],
                                      "'/robot 1' is not a valid namespace"),
    "recognize pair_timeout 0": ("lfo_recognizer", "recognize",
                                 ["models:={model1}", "pair_timeout:=0"],
                                 "'pair_timeout' is 0.0; it must be finite and > 0"),
    "recognize unknown alphabet": ("lfo_recognizer", "recognize",
                                   ["models:={model1}", "alphabet:=turtle"],
                                   "no alphabet 'turtle': give a preset (grid, diff_drive)"),
    "recognize grid model, diff_drive alphabet": (
        "lfo_recognizer", "recognize", ["models:={model1}", "alphabet:=diff_drive"],
        "was trained with alphabet 'grid' (16 percepts"),
    "recognize diff_drive model, grid alphabet": (
        "lfo_recognizer", "recognize", ["models:={diff}"],
        "was trained with alphabet 'diff_drive' (24 percepts"),
    "clone grid model, diff_drive alphabet": (
        "lfo_cloner", "clone", ["model:={model1}", "alphabet:=diff_drive"],
        "was trained with alphabet 'grid'"),
    "clone diff_drive model, grid alphabet": (
        "lfo_cloner", "clone", ["model:={diff}"], "pass -p alphabet:=diff_drive"),
    "recognize run_grams, none in the directory": (
        "lfo_recognizer", "recognize", ["models:={models_dir}", "method:=run_grams"],
        "holds no *.run_grams.json model files"),
    "recognize two classifiers": (
        "lfo_recognizer", "recognize", ["models:={grams_a},{grams_b}"],
        "method run_grams takes one classifier file"),
    "recognize tampered classifier": (
        "lfo_recognizer", "recognize", ["models:={grams_tampered}"], "fails its checksum"),
    "recognize classifier and PFA together": (
        "lfo_recognizer", "recognize", ["models:={grams_a},{model1}"], "mix kinds"),
    "clone no model": ("lfo_cloner", "clone", [], "parameter 'model' is empty"),
    "clone truncated model": ("lfo_cloner", "clone", ["model:={truncated}"],
                              "not JSON (truncated?)"),
    "clone tampered model": ("lfo_cloner", "clone", ["model:={tampered}"],
                             "fails its checksum"),
    "clone model version 2": ("lfo_cloner", "clone", ["model:={v2}"], "version 2"),
    "clone seed abc": ("lfo_cloner", "clone", ["model:={model1}", "seed:=abc"],
                       "'seed' must be an integer"),
    "record chunk_seconds abc": ("lfo_recognizer", "record", ["chunk_seconds:=abc"],
                                 "'chunk_seconds' must be a number"),
    "record topics 5": ("lfo_recognizer", "record", ["topics:=5"],
                        "'topics' must be a list of strings"),
    "record unknown type": ("lfo_recognizer", "record",
                            ["topics:=[scan]", "types:=[nope/msg/Nope]"],
                            "message type nope/msg/Nope is not installed"),
    "record unwritable bag": ("lfo_recognizer", "record", ["bag:={proc}"],
                              "cannot create the bag"),
    "record unparseable -p": ("lfo_recognizer", "record", ["topics:=[a"],
                              "cannot parse the command line"),
}


@pytest.mark.parametrize("case", list(NODE_CASES))
def test_bad_file_or_parameter_stops_the_node(processes, bad_files, tmp_path, case):
    package, exe, params, fragment = NODE_CASES[case]
    args = ["--ros-args"]
    for p in params:
        args += ["-p", p.format_map(bad_files)]
    started = time.monotonic()
    result = processes.run(package, exe, *args, timeout=20, cwd=tmp_path)
    elapsed = time.monotonic() - started
    out = result.stdout + result.stderr
    assert "Traceback" not in out, out
    assert result.returncode == 2, out
    errors = error_lines(out)
    if "unparseable" in case:       # rcl prints its own line first; ours names the argument
        assert errors[0].endswith("[rcl]: Failed to parse global arguments"), out
        errors = errors[1:]
    assert len(errors) == 1, out
    assert fragment in errors[0], errors[0]
    assert elapsed < 5, f"{elapsed:.1f} s"
    assert not any(tmp_path.iterdir()) or case == "record unwritable bag", \
        f"left files behind: {list(tmp_path.iterdir())}"


# ============================================================== messages to running nodes
class Publisher:
    """A test robot: publishes scan / cmd_vel; hears ~/risk and (``listen_cmd``) cmd_vel."""

    def __init__(self, node, listen_cmd: bool = False):
        self.node = node
        self.scan = node.create_publisher(LaserScan, "scan", DEEP)
        self.cmd = node.create_publisher(TwistStamped, "cmd_vel", DEEP)
        self.risks: list[list[float]] = []
        self.commands: list[TwistStamped] = []
        self.subs = [node.create_subscription(Float64MultiArray, "recognize/risk",
                                              lambda m: self.risks.append(list(m.data)), DEEP)]
        if listen_cmd:
            self.subs.append(node.create_subscription(
                TwistStamped, "cmd_vel", lambda m: self.commands.append(m), DEEP))

    def close(self):
        for entity in self.subs:
            self.node.destroy_subscription(entity)
        self.node.destroy_publisher(self.scan)
        self.node.destroy_publisher(self.cmd)


def warn_lines(text: str, fragment: str) -> list[str]:
    return [line for line in text.splitlines() if "[WARN]" in line and fragment in line]


def test_recognize_survives_bad_messages(processes, models, rclpy_node):  # noqa: F811
    pub = Publisher(rclpy_node)
    try:
        recognize = processes.start("lfo_recognizer", "recognize", ros_args=[
            "-p", f"models:={models}", "-p", "score:=policy", "-p", "log_every:=500",
            "-p", "stale_after:=1.0"])
        wait_for(lambda: pub.scan.get_subscription_count() and pub.cmd.get_subscription_count()
                 and pub.subs[0].get_publisher_count(), timeout=30,
                 what="recognize to subscribe and publish")
        t = T0
        accepted = []                  # (percept, action) recognize must score, stamp order

        def step(scan=None, cmd=None, expect=None):
            nonlocal t
            t += 10**6
            if scan is not None:
                pub.scan.publish(make_scan(t, **scan))
            if cmd is not None:
                pub.cmd.publish(make_cmd(t, **cmd))
            if expect is not None:
                accepted.append(expect)

        good_cmd = {"action": 3}
        # rejected scans (their good command stays unpaired)
        step({"ranges": []}, good_cmd)
        step({"angle_increment": 0.0}, good_cmd)
        step({"angle_min": math.nan}, good_cmd)
        step({"angle_increment": math.inf}, good_cmd)
        # rejected commands (their good scan stays unpaired)
        step({"percept": 5}, {"x": math.nan})
        step({"percept": 5}, {"x": 0.0, "y": 0.0})
        step({"percept": 5}, {"y": -math.inf})
        # a command with no scan
        step(None, good_cmd)
        # valid scans read by REP 117: NaN ignored, +inf free, -inf obstacle, negative and
        # beyond range_max ignored; angle_max is not used (angle_min + i * increment is)
        step({"ranges": [math.nan] * 4}, good_cmd, (0, 3))
        step({"ranges": [math.inf] * 4}, good_cmd, (0, 3))
        step({"ranges": [-math.inf] * 4}, good_cmd, (15, 3))
        step({"ranges": [-1.0, 0.5, -0.2, 0.5]}, good_cmd, (3, 3))
        step({"ranges": [0.5, 500.0, 0.5, 500.0]}, good_cmd, (12, 3))
        step({"percept": 9, "angle_max": -7.0}, {"action": 0}, (9, 0))
        # good steps: 8 newer stamps make the pairer give up on the messages still waiting
        # (its reorder window) and release the pairs above
        for _ in range(8):
            step({"percept": 6}, {"action": 1}, (6, 1))
        wait_for(lambda: warn_lines(processes.output(recognize), "starts a new trace"),
                 timeout=5, what="recognize to go stale after the bad burst")
        assert recognize.poll() is None
        pfas = [PFA.load(p) for p in sorted(models.glob("*.json"))]
        stream = RiskStream(pfas, score="policy")
        for percept, action in accepted:
            stream.update(percept, action)
        assert len(pub.risks) == len(accepted), pub.risks
        np.testing.assert_allclose(pub.risks[-1], stream.risk, rtol=1e-9)

        # then a good stream (paced like a robot): recognised, scored from scratch
        expected, result = offline_policy_risk(models, "RND_CRASH", 2)
        percepts, actions = result.percepts[0], result.actions[0]
        before = len(pub.risks)
        for i, (x, y) in enumerate(zip(percepts.tolist(), actions.tolist())):
            step({"percept": x}, {"action": y})
            if i % 200 == 199:
                wait_for(lambda i=i: len(pub.risks) >= before + i - 50, timeout=20,
                         what="recognize to keep up")
        wait_for(lambda: len(pub.risks) == before + len(percepts), timeout=20,
                 what="every good step scored")
        labels = [p.label for p in pfas]
        live = dict(zip(labels, pub.risks[-1]))
        for name, value in expected.items():
            assert live[name] == pytest.approx(value, rel=1e-9, abs=1e-12), name
        assert labels[int(np.argmin(pub.risks[-1]))] == "RND_CRASH"

        out = processes.output(recognize)
        rejected = warn_lines(out, "rejected so far")
        assert 1 <= len(rejected) <= 2, "rejections are logged, throttled"
        assert processes.interrupt(recognize) == 0
        out = processes.output(recognize)
        assert "Traceback" not in out and error_lines(out) == [], out
        (summary,) = [line for line in out.splitlines() if "observations, recognized" in line]
        for counted in ("invalid 7", "unpaired_scans 3", "unpaired_commands 5"):
            assert counted in summary, summary
    finally:
        pub.close()


BAD_SCANS = [{"ranges": []}, {"angle_min": math.nan}, {"angle_increment": 0.0}]


@pytest.mark.parametrize("driver", ["strategy", "clone"])
def test_driver_skips_bad_scans(processes, models, rclpy_node, driver):  # noqa: F811
    """strategy / clone answer no broken scan, warn (throttled), and answer the next one."""
    pub = Publisher(rclpy_node, listen_cmd=True)
    try:
        if driver == "strategy":
            proc = processes.start("roomba_sim", "strategy", ros_args=[
                "-p", "strategy:=CRASH"])
        else:
            proc = processes.start("lfo_cloner", "clone", ros_args=[
                "-p", f"model:={models / 'CRASH.json'}"])
        wait_for(lambda: pub.scan.get_subscription_count() and pub.subs[1].get_publisher_count(),
                 timeout=30, what=f"{driver} to match")
        primer, good = T0, T0 + 100
        # it answers once it sees our cmd_vel subscription: re-send a first good scan (as
        # the lockstep sim does) until it is answered
        wait_for(lambda: pub.scan.publish(make_scan(primer)) or pub.commands, timeout=10,
                 interval=0.2, what=f"{driver} to answer a first scan")
        for i, bad in enumerate(BAD_SCANS, start=1):
            pub.scan.publish(make_scan(primer + i, **bad))
        pub.scan.publish(make_scan(good, percept=0))
        wait_for(lambda: good in {stamp_ns(c) for c in pub.commands}, timeout=10,
                 what=f"{driver} to answer the good scan after the bad ones")
        answered = {stamp_ns(c) for c in pub.commands}
        assert answered == {primer, good}, answered
        assert proc.poll() is None
        assert processes.interrupt(proc, signal.SIGINT) == 0
        out = processes.output(proc)
        assert "Traceback" not in out and error_lines(out) == [], out
        assert 1 <= len(warn_lines(out, "scan not answered")) <= 2, out
    finally:
        pub.close()


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def test_sim_stays_put_on_bad_commands(processes, rclpy_node):  # noqa: F811
    """NaN, inf and zero commands answering the current scan are steps that stay put; a
    command for no scan is stale; the sim keeps running and reports both counts."""
    pub = Publisher(rclpy_node)
    scans: list[LaserScan] = []
    sub = rclpy_node.create_subscription(LaserScan, "scan", scans.append, DEEP)
    try:
        sim = processes.start("roomba_sim", "sim", ros_args=[
            "-p", "map:=empty", "-p", "max_steps:=4", "-p", "wait_subscribers:=1",
            "-p", "republish_period:=30.0"])
        wait_for(lambda: scans, timeout=30, what="the first scan")
        wait_for(lambda: pub.cmd.get_subscription_count(), timeout=10, what="sim's cmd_vel")
        pub.cmd.publish(make_cmd(12345, action=3))          # answers no scan: stale
        for n, bad in enumerate([{"x": math.nan}, {"y": math.inf}, {}], start=1):
            pub.cmd.publish(make_cmd(stamp_ns(scans[-1]), **bad))
            wait_for(lambda n=n: len(scans) > n, timeout=10, what=f"scan {n + 1}")
        pub.cmd.publish(make_cmd(stamp_ns(scans[-1]), action=3))
        assert sim.wait(timeout=10) == 0
        out = processes.output(sim)
        assert "Traceback" not in out and error_lines(out) == [], out
        assert "1 stale and 3 bad commands" in out, out
        assert 1 <= len(warn_lines(out, "staying put")) <= 2, out
        assert len({tuple(s.ranges) for s in scans}) == 1, "a bad command moved the robot"
        assert len(scans) == 4
    finally:
        rclpy_node.destroy_subscription(sub)
        pub.close()



def test_recognize_flushes_pending_pairs_when_stale(processes, models, rclpy_node):  # noqa: F811
    pub = Publisher(rclpy_node)
    try:
        recognize = processes.start("lfo_recognizer", "recognize", ros_args=[
            "-p", f"models:={models}", "-p", "stale_after:=0.5"])
        wait_for(lambda: pub.scan.get_subscription_count() and pub.cmd.get_subscription_count()
                 and pub.subs[0].get_publisher_count(), timeout=30,
                 what="recognize to subscribe and publish")
        pub.scan.publish(make_scan(T0 + 1, percept=3))        # never answered
        pub.scan.publish(make_scan(T0 + 2, percept=5))
        pub.cmd.publish(make_cmd(T0 + 2, action=2))            # complete, behind T0 + 1
        wait_for(lambda: len(pub.risks) == 1, timeout=5,
                 what="the complete pair to be scored once the stream went stale")
        assert processes.interrupt(recognize) == 0
        assert "unpaired_scans 1" in processes.output(recognize)
    finally:
        pub.close()
