"""Score diff-drive context-model settings on validation worlds, or re-run the selection rule.

Nothing here is used by ``experiment``; it reproduces the validation-only comparison in
docs/diff_drive.md ("Estimator back-off and a larger validation set"). Worlds come from a
pair of seed streams (world/robot), checked disjoint from the training worlds and the first
1000 test worlds: 23/24 the experiment's validation (``--worlds 96`` as
``--validation-maps 96`` would draw), 25/26 the extra check, 27/28 a fresh check.

    PYTHONPATH=src/roomba_sim:src/lfo_recognizer .venv/bin/python \\
        tools/diff_drive_validation_check.py --streams 27/28 --worlds 48 \\
        --score "y1,d3,long_prev2_run,x1:strength=8,adapt=0.3,population=0.3" \\
        --score "y1,run_long,d1,long_prev2_run:strength=2,adapt=3,population=1,discount=0.5"
    # the rule (context_select.select, DIFF_DRIVE_GRID, optionally with discounts) on them:
    ... tools/diff_drive_validation_check.py --streams 23/24 --worlds 96 --select \\
        --discounts 0,0.25,0.5
    # another alphabet (a spec file; training and validation runs are simulated with it):
    ... tools/diff_drive_validation_check.py --alphabet tools/diff_drive_front_055.yaml \\
        --score "y1,d3,long_prev2_run,x1:strength=8,adapt=0.3,population=0.3"
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from lfo_recognizer import diff_drive as dd
from lfo_recognizer.alphabets import AlphabetError, load_alphabet
from lfo_recognizer.context import (
    DIFF_DRIVE_FEATURES,
    context_risks,
    parse_context_params,
    parse_contexts,
)
from lfo_recognizer.context_select import fit_models, loss_of, select
from lfo_recognizer.recognition import DEFAULT_SEED, derive_seeds
from roomba_sim import diff_strategies as ds
from roomba_sim.diff_drive import random_world


def validation_set(n: int, world_stream: int, agent_stream: int, alphabet):
    """Every strategy on ``n`` worlds of the given streams (strategy-major, as experiment)."""
    seeds = derive_seeds(DEFAULT_SEED, n, world_stream)
    if set(seeds) & (set(dd.test_world_seeds(DEFAULT_SEED, 1000)) | set(dd.TRAINING_SEEDS)):
        raise SystemExit("these streams overlap the test or training worlds")
    worlds = [random_world(w) for w in seeds]
    names = [s for s in ds.STRATEGY_NAMES for _ in worlds]
    runs = dd._runs([w for _ in ds.STRATEGY_NAMES for w in worlds], names, dd.DEFAULT_STEPS,
                    derive_seeds(DEFAULT_SEED, 6 * n, agent_stream), alphabet)
    return dd.traces_by_strategy(runs, alphabet)


def score(train, validation, contexts, params) -> str:
    """Log-loss, errors, per-strategy accuracy and RND_ZIGZAG's confusions of one setting."""
    names = list(ds.STRATEGY_NAMES)
    n = len(validation[names[0]])
    traces = [t for s in names for t in validation[s]]
    log_lik = -context_risks(fit_models(train, contexts, **params), traces) * \
        np.array([len(t) for t in traces])
    errors, loss = loss_of(log_lik, np.repeat(np.arange(6), n))
    won = log_lik.argmax(axis=0).reshape(6, n)
    rz = names.index("RND_ZIGZAG")
    misses = {names[j]: int((won[rz] == j).sum()) for j in range(6) if j != rz
              and (won[rz] == j).any()}
    return (f"log-loss {loss:.4f}, {errors} of {6 * n} wrong; " + ", ".join(
        f"{s} {(won[i] == i).mean():.2f}" for i, s in enumerate(names))
        + f"; RND_ZIGZAG named {misses}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", type=int, default=48)
    parser.add_argument("--streams", default="23/24", help="world/robot seed streams")
    parser.add_argument("--score", action="append", default=[], metavar="CONTEXTS:PARAMS")
    parser.add_argument("--select", action="store_true",
                        help="run the selection rule on these worlds")
    parser.add_argument("--discounts", default="", help="discounts added to the grid")
    parser.add_argument("--alphabet", default="diff_drive",
                        help="preset name or YAML/JSON spec file (default diff_drive)")
    args = parser.parse_args()
    try:
        alphabet = load_alphabet(args.alphabet)
    except AlphabetError as exc:
        parser.error(str(exc))
    world_stream, agent_stream = (int(s) for s in args.streams.split("/"))
    train = dd.traces_by_strategy(dd.training_runs(dd.DEFAULT_STEPS, DEFAULT_SEED, alphabet),
                                  alphabet)
    validation = validation_set(args.worlds, world_stream, agent_stream, alphabet)
    for spec in args.score:
        contexts, _, params = spec.partition(":")
        print(f"{spec} on {args.worlds} worlds, streams {args.streams}: "
              + score(train, validation, parse_contexts(contexts),
                      parse_context_params(params)), flush=True)
    if args.select:
        grid = dict(dd.DIFF_DRIVE_GRID)
        if args.discounts:
            grid["discount"] = tuple(float(d) for d in args.discounts.split(","))
        chosen = select(train, validation, candidates=DIFF_DRIVE_FEATURES, grid=grid)
        print(json.dumps({k: v for k, v in chosen.as_dict().items() if k != "trail"}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
