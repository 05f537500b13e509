"""Two hosts on one machine: the robot on one, the recorder and recogniser on the other (issue 5).

The test builds the two "hosts" itself: network namespaces A and B joined by a veth pair with
private addresses (10.231.0.1/24 in A, 10.231.0.2/24 in B) and ``lo`` up in each; the
namespaces have no other interface and no default route, so no packet can leave the machine.
``sim`` + ``strategy`` run in A (``ip netns exec A ...``), ``record`` + ``recognize`` in B.
Inside the namespaces ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``, so DDS discovery (multicast)
and data cross the veth; outside them every participant keeps ``LOCALHOST`` (conftest), and this
test starts none outside.

Checks, against the single-host reference (the batch agent with the same map, strategy and
seeds, which the single-host live tests prove the nodes reproduce exactly):

* the bag recorded in B holds the robot's trace step for step (1500 steps, nothing unpaired);
* ``recognize`` in B saw all 1500 observations, its logged risks equal the offline policy
  risks of that trace and it names the strategy (the offline argmin);
* the data really went over the link (veth byte counters), not through shared memory;
* every process exits 0 on SIGINT; namespaces and processes are gone after the test.

Skipped, with the reason, where ``ip`` is missing, the user is not root, or ``ip netns add``
is refused (containers without CAP_SYS_ADMIN).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import time

import numpy as np
import pytest
from conftest import Processes, executable, wait_for
from test_live_recognition import models  # noqa: F401  (fixture: Model-1 PFAs)
from test_record_train import recorded

from lfo_recognizer.bags import read_traces
from lfo_recognizer.pfa import PFA
from roomba_sim.batch import simulate_strategies
from roomba_sim.world import random_map

STEPS = 1500
STRATEGY, SEED = "RND_WALK", 11          # sim seed (random map) = strategy seed
ADDRESSES = ("10.231.0.1/24", "10.231.0.2/24")
# UDP socket buffers of the DDS participants in the namespaces (Fast DDS XML profile; the
# kernel caps them at net.core.rmem_max/wmem_max). 0 keeps Fast DDS's defaults (the system's
# 208 KiB), with which a loaded machine overflows the receive buffers on B: see
# docs/reliability.md.
SOCKET_BUFFER = int(os.environ.get("LFO_MULTIHOST_SOCKET_BUFFER", 4 << 20))
FASTDDS_PROFILE = """<?xml version="1.0" encoding="UTF-8"?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="multihost" is_default_profile="true">
    <rtps>
      <sendSocketBufferSize>{size}</sendSocketBufferSize>
      <listenSocketBufferSize>{size}</listenSocketBufferSize>
    </rtps>
  </participant>
</profiles>
"""
RISK_LINE = re.compile(r"step (\d+): (.*) -> (\w+)")


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30,
                          check=check)


def _netns_unavailable() -> str | None:
    """Why network namespaces cannot be used here, or None."""
    if shutil.which("ip") is None:
        return "`ip` (iproute2) is not installed: apt-get install -y iproute2"
    if os.geteuid() != 0:
        return "network namespaces need root (ip netns add); run the suite as root"
    probe = f"lfoprobe{os.getpid()}"
    result = _ip("netns", "add", probe, check=False)
    if result.returncode != 0:
        return f"`ip netns add` is not permitted here: {result.stderr.strip()}"
    _ip("netns", "del", probe, check=False)
    return None


class NetnsProcesses(Processes):
    """conftest's Processes, each command run as ``ip netns exec NS <exe> ...``.

    ``ip netns exec`` execs the node, so the pid (and process group, a new session) is the
    node's own; stop_all ends each group with SIGINT, then SIGKILL.
    """

    def start_in(self, netns: str, package: str, name: str,
                 ros_args: list[str]) -> subprocess.Popen:
        cmd = ["ip", "netns", "exec", netns, str(executable(package, name)),
               "--ros-args", *ros_args]
        log = open(self.log_dir / f"{len(self.procs)}-{netns}-{name}.log", "w+")
        proc = subprocess.Popen(cmd, env=self.env, stdout=log, stderr=subprocess.STDOUT,
                                start_new_session=True, text=True)
        proc.log = log  # type: ignore[attr-defined]
        self.procs.append(proc)
        return proc


@pytest.fixture
def hosts():
    """Namespaces (A, B) joined by a veth pair; deleted, with anything left in them, after."""
    reason = _netns_unavailable()
    if reason:
        pytest.skip(f"multi-host test skipped: {reason}")
    tag = f"{os.getpid() % 100000}"
    a, b = f"lfo{tag}A", f"lfo{tag}B"          # also the veth ends' names (≤ 15 chars)
    try:
        _ip("netns", "add", a)
        _ip("netns", "add", b)
        _ip("link", "add", a, "type", "veth", "peer", "name", b)
        for ns, address in zip((a, b), ADDRESSES):
            _ip("link", "set", ns, "netns", ns)
            _ip("-n", ns, "addr", "add", address, "dev", ns)
            _ip("-n", ns, "link", "set", "lo", "up")
            _ip("-n", ns, "link", "set", ns, "up")
        yield a, b
    finally:
        for ns in (a, b):
            pids = _ip("netns", "pids", ns, check=False).stdout.split()
            for pid in pids:                 # only processes this test started live there
                try:
                    os.kill(int(pid), signal.SIGKILL)
                except ProcessLookupError:
                    pass
            _ip("netns", "del", ns, check=False)
        _ip("link", "del", a, check=False)   # if setup failed before the move
        assert not {a, b} & set(_ip("netns", "list", check=False).stdout.split())


@pytest.fixture
def netns_processes(ros_env, tmp_path):
    env = {**ros_env, "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}
    env.pop("ROS_STATIC_PEERS", None)
    if SOCKET_BUFFER:
        profile = tmp_path / "fastdds_multihost.xml"
        profile.write_text(FASTDDS_PROFILE.format(size=SOCKET_BUFFER))
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(profile)
    procs = NetnsProcesses(env, tmp_path)
    yield procs
    procs.stop_all()


def _tx_bytes(ns: str) -> int:
    """Bytes sent by the veth end in ``ns`` (its own name)."""
    (link,) = json.loads(_ip("-n", ns, "-j", "-s", "link", "show", ns).stdout)
    return int(link["stats64"]["tx"]["bytes"])


def _link_drops(ns: str) -> tuple[int, int]:
    """(tx dropped, rx dropped) of the veth end in ``ns``."""
    (link,) = json.loads(_ip("-n", ns, "-j", "-s", "link", "show", ns).stdout)
    return link["stats64"]["tx"]["dropped"], link["stats64"]["rx"]["dropped"]


def _udp_counters(ns: str) -> dict[str, int]:
    """The UDP counters of ``ns`` (/proc/net/snmp is per network namespace)."""
    lines = [line.split() for line in subprocess.run(
        ["ip", "netns", "exec", ns, "cat", "/proc/net/snmp"], capture_output=True, text=True,
        timeout=30).stdout.splitlines() if line.startswith("Udp:")]
    return dict(zip(lines[0][1:], map(int, lines[1][1:]))) if len(lines) >= 2 else {}


def _logged_risks(log: str, step: int) -> tuple[dict[str, float], str]:
    """The risks and label ``recognize`` logged at ``step`` (log_every divides it)."""
    for match in RISK_LINE.finditer(log):
        if int(match.group(1)) == step:
            risks = {name: float(value) for name, value in
                     (item.split("=") for item in match.group(2).split())}
            return risks, match.group(3)
    raise AssertionError(f"recognize logged no line for step {step}:\n{log}")


def test_two_hosts_over_veth(hosts, netns_processes, models, tmp_path):  # noqa: F811
    a, b = hosts
    procs = netns_processes
    # the namespaces hold nothing but lo and the veth end, and no default route
    for ns in hosts:
        links = {line.split(":")[1].strip().split("@")[0]
                 for line in _ip("-n", ns, "-o", "link", "show").stdout.splitlines()}
        assert links == {"lo", ns}, links
        assert "default" not in _ip("-n", ns, "route", "show").stdout
    t0 = time.monotonic()
    bag = tmp_path / "remote"
    record = procs.start_in(b, "lfo_recognizer", "record", ["-p", f"bag:={bag}"])
    recognize = procs.start_in(b, "lfo_recognizer", "recognize", [
        "-p", f"models:={models}", "-p", "score:=policy", "-p", "log_every:=500"])
    wait_for(lambda: "PFAs of memory model 1" in procs.output(recognize), timeout=30,
             what="recognize to load its models")
    tx_before = _tx_bytes(a)
    # scan and cmd_vel each have three subscribers: strategy|sim on A, record + recognize on B
    strategy = procs.start_in(a, "roomba_sim", "strategy", [
        "-p", f"strategy:={STRATEGY}", "-p", f"seed:={SEED}", "-p", "wait_subscribers:=3"])
    sim = procs.start_in(a, "roomba_sim", "sim", [
        "-p", "map:=random", "-p", f"seed:={SEED}", "-p", f"max_steps:={STEPS}",
        "-p", "wait_subscribers:=3"])
    assert sim.wait(timeout=120) == 0, procs.output(sim)
    sim_log = procs.output(sim)
    assert f"max_steps {STEPS} reached" in sim_log and "0 stale and 0 bad" in sim_log, sim_log
    udp, udp_a = _udp_counters(b), _udp_counters(a)
    wait_for(lambda: recorded(bag, "/scan") >= STEPS and recorded(bag, "/cmd_vel") >= STEPS,
             timeout=20, what=f"the recorder on B to catch up with the sim on A (it has "
             f"{recorded(bag, '/scan')} scans, {recorded(bag, '/cmd_vel')} commands; UDP in B: "
             f"{ {k: udp.get(k) for k in ('InDatagrams', 'RcvbufErrors', 'InErrors')} }, "
             f"UDP in A: { {k: udp_a.get(k) for k in ('OutDatagrams', 'SndbufErrors')} }, "
             f"veth drops (A tx, B rx): {_link_drops(a)[0]}, {_link_drops(b)[1]}; "
             f"{sim_log.splitlines()[-1]})")
    wait_for(lambda: f"step {STEPS}:" in procs.output(recognize), timeout=30,
             what=f"recognize on B to reach step {STEPS}")
    sent = _tx_bytes(a) - tx_before
    drops = _udp_counters(b).get("RcvbufErrors")
    for proc in (strategy, record, recognize):
        assert procs.interrupt(proc) == 0, procs.output(proc)
    elapsed = time.monotonic() - t0
    assert "closed" in procs.output(record), procs.output(record)
    assert f"paired {STEPS}" in procs.output(recognize), procs.output(recognize)

    # the single-host reference: the batch agent with the same map and seeds
    reference = simulate_strategies([random_map(SEED)], [STRATEGY], STEPS, [SEED])
    (trace,), (stats,) = read_traces(bag)
    assert stats.steps == STEPS and stats.pairing.unpaired_scans == 0, stats.summary()
    assert np.array_equal(trace.percepts, reference.percepts[0]), "percepts differ"
    assert np.array_equal(trace.actions, reference.actions[0]), "actions differ"

    pfas = {p.stem: PFA.load(p) for p in models.glob("*.json")}
    expected = {name: pfa.risk((reference.percepts[0], reference.actions[0]), score="policy")
                for name, pfa in pfas.items()}
    live, label = _logged_risks(procs.output(recognize), STEPS)
    assert live.keys() == expected.keys()
    for name, value in expected.items():             # logged with 3 decimals
        assert live[name] == pytest.approx(value, abs=6e-4), (name, live, expected)
    assert label == min(expected, key=expected.get) == STRATEGY

    # data crossed the veth (UDP), at least one scan per step per remote reader
    assert sent > STEPS * 2 * 100, f"only {sent} bytes left A over the veth"
    print(f"\nmulti-host: {STEPS} steps, {sent / 1e6:.2f} MB A->B over the veth, "
          f"{drops} UDP receive-buffer drops on B, {elapsed:.1f} s from the first node to the "
          f"last exit; {sim_log.splitlines()[-1]}")
