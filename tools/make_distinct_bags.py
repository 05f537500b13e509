#!/usr/bin/env python3
"""Write N distinct grid bags (each its own random map, strategy and seed) for train benches.

``bench/bench_train_scale.py`` trains on the 36 shipped bags repeated, as issue 11 asks. A
repeated bag's scans are byte-identical to its first copy's, so after the first pass over the
36 bags a serial ``train`` finds every scan in its message memo (keyed on the bytes after the
stamp), while each Dask worker pays that first pass again. A fleet's bags are not copies of
each other. These bags are: the batch simulator (``roomba_sim.batch.simulate_strategies``)
drives strategy ``i % 6`` on ``random_map(seed_i)`` for ``--steps`` steps, and each step is
written as the sim and strategy nodes publish it, a ``scan`` (LaserScan: the grid's 4 beam
ranges, the sim's layout) and the ``cmd_vel`` TwistStamped answering it (same stamp), with
:class:`lfo_recognizer.bags.BagWriter`. ``--check`` reads every bag back and compares its trace
with the simulated one.

Usage (after `make`): .venv/bin/python tools/make_distinct_bags.py OUT [--bags 720] [--steps 1500]
(about 1 minute per 100 bags here, two processes); then e.g.
``train OUT/* --label ALL --out models/ [--workers 2]``.
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
from pathlib import Path

try:
    import lfo_recognizer  # noqa: F401
    import roomba_sim  # noqa: F401
except ImportError:                     # not installed: use the sources next to this script
    _SRC = Path(__file__).resolve().parents[1] / "src"
    sys.path[:0] = [str(_SRC / "roomba_sim"), str(_SRC / "lfo_recognizer")]

import numpy as np

SEED = 90210                      # far from every seed the experiments and tests derive


def write_bags(job: tuple[str, list[int], int]) -> int:
    from geometry_msgs.msg import TwistStamped
    from sensor_msgs.msg import LaserScan

    from lfo_recognizer.bags import BagWriter
    from roomba_sim.batch import simulate_strategies
    from roomba_sim.commands import ACTION_VELOCITIES
    from roomba_sim.sensors import grid_ranges
    from roomba_sim.sim_worlds import GridSimWorld
    from roomba_sim.strategies import STRATEGY_NAMES
    from roomba_sim.world import random_map

    out, indices, steps = job
    for i in indices:
        grid = random_map(SEED + i)
        name = STRATEGY_NAMES[i % len(STRATEGY_NAMES)]
        result = simulate_strategies([grid], [name], steps, [SEED + i])
        scan = LaserScan()
        (scan.angle_min, scan.angle_max, scan.angle_increment, scan.range_min,
         scan.range_max) = GridSimWorld.scan_layout
        cmd = TwistStamped()
        t0 = 1_700_000_000 * 10**9
        with BagWriter(Path(out) / f"{name}_{i:04d}") as bag:
            bag.add_topic("/scan", "sensor_msgs/msg/LaserScan")
            bag.add_topic("/cmd_vel", "geometry_msgs/msg/TwistStamped")
            for t in range(steps):
                ns = t0 + t * 10_000_000
                scan.header.stamp.sec, scan.header.stamp.nanosec = divmod(ns, 10**9)
                row, col = result.positions[0, t]
                scan.ranges = [float(r) for r in grid_ranges(grid, int(row), int(col))]
                bag.write_message("/scan", scan, ns)
                cmd.header.stamp = scan.header.stamp
                vx, vy = ACTION_VELOCITIES[int(result.actions[0, t])]
                cmd.twist.linear.x, cmd.twist.linear.y = vx, vy
                bag.write_message("/cmd_vel", cmd, ns + 1_000_000)
    return len(indices)


def check(out: Path, n: int, steps: int) -> None:
    from lfo_recognizer.bags import read_traces
    from roomba_sim.batch import simulate_strategies
    from roomba_sim.strategies import STRATEGY_NAMES
    from roomba_sim.world import random_map

    for i in range(n):
        name = STRATEGY_NAMES[i % len(STRATEGY_NAMES)]
        (trace,), _ = read_traces([out / f"{name}_{i:04d}"])
        result = simulate_strategies([random_map(SEED + i)], [name], steps, [SEED + i])
        if not (np.array_equal(trace.percepts, result.percepts[0])
                and np.array_equal(trace.actions, result.actions[0])):
            sys.exit(f"{name}_{i:04d}: the bag's trace is not the simulated one")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], epilog="example: "
                                     "tools/make_distinct_bags.py /tmp/distinct --bags 720")
    parser.add_argument("out", type=Path)
    parser.add_argument("--bags", type=int, default=720)
    parser.add_argument("--steps", type=int, default=1500)
    parser.add_argument("--check", type=int, default=12, metavar="N",
                        help="read back the first N bags and compare (default 12)")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    jobs = [(str(args.out), list(range(k, args.bags, 2)), args.steps) for k in range(2)]
    with multiprocessing.get_context("fork").Pool(2) as pool:
        written = sum(pool.map(write_bags, jobs))
    check(args.out, min(args.check, args.bags), args.steps)
    print(f"{written} bags in {args.out} (each a distinct random map; the first "
          f"{min(args.check, args.bags)} read back and checked)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
