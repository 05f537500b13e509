"""Train a run n-gram classifier of behaviours offline from rosbag2 MCAP bags.

``ros2 run lfo_recognizer train_classifier --behaviour NAME BAG... [--behaviour NAME BAG...]
--out FILE`` reads each behaviour's bags (bag directories, lone .mcap files, or directories
of bags) with the same pairing and discretising code as ``train`` and the live nodes
(:func:`lfo_recognizer.bags.read_traces`), one trace per bag, and fits one
:class:`lfo_recognizer.run_grams.RunGramClassifier` over all of them: logistic regression on
n-grams of the action runs, which tells apart behaviours that differ only in a few decisions
(docs/diff_drive.md, "A discriminative classifier"). One file holds every behaviour;
``recognize -p method:=run_grams -p models:=FILE`` uses it live. The alphabet is written into
the file, as ``train`` does.
"""

from __future__ import annotations

import re
import sys
import time
from collections.abc import Sequence

from lfo_recognizer import cli
from lfo_recognizer.alphabets import load_alphabet
from lfo_recognizer.bags import BagError, read_traces
from lfo_recognizer.cli import output_file, positive_float, run_tool
from lfo_recognizer.diff_drive import RUN_GRAM_PARAMS
from lfo_recognizer.run_grams import RunGramClassifier
from lfo_recognizer.train import save
from roomba_sim.errors import LfoError

EXAMPLE = """example (the diff-drive bags, two behaviours):
  ros2 run lfo_recognizer train_classifier --alphabet diff_drive \\
      --behaviour ZIGZAG bags/diff_drive/ZIGZAG_* \\
      --behaviour RND_ZIGZAG bags/diff_drive/RND_ZIGZAG_* --out dd_models/zigzags.run_grams.json"""


def build_parser():
    parser = cli.ArgumentParser(prog="train_classifier", description=__doc__.split("\n")[0],
                                epilog=EXAMPLE)
    parser.add_argument("--behaviour", nargs="+", action="append", required=True,
                        metavar=("NAME", "BAG_OR_DIR"),
                        help="a behaviour's name, then its bags (repeat for every behaviour; "
                             "at least two)")
    parser.add_argument("--out", required=True, type=output_file([".json"]), metavar="FILE",
                        help="the model file to write (NAME.run_grams.json: recognize finds "
                             "it in a directory)")
    cli.add_bag_arguments(parser)
    parser.add_argument("--n-max", type=int, default=RUN_GRAM_PARAMS["n_max"],
                        help="longest n-gram of runs (default: the diff-drive validation's "
                             f"choice, {RUN_GRAM_PARAMS['n_max']})")
    parser.add_argument("--C", type=positive_float, default=RUN_GRAM_PARAMS["C"],
                        help="inverse L2 strength of the logistic regression (default: "
                             f"{RUN_GRAM_PARAMS['C']:g})")
    parser.add_argument("--run-cap", type=int, default=RUN_GRAM_PARAMS["run_cap"],
                        help="longest exact run length; longer runs share one token "
                             f"(default: {RUN_GRAM_PARAMS['run_cap']})")
    parser.add_argument("--quiet", action="store_true", help="no per-behaviour lines")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    groups = {}
    for name, *bags in args.behaviour:
        if not re.fullmatch(r"[A-Za-z0-9_.-]+", name):
            raise LfoError(f"--behaviour {name!r}: a name of letters, digits, '_', '-' or '.' "
                           f"comes first, then its bags")
        if not bags:
            raise LfoError(f"--behaviour {name}: give its bags after the name")
        if name in groups:
            raise LfoError(f"--behaviour {name} is given twice; list all its bags once")
        groups[name] = bags
    if len(groups) < 2:
        raise LfoError("a classifier needs at least two behaviours (repeat --behaviour)")
    for flag, value in (("--n-max", args.n_max), ("--run-cap", args.run_cap)):
        if value < 1:
            raise LfoError(f"{flag} {value}: give at least 1")
    alphabet = load_alphabet(args.alphabet, args.obstacle_range)
    started = time.perf_counter()
    traces, labels = [], []
    for name, bags in groups.items():
        read, _ = read_traces(bags, args.scan_topic, args.cmd_topic, args.obstacle_range,
                              alphabet)
        read = [t for t in read if len(t)]
        if not read:
            raise BagError(f"--behaviour {name}: no paired steps in its bags; check "
                           f"--scan-topic and --cmd-topic")
        if not args.quiet:
            print(f"  {name}: {len(read)} bag(s), {sum(len(t) for t in read)} steps",
                  file=sys.stderr)
        traces += read
        labels += [name] * len(read)
    model = RunGramClassifier(n_max=args.n_max, C=args.C, run_cap=args.run_cap).fit(
        traces, labels, alphabet)
    try:
        args.out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise LfoError(f"cannot create {args.out.parent} ({exc.strerror})") from None
    path = save(model, args.out)
    print(f"{path}: run n-gram classifier of {', '.join(model.classes_)} (n <= {args.n_max}, "
          f"C {args.C:g}, runs capped at {args.run_cap}, {len(model.vocabulary_)} n-grams), "
          f"alphabet {alphabet.name}, "
          f"{len(traces)} bags, {time.perf_counter() - started:.1f} s")
    return 0


def entry_point() -> None:
    sys.exit(run_tool(main))


if __name__ == "__main__":
    entry_point()
