#!/usr/bin/env python3
"""Continuous sim in lockstep with the strategy node over DDS vs the raw IR-SIM step rate.

Same run both ways: one world (``--seed``), one strategy and seed, ``--steps`` steps.

* raw: :class:`roomba_sim.irsim_world.IrSimWorld` stepped in this process by the strategy
  (IR-SIM kinematics + lidar + collision handling, no ROS), steps per second;
* DDS: ``sim --ros-args -p world:=diff_drive`` (IR-SIM backend, lockstep) and ``strategy
  --ros-args -p world:=diff_drive`` as separate processes on a private ROS_DOMAIN_ID; the sim
  logs its steps per second from its first scan to ``max_steps``.

Both runs must end in the same pose (the node pipeline reproduces the in-process run).
Exits 1 when DDS / raw < ``--bar`` (default 0.6; the median over ``--rounds`` interleaved
pairs, default 3) or the poses differ. Each run also gives the VM's steal time (/proc/stat):
the share of CPU time the hypervisor gave other guests while this VM's vCPUs were ready,
which slows the two-process DDS run more than the raw loop. The sim's default
``speculate:=true`` takes the next step with the last command while the strategy answers,
once the command repeats (its log gives how many were right);
``--ablation`` adds a ``speculate:=false`` run to every round and prints its median beside.

Usage (after `make`, in the ROS environment of the README's "The ROS-native way", or through
`make bench`): .venv/bin/python bench/bench_diff_drive.py [--steps 600] [--bar 0.6]
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def exe(package: str, name: str) -> str:
    for path in (ROOT / "install" / package / "lib" / package / name,
                 ROOT / "install" / "lib" / package / name):
        if path.exists():
            return str(path)
    sys.exit(f"bench_diff_drive: {package}/{name} is not built; run `make` first")


def raw_rate(world_seed: int, strategy: str, seed: int, steps: int) -> tuple[float, np.ndarray]:
    """Steps per second of IR-SIM driven in-process by the strategy; the final pose."""
    from roomba_sim.diff_drive import random_world
    from roomba_sim.diff_strategies import make_strategy
    from roomba_sim.irsim_world import IrSimWorld

    sim = IrSimWorld(random_world(world_seed), seed=world_seed)
    policy = make_strategy(strategy)
    policy.reset(1)
    rng = np.random.default_rng(seed)
    started = time.perf_counter()
    for _ in range(steps):                   # the sim applies max_steps commands
        v, w = policy.act(sim.ranges()[None, :], np.array([rng.random()]))
        sim.step(float(v[0]), float(w[0]))
    elapsed = time.perf_counter() - started
    pose = sim.pose
    sim.close()
    return steps / elapsed, pose


def dds_rate(world_seed: int, strategy: str, seed: int, steps: int, domain: int,
             speculate: bool = True) -> tuple[float, np.ndarray, str]:
    """Steps per second of sim + strategy nodes in lockstep (the sim's own figure), the final
    pose, and how many steps the sim took ahead ('' without ``speculate``)."""
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain),
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "PYTHONUNBUFFERED": "1"}
    ns = ("-r", f"__ns:=/bench_diff_drive_{os.getpid()}")   # no cross-talk with other runs
    strat = subprocess.Popen([exe("roomba_sim", "strategy"), "--ros-args", *ns,
                              "-p", "world:=diff_drive", "-p", f"strategy:={strategy}",
                              "-p", f"seed:={seed}"], env=env, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        sim = subprocess.run([exe("roomba_sim", "sim"), "--ros-args", *ns,
                              "-p", "world:=diff_drive", "-p", f"seed:={world_seed}",
                              "-p", f"max_steps:={steps}",
                              "-p", "wait_subscribers:=1", "-p", "mode:=lockstep",
                              "-p", f"speculate:={str(speculate).lower()}"],
                             env=env, capture_output=True, text=True, timeout=120)
    finally:
        if strat.poll() is None:
            os.killpg(strat.pid, signal.SIGINT)
        strat.wait(timeout=20)
    out = sim.stdout + sim.stderr
    m = re.search(r"reached at \(([-\d.]+), ([-\d.]+), ([-\d.]+)\) in ([\d.]+) s "
                  r"\((\d+) steps/s\)", out)
    if sim.returncode != 0 or m is None:
        sys.exit(f"bench_diff_drive: the sim failed (exit {sim.returncode}):\n{out[-2000:]}")
    elapsed = float(m.group(4))
    ahead = re.search(r"(\d+) of (\d+) steps taken ahead", out)
    return ((steps - 1) / elapsed, np.array([float(m.group(i)) for i in (1, 2, 3)]),
            f"{ahead[1]} of {ahead[2]} steps taken ahead right" if ahead else "")


def cpu_jiffies() -> tuple[int, int] | None:
    """(steal, total) of the machine's CPU time so far, from /proc/stat (None elsewhere)."""
    try:
        with open("/proc/stat") as f:
            fields = [int(v) for v in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    return (fields[7] if len(fields) > 7 else 0), sum(fields[:8])


def with_steal(run, *args):
    """``run(*args)`` and the share of CPU time the hypervisor stole meanwhile ('steal' in
    /proc/stat: this VM's vCPUs were ready, another guest had the host's cores), or None."""
    before = cpu_jiffies()
    result = run(*args)
    after = cpu_jiffies()
    if before is None or after is None or after[1] <= before[1]:
        return result, None
    return result, (after[0] - before[0]) / (after[1] - before[1])


def percent(share: float | None) -> str:
    return "?" if share is None else f"{100 * share:.1f} %"


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n")[0],
        epilog="example: .venv/bin/python bench/bench_diff_drive.py --ablation")
    parser.add_argument("--steps", type=int, default=600)
    parser.add_argument("--world-seed", type=int, default=3)
    parser.add_argument("--strategy", default="RND_CRASH")
    parser.add_argument("--seed", type=int, default=7, help="the strategy's seed")
    parser.add_argument("--bar", type=float, default=0.6, help="minimum DDS / raw ratio")
    parser.add_argument("--domain", type=int, default=157, help="ROS_DOMAIN_ID of the DDS run")
    parser.add_argument("--rounds", type=int, default=3,
                        help="raw, DDS, raw, DDS, ... this many pairs; the median of their ratios "
                             "is judged (one pair swings 0.5x-0.9x on this shared machine)")
    parser.add_argument("--ablation", action="store_true",
                        help="also run the sim with speculate:=false in every round (its order "
                             "against the default alternates) and print its median ratio")
    args = parser.parse_args()
    try:
        import roomba_sim  # noqa: F401
    except ImportError:
        sys.exit("bench_diff_drive: roomba_sim is not on the path; run it in the ROS "
                 "environment (export AMENT_PREFIX_PATH=$PWD/.venv; source install/setup.bash) "
                 "or through `make bench`")

    ratios, plain_ratios, steals, same = [], [], [], True
    for round_ in range(max(1, args.rounds)):
        (raw, raw_pose), raw_steal = with_steal(raw_rate, args.world_seed, args.strategy,
                                                args.seed, args.steps)
        runs = {}
        order = (True, False) if round_ % 2 == 0 else (False, True)
        for speculate in order if args.ablation else (True,):
            runs[speculate] = with_steal(dds_rate, args.world_seed, args.strategy, args.seed,
                                         args.steps, args.domain, speculate)
        for speculate, ((dds, dds_pose, ahead), dds_steal) in sorted(runs.items(),
                                                                     reverse=True):
            (ratios if speculate else plain_ratios).append(dds / raw)
            steals += [raw_steal, dds_steal]
            same &= bool(np.allclose(raw_pose, dds_pose, atol=0.006))  # the sim logs 2 decimals
            print(f"{args.strategy} on world {args.world_seed}, {args.steps} steps: raw IR-SIM "
                  f"{raw:.0f} steps/s, sim + strategy over DDS (lockstep"
                  f"{'' if speculate else ', speculate:=false'}) {dds:.0f} steps/s: "
                  f"{dds / raw:.2f}x; final pose raw {np.round(raw_pose, 2).tolist()}, "
                  f"DDS {dds_pose.tolist()}" + (f"; {ahead}" if ahead else "")
                  + f"; steal time raw {percent(raw_steal)}, DDS {percent(dds_steal)}")
    ratio = float(np.median(ratios))
    known = [s for s in steals if s is not None]
    print(f"DDS / raw, median of {len(ratios)} interleaved pairs: {ratio:.2f}x (bar {args.bar}x; "
          f"pairs {', '.join(f'{r:.2f}' for r in ratios)}); final poses "
          f"{'the same' if same else 'DIFFERENT'} both ways; the VM's steal time up to "
          f"{percent(max(known) if known else None)} (other guests on the host's cores)")
    if plain_ratios:
        print(f"ablation, speculate:=false: median {float(np.median(plain_ratios)):.2f}x "
              f"(pairs {', '.join(f'{r:.2f}' for r in plain_ratios)})")
    return 0 if ratio >= args.bar and same else 1


if __name__ == "__main__":
    sys.exit(main())
