#!/usr/bin/env python3
"""Where the map step of `train` spends its CPU: in this process, a forked pool, or Dask.

Runs ``count_bags`` (PFA models 1-3 and the context model) over N bag paths (the shipped grid
bags repeated) in chunks of 16, in one of three modes, and reports what each task measured
inside itself: CPU seconds of its thread and of its whole process (the difference: other
threads, e.g. a Dask worker's event loop), time in the garbage collector, the objects it
tracks, messages deserialised (memo misses), and the driver's CPU.

Run the modes one after another (A/B/A/B): this VM's speed drifts, so compare figures taken
minutes apart only with care.

Usage (after `make`): .venv/bin/python tools/profile_train_map.py 360 serial|pool|dask
"""

from __future__ import annotations

import argparse
import gc
import multiprocessing
import os
import sys
import time
from pathlib import Path

try:
    import lfo_recognizer  # noqa: F401
    import roomba_sim  # noqa: F401
except ImportError:                     # not installed: use the sources next to this script
    _SRC = Path(__file__).resolve().parents[1] / "src"
    sys.path[:0] = [str(_SRC / "roomba_sim"), str(_SRC / "lfo_recognizer")]

from lfo_recognizer.distributed import (  # noqa: E402
    BagSettings,
    ContextFamily,
    PFAFamily,
    count_bags,
    dask_client,
)

ROOT = Path(__file__).resolve().parents[1]
BAGS = sorted(str(p.parent) for p in (ROOT / "bags").glob("*/metadata.yaml"))
FAMILIES = [PFAFamily(m, "ALL") for m in (1, 2, 3)] + [ContextFamily("ALL")]


def _gc_clock() -> dict:
    """This process's GC time and collections, from one gc callback installed once."""
    state = getattr(gc, "_lfo_profile", None)
    if state is None:
        state = gc._lfo_profile = {"seconds": 0.0, "full": 0, "start": 0.0}

        def callback(phase, info):
            if phase == "start":
                state["start"] = time.thread_time()
            else:
                state["seconds"] += time.thread_time() - state["start"]
                state["full"] += info["generation"] == 2
        gc.callbacks.append(callback)
    return state


def measured_chunk(paths: list[str]) -> dict:
    """count_bags over paths, with what it cost this process."""
    from lfo_recognizer import bags

    clock = _gc_clock()
    gc0, full0 = clock["seconds"], clock["full"]
    misses0 = sum(len(m) for m in bags._MEMOS.values())
    proc0, thread0 = time.process_time(), time.thread_time()
    count_bags(paths, BagSettings(), FAMILIES)
    return {"proc": time.process_time() - proc0, "thread": time.thread_time() - thread0,
            "gc": clock["seconds"] - gc0, "full": clock["full"] - full0,
            "misses": sum(len(m) for m in bags._MEMOS.values()) - misses0,
            "tracked": len(gc.get_objects()), "frozen": gc.get_freeze_count(),
            "pid": os.getpid()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("bags", type=int, help="bag paths (the shipped bags repeated)")
    parser.add_argument("mode", choices=["serial", "pool", "dask"])
    args = parser.parse_args()
    import lfo_recognizer.bags  # noqa: F401 - before any fork, as train does
    paths = [BAGS[i % len(BAGS)] for i in range(args.bags)]
    chunks = [paths[i:i + 16] for i in range(0, len(paths), 16)]
    started, cpu = time.perf_counter(), time.process_time()
    if args.mode == "serial":
        results = [measured_chunk(c) for c in chunks]
    elif args.mode == "pool":
        with multiprocessing.get_context("fork").Pool(2) as pool:
            results = list(pool.imap_unordered(measured_chunk, chunks))
    else:
        with dask_client(workers=2) as client:
            results = client.gather([client.submit(measured_chunk, c, pure=False)
                                     for c in chunks])
    wall = time.perf_counter() - started
    n = args.bags
    total = {k: sum(r[k] for r in results) for k in ("proc", "thread", "gc", "full", "misses")}
    print(f"{args.mode}: {n} bags in {wall:.2f} s (cluster start included), driver CPU "
          f"{time.process_time() - cpu:.2f} s, {len({r['pid'] for r in results})} process(es); "
          f"load {os.getloadavg()[0]:.1f}")
    print(f"  inside the tasks: CPU {total['proc'] / n * 1000:.1f} ms/bag (their thread "
          f"{total['thread'] / n * 1000:.1f}; other threads {total['proc'] - total['thread']:.2f}"
          f" s in all), GC {total['gc'] / n * 1000:.2f} ms/bag ({total['full']} full "
          f"collections), {total['misses']} messages deserialised")
    last = results[-1]
    print(f"  objects the GC tracks {last['tracked']}, frozen {last['frozen']}")


if __name__ == "__main__":
    main()
