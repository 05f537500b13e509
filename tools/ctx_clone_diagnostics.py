"""Why the context clone (CTX) with the recognition settings predicts well but rolls out
badly: diagnostics on the *validation* maps (seed streams disjoint from the cloning test
maps). The experiment now chooses CTX's rollout settings on validation maps itself
(``lfo_cloner.experiment.select_rollout_settings``: the percept-first back-off wins).

Per strategy, for the CTX clone with the recognition settings (the context model's
defaults), CTX without adaptation to its own rollout (adapt = 0) and the Model 3 DT: the
share of rollout steps that are blocked moves, the stuck runs (no move in the second half)
and the mean Model 3 H.

    PYTHONPATH=src/roomba_sim:src/lfo_recognizer:src/lfo_cloner \\
        .venv/bin/python tools/ctx_clone_diagnostics.py
"""

from __future__ import annotations

import argparse

import numpy as np

from lfo_cloner.context_learner import ContextCloner, ContextPolicy
from lfo_cloner.learners import make_learner
from lfo_cloner.metrics import mc_distance
from lfo_cloner.rollout import TablePolicy, stuck_agents
from lfo_recognizer.recognition import (
    DEFAULT_SEED,
    VALIDATION_STREAMS,
    derive_seeds,
    test_maps,
    test_traces,
    training_traces,
)
from roomba_sim.batch import simulate
from roomba_sim.strategies import STRATEGY_NAMES


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--maps", type=int, default=50)
    parser.add_argument("--steps", type=int, default=1500)
    args = parser.parse_args()
    seed = DEFAULT_SEED
    train = training_traces(args.steps, seed)
    map_stream, agent_stream = VALIDATION_STREAMS
    maps = test_maps(seed, args.maps, stream=map_stream)
    n_s = len(STRATEGY_NAMES)
    # reference traces on the validation maps with agent seeds of the validation stream
    ref = test_traces(maps, args.steps, derive_seeds(seed, 1, stream=agent_stream)[0])
    groups = np.repeat(np.arange(n_s), args.maps)
    seeds = derive_seeds(seed, n_s * args.maps, stream=agent_stream + 10)
    grids = list(maps) * n_s
    policies = {
        "CTX": ContextPolicy([ContextCloner().fit(train[s]).model_ for s in STRATEGY_NAMES],
                             groups),
        "CTX argmax": ContextPolicy([ContextCloner().fit(train[s]).model_
                                     for s in STRATEGY_NAMES], groups, greedy=True),
        "CTX adapt=0": ContextPolicy([ContextCloner(adapt=0.0).fit(train[s]).model_
                                      for s in STRATEGY_NAMES], groups),
        "DT (Model 3)": TablePolicy(np.stack([make_learner("DT", 3).fit(train[s]).action_table()
                                              for s in STRATEGY_NAMES]), 3, groups),
    }
    print(f"validation maps: {args.maps}, {args.steps} steps; per strategy: blocked-move "
          f"share / stuck runs / mean H (Model 3)")
    print("| clone | " + " | ".join(STRATEGY_NAMES) + " |")
    print("|---" * (n_s + 1) + "|")
    for name, policy in policies.items():
        run = simulate(grids, policy, args.steps, seeds)
        blocked = ((run.percepts >> run.actions) & 1).mean(axis=1).reshape(n_s, -1).mean(axis=1)
        stuck = stuck_agents(run).reshape(n_s, -1).sum(axis=1)
        h = mc_distance(run.percepts, run.actions, ref.percepts, ref.actions, 3)
        h = h.reshape(n_s, -1).mean(axis=1)
        cells = [f"{b:.2f} / {int(s)} / {v:.2f}" for b, s, v in zip(blocked, stuck, h)]
        print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
