"""Ctrl-C never cuts a node's callback, or rclpy's executor, in half.

Python raises ``KeyboardInterrupt`` at whatever bytecode the main thread runs. Inside rclpy's
executor that was seen in CI twice: ``strategy`` exited 1 with pybind11's ``RuntimeError:
Unable to convert call argument '0'`` out of ``take_message``, and ``record`` printed
``'Task' object has no attribute '_exception'`` for a half-built Task. ``run_node`` now turns
SIGINT into a stop request that its spin loop answers between callbacks
(:class:`roomba_sim.node_params.StopRequest`). Both races are rare (none in 25 SIGINTs to a
busy ``strategy``/``record`` on an idle machine), so this test checks the property that
excludes them, deterministically: a SIGINT that lands in the middle of a callback lets it
finish, and the node exits 0 with no traceback.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap

from conftest import wait_for

BUSY_NODE = textwrap.dedent("""
    import sys, time
    from rclpy.node import Node
    from roomba_sim.node_params import run_node

    class Busy(Node):
        def __init__(self):
            super().__init__("busy")
            self.finished = 0
            self.timer = self.create_timer(0.01, self.work)

        def work(self):
            print("callback started", flush=True)
            start = time.monotonic()
            while time.monotonic() - start < 0.5:     # busy: SIGINT lands in Python code
                pass
            self.finished += 1
            print("callback finished", flush=True)

    sys.exit(run_node("busy", Busy, finish=lambda node: print(
        f"finish after {node.finished} callbacks", flush=True)))
""")


def test_sigint_inside_a_callback_lets_it_finish(ros_env, tmp_path):
    log = open(tmp_path / "busy.log", "w+")
    proc = subprocess.Popen([sys.executable, "-c", BUSY_NODE], env=ros_env, stdout=log,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        def output() -> str:
            log.flush()
            log.seek(0)
            return log.read()

        wait_for(lambda: "callback started" in output(), timeout=30,
                 what="the node's first callback")
        os.killpg(proc.pid, signal.SIGINT)        # 0.5 s of busy callback still to go
        code = proc.wait(timeout=20)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        log.close()
    text = (tmp_path / "busy.log").read_text()
    lines = text.splitlines()
    assert code == 0, text
    assert "Traceback" not in text and "Exception ignored" not in text, text
    assert lines[-1].startswith("finish after ") and lines[-2] == "callback finished", text
    assert lines.count("callback started") == lines.count("callback finished"), text
