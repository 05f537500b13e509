"""The behaviour recognition experiment of §3.4: Tables 2 and 3 for memory models 1–3,
and the adaptive context model beside them.

Example::

    ros2 run lfo_recognizer experiment --json out.json --plots plots/
    ros2 run lfo_recognizer experiment --obstacles 60 --obstacle-size 3   # another map family
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from tqdm import tqdm

from lfo_recognizer import cli
from lfo_recognizer.cli import markdown_table, natural, run_tool, write_json
from lfo_recognizer.context_experiment import (
    DEFAULT_REFINE_MAPS,
    DEFAULT_VALIDATION_MAPS,
    ContextResult,
    context_json,
    format_context,
    plot_decisions,
    run_context,
    stages,
)
from lfo_recognizer.paper_tables import TABLE2_MEAN_RISK, TABLE3_CONFUSION
from lfo_recognizer.pfa import PFA
from lfo_recognizer.recognition import (
    DEFAULT_SEED,
    DEFAULT_STEPS,
    DEFAULT_TEST_MAPS,
    RecognitionTables,
    recognition_tables,
    test_maps,
    test_traces,
    training_traces,
)
from roomba_sim.errors import LfoError
from roomba_sim.strategies import STRATEGY_NAMES
from roomba_sim.world import DEFAULT_OBSTACLES


def run_experiment(models: Sequence[int] = (1, 2, 3), seed: int = DEFAULT_SEED,
                   n_maps: int = DEFAULT_TEST_MAPS, steps: int = DEFAULT_STEPS,
                   obstacles: int = DEFAULT_OBSTACLES, concatenate: bool = False,
                   progress: bool = False, score: str = "joint", obstacle_size: int = 1
                   ) -> dict[int, RecognitionTables]:
    """Train one PFA per strategy per model, score the random-map test traces."""
    bar = tqdm(total=2 + len(models), desc="recognition", unit="stage", disable=not progress,
               file=sys.stderr)
    train = training_traces(steps, seed)
    bar.update()
    maps = test_maps(seed, n_maps, obstacles, obstacle_size)
    test = test_traces(maps, steps, seed)
    bar.update()
    tables = {}
    for model in models:
        pfas = [PFA(model=model, concatenate=concatenate, label=name).fit(train[name])
                for name in STRATEGY_NAMES]
        tables[model] = recognition_tables(pfas, test, n_maps, score)
        bar.update()
    bar.close()
    return tables


def format_tables(tables: dict[int, RecognitionTables]) -> str:
    """Tables 2 and 3 per model as Markdown, each cell 'ours (paper)', column minima in bold."""
    out = []
    header = ["PFA \\ trace"] + list(STRATEGY_NAMES)
    for model, t in tables.items():
        paper_r = np.array(TABLE2_MEAN_RISK[model])
        best = t.mean_risk.argmin(axis=0)
        rows = [[name] + [("**%.4f**" if best[n] == m else "%.4f") % t.mean_risk[m, n]
                          + f" ({paper_r[m, n]:.4f})" for n in range(len(STRATEGY_NAMES))]
                for m, name in enumerate(STRATEGY_NAMES)]
        out.append(f"### Table 2, Model {model}: mean risk R in bits (ours, paper in brackets)\n")
        out.append(markdown_table(header, rows) + "\n")
        paper_c = np.array(TABLE3_CONFUSION[model])
        rows = [[name] + [f"{t.confusion[m, n]:.2f} ({paper_c[m, n]:.2f})"
                          for n in range(len(STRATEGY_NAMES))]
                for m, name in enumerate(STRATEGY_NAMES)]
        ours, paper = np.trace(t.confusion) / 6, np.trace(paper_c) / 6
        out.append(f"### Table 3, Model {model}: confusion (recognised row, true column; "
                   f"paper in brackets)\n")
        out.append(markdown_table(header, rows))
        out.append(f"\nMean recognition rate: ours {ours:.3f}, paper {paper:.3f}\n")
    return "\n".join(out)


def format_score_comparison(joint: dict[int, RecognitionTables],
                            policy: dict[int, RecognitionTables]) -> str:
    """Per-strategy recognition rates with Eq. 5 (joint) beside the action-only score."""
    header = ["model", "score"] + list(STRATEGY_NAMES) + ["mean"]
    rows = []
    for model in joint:
        paper = np.diag(np.array(TABLE3_CONFUSION[model]))
        for name, values in (("paper, Eq. 5", paper), ("ours, Eq. 5 (joint)",
                             np.diag(joint[model].confusion)),
                             ("ours, policy", np.diag(policy[model].confusion))):
            rows.append([str(model), name] + [f"{v:.2f}" for v in values]
                        + [f"{values.mean():.3f}"])
    return ("### Beyond the paper: recognition rate (diagonal of Table 3) by score\n\n"
            "`policy` scores only the actions, −(1/n) Σ log P(y_t | q_t), leaving out φ's model "
            "of how the percepts evolve, which mostly describes the maps.\n\n"
            + markdown_table(header, rows) + "\n")


def tables_to_json(tables: dict[int, RecognitionTables], config: dict,
                   policy: dict[int, RecognitionTables] | None = None,
                   context: ContextResult | None = None) -> dict:
    def method(name: str, confusion: np.ndarray) -> dict:
        return {"method": name, "labels": list(STRATEGY_NAMES),
                "confusion": confusion.round(6).tolist(),
                "diagonal": np.diag(confusion).round(6).tolist()}

    methods = [method(f"pfa-model{m}-joint", t.confusion) for m, t in tables.items()]
    methods += [method(f"pfa-model{m}-policy", t.confusion) for m, t in (policy or {}).items()]
    if context is not None:
        methods.append(method("context", context.confusion))
        if context.mixture is not None:
            methods.append(method("context-mixture", context.mixture.confusion))
    return {
        "methods": methods,
        **({"context": context_json(context)} if context is not None else {}),
        "experiment": "recognition (Tirnauca et al. 2016, section 3.4)",
        "config": config, "strategies": list(STRATEGY_NAMES),
        "models": {str(m): {"mean_risk": t.mean_risk.round(6).tolist(),
                            "confusion": t.confusion.round(6).tolist(),
                            "paper_mean_risk": TABLE2_MEAN_RISK[m],
                            "paper_confusion": TABLE3_CONFUSION[m],
                            **({"policy_mean_risk": policy[m].mean_risk.round(6).tolist(),
                                "policy_confusion": policy[m].confusion.round(6).tolist()}
                               if policy else {})}
                   for m, t in tables.items()},
    }


def plot_confusions(tables: dict[int, RecognitionTables], directory: Path) -> list[Path]:
    """One PNG per model: our confusion matrix beside the paper's."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for model, t in tables.items():
        fig, axes = plt.subplots(1, 2, figsize=(12, 5.5), constrained_layout=True)
        for ax, matrix, title in ((axes[0], t.confusion, "ours"),
                                  (axes[1], np.array(TABLE3_CONFUSION[model]), "paper")):
            image = ax.imshow(matrix, vmin=0, vmax=1, cmap="viridis")
            ax.set_xticks(range(6), STRATEGY_NAMES, rotation=45, ha="right")
            ax.set_yticks(range(6), STRATEGY_NAMES)
            ax.set_xlabel("true strategy")
            ax.set_ylabel("recognised as")
            ax.set_title(f"Model {model} confusion ({title})")
            for (m, n), value in np.ndenumerate(matrix):
                ax.text(n, m, f"{value:.2f}", ha="center", va="center",
                        color="white" if value < 0.5 else "black", fontsize=8)
        fig.colorbar(image, ax=axes, shrink=0.8).set_label(
            "fraction of the true strategy's test traces (recognised by lowest risk)")
        path = directory / f"confusion_model{model}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def build_parser() -> argparse.ArgumentParser:
    from lfo_recognizer.diff_drive import add_start_arguments

    parser = cli.ArgumentParser(
        prog="experiment", description=__doc__.split("\n")[0],
        epilog="example: ros2 run lfo_recognizer experiment --json out.json --plots plots/; "
               "ros2 run lfo_recognizer experiment --world diff_drive --maps 10",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--models", type=int, nargs="+", default=[1, 2, 3], choices=[1, 2, 3],
                        help="memory models to run")
    parser.add_argument("--seed", type=natural, default=DEFAULT_SEED, help="master random seed")
    parser.add_argument("--world", choices=["grid", "diff_drive"], default="grid",
                        help="grid (the paper's) or diff_drive (continuous, docs/diff_drive.md)")
    parser.add_argument("--context", action="store_true",
                        help="diff_drive: also the context model (lfo_recognizer.context), with "
                             "the grid's defaults and selected on diff-drive validation worlds")
    parser.add_argument("--alphabet", metavar="PRESET|FILE",
                        help="diff_drive: observation alphabet (default: the diff_drive preset)")
    add_start_arguments(parser)
    parser.add_argument("--maps", type=natural, default=DEFAULT_TEST_MAPS,
                        help="random test maps (worlds)")
    parser.add_argument("--first-world", type=natural, default=0, metavar="K",
                        help="diff_drive: the test worlds are K .. K+maps-1 of the test "
                             "streams; --first-world 100 is a second test set, disjoint from "
                             "the default one")
    parser.add_argument("--steps", type=natural, help=f"steps per trace (default {DEFAULT_STEPS}; "
                                                      "diff_drive 3000)")
    parser.add_argument("--obstacles", type=natural,
                        help=f"obstacles per random test map (default {DEFAULT_OBSTACLES}; "
                             f"diff_drive: see docs/diff_drive.md)")
    parser.add_argument("--obstacle-size", type=int, default=1, metavar="K",
                        help="grid: test obstacles are K x K squares")
    parser.add_argument("--validation-maps", type=natural,
                        help="validation maps (default distribution, own seeds) on which the "
                             "context model's contexts and hyper-parameters are chosen "
                             f"(default {DEFAULT_VALIDATION_MAPS}; diff_drive 48 worlds)")
    parser.add_argument("--refine-maps", type=natural, default=DEFAULT_REFINE_MAPS,
                        help="grid: validation maps (a superset of the above) on which each "
                             "behaviour's own strength is refined "
                             f"(default {DEFAULT_REFINE_MAPS})")
    parser.add_argument("--no-ablation", action="store_true",
                        help="skip the context model's ablation table")
    parser.add_argument("--concatenate", action="store_true",
                        help="merge each strategy's six training traces into one (paper §3.3)")
    parser.add_argument("--json", type=Path, metavar="PATH", help="also write the tables here")
    parser.add_argument("--plots", type=Path, metavar="DIR", help="write confusion heatmaps here")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    for flag, value, minimum in (("--maps", args.maps, 1), ("--validation-maps",
                                 args.validation_maps, 1), ("--steps", args.steps, 2),
                                 ("--obstacle-size", args.obstacle_size, 1),
                                 ("--obstacles", args.obstacles, 0)):
        if value is not None and value < minimum:
            raise LfoError(f"{flag} must be at least {minimum}, not {value}")
    if args.world == "diff_drive":
        from lfo_recognizer import diff_drive
        return diff_drive.main(args)
    for flag, given in (("--starts", args.starts != "fixed"),
                        ("--train-starts", getattr(args, "train_starts", None) is not None),
                        ("--alphabet", args.alphabet is not None),
                        ("--context", args.context),
                        ("--first-world", args.first_world != 0)):
        if given:
            raise LfoError(f"{flag} is for --world diff_drive; the grid world has one start, "
                           f"one alphabet and always runs the context model")
    args.steps = DEFAULT_STEPS if args.steps is None else args.steps
    if args.validation_maps is None:
        args.validation_maps = DEFAULT_VALIDATION_MAPS
    args.obstacles = DEFAULT_OBSTACLES if args.obstacles is None else args.obstacles
    started = time.perf_counter()
    tables = run_experiment(args.models, args.seed, args.maps, args.steps, args.obstacles,
                            args.concatenate, progress=not args.quiet,
                            obstacle_size=args.obstacle_size)
    policy = run_experiment(args.models, args.seed, args.maps, args.steps, args.obstacles,
                            args.concatenate, progress=False, score="policy",
                            obstacle_size=args.obstacle_size)
    bar = tqdm(total=stages(not args.no_ablation), desc="context model", unit="fit",
               disable=args.quiet, file=sys.stderr)
    test = test_traces(test_maps(args.seed, args.maps, args.obstacles, args.obstacle_size),
                       args.steps, args.seed)
    context = run_context(training_traces(args.steps, args.seed), test, args.maps, args.seed,
                          args.steps, args.validation_maps, not args.no_ablation, bar,
                          args.refine_maps)
    bar.close()
    elapsed = time.perf_counter() - started
    config = {"seed": args.seed, "maps": args.maps, "steps": args.steps,
              "obstacles": args.obstacles, "obstacle_size": args.obstacle_size,
              "concatenate": args.concatenate,
              "training": "6 training maps x steps per strategy",
              "validation": context.validation}
    print(f"# Behaviour recognition (paper §3.4): seed {args.seed}, {args.maps} random maps, "
          f"{args.steps} steps\n")
    print(format_tables(tables))
    print(format_score_comparison(tables, policy))
    print(format_context(context, tables, policy))
    print(f"_computed in {elapsed:.2f} s_")
    if args.json:
        write_json(args.json, tables_to_json(tables, config, policy, context))
    if args.plots:
        for path in plot_confusions(tables, args.plots) + [plot_decisions(context,
                                                                          args.plots)]:
            print(f"wrote {path}", file=sys.stderr)
    return 0


def entry_point() -> None:
    sys.exit(run_tool(main))


if __name__ == "__main__":
    entry_point()
