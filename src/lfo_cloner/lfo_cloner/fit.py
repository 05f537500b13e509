"""``ros2 run lfo_cloner fit``: train a cloning learner from bags and save it as JSON.

Example::

    ros2 run lfo_cloner fit bags/RND_CRASH_* --learner DT --model 3 --out rnd_crash.dt3.json
    ros2 run lfo_cloner clone --ros-args -p model:=rnd_crash.dt3.json
    ros2 run lfo_cloner fit /shared/fleet_bags/ --learner PFA --model 3 --out f.pfa3.json \\
        --scheduler tcp://10.0.0.5:8786

The bags are read as in ``train`` (``--workers N`` or ``--scheduler`` reads them on a Dask
cluster, :mod:`lfo_recognizer.distributed`). The learners other than the PFA need every
(q, y) pair (KNN even their order), so here the bags' traces travel back in bag order, not
count tables; the learner is then fitted as in the serial run, with the same result.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from lfo_cloner.learners import ALL_LEARNER_NAMES, make_learner
from lfo_recognizer import cli
from lfo_recognizer.alphabets import load_alphabet
from lfo_recognizer.cli import add_bag_arguments, any_case, output_file, run_tool
from lfo_recognizer.distributed import BagSettings, read_traces_mapped
from lfo_recognizer.train import add_cluster_arguments
from roomba_sim.errors import LfoError


def build_parser() -> argparse.ArgumentParser:
    parser = cli.ArgumentParser(
        prog="fit", description=__doc__.split("\n")[0],
        epilog="example: fit bags/RND_CRASH_* --learner DT --model 3 --out rnd_crash.dt3.json",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("bags", nargs="+", type=Path, help="bag directories, .mcap files or "
                                                           "directories of bags")
    parser.add_argument("--learner", default="DT", type=any_case(ALL_LEARNER_NAMES),
                        choices=ALL_LEARNER_NAMES, help="cloning learner (any letter case)")
    parser.add_argument("--model", type=int, default=1, choices=[1, 2, 3],
                        help="memory model")
    parser.add_argument("--out", type=output_file([".json"]), required=True,
                        help="learner file to write (.json)")
    add_bag_arguments(parser)
    add_cluster_arguments(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    alphabet = load_alphabet(args.alphabet, args.obstacle_range)
    if args.workers is not None and args.workers < 1:
        raise LfoError(f"--workers {args.workers}: give at least 1")
    traces, _ = read_traces_mapped(
        args.bags, BagSettings(args.scan_topic, args.cmd_topic, args.obstacle_range, alphabet),
        workers=args.workers, scheduler=args.scheduler, skip_bad=args.skip_bad, progress=True,
        on_failure=lambda f: print(f"  skipped {f.line()}", file=sys.stderr))
    steps = sum(len(t) for t in traces)
    if steps < 2:
        raise LfoError(f"the bags hold {steps} paired steps; record a longer session")
    learner = make_learner(args.learner, args.model, alphabet=alphabet).fit(traces)
    try:
        learner.save(args.out)
    except OSError as exc:
        raise LfoError(f"cannot write {args.out} ({exc.strerror}); choose a writable "
                       f"path") from None
    print(f"{args.learner} Model {args.model}: {len(traces)} bags, {steps} steps -> {args.out}")
    return 0


def entry_point() -> None:
    sys.exit(run_tool(main))


if __name__ == "__main__":
    entry_point()
