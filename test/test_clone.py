"""System test, real nodes and DDS: the ``clone`` node drives ``sim`` in place of ``strategy``;
the recorded bag of the clone is recognised as the behaviour it cloned."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ROOT, wait_for

from lfo_recognizer.bags import read_traces
from lfo_recognizer.pfa import PFA
from roomba_sim.strategies import STRATEGY_NAMES

STEPS = 300


@pytest.fixture(scope="module")
def bag_models(tmp_path_factory):
    """Model-1 PFAs trained with the `train` tool from the sample bags, one per strategy."""
    import subprocess

    from conftest import executable
    out = tmp_path_factory.mktemp("models")
    for name in STRATEGY_NAMES:
        bags = sorted(str(p) for p in (ROOT / "bags").glob(f"{name}_*") if p.is_dir())
        assert len(bags) == 6, f"bags/ should hold six {name} sessions"
        result = subprocess.run([str(executable("lfo_recognizer", "train"), ), *bags, "--label",
                                 name, "--model", "1", "--out", str(out)],
                                capture_output=True, text=True, timeout=120)
        assert result.returncode == 0, result.stderr
    return out


def test_clone_drives_sim_and_is_recognised(processes, tmp_path, bag_models):
    bag = tmp_path / "clone_run"
    record = processes.start("lfo_recognizer", "record", ros_args=["-p", f"bag:={bag}"])
    clone = processes.start("lfo_cloner", "clone", ros_args=[
        "-p", f"model:={bag_models / 'RND_WALK.model1.json'}", "-p", "seed:=11"])
    wait_for(lambda: "subscribed /scan" in processes.output(record)
             and "subscribed /cmd_vel" in processes.output(record), timeout=30,
             what="record to subscribe /scan and /cmd_vel")
    sim = processes.start("roomba_sim", "sim", ros_args=[
        "-p", "map:=random", "-p", "seed:=77", "-p", f"max_steps:={STEPS}",
        "-p", "wait_subscribers:=2"])
    assert sim.wait(timeout=120) == 0, processes.output(sim)
    assert processes.interrupt(record) == 0, processes.output(record)
    assert processes.interrupt(clone) == 0, processes.output(clone)

    (trace,), (stats,) = read_traces(bag)
    assert len(trace) == STEPS, stats.summary()
    # the clone moved around (not stuck) and used more than one action
    assert len(np.unique(trace.actions)) >= 3
    pfas = [PFA.load(bag_models / f"{name}.model1.json") for name in STRATEGY_NAMES]
    risks = [p.risk(trace, score="policy") for p in pfas]
    assert STRATEGY_NAMES[int(np.argmin(risks))] == "RND_WALK", dict(zip(STRATEGY_NAMES, risks))

    # trained again from the clone's own bag, the model resembles the cloned behaviour's
    result = processes.run("lfo_recognizer", "train", str(bag), "--label", "CLONE",
                           "--model", "1", "--out", str(tmp_path / "again"))
    assert result.returncode == 0, result.stderr
    again = PFA.load(tmp_path / "again" / "CLONE.model1.json")
    original = pfas[STRATEGY_NAMES.index("RND_WALK")]
    seen = again.state_counts_ > 20
    gap = np.abs(again.action_proba_[seen] - original.action_proba_[seen]).max()
    assert gap < 0.2, f"re-trained clone's P(a|q) differs from RND_WALK's by {gap:.2f}"


def test_clone_drives_sim_with_a_context_model(processes, tmp_path, bag_models):
    """A context model file (``train`` writes NAME.context.json) drives the clone too."""
    bag = tmp_path / "ctx_run"
    record = processes.start("lfo_recognizer", "record", ros_args=["-p", f"bag:={bag}"])
    clone = processes.start("lfo_cloner", "clone", ros_args=[
        "-p", f"model:={bag_models / 'RND_WALK.context.json'}", "-p", "seed:=12"])
    wait_for(lambda: "subscribed /scan" in processes.output(record)
             and "subscribed /cmd_vel" in processes.output(record), timeout=30,
             what="record to subscribe /scan and /cmd_vel")
    sim = processes.start("roomba_sim", "sim", ros_args=[
        "-p", "map:=random", "-p", "seed:=78", "-p", f"max_steps:={STEPS}",
        "-p", "wait_subscribers:=2"])
    assert sim.wait(timeout=120) == 0, processes.output(sim)
    assert processes.interrupt(record) == 0, processes.output(record)
    assert processes.interrupt(clone) == 0, processes.output(clone)
    assert "cloning with CTX RND_WALK (context model)" in processes.output(clone)
    (trace,), (stats,) = read_traces(bag)
    assert len(trace) == STEPS, stats.summary()
    assert len(np.unique(trace.actions)) >= 3


def test_clone_rejects_a_bad_model_file(processes, tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "lfo-pfa", "version": 1')
    clone = processes.start("lfo_cloner", "clone", ros_args=["-p", f"model:={bad}"])
    assert clone.wait(timeout=30) != 0
    output = processes.output(clone)
    assert "not JSON" in output and "Traceback" not in output
