#!/usr/bin/env python3
"""Bag -> trace extraction, messages/s, beside rosbags reading + deserialising the same bags.

Both sides handle exactly the scan and cmd_vel messages of the bags: ours reads them, decodes,
discretises and pairs them into traces (lfo_recognizer.bags.read_traces); rosbags reads them
(rosbags.rosbag2.Reader) and deserialises each one (typestore.deserialize_cdr), doing no
pairing at all. Target: ratio >= 1.0. Best of --repeat runs, in one process.

Usage: .venv/bin/python bench/bench_bag_extract.py [BAG_OR_DIR ...] (default: bags/)
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def best(fn, repeat: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return min(times), out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("bags", nargs="*", type=Path, default=[ROOT / "bags"])
    parser.add_argument("--repeat", type=int, default=1)
    args = parser.parse_args()

    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    from lfo_recognizer.bags import expand_bag_paths, read_messages, read_traces

    paths = expand_bag_paths(args.bags)
    store = get_typestore(Stores.ROS2_JAZZY)
    topics = {"/scan", "/cmd_vel"}

    def ours():
        traces, stats = read_traces(paths)
        return sum(s.scans + s.commands for s in stats), sum(len(t) for t in traces)

    def raw():
        return sum(1 for p in paths for _ in read_messages(p, ["scan", "cmd_vel"]))

    def rosbags():
        n = 0
        for p in paths:
            with Reader(p) as reader:
                conns = [c for c in reader.connections if c.topic in topics]
                for conn, _, data in reader.messages(connections=conns):
                    store.deserialize_cdr(data, conn.msgtype)
                    n += 1
        return n

    t_ours, (n_ours, steps) = best(ours, args.repeat)
    t_raw, n_raw = best(raw, args.repeat)
    t_rb, n_rb = best(rosbags, args.repeat)
    if not (n_ours == n_raw == n_rb):
        print(f"message counts differ: ours {n_ours}, raw {n_raw}, rosbags {n_rb}")
        return 1
    rate = {k: n_ours / t for k, t in (("ours", t_ours), ("raw", t_raw), ("rosbags", t_rb))}
    print(f"{len(paths)} bags, {n_ours} scan+cmd_vel messages, {steps} paired steps")
    print(f"  bag -> traces (read, decode, discretise, pair): {rate['ours']:10,.0f} msgs/s")
    print(f"  our reader alone (no decoding):                 {rate['raw']:10,.0f} msgs/s")
    print(f"  rosbags read + deserialise_cdr:                 {rate['rosbags']:10,.0f} msgs/s")
    ratio = rate["ours"] / rate["rosbags"]
    print(f"  ratio extraction / rosbags = {ratio:.2f}x (target >= 1.0x)")
    return 0 if ratio >= 1.0 else 1


if __name__ == "__main__":
    sys.exit(main())
