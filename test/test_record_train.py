"""System tests, real nodes and DDS: sim + strategy + record -> bag -> train -> model files;
SIGTERM closes a bag properly; SIGKILL loses at most about the last second."""

from __future__ import annotations

import signal
import time

import yaml
from conftest import wait_for

from lfo_recognizer.bags import BagReader, read_traces
from lfo_recognizer.context import load_context_model
from lfo_recognizer.pfa import PFA


def recorded(bag, topic: str) -> int:
    """Messages of ``topic`` written so far, from the recorder's provisional metadata.yaml."""
    try:
        info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        return 0
    return sum(t["message_count"] for t in info["topics_with_message_count"]
               if t["topic_metadata"]["name"] == topic)


def _start_recorder_and_strategy(processes, bag, strategy="RND_WALK", seed=3):
    record = processes.start("lfo_recognizer", "record", ros_args=["-p", f"bag:={bag}"])
    strat = processes.start("roomba_sim", "strategy",
                            ros_args=["-p", f"strategy:={strategy}", "-p", f"seed:={seed}",
                                      "-p", "wait_subscribers:=2"])   # cmd_vel: sim + record
    # record learns the types from the graph: /scan (strategy subscribes it), /cmd_vel
    wait_for(lambda: "subscribed /scan" in processes.output(record)
             and "subscribed /cmd_vel" in processes.output(record), timeout=30,
             what="record to subscribe /scan and /cmd_vel")
    return record, strat


def test_sim_strategy_record_then_train(processes, tmp_path):
    bag = tmp_path / "run"
    record, _ = _start_recorder_and_strategy(processes, bag)
    sim = processes.start("roomba_sim", "sim", ros_args=[
        "-p", "map:=office", "-p", "max_steps:=300", "-p", "wait_subscribers:=2"])
    assert sim.wait(timeout=120) == 0, processes.output(sim)
    wait_for(lambda: recorded(bag, "/scan") >= 300, timeout=30,
             what="the recorder to catch up with the sim")
    assert processes.interrupt(record) == 0, processes.output(record)
    assert "closed" in processes.output(record)

    # rosbags opens the directory and deserialises it
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(bag) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        scans = [store.deserialize_cdr(raw, c.msgtype) for c, _, raw in
                 reader.messages(connections=[c for c in reader.connections
                                              if c.topic == "/scan"])]
    assert counts["/scan"] == 300 and counts["/cmd_vel"] >= 300 and counts["/map"] == 1
    assert len(scans) == 300 and len(scans[0].ranges) == 4
    # mcap opens the file: ros2 profile, summary with statistics
    from mcap.reader import make_reader
    with open(bag / "run_0.mcap", "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary.statistics.message_count == sum(counts.values())
        latched = [c for c in summary.channels.values() if c.topic == "/map"][0]
        assert "transient_local" in latched.metadata["offered_qos_profiles"]
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["message_count"] == sum(counts.values())

    (trace,), (stats,) = read_traces(bag)
    assert len(trace) == 300 and stats.steps == 300, stats.summary()
    assert stats.pairing.unpaired_scans == 0

    models = tmp_path / "models"
    result = processes.run("lfo_recognizer", "train", str(bag), "--label", "RND_WALK",
                           "--out", str(models))
    assert result.returncode == 0, result.stderr
    assert result.stdout.count("300 steps") == 4, result.stdout    # 3 PFAs + context model
    assert load_context_model(models / "RND_WALK.context.json").label == "RND_WALK"
    for n in (1, 2, 3):
        pfa = PFA.load(models / f"RND_WALK.model{n}.json")
        assert pfa.model == n and pfa.label == "RND_WALK"
    assert pfa.n_observations_ == 299

    bad = processes.run("lfo_recognizer", "train", str(bag), "--label", "X", "--out",
                        str(models), "--cmd-topic", "odom")
    assert bad.returncode != 0 and len(bad.stderr.strip().splitlines()) == 1
    assert "expected geometry_msgs/msg/TwistStamped" in bad.stderr


def test_sigterm_closes_the_bag(processes, tmp_path):
    bag = tmp_path / "term"
    record, _ = _start_recorder_and_strategy(processes, bag)
    sim = processes.start("roomba_sim", "sim", ros_args=[
        "-p", "map:=empty", "-p", "max_steps:=50", "-p", "wait_subscribers:=2"])
    assert sim.wait(timeout=60) == 0
    wait_for(lambda: recorded(bag, "/scan") >= 50, timeout=30, what="50 scans recorded")
    assert processes.interrupt(record, signal.SIGTERM) == 0, processes.output(record)
    reader = BagReader(bag)
    assert not reader.truncated
    (trace,), (stats,) = read_traces(bag)
    # every step is there; a scan the lockstep sim re-sent (same stamp, republish_period)
    # while a loaded strategy was slow to answer is recorded too, as a duplicate
    assert len(trace) == 50, stats.summary()
    assert reader.topics["/scan"].message_count == 50 + stats.pairing.duplicate_scans


def test_sigkill_loses_at_most_about_a_second(processes, tmp_path):
    bag = tmp_path / "killed"
    record, _ = _start_recorder_and_strategy(processes, bag)
    processes.start("roomba_sim", "sim", ros_args=[
        "-p", "map:=office", "-p", "mode:=rate", "-p", "rate_hz:=40",
        "-p", "wait_subscribers:=2"])
    wait_for(lambda: (bag / "killed_0.mcap").exists()
             and (bag / "killed_0.mcap").stat().st_size > 20_000, timeout=60,
             what="the recording to grow")
    time.sleep(1.0)
    killed_at = time.time_ns()
    assert processes.interrupt(record, signal.SIGKILL) == -signal.SIGKILL
    reader = BagReader(bag)                 # provisional metadata.yaml, file without summary
    messages = list(reader.messages(["scan"]))
    assert reader.truncated or messages
    assert messages, "nothing recorded before the kill"
    lost = (killed_at - messages[-1].log_time) / 1e9
    assert lost < 1.0, f"the last {lost:.2f} s were lost"
    (trace,), (stats,) = read_traces(bag)
    assert len(trace) > 20
