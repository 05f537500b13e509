"""Two robots at once under /r1 and /r2 (``-r __ns:=...``), each recognised on its own.

Each robot is sim + strategy + recognize in its namespace; relative topic names keep the two
streams apart, so each recognizer sees exactly its own robot's 1500 steps (its risk equals the
offline risk of that robot's trace) and names its strategy.
"""

from __future__ import annotations

import pytest
from test_live_recognition import (  # noqa: F401  (fixtures)
    STEPS,
    RecognizerListener,
    models,
    offline_policy_risk,
    rclpy_node,
    start_driver,
    start_recognizer,
)

ROBOTS = {"/r1": ("RND_WALK", 4), "/r2": ("RND_ZIGZAG", 5)}


def test_two_namespaced_robots(processes, models, rclpy_node):  # noqa: F811
    listeners = {ns: RecognizerListener(rclpy_node, ns) for ns in ROBOTS}
    try:
        recognizers = {ns: start_recognizer(processes, models, ns) for ns in ROBOTS}
        for ns in ROBOTS:
            listeners[ns].wait_ready()
        started = {ns: (recognizers[ns], *start_driver(processes, strategy, seed, ns))
                   for ns, (strategy, seed) in ROBOTS.items()}
        for *_, sim in started.values():
            assert sim.wait(timeout=90) == 0, processes.output(sim)
        for ns, (strategy, seed) in ROBOTS.items():
            listener = listeners[ns]
            listener.wait_steps(STEPS)
            assert listener.final_label() == strategy, processes.output(started[ns][0])
            expected, _ = offline_policy_risk(models, strategy, seed)
            live = dict(zip(listener.labels, listener.risks[-1]))
            assert len(listener.risks) == STEPS
            for name, value in expected.items():
                assert live[name] == pytest.approx(value, rel=1e-9, abs=1e-12)
        for recognize, strategy_proc, _ in started.values():
            assert processes.interrupt(strategy_proc) == 0
            assert processes.interrupt(recognize) == 0
            assert f"paired {STEPS}" in processes.output(recognize)
    finally:
        for listener in listeners.values():
            listener.close()
