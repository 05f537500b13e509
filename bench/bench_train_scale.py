#!/usr/bin/env python3
"""Training at scale: `train` over many bag paths, serial against --workers 2 (Dask).

The shipped 36 bags are repeated to N bag paths; each run is one `train ... --quiet` process
(PFA models 1-3 and the context model), timed from start to exit (interpreter start, Dask
cluster start and stop included: what a user waits for), its process tree's peak RSS sampled
every 20 ms
(driver + Dask nannies and workers). Reported: messages/s (scans + commands read) of each
mode at 720 bags, time per size (72 -> 720 bags, should grow linearly), peak RSS, and the CPU
seconds other jobs took from the machine during each run (a ratio measured while they ran
measures them too).

Also measured: the machine's own ceiling for two processes, the same map step
(``count_bags``) over the same bags in this process and then in two forked processes
(multiprocessing, no Dask, no interpreter or cluster start), each process starting with cold
message memos as train's do: what any 2-process engine can reach here. Two CPU-bound
processes on this VM's 2 vCPUs each run slower than one alone (their CPU time per bag is
printed), and each pays its own first pass over the distinct bags, so this ceiling is below
2x.

Targets (exit 1 when one is missed; the judged size runs twice in each mode, serial,
workers, serial, workers, and the ratio is that of the summed times):
  --workers 2 >= 1.6x the serial throughput at 720 bags (ratio from one run; judged when the
  run includes 720 bags or more, i.e. with --full: the default sizes finish in well under a
  minute, and at them the fixed start costs decide the ratio);
  the models of both modes bit-identical;
  peak RSS at the largest size <= 1.2x the peak RSS at the smallest (each mode);
  linear growth: CPU time per bag over the last step of sizes within 1.3x of that over the
  first (CPU seconds of train and its workers, getrusage; wall time on a shared machine
  measures the other jobs as much as this one); judged with three sizes or more, each step
  of them at least 144 bags (--full), since the first pass over the 36 distinct bags warms
  the message memos and a step of a few dozen bags is within the machine's noise.

Also, with ``--distinct N`` (reported, not judged): N distinct bags, each its own random map
(tools/make_distinct_bags.py), serial / workers / serial / workers. Repeated bags flatter the
serial run: its one message memo finds every scan of a bag's 2nd..20th copy, while each
worker pays the first pass over the 36 bags again; a fleet's bags are not copies.

Usage: .venv/bin/python bench/bench_train_scale.py [--full] [--bags N ...] [--distinct N]
(default: 36 and 72 bags in both modes and the ceiling at 72, about 20 s on an idle 2-core
machine, the growth and throughput bars not judged; --full: both modes at 72, 144, 288, 432,
576, 720 and 1440, the ceiling at 720, several minutes)
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import psutil

ROOT = Path(__file__).resolve().parents[1]
# the grid bags only: bags/diff_drive/ holds the continuous robot's (another alphabet)
BAGS = sorted(p.parent for p in (ROOT / "bags").glob("*/metadata.yaml"))


def busy_seconds() -> float:
    """CPU seconds the whole machine has spent busy since boot (all processes, all cores)."""
    t = psutil.cpu_times()
    return t.user + t.nice + t.system + getattr(t, "irq", 0) + getattr(t, "softirq", 0)


def tree_rss(proc: psutil.Process) -> tuple[int, int]:
    """(RSS of the process, RSS of it and all its descendants), bytes."""
    try:
        own = proc.memory_info().rss
        total = own
        for child in proc.children(recursive=True):
            try:
                total += child.memory_info().rss
            except psutil.Error:
                pass
        return own, total
    except psutil.Error:
        return 0, 0


def run_train(n_bags: int, out: Path, workers: int | None, paths: list[str] | None = None
              ) -> dict:
    """One `train` process over n_bags bag paths (the shipped bags repeated, or ``paths``):
    wall time, peak RSS, its stdout."""
    bags = paths or [str(BAGS[i % len(BAGS)]) for i in range(n_bags)]
    cmd = [sys.executable, "-m", "lfo_recognizer.train", *bags, "--label", "ALL",
           "--out", str(out), "--quiet"] + ([] if workers is None else ["--workers",
                                                                         str(workers)])
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    busy, own = busy_seconds(), time.process_time()
    started = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    peak = {"driver": 0, "tree": 0}
    done = threading.Event()

    def sample():
        ps = psutil.Process(proc.pid)
        while not done.is_set():
            own, total = tree_rss(ps)
            peak["driver"] = max(peak["driver"], own)
            peak["tree"] = max(peak["tree"], total)
            done.wait(0.02)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    stdout, stderr = proc.communicate(timeout=900)
    seconds = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)     # train and its reaped workers
    cpu = after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime
    # what other jobs took from the 2 cores meanwhile (this bench's RSS sampler is its own)
    others = busy_seconds() - busy - cpu - (time.process_time() - own)
    done.set()
    sampler.join()
    if proc.returncode != 0:
        raise SystemExit(f"train failed ({proc.returncode}): {stderr.strip()[-500:]}")
    line = next(ln for ln in stdout.splitlines() if "; read in " in ln)
    inside = float(line.rsplit("read in ", 1)[1].split(" s")[0])
    return {"bags": n_bags, "workers": workers, "seconds": seconds, "inside": inside, "cpu": cpu,
            "others": max(0.0, others),
            "driver_mb": peak["driver"] / 2**20, "tree_mb": peak["tree"] / 2**20,
            "files": {p.name: p.read_bytes() for p in sorted(out.glob("*.json"))}}


def _count_chunk(chunk: list[str]):
    from lfo_recognizer.distributed import BagSettings, ContextFamily, PFAFamily, count_bags
    families = [PFAFamily(m, "ALL") for m in (1, 2, 3)] + [ContextFamily("ALL")]
    return count_bags(chunk, BagSettings(), families)


def process_ceiling(n_bags: int, processes: int = 2) -> dict:
    """The map step over n_bags in this process, then in ``processes`` forked processes
    (a plain multiprocessing pool: no Dask, no start-up costs): seconds and CPU seconds of
    each, ratio.

    Run before this process reads any bag, forked first: each process starts with cold message
    memos, as each of train's processes does (serial: one cold pass over the 36 distinct bags;
    two processes: one each)."""
    import multiprocessing

    import rclpy.serialization  # noqa: F401

    import lfo_recognizer.bags  # noqa: F401 - imported once, before the fork (train does too)

    bags = [str(BAGS[i % len(BAGS)]) for i in range(n_bags)]
    chunks = [bags[i:i + 16] for i in range(0, n_bags, 16)]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    with multiprocessing.get_context("fork").Pool(processes) as pool:
        for _ in pool.imap_unordered(_count_chunk, chunks):
            pass
    pooled = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)          # the pool's reaped workers
    pooled_cpu = after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime
    started, cpu = time.perf_counter(), time.process_time()
    for chunk in chunks:
        _count_chunk(chunk)
    serial = time.perf_counter() - started
    return {"bags": n_bags, "serial": serial, "pooled": pooled, "ratio": serial / pooled,
            "serial_cpu": time.process_time() - cpu, "pooled_cpu": pooled_cpu}


def distinct_runs(n: int, tmp: Path, workers: int) -> list[dict]:
    """serial, workers, serial, workers over n distinct bags written into tmp."""
    sys.path.insert(0, str(ROOT / "tools"))
    from make_distinct_bags import write_bags

    out = tmp / "distinct"
    out.mkdir()
    import multiprocessing
    with multiprocessing.get_context("fork").Pool(2) as pool:   # written two at a time
        pool.map(write_bags, [(str(out), list(range(k, n, 2)), 1500) for k in range(2)])
    paths = sorted(str(p) for p in out.iterdir())
    return [run_train(n, tmp / f"d{k}", None if k % 2 == 0 else workers, paths)
            for k in range(4)]


def messages_per_bag() -> list[int]:
    """Scans + commands of each bag, from its metadata.yaml (what train reads of a complete
    bag; reading the bags here would also warm this process's message memos)."""
    import yaml

    counts = []
    for bag in BAGS:
        info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        counts.append(sum(t["message_count"] for t in info["topics_with_message_count"]
                          if t["topic_metadata"]["name"] in ("/scan", "/cmd_vel")))
    return counts


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--full", action="store_true",
                        help="both modes at 72 ... 1440 bags (several minutes)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--bags", type=int, nargs="+", metavar="N",
                        help="these sizes, both modes (e.g. --bags 72 720)")
    parser.add_argument("--distinct", type=int, default=0, metavar="N",
                        help="also N distinct bags (tools/make_distinct_bags.py: each its own "
                             "random map), serial / workers / serial / workers; reported, not "
                             "judged (the target is on the shipped bags repeated)")
    args = parser.parse_args()
    serial_sizes = [72, 144, 288, 432, 576, 720, 1440] if args.full else [36, 72]
    worker_sizes = serial_sizes if args.full else [36, 72]
    if args.bags:
        serial_sizes = worker_sizes = sorted(set(args.bags))
    judged = 720                               # the size of the throughput target
    load_before = os.getloadavg()
    runs = {}
    with tempfile.TemporaryDirectory(prefix="bench_train_") as tmp:
        for n in sorted(set(serial_sizes) | set(worker_sizes)):
            # interleaved, so both modes see the same background load at each size
            if n in serial_sizes:
                runs["serial", n] = run_train(n, Path(tmp) / f"s{n}", None)
            if n in worker_sizes:
                runs["workers", n] = run_train(n, Path(tmp) / f"w{n}", args.workers)
        # the judged size once more in each mode (serial, workers, serial, workers): this
        # machine's speed drifts by up to 1.5x within minutes, and the ratio of the summed
        # times of an ABAB pair cancels a linear drift
        again = {}
        if judged in worker_sizes and judged in serial_sizes:
            again["serial"] = run_train(judged, Path(tmp) / "s-again", None)
            again["workers"] = run_train(judged, Path(tmp) / "w-again", args.workers)
        distinct = distinct_runs(args.distinct, Path(tmp), args.workers) if args.distinct \
            else []
    ceiling = process_ceiling(min(judged, max(worker_sizes)), args.workers)
    load_after = os.getloadavg()
    per_bag = messages_per_bag()

    def messages(n: int) -> int:
        return sum(per_bag[i % len(per_bag)] for i in range(n))

    print(f"train over N bag paths (the {len(BAGS)} shipped bags repeated), PFA models 1-3 "
          f"and the context model; {os.cpu_count()} cores; load average before "
          f"{load_before[0]:.1f}, after {load_after[0]:.1f} (1 min)")
    print(f"{'mode':>10} {'bags':>5} {'wall s':>7} {'in train s':>10} {'CPU s':>6} "
          f"{'CPU ms/bag':>10} {'msg/s':>9} {'peak RSS MB (driver / tree)':>28} "
          f"{'others CPU s':>12}")
    for (mode, n), r in sorted(runs.items(), key=lambda kv: (kv[0][1], kv[0][0])):
        label = mode if mode == "serial" else f"workers {args.workers}"
        print(f"{label:>10} {n:>5} {r['seconds']:7.2f} {r['inside']:10.2f} {r['cpu']:6.1f} "
              f"{r['cpu'] / n * 1000:10.1f} {messages(n) / r['seconds']:9.0f} "
              f"{r['driver_mb']:13.0f} / {r['tree_mb']:6.0f} {r['others']:12.1f}")

    failures = []
    big, small = max(worker_sizes), min(worker_sizes)
    at = judged if judged in worker_sizes else big
    serial, parallel = runs["serial", at], runs["workers", at]
    ratio = serial["seconds"] / parallel["seconds"]
    if again:
        pair = (serial["seconds"] + again["serial"]["seconds"]) / (
            parallel["seconds"] + again["workers"]["seconds"])
        print(f"at {at} bags, serial / workers / serial / workers: "
              + " / ".join(f"{r['seconds']:.2f}" for r in (serial, parallel, again["serial"],
                                                           again["workers"]))
              + " s (other jobs' CPU meanwhile "
              + " / ".join(f"{r['others']:.1f}" for r in (serial, parallel, again["serial"],
                                                         again["workers"]))
              + f" s); the first pair {ratio:.2f}x, the second "
              f"{again['serial']['seconds'] / again['workers']['seconds']:.2f}x, "
              f"summed {pair:.2f}x (the judged figure)")
        ratio = pair
    print(f"throughput at {at} bags: serial {messages(at) / serial['seconds']:.0f} msg/s, "
          f"--workers {args.workers} {messages(at) / parallel['seconds']:.0f} msg/s: "
          f"{ratio:.2f}x (target >= 1.6x at {judged} bags"
          f"{'' if at >= judged else ', judged with --full'}); inside train (no interpreter "
          f"start) {serial['inside'] / parallel['inside']:.2f}x")
    print(f"the machine's ceiling for {args.workers} processes (count_bags over "
          f"{ceiling['bags']} bags in this process {ceiling['serial']:.2f} s, in a forked "
          f"pool {ceiling['pooled']:.2f} s, no start-up costs): {ceiling['ratio']:.2f}x; "
          f"--workers {args.workers} reaches {ratio / ceiling['ratio']:.0%} of it; CPU per bag "
          f"{ceiling['serial_cpu'] / ceiling['bags'] * 1000:.1f} ms in this process, "
          f"{ceiling['pooled_cpu'] / ceiling['bags'] * 1000:.1f} ms in the pool (two "
          f"processes at once may each run slower)")
    if distinct:
        times = [r["seconds"] for r in distinct]
        print(f"on {args.distinct} distinct bags (each its own random map, "
              f"tools/make_distinct_bags.py; reported, not judged), serial / workers / serial / "
              f"workers: " + " / ".join(f"{t:.2f}" for t in times) + " s (other jobs' CPU "
              + " / ".join(f"{r['others']:.1f}" for r in distinct) + f" s): summed "
              f"{(times[0] + times[2]) / (times[1] + times[3]):.2f}x; serial CPU per bag "
              f"{distinct[0]['cpu'] / args.distinct * 1000:.1f} ms (repeated bags: "
              f"{serial['cpu'] / at * 1000:.1f} ms, their scans found in the message memo)")
        if not (distinct[0]["files"] == distinct[1]["files"]):
            failures.append("the models differ between serial and --workers (distinct bags)")
    if at >= judged and ratio < 1.6:
        failures.append(f"--workers {args.workers} is {ratio:.2f}x serial, below 1.6x")
    identical = all(runs["serial", n]["files"] == runs["workers", n]["files"]
                    for n in worker_sizes if ("serial", n) in runs)
    print(f"models bit-identical (serial vs --workers {args.workers}, every size run in both "
          f"modes): {identical}")
    if not identical:
        failures.append("the models differ between serial and --workers")
    for mode in ("serial", "workers"):
        growth = runs[mode, big]["tree_mb"] / runs[mode, small]["tree_mb"]
        print(f"peak RSS {mode}: {runs[mode, small]['tree_mb']:.0f} MB at {small} bags, "
              f"{runs[mode, big]['tree_mb']:.0f} MB at {big}: {growth:.2f}x (target <= 1.2x)")
        if growth > 1.2:
            failures.append(f"{mode} RSS grows {growth:.2f}x from {small} to {big} bags")
    # growth judged on CPU seconds: on a shared machine the wall time measures the other jobs
    sizes = sorted(serial_sizes)
    t = {n: runs["serial", n]["cpu"] for n in sizes}
    judged_growth = len(sizes) >= 3 and min(np.diff(sizes)) >= 72
    if len(sizes) >= 3:
        slope = (t[sizes[1]] - t[sizes[0]]) / (sizes[1] - sizes[0])
        marginal = (t[sizes[-1]] - t[sizes[-2]]) / (sizes[-1] - sizes[-2])
        print("serial CPU s: " + ", ".join(f"{n} bags {t[n]:.2f} s" for n in sizes)
              + f"; per bag {sizes[0]}->{sizes[1]} {slope * 1000:.1f} ms, {sizes[-2]}->"
              f"{sizes[-1]} {marginal * 1000:.1f} ms ({marginal / slope:.2f}x; linear: <= 1.3x"
              + ("" if judged_growth else ", not judged at these sizes: --full") + ")")
        if judged_growth and marginal > 1.3 * slope:
            failures.append(f"time grows faster than linearly ({marginal / slope:.2f}x per bag)")
    else:
        print("serial CPU s: " + ", ".join(f"{n} bags {t[n]:.2f} s" for n in sizes)
              + " (growth judged with --full)")
    for failure in failures:
        print(f"MISSED: {failure}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
