"""Live recognition over DDS: sim + strategy + recognize as real processes (issue 3).

PFAs (memory model 1, one per strategy) are trained here from simulated training traces, so
the test does not depend on the bag tools. For each of RND_WALK, RND_CRASH and RND_ZIGZAG a
robot runs 1500 lockstep steps on a random map; the test listens to ``recognize/risk`` and
``recognize/recognized`` from an rclpy node in this process and checks the recognised label,
and that the streamed risk is exactly the offline risk of the same (reproduced) trace.

The helpers here are shared by test_namespaces.py and test_foreign_robot.py.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest
import rclpy
from conftest import wait_for
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, String

from lfo_recognizer.pfa import PFA
from lfo_recognizer.recognition import training_traces
from roomba_sim.batch import simulate_strategies
from roomba_sim.strategies import STRATEGY_NAMES
from roomba_sim.world import random_map

STEPS = 1500
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    """One Model-1 PFA file per strategy, trained from the six training maps."""
    out = tmp_path_factory.mktemp("models")
    for name, traces in training_traces(steps=STEPS).items():
        PFA(model=1, label=name).fit(traces).save(out / f"{name}.json")
    assert sorted(p.stem for p in out.glob("*.json")) == sorted(STRATEGY_NAMES)
    return out


@pytest.fixture(scope="module")
def rclpy_node(ros_env):
    """An rclpy node in the test process (private domain), spun by a background thread."""
    rclpy.init()
    node = Node("live_test_listener")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    yield node
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()
    thread.join(timeout=10)


class RecognizerListener:
    """Collects what one ``recognize`` node publishes (``ns`` is e.g. '' or '/r1')."""

    def __init__(self, node: Node, ns: str = ""):
        self.node = node
        self.risks: list[list[float]] = []
        self.labels: list[str] = []
        self.recognized: str | None = None
        base = f"{ns}/recognize"
        self.subs = [
            node.create_subscription(Float64MultiArray, f"{base}/risk",
                                     lambda m: self.risks.append(list(m.data)),
                                     QoSProfile(depth=5000,
                                                reliability=ReliabilityPolicy.RELIABLE)),
            node.create_subscription(String, f"{base}/labels",
                                     lambda m: setattr(self, "labels", m.data.split(",")),
                                     LATCHED),
            node.create_subscription(String, f"{base}/recognized",
                                     lambda m: setattr(self, "recognized", m.data), LATCHED),
        ]

    def wait_ready(self, timeout: float = 30.0) -> None:
        """Until the recognizer is up: its latched labels arrived, its risk stream matched."""
        wait_for(lambda: self.labels and self.subs[0].get_publisher_count() > 0, timeout,
                 what="recognize's ~/labels and ~/risk")

    def wait_steps(self, steps: int, timeout: float = 60.0) -> None:
        wait_for(lambda: len(self.risks) >= steps, timeout,
                 what=f"{steps} risk messages (got {len(self.risks)})")

    def final_label(self, timeout: float = 10.0) -> str:
        """The latest ~/recognized, once it agrees with the argmin of the latest ~/risk."""
        wait_for(lambda: self.risks and self.recognized == self.argmin(), timeout,
                 what="~/recognized to match the argmin of ~/risk")
        return self.recognized

    def argmin(self) -> str:
        return self.labels[int(np.argmin(self.risks[-1]))]

    def close(self) -> None:
        for sub in self.subs:
            self.node.destroy_subscription(sub)


def offline_policy_risk(models_dir, strategy: str, seed: int, steps: int = STEPS):
    """The policy risk per PFA (in label order) of the batch agent the live robot reproduces."""
    pfas = {p.stem: PFA.load(p) for p in models_dir.glob("*.json")}
    result = simulate_strategies([random_map(seed)], [strategy], steps, [seed])
    return {name: pfa.risk((result.percepts[0], result.actions[0]), score="policy")
            for name, pfa in pfas.items()}, result


def start_recognizer(processes, models_dir, ns: str | None = None, *extra: str):
    remap = ["-r", f"__ns:={ns}"] if ns else []
    return processes.start("lfo_recognizer", "recognize", ros_args=[
        "-p", f"models:={models_dir}", "-p", "score:=policy", "-p", "log_every:=500",
        *extra, *remap])


def start_driver(processes, strategy: str, seed: int, ns: str | None = None,
                 steps: int = STEPS, scan_readers: int = 2):
    """strategy and sim; both wait until the recognizer (and each other) subscribe; the sim
    waits for ``scan_readers`` scan subscribers (strategy + recognizer by default)."""
    remap = ["-r", f"__ns:={ns}"] if ns else []
    strategy_proc = processes.start("roomba_sim", "strategy", ros_args=[
        "-p", f"strategy:={strategy}", "-p", f"seed:={seed}",
        "-p", "wait_subscribers:=2", *remap])
    sim = processes.start("roomba_sim", "sim", ros_args=[
        "-p", "map:=random", "-p", f"seed:={seed}", "-p", f"max_steps:={steps}",
        "-p", f"wait_subscribers:={scan_readers}", *remap])
    return strategy_proc, sim


@pytest.mark.parametrize("strategy,seed", [("RND_WALK", 1), ("RND_CRASH", 2),
                                           ("RND_ZIGZAG", 3)])
def test_live_recognition(processes, models, rclpy_node, strategy, seed):
    listener = RecognizerListener(rclpy_node)
    try:
        recognize = start_recognizer(processes, models)
        listener.wait_ready()
        strategy_proc, sim = start_driver(processes, strategy, seed)
        assert sim.wait(timeout=90) == 0, processes.output(sim)
        assert "max_steps 1500 reached" in processes.output(sim)
        listener.wait_steps(STEPS)
        label = listener.final_label()
        assert label == strategy, processes.output(recognize)
        # the live stream reproduces the batch agent exactly: same trace, same risk
        expected, _ = offline_policy_risk(models, strategy, seed)
        live = dict(zip(listener.labels, listener.risks[-1]))
        assert len(listener.risks) == STEPS
        for name, value in expected.items():
            assert live[name] == pytest.approx(value, rel=1e-9, abs=1e-12)
        for proc in (strategy_proc, recognize):
            assert processes.interrupt(proc) == 0, processes.output(proc)
        assert "paired 1500" in processes.output(recognize)
    finally:
        listener.close()
