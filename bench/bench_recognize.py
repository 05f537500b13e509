"""``recognize``'s highest sustained observation rate with zero loss, beside a raw rclpy
subscriber's ceiling in the same run, and the latency from ``cmd_vel`` publish to ``~/risk``.

Method (every trial is its own receiver process, so trials can never be merged):

1. This process (the publisher: LaserScan on ``scan`` + TwistStamped on ``cmd_vel``, reliable,
   depth 1000, equal stamps per pair) starts ONE receiver, waits until both its publishers
   see the receiver's subscriptions (``get_subscription_count``) plus 0.5 s, publishes
   ``rate x duration`` pairs at the offered rate, waits until the receiver's CPU time (from
   ``/proc/PID/stat``) stops growing, sends SIGINT and reads the receiver's final count:
   the raw receiver prints ``COUNT <scans> <commands>``, ``recognize`` its shutdown summary
   ``<n> observations ... paired <n>`` (run with ``stale_after:=0``, so nothing resets).
2. Receivers: "raw" is a minimal rclpy node (the same two subscriptions, reliable, depth 1000,
   ``rclpy.spin`` on the SingleThreadedExecutor) whose callbacks only count; "recognize" is
   ``install/.../recognize`` with 6 Model-1 PFAs (``score:=policy``, ``log_every:=0``),
   publishing ``~/risk`` for every observation.
3. The ceiling of each is found by bisection on the offered rate (geometric, from
   ``--low``..``--high`` pairs/s), raw and recognize trials interleaved at every step so both
   see the same machine noise. A trial passes when every pair arrived (raw: min(scans,
   commands) = N; recognize: N observations and nothing unpaired/late/invalid/lost); a
   failed trial is retried (``ATTEMPTS`` = 3 in all) before the rate counts as too high.
   The sustained rate is the *achieved* publish rate of the fastest passing trial;
   ratio = recognize / raw (target >= 0.8).
4. Latency: a fresh recognize process, this process subscribes ``recognize/risk`` (reliable);
   it first sends single pairs until a risk arrives (so both ends have matched), then
   publishes open-loop at each ``--latency-rates`` rate; the k-th risk received belongs to the
   k-th pair published (reliable, in order; the count is checked), the first
   ``--warmup`` samples are discarded, p50/p99 of cmd_vel publish -> risk receipt are
   reported (an upper bound of recognize's publish -> publish: it includes one more hop).

Usage: ``python bench/bench_recognize.py [--duration 0.75] [--steps 5] [--sweeps 1]
[--context] [--one-chain] [--baseline DIR]`` (after ``make``; about a minute on an idle
2-core machine, a minute and a half with ``--context``; five bisection steps resolve the ceiling
to about 10 %: with two, both receivers of a ratio tie at 5421 pairs/s whenever both reach it;
``--full``: ``--duration 2 --steps 6 --samples 2000 --warmup 300 --latency-rates
200,1000``, the documented figures, about two minutes). Other DDS traffic on the machine
makes single trials noisy: compare the
ratio, not the absolute rates, and repeat (``--sweeps``). ``--context`` also bisects
``method:=context`` (the default) beside ``method:=pfa`` and reports context / pfa (target
>= 0.8); ``--run-grams`` likewise ``method:=run_grams``, the run n-gram classifier.
``--baseline DIR`` bisects a third receiver in the same interleaving: the
``recognize`` of the ``lfo_recognizer`` package in DIR (e.g. ``git archive main
src/lfo_recognizer/lfo_recognizer | tar -x -C /tmp/main`` and ``--baseline
/tmp/main/src/lfo_recognizer``), so a change is compared with the code before it in one run.
Exits 1 if a median ratio is below 0.8.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import signal
import statistics
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ATTEMPTS = 3         # a rate counts as too high after this many lossy trials in a row
CLK_TCK = os.sysconf("SC_CLK_TCK")
PAGE = os.sysconf("SC_PAGE_SIZE")

RAW_RECEIVER = r'''
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from geometry_msgs.msg import TwistStamped
from sensor_msgs.msg import LaserScan
qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
rclpy.init()
node = Node("raw_receiver")
count = {"scan": 0, "cmd": 0}
def on_scan(msg):
    count["scan"] += 1
def on_cmd(msg):
    count["cmd"] += 1
node.create_subscription(LaserScan, "scan", on_scan, qos)
node.create_subscription(TwistStamped, "cmd_vel", on_cmd, qos)
try:
    rclpy.spin(node)
except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
    pass
finally:
    print(f"COUNT {count['scan']} {count['cmd']}", flush=True)
    rclpy.try_shutdown()
'''

#: (ranges right/up/left/down, linear x, linear y) cycled through by the published pairs
PATTERN = [((0.5, 1.5, 2.5, 3.5), 1.0, 0.0), ((1.5, 0.5, 4.5, 1.5), 0.0, -1.0),
           ((2.5, 3.5, 0.5, 0.5), -1.0, 0.0), ((0.5, 0.5, 1.5, 2.5), 0.0, 1.0)]


def exe(package: str, name: str) -> str:
    for path in (ROOT / "install" / package / "lib" / package / name,
                 ROOT / "install" / "lib" / package / name):
        if path.exists():
            return str(path)
    sys.exit(f"bench: {name} not built; run `make` first")


def private_domain() -> dict[str, str]:
    """A private ROS_DOMAIN_ID (from the pid), localhost-only discovery, for us and children."""
    os.environ.update(ROS_DOMAIN_ID=str(os.getpid() % 100 + 120),
                      ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    return dict(os.environ, PYTHONUNBUFFERED="1")


def train_models(model: int = 1, context: bool = False, run_grams: bool = False,
                 one_chain: bool = False) -> Path:
    """6 PFAs (one per strategy) from the training maps, in a temporary directory; with
    ``context`` also the 6 context models (as ``train`` writes them for the grid,
    ``NAME.context.json``: chain mixtures over the nine default chains; ``one_chain``: one
    chain, ``recency,x,parity``, as ``train --contexts recency,x,parity`` writes them), with
    ``run_grams`` the run n-gram classifier of all six (``six.run_grams.json``, as
    ``train_classifier`` writes it)."""
    from lfo_recognizer.context import DEFAULT_CONTEXTS
    from lfo_recognizer.context_select import fit_models
    from lfo_recognizer.mixture import ChainMixture
    from lfo_recognizer.pfa import PFA
    from lfo_recognizer.recognition import training_traces
    from lfo_recognizer.run_grams import RunGramClassifier
    models = Path(tempfile.mkdtemp(prefix="bench_models_"))
    everything = training_traces()
    chains = ({m.label: m for m in fit_models(everything, DEFAULT_CONTEXTS)}
              if context and one_chain else {})
    for name, traces in everything.items():
        PFA(model=model, label=name).fit(traces).save(models / f"{name}.json")
        if context:
            (chains[name] if one_chain else ChainMixture(label=name).fit(traces)).save(
                models / f"{name}.context.json")
    if run_grams:
        RunGramClassifier().fit([t for ts in everything.values() for t in ts],
                                [n for n, ts in everything.items() for _ in ts],
                                "grid").save(models / "six.run_grams.json")
    return models


def cpu_seconds(pid: int) -> float:
    """utime + stime of a process (its threads included)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def rss_mb(pid: int) -> float:
    """Resident set size of a process, MB (from /proc/PID/statm)."""
    return int(Path(f"/proc/{pid}/statm").read_text().split()[1]) * PAGE / 1e6


def wait_quiet(pid: int, timeout: float = 10.0, window: float = 0.25,
               idle: float = 0.01) -> None:
    """Until the process used less than ``idle`` CPU-seconds during ``window`` s."""
    deadline = time.monotonic() + timeout
    before = cpu_seconds(pid)
    while time.monotonic() < deadline:
        time.sleep(window)
        now = cpu_seconds(pid)
        if now - before < idle:
            return
        before = now


class Publisher:
    """The bench's ROS side: the scan/cmd_vel publishers and pre-built messages."""

    def __init__(self, name: str = "bench_recognize", namespace: str = ""):
        import rclpy
        from geometry_msgs.msg import TwistStamped
        from rclpy.node import Node
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import LaserScan

        if not rclpy.ok():
            rclpy.init()
        self.rclpy = rclpy
        self.node = Node(name, namespace=namespace)
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.scan_pub = self.node.create_publisher(LaserScan, "scan", qos)
        self.cmd_pub = self.node.create_publisher(TwistStamped, "cmd_vel", qos)
        self.scans, self.cmds = [], []
        for ranges, vx, vy in PATTERN:
            scan = LaserScan()
            scan.angle_increment = math.pi / 2
            scan.angle_max = 3 * math.pi / 2
            scan.range_max = 100.0
            scan.ranges = list(ranges)
            cmd = TwistStamped()
            cmd.twist.linear.x, cmd.twist.linear.y = vx, vy
            self.scans.append(scan)
            self.cmds.append(cmd)
        self.stamp_ns = time.time_ns()
        from rclpy.serialization import serialize_message
        # serialized (CDR) copies: the header stamp is bytes 4..12 (after the encapsulation)
        self.raw = [(bytearray(serialize_message(s)), bytearray(serialize_message(c)))
                    for s, c in zip(self.scans, self.cmds)]
        self._stamp = struct.Struct("<iI")

    def publish_pair_raw(self, i: int) -> float:
        """As :meth:`publish_pair`, from pre-serialized messages (about twice as fast)."""
        self.stamp_ns += 1000
        sec, nsec = divmod(self.stamp_ns, 1_000_000_000)
        scan, cmd = self.raw[i % 4 if i % 7 else (i // 7) % 4]
        self._stamp.pack_into(scan, 4, sec, nsec)
        self._stamp.pack_into(cmd, 4, sec, nsec)
        self.scan_pub.publish(bytes(scan))
        t = time.perf_counter()
        self.cmd_pub.publish(bytes(cmd))
        return t

    def publish_pair(self, i: int, scan=None, cmd=None) -> float:
        """Pair ``i`` of the pattern (or the given messages) with a fresh stamp; returns the
        perf_counter time of the cmd_vel publish."""
        self.stamp_ns += 1000
        sec, nsec = divmod(self.stamp_ns, 1_000_000_000)
        k = i % 4 if i % 7 else (i // 7) % 4
        scan = scan or self.scans[k]
        cmd = cmd or self.cmds[k]
        scan.header.stamp.sec = cmd.header.stamp.sec = sec
        scan.header.stamp.nanosec = cmd.header.stamp.nanosec = nsec
        self.scan_pub.publish(scan)
        t = time.perf_counter()
        self.cmd_pub.publish(cmd)
        return t

    def publish(self, rate: float, pairs: int, spin=None, pair=None) -> tuple[float, list]:
        """Publish ``pairs`` pairs at ``rate`` pairs/s (open loop, catching up if late);
        returns the achieved rate and the cmd_vel publish times."""
        pair = pair or self.publish_pair
        times = []
        t0 = time.perf_counter()
        for i in range(pairs):
            target = t0 + i / rate
            while time.perf_counter() < target:
                if spin:
                    spin()
            times.append(pair(i))
        elapsed = time.perf_counter() - t0
        return (pairs - 1) / elapsed if pairs > 1 and elapsed > 0 else rate, times

    def matched(self) -> int:
        return min(self.scan_pub.get_subscription_count(),
                   self.cmd_pub.get_subscription_count())

    def wait_matched(self, count: int = 1, timeout: float = 30.0, proc=None) -> None:
        deadline = time.monotonic() + timeout
        while self.matched() < count:
            if time.monotonic() > deadline or (proc is not None and proc.poll() is not None):
                raise RuntimeError("the receiver never subscribed scan and cmd_vel")
            time.sleep(0.02)

    def wait_unmatched(self, timeout: float = 10.0) -> None:
        deadline = time.monotonic() + timeout
        while self.matched() and time.monotonic() < deadline:
            time.sleep(0.02)

    def close(self) -> None:
        self.node.destroy_node()
        self.rclpy.try_shutdown()


def recognize_cmd(models: Path, *params: str, method: str = "pfa") -> list[str]:
    cmd = [exe("lfo_recognizer", "recognize"), "--ros-args", "-p", f"models:={models}",
           "-p", "score:=policy", "-p", f"method:={method}"]
    for p in params:
        cmd += ["-p", p]
    return cmd


def start(cmd: list[str], env) -> tuple[subprocess.Popen, Path]:
    fd, log = tempfile.mkstemp(prefix="bench_recv_", suffix=".log")
    with os.fdopen(fd, "w") as out:
        proc = subprocess.Popen(cmd, env=env, stdout=out, stderr=subprocess.STDOUT,
                                start_new_session=True)
    return proc, Path(log)


def stop(proc: subprocess.Popen, log: Path, sig: int = signal.SIGINT) -> tuple[int, str]:
    if proc.poll() is None:
        os.killpg(proc.pid, sig)
    try:
        rc = proc.wait(timeout=15)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        rc = proc.wait(timeout=5)
    text = log.read_text()
    log.unlink()
    return rc, text


def parse_recognize(text: str) -> tuple[int, dict[str, int]]:
    """(observations, pairing stats) from recognize's shutdown summary line."""
    m = re.search(r"(\d+) observations, recognized \S+; pairing: (.*)", text)
    if not m:
        return -1, {}
    stats = {k: int(v) for v, k in
             ((p.split()[-1], " ".join(p.split()[:-1])) for p in m.group(2).split(", "))
             if v.isdigit()}
    return int(m.group(1)), stats


class Trials:
    def __init__(self, pub: Publisher, env, models: Path, duration: float,
                 baseline: str | None = None):
        self.pub, self.env, self.models, self.duration = pub, env, models, duration
        params = ("log_every:=0", "stale_after:=0.0")
        self.cmds = {"raw": ([sys.executable, "-c", RAW_RECEIVER], env),
                     "recognize": (recognize_cmd(models, *params), env),
                     "context": (recognize_cmd(models, *params, method="context"), env),
                     "run_grams": (recognize_cmd(models, *params, method="run_grams"), env)}
        if baseline:        # the recognize of another source tree, e.g. main's (A/B)
            # the PFA files named one by one: an older tree reads every *.json of a directory
            pfas = ",".join(str(f) for f in sorted(models.glob("*.json"))
                            if not f.name.endswith((".context.json", ".run_grams.json")))
            self.cmds["baseline"] = (
                [sys.executable, "-c", "import sys; from lfo_recognizer.recognize_node import "
                 "main; sys.exit(main())", "--ros-args", "-p", f"models:={pfas}",
                 "-p", "score:=policy", *(arg for p in params for arg in ("-p", p))],
                dict(env, PYTHONPATH=os.pathsep.join([baseline, env.get("PYTHONPATH", "")])))

    def trial(self, kind: str, rate: float) -> tuple[bool, float, int, int, str]:
        """One receiver process, one burst: (passed, achieved rate, received, offered, note)."""
        pairs = max(500, int(rate * self.duration))
        self.pub.wait_unmatched()
        proc, log = start(*self.cmds[kind])
        try:
            self.pub.wait_matched(proc=proc)
            time.sleep(0.5)
            achieved, _ = self.pub.publish(rate, pairs)
            wait_quiet(proc.pid)
        finally:
            rc, text = stop(proc, log)
        note = "" if rc == 0 else f"exit {rc}"
        if kind == "raw":
            m = re.search(r"COUNT (\d+) (\d+)", text)
            got = min(int(m.group(1)), int(m.group(2))) if m else -1
            ok = got == pairs
        else:
            got, stats = parse_recognize(text)
            bad = {k: v for k, v in stats.items() if k != "paired"}
            ok = got == pairs and not bad
            note += " ".join(f"{k} {v}" for k, v in bad.items())
        return ok and rc == 0, achieved, got, pairs, note


def bisect(trials: Trials, low: float, high: float, steps: int,
           kinds: tuple[str, ...] = ("raw", "recognize")) -> dict[str, float]:
    """Interleaved bisection of the receivers' zero-loss ceilings (achieved pairs/s)."""
    lo = dict.fromkeys(kinds, low)
    hi = dict.fromkeys(kinds, high)
    best = dict.fromkeys(kinds, 0.0)
    rows = []
    for step in range(-1, steps):
        for kind in kinds:
            rate = low if step < 0 else math.sqrt(lo[kind] * hi[kind])
            for _attempt in range(ATTEMPTS):
                ok, achieved, got, pairs, note = trials.trial(kind, rate)
                starved = achieved < 0.95 * rate
                print(f"  {kind:9s} offered {rate:6.0f} pairs/s (achieved {achieved:6.0f}): "
                      f"{got:6d}/{pairs:<6d} {'ok' if ok else 'LOSS'} {note}"
                      f"{' (publisher starved: retried)' if starved and not ok else ''}",
                      flush=True)
                rows.append((kind, rate, achieved, got, pairs, ok))
                if ok:
                    break
            if ok:
                lo[kind] = rate
                best[kind] = max(best[kind], achieved)
            else:
                hi[kind] = rate
                if step < 0:
                    print(f"  {kind}: loses pairs even at {low:.0f} pairs/s", flush=True)
    return best


def latency(pub: Publisher, env, models: Path, rates: list[float], samples: int,
            warmup: int) -> list[tuple[float, int, float, float, float]]:
    """(rate, samples, p50, p99, max) ms of cmd_vel publish -> ~/risk receipt, per rate."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray

    arrivals: list[float] = []
    sub = pub.node.create_subscription(
        Float64MultiArray, "recognize/risk", lambda m: arrivals.append(time.perf_counter()),
        QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE))
    pub.wait_unmatched()
    proc, log = start(recognize_cmd(models, "log_every:=0", "stale_after:=0.0"), env)
    out = []

    def spin():
        pub.rclpy.spin_once(pub.node, timeout_sec=0)

    def drain(seconds: float):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            pub.rclpy.spin_once(pub.node, timeout_sec=0.01)

    try:
        pub.wait_matched(proc=proc)
        deadline = time.monotonic() + 20
        while sub.get_publisher_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.02)
        # prime: single pairs until recognize's risk publisher has matched us
        i = 0
        while not arrivals and time.monotonic() < deadline:
            pub.publish_pair(i)
            i += 1
            drain(0.02)
        drain(0.5)
        for rate in rates:
            arrivals.clear()
            n = warmup + samples
            _, published = pub.publish(rate, n, spin=spin)
            end = time.monotonic() + 5
            while len(arrivals) < n and time.monotonic() < end:
                pub.rclpy.spin_once(pub.node, timeout_sec=0.01)
            if len(arrivals) != n:
                print(f"  latency at {rate:.0f}/s: {len(arrivals)} risks for {n} pairs; "
                      f"cannot align, skipped", flush=True)
                drain(1.0)
                continue
            lat = sorted((a - p) * 1e3 for a, p in
                         zip(arrivals[warmup:], published[warmup:]))
            out.append((rate, len(lat), statistics.median(lat),
                        lat[min(len(lat) - 1, math.ceil(len(lat) * 0.99) - 1)], lat[-1]))
            drain(0.3)
    finally:
        stop(proc, log)
        pub.node.destroy_subscription(sub)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=0.75,
                        help="seconds of traffic per trial (0.75; pairs = rate x duration)")
    parser.add_argument("--low", type=float, default=500, help="lowest rate, pairs/s (500)")
    parser.add_argument("--high", type=float, default=12000,
                        help="highest rate, pairs/s (12000)")
    parser.add_argument("--steps", type=int, default=5,
                        help="bisection steps (5: the ceiling to within 10 %%; 2 cannot reach "
                             "above 5421 pairs/s, so two receivers faster than that tie)")
    parser.add_argument("--sweeps", type=int, default=1,
                        help="repeat the bisection (1; 0: latency only)")
    parser.add_argument("--latency-rates", default="1000",
                        help="pairs/s of the latency runs (1000; --full: 200,1000)")
    parser.add_argument("--samples", type=int, default=500, help="latency samples (500)")
    parser.add_argument("--warmup", type=int, default=200,
                        help="latency samples discarded first (200)")
    parser.add_argument("--full", action="store_true",
                        help="the documented sizes: --duration 2 --steps 6 --samples 2000 "
                             "--warmup 300")
    parser.add_argument("--baseline", metavar="DIR",
                        help="also bisect the recognize of the lfo_recognizer package in DIR "
                             "(e.g. main's src/lfo_recognizer, from `git worktree add`), "
                             "interleaved: ratio against today's code in the same run")
    parser.add_argument("--context", action="store_true",
                        help="also bisect recognize with method:=context (the default method; "
                             "'recognize' is method:=pfa) and report context / pfa "
                             "(target >= 0.8)")
    parser.add_argument("--one-chain", action="store_true",
                        help="with --context: context models of one chain (recency,x,parity, "
                             "train --contexts) instead of the chain mixtures train writes")
    parser.add_argument("--run-grams", action="store_true",
                        help="also bisect recognize with method:=run_grams (the run n-gram "
                             "classifier) and report run_grams / pfa (the same bar, 0.8)")
    args = parser.parse_args()
    if args.full:
        args.duration, args.steps, args.samples, args.warmup = 2.0, 6, 2000, 300
        args.latency_rates = "200,1000"
    methods = [m for m, on in (("context", args.context), ("run_grams", args.run_grams)) if on]
    kinds = ("raw", "recognize", *methods) + (("baseline",) if args.baseline else ())
    env = private_domain()
    if args.one_chain and not args.context:
        parser.error("--one-chain needs --context")
    models = train_models(context=args.context, run_grams=args.run_grams,
                          one_chain=args.one_chain)
    pub = Publisher()
    try:
        ratios, baselines = [], []
        method_ratios: dict[str, list] = {m: [] for m in methods}
        for sweep in range(args.sweeps):
            print(f"sweep {sweep + 1}: bisection {args.low:.0f}..{args.high:.0f} pairs/s, "
                  f"{args.duration:g} s per trial, {', '.join(kinds)} interleaved", flush=True)
            best = bisect(Trials(pub, env, models, args.duration, args.baseline), args.low,
                          args.high, args.steps, kinds)
            ratio = best["recognize"] / best["raw"] if best["raw"] else float("nan")
            ratios.append((best["raw"], best["recognize"], ratio))
            if args.baseline:
                base = best["baseline"]
                baselines.append((base, base / best["raw"] if best["raw"] else float("nan"),
                                  ratio / (base / best["raw"]) if base else float("nan")))
            for m in methods:
                method_ratios[m].append((best["recognize"], best[m], best[m] / best["recognize"]
                                         if best["recognize"] else float("nan")))
        lat = latency(pub, env, models, [float(r) for r in args.latency_rates.split(",")],
                      args.samples, args.warmup)
    finally:
        pub.close()

    print()
    print("| sweep | raw rclpy ceiling (pairs/s) | recognize sustained (obs/s) | ratio |")
    print("|---|---|---|---|")
    for k, (raw, rec, ratio) in enumerate(ratios, 1):
        print(f"| {k} | {raw:.0f} | {rec:.0f} | {ratio:.2f} |")
    med = statistics.median(r for _, _, r in ratios) if ratios else None
    if med is not None:
        print(f"median ratio {med:.2f} (target >= 0.80): "
              f"{'OK' if med >= 0.8 else 'BELOW TARGET'}")
    if baselines:
        print()
        print("| sweep | baseline sustained (obs/s) | baseline ratio | recognize ratio / "
              "baseline ratio |")
        print("|---|---|---|---|")
        for k, (base, base_ratio, rel) in enumerate(baselines, 1):
            print(f"| {k} | {base:.0f} | {base_ratio:.2f} | {rel:.2f} |")
    missed = bool(ratios) and statistics.median(r for _, _, r in ratios) < 0.8
    for m, rows in method_ratios.items():
        print()
        print(f"| sweep | method:=pfa (obs/s) | method:={m} (obs/s) | {m} / pfa |")
        print("|---|---|---|---|")
        for k, (pfa, other, ratio) in enumerate(rows, 1):
            print(f"| {k} | {pfa:.0f} | {other:.0f} | {ratio:.2f} |")
        med = statistics.median(r for _, _, r in rows) if rows else float("nan")
        print(f"median {m} / pfa {med:.2f} (target >= 0.80): "
              f"{'OK' if med >= 0.8 else 'BELOW TARGET'}")
        missed = missed or not med >= 0.8
    print()
    print("| offered (pairs/s) | samples | p50 (ms) | p99 (ms) | max (ms) |")
    print("|---|---|---|---|---|")
    for rate, n, p50, p99, mx in lat:
        print(f"| {rate:.0f} | {n} | {p50:.2f} | {p99:.2f} | {mx:.2f} |")
    return 1 if missed else 0


if __name__ == "__main__":
    raise SystemExit(main())
