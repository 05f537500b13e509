#!/usr/bin/env python3
"""The steps-to-decision bound on the diff-drive worlds: the fixed start against random ones.

``identifiable_steps`` (lfo_recognizer.diff_drive) is, per trace, the first step at which a
strategy's symbols differ from every other strategy's run in the same world: no recogniser
can decide for the right reason before it. Every world starts the robot at (1, 19) facing
east, along the room's long side, so the lane-driving strategies drive the same straight
line until the first obstacle, and the bound's median over the test worlds is 429 steps
against issue 9's target of 300. This tool measures the bound for a changed protocol, on
validation worlds (streams 23/24, disjoint from the test worlds):
each world gets a random start pose (seeded; at least 1 m from every wall and obstacle; a
uniform heading), and all six strategies start there. Nothing else changes. The poses and
training runs are ``experiment --world diff_drive --starts random``'s
(``lfo_recognizer.diff_drive``, ``starts="random"``).

    PYTHONPATH=src/roomba_sim:src/lfo_recognizer .venv/bin/python \\
        tools/diff_drive_start_bound.py --worlds 48 --recognise

``--recognise`` also runs the committed context model (its contexts and hyper-parameters)
on both sets, trained on the usual fixed-start training runs (so the random starts are new
to it as well), or with ``--train-random`` on the training worlds with random starts;
``--select`` then re-runs the selection rule on the random-start worlds, and ``--misses``
lists the committed model's misses there.
"""

from __future__ import annotations

import argparse

import numpy as np

from lfo_recognizer import diff_drive as dd
from lfo_recognizer.alphabets import load_alphabet
from lfo_recognizer.recognition import DEFAULT_SEED
from roomba_sim import diff_strategies as ds

ALPHABET = load_alphabet("diff_drive")


def recognition(train, runs, n_worlds: int, contexts=dd.DIFF_DRIVE_CONTEXTS,
                params=dd.DIFF_DRIVE_CONTEXT_PARAMS) -> str:
    """A context model (by default the committed one) trained on ``train``, on ``runs``."""
    result = dd.evaluate_context(train, runs, n_worlds, ALPHABET, contexts=tuple(contexts),
                                 params=dict(params))
    rates = ", ".join(f"{s} {r:.2f}" for s, r in zip(ds.STRATEGY_NAMES,
                                                     np.diag(result.confusion)))
    per = ", ".join(f"{s} {np.median(b):g}" for s, b in zip(ds.STRATEGY_NAMES,
                                                            result.decision_steps))
    return (f"context model: {rates}; steps to decision median "
            f"{np.median(result.decision_steps):g} ({per})")


def misses(train, runs, n_worlds: int) -> list[str]:
    """The committed context model's misrecognised traces: the name it gave, its margin over
    the true model (nats over the whole trace), and how confined the run was (distinct 1 m
    cells the robot visited in steps 1000 on, and its collisions)."""
    from lfo_recognizer.context_select import fit_models, log_likelihoods

    names = ds.STRATEGY_NAMES
    models = fit_models(train, dd.DIFF_DRIVE_CONTEXTS, **dd.DIFF_DRIVE_CONTEXT_PARAMS)
    by_strategy = dd.traces_by_strategy(runs, ALPHABET)
    log_lik = log_likelihoods(models, [t for s in names for t in by_strategy[s]]).T  # (n, M)
    truth = np.repeat(np.arange(len(names)), n_worlds)
    named = log_lik.argmax(axis=1)
    cells = np.array([len({(int(x), int(y)) for x, y in pose[1000:, :2]})
                      for pose in runs.poses])
    wrong = np.flatnonzero(named != truth)
    confined = int((cells[wrong] < 10).sum())
    out = [f"{len(wrong)} misses, {confined} of them in runs confined to < 10 cells "
           f"({int((cells < 10).sum())} such runs of {len(cells)})"]
    out += [f"{names[truth[j]]} in world {j % n_worlds} named {names[named[j]]}: margin "
            f"{log_lik[j, named[j]] - log_lik[j, truth[j]]:.1f} nats, {cells[j]} cells, "
            f"{runs.collisions[j]} collisions" for j in wrong]
    return out


def summary(bound: np.ndarray, steps: int) -> str:
    per = ", ".join(f"{s} {np.median(b):g}" for s, b in zip(ds.STRATEGY_NAMES, bound))
    return (f"median {np.median(bound):g} steps, {np.mean(bound <= 300):.0%} of the traces "
            f"identifiable by step 300, {np.mean(bound > steps):.0%} never; per strategy: {per}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                     epilog="example: tools/diff_drive_start_bound.py "
                                            "--worlds 48")
    parser.add_argument("--worlds", type=int, default=48, help="validation worlds (23/24)")
    parser.add_argument("--steps", type=int, default=dd.DEFAULT_STEPS)
    parser.add_argument("--recognise", action="store_true",
                        help="also run the committed context model (trained on the fixed-"
                             "start training runs) on both sets")
    parser.add_argument("--train-random", action="store_true",
                        help="with --recognise: train on the six training worlds with "
                             "random starts too (one per world and strategy)")
    parser.add_argument("--train-starts", type=int, default=1, metavar="K",
                        help="with --train-random: K random starts per training world and "
                             "strategy (K x 6 training runs a strategy; default 1)")
    parser.add_argument("--misses", action="store_true",
                        help="with --recognise: list the committed model's misrecognised "
                             "random-start traces, with how confined each run was")
    parser.add_argument("--select", action="store_true",
                        help="with --recognise: also re-run the selection rule on the "
                             "random-start worlds and score its choice on them (optimistic: "
                             "the worlds it chose on)")
    args = parser.parse_args()
    if args.worlds < 1 or args.steps < 1 or args.train_starts < 1:
        parser.error("--worlds, --steps and --train-starts must be at least 1")
    if (args.train_random or args.select or args.misses) and not args.recognise:
        parser.error("--train-random, --misses and --select need --recognise")
    if args.train_starts != 1 and not args.train_random:
        parser.error("--train-starts needs --train-random")
    train = None
    if args.recognise:
        starts = "random" if args.train_random else "fixed"
        train = dd.traces_by_strategy(dd.training_runs(
            dd.DEFAULT_STEPS, DEFAULT_SEED, ALPHABET, starts, args.train_starts), ALPHABET)
    for label, starts in (("fixed start (1, 19, east)", "fixed"), ("random starts (1 m clear)",
                                                                     "random")):
        runs = dd.validation_runs(args.worlds, args.steps, DEFAULT_SEED, ALPHABET, starts)[0]
        bound = dd.identifiable_steps(runs.percepts, runs.actions, len(ds.STRATEGY_NAMES))
        print(f"{label}, {args.worlds} validation worlds, {args.steps} steps: bound "
              + summary(bound, args.steps), flush=True)
        if train is not None:
            print(f"  {recognition(train, runs, args.worlds)}", flush=True)
        if train is not None and args.misses and starts == "random":
            for line in misses(train, runs, args.worlds):
                print(f"  {line}", flush=True)
        if train is not None and args.select and starts == "random":
            from lfo_recognizer.context import DIFF_DRIVE_FEATURES
            from lfo_recognizer.context_select import select

            chosen = select(train, dd.traces_by_strategy(runs, ALPHABET),
                            candidates=DIFF_DRIVE_FEATURES, grid=dd.DIFF_DRIVE_GRID)
            print(f"  selection re-run on these worlds: contexts {', '.join(chosen.contexts)}, "
                  f"{chosen.params}, log-loss {chosen.log_loss:.4f}, {chosen.errors} of "
                  f"{6 * args.worlds} wrong", flush=True)
            print(f"  {recognition(train, runs, args.worlds, chosen.contexts, chosen.params)}",
                  flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
