"""`make demo` (``python -m lfo_recognizer.demo``), a newcomer's first command: ``--help``
starts nothing, and acts 1-2 with the recogniser's default context models name a
deterministic strategy and its clone (which the paper's PFAs, the demo's models before, could
not: it drew only the random strategies). The demo runs in a workspace of its own (links to
``install/`` and ``bags/``), so its ``out/`` stays out of the checkout."""

from __future__ import annotations

import subprocess
import sys

from conftest import INSTALL, ROOT


def run_demo(ros_env, cwd, *args, timeout=240):
    return subprocess.run([sys.executable, "-m", "lfo_recognizer.demo", *args], env=ros_env,
                          cwd=cwd, capture_output=True, text=True, timeout=timeout)


def test_demo_help_starts_nothing(ros_env, tmp_path):
    result = run_demo(ros_env, tmp_path, "--help", timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("usage:") and "--strategy" in result.stdout
    assert list(tmp_path.iterdir()) == []


def test_demo_names_a_deterministic_strategy_and_its_clone(ros_env, tmp_path):
    (tmp_path / "install").symlink_to(INSTALL)
    (tmp_path / "bags").symlink_to(ROOT / "bags")
    result = run_demo(ros_env, tmp_path, "--strategy", "crash", "--seed", "11", "--steps",
                      "300", "--no-diff-drive")
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    assert "trained 6 context models" in result.stdout
    verdicts = [ln for ln in result.stdout.splitlines() if ln.startswith("recognised:")]
    assert verdicts == ["recognised: CRASH   truth: CRASH   (correct; 300 observations)"] * 2, \
        result.stdout[-2000:]
    for png in ("demo.png", "demo_clone.png"):
        assert (tmp_path / "out" / png).stat().st_size > 10_000
    assert "Traceback" not in result.stderr
