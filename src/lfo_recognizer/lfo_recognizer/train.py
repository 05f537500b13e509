"""Train behaviour PFAs (memory models 1-3) offline from rosbag2 MCAP bags.

``ros2 run lfo_recognizer train BAG_OR_DIR... --label NAME --out DIR`` reads every bag given
(bag directories, lone .mcap files, or directories holding several bag directories), extracts
one (x, y) trace per bag with the same pairing and discretising code the live nodes use
(:mod:`lfo_recognizer.bags` -> :mod:`lfo_recognizer.observations`), fits one PFA per memory
model and writes ``DIR/NAME.model{N}.json``, and the adaptive context model
``DIR/NAME.context.json``: with the grid alphabet a chain mixture (:mod:`lfo_recognizer.mixture`,
the Bayesian average over the candidate chains, with the hyper-parameters ``experiment``
selected), with ``--contexts`` or the diff_drive alphabet one chain
(:mod:`lfo_recognizer.context`). Bags from other robots work as long as they hold a
sensor_msgs/LaserScan topic and a geometry_msgs/Twist or TwistStamped topic (``--scan-topic``,
``--cmd-topic``; relative names also match a namespaced topic such as /robot1/scan). The
alphabet (``--alphabet``: ``grid``, ``diff_drive`` or a YAML/JSON file, see
:mod:`lfo_recognizer.alphabets`) decides the symbols and is written into every model file.

Counting is a map over bags and an exact sum (:mod:`lfo_recognizer.distributed`): ``--workers N``
reads the bags on N local Dask worker processes, ``--scheduler tcp://HOST:PORT`` on a running
Dask cluster (docs/fleet.md); the models are bit-identical to the serial run.
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from collections.abc import Sequence

from tqdm import tqdm

from lfo_recognizer import cli
from lfo_recognizer.alphabets import load_alphabet
from lfo_recognizer.bags import BagError
from lfo_recognizer.cli import output_dir, run_tool
from lfo_recognizer.context import (
    DEFAULT_ADAPT,
    DEFAULT_CONTEXTS,
    DEFAULT_POPULATION,
    DEFAULT_STRENGTH,
    parse_context_params,
    parse_contexts,
)
from lfo_recognizer.diff_drive import DIFF_DRIVE_CONTEXT_PARAMS, DIFF_DRIVE_CONTEXTS
from lfo_recognizer.distributed import (
    BagSettings,
    ContextFamily,
    MixtureFamily,
    PFAFamily,
    train_counts,
)
from lfo_recognizer.mixture import DEFAULT_CHAINS, parse_chains
from lfo_recognizer.traces import MEMORY_MODELS
from roomba_sim.errors import LfoError

EXAMPLE = """examples:
  ros2 run lfo_recognizer train bags/RND_WALK_* --label RND_WALK --out models/
  ros2 run lfo_recognizer train my_robot_bag/ --label patrol --out models/ --model 2 \\
      --scan-topic /robot1/scan --cmd-topic /robot1/cmd_vel --obstacle-range 0.5
  ros2 run lfo_recognizer train bags/diff_drive/WALK_* --label WALK --out dd_models/ \\
      --alphabet diff_drive
  ros2 run lfo_recognizer train /shared/fleet_bags/ --label patrol --out models/ --workers 2
  ros2 run lfo_recognizer train /shared/fleet_bags/ --label patrol --out models/ \\
      --scheduler tcp://10.0.0.5:8786"""


def build_parser() -> argparse.ArgumentParser:
    parser = cli.ArgumentParser(
        prog="train", description=__doc__.split("\n")[0], epilog=EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("bags", nargs="+", metavar="BAG_OR_DIR",
                        help="bag directories, .mcap files or directories of bags")
    parser.add_argument("--label", required=True,
                        help="behaviour name stored in the models and used in file names")
    parser.add_argument("--out", required=True, type=output_dir, metavar="DIR",
                        help="directory for NAME.model{N}.json (created if missing)")
    parser.add_argument("--model", type=int, choices=MEMORY_MODELS, action="append",
                        help="memory model to fit (repeatable; default: 1, 2 and 3)")
    cli.add_bag_arguments(parser)
    parser.add_argument("--contexts", type=_checked(parse_contexts), default=None,
                        metavar="F1,F2,..",
                        help="context model features, coarse to fine (default: the selection "
                             "made for the alphabet: with --alphabet diff_drive "
                             f"{','.join(DIFF_DRIVE_CONTEXTS)}, by 'experiment --world "
                             f"diff_drive --context'; otherwise {','.join(DEFAULT_CONTEXTS)}, "
                             "the grid's)")
    parser.add_argument("--chains", type=_checked(parse_chains), default=None,
                        metavar="F1,F2;F1,F2,..",
                        help="write the context model as a chain mixture over these chains "
                             "(';' between chains; default with the grid alphabet: the "
                             f"{len(DEFAULT_CHAINS)} chains of lfo_recognizer.mixture, the "
                             "recogniser's default; a single chain with --contexts or the "
                             "diff_drive alphabet)")
    parser.add_argument("--context-params", type=_checked(parse_context_params), default={},
                        metavar="strength=S,adapt=A,population=P",
                        help="context model hyper-parameters (any subset; default: the "
                             "alphabet's selection, as --contexts: with diff_drive "
                             + ",".join(f"{k}={v:g}" for k, v in DIFF_DRIVE_CONTEXT_PARAMS.items())
                             + f", otherwise strength={DEFAULT_STRENGTH:g},"
                             f"adapt={DEFAULT_ADAPT:g},population={DEFAULT_POPULATION:g}; "
                             "discount=D, default 0: off)")
    parser.add_argument("--concatenate", action="store_true",
                        help="merge the bags' traces into one before counting (paper §3.3)")
    add_cluster_arguments(parser)
    parser.add_argument("--quiet", action="store_true", help="no per-bag lines, no progress bar")
    return parser


def context_defaults(alphabet, contexts: tuple[str, ...] | None, params: dict
                     ) -> tuple[tuple[str, ...], dict]:
    """The context model's features and hyper-parameters: those given, the rest from the
    selection made for the alphabet (the ``diff_drive`` preset's by the diff-drive experiment,
    any other alphabet's the grid's, which are the estimator's defaults)."""
    if alphabet.to_dict() == load_alphabet("diff_drive").to_dict():
        return (contexts or DIFF_DRIVE_CONTEXTS), {**DIFF_DRIVE_CONTEXT_PARAMS, **params}
    return (contexts or DEFAULT_CONTEXTS), dict(params)


def mixture_chains(alphabet, contexts: tuple[str, ...] | None,
                   chains: tuple[tuple[str, ...], ...] | None
                   ) -> tuple[tuple[str, ...], ...] | None:
    """The chains of the context model's mixture, or None for a single-chain model: those
    given; by default the mixture's candidates (:data:`lfo_recognizer.mixture.DEFAULT_CHAINS`,
    measured on the grid) unless --contexts names one chain or the alphabet is diff_drive
    (whose experiment selected one chain; the mixture is not measured there)."""
    if chains is not None:
        if contexts is not None:
            raise LfoError("--contexts (one chain) and --chains (a mixture): give one")
        return chains
    if contexts is not None or alphabet.to_dict() == load_alphabet("diff_drive").to_dict():
        return None
    return DEFAULT_CHAINS


def _checked(parse):
    """An argparse type from a parser that raises LfoError (its one line becomes the usage
    error)."""
    def convert(text: str):
        try:
            return parse(text)
        except LfoError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    convert.__name__ = parse.__name__
    return convert


def add_cluster_arguments(parser: argparse.ArgumentParser) -> None:
    """--workers / --scheduler / --skip-bad (shared with ``lfo_cloner fit``)."""
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, metavar="N",
                       help="read the bags on a local Dask cluster of N worker processes")
    where.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                       help="read the bags on a running Dask cluster (workers must see the "
                            "bag paths)")
    parser.add_argument("--skip-bad", action="store_true",
                        help="leave out bags that cannot be read (each is reported) instead "
                             "of failing")


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if not re.fullmatch(r"[A-Za-z0-9_.-]+", args.label):
        raise LfoError(f"--label {args.label!r}: use letters, digits, '_', '-' or '.' only "
                       f"(it becomes a file name)")
    alphabet = load_alphabet(args.alphabet, args.obstacle_range)
    if args.workers is not None and args.workers < 1:
        raise LfoError(f"--workers {args.workers}: give at least 1")
    started = time.perf_counter()

    def report(line: str) -> None:
        if not args.quiet:
            tqdm.write(f"  {line}", file=sys.stderr)

    pfa_families = [PFAFamily(model, args.label, args.concatenate, alphabet)
                    for model in sorted(set(args.model or MEMORY_MODELS))]
    contexts, context_params = context_defaults(alphabet, args.contexts, args.context_params)
    chains = mixture_chains(alphabet, args.contexts, args.chains)
    context_family = (ContextFamily(args.label, alphabet, contexts, **context_params)
                      if chains is None else
                      MixtureFamily(args.label, alphabet, chains, **context_params))
    result = train_counts(args.bags, [*pfa_families, context_family],
                          BagSettings(args.scan_topic, args.cmd_topic, args.obstacle_range,
                                      alphabet),
                          workers=args.workers, scheduler=args.scheduler,
                          skip_bad=args.skip_bad, progress=not args.quiet,
                          on_bag=lambda st: report(st.summary()),
                          on_failure=lambda f: tqdm.write(f"  skipped {f.line()}",
                                                          file=sys.stderr))
    elapsed = time.perf_counter() - started
    steps = result.steps
    if steps == 0:
        raise BagError(f"no paired steps in {result.bags} bag(s); check --scan-topic and "
                       f"--cmd-topic (and that commands answer scans)")
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise LfoError(f"cannot create --out {args.out} ({exc.strerror})") from None
    p = result.pairing
    totals = {"unpaired": p.unpaired_scans + p.unpaired_commands,
              "duplicates": p.duplicate_scans + p.duplicate_commands,
              "late": p.late, "invalid": p.invalid}
    truncated = result.truncated
    pairing = ", ".join(f"{k} {v}" for k, v in totals.items())
    for family in pfa_families:
        pfa = result.models[family.suffix]
        path = save(pfa, args.out / f"{args.label}.{family.suffix}.json")
        print(f"{path}: model {family.model}, {args.label}, alphabet {alphabet.name}, {steps} "
              f"steps from {result.bags} bag(s) "
              f"({pfa.n_observations_} states counted); pairing: {pairing}"
              + (f"; {truncated} bag(s) cut short" if truncated else "")
              + (f"; {len(result.skipped)} bad bag(s) skipped" if result.skipped else "")
              + f"; read in {elapsed:.2f} s")
    context = result.models["context"]
    path = save(context, args.out / f"{args.label}.context.json")
    shape = (" < ".join(context.contexts) if chains is None else
             f"a mixture of {len(chains)} chains")
    print(f"{path}: context model ({shape}; strength "
          f"{context.strength:g}, adapt {context.adapt:g}, population {context.population:g}), "
          f"{args.label}, alphabet "
          f"{alphabet.name}, {steps} steps from {result.bags} bag(s)")
    return 0


def save(model, path):
    """``model.save(path)``, an unwritable path as one line; returns the path."""
    try:
        return model.save(path)
    except OSError as exc:
        raise LfoError(f"cannot write {path} ({exc.strerror})") from None


def entry_point() -> None:
    sys.exit(run_tool(main))


if __name__ == "__main__":
    entry_point()
