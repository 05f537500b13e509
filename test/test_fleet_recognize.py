"""One recognize for several robots (issue 11): ``robots:=[...]`` and ``robots:=auto``.

Three robots (sim + strategy each, one of them in a nested namespace) and ONE recognize
process. It must publish ``NS/recognize/risk``, ``labels`` and ``recognized`` for each robot as
a single-robot node under ``__ns:=NS`` would: every step observed (its shutdown summary per
robot says ``paired STEPS``, nothing unpaired, late, lost or pending), the last risk exactly
the offline risk of that robot's reproduced trace, and the right label.
"""

from __future__ import annotations

import pytest
from sensor_msgs.msg import LaserScan
from test_live_recognition import (  # noqa: F401  (fixtures)
    RecognizerListener,
    models,
    offline_policy_risk,
    rclpy_node,
    start_driver,
)

STEPS = 600
ROBOTS = {"/r1": ("RND_WALK", 4), "/r2": ("RND_ZIGZAG", 5), "/fleet/r3": ("RND_CRASH", 6)}


@pytest.mark.parametrize("robots", ["list", "auto"])
def test_one_recognizer_for_three_robots(processes, models, rclpy_node, robots):  # noqa: F811
    listeners = {ns: RecognizerListener(rclpy_node, ns) for ns in ROBOTS}
    gates = []
    spec = "auto" if robots == "auto" else f"[{', '.join(ROBOTS)}]"
    try:
        recognize = processes.start("lfo_recognizer", "recognize", ros_args=[
            "-p", f"models:={models}", "-p", "score:=policy", "-p", "log_every:=200",
            "-p", "stale_after:=0", "-p", f"robots:={spec}"])
        if robots == "list":
            for listener in listeners.values():
                listener.wait_ready()
            sims = [start_driver(processes, strategy, seed, ns, steps=STEPS)[1]
                    for ns, (strategy, seed) in ROBOTS.items()]
        else:
            # auto: a robot's outputs appear once recognize has found its topics, so each sim
            # also waits for this test's scan subscription, made once the test has seen
            # those outputs (a lockstep robot runs its 600 steps in about a second)
            sims = [start_driver(processes, strategy, seed, ns, steps=STEPS, scan_readers=3)[1]
                    for ns, (strategy, seed) in ROBOTS.items()]
            for ns, listener in listeners.items():
                listener.wait_ready()
                gates.append(rclpy_node.create_subscription(LaserScan, f"{ns}/scan",
                                                            lambda _: None, 1000))
        for sim in sims:
            assert sim.wait(timeout=60) == 0, processes.output(sim)
        for ns, (strategy, seed) in ROBOTS.items():
            listener = listeners[ns]
            listener.wait_steps(STEPS)
            assert len(listener.risks) == STEPS
            assert listener.final_label() == strategy, processes.output(recognize)
            expected, _ = offline_policy_risk(models, strategy, seed, steps=STEPS)
            live = dict(zip(listener.labels, listener.risks[-1]))
            for name, value in expected.items():
                assert live[name] == pytest.approx(value, rel=1e-9, abs=1e-12)
        for proc in processes.procs[1:]:
            processes.interrupt(proc)
        assert processes.interrupt(recognize) == 0
        log = processes.output(recognize)
        for ns, (strategy, _) in ROBOTS.items():
            (line,) = [ln for ln in log.splitlines() if f"summary]: {ns}: " in ln]
            assert f"{ns}: {STEPS} observations, recognized {strategy}; pairing: paired " \
                   f"{STEPS}" in line, log
            # re-sent scans of the lockstep sim (duplicates) are harmless; nothing else
            assert not any(word in line for word in ("unpaired", "late", "lost", "invalid",
                                                      "pending")), line
        if robots == "auto":
            assert all(f"found robot {ns}" in log for ns in ROBOTS), log
    finally:
        for listener in listeners.values():
            listener.close()
        for gate in gates:
            rclpy_node.destroy_subscription(gate)
