"""Train behaviour PFAs (memory models 1-3) offline from rosbag2 MCAP bags.

``ros2 run lfo_recognizer train BAG_OR_DIR... --label NAME --out DIR`` reads every bag given
(bag directories, lone .mcap files, or directories holding several bag directories), extracts
one (x, y) trace per bag with the same pairing and discretising code the live nodes use
(:mod:`lfo_recognizer.bags` -> :mod:`lfo_recognizer.observations`), fits one PFA per memory
model and writes ``DIR/NAME.model{N}.json``, and the adaptive context model
(:mod:`lfo_recognizer.context`, the contexts and hyper-parameters ``experiment`` selected)
``DIR/NAME.context.json``. Bags from other robots work as long as they hold a
sensor_msgs/LaserScan topic and a geometry_msgs/Twist or TwistStamped topic (``--scan-topic``,
``--cmd-topic``; relative names also match a namespaced topic such as /robot1/scan).
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from lfo_recognizer.bags import BagError, read_traces
from lfo_recognizer.cli import run_tool
from lfo_recognizer.context import ContextModel
from lfo_recognizer.observations import DEFAULT_OBSTACLE_RANGE
from lfo_recognizer.pfa import PFA
from lfo_recognizer.traces import MEMORY_MODELS
from roomba_sim.errors import LfoError

EXAMPLE = """examples:
  ros2 run lfo_recognizer train bags/RND_WALK_* --label RND_WALK --out models/
  ros2 run lfo_recognizer train my_robot_bag/ --label patrol --out models/ --model 2 \\
      --scan-topic /robot1/scan --cmd-topic /robot1/cmd_vel --obstacle-range 0.5"""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="train", description=__doc__.split("\n")[0], epilog=EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("bags", nargs="+", metavar="BAG_OR_DIR",
                        help="bag directories, .mcap files or directories of bags")
    parser.add_argument("--label", required=True,
                        help="behaviour name stored in the models and used in file names")
    parser.add_argument("--out", required=True, type=Path, metavar="DIR",
                        help="directory for NAME.model{N}.json (created if missing)")
    parser.add_argument("--model", type=int, choices=MEMORY_MODELS, action="append",
                        help="memory model to fit (repeatable; default: 1, 2 and 3)")
    parser.add_argument("--scan-topic", default="scan",
                        help="sensor_msgs/LaserScan topic (default: scan)")
    parser.add_argument("--cmd-topic", default="cmd_vel",
                        help="geometry_msgs/Twist or TwistStamped topic (default: cmd_vel)")
    parser.add_argument("--obstacle-range", type=float, default=DEFAULT_OBSTACLE_RANGE,
                        help="a sector reading at most this many metres is an obstacle "
                             "(default: %(default)s)")
    parser.add_argument("--concatenate", action="store_true",
                        help="merge the bags' traces into one before counting (paper §3.3)")
    parser.add_argument("--quiet", action="store_true", help="no per-bag lines")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if not re.fullmatch(r"[A-Za-z0-9_.-]+", args.label):
        raise LfoError(f"--label {args.label!r}: use letters, digits, '_', '-' or '.' only "
                       f"(it becomes a file name)")
    started = time.perf_counter()
    traces, stats = read_traces(args.bags, args.scan_topic, args.cmd_topic,
                                args.obstacle_range)
    elapsed = time.perf_counter() - started
    if not args.quiet:
        for st in stats:
            print(f"  {st.summary()}", file=sys.stderr)
    steps = sum(len(t) for t in traces)
    if steps == 0:
        raise BagError(f"no paired steps in {len(traces)} bag(s); check --scan-topic and "
                       f"--cmd-topic (and that commands answer scans)")
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise LfoError(f"cannot create --out {args.out} ({exc.strerror})") from None
    totals = {"unpaired": sum(s.pairing.unpaired_scans + s.pairing.unpaired_commands
                              for s in stats),
              "duplicates": sum(s.pairing.duplicate_scans + s.pairing.duplicate_commands
                                for s in stats),
              "late": sum(s.pairing.late for s in stats),
              "invalid": sum(s.pairing.invalid for s in stats)}
    truncated = sum(s.truncated for s in stats)
    pairing = ", ".join(f"{k} {v}" for k, v in totals.items())
    for model in sorted(set(args.model or MEMORY_MODELS)):
        pfa = PFA(model=model, concatenate=args.concatenate, label=args.label).fit(traces)
        path = args.out / f"{args.label}.model{model}.json"
        try:
            pfa.save(path)
        except OSError as exc:
            raise LfoError(f"cannot write {path} ({exc.strerror})") from None
        print(f"{path}: model {model}, {args.label}, {steps} steps from {len(traces)} bag(s) "
              f"({pfa.n_observations_} states counted); pairing: {pairing}"
              + (f"; {truncated} bag(s) cut short" if truncated else "")
              + f"; read in {elapsed:.2f} s")
    context = ContextModel(label=args.label).fit(traces)
    path = args.out / f"{args.label}.context.json"
    try:
        context.save(path)
    except OSError as exc:
        raise LfoError(f"cannot write {path} ({exc.strerror})") from None
    print(f"{path}: context model ({' < '.join(context.contexts)}), {args.label}, {steps} "
          f"steps from {len(traces)} bag(s)")
    return 0


def entry_point() -> None:
    sys.exit(run_tool(main))


if __name__ == "__main__":
    entry_point()
