"""train / fit on Dask: a real `dask scheduler` and two `dask worker` processes on localhost,
used through --scheduler; --workers N (LocalCluster); bad bags named or skipped."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import ROOT, wait_for

BAGS = sorted(p.parent for p in (ROOT / "bags").glob("*/metadata.yaml"))  # grid bags
DASK = shutil.which("dask", path=str(Path(sys.executable).parent)) or shutil.which("dask")


def stop(procs: list[subprocess.Popen]) -> None:
    for proc in procs:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
    for proc in procs:
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory, ros_env):
    """tcp://127.0.0.1:PORT of a scheduler with two single-threaded worker processes."""
    if DASK is None:
        pytest.fail("the dask command is missing: install requirements.txt")
    root = tmp_path_factory.mktemp("dask")
    info = root / "scheduler.json"
    procs = []

    def start(*args: str, name: str) -> None:
        log = open(root / f"{name}.log", "w")
        procs.append(subprocess.Popen([DASK, *args], env=ros_env, stdout=log,
                                      stderr=subprocess.STDOUT, start_new_session=True,
                                      cwd=root))
    try:
        start("scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
              "--scheduler-file", str(info), name="scheduler")
        wait_for(lambda: info.exists() and info.stat().st_size > 0, timeout=60,
                 what="the scheduler file")
        address = json.loads(info.read_text())["address"]
        for n in (1, 2):
            start("worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard",
                  "--local-directory", str(root / f"w{n}"), "--name", f"w{n}", name=f"w{n}")
        from distributed import Client
        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=60)
            assert len(client.scheduler_info()["workers"]) == 2
        yield address
    finally:
        stop(procs[::-1])
        assert all(p.poll() is not None for p in procs)


def train(processes, out: Path, *args: str, bags=BAGS[:8]):
    return processes.run("lfo_recognizer", "train", *map(str, bags), "--label", "ALL",
                         "--out", str(out), *args, timeout=120)


def model_bytes(directory: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(directory.glob("*.json"))}


def test_train_and_fit_through_a_scheduler_are_bit_identical(processes, cluster, tmp_path):
    serial = train(processes, tmp_path / "serial")
    assert serial.returncode == 0, serial.stderr
    remote = train(processes, tmp_path / "remote", "--scheduler", cluster)
    assert remote.returncode == 0, remote.stderr
    assert "12000 steps from 8 bag(s)" in remote.stdout
    assert model_bytes(tmp_path / "remote") == model_bytes(tmp_path / "serial")
    assert sorted(model_bytes(tmp_path / "serial")) == [  # the PFAs and the context model
        "ALL.context.json", "ALL.model1.json", "ALL.model2.json", "ALL.model3.json"]
    for where in ([], ["--scheduler", cluster]):
        out = tmp_path / f"knn{len(where)}.json"
        fit = processes.run("lfo_cloner", "fit", *map(str, BAGS[:4]), "--learner", "KNN",
                            "--model", "3", "--out", str(out), *where, timeout=120)
        assert fit.returncode == 0, fit.stderr
    assert (tmp_path / "knn0.json").read_bytes() == (tmp_path / "knn2.json").read_bytes()


def test_a_bad_bag_on_a_worker_is_named_or_skipped(processes, cluster, tmp_path):
    bad = tmp_path / "broken_bag"
    bad.mkdir()
    (bad / "broken_bag_0.mcap").write_bytes(b"\x89MCAP0\r\n" + os.urandom(64))
    bags = [BAGS[0], bad, BAGS[1]]
    failed = train(processes, tmp_path / "m", "--scheduler", cluster, bags=bags)
    assert failed.returncode == 2 and "Traceback" not in failed.stderr, failed.stderr
    lines = failed.stderr.strip().splitlines()
    assert len(lines) == 1 and str(bad) in lines[0] and "--skip-bad" in lines[0], lines
    skipped = train(processes, tmp_path / "m", "--scheduler", cluster, "--skip-bad",
                    bags=bags)
    assert skipped.returncode == 0, skipped.stderr
    assert f"skipped {bad}" in skipped.stderr and "3000 steps from 2 bag(s)" in skipped.stdout
    assert "1 bad bag(s) skipped" in skipped.stdout


def test_train_on_a_local_cluster_of_two_workers(processes, tmp_path):
    serial = train(processes, tmp_path / "serial", "--model", "3")
    local = train(processes, tmp_path / "local", "--model", "3", "--workers", "2")
    assert serial.returncode == 0 and local.returncode == 0, local.stderr
    assert model_bytes(tmp_path / "local") == model_bytes(tmp_path / "serial")
    bad = train(processes, tmp_path / "x", "--workers", "0")
    assert bad.returncode == 2 and "--workers 0" in bad.stderr
