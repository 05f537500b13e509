"""A newcomer's first hour (issue 10): every executable answers ``--help`` without touching
anything, misspelled parameters are warned about with the closest name, start-up-only
parameters refuse ``ros2 param set``, bad arguments are one line and exit 2 before any work,
Ctrl-C during start-up is exit 130 (0 for a node) without a traceback, nodes under a
namespace log with it, and a lockstep recording made the documented way holds every step
even under CPU load."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
import yaml
from conftest import ROOT, executable, wait_for
from test_live_recognition import rclpy_node  # noqa: F401  (fixture)

from lfo_cloner.clone_node import PARAMETERS as CLONE_PARAMETERS
from lfo_recognizer.recognize_node import PARAMETERS as RECOGNIZE_PARAMETERS
from lfo_recognizer.record_node import PARAMETERS as RECORD_PARAMETERS
from roomba_sim.driver_node import driver_parameters
from roomba_sim.node_params import _shown, logger_name
from roomba_sim.sim_node import PARAMETERS as SIM_PARAMETERS
from roomba_sim.strategy_node import PARAMETERS as STRATEGY_PARAMETERS

NODES = {("roomba_sim", "sim"): SIM_PARAMETERS,
         ("roomba_sim", "strategy"): driver_parameters(STRATEGY_PARAMETERS),
         ("lfo_recognizer", "record"): RECORD_PARAMETERS,
         ("lfo_recognizer", "recognize"): RECOGNIZE_PARAMETERS,
         ("lfo_cloner", "clone"): driver_parameters(CLONE_PARAMETERS)}
TOOLS = [("lfo_recognizer", "train"), ("lfo_recognizer", "train_classifier"),
         ("lfo_recognizer", "plot"),
         ("lfo_recognizer", "experiment"), ("lfo_cloner", "fit"), ("lfo_cloner", "experiment")]


def run(ros_env, cwd, package, name, *args, timeout=60):
    return subprocess.run([str(executable(package, name)), *args], env=ros_env, cwd=cwd,
                          capture_output=True, text=True, timeout=timeout)


# ------------------------------------------------------------------------------- --help
@pytest.mark.parametrize("package,name", list(NODES))
@pytest.mark.parametrize("flag", ["--help", "-h"])
def test_node_help_lists_every_declared_parameter_and_touches_nothing(
        ros_env, tmp_path, package, name, flag):
    started = time.monotonic()
    result = run(ros_env, tmp_path, package, name, flag, timeout=30)
    assert result.returncode == 0, result.stderr
    assert list(tmp_path.iterdir()) == [], "--help left files behind (record made a bag?)"
    assert "Traceback" not in result.stderr and "[ERROR]" not in result.stderr
    assert result.stdout.startswith(f"usage: ros2 run {package} {name}")
    for parameter, (default, meaning) in NODES[(package, name)].items():
        line = next((ln for ln in result.stdout.splitlines()
                     if ln.split()[:1] == [parameter]), None)
        assert line is not None, f"--help does not list {parameter}"
        assert line.split(None, 1)[1].startswith(_shown(default) + " "), line
        assert meaning.split()[0] in line, line
    assert "example:" in result.stdout
    assert time.monotonic() - started < 20      # no node, no discovery wait


@pytest.mark.parametrize("package,name", TOOLS)
def test_tool_help_shows_an_example(ros_env, tmp_path, package, name):
    result = run(ros_env, tmp_path, package, name, "--help")
    assert result.returncode == 0 and "example" in result.stdout, result.stderr
    assert list(tmp_path.iterdir()) == []


#: the scripts of bench/ and tools/ (run with the venv's python, not installed)
SCRIPTS = sorted(p.relative_to(ROOT).as_posix()
                 for p in [*ROOT.glob("bench/*.py"), *ROOT.glob("tools/*.py")])


@pytest.mark.parametrize("script", SCRIPTS)
def test_script_help_starts_nothing(ros_env, tmp_path, script):
    """``--help`` of every bench and tool prints its usage and exits 0 before any work
    (tools/make_maps.py once wrote into a directory named --help)."""
    result = subprocess.run([sys.executable, str(ROOT / script), "--help"], env=ros_env,
                            cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("usage:") and "Traceback" not in result.stderr
    assert list(tmp_path.iterdir()) == []


def test_fit_help_states_its_default_learner(ros_env, tmp_path):
    out = run(ros_env, tmp_path, "lfo_cloner", "fit", "--help").stdout
    assert "(default: DT)" in " ".join(out.split())


# --------------------------------------------------------------- unknown parameter names
def test_misspelled_parameters_are_warned_once_with_the_closest_name(ros_env, tmp_path):
    result = run(ros_env, tmp_path, "roomba_sim", "sim", "--ros-args", "-p", "mapp:=office",
                 "-p", "max_steps:=2", "-p", "mode:=rate", "-p", "rate_hz:=100",
                 "-p", "widnow:=3", "-p", "zzzz:=1")
    assert result.returncode == 0, result.stderr
    warnings = [ln for ln in result.stderr.splitlines() if "unknown parameter" in ln]
    assert len(warnings) == 3, result.stderr
    assert "unknown parameter 'mapp' (did you mean 'map'?)" in result.stderr
    (zzzz,) = [ln for ln in warnings if "'zzzz'" in ln]     # no close name: all of them
    assert "'zzzz'; this node has " in zzzz and " map, seed" in zzzz, zzzz


def test_params_file_typo_is_warned_under_a_namespace(ros_env, tmp_path):
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"/**/sim": {"ros__parameters": {
        "max_steps": 2, "mode": "Rate", "rate_hz": 100.0, "obstacels": 10}}}))
    result = run(ros_env, tmp_path, "roomba_sim", "sim", "--ros-args", "--params-file",
                 str(params), "-r", "__ns:=/robot1")
    assert result.returncode == 0, result.stderr
    assert "[robot1.sim]: unknown parameter 'obstacels' (did you mean 'obstacles'?)" \
        in result.stderr
    assert "max_steps 2 reached" in result.stderr     # /**/sim matched under /robot1


# ------------------------------------------------------------------ read-only parameters
def test_param_set_on_a_start_up_parameter_is_refused(processes, rclpy_node):  # noqa: F811
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    sim = processes.start("roomba_sim", "sim", ros_args=[
        "-p", "wait_subscribers:=5", "-r", "__node:=ro_sim", "-r", "__ns:=/ro"])
    client = AsyncParameterClient(rclpy_node, "/ro/ro_sim")
    assert client.wait_for_services(timeout_sec=30), processes.output(sim)
    future = client.set_parameters([Parameter("max_steps", value=-3)])
    wait_for(future.done, timeout=15, what="set_parameters to answer")
    result = future.result().results[0]
    assert not result.successful
    assert "read-only" in result.reason
    future = client.get_parameters(["max_steps"])
    wait_for(future.done, timeout=15, what="get_parameters to answer")
    assert future.result().values[0].integer_value == 0
    assert sim.poll() is None
    assert processes.interrupt(sim) == 0


# --------------------------------------------------------------- bad arguments: one line
@pytest.mark.parametrize("package,name,args", [
    ("roomba_sim", "sim", ["--ros-args", "-p", "seed:=-1"]),
    ("roomba_sim", "strategy", ["--ros-args", "-p", "seed:=-2"]),
    ("lfo_cloner", "clone", ["--ros-args", "-p", "seed:=-1", "-p", "model:=x.json"]),
    ("roomba_sim", "sim", ["--ros-args", "-p", "map:=/nonexistent.txt"]),
    ("lfo_recognizer", "experiment", ["--seed", "-1"]),
    ("lfo_cloner", "experiment", ["--seed", "-1"]),
    ("lfo_recognizer", "plot", ["bags/CRASH_office", "--out", "x.txt"]),
    ("lfo_recognizer", "train", ["bags", "--label", "x", "--out", "m", "--obstacle-range",
                                 "-1"]),
    ("lfo_recognizer", "train", ["bags", "--label", "x", "--out", "README.md"]),
    ("lfo_cloner", "fit", ["bags", "--learner", "nope", "--out", "x.json"]),
])
def test_bad_arguments_are_one_line_and_exit_2_before_any_work(ros_env, package, name, args):
    from conftest import ROOT
    started = time.monotonic()
    result = run(ros_env, ROOT, package, name, *args, timeout=30)
    assert result.returncode == 2, result.stderr
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()
             and "Failed to parse global arguments" not in ln]
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    assert time.monotonic() - started < 15          # rejected before reading bags or maps


def test_map_path_error_says_the_file_does_not_exist(ros_env, tmp_path):
    err = run(ros_env, tmp_path, "roomba_sim", "sim", "--ros-args", "-p",
              "map:=/nonexistent.txt").stderr
    assert "map file '/nonexistent.txt' does not exist" in err


def test_choices_are_case_insensitive(ros_env, tmp_path):
    result = run(ros_env, tmp_path, "roomba_sim", "sim", "--ros-args", "-p", "map:=Office",
                 "-p", "mode:=RATE", "-p", "rate_hz:=100", "-p", "max_steps:=2")
    assert result.returncode == 0 and "map office" in result.stderr, result.stderr
    from lfo_cloner.fit import build_parser
    assert build_parser().parse_args(["b", "--learner", "dt", "--out", "x.json"]).learner == "DT"
    from roomba_sim.node_params import choice
    assert choice("score", "Policy", ("joint", "policy")) == "policy"


# ------------------------------------------------------------------ Ctrl-C at start-up
@pytest.mark.parametrize("package,name,args", [
    ("lfo_recognizer", "train", ["bags/CRASH_office", "--label", "x", "--out", "{tmp}"]),
    ("lfo_recognizer", "plot", ["bags/CRASH_office", "--out", "{tmp}/x.png"]),
    ("lfo_cloner", "experiment", ["--maps", "1", "--steps", "50"]),
    ("roomba_sim", "sim", []),
    ("lfo_recognizer", "record", ["--ros-args", "-p", "bag:={tmp}/bag"]),
])
def test_ctrl_c_in_the_first_second_is_quiet(ros_env, tmp_path, package, name, args):
    """SIGINT while Python imports rclpy/numpy/matplotlib, builds the node or starts the
    work: exit 130 for a tool (0 if it had finished), 0 for a node, and no traceback. The
    console-script wrapper's own start-up (about 0.1 s idle, before
    :mod:`roomba_sim.launcher` runs) is out of the project's reach: a traceback wholly inside
    it is tolerated, one that reaches our code is not."""
    from conftest import ROOT
    for i, delay in enumerate((0.3, 0.6, 0.9)):
        work = tmp_path / str(i)
        work.mkdir()
        proc = subprocess.Popen(
            [str(executable(package, name)), *(a.format(tmp=work) for a in args)],
            env=ros_env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
        if "Traceback" in err and not any(f"{pkg}/{pkg}/" in err for pkg in
                                          ("roomba_sim", "lfo_recognizer", "lfo_cloner")):
            continue      # interrupted inside the console-script wrapper, before our code
        assert "Traceback" not in err and "KeyboardInterrupt" not in err, (delay, err)
        # -SIGINT: the signal came while Python was finalising (handlers reset), which a
        # shell reports as 130 too; no traceback either way
        expected = (0,) if (package, name) in NODES else (0, 130)
        assert proc.returncode in (*expected, -signal.SIGINT), (delay, proc.returncode, err)


# ---------------------------------------------------------------------- namespaced logs
def test_logger_name_follows_the_namespace_remap():
    assert logger_name("recognize", ["x", "--ros-args", "-r", "__ns:=/robot1"]) == \
        "robot1.recognize"
    assert logger_name("sim", ["x", "--ros-args", "-r", "__node:=s2", "-r", "__ns:=/a/b"]) \
        == "a.b.s2"
    assert logger_name("sim", ["x", "--ros-args", "-r", "other:__ns:=/z"]) == "sim"
    assert logger_name("sim", ["x"]) == "sim"


def test_errors_under_a_namespace_name_it(ros_env, tmp_path):
    err = run(ros_env, tmp_path, "lfo_recognizer", "recognize", "--ros-args",
              "-r", "__ns:=/robot1").stderr
    assert "[robot1.recognize]" in err and "[recognize]" not in err, err


# --------------------------------------------------- a complete recording under CPU load
STEPS = 1500
TOPICS = ("/scan", "/cmd_vel", "/obstacles", "/odom")


def recorded(bag) -> dict[str, int]:
    try:
        info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        return {}
    return {t["topic_metadata"]["name"]: t["message_count"]
            for t in info["topics_with_message_count"]}


# Failed once in about ten full-suite runs (2026-12-18, fresh clone at b4394cb): the bag held
# every /scan and /cmd_vel but 1349 /odom and 1350 /obstacles of 1500, with no ack-timeout
# warning from the sim; it passed 8 times alone, 2 of them beside 4 more busy loops. The
# recorder learns those two topics' types from the graph, so it subscribes them only once the
# sim's publishers appear; the sim started start_delay after scan matched, before that under
# load, and the first ~150 steps went to no one. The sim now also waits until no reader
# joined obstacles or odom for start_delay (test_sim_start_waits_until_no_reader_joined...).
# The reruns stay for DDS timing on a loaded machine; a systematic loss still fails.
@pytest.mark.flaky(reruns=2)
def test_lockstep_recording_under_cpu_load_holds_every_step(processes, tmp_path):
    """README: start record and strategy, then the sim with wait_subscribers:=2; stop
    record once its counts reach the step count. Before the sim waited for its readers'
    acknowledgements, a loaded recorder lost the last ~16 scans when the sim exited."""
    bag = tmp_path / "run"
    record = processes.start("lfo_recognizer", "record", ros_args=["-p", f"bag:={bag}"])
    processes.start("roomba_sim", "strategy", ros_args=[
        "-p", "strategy:=RND_CRASH", "-p", "seed:=5", "-p", "wait_subscribers:=2"])
    wait_for(lambda: "subscribed /scan" in processes.output(record)
             and "subscribed /cmd_vel" in processes.output(record), timeout=60,
             what="record to subscribe /scan and /cmd_vel")
    burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
               for _ in range(max(2, os.cpu_count() or 2))]
    try:
        for burner in burners:
            os.sched_setaffinity(burner.pid, os.sched_getaffinity(0))
        sim = processes.start("roomba_sim", "sim", ros_args=[
            "-p", "map:=random", "-p", "seed:=5", "-p", f"max_steps:={STEPS}",
            "-p", "wait_subscribers:=2"])
        assert sim.wait(timeout=240) == 0, processes.output(sim)
    finally:
        for burner in burners:
            burner.kill()
            burner.wait()
    assert "not every subscriber acknowledged" not in processes.output(sim)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and any(recorded(bag).get(t, 0) < STEPS
                                              for t in TOPICS):
        time.sleep(0.2)
    assert processes.interrupt(record) == 0, processes.output(record)
    counts = recorded(bag)
    # one odom and obstacles per step; a scan re-sent after republish_period (same stamp)
    # and its repeated answer may add to /scan and /cmd_vel
    assert counts.get("/odom") == counts.get("/obstacles") == STEPS, counts
    assert counts.get("/scan", 0) >= STEPS and counts.get("/cmd_vel", 0) >= STEPS, counts
    from lfo_recognizer.bags import read_traces
    traces, _ = read_traces([bag])
    assert len(traces[0]) == STEPS


# ------------------------------------------------------------------ a fresh first build
def test_first_build_prints_no_colcon_warnings(tmp_path):
    """`make` in a fresh copy (no install/ yet) builds without colcon's AMENT_PREFIX_PATH
    warnings about install directories that do not exist yet."""
    import shutil

    from conftest import ROOT
    shutil.copytree(ROOT / "src", tmp_path / "src",
                    ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    for name in ("Makefile", "requirements.txt"):
        shutil.copy2(ROOT / name, tmp_path / name)         # keeps the mtime: no venv rebuild
    (tmp_path / ".venv").symlink_to((ROOT / ".venv").resolve())
    env = {k: v for k, v in os.environ.items() if not k.startswith(("AMENT", "COLCON"))}
    result = subprocess.run(["make", "all"], cwd=tmp_path, env=env, capture_output=True,
                            text=True, timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr
    assert (tmp_path / "install" / "roomba_sim").is_dir()
    assert "WARNING" not in result.stdout + result.stderr, result.stdout + result.stderr


# ----------------------------------------------------- the sim's start: readers settled
class _Publisher:
    def __init__(self, count: int = 0):
        self.count = count

    def get_subscription_count(self) -> int:
        return self.count


def test_sim_start_waits_until_no_reader_joined_for_start_delay(monkeypatch):
    """wait_subscribers counts scan's readers; a reader joining obstacles or odom (a recorder
    that learns their types from the graph subscribes them late) restarts the start_delay."""
    from types import SimpleNamespace

    from roomba_sim import sim_node

    clock = [100.0]
    monkeypatch.setattr(sim_node.time, "monotonic", lambda: clock[0])
    sim = SimpleNamespace(scan_pub=_Publisher(), obstacles_pub=_Publisher(),
                          odom_pub=_Publisher(), wait_subscribers=2, start_delay=0.5,
                          ready_since=None, ready_counts=())
    ready = lambda: sim_node.SimNode.subscribers_ready(sim)      # noqa: E731
    sim.scan_pub.count = 1
    assert not ready()
    sim.scan_pub.count = 2                   # strategy and recorder on scan
    assert not ready()
    clock[0] += 0.4
    sim.odom_pub.count = sim.obstacles_pub.count = 1        # the recorder, 0.4 s later
    assert not ready()
    clock[0] += 0.4                          # 0.8 s after scan matched, 0.4 s after odom
    assert not ready()
    clock[0] += 0.11
    assert ready()
    sim.scan_pub.count = 1                   # a reader left before the start: wait again
    assert not ready()
    sim.wait_subscribers = 0                 # no wait asked: start at once
    assert ready()
