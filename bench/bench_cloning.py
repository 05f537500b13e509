"""Bench: table-based vectorised clone rollouts vs calling scikit-learn's ``predict`` per step.

The experiment's rollouts look every action up in each learner's precomputed action table
(:mod:`lfo_cloner.rollout`). The alternative is to ask the fitted estimator at every step.
This bench rolls out DT, KNN and NB clones of all six strategies (Model 3) on the 100 random
test maps with the table policy, then re-runs a sample of the same rollouts (the first
``SAMPLE_MAPS`` maps of each learner/strategy) calling ``estimator_.predict`` once per step per
learner/strategy group (batched over that group's sampled agents), checks that both give the
same actions, and prints the time per agent-step of each and their ratio, from one run.

Run: ``PYTHONPATH=src/roomba_sim:src/lfo_recognizer:src/lfo_cloner python bench/bench_cloning.py``
"""

from __future__ import annotations

import time

import numpy as np

from lfo_cloner.learners import encode_features, make_learner
from lfo_cloner.rollout import TablePolicy, first_step_tables
from lfo_recognizer.recognition import DEFAULT_SEED, derive_seeds, test_maps, training_traces
from lfo_recognizer.traces import state_features
from roomba_sim.batch import Policy, simulate
from roomba_sim.strategies import STRATEGY_NAMES
from roomba_sim.world import N_ACTIONS, N_PERCEPTS

MODEL = 3
LEARNERS = ("DT", "KNN", "NB")
STEPS = 1500
SAMPLE_MAPS = 2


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


def main() -> None:
    train = training_traces(STEPS, DEFAULT_SEED)
    maps = test_maps(DEFAULT_SEED)
    learners = [make_learner(name, MODEL).fit(train[s]) for name in LEARNERS
                for s in STRATEGY_NAMES]
    tables = np.stack([learner.action_table() for learner in learners])
    n_groups, n_maps = len(learners), len(maps)
    grids = [g for _ in range(n_groups) for g in maps]
    groups = np.repeat(np.arange(n_groups), n_maps)
    seeds = derive_seeds(DEFAULT_SEED, len(grids), stream=3)

    started = time.perf_counter()
    full = simulate(grids, TablePolicy(tables, MODEL, groups), STEPS, seeds)
    table_time = time.perf_counter() - started

    sample = np.concatenate([np.arange(g * n_maps, g * n_maps + SAMPLE_MAPS)
                             for g in range(n_groups)])
    policy = PredictPolicy(learners, groups[sample], first_step_tables(tables, MODEL))
    started = time.perf_counter()
    slow = simulate([grids[i] for i in sample], policy, STEPS, [seeds[i] for i in sample])
    predict_time = time.perf_counter() - started

    same = np.array_equal(slow.actions, full.actions[sample])
    per_table = table_time / (len(grids) * STEPS)
    per_predict = predict_time / (len(sample) * STEPS)
    print(f"Model {MODEL}, learners {', '.join(LEARNERS)} x {len(STRATEGY_NAMES)} strategies, "
          f"{STEPS} steps")
    print(f"table rollout:   {len(grids):5d} agents in {table_time:7.3f} s = "
          f"{per_table * 1e6:8.3f} us per agent-step")
    print(f"predict rollout: {len(sample):5d} agents in {predict_time:7.3f} s = "
          f"{per_predict * 1e6:8.3f} us per agent-step "
          f"({n_groups} predict calls per step)")
    print(f"identical actions on the sample: {same}")
    print(f"speed-up per agent-step (predict / table): {per_predict / per_table:.0f}x")
    if not same:
        raise SystemExit("table and predict rollouts disagree")


if __name__ == "__main__":
    main()
