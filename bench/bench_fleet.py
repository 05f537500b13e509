"""Ten robots at once, each in its own namespace, each recognised live (issues 5 and 11).

Robot i runs under ``/robot<i>`` (``--ros-args -r __ns:=/robot<i>``): ``sim`` (random map,
seed ``--seed + i``, lockstep, ``max_steps`` = ``--steps``) and ``strategy`` (the same seed;
strategies cycle through ``--strategies``). Recognition (the six Model-1 PFAs trained here
from the six training maps with ``recognition.training_traces``, ``score:=policy``,
``stale_after:=0``) has two layouts, ``--layout``:

* ``ten``: one ``recognize`` per robot, in the robot's namespace (3 processes per robot);
* ``one``: ONE ``recognize`` for the whole fleet, ``robots:=[/robot0, ..., /robot9]``,
  publishing ``/robot<i>/recognize/...`` just the same.

All processes share one private ``ROS_DOMAIN_ID`` with ``ROS_AUTOMATIC_DISCOVERY_RANGE=
LOCALHOST``; only the namespaces keep the robots apart. ``--stress K`` also runs K CPU-bound
busy loops (one core each) for the whole run: the fleet under extra load.

Order: every recognizer first (until each has logged its models), then every strategy and
sim; each sim waits for two ``scan`` subscribers (its strategy and its recognizer), each
strategy for two ``cmd_vel`` subscribers (its sim and its recognizer), so no step is missed.
When a sim reaches ``max_steps`` it exits; once its recognizer has logged step ``--steps``
the strategies and recognizers get SIGINT.

Per robot: the true strategy, the label ``recognize`` gave at shutdown, the label the batch
agent with the same map and seeds gives offline (``roomba_sim.batch``: the live run must
reproduce it), correct?, observations, the sim's steps/s (its own log), and per process the
CPU seconds (user + system) and peak RSS (MB), exact from ``wait4``'s rusage of each node
process, summed per robot (the shared recognizer's divided by the number of robots); totals
at the end, then one line per (stress, layout) run. Every process is started in its own
session and ended (SIGINT, then SIGKILL) whatever happens.

Usage (after ``make``): ``python bench/bench_fleet.py`` (3 robots x 300 steps, both layouts,
about 25 s on 2 idle cores); ``--full`` is the issue's figure: 10 robots x 1500 steps, both
layouts, without and with ``--stress 2`` (about 5 minutes). Options: ``[--robots N]
[--steps N] [--layout one|ten|both] [--stress K ...] [--strategies ...] [--json PATH]
[--logs DIR]``. Prints Markdown tables; exits 1 unless, in every run, every robot observed
every step, was recognised correctly and every process exited 0.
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
# a shared recognizer prefixes its lines with the robot's namespace: "/robot3: step 1500: ..."
STEP_LINE = re.compile(r"(?:(/\S*): )?step (\d+): .* -> (\w+)")
SUMMARY_LINE = re.compile(r"(?:(/\S*): )?(\d+) observations, recognized (\w+); pairing: (.*)")
LAYOUTS = ("ten", "one")
PAIR_TIMEOUT = 10.0          # recognize's default pair_timeout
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
    risks = {p.stem: PFA.load(p).risk(trace, score="policy") for p in models.glob("*.json")
             if not p.name.endswith(".context.json")}
    return min(risks, key=risks.get)


def launch(command: list[str], env: dict[str, str], log_path: Path, robot: int, role: str
           ) -> Proc:
    with open(log_path, "w") as log:
        popen = subprocess.Popen(command, env=env, stdout=log, stderr=subprocess.STDOUT,
                                 start_new_session=True)
    return Proc(robot, role, popen, log_path)


def start(robot: Robot, role: str, package: str, name: str, ros_args: list[str],
          env: dict[str, str], logs: Path, script: str | None = None) -> Proc:
    command = [sys.executable, script] if script else [str(executable(package, name))]
    proc = launch([*command, "--ros-args", "-r", f"__ns:={robot.ns}", *ros_args], env,
                  logs / f"robot{robot.index}-{role}.log", robot.index, role)
    robot.procs[role] = proc
    return proc


def start_shared(robots: list[Robot], ros_args: list[str], env: dict[str, str], logs: Path,
                 script: str | None = None) -> Proc:
    """ONE recognize for every robot (``robots:=[...]``); each robot's procs point to it."""
    command = ([sys.executable, script] if script
               else [str(executable("lfo_recognizer", "recognize"))])
    proc = launch([*command, "--ros-args", *ros_args, "-p",
                   f"robots:=[{', '.join(r.ns for r in robots)}]"], env,
                  logs / "recognize.log", -1, "recognize")
    for r in robots:
        r.procs["recognize"] = proc
    return proc


def wait_all(predicate, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout:.0f} s waiting for {what}")
        time.sleep(0.1)


def own_lines(pattern: re.Pattern, log: str, ns: str, shared: bool) -> list[tuple]:
    """The matches of ``pattern`` in a recognizer's log that are about robot ``ns``."""
    return [m[1:] for m in pattern.findall(log) if (m[0] == ns if shared else not m[0])]


def last_step(log: str, ns: str, shared: bool) -> tuple[int, str | None]:
    matches = own_lines(STEP_LINE, log, ns, shared)
    return (int(matches[-1][0]), matches[-1][1]) if matches else (0, None)


def run(args, layout: str, stress: int, models: Path, logs: Path
        ) -> tuple[list[Robot], float, str | None]:
    logs.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(args.domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1")
    env.pop("ROS_STATIC_PEERS", None)
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    robots = [Robot(i, args.strategies[i % len(args.strategies)], args.seed + i)
              for i in range(args.robots)]
    shared = layout == "one"
    burners = [launch([sys.executable, "-c", "while True: pass"], env,    # one core each
                      logs / f"stress{k}.log", -1, "stress") for k in range(stress)]
    t0 = time.monotonic()
    error = None
    recognize_args = ["-p", f"models:={models}", "-p", "score:=policy", "-p", "stale_after:=0",
                      "-p", f"log_every:={args.steps}", "-p", f"qos_depth:={args.qos_depth}"]
    try:
        if shared:
            start_shared(robots, recognize_args, env, logs, args.recognize_script)
        else:
            for r in robots:
                start(r, "recognize", "lfo_recognizer", "recognize", recognize_args, env, logs,
                      args.recognize_script)
        wait_all(lambda: all("PFAs of memory model" in r.procs["recognize"].log()
                             for r in robots), 120, "every recognizer to load its models")
        for r in robots:
            start(r, "strategy", "roomba_sim", "strategy", [
                "-p", f"strategy:={r.strategy}", "-p", f"seed:={r.seed}",
                "-p", "wait_subscribers:=2"], env, logs)
            start(r, "sim", "roomba_sim", "sim", [
                "-p", "map:=random", "-p", f"seed:={r.seed}", "-p", f"max_steps:={args.steps}",
                "-p", "wait_subscribers:=2", "-p", f"start_delay:={args.start_delay}"],
                env, logs)
        every = unique_procs(robots)
        remaining = max(10.0, args.timeout - (time.monotonic() - t0))
        wait_all(lambda: all(r.procs["sim"].poll() is not None for r in robots) or any(
            p.poll() not in (None, 0) for p in every), remaining, "every sim to finish")
        # until each recognizer logged the last step, or (steps lost) has gone idle: under
        # 1% of a core over 2 s (its timers alone keep a shared recognizer's clock ticking),
        # once pairs held behind a missing message were released (recognize's pair_timeout)
        sims_done = time.monotonic()
        cpu = {id(p): (p.cpu_now(), time.monotonic()) for p in every if p.role == "recognize"}

        def settled(r: Robot) -> bool:
            proc = r.procs["recognize"]
            if last_step(proc.log(), r.ns, shared)[0] >= args.steps:
                return True
            now, (before, since) = proc.cpu_now(), cpu[id(proc)]
            if time.monotonic() - since < 2.0 or time.monotonic() < sims_done + PAIR_TIMEOUT:
                return False
            cpu[id(proc)] = (now, time.monotonic())
            return now - before < 0.02
        wait_all(lambda: all(settled(r) for r in robots), 30 + PAIR_TIMEOUT,
                 f"every recognizer to reach step {args.steps} or go idle")
    except TimeoutError as exc:
        error = str(exc)
    finally:
        every = unique_procs(robots)
        for p in every:                       # strategies first: then nothing is published
            if p.role == "strategy":
                p.end()
        for p in every + burners:
            p.end()
    wall = time.monotonic() - t0
    for r in robots:
        if len(r.procs) < 3:
            continue
        log = r.procs["recognize"].log()
        summary = own_lines(SUMMARY_LINE, log, r.ns, shared)      # printed on SIGINT
        if summary:
            observations, r.recognized, r.pairing = summary[-1]
            r.observations = int(observations)
        else:
            r.recognized = last_step(log, r.ns, shared)[1]
        r.offline = offline_label(models, r.strategy, r.seed, args.steps)
        match = RATE_LINE.search(r.procs["sim"].log())
        r.steps_per_s = float(match.group(3)) if match else None
    print(f"logs: {logs}", file=sys.stderr)
    return robots, wall, error


def unique_procs(robots: list[Robot]) -> list[Proc]:
    """Every process once (a shared recognizer is in every robot's procs)."""
    seen: dict[int, Proc] = {}
    for r in robots:
        for p in r.procs.values():
            seen.setdefault(id(p), p)
    return list(seen.values())


def cost(robots: list[Robot], role: str) -> tuple[float, float]:
    """(CPU s, peak RSS MB) per robot of ``role``'s processes (a shared one divided up)."""
    procs = [p for p in unique_procs(robots) if p.role == role]
    return (sum(p.cpu_s for p in procs) / len(robots),
            sum(p.peak_rss_mb for p in procs) / len(robots))


def table(robots: list[Robot], wall: float, steps: int, layout: str) -> str:
    roles = ("sim", "strategy", "recognize")
    share = len(robots) if layout == "one" else 1     # robots per recognizer process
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
        cpu = [x.cpu_s / (share if x.role == "recognize" else 1) for x in p]
        rss = [x.peak_rss_mb / (share if x.role == "recognize" else 1) for x in p]
        lines.append(
            f"| {r.ns} | {r.strategy} | {r.seed} | {r.recognized} | {r.offline} | "
            f"{'yes' if r.recognized == r.strategy else '**no**'} | "
            f"{r.observations if r.observations is not None else '-'}"
            f"{'' if r.observations == steps else ' (' + r.pairing + ')'} | "
            f"{r.steps_per_s if r.steps_per_s is not None else '-'} | "
            + " | ".join(f"{c:.2f}" for c in cpu) + f" | {sum(cpu):.2f} | "
            + " | ".join(f"{m:.0f}" for m in rss) + f" | {sum(rss):.0f} | "
            + "/".join(str(x.returncode) for x in p) + " |")
    totals = [cost(robots, role) for role in roles]
    cpu = [c * len(robots) for c, _ in totals]
    rss = [m * len(robots) for _, m in totals]
    correct = sum(r.recognized == r.strategy for r in robots)
    rates = [r.steps_per_s for r in robots if r.steps_per_s]
    lines.append(
        f"| **total** ({len(robots)}) | | | | | {correct}/{len(robots)} | "
        f"{sum(r.observations or 0 for r in robots)}/{steps * len(robots)} | "
        f"{sum(rates):.0f} (sum) | " + " | ".join(f"{c:.1f}" for c in cpu)
        + f" | {sum(cpu):.1f} | " + " | ".join(f"{m:.0f}" for m in rss)
        + f" | {sum(rss):.0f} | |")
    lines.append("")
    n_procs = len(unique_procs(robots))
    lines.append(f"{len(robots)} robots x {steps} lockstep steps, {n_procs} node processes "
                 f"({'one shared recognize' if layout == 'one' else 'one recognize per robot'})"
                 f" on {os.cpu_count()} CPUs: {wall:.1f} s wall from the first process to the "
                 f"last exit, {sum(cpu):.1f} CPU s ({sum(cpu) / wall:.2f} cores busy on "
                 f"average); peak RSS is each process's own maximum (they need not coincide)"
                 + ("; the shared recognize's CPU and RSS are divided among the robots."
                    if layout == "one" else "."))
    return "\n".join(lines)


def verdict(robots: list[Robot], steps: int, error: str | None) -> list[str]:
    """What missed the bar (empty: every step observed, every label right, exits 0)."""
    misses = [error] if error else []
    for r in robots:
        if r.recognized != r.strategy:
            misses.append(f"{r.ns} recognised as {r.recognized}, not {r.strategy}")
        if r.observations != steps:
            misses.append(f"{r.ns} observed {r.observations} of {steps} steps ({r.pairing})")
        bad = [f"{p.role} {p.returncode}" for p in r.procs.values() if p.returncode != 0]
        if bad:
            misses.append(f"{r.ns} exit codes: {', '.join(bad)}")
    return list(dict.fromkeys(misses))       # a shared recognizer's exit code once


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        epilog="example: python bench/bench_fleet.py --full --json out/fleet.json",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robots", type=int, default=3)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--layout", choices=(*LAYOUTS, "both"), default="both",
                        help="ten: a recognize per robot; one: one for the fleet (both)")
    parser.add_argument("--stress", type=int, nargs="+", default=[0], metavar="K",
                        help="run with K CPU-bound busy loops beside the fleet; several "
                             "values: one run each (0)")
    parser.add_argument("--full", action="store_true",
                        help="the issue's figure: --robots 10 --steps 1500 --stress 0 2")
    parser.add_argument("--start-delay", type=float, default=2.0,
                        help="the sims' start_delay: seconds from their subscribers matching "
                             "to the first scan (2; the sim's default 0.5 s was seen too "
                             "short for a recognizer's side of discovery of the strategy's "
                             "cmd_vel on this loaded machine: the first commands were lost)")
    parser.add_argument("--qos-depth", type=int, default=5000,
                        help="the recognizers' qos_depth (5000): these lockstep robots run "
                             "as fast as the CPUs allow (up to ~700 steps/s), so a recognizer "
                             "starved for a few seconds falls thousands of messages behind, "
                             "and a KEEP_LAST history drops the oldest silently")
    parser.add_argument("--seed", type=int, default=500, help="robot i uses seed + i")
    parser.add_argument("--strategies", nargs="+", default=DEFAULT_STRATEGIES)
    parser.add_argument("--domain", type=int, default=210 + os.getpid() % 20,
                        help="private ROS_DOMAIN_ID (default 210-229 from the pid)")
    parser.add_argument("--timeout", type=float, default=170.0,
                        help="give up a run (and end every process) after this many seconds")
    parser.add_argument("--logs", help="directory for node logs and models (default: temp)")
    parser.add_argument("--recognize-script", help="run this Python file instead of the "
                        "installed recognize (A/B comparisons of node versions)")
    parser.add_argument("--json", help="also write the figures as JSON here")
    args = parser.parse_args(argv)
    if args.full:
        args.robots, args.steps, args.stress = 10, 1500, [0, 2]
    logs = Path(args.logs) if args.logs else Path(tempfile.mkdtemp(prefix="bench_fleet_"))
    models = train_models(logs / "models")
    layouts = LAYOUTS if args.layout == "both" else (args.layout,)
    results, failed = [], False
    for stress in args.stress:
        for layout in layouts:
            robots, wall, error = run(args, layout, stress, models,
                                      logs / f"{layout}-stress{stress}")
            print(f"\n### {args.robots} robots, {layout} recognize process"
                  f"{'es' if layout == 'ten' else ''}, {stress} busy loops beside\n")
            print(table(robots, wall, args.steps, layout), flush=True)
            misses = verdict(robots, args.steps, error)
            for miss in misses:
                print(f"bench_fleet: {layout}, stress {stress}: {miss}", file=sys.stderr)
            failed |= bool(misses)
            results.append({
                "layout": layout, "stress": stress, "wall_s": wall, "error": error,
                "observed": sum(r.observations or 0 for r in robots),
                "correct": sum(r.recognized == r.strategy for r in robots),
                "recognize_per_robot": cost(robots, "recognize"),
                "robot": [sum(c) for c in zip(*(cost(robots, role) for role in
                                                 ("sim", "strategy", "recognize")))],
                "robots": [{"ns": r.ns, "strategy": r.strategy, "seed": r.seed,
                            "recognized": r.recognized, "offline": r.offline,
                            "observations": r.observations, "pairing": r.pairing,
                            "steps_per_s": r.steps_per_s,
                            "procs": {role: {"cpu_s": p.cpu_s, "peak_rss_mb": p.peak_rss_mb,
                                             "exit": p.returncode}
                                      for role, p in r.procs.items()}} for r in robots]})
    total = args.robots * args.steps
    print("\n| busy loops | recognize processes | observed | correct | wall s | "
          "recognize CPU s / robot | recognize RSS MB / robot | robot CPU s | "
          "robot RSS MB |\n|---|---|---|---|---|---|---|---|---|")
    for res in results:
        (cpu, rss), (robot_cpu, robot_rss) = res["recognize_per_robot"], res["robot"]
        print(f"| {res['stress']} | {1 if res['layout'] == 'one' else args.robots} | "
              f"{res['observed']}/{total} | {res['correct']}/{args.robots} | "
              f"{res['wall_s']:.1f} | {cpu:.2f} | {rss:.1f} | {robot_cpu:.2f} | "
              f"{robot_rss:.0f} |")
    if args.json:
        Path(args.json).write_text(json.dumps({"steps": args.steps, "cpus": os.cpu_count(),
                                               "runs": results}, indent=1))
    if failed:
        print("bench_fleet: FAILED: see the lines above (every step observed, every robot "
              "recognised, every process exit 0)", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
