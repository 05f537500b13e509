"""Overload: offer ``recognize`` about ten times its sustainable observation rate, then a
normal stream of a known strategy, and check it survives, stays small, reports its drops and
recognises correctly again (issue 5, "Overload").

Method (one ``recognize`` process, 6 Model-1 PFAs, ``score:=policy``, ``stale_after:=1.0``):

1. warm-up: 2 s of pairs at ``--normal`` pairs/s, then the RSS baseline (``/proc/PID/statm``);
2. overload: ``--seconds`` (10) of (LaserScan, TwistStamped) pairs offered at ``--factor``
   (10) x ``--sustained`` pairs/s (default: the sustained rate is measured first, with the
   zero-loss bisection of ``bench_recognize.py``; ``--sustained 0`` publishes as fast as this
   process can), RSS sampled every 0.5 s; the drop counts come from ``recognize/stats``;
3. a pause of 2 s (> ``stale_after``: recognize warns and starts a new trace);
4. recovery: a simulated RND_CRASH run (1500 steps on random map 2) replayed as scans and
   commands at ``--normal`` pairs/s; afterwards ``recognize/recognized`` must be RND_CRASH,
   the last ``recognize/risk`` must equal the offline policy risk of that trace, ``paired``
   must have grown by exactly 1500 and no drop count may have grown;
5. SIGINT: exit code 0.

Usage: ``python bench/bench_overload.py [--sustained N] [--seconds 2] [--factor 10]``
(after ``make``; about 15 s: by default it skips step 2's measurement and offers pairs as
fast as it can; ``--full``: the measured rate, 10 s of overload, the documented figure).
Prints a table of the figures.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_recognize import (  # noqa: E402
    Publisher,
    Trials,
    cpu_seconds,
    private_domain,
    recognize_cmd,
    rss_mb,
    start,
    stop,
    train_models,
    wait_quiet,
)

STRATEGY, SEED, STEPS = "RND_CRASH", 2, 1500
DROP_KEYS = ("unpaired_scans", "unpaired_commands", "duplicates", "late", "invalid", "lost")


def known_trace(strategy: str = STRATEGY, seed: int = SEED, steps: int = STEPS):
    """(percepts, actions) of a batch-simulated run: what the recovery phase replays."""
    from roomba_sim.batch import simulate_strategies
    from roomba_sim.world import random_map
    result = simulate_strategies([random_map(seed)], [strategy], steps, [seed])
    return result.percepts[0], result.actions[0]


def scan_for(percept: int, scan) -> None:
    """The simulator's 4 beams (right, up, left, down) for a percept: 0.5 m where the
    obstacle bit is set (bit 0 up, 1 down, 2 left, 3 right), 2.5 m elsewhere."""
    bits = (3, 0, 2, 1)
    scan.ranges = [0.5 if percept >> b & 1 else 2.5 for b in bits]


def stale_warnings(logfile: Path) -> int:
    """How many traces recognize has ended for staleness so far (its warning lines)."""
    return logfile.read_text(errors="replace").count("no new observation for")


def run_overload(seconds: float = 10.0, rate: float = 0.0, normal: float = 500.0,
                 log=print) -> dict:
    """Run phases 1-5 against a fresh recognize; returns the figures (see the module doc).

    ``rate`` 0 offers pairs as fast as this process can publish them."""
    import numpy as np
    from geometry_msgs.msg import TwistStamped
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import LaserScan
    from std_msgs.msg import Float64MultiArray, String

    from lfo_recognizer.pfa import PFA
    from roomba_sim.commands import ACTION_VELOCITIES

    env = private_domain()
    models = train_models()
    pub = Publisher("bench_overload")
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    state: dict = {"stats": None, "recognized": None, "risk": None, "risks": 0}

    def on_stats(msg):
        state["stats"] = json.loads(msg.data)

    def on_risk(msg):
        state["risk"] = list(msg.data)
        state["risks"] += 1

    node = pub.node
    node.create_subscription(String, "recognize/stats", on_stats, latched)
    node.create_subscription(String, "recognize/recognized",
                             lambda m: state.__setitem__("recognized", m.data), latched)
    labels_sub: dict = {}
    node.create_subscription(String, "recognize/labels",
                             lambda m: labels_sub.__setitem__("labels", m.data.split(",")),
                             latched)

    def spin(seconds: float = 0.0):
        end = time.monotonic() + seconds
        while True:
            pub.rclpy.spin_once(node, timeout_sec=0.01 if seconds else 0)
            if time.monotonic() >= end:
                return

    pub.wait_unmatched()
    proc, logfile = start(recognize_cmd(models, "stale_after:=1.0", "log_every:=1000"), env)
    out: dict = {"offered": rate or "max"}
    try:
        pub.wait_matched(proc=proc)
        spin(0.5)
        # 1. warm-up at the normal rate, then the baseline
        pub.publish(normal, int(2 * normal))
        wait_quiet(proc.pid)
        spin(1.5)
        out["rss_before"] = rss_mb(proc.pid)
        before = dict(state["stats"] or {})
        # 2. overload
        stale_before = stale_warnings(logfile)
        t0 = time.perf_counter()
        cpu0 = cpu_seconds(proc.pid)
        peak, i, next_sample = out["rss_before"], 0, t0 + 0.5
        step = 1.0 / rate if rate else 0.0
        while (now := time.perf_counter()) - t0 < seconds:
            if rate:
                target = t0 + i * step
                if now < target:
                    continue
            pub.publish_pair_raw(i)
            i += 1
            if now >= next_sample:
                peak = max(peak, rss_mb(proc.pid))
                next_sample += 0.5
                spin()
        elapsed = time.perf_counter() - t0
        out.update(pairs=i, achieved=i / elapsed, seconds=elapsed,
                   cpu=(cpu_seconds(proc.pid) - cpu0) / elapsed)
        wait_quiet(proc.pid)
        spin(2.5)          # > stale_after + 1 s: the flush and the last change are published
        peak = max(peak, rss_mb(proc.pid))
        after = dict(state["stats"] or {})
        out.update(rss_peak=peak, rss_after=rss_mb(proc.pid),
                   alive=proc.poll() is None,
                   paired_overload=after.get("paired", 0) - before.get("paired", 0),
                   drops={k: after.get(k, 0) - before.get(k, 0) for k in DROP_KEYS})
        log(f"overload: {i} pairs in {elapsed:.1f} s ({i / elapsed:.0f} pairs/s), "
            f"paired {out['paired_overload']}, drops {out['drops']}")
        # 3. pause until recognize has ended the overload's trace (its staleness warning), so
        # the next observation starts a new trace however long its backlog took
        deadline = time.monotonic() + 30
        while stale_warnings(logfile) <= stale_before and time.monotonic() < deadline:
            spin(0.1)
        risk_sub = node.create_subscription(
            Float64MultiArray, "recognize/risk", on_risk,
            QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE))
        deadline = time.monotonic() + 10
        while risk_sub.get_publisher_count() == 0 and time.monotonic() < deadline:
            spin(0.02)
        spin(1.0)
        # 4. recovery: a known strategy at the normal rate
        percepts, actions = known_trace()
        scan, cmd = LaserScan(), TwistStamped()
        scan.angle_increment, scan.angle_max, scan.range_max = math.pi / 2, 3 * math.pi / 2, 100.0
        state["risks"] = 0

        def pair(k: int) -> float:
            scan_for(int(percepts[k]), scan)
            cmd.twist.linear.x, cmd.twist.linear.y = ACTION_VELOCITIES[int(actions[k])]
            return pub.publish_pair(k, scan, cmd)

        pub.publish(normal, len(percepts), spin=spin, pair=pair)
        deadline = time.monotonic() + 10
        while state["risks"] < len(percepts) and time.monotonic() < deadline:
            spin(0.05)
        wait_quiet(proc.pid)
        spin(1.5)
        final = dict(state["stats"] or {})
        labels = labels_sub.get("labels", [])
        pfas = {p.stem: PFA.load(p) for p in models.glob("*.json")
                if not p.name.endswith(".context.json")}
        expected = [pfas[name].risk((percepts, actions), score="policy") for name in labels]
        live = state["risk"] or []
        out.update(
            recognized=state["recognized"], truth=STRATEGY, risks_received=state["risks"],
            risk_matches=bool(live) and bool(np.allclose(live, expected, rtol=1e-9,
                                                         atol=1e-12)),
            paired_recovery=final.get("paired", 0) - after.get("paired", 0),
            drops_recovery={k: final.get(k, 0) - after.get(k, 0) for k in DROP_KEYS})
    finally:
        rc, text = stop(proc, logfile)
        out.update(exit_code=rc, log_lines=[line for line in text.splitlines()
                                            if "dropped" in line or "summary" in line][-3:])
        pub.close()
    out["rss_growth"] = out.get("rss_peak", 0) - out.get("rss_before", 0)
    return out


def measure_sustained(duration: float = 1.5, steps: int = 5) -> float:
    """recognize's zero-loss ceiling (achieved pairs/s), by the bisection of bench_recognize."""
    env = private_domain()
    models = train_models()
    pub = Publisher("bench_overload_sustained")
    trials = Trials(pub, env, models, duration)
    lo, hi, best = 500.0, 12000.0, 0.0
    try:
        for _ in range(steps):
            rate = math.sqrt(lo * hi)
            for _attempt in range(2):
                ok, achieved, got, pairs, _note = trials.trial("recognize", rate)
                print(f"  sustained? {rate:6.0f} pairs/s: {got}/{pairs} "
                      f"{'ok' if ok else 'LOSS'}", flush=True)
                if ok:
                    break
            if ok:
                lo, best = rate, max(best, achieved)
            else:
                hi = rate
    finally:
        pub.node.destroy_node()
    return best


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sustained", type=float, default=None,
                        help="recognize's sustainable pairs/s (with --full, default: measure "
                             "it; otherwise default 0: offer as fast as possible)")
    parser.add_argument("--factor", type=float, default=10.0, help="overload factor (10)")
    parser.add_argument("--seconds", type=float, default=2.0, help="overload duration (2)")
    parser.add_argument("--full", action="store_true",
                        help="the documented size: --seconds 10 at --factor x the rate "
                             "measured by 5 bisection steps of 1.5 s (default: 2 s as fast as "
                             "this process can publish, judged against what recognize paired)")
    parser.add_argument("--normal", type=float, default=500.0,
                        help="pairs/s of the warm-up and recovery phases (500)")
    args = parser.parse_args()
    if args.full:
        args.seconds = 10.0
    sustained = args.sustained
    if sustained is None and not args.full:
        # this process publishes ~10k pairs/s at most, about 4x what recognize sustains, so
        # a measured rate x 10 is not reached anyway: the quick run offers all it can and
        # shows the overload as the ratio of offered to paired
        sustained = 0.0
    if sustained is None:
        print("measuring the sustainable rate (zero-loss bisection)", flush=True)
        sustained = measure_sustained()
    rate = sustained * args.factor
    print(f"sustainable {sustained:.0f} pairs/s; offering {rate:.0f} pairs/s for "
          f"{args.seconds:g} s" if rate else "offering pairs as fast as possible", flush=True)
    r = run_overload(args.seconds, rate, args.normal)
    drops = sum(r["drops"].values())
    rows = [
        ("sustainable rate (zero loss)", f"{sustained:.0f} pairs/s" if sustained
                                         else "not measured (--full measures it)"),
        ("offered (target)", f"{rate:.0f} pairs/s" if rate else "as fast as possible"),
        ("offered (achieved)", f"{r['achieved']:.0f} pairs/s for {r['seconds']:.1f} s "
                               f"({r['pairs']} pairs, {r['achieved'] / sustained:.1f}x "
                               f"sustainable)" if sustained else
                               f"{r['achieved']:.0f} pairs/s for {r['seconds']:.1f} s "
                               f"({r['pairs'] / max(r['paired_overload'], 1):.1f}x what it "
                               f"paired)"),
        ("paired during overload", f"{r['paired_overload']} "
                                   f"({r['paired_overload'] / r['seconds']:.0f}/s)"),
        ("drops reported on ~/stats", f"{drops}: " + ", ".join(
            f"{k} {v}" for k, v in r["drops"].items() if v)),
        ("recognize CPU during overload", f"{r['cpu'] * 100:.0f} %"),
        ("RSS before / peak / after", f"{r['rss_before']:.1f} / {r['rss_peak']:.1f} / "
                                      f"{r['rss_after']:.1f} MB"),
        ("RSS growth (peak - before)", f"{r['rss_growth']:.2f} MB (limit 10)"),
        ("alive after overload", str(r["alive"])),
        ("recovery: recognized / truth", f"{r['recognized']} / {r['truth']}"),
        ("recovery: risk = offline risk", str(r["risk_matches"])),
        ("recovery: paired / drops grown", f"{r['paired_recovery']}/{STEPS} / "
                                           f"{sum(r['drops_recovery'].values())}"),
        ("SIGINT exit code", str(r["exit_code"])),
    ]
    print()
    print("| figure | value |")
    print("|---|---|")
    for name, value in rows:
        print(f"| {name} | {value} |")
    for line in r["log_lines"]:
        print("  log:", line)
    ok = (r["alive"] and r["rss_growth"] < 10 and drops > 0 and r["recognized"] == r["truth"]
          and r["risk_matches"] and r["paired_recovery"] == STEPS
          and not any(r["drops_recovery"].values()) and r["exit_code"] == 0)
    print("OK" if ok else "FAILED")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
