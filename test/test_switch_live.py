"""Switch detection live (issue 8): a robot that changes behaviour mid-run, over DDS.

``strategy`` runs CRASH and switches to ZIGZAG (fresh internal state) after 600 steps
(``switch_to``/``switch_after``); ``sim`` runs 1500 lockstep steps; ``recognize`` with its
default method (context models, trained here from the six training maps) must publish on
``~/switch`` exactly the alarms that the core's batch detector (``SwitchDetector`` over
``context_log_proba(adaptive=False)`` with a ``TraceNamer``) raises on the same trace, which the
batch simulator reproduces: the live stream, the switch texts and their steps.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from conftest import wait_for
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from test_live_recognition import RecognizerListener, rclpy_node  # noqa: F401

from lfo_recognizer.context import DEFAULT_CONTEXTS, context_log_proba, load_context_models
from lfo_recognizer.context_select import fit_models
from lfo_recognizer.recognition import training_traces
from lfo_recognizer.switching import SwitchDetector, TraceNamer
from lfo_recognizer.traces import Trace
from roomba_sim.batch import Policy, simulate
from roomba_sim.strategies import make_strategy
from roomba_sim.world import random_map

STEPS, FIRST, SECOND, AFTER, SEED = 1500, "CRASH", "ZIGZAG", 600, 1


class SwitchingStrategy(Policy):
    """``first`` for ``after`` steps, then ``second`` from its initial state: what the
    ``strategy`` node does with ``switch_to``/``switch_after``."""

    def __init__(self, first: str, second: str, after: int):
        self.first, self.second, self.after = first, second, after

    def reset(self, n_agents: int) -> None:
        self.t = 0
        self.current = make_strategy(self.first)
        self.current.reset(n_agents)

    def act(self, percepts, uniforms):
        if self.t == self.after:
            self.current = make_strategy(self.second)
            self.current.reset(len(percepts))
        self.t += 1
        return self.current.act(percepts, uniforms)


@pytest.fixture(scope="module")
def context_models(tmp_path_factory):
    out = tmp_path_factory.mktemp("context_models")
    for model in fit_models(training_traces(steps=STEPS), DEFAULT_CONTEXTS):
        model.save(out / f"{model.label}.context.json")
    return out


def offline_alarms(models_dir) -> list[tuple[int, str, str]]:
    """(step, from, to) of every alarm the batch detector raises on the reproduced run."""
    models = load_context_models(sorted(models_dir.glob("*.context.json")))
    result = simulate([random_map(SEED)], SwitchingStrategy(FIRST, SECOND, AFTER), STEPS,
                      [SEED])
    trace = Trace(result.percepts[0], result.actions[0])
    log_proba = context_log_proba(models, [trace], adaptive=False)[0]
    detector = SwitchDetector([m.label for m in models], namer=TraceNamer(models, trace))
    return [(s.step, s.previous, s.current) for t in range(log_proba.shape[1])
            if (s := detector.update(log_proba[:, t])) is not None]


def test_switch_published_live(processes, context_models, rclpy_node):  # noqa: F811
    expected = offline_alarms(context_models)
    # the scenario is one the detector catches: an alarm soon after the switch names ZIGZAG
    assert any(AFTER < step <= AFTER + 100 and to == SECOND for step, _, to in expected), \
        expected
    listener = RecognizerListener(rclpy_node)
    texts: list[str] = []
    switch_sub = rclpy_node.create_subscription(
        String, "/recognize/switch", lambda m: texts.append(m.data),
        QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                   durability=DurabilityPolicy.TRANSIENT_LOCAL))
    try:
        recognize = processes.start("lfo_recognizer", "recognize", ros_args=[
            "-p", f"models:={context_models}", "-p", "log_every:=500"])
        listener.wait_ready()
        wait_for(lambda: switch_sub.get_publisher_count() > 0, what="recognize's ~/switch")
        strategy = processes.start("roomba_sim", "strategy", ros_args=[
            "-p", f"strategy:={FIRST}", "-p", f"seed:={SEED}", "-p", f"switch_to:={SECOND}",
            "-p", f"switch_after:={AFTER}", "-p", "wait_subscribers:=2"])
        sim = processes.start("roomba_sim", "sim", ros_args=[
            "-p", "map:=random", "-p", f"seed:={SEED}", "-p", f"max_steps:={STEPS}",
            "-p", "wait_subscribers:=2"])
        assert sim.wait(timeout=90) == 0, processes.output(sim)
        listener.wait_steps(STEPS)
        wait_for(lambda: len(texts) >= len(expected), timeout=10,
                 what=f"{len(expected)} ~/switch messages (got {texts})")
        for proc in (strategy, recognize):
            assert processes.interrupt(proc) == 0, processes.output(proc)
        log = processes.output(recognize)
        assert f"switching {FIRST} -> {SECOND} at step {AFTER + 1}" in processes.output(strategy)
        logged = [(int(step), a, b) for a, b, step in re.findall(
            r"switch: (\w+)->(\w+) at \d+\.\d{9} \(step (\d+)\)", log)]
        assert logged == expected, log
        assert [t.split(" at ")[0] for t in texts] == [f"{a}->{b}" for _, a, b in expected]
        assert all(re.fullmatch(r"\w+->\w+ at \d+\.\d{9}", t) for t in texts), texts
        stamps = [float(t.rsplit(" ", 1)[1]) for t in texts]
        assert stamps == sorted(stamps)
        assert len(listener.risks) == STEPS and np.isfinite(listener.risks[-1]).all()
    finally:
        rclpy_node.destroy_subscription(switch_sub)
        listener.close()
