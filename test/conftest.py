"""Fixtures for system tests: real nodes as separate processes on a private DDS domain.

Each test session gets its own ROS_DOMAIN_ID and localhost-only discovery; every process a
test starts is run in its own session and ended (SIGINT, then SIGKILL) when the test ends.
Executables are run exactly as ``ros2 run PKG EXE`` would: ``install/lib/PKG/EXE``.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
INSTALL = ROOT / "install"


def executable(package: str, name: str) -> Path:
    """What ``ros2 run package name`` execs."""
    path = INSTALL / package / "lib" / package / name     # colcon's default isolated layout
    if not path.exists():
        path = INSTALL / "lib" / package / name            # --merge-install
    if not path.exists():
        pytest.fail(f"{path} missing: run `make` (colcon build) first")
    return path


@pytest.fixture(scope="session")
def ros_env() -> dict[str, str]:
    """Environment with a private domain id (from the pid) and localhost-only discovery."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(os.getpid() % 200 + 10)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONUNBUFFERED"] = "1"
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    os.environ["ROS_DOMAIN_ID"] = env["ROS_DOMAIN_ID"]         # for in-process test nodes
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    return env


class Processes:
    """Starts node processes and guarantees they are all ended."""

    def __init__(self, env: dict[str, str], log_dir: Path):
        self.env, self.log_dir, self.procs = env, log_dir, []

    def start(self, package: str, name: str, *args: str, ros_args: list[str] | None = None,
              env: dict[str, str] | None = None) -> subprocess.Popen:
        cmd = [str(executable(package, name)), *args]
        if ros_args:
            cmd += ["--ros-args", *ros_args]
        log = open(self.log_dir / f"{len(self.procs)}-{package}-{name}.log", "w+")
        proc = subprocess.Popen(cmd, env={**self.env, **(env or {})}, stdout=log,
                                stderr=subprocess.STDOUT, start_new_session=True, text=True)
        proc.log = log  # type: ignore[attr-defined]
        self.procs.append(proc)
        return proc

    def run(self, package: str, name: str, *args: str, timeout: float = 120,
            **kwargs) -> subprocess.CompletedProcess:
        """Run a command-line tool to completion."""
        return subprocess.run([str(executable(package, name)), *args], env=self.env,
                              capture_output=True, text=True, timeout=timeout, **kwargs)

    @staticmethod
    def output(proc: subprocess.Popen) -> str:
        proc.log.flush()  # type: ignore[attr-defined]
        proc.log.seek(0)  # type: ignore[attr-defined]
        return proc.log.read()  # type: ignore[attr-defined]

    @staticmethod
    def interrupt(proc: subprocess.Popen, sig: int = signal.SIGINT, timeout: float = 15) -> int:
        """Send ``sig`` and wait for the exit code."""
        if proc.poll() is None:
            os.killpg(proc.pid, sig)
        return proc.wait(timeout=timeout)

    def stop_all(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                try:
                    os.killpg(proc.pid, signal.SIGINT)
                    proc.wait(timeout=10)
                except (subprocess.TimeoutExpired, ProcessLookupError):
                    try:
                        os.killpg(proc.pid, signal.SIGKILL)
                    except ProcessLookupError:
                        pass
                    proc.wait(timeout=10)
            proc.log.close()  # type: ignore[attr-defined]


@pytest.fixture
def processes(ros_env, tmp_path):
    procs = Processes(ros_env, tmp_path)
    yield procs
    procs.stop_all()


def wait_for(predicate, timeout: float = 30.0, interval: float = 0.05, what: str = "condition"):
    """Poll ``predicate`` until it is truthy; fail the test with ``what`` on timeout."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    pytest.fail(f"timed out after {timeout:.0f} s waiting for {what}")


sys.path.insert(0, str(Path(__file__).resolve().parent))
