#!/usr/bin/env python3
"""Regenerate bags/diff_drive/: the six continuous strategies on the six training worlds.

For each strategy s and training world m (roomba_sim.diff_drive.TRAINING_SEEDS), runs the real
nodes as separate processes on a private ROS_DOMAIN_ID, as tools/make_bags.py does for the
grid: ``record`` (scan, cmd_vel, map), ``strategy`` (world:=diff_drive, seed =
diff_drive_training_seeds()[6 s + m]) and ``sim`` (world:=diff_drive, IR-SIM, lockstep,
max_steps 3000), then SIGINT to the recorder. Each bag is then rewritten with zstd level 19
in 4 MB chunks (the recorder writes level-3 chunks every 0.5 s; mcap's Writer has no level
option, see compact()), and every bag's commands are checked to equal the batch engine's run
(roomba_sim.diff_batch) of the same strategy, world and seed, so training from these bags is
training on the experiment's training runs.

Usage (after `make`): .venv/bin/python tools/make_diff_drive_bags.py [--out bags/diff_drive]
    [--steps 3000] [--jobs 2] [--check-only]
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from make_bags import ROOT, record_session  # noqa: E402

TYPES = {"scan": "sensor_msgs/msg/LaserScan", "cmd_vel": "geometry_msgs/msg/TwistStamped",
         "map": "nav_msgs/msg/OccupancyGrid"}


def compact(bag: Path) -> None:
    """Rewrite ``bag`` with zstd level 19 in 4 MB chunks (about 40 % smaller)."""
    import mcap.writer
    import zstandard

    from lfo_recognizer.bags import BagReader, BagWriter

    class Zstd19:
        # mcap's Writer calls zstandard.compress(data) (level 3) and takes no level
        @staticmethod
        def compress(data: bytes) -> bytes:
            return zstandard.ZstdCompressor(level=19).compress(data)

    reader = BagReader(bag)
    messages = list(reader.messages())
    topics = reader.topics
    tmp = bag.parent / f".{bag.name}.compact" / bag.name     # same name: same .mcap names
    if tmp.parent.exists():
        shutil.rmtree(tmp.parent)
    saved, mcap.writer.zstandard = mcap.writer.zstandard, Zstd19
    try:
        with BagWriter(tmp, chunk_seconds=1e9, chunk_size=4 << 20) as writer:
            for info in topics.values():
                writer.add_topic(info.name, info.type)
            for m in messages:
                writer.write(m.topic, m.data, log_time_ns=m.log_time,
                             publish_time_ns=m.publish_time)
    finally:
        mcap.writer.zstandard = saved
    shutil.rmtree(bag)
    tmp.rename(bag)
    tmp.parent.rmdir()


def bag_commands(bag: Path) -> np.ndarray:
    """(steps, 2) (linear.x, angular.z) of the bag's cmd_vel, in order, one per stamp."""
    from geometry_msgs.msg import TwistStamped
    from rclpy.serialization import deserialize_message

    from lfo_recognizer.bags import BagReader

    out, seen = [], set()
    for m in BagReader(bag).messages(["/cmd_vel"]):
        msg = deserialize_message(m.data, TwistStamped)
        stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        if stamp not in seen:              # a re-sent scan is answered again, same stamp
            seen.add(stamp)
            out.append((msg.twist.linear.x, msg.twist.angular.z))
    return np.array(out).reshape(-1, 2)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=ROOT / "bags" / "diff_drive")
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--jobs", type=int, default=2, help="sessions run at once")
    parser.add_argument("--domain", type=int, default=151, help="first ROS_DOMAIN_ID")
    parser.add_argument("--only", metavar="NAMES", help="re-record only these bags "
                        "(comma-separated, e.g. ZIGZAG_world105), then check all")
    parser.add_argument("--check-only", action="store_true",
                        help="only check the existing bags against the batch engine")
    args = parser.parse_args()

    from lfo_recognizer.diff_drive import diff_drive_training_seeds, observe_commands
    from roomba_sim.diff_batch import simulate_continuous
    from roomba_sim.diff_drive import TRAINING_SEEDS, random_world
    from roomba_sim.diff_strategies import SENSE_RANGE, STRATEGY_NAMES

    args.out.mkdir(parents=True, exist_ok=True)
    log_dir = ROOT / "log" / "make_bags"
    log_dir.mkdir(parents=True, exist_ok=True)
    seeds = diff_drive_training_seeds()
    jobs = [(strategy, world, seeds[s * len(TRAINING_SEEDS) + m])
            for s, strategy in enumerate(STRATEGY_NAMES)
            for m, world in enumerate(TRAINING_SEEDS)]
    started = time.monotonic()

    def run(i_job):
        i, (strategy, world, seed) = i_job
        bag = record_session(args.out, strategy, world, seed, args.steps,
                             args.domain + i % max(args.jobs, 1), log_dir,
                             world_args=("-p", "world:=diff_drive"), types=TYPES,
                             name=f"{strategy}_world{world}")
        compact(bag)
        print(f"[{time.monotonic() - started:6.1f} s] {bag.name} (seed {seed})", flush=True)
        return bag

    bags = [args.out / f"{strategy}_world{world}" for strategy, world, _ in jobs]
    if not args.check_only:
        only = set(args.only.split(",")) if args.only else {b.name for b in bags}
        todo = [(i, job) for i, job in enumerate(jobs) if bags[i].name in only]
        with ThreadPoolExecutor(max_workers=max(args.jobs, 1)) as pool:
            list(pool.map(run, todo))

    reference = simulate_continuous([random_world(w) for _, w, _ in jobs],
                                    [s for s, _, _ in jobs], args.steps,
                                    [seed for _, _, seed in jobs], observe_commands,
                                    sense_range=SENSE_RANGE)
    mismatches = 0
    for i, bag in enumerate(bags):
        got = bag_commands(bag)
        want = reference.commands[i].astype(np.float64)
        same = got.shape == want.shape and np.allclose(got, want, rtol=0, atol=1e-6)
        mismatches += not same
        if not same:
            print(f"MISMATCH {bag.name}: {len(got)} commands")
    size = sum(f.stat().st_size for f in args.out.rglob("*") if f.is_file())
    print(f"{len(bags)} bags, {size / 1e6:.1f} MB in {args.out}; "
          f"{len(bags) - mismatches}/{len(bags)} command streams equal the batch engine's runs; "
          f"{time.monotonic() - started:.0f} s")
    return 1 if mismatches or size > 20e6 else 0


if __name__ == "__main__":
    os.environ.setdefault("MPLBACKEND", "Agg")
    sys.exit(main())
