#!/usr/bin/env python3
"""Regenerate bags/: the six strategies' training sessions on the six training maps.

For each strategy s and training map m (roomba_sim.world.TRAINING_MAPS), runs the real nodes as
separate processes on a private ROS_DOMAIN_ID -- ``record`` (all five topics), ``strategy``
(seed = derive_seeds(DEFAULT_SEED, 36, stream=1)[6 s + m], as
lfo_recognizer.recognition.training_traces seeds agent 6 s + m) and ``sim`` (lockstep,
max_steps 1500, wait_subscribers 2) -- then SIGINT to the recorder, which closes
bags/<STRATEGY>_<map>/. Every bag's trace is then checked to equal the simulated training
trace, so training from bags/ gives the same models as training in simulation.

Usage (after `make`): .venv/bin/python tools/make_bags.py [--out bags] [--steps 1500] [--jobs 2]
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
INSTALL = ROOT / "install"
TYPES = {"scan": "sensor_msgs/msg/LaserScan", "cmd_vel": "geometry_msgs/msg/TwistStamped",
         "obstacles": "std_msgs/msg/UInt8", "odom": "nav_msgs/msg/Odometry",
         "map": "nav_msgs/msg/OccupancyGrid"}


def exe(package: str, name: str) -> str:
    for path in (INSTALL / package / "lib" / package / name, INSTALL / "lib" / package / name):
        if path.exists():
            return str(path)
    sys.exit(f"make_bags: {package}/{name} is not built; run `make` first")


def recorded(bag: Path, topic: str) -> int:
    """Messages of ``topic`` the recorder has written so far (its provisional metadata.yaml)."""
    import yaml
    try:
        info = yaml.safe_load((bag / "metadata.yaml").read_text())
        for t in info["rosbag2_bagfile_information"]["topics_with_message_count"]:
            if t["topic_metadata"]["name"] == topic:
                return int(t["message_count"])
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        pass
    return 0


def wait_recorded(bag: Path, topic: str, count: int, timeout: float = 30.0) -> None:
    """Wait until the recorder has caught up with the sim (it may lag behind a fast run)."""
    deadline = time.monotonic() + timeout
    while recorded(bag, topic) < count and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(0.2)


def record_session(out: Path, strategy: str, grid: str, seed: int, steps: int, domain: int,
                   log_dir: Path, world_args: tuple[str, ...] = (),
                   types: dict[str, str] | None = None, name: str | None = None) -> Path:
    """One sim + strategy + record session; returns the bag directory.

    ``world_args`` are extra ``-p`` arguments of both sim and strategy (the diff-drive world:
    ``world:=diff_drive``; then ``grid`` is the sim's ``seed``), ``types`` the topics recorded.
    """
    types = TYPES if types is None else types
    bag = out / (name or f"{strategy}_{grid}")
    if bag.exists():
        shutil.rmtree(bag)
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE":
           "LOCALHOST", "PYTHONUNBUFFERED": "1"}
    logs = {k: open(log_dir / f"{bag.name}.{k}.log", "w") for k in ("record", "strategy",
                                                                     "sim")}

    def start(package, name, *ros_args):
        return subprocess.Popen([exe(package, name), "--ros-args", *ros_args], env=env,
                                stdout=logs[name], stderr=subprocess.STDOUT,
                                start_new_session=True)

    topics = list(types)
    record = start("lfo_recognizer", "record", "-p", f"bag:={bag}",
                   "-p", f"topics:=[{','.join(topics)}]",
                   "-p", f"types:=[{','.join(types[t] for t in topics)}]")
    strat = start("roomba_sim", "strategy", "-p", f"strategy:={strategy}", "-p", f"seed:={seed}",
                  "-p", "wait_subscribers:=2", *world_args)  # answer once sim + record listen
    place = ("-p", f"seed:={grid}") if world_args else ("-p", f"map:={grid}")
    try:
        time.sleep(1.5)
        sim = start("roomba_sim", "sim", *place, "-p", f"max_steps:={steps}",
                    "-p", "wait_subscribers:=2", "-p", "mode:=lockstep", *world_args)
        if sim.wait(timeout=600) != 0:
            raise RuntimeError(f"sim exited {sim.returncode}; see {logs['sim'].name}")
        wait_recorded(bag, "/scan", steps)
    finally:
        for proc in (record, strat):
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGINT)
        codes = [record.wait(timeout=30), strat.wait(timeout=30)]
        for log in logs.values():
            log.close()
    if codes[0] != 0:
        raise RuntimeError(f"record exited {codes[0]}; see {logs['record'].name}")
    return bag


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=ROOT / "bags")
    parser.add_argument("--steps", type=int, default=1500)
    parser.add_argument("--jobs", type=int, default=2, help="sessions run at once")
    parser.add_argument("--domain", type=int, default=os.getpid() % 100 + 100,
                        help="first ROS_DOMAIN_ID (one per job)")
    args = parser.parse_args()

    from lfo_recognizer.bags import read_traces
    from lfo_recognizer.recognition import DEFAULT_SEED, derive_seeds, training_traces
    from roomba_sim.strategies import STRATEGY_NAMES
    from roomba_sim.world import TRAINING_MAPS

    args.out.mkdir(parents=True, exist_ok=True)
    log_dir = ROOT / "log" / "make_bags"
    log_dir.mkdir(parents=True, exist_ok=True)
    seeds = derive_seeds(DEFAULT_SEED, len(STRATEGY_NAMES) * len(TRAINING_MAPS), stream=1)
    jobs = [(s, m, strategy, grid, seeds[s * len(TRAINING_MAPS) + m])
            for s, strategy in enumerate(STRATEGY_NAMES)
            for m, grid in enumerate(TRAINING_MAPS)]
    started = time.monotonic()

    def run(i_job):
        i, (s, m, strategy, grid, seed) = i_job
        domain = args.domain + i % max(args.jobs, 1)
        bag = record_session(args.out, strategy, grid, seed, args.steps, domain, log_dir)
        print(f"[{time.monotonic() - started:6.1f} s] {bag.name} (seed {seed})", flush=True)
        return bag

    with ThreadPoolExecutor(max_workers=max(args.jobs, 1)) as pool:
        bags = list(pool.map(run, enumerate(jobs)))

    expected = training_traces(steps=args.steps)
    mismatches = 0
    for (_, m, strategy, _, _), bag in zip(jobs, bags):
        (trace,), (stats,) = read_traces(bag)
        want = expected[strategy][m]
        same = (len(trace) == len(want) and np.array_equal(trace.percepts, want.percepts)
                and np.array_equal(trace.actions, want.actions))
        mismatches += not same
        if not same:
            print(f"MISMATCH {bag.name}: {len(trace)} steps; {stats.summary()}")
    size = sum(f.stat().st_size for f in args.out.rglob("*") if f.is_file())
    print(f"{len(bags)} bags, {size / 1e6:.1f} MB in {args.out}; "
          f"{len(bags) - mismatches}/{len(bags)} traces equal the simulated training traces; "
          f"{time.monotonic() - started:.0f} s")
    return 1 if mismatches else 0


if __name__ == "__main__":
    sys.exit(main())
