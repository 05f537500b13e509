"""Faults, with real node processes over DDS (issue 5, "Faults").

* SIGINT and SIGTERM to every node (sim, strategy, record, recognize, clone) while data is
  flowing: exit 0, no line at ERROR level, no traceback, the process group empty afterwards,
  and the recorder's bag finalised (summary with statistics, final ``metadata.yaml``).
* ``sim`` or ``strategy`` SIGKILLed and restarted under a running ``recognize``: it keeps
  running, warns once ``stale_after`` seconds pass without a new observation, and the risk
  after the restart is exactly the risk of the post-restart steps alone (nothing joined
  across the gap; its step counter restarts).
* ``recognize`` started after the robot: it scores a contiguous tail of the stream, from the
  next observation on, exactly as offline scoring of that tail.
* ``recognize`` started before any model file is readable: one ERROR line, exit 2, quickly.

(SIGKILL of the recorder is in test_record_train.py.)  A ``witness`` rclpy node in the test
process subscribes scan / cmd_vel / recognize's ~/risk, so every check compares the node's
output with an offline computation on exactly the messages that were on the wire.
"""

from __future__ import annotations

import os
import re
import signal
import threading
import time

import numpy as np
import pytest
import yaml
from conftest import wait_for
from geometry_msgs.msg import TwistStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import LaserScan
from std_msgs.msg import Float64MultiArray
from test_live_recognition import models, rclpy_node  # noqa: F401  (fixtures)

from lfo_recognizer.bags import BagReader
from lfo_recognizer.observations import (
    ObservationPairer,
    discretize_scan,
    stamp_to_ns,
    twist_to_action,
)
from lfo_recognizer.pfa import PFA
from lfo_recognizer.recognition import RiskStream

DEEP = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
STALE_AFTER = 1.0


# ----------------------------------------------------------------------------- helpers
def error_lines(text: str) -> list[str]:
    """Lines at ERROR/FATAL level, and tracebacks."""
    return [line for line in text.splitlines()
            if "[ERROR]" in line or "[FATAL]" in line or line.startswith("Traceback")]


def group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:       # pragma: no cover - a process we may not signal
        return True
    return True


def assert_clean_exit(processes, proc, sig, what: str) -> str:
    """``sig`` to ``proc``'s group: exit 0, no ERROR line / traceback, the group empty."""
    code = processes.interrupt(proc, sig)
    out = processes.output(proc)
    assert code == 0, f"{what}: exit {code} on {signal.Signals(sig).name}\n{out}"
    assert error_lines(out) == [], f"{what}: error output on {signal.Signals(sig).name}\n{out}"
    assert "Traceback" not in out, out
    wait_for(lambda: not group_alive(proc.pid), timeout=5,
             what=f"{what}'s process group to be empty (orphaned child?)")
    return out


def decoded(buffers, msg_type, to_symbol):
    """(symbol, stamp ns) of each serialized message that ``to_symbol`` accepts."""
    for buf in buffers:
        msg = deserialize_message(buf, msg_type)
        try:
            symbol = to_symbol(msg)
        except ValueError:
            continue
        yield symbol, stamp_to_ns(msg.header.stamp)


class Witness:
    """Everything on scan / cmd_vel / recognize/risk (arrival order, monotonic times).

    Its subscriptions take the serialized messages and decode them only when asked: on a
    loaded machine a witness that deserialized and discretized 600 messages a second in this
    process fell more than the writers' 1000-message history behind and lost some.
    """

    def __init__(self, node, extra_cmd_topic: str | None = None):
        self.node = node
        self.lock = threading.Lock()
        self.scans: list[tuple[float, bytes]] = []       # (arrival, serialized LaserScan)
        self.cmds: list[tuple[float, bytes]] = []        # (arrival, serialized TwistStamped)
        self.raw_risks: list[tuple[float, bytes]] = []
        self.extra = 0
        self.subs = [
            node.create_subscription(LaserScan, "scan", self._keeper(self.scans), DEEP,
                                     raw=True),
            node.create_subscription(TwistStamped, "cmd_vel", self._keeper(self.cmds), DEEP,
                                     raw=True),
            node.create_subscription(Float64MultiArray, "recognize/risk",
                                     self._keeper(self.raw_risks), DEEP, raw=True),
        ]
        if extra_cmd_topic:
            self.subs.append(node.create_subscription(
                TwistStamped, extra_cmd_topic, lambda _: setattr(self, "extra", self.extra + 1),
                DEEP, raw=True))

    def _keeper(self, into: list):
        def keep(buf: bytes):
            with self.lock:
                into.append((time.monotonic(), buf))
        return keep

    def n_risks(self) -> int:
        with self.lock:
            return len(self.raw_risks)

    def risks(self) -> list[list[float]]:
        """Every risk heard, in arrival order."""
        with self.lock:
            raw = [buf for _, buf in self.raw_risks]
        return [list(deserialize_message(buf, Float64MultiArray).data) for buf in raw]

    def observations(self, after: float = -1.0):
        """Stamp-paired (percept, action) of the scans and commands received after ``after``
        (monotonic), in stamp order, as recognize pairs them."""
        with self.lock:
            scans = [buf for t, buf in self.scans if t > after]
            cmds = [buf for t, buf in self.cmds if t > after]
        pairer = ObservationPairer(stamped=True, pair_timeout=None, max_pending=None)
        out = []
        for percept, stamp in decoded(scans, LaserScan, discretize_scan):
            out += pairer.add_scan(percept, stamp)
        for action, stamp in decoded(cmds, TwistStamped, twist_to_action):
            out += pairer.add_command(action, stamp)
        out += pairer.flush()
        return sorted(out, key=lambda o: o.stamp_ns)

    def close(self):
        for sub in self.subs:
            self.node.destroy_subscription(sub)


def offline_risk(pfas, observations) -> list[float]:
    return prefix_risks(pfas, observations)[-1]


def prefix_risks(pfas, observations) -> list[list[float]]:
    """The risk after each observation, scored offline as recognize streams them."""
    stream = RiskStream(pfas, score="policy")
    risks = []
    for obs in observations:
        stream.update(obs.percept, obs.action)
        risks.append(stream.risk.tolist())
    return risks


def unmatched_risks(heard: list[list[float]], expected: list[list[float]]) -> int:
    """How many ``heard`` risks are not, in order, among ``expected`` (0: a subsequence)."""
    position = 0
    for i, risk in enumerate(heard):
        while position < len(expected) and not np.allclose(risk, expected[position],
                                                           rtol=1e-9, atol=0):
            position += 1
        if position == len(expected):
            return len(heard) - i
        position += 1
    return 0


def load_pfas(models_dir):
    """The PFAs in recognize's label order (sorted file names, as model_paths gives them)."""
    return [PFA.load(p) for p in sorted(models_dir.glob("*.json"))]


def start_recognize(processes, models_dir, *extra):
    return processes.start("lfo_recognizer", "recognize", ros_args=[
        "-p", f"models:={models_dir}", "-p", "score:=policy", "-p", "log_every:=100",
        "-p", f"stale_after:={STALE_AFTER}", *extra])


def wait_recognize_ready(processes, recognize, witness):
    wait_for(lambda: "PFAs of memory model" in processes.output(recognize)
             and witness.subs[2].get_publisher_count() > 0, timeout=30,
             what="recognize to load its models and publish ~/risk")


# --------------------------------------------------------------------- signals, all nodes
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_ends_every_node_cleanly(processes, tmp_path, models, rclpy_node, sig):  # noqa: F811
    """Every node, mid-session, each in turn: exit 0, no ERROR, nothing left behind."""
    witness = Witness(rclpy_node, extra_cmd_topic="clone_cmd_vel")
    try:
        bag = tmp_path / "bag"
        recognize = start_recognize(processes, models)
        record = processes.start("lfo_recognizer", "record", ros_args=[
            "-p", f"bag:={bag}", "-p", "topics:=[scan, cmd_vel]",
            "-p", "types:=[sensor_msgs/msg/LaserScan, geometry_msgs/msg/TwistStamped]"])
        clone = processes.start("lfo_cloner", "clone", ros_args=[
            "-p", f"model:={models / 'RND_WALK.json'}", "-r", "cmd_vel:=clone_cmd_vel"])
        # cmd_vel: sim, record, recognize, witness; scan: strategy, record, recognize,
        # clone, witness
        strategy = processes.start("roomba_sim", "strategy", ros_args=[
            "-p", "strategy:=RND_WALK", "-p", "seed:=1", "-p", "wait_subscribers:=4"])
        sim = processes.start("roomba_sim", "sim", ros_args=[
            "-p", "map:=office", "-p", "wait_subscribers:=5"])
        wait_for(lambda: witness.n_risks() >= 300 and witness.extra >= 100, timeout=60,
                 what="recognize and clone to be busy")
        outputs = {}
        for name, proc in (("recognize", recognize), ("clone", clone), ("record", record),
                           ("strategy", strategy), ("sim", sim)):
            outputs[name] = assert_clean_exit(processes, proc, sig, name)
        assert re.search(r"\d+ observations, recognized", outputs["recognize"])
        assert "closed" in outputs["record"]
        # the bag is finalised: footer + summary + statistics, final metadata.yaml
        from mcap.reader import make_reader
        with open(bag / "bag_0.mcap", "rb") as f:
            summary = make_reader(f).get_summary()
        assert summary is not None and summary.statistics is not None
        info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        assert info["message_count"] == summary.statistics.message_count > 300
        reader = BagReader(bag)
        assert sum(1 for _ in reader.messages(["scan"])) == reader.topics["/scan"].message_count
        assert not reader.truncated
    finally:
        witness.close()


# ------------------------------------------------------- kill + restart under recognize
def stale_warnings(text: str) -> list[str]:
    return [line for line in text.splitlines() if "[WARN]" in line and "starts a new trace"
            in line]


# A join or kill mid-stream races DDS discovery on a busy machine (one observation off,
# seen only with the whole suite running; the pairing itself is tested exactly in
# test_pairing.py): re-run up to twice (pytest-rerunfailures).
@pytest.mark.flaky(reruns=2)
@pytest.mark.parametrize("victim", [
    "sim",
    "strategy",
])
def test_kill_and_restart_under_recognize(processes, models, rclpy_node, victim):  # noqa: F811
    pfas = load_pfas(models)
    witness = Witness(rclpy_node)
    try:
        recognize = start_recognize(processes, models)
        wait_recognize_ready(processes, recognize, witness)

        def start_strategy(seed):
            return processes.start("roomba_sim", "strategy", ros_args=[
                "-p", "strategy:=RND_CRASH", "-p", f"seed:={seed}",
                "-p", "wait_subscribers:=3"])          # sim, recognize, witness

        def start_sim(seed, *extra):
            return processes.start("roomba_sim", "sim", ros_args=[
                "-p", "map:=random", "-p", f"seed:={seed}", "-p", "wait_subscribers:=3",
                *extra])                               # strategy, recognize, witness

        strategy = start_strategy(1)
        sim = start_sim(1)
        wait_for(lambda: witness.n_risks() >= 300, timeout=60, what="300 observations")
        proc = sim if victim == "sim" else strategy
        killed_at = time.monotonic()
        assert processes.interrupt(proc, signal.SIGKILL) == -signal.SIGKILL

        out = lambda: processes.output(recognize)            # noqa: E731
        wait_for(lambda: stale_warnings(out()), timeout=STALE_AFTER + 4,
                 what="recognize's staleness warning")
        warned_after = time.monotonic() - killed_at
        assert recognize.poll() is None, out()
        (warning,) = stale_warnings(out())
        before = witness.n_risks()
        assert f"after {before} observations" in warning, (warning, before)
        assert STALE_AFTER - 0.1 <= warned_after <= STALE_AFTER + 1.5, warned_after
        print(f"\n{victim} killed: staleness warning after {warned_after:.2f} s "
              f"(stale_after {STALE_AFTER:g} s), {before} observations before the gap")

        restarted_at = time.monotonic()
        if victim == "sim":
            sim = start_sim(2, "-p", "max_steps:=300")
            assert sim.wait(timeout=60) == 0, processes.output(sim)
            wait_for(lambda: witness.n_risks() >= before + 300, timeout=30,
                     what="300 observations after the restart")
        else:
            strategy = start_strategy(5)
            wait_for(lambda: witness.n_risks() >= before + 300, timeout=60,
                     what="300 observations after the restart")
            assert processes.interrupt(sim) == 0, processes.output(sim)
        wait_for(lambda: len(stale_warnings(out())) == 2, timeout=STALE_AFTER + 4,
                 what="the second staleness warning (end of the run)")
        after = witness.n_risks() - before
        post = witness.observations(after=restarted_at)
        assert len(post) == after, (len(post), after)
        heard_risks = witness.risks()
        first_after, last = heard_risks[before], heard_risks[-1]
        # the restarted trace alone, scored offline, is what recognize streamed
        np.testing.assert_allclose(first_after, offline_risk(pfas, post[:1]), rtol=1e-9)
        np.testing.assert_allclose(last, offline_risk(pfas, post), rtol=1e-9)
        assert out().count("step 100:") == 2, "the step counter did not restart"
        assert_clean_exit(processes, recognize, signal.SIGINT, "recognize")
    finally:
        witness.close()


# A join or kill mid-stream races DDS discovery on a busy machine (one observation off,
# seen only with the whole suite running; the pairing itself is tested exactly in
# test_pairing.py): re-run up to twice (pytest-rerunfailures).
@pytest.mark.flaky(reruns=2)
def test_recognize_started_after_the_robot(processes, models, rclpy_node):  # noqa: F811
    """It scores the stream from the next observation on: a contiguous tail, exactly."""
    pfas = load_pfas(models)
    witness = Witness(rclpy_node)
    try:
        processes.start("roomba_sim", "strategy", ros_args=[
            "-p", "strategy:=RND_ZIGZAG", "-p", "seed:=4", "-p", "wait_subscribers:=2"])
        # a steady 200 Hz robot (rate mode): joining a lockstep robot running at ~1000 Hz on a
        # loaded machine makes the two topics arrive in bursts that overrun the live reorder
        # window, which this test does not try to measure
        sim = processes.start("roomba_sim", "sim", ros_args=[
            "-p", "map:=random", "-p", "seed:=4", "-p", "wait_subscribers:=2",
            "-p", "mode:=rate", "-p", "rate_hz:=200"])
        wait_for(lambda: len(witness.scans) >= 300, timeout=60, what="the robot to run")
        joined = len(witness.scans)
        recognize = start_recognize(processes, models)
        wait_for(lambda: witness.n_risks() >= 500, timeout=60,
                 what="recognize to score 500 observations")
        assert processes.interrupt(sim) == 0
        wait_for(lambda: stale_warnings(processes.output(recognize)), timeout=STALE_AFTER + 4,
                 what="recognize to go stale after the sim stopped")
        out = assert_clean_exit(processes, recognize, signal.SIGINT, "recognize")
        # what it saw of the stream before both subscriptions were matched is counted as
        # unpaired, never scored; everything it paired was scored
        (summary,) = [line for line in out.splitlines() if "observations, recognized" in line]
        scored = int(re.search(r"paired (\d+)", summary).group(1))
        # our ~/risk subscription may match late under load and miss the first risks; what it
        # heard must still be the exact tail of what recognize scored (checked below)
        heard = witness.n_risks()
        assert 0 < heard <= scored, (heard, scored)
        everything = witness.observations()
        assert len(everything) > joined + scored - 5
        heard_risks = witness.risks()
        last = heard_risks[-1]
        # what recognize scored is a contiguous run ending at the stream's end; the witness may
        # have paired a final step or two that recognize could not (the sim was stopped)
        ends = [end for end in range(len(everything), len(everything) - 4, -1)
                if np.allclose(last, offline_risk(pfas, everything[end - scored:end]),
                               rtol=1e-9)]
        assert ends, (f"recognize's last risk is not that of any tail of the stream: "
                      f"{summary}; witness paired {len(everything)}, joined {joined}")
        tail = everything[ends[0] - scored:ends[0]]
        # every risk heard is, in order, that of a growing prefix of the tail: on a loaded
        # machine our own subscriber may lose a risk in transit (the publisher keeps the last
        # few), never may recognize publish one that is not the tail's
        assert unmatched_risks(heard_risks, prefix_risks(pfas, tail)) == 0, (
            f"heard {heard} risks, not all of them the tail's prefixes: {summary}")
        print(f"\njoined after {joined} steps; scored {scored}, heard {heard}; "
              f"{summary.split(': ', 1)[1]}")
    finally:
        witness.close()


# ---------------------------------------------------------- no readable model at start-up
@pytest.mark.parametrize("case", [
    "missing file", "missing directory", "empty directory", "empty string",
    "no value",
])
def test_recognize_without_readable_models_exits(processes, tmp_path, case):
    spec = {"missing file": str(tmp_path / "nope.json"),
            "missing directory": str(tmp_path / "models_not_there") + "/",
            "empty directory": str(tmp_path),
            "empty string": "''",
            "no value": ""}[case]
    started = time.monotonic()
    result = processes.run("lfo_recognizer", "recognize", "--ros-args", "-p",
                           f"models:={spec}", timeout=20)
    elapsed = time.monotonic() - started
    out = result.stdout + result.stderr
    assert result.returncode == 2, out
    assert "Traceback" not in out
    # rcl itself prints "Failed to parse global arguments" before our line for "no value"
    (line,) = [entry for entry in error_lines(out) if "[rcl]" not in entry]
    assert "model" in line and ("train" in line or "-p models:=" in line), line
    assert elapsed < 5, f"took {elapsed:.1f} s"
    print(f"\n{case}: exit 2 after {elapsed:.2f} s: {line.split(']: ', 1)[-1]}")
