"""Ten robots at once, each in its own namespace, each recognised live (issue 5, fleets).

Robot i runs under ``/robot<i>`` (``--ros-args -r __ns:=/robot<i>``) as three processes:
``sim`` (random map, seed ``--seed + i``, lockstep, ``max_steps`` = ``--steps``), ``strategy``
(the same seed; strategies cycle through ``--strategies``) and ``recognize`` (the six Model-1
PFAs trained here from the six training maps with ``recognition.training_traces``,
``score:=policy``, ``stale_after:=0``). All thirty processes share one private
``ROS_DOMAIN_ID`` with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``; only the namespaces keep
the robots apart.

Order: every recognizer first (until each has logged its models), then every strategy and
sim; each sim waits for two ``scan`` subscribers (its strategy and its recognizer), each
strategy for two ``cmd_vel`` subscribers (its sim and its recognizer), so no step is missed.
When a sim reaches ``max_steps`` it exits; once its recognizer has logged step ``--steps``
the strategy and recognizer get SIGINT.

Per robot: the true strategy, the label ``recognize`` logged at the last step, the label the
batch agent with the same map and seeds gives offline (``roomba_sim.batch``: the live run
must reproduce it), correct?, the sim's steps/s (its own log), and per process the CPU
seconds (user + system) and peak RSS (MB), exact from ``wait4``'s rusage of each node process,
summed per robot; totals at the end. Every process is started in its own session and ended
(SIGINT, then SIGKILL) whatever happens.

Usage (after ``make``): ``python bench/bench_fleet.py [--robots 10] [--steps 1500]
[--strategies RND_WALK RND_CRASH RND_ZIGZAG] [--json PATH] [--logs DIR]``; about a minute
on 2 cores. Prints a Markdown table; exits 1 if a robot was not recognised correctly or a
process failed.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_STRATEGIES = ["RND_WALK", "RND_CRASH", "RND_ZIGZAG"]
STEP_LINE = re.compile(r"step (\d+): .* -> (\w+)")
SUMMARY_LINE = re.compile(r"(\d+) observations, recognized (\w+); pairing: (.*)")
CLK_TCK = os.sysconf("SC_CLK_TCK")
RATE_LINE = re.compile(r"max_steps (\d+) reached .* in ([\d.]+) s \(([\d.]+) steps/s\)")


def executable(package: str, name: str) -> Path:
    for path in (ROOT / "install" / package / "lib" / package / name,
                 ROOT / "install" / "lib" / package / name):
        if path.exists():
            return path
    sys.exit(f"bench_fleet: {name} of {package} is not installed: run `make` first")


@dataclass
class Proc:
    """One node process; its rusage is collected by wait4 when it ends."""

    robot: int
    role: str
    popen: subprocess.Popen
    log_path: Path
    returncode: int | None = None
    cpu_s: float = 0.0
    peak_rss_mb: float = 0.0

    def log(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""

    def poll(self) -> int | None:
        """Reap without blocking; record exit code, CPU and peak RSS."""
        if self.returncode is None:
            pid, status, usage = os.wait4(self.popen.pid, os.WNOHANG)
            if pid:
                self._reaped(status, usage)
        return self.returncode

    def wait(self, timeout: float) -> int | None:
        deadline = time.monotonic() + timeout
        while self.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        return self.returncode

    def _reaped(self, status: int, usage) -> None:
        self.returncode = os.waitstatus_to_exitcode(status)
        self.popen.returncode = self.returncode       # so Popen never waits for it again
        self.cpu_s = usage.ru_utime + usage.ru_stime
        self.peak_rss_mb = usage.ru_maxrss / 1024     # KiB on Linux

    def cpu_now(self) -> float:
        """CPU seconds so far, from /proc/<pid>/stat (0 once reaped)."""
        try:
            fields = Path(f"/proc/{self.popen.pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            return 0.0
        return (int(fields[11]) + int(fields[12])) / CLK_TCK

    def signal(self, sig: int) -> None:
        if self.returncode is None:
            try:
                os.killpg(self.popen.pid, sig)
            except ProcessLookupError:
                pass

    def end(self, timeout: float = 10.0) -> int | None:
        """SIGINT, then SIGKILL after ``timeout``; returns the exit code."""
        self.signal(signal.SIGINT)
        if self.wait(timeout) is None:
            self.signal(signal.SIGKILL)
            self.wait(10.0)
        return self.returncode


@dataclass
class Robot:
    index: int
    strategy: str
    seed: int
    procs: dict[str, Proc] = field(default_factory=dict)
    recognized: str | None = None
    observations: int | None = None
    pairing: str = ""
    offline: str | None = None
    steps_per_s: float | None = None

    @property
    def ns(self) -> str:
        return f"/robot{self.index}"


def train_models(out: Path) -> Path:
    from lfo_recognizer.pfa import PFA
    from lfo_recognizer.recognition import training_traces

    out.mkdir(parents=True, exist_ok=True)
    for name, traces in training_traces(steps=1500).items():
        PFA(model=1, label=name).fit(traces).save(out / f"{name}.json")
    return out


def offline_label(models: Path, strategy: str, seed: int, steps: int) -> str:
    """The recognised label of the batch agent the live robot reproduces."""
    from lfo_recognizer.pfa import PFA
    from roomba_sim.batch import simulate_strategies
    from roomba_sim.world import random_map

    result = simulate_strategies([random_map(seed)], [strategy], steps, [seed])
    trace = (result.percepts[0], result.actions[0])
    risks = {p.stem: PFA.load(p).risk(trace, score="policy") for p in models.glob("*.json")}
    return min(risks, key=risks.get)


def start(robot: Robot, role: str, package: str, name: str, ros_args: list[str],
          env: dict[str, str], logs: Path, script: str | None = None) -> Proc:
    log_path = logs / f"robot{robot.index}-{role}.log"
    command = [sys.executable, script] if script else [str(executable(package, name))]
    with open(log_path, "w") as log:
        popen = subprocess.Popen(
            [*command, "--ros-args", "-r", f"__ns:={robot.ns}",
             *ros_args], env=env, stdout=log, stderr=subprocess.STDOUT,
            start_new_session=True)
    proc = Proc(robot.index, role, popen, log_path)
    robot.procs[role] = proc
    return proc


def wait_all(predicate, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout:.0f} s waiting for {what}")
        time.sleep(0.1)


def last_step(log: str) -> tuple[int, str | None]:
    matches = STEP_LINE.findall(log)
    return (int(matches[-1][0]), matches[-1][1]) if matches else (0, None)


def run(args) -> tuple[list[Robot], float, str | None]:
    logs = Path(args.logs) if args.logs else Path(tempfile.mkdtemp(prefix="bench_fleet_"))
    logs.mkdir(parents=True, exist_ok=True)
    models = train_models(logs / "models")
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(args.domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1")
    env.pop("ROS_STATIC_PEERS", None)
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    robots = [Robot(i, args.strategies[i % len(args.strategies)], args.seed + i)
              for i in range(args.robots)]
    t0 = time.monotonic()
    error = None
    try:
        for r in robots:
            start(r, "recognize", "lfo_recognizer", "recognize", [
                "-p", f"models:={models}", "-p", "score:=policy", "-p", "stale_after:=0",
                "-p", f"log_every:={args.steps}"], env, logs, args.recognize_script)
        wait_all(lambda: all("PFAs of memory model" in r.procs["recognize"].log()
                             for r in robots), 120, "every recognizer to load its models")
        for r in robots:
            start(r, "strategy", "roomba_sim", "strategy", [
                "-p", f"strategy:={r.strategy}", "-p", f"seed:={r.seed}",
                "-p", "wait_subscribers:=2"], env, logs)
            start(r, "sim", "roomba_sim", "sim", [
                "-p", "map:=random", "-p", f"seed:={r.seed}", "-p", f"max_steps:={args.steps}",
                "-p", "wait_subscribers:=2"], env, logs)
        every = [p for r in robots for p in r.procs.values()]
        remaining = max(10.0, args.timeout - (time.monotonic() - t0))
        wait_all(lambda: all(r.procs["sim"].poll() is not None for r in robots) or any(
            p.poll() not in (None, 0) for p in every), remaining, "every sim to finish")
        # until each recognizer logged the last step, or (steps lost) has gone idle
        cpu = {r.index: (-1.0, time.monotonic()) for r in robots}

        def settled(r: Robot) -> bool:
            if last_step(r.procs["recognize"].log())[0] >= args.steps:
                return True
            now, (before, since) = r.procs["recognize"].cpu_now(), cpu[r.index]
            if now != before:
                cpu[r.index] = (now, time.monotonic())
                return False
            return time.monotonic() - since > 2.0
        wait_all(lambda: all(settled(r) for r in robots), 30,
                 f"every recognizer to reach step {args.steps} or go idle")
    except TimeoutError as exc:
        error = str(exc)
    finally:
        every = [p for r in robots for p in r.procs.values()]
        for p in every:                       # strategies first: then nothing is published
            if p.role == "strategy":
                p.end()
        for p in every:
            p.end()
    wall = time.monotonic() - t0
    for r in robots:
        if len(r.procs) < 3:
            continue
        summary = SUMMARY_LINE.search(r.procs["recognize"].log())   # printed on SIGINT
        if summary:
            r.observations, r.recognized, r.pairing = (int(summary.group(1)), summary.group(2),
                                                       summary.group(3))
        else:
            r.recognized = last_step(r.procs["recognize"].log())[1]
        r.offline = offline_label(models, r.strategy, r.seed, args.steps)
        match = RATE_LINE.search(r.procs["sim"].log())
        r.steps_per_s = float(match.group(3)) if match else None
    print(f"logs and models: {logs}", file=sys.stderr)
    return robots, wall, error


def table(robots: list[Robot], wall: float, steps: int) -> str:
    roles = ("sim", "strategy", "recognize")
    head = ("| robot | strategy | seed | recognised | offline | correct | observations | "
            "steps/s | "
            + " | ".join(f"CPU s {r}" for r in roles) + " | CPU s robot | "
            + " | ".join(f"peak RSS MB {r}" for r in roles) + " | RSS MB robot | exit codes |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in robots:
        if len(r.procs) < len(roles):
            lines.append(f"| {r.ns} | {r.strategy} | {r.seed} | not started |" + " |" * 15)
            continue
        p = [r.procs[role] for role in roles]
        lines.append(
            f"| {r.ns} | {r.strategy} | {r.seed} | {r.recognized} | {r.offline} | "
            f"{'yes' if r.recognized == r.strategy else '**no**'} | "
            f"{r.observations if r.observations is not None else '-'}"
            f"{'' if r.observations == steps else ' (' + r.pairing + ')'} | "
            f"{r.steps_per_s if r.steps_per_s is not None else '-'} | "
            + " | ".join(f"{x.cpu_s:.2f}" for x in p) + f" | {sum(x.cpu_s for x in p):.2f} | "
            + " | ".join(f"{x.peak_rss_mb:.0f}" for x in p)
            + f" | {sum(x.peak_rss_mb for x in p):.0f} | "
            + "/".join(str(x.returncode) for x in p) + " |")
    procs = [[r.procs[role] for r in robots if role in r.procs] for role in roles]
    cpu = [sum(x.cpu_s for x in col) for col in procs]
    rss = [sum(x.peak_rss_mb for x in col) for col in procs]
    correct = sum(r.recognized == r.strategy for r in robots)
    rates = [r.steps_per_s for r in robots if r.steps_per_s]
    lines.append(
        f"| **total** ({len(robots)}) | | | | | {correct}/{len(robots)} | "
        f"{sum(r.observations or 0 for r in robots)}/{steps * len(robots)} | "
        f"{sum(rates):.0f} (sum) | " + " | ".join(f"{c:.1f}" for c in cpu)
        + f" | {sum(cpu):.1f} | " + " | ".join(f"{m:.0f}" for m in rss)
        + f" | {sum(rss):.0f} | |")
    lines.append("")
    lines.append(f"{len(robots)} robots x {steps} lockstep steps, {3 * len(robots)} processes "
                 f"on {os.cpu_count()} CPUs: {wall:.1f} s wall from the first process to the "
                 f"last exit, {sum(cpu):.1f} CPU s ({sum(cpu) / wall:.2f} cores busy on "
                 f"average); peak RSS is each process's own maximum (they need not coincide).")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--robots", type=int, default=10)
    parser.add_argument("--steps", type=int, default=1500)
    parser.add_argument("--seed", type=int, default=500, help="robot i uses seed + i")
    parser.add_argument("--strategies", nargs="+", default=DEFAULT_STRATEGIES)
    parser.add_argument("--domain", type=int, default=210 + os.getpid() % 20,
                        help="private ROS_DOMAIN_ID (default 210-229 from the pid)")
    parser.add_argument("--timeout", type=float, default=170.0,
                        help="give up (and end every process) after this many seconds")
    parser.add_argument("--logs", help="directory for node logs and models (default: temp)")
    parser.add_argument("--recognize-script", help="run this Python file instead of the "
                        "installed recognize (A/B comparisons of node versions)")
    parser.add_argument("--json", help="also write the figures as JSON here")
    args = parser.parse_args(argv)
    robots, wall, error = run(args)
    print(table(robots, wall, args.steps))
    if error:
        print(f"bench_fleet: {error}", file=sys.stderr)
    if args.json:
        Path(args.json).write_text(json.dumps({
            "wall_s": wall, "steps": args.steps, "cpus": os.cpu_count(),
            "robots": [{"ns": r.ns, "strategy": r.strategy, "seed": r.seed,
                        "recognized": r.recognized, "offline": r.offline,
                        "observations": r.observations, "pairing": r.pairing,
                        "steps_per_s": r.steps_per_s,
                        "procs": {role: {"cpu_s": p.cpu_s, "peak_rss_mb": p.peak_rss_mb,
                                         "exit": p.returncode}
                                  for role, p in r.procs.items()}} for r in robots]},
            indent=1))
    ok = not error and all(r.recognized == r.strategy
                           and all(p.returncode == 0 for p in r.procs.values()) for r in robots)
    short = [r.ns for r in robots if r.observations != args.steps]
    if short:
        print(f"bench_fleet: {', '.join(short)} did not observe all {args.steps} steps "
              f"(see the observations column)", file=sys.stderr)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
