#!/usr/bin/env python3
"""Where a `train` run's wall time goes: `train` with timestamps at its phases.

Runs ``lfo_recognizer.train.main`` with the arguments given and prints to stderr, for each
phase, the wall time and this process's CPU time since the tool started: the imports, the
Dask cluster's start (``dask_client``), the first chunk's result, the end of the map, the
cluster's stop and the exit. Used for the fixed-cost figures in docs/fleet.md ("The fixed
costs measured phase by phase"); nothing here is used by ``train``.

    PYTHONPATH=src/roomba_sim:src/lfo_recognizer .venv/bin/python tools/train_timeline.py \\
        $(for i in $(seq 0 719); do ls -d bags/*/ | grep -v diff_drive | \\
          sed -n "$((i % 36 + 1))p"; done) --label ALL --out /tmp/models --quiet --workers 2
"""

from __future__ import annotations

import atexit
import contextlib
import sys
import time

STARTED = time.perf_counter()


def log(what: str) -> None:
    print(f"{time.perf_counter() - STARTED:7.3f} s wall, {time.process_time():6.3f} s CPU "
          f"(driver): {what}", file=sys.stderr, flush=True)


def main() -> int:
    if {"-h", "--help"} & set(sys.argv[1:]):
        print(f"usage: {sys.argv[0]} TRAIN_ARGUMENTS...\n\n{__doc__}")
        return 0
    import lfo_recognizer.distributed as dist

    log("lfo_recognizer.distributed imported")
    original_client, original_map = dist.dask_client, dist._map_on_cluster

    @contextlib.contextmanager
    def dask_client(*args, **kwargs):
        log("dask_client entered (imports distributed, starts the cluster)")
        with original_client(*args, **kwargs) as client:
            log("cluster ready" if client is not None else "no cluster (serial)")
            try:
                yield client
            finally:
                log("map done, stopping the cluster")
        log("cluster stopped")

    def map_on_cluster(*args, **kwargs):
        log("first chunk submitted")
        first = True
        for item in original_map(*args, **kwargs):
            if first:
                log("first chunk's result")
                first = False
            yield item
        log("last chunk's result")

    dist.dask_client, dist._map_on_cluster = dask_client, map_on_cluster
    import lfo_recognizer.train as train
    from lfo_recognizer.cli import run_tool

    atexit.register(log, "exit")
    try:
        return run_tool(train.main, sys.argv[1:])     # bad input: train's one line, exit 2
    finally:
        log("train.main returned")


if __name__ == "__main__":
    raise SystemExit(main())
