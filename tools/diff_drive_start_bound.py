#!/usr/bin/env python3
"""The steps-to-decision bound on the diff-drive worlds: the fixed start against random ones.

``identifiable_steps`` (lfo_recognizer.diff_drive) is, per trace, the first step at which a
strategy's symbols differ from every other strategy's run in the same world: no recogniser
can decide for the right reason before it. Every world starts the robot at (1, 19) facing
east, along the room's long side, so the lane-driving strategies drive the same straight
line until the first obstacle, and the bound's median over the test worlds is 429 steps
against issue 9's target of 300. This tool measures the bound for a changed protocol, on
validation worlds (streams 23/24, disjoint from the test worlds):
each world gets a random start pose (seeded; at least ``--clearance`` m from every wall and
obstacle; a uniform heading), and all six strategies start there. Nothing else changes, and
nothing here is used by ``experiment``.

    PYTHONPATH=src/roomba_sim:src/lfo_recognizer .venv/bin/python \\
        tools/diff_drive_start_bound.py --worlds 48 --recognise

``--recognise`` also runs the committed context model (its contexts and hyper-parameters)
on both sets, trained on the usual fixed-start training runs (so the random starts are new
to it as well), or with ``--train-random`` on the training worlds with random starts;
``--select`` then re-runs the selection rule on the random-start worlds.
"""

from __future__ import annotations

import argparse
import dataclasses
import math

import numpy as np

from lfo_recognizer import diff_drive as dd
from lfo_recognizer.alphabets import load_alphabet
from lfo_recognizer.recognition import DEFAULT_SEED, derive_seeds
from roomba_sim import diff_strategies as ds
from roomba_sim.diff_drive import ROOM_HEIGHT, ROOM_WIDTH, random_world, rect_distance

#: the randomness streams of the start poses and of the extra training robots (the
#: experiment's use 20-26)
START_STREAM, TRAINING_ROBOT_STREAM = 29, 30


def random_start(world, rng: np.random.Generator, clearance: float) -> tuple[float, float, float]:
    """A pose at least ``clearance`` m from every rectangle of ``world``, uniform heading."""
    for _ in range(10_000):
        x = float(rng.uniform(clearance, ROOM_WIDTH - clearance))
        y = float(rng.uniform(clearance, ROOM_HEIGHT - clearance))
        if rect_distance(world.rects, x, y).min() > clearance:
            return x, y, float(rng.uniform(-math.pi, math.pi))
    raise SystemExit(f"{world.name}: no free pose {clearance} m from every obstacle")


ALPHABET = load_alphabet("diff_drive")


def runs_in(worlds, steps: int):
    """Every strategy in every world (strategy-major, the validation robots' seeds)."""
    names = [s for s in ds.STRATEGY_NAMES for _ in worlds]
    seeds = derive_seeds(DEFAULT_SEED, len(names), dd.VALIDATION_AGENT_STREAM)
    return dd._runs([w for _ in ds.STRATEGY_NAMES for w in worlds], names, steps, seeds,
                    ALPHABET)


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
    parser.add_argument("--clearance", type=float, default=1.0,
                        help="least distance of a random start from any rectangle, m")
    parser.add_argument("--recognise", action="store_true",
                        help="also run the committed context model (trained on the fixed-"
                             "start training runs) on both sets")
    parser.add_argument("--train-random", action="store_true",
                        help="with --recognise: train on the six training worlds with "
                             "random starts too (one per world and strategy)")
    parser.add_argument("--train-starts", type=int, default=1, metavar="K",
                        help="with --train-random: K random starts per training world and "
                             "strategy (K x 6 training runs a strategy; default 1)")
    parser.add_argument("--select", action="store_true",
                        help="with --recognise: also re-run the selection rule on the "
                             "random-start worlds and score its choice on them (optimistic: "
                             "the worlds it chose on)")
    args = parser.parse_args()
    if args.worlds < 1 or args.steps < 1 or args.train_starts < 1 or not args.clearance > 0:
        parser.error("--worlds, --steps and --train-starts must be at least 1, --clearance "
                     "positive")
    if (args.train_random or args.select) and not args.recognise:
        parser.error("--train-random and --select need --recognise")
    if args.train_starts != 1 and not args.train_random:
        parser.error("--train-starts needs --train-random")
    seeds = dd.validation_world_seeds(DEFAULT_SEED, args.worlds)
    fixed = [random_world(s) for s in seeds]
    rng = np.random.default_rng(derive_seeds(DEFAULT_SEED, 1, START_STREAM)[0])
    moved = [dataclasses.replace(w, start=random_start(w, rng, args.clearance)) for w in fixed]
    train = None
    if args.recognise:
        if not args.train_random:
            training = dd.training_runs(dd.DEFAULT_STEPS, DEFAULT_SEED, ALPHABET)
        else:
            rng_train = np.random.default_rng(derive_seeds(DEFAULT_SEED, 2, START_STREAM)[1])
            k = args.train_starts
            worlds = [random_world(w) for _ in ds.STRATEGY_NAMES for w in dd.TRAINING_SEEDS
                      for _ in range(k)]
            worlds = [dataclasses.replace(w, start=random_start(w, rng_train, args.clearance))
                      for w in worlds]
            names = [s for s in ds.STRATEGY_NAMES for _ in range(len(dd.TRAINING_SEEDS) * k)]
            robots = (dd.diff_drive_training_seeds(DEFAULT_SEED) if k == 1 else
                      derive_seeds(DEFAULT_SEED, len(names), TRAINING_ROBOT_STREAM))
            training = dd._runs(worlds, names, dd.DEFAULT_STEPS, robots, ALPHABET)
        train = dd.traces_by_strategy(training, ALPHABET)
    for label, worlds in (("fixed start (1, 19, east)", fixed),
                          (f"random starts ({args.clearance:g} m clear)", moved)):
        runs = runs_in(worlds, args.steps)
        bound = dd.identifiable_steps(runs.percepts, runs.actions, len(ds.STRATEGY_NAMES))
        print(f"{label}, {args.worlds} validation worlds, {args.steps} steps: bound "
              + summary(bound, args.steps), flush=True)
        if train is not None:
            print(f"  {recognition(train, runs, args.worlds)}", flush=True)
        if train is not None and args.select and worlds is moved:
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
