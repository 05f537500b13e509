"""The live demo (``make demo`` = ``python -m lfo_recognizer.demo``), for a fresh machine.

1. trains one model per strategy from the sample bags in ``bags/`` (with
   :func:`lfo_recognizer.bags.read_traces`, the pipeline ``train`` uses; without bags, from
   simulated training traces, with a note), as ``train`` does by default: the context model
   ``NAME.context.json`` (the recogniser's default method), and the paper's memory-model-1
   PFA ``NAME.model1.json`` for ``--method pfa``;
2. starts ``recognize``, ``strategy`` and ``sim`` (a random map, a strategy drawn from all
   six, or ``--strategy``, that the recognizer is not told) as separate processes from
   ``install/``, on a private ROS_DOMAIN_ID with localhost-only discovery;
3. prints the streaming risks every 100 steps, then the recognised behaviour beside the
   truth, ends every process cleanly and writes ``out/demo.png`` (map + trajectory beside
   the per-model risk over time);
4. act 2: the model of that same strategy, trained from the bags, drives a robot on a new
   random map through ``lfo_cloner clone`` (the executable: no import of lfo_cloner, which
   depends on this package), and a fresh ``recognize`` names the behaviour it clones
   (``out/demo_clone.png``). With ``--method pfa`` the clone is the Model-1 PFA: it has no
   memory, so it reproduces its strategy's action statistics per percept, which is what a
   Model-1 recognizer sees.
5. act 3 (:func:`act3_diff_drive`): the continuous robot (``world:=diff_drive``, IR-SIM, a 360°
   lidar, ``linear.x``/``angular.z``) with a hidden strategy drawn from all six, recognised live
   with the ``diff_drive`` alphabet by context models trained from ``bags/diff_drive/``
   (the PFA names ZIGZAG on 7 of 100 test worlds, the context model on 99; see
   docs/diff_drive.md) (``out/demo_diff_drive.png``: the trajectory on the room's map beside
   the running risks).

Options: ``--seed`` (the draw of map and strategy; default: new every run), ``--strategy``
(instead of the draw), ``--method`` (context, or pfa: the paper's Model-1 PFAs), ``--steps``
(1500), ``--score`` (pfa: policy or joint), ``--out`` (out/demo.png), ``--bags`` (bags).
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from lfo_recognizer import cli
from lfo_recognizer.cli import any_case, natural
from lfo_recognizer.context import DEFAULT_CONTEXTS, ContextModel
from lfo_recognizer.mixture import ChainMixture
from lfo_recognizer.pfa import PFA
from roomba_sim.errors import LfoError
from roomba_sim.strategies import STRATEGY_NAMES
from roomba_sim.world import random_map


def find_root() -> Path:
    """The workspace: the directory holding ``install/`` (cwd first, then this file's)."""
    for base in (Path.cwd(), *Path(__file__).resolve().parents):
        if (base / "install" / "roomba_sim").is_dir():
            return base
    raise LfoError("no colcon install/ found; run `make` (colcon build) in the workspace")


def executable(root: Path, package: str, name: str) -> str:
    for path in (root / "install" / package / "lib" / package / name,
                 root / "install" / "lib" / package / name):
        if path.exists():
            return str(path)
    raise LfoError(f"{package}/{name} is not built; run `make` first")


def strategy_of_bag(name: str) -> str | None:
    """The strategy a sample bag ``<STRATEGY>_<map>`` was recorded with."""
    for strategy in sorted(STRATEGY_NAMES, key=len, reverse=True):
        if name.startswith(strategy + "_"):
            return strategy
    return None


def bags_by_strategy(bags: Path) -> dict[str, list[Path]]:
    """The bag directories in ``bags`` grouped by the strategy their name starts with."""
    groups: dict[str, list[Path]] = {}
    if bags.is_dir():
        for path in sorted(p for p in bags.iterdir() if p.is_dir()):
            strategy = strategy_of_bag(path.name)
            if strategy:
                groups.setdefault(strategy, []).append(path)
    return groups


def train(bags: Path, out: Path) -> str:
    """Write, per strategy, the context model ``NAME.context.json`` and the Model-1 PFA
    ``NAME.model1.json`` into ``out`` (what ``train`` writes by default, with its default
    contexts and hyper-parameters); return where the traces came from."""
    out.mkdir(parents=True, exist_ok=True)
    for stale in out.glob("*.json"):            # a set of models is what this run trained
        stale.unlink()
    groups = bags_by_strategy(bags)
    try:
        from lfo_recognizer.bags import read_traces
    except ImportError:
        read_traces = None
    if read_traces is not None and set(groups) == set(STRATEGY_NAMES):
        traces = {strategy: read_traces(paths)[0] for strategy, paths in groups.items()}
        source = f"{sum(map(len, groups.values()))} bags in {bags}/"
    else:
        print(f"note: no complete set of sample bags in {bags}/ (or no bag reader); training "
              f"from simulated traces on the six training maps instead", flush=True)
        from lfo_recognizer.recognition import training_traces
        traces, source = training_traces(), "simulated training traces"
    for strategy, items in traces.items():
        PFA(model=1, label=strategy).fit(items).save(out / f"{strategy}.model1.json")
        ChainMixture(label=strategy).fit(items).save(out / f"{strategy}.context.json")
    return source


class Watcher:
    """An rclpy node in this process: recognize's outputs and the robot's odometry."""

    def __init__(self, steps: int):
        import rclpy
        from nav_msgs.msg import Odometry
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import LaserScan
        from std_msgs.msg import Float64MultiArray, String

        rclpy.init(args=[])
        self.rclpy = rclpy
        self.node = Node("demo_watcher")
        reliable = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.steps = steps
        self.risks: list[list[float]] = []
        self.positions: list[tuple[float, float]] = []
        self.labels: list[str] = []
        self.recognized: str | None = None
        node = self.node
        self.risk_sub = node.create_subscription(Float64MultiArray, "recognize/risk",
                                                 self.on_risk, reliable)
        node.create_subscription(String, "recognize/labels",
                                 lambda m: setattr(self, "labels", m.data.split(",")), latched)
        node.create_subscription(String, "recognize/recognized",
                                 lambda m: setattr(self, "recognized", m.data), latched)
        node.create_subscription(Odometry, "odom", lambda m: self.positions.append(
            (m.pose.pose.position.x, m.pose.pose.position.y)), reliable)
        # subscribing scan too makes the sim (wait_subscribers:=3) wait for this node
        node.create_subscription(LaserScan, "scan", lambda m: None, reliable)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def on_risk(self, msg):
        self.risks.append(list(msg.data))
        n = len(self.risks)
        if n % 100 == 0 and self.labels:
            ranked = sorted(zip(self.risks[-1], self.labels))
            print(f"  step {n:5d}: " + "  ".join(f"{name} {r:.3f}" for r, name in ranked),
                  flush=True)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown()
        self.thread.join(timeout=5)


def wait_until(predicate, timeout: float, what: str, procs=()):
    deadline = time.monotonic() + timeout
    while not predicate():
        for proc in procs:
            if proc.poll() is not None and proc.returncode != 0:
                raise LfoError(f"{what}: a node exited with code {proc.returncode}; see above")
        if time.monotonic() > deadline:
            raise LfoError(f"timed out after {timeout:.0f} s waiting for {what}")
        time.sleep(0.02)


def stop(proc: subprocess.Popen) -> int:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            return proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
    return proc.wait(timeout=10)


class Session:
    """Nodes of the demo as separate processes, on a private domain; all ended on close."""

    def __init__(self, root: Path):
        self.root = root
        os.environ["ROS_DOMAIN_ID"] = str(os.getpid() % 100 + 110)
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        self.env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.log_dir = root / "out" / "demo_logs"
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.procs: list[subprocess.Popen] = []

    def start(self, package: str, name: str, *params: str) -> subprocess.Popen:
        cmd = [executable(self.root, package, name), "--ros-args"]
        for p in params:
            cmd += ["-p", p]
        log = open(self.log_dir / f"{name}.log", "a")
        proc = subprocess.Popen(cmd, env=self.env, stdout=log, stderr=subprocess.STDOUT,
                                start_new_session=True)
        self.procs.append(proc)
        return proc

    def close(self) -> None:
        for proc in self.procs:
            stop(proc)


def live_run(session: Session, models: Path, args, driver: tuple[str, str, tuple[str, ...]],
             map_seed: int, recognize_params: tuple[str, ...] = (),
             sim_params: tuple[str, ...] | None = None) -> Watcher:
    """recognize + a driver (strategy or clone) + sim on a random map, until ``args.steps``."""
    watcher = Watcher(args.steps)
    procs = []
    if sim_params is None:
        sim_params = ("map:=random", f"seed:={map_seed}")
    try:
        recognize = session.start("lfo_recognizer", "recognize", f"models:={models}",
                                  "log_every:=0", *recognize_params)
        procs.append(recognize)
        wait_until(lambda: watcher.labels and watcher.risk_sub.get_publisher_count(), 30,
                   "recognize to come up", procs)
        package, name, params = driver
        procs.append(session.start(package, name, *params, "wait_subscribers:=2"))
        sim = session.start("roomba_sim", "sim", *sim_params,
                            f"max_steps:={args.steps}", "wait_subscribers:=3")
        procs.append(sim)
        print("streaming risk per model (lower = more likely), best first:", flush=True)
        wait_until(lambda: sim.poll() is not None, 120, "the sim to finish", procs)
        if sim.returncode != 0:
            raise LfoError(f"sim exited with code {sim.returncode}; see "
                           f"{session.log_dir}/sim.log")
        wait_until(lambda: len(watcher.risks) >= args.steps, 30, "the last risks", procs)
        wait_until(lambda: watcher.recognized == watcher.labels[
            int(np.argmin(watcher.risks[-1]))], 10, "the final label")
        codes = [stop(p) for p in procs]
        if any(codes):
            print(f"warning: a node exited with {codes}; see {session.log_dir}/", flush=True)
        return watcher
    finally:
        for proc in procs:
            stop(proc)
        watcher.close()


def grid_params(args) -> tuple[str, ...]:
    """recognize's method parameters for acts 1-2."""
    if args.method == "context":
        return ("method:=context",)
    return ("method:=pfa", "model:=1", f"score:={args.score}")


def report(root: Path, args, watcher: Watcher, truth: str, map_seed: int, what: str,
           png: Path) -> None:
    recognised = watcher.recognized
    verdict = "correct" if recognised == truth else "WRONG"
    print(f"\nrecognised: {recognised}   truth: {truth}   ({verdict}; "
          f"{len(watcher.risks)} observations)", flush=True)
    from lfo_recognizer.plot import plot_run
    out = plot_run(random_map(map_seed), watcher.positions, np.array(watcher.risks),
                   watcher.labels, root / png,
                   title=f"{what} on random map {map_seed} ("
                         + ("context models)" if args.method == "context" else
                            f"{args.score} score, Model 1)"),
                   truth=truth, risk_label=(
                       "running risk −mean log P(y | context)" if args.method == "context"
                       else "running risk R (Eq. 5)" if args.score == "joint"
                       else "running policy risk −mean log P(y|q)"))
    print(f"picture: {out.relative_to(root) if out.is_relative_to(root) else out}", flush=True)


def train_diff_drive(bags: Path, out: Path) -> str:
    """One context model per strategy over the ``diff_drive`` alphabet, from the diff-drive
    bags (``<STRATEGY>_world<seed>``), else from the batch engine's training runs."""
    from lfo_recognizer.diff_drive import (
        DIFF_DRIVE_CONTEXT_PARAMS,
        DIFF_DRIVE_CONTEXTS,
        traces_by_strategy,
        training_runs,
    )

    out.mkdir(parents=True, exist_ok=True)
    groups = bags_by_strategy(bags)
    if set(groups) == set(STRATEGY_NAMES):
        from lfo_recognizer.bags import read_traces
        traces = {s: read_traces(paths, alphabet="diff_drive")[0] for s, paths in groups.items()}
        source = f"{sum(map(len, groups.values()))} bags in {bags}/"
    else:
        print(f"note: no complete set of diff-drive bags in {bags}/; training from the batch "
              f"engine's training runs instead", flush=True)
        from lfo_recognizer.alphabets import load_alphabet
        alphabet = load_alphabet("diff_drive")
        traces = traces_by_strategy(training_runs(alphabet=alphabet), alphabet)
        source = "simulated training runs"
    # the context model with the contexts and hyper-parameters that the diff-drive recognition
    # experiment selected on validation worlds (docs/diff_drive.md): 0.973 on its test worlds,
    # the PFA 0.77 (it names ZIGZAG 7 times in 100); the population prior is all six
    background = [t for items in traces.values() for t in items]
    for strategy, items in traces.items():
        ContextModel(DIFF_DRIVE_CONTEXTS, label=strategy, alphabet="diff_drive",
                     **DIFF_DRIVE_CONTEXT_PARAMS).fit(items, background=background).save(
            out / f"{strategy}.context.json")
    return source


def act3_diff_drive(root: Path, session: Session, args, rng: np.random.Generator) -> bool:
    """Act 3: the continuous robot, a hidden strategy, live recognition, a PNG. True if the
    strategy was named."""
    from lfo_recognizer.diff_drive import DIFF_DRIVE_CONTEXTS
    from lfo_recognizer.plot import MapImage, plot_run
    from roomba_sim import diff_drive as dd

    t0 = time.monotonic()
    models = root / "out" / "demo_models_diff_drive"
    source = train_diff_drive(root / args.bags / "diff_drive", models)
    truth = str(rng.choice(STRATEGY_NAMES))
    world_seed = int(rng.integers(2**31))
    print(f"\n== act 3: the continuous robot. Six context models (alphabet diff_drive, "
          f"contexts {' < '.join(DIFF_DRIVE_CONTEXTS)}) from "
          f"{source} in {time.monotonic() - t0:.1f} s; a differential-drive robot with a 360° "
          f"lidar and a hidden strategy in a random room (seed {world_seed}, IR-SIM), "
          f"{args.steps} lockstep steps", flush=True)
    watcher = live_run(session, models, args, ("roomba_sim", "strategy", (
        "world:=diff_drive", f"strategy:={truth}", f"seed:={world_seed}")), world_seed,
        recognize_params=("alphabet:=diff_drive",),
        sim_params=("world:=diff_drive", f"seed:={world_seed}"))
    recognised = watcher.recognized
    print(f"\nrecognised: {recognised}   truth: {truth}   "
          f"({'correct' if recognised == truth else 'WRONG'}; {len(watcher.risks)} "
          f"observations)", flush=True)
    world = dd.random_world(world_seed)
    image = MapImage(dd.occupancy(world), origin=(-dd.WALL_THICKNESS, -dd.WALL_THICKNESS),
                     resolution=0.1)
    png = root / Path(args.out).with_name(Path(args.out).stem + "_diff_drive.png")
    out = plot_run(image, watcher.positions, np.array(watcher.risks), watcher.labels, png,
                   title=f"continuous robot in room {world_seed} (context models, "
                         f"alphabet diff_drive)", truth=truth,
                   risk_label="running risk −mean log P(y | context)")
    print(f"picture: {out.relative_to(root) if out.is_relative_to(root) else out}", flush=True)
    return recognised == truth


def run(args) -> int:
    root = find_root()
    t0 = time.monotonic()
    models = root / "out" / "demo_models"
    source = train(root / args.bags, models)
    kind = ("context models (contexts " + " < ".join(DEFAULT_CONTEXTS) + ")"
            if args.method == "context" else "PFAs (memory model 1)")
    print(f"trained {len(STRATEGY_NAMES)} {kind} from {source} "
          f"in {time.monotonic() - t0:.1f} s -> {models}/", flush=True)

    seed = args.seed if args.seed is not None else random.SystemRandom().randrange(10**6)
    rng = np.random.default_rng(seed)
    truth = str(rng.choice(STRATEGY_NAMES))
    if args.strategy is not None:
        truth = args.strategy
    map_seed, clone_map_seed = (int(s) for s in rng.integers(2**31, size=2))
    session = Session(root)
    if args.act3:
        try:
            act3_diff_drive(root, session, args, rng)
            return 0
        finally:
            session.close()
    try:
        print(f"\n== act 1: recognition. Demo seed {seed}: a robot with a hidden strategy on a "
              f"random map (seed {map_seed}), {args.steps} lockstep steps", flush=True)
        watcher = live_run(session, models, args, ("roomba_sim", "strategy", (
            f"strategy:={truth}", f"seed:={map_seed}")), map_seed, grid_params(args))
        report(root, args, watcher, truth, map_seed, "live recognition", Path(args.out))
        if args.no_clone:
            if not args.no_diff_drive:
                act3_diff_drive(root, session, args, rng)
            return 0
        clone_model = models / (f"{truth}.context.json" if args.method == "context"
                                else f"{truth}.model1.json")
        what = "context model" if args.method == "context" else "PFA"
        print(f"\n== act 2: cloning. The {truth} {what} ({clone_model.name}, trained from the "
              f"bags) drives a robot on a new random map (seed {clone_map_seed}) through "
              f"'lfo_cloner clone'; recognize is not told what it clones", flush=True)
        try:
            executable(root, "lfo_cloner", "clone")
        except LfoError:
            print("note: lfo_cloner is not built; skipping act 2", flush=True)
            if not args.no_diff_drive:
                act3_diff_drive(root, session, args, rng)
            return 0
        watcher = live_run(session, models, args, ("lfo_cloner", "clone", (
            f"model:={clone_model}", f"seed:={clone_map_seed}")), clone_map_seed,
            grid_params(args))
        clone_png = Path(args.out).with_name(Path(args.out).stem + "_clone.png")
        report(root, args, watcher, truth, clone_map_seed, f"clone of {truth}", clone_png)
        if not args.no_diff_drive:
            act3_diff_drive(root, session, args, rng)
        print(f"({time.monotonic() - t0:.0f} s in all)", flush=True)
        return 0
    finally:
        session.close()


def main(argv=None) -> int:
    parser = cli.ArgumentParser(
        prog="python -m lfo_recognizer.demo", description=__doc__.splitlines()[0],
        epilog="example: make demo   (or: python -m lfo_recognizer.demo --seed 7)")
    parser.add_argument("--seed", type=natural, default=None, help="draw of map and strategy")
    parser.add_argument("--steps", type=natural, default=1500, help="lockstep steps (1500)")
    parser.add_argument("--strategy", type=any_case(STRATEGY_NAMES), choices=STRATEGY_NAMES,
                        default=None, help="the hidden strategy of acts 1-2 (default: drawn "
                        "from all six by --seed)")
    parser.add_argument("--method", type=any_case(("context", "pfa")),
                        choices=("context", "pfa"), default="context",
                        help="acts 1-2: the recogniser's default context models, or the "
                             "paper's Model-1 PFAs (context)")
    parser.add_argument("--score", type=any_case(("policy", "joint")),
                        choices=("policy", "joint"), default="policy",
                        help="--method pfa: the PFA score (policy)")
    parser.add_argument("--bags", default="bags", help="sample bags directory (bags)")
    parser.add_argument("--out", default="out/demo.png", help="PNG to write (act 2 writes "
                        "the same name with _clone)")
    parser.add_argument("--no-clone", action="store_true", help="skip act 2 (cloning)")
    parser.add_argument("--no-diff-drive", action="store_true",
                        help="skip act 3 (the continuous robot)")
    parser.add_argument("--act3", action="store_true", help="run act 3 only")
    args = parser.parse_args(argv)
    try:
        return run(args)
    except LfoError as exc:
        print(f"demo: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
