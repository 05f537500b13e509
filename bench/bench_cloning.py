"""Bench: table-based vectorised clone rollouts vs calling scikit-learn's ``predict`` per step.

The experiment's rollouts look every action up in each learner's precomputed action table
(:mod:`lfo_cloner.rollout`). The alternative is to ask the fitted estimator at every step.
This bench rolls out DT, KNN and NB clones of all six strategies (Model 3) on the 100 random
test maps with the table policy, then re-runs a sample of the same rollouts (the first
``--sample-maps`` maps of each learner/strategy, for the first ``--predict-steps`` steps)
calling ``estimator_.predict`` once per step per learner/strategy group (batched over that
group's sampled agents), checks that both give the same actions, and prints the time per
agent-step of each and their ratio, from one run. Bar: identical actions and the table at
least 100x faster per agent-step; exit code 1 otherwise.

The per-step ``predict`` path runs under ``threadpool_limits(1)``: scikit-learn's kNN search
(and BLAS) start a thread pool for every call, which for a batch of two rows is pure
overhead, and on a loaded 2-core machine the pool's threads wait for cores (kNN measured 168
ms per call unlimited against 4 ms limited: the 429 s once reported against the 8.48 s in
docs/cloning.md). ``--no-thread-limit`` shows that case.

Run: ``.venv/bin/python bench/bench_cloning.py`` (about 20 s; ``--full``: 1500 predict steps)
"""

from __future__ import annotations

import argparse
import sys
import time
from contextlib import nullcontext
from pathlib import Path

try:
    import lfo_cloner  # noqa: F401
except ImportError:                     # not installed: use the sources next to this script
    _SRC = Path(__file__).resolve().parents[1] / "src"
    sys.path[:0] = [str(_SRC / p) for p in ("roomba_sim", "lfo_recognizer", "lfo_cloner")]

import numpy as np  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

from lfo_cloner.learners import encode_features, make_learner  # noqa: E402
from lfo_cloner.rollout import TablePolicy, first_step_tables  # noqa: E402
from lfo_recognizer.recognition import DEFAULT_SEED, derive_seeds, test_maps, training_traces  # noqa: E402
from lfo_recognizer.traces import state_features  # noqa: E402
from roomba_sim.batch import Policy, simulate  # noqa: E402
from roomba_sim.strategies import STRATEGY_NAMES  # noqa: E402
from roomba_sim.world import N_ACTIONS, N_PERCEPTS  # noqa: E402

MODEL = 3
LEARNERS = ("DT", "KNN", "NB")
STEPS = 1500
#: bar: the table rollout is at least this many times faster per agent-step
MIN_SPEEDUP = 100


class PredictPolicy(Policy):
    """Per step, one ``predict`` call per learner on its agents' Table 1 feature rows."""

    def __init__(self, learners, groups, first_rows):
        self.learners, self.groups, self.first_rows = learners, np.asarray(groups), first_rows
        self.parts = state_features(MODEL)

    def reset(self, n_agents):
        self.previous_ = None

    def act(self, percepts, uniforms):
        if self.previous_ is None:       # first step: the same vote as the table rollout
            actions = self.first_rows[self.groups, percepts].argmax(axis=1)
        else:
            x_prev, y_prev = self.previous_
            q = (x_prev * N_ACTIONS + y_prev) * N_PERCEPTS + percepts
            actions = np.empty_like(percepts)
            for g, learner in enumerate(self.learners):
                members = np.flatnonzero(self.groups == g)
                if members.size:
                    rows = encode_features(self.parts[q[members]], MODEL)
                    actions[members] = learner.estimator_.predict(rows)
        self.previous_ = (percepts, actions)
        return actions


def progress(text: str) -> None:
    print(f"  .. {text}", file=sys.stderr, flush=True)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sample-maps", type=int, default=2,
                        help="maps per learner/strategy for the predict rollout (2)")
    parser.add_argument("--predict-steps", type=int, default=300,
                        help="steps of the predict rollout (300; --full: 1500)")
    parser.add_argument("--full", action="store_true", help="predict rollout of 1500 steps")
    parser.add_argument("--no-thread-limit", action="store_true",
                        help="let scikit-learn/BLAS start their thread pools per call")
    args = parser.parse_args(argv)
    predict_steps = STEPS if args.full else min(args.predict_steps, STEPS)
    progress("training DT, KNN, NB on the six strategies (Model 3)")
    train = training_traces(STEPS, DEFAULT_SEED)
    maps = test_maps(DEFAULT_SEED)
    learners = [make_learner(name, MODEL).fit(train[s]) for name in LEARNERS
                for s in STRATEGY_NAMES]
    tables = np.stack([learner.action_table() for learner in learners])
    n_groups, n_maps = len(learners), len(maps)
    grids = [g for _ in range(n_groups) for g in maps]
    groups = np.repeat(np.arange(n_groups), n_maps)
    seeds = derive_seeds(DEFAULT_SEED, len(grids), stream=3)

    progress(f"table rollout: {len(grids)} agents x {STEPS} steps")
    started = time.perf_counter()
    full = simulate(grids, TablePolicy(tables, MODEL, groups), STEPS, seeds)
    table_time = time.perf_counter() - started

    sample = np.concatenate([np.arange(g * n_maps, g * n_maps + args.sample_maps)
                             for g in range(n_groups)])
    policy = PredictPolicy(learners, groups[sample], first_step_tables(tables, MODEL))
    progress(f"predict rollout: {len(sample)} agents x {predict_steps} steps, {n_groups} "
             f"predict calls per step" + ("" if args.no_thread_limit else ", 1 thread"))
    limit = nullcontext() if args.no_thread_limit else threadpool_limits(1)
    started = time.perf_counter()
    with limit:
        slow = simulate([grids[i] for i in sample], policy, predict_steps,
                        [seeds[i] for i in sample])
    predict_time = time.perf_counter() - started

    # the same seeds give the same uniforms, so the first steps are the full run's prefix
    same = np.array_equal(slow.actions, full.actions[sample, :predict_steps])
    per_table = table_time / (len(grids) * STEPS)
    per_predict = predict_time / (len(sample) * predict_steps)
    print(f"Model {MODEL}, learners {', '.join(LEARNERS)} x {len(STRATEGY_NAMES)} strategies, "
          f"{STEPS} steps")
    print(f"table rollout:   {len(grids):5d} agents x {STEPS} steps in {table_time:7.3f} s = "
          f"{per_table * 1e6:8.3f} us per agent-step")
    print(f"predict rollout: {len(sample):5d} agents x {predict_steps} steps in "
          f"{predict_time:7.3f} s = {per_predict * 1e6:8.3f} us per agent-step "
          f"({n_groups} predict calls per step"
          + (", thread pools unlimited)" if args.no_thread_limit else ", 1 thread)"))
    print(f"identical actions on the sample: {same}")
    speedup = per_predict / per_table
    print(f"speed-up per agent-step (predict / table): {speedup:.0f}x (bar: {MIN_SPEEDUP}x)")
    if not same:
        print("FAIL: table and predict rollouts disagree", file=sys.stderr)
        return 1
    if speedup < MIN_SPEEDUP:
        print(f"FAIL: speed-up {speedup:.0f}x is below {MIN_SPEEDUP}x", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
