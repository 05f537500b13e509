#!/usr/bin/env python3
"""Context models with a chain per behaviour: validation log-loss and diagnosis-map rates.

The committed context model uses one chain (``recency < x < parity``) for all six
behaviours. A model's likelihood is a proper sequential prediction whatever its chain, so
each behaviour may have its own. This script compares three ways of choosing them from a
candidate list (``CHAINS``), all on the experiment's default-distribution validation maps
(15, and the 40-map refinement set; seed streams disjoint from the test maps):

* **own likelihood**: each behaviour takes the chain under which its model gives its own
  validation traces the highest log-likelihood (generative; each model alone);
* **coordinate descent on V**: starting from the committed chain, each behaviour in turn
  takes the chain that lowers the recogniser's validation log-loss (the committed
  selection's criterion) on the 15 maps, until nothing changes;
* the same on the 15 + 40 maps.

Each is then scored on the diagnosis maps of ``tools/crash_diagnostics.py`` (seed streams
5/6: 100 maps each of 150 cells (the default), of 300 cells, and of 40 obstacles of 3 × 3
cells), which are disjoint from the test and validation maps. The test maps are never
scored here: no rule held up on all three distributions (docs/recognition.md). Every
model keeps the committed hyper-parameters (β 0.5, w 0.3, μ 0.3, RND_ZIGZAG β 1), and each
model is scored alone, because ``context_log_proba`` takes one chain for all the models it
scores.

Usage (after ``make``, in the shell of the README's ROS-native way):
``.venv/bin/python tools/per_behaviour_chains.py [--refine-maps 40]`` (about 30 s on the
2-core machine; 45 s with ``--refine-maps 120``).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from lfo_recognizer.context import (
    DEFAULT_ADAPT,
    DEFAULT_CONTEXTS,
    DEFAULT_POPULATION,
    DEFAULT_STRENGTH,
    context_log_proba,
)
from lfo_recognizer.context_experiment import (
    DEFAULT_REFINE_MAPS,
    DEFAULT_VALIDATION_MAPS,
    validation_set,
)
from lfo_recognizer.context_select import fit_models, loss_of
from lfo_recognizer.recognition import (
    DEFAULT_SEED,
    DEFAULT_STEPS,
    derive_seeds,
    test_maps,
    training_traces,
)
from lfo_recognizer.traces import Trace
from roomba_sim.batch import simulate_strategies
from roomba_sim.strategies import STRATEGY_NAMES

#: candidate chains, coarse to fine; the first is the committed one
CHAINS = (tuple(DEFAULT_CONTEXTS), ("y1", "x"), ("y1", "x", "parity"), ("y1", "x", "recency"),
          ("x", "y1", "recency", "parity"), ("y1", "x", "recency", "parity"),
          ("x", "recency", "parity"), ("recency", "x"), ("y1", "x", "parity", "recency"))
STRENGTHS = {"RND_ZIGZAG": 1.0}
PARAMS = {"strength": DEFAULT_STRENGTH, "adapt": DEFAULT_ADAPT, "population": DEFAULT_POPULATION}
NAMES = list(STRATEGY_NAMES)


def flatten(by_name: dict[str, list[Trace]]) -> tuple[list[Trace], np.ndarray]:
    traces = [t for name in NAMES for t in by_name[name]]
    return traces, np.repeat(np.arange(len(NAMES)), [len(by_name[n]) for n in NAMES])


#: (name, obstacles, obstacle size) of the scored map distributions
DISTRIBUTIONS = (("150 cells", 150, 1), ("300 cells", 300, 1), ("40 of 3 x 3", 40, 3))


def scored_maps(obstacles: int, size: int, n_maps: int) -> tuple[list[Trace], np.ndarray]:
    """Every strategy on the diagnosis maps (streams 5/6, as tools/crash_diagnostics.py)."""
    map_stream, agent_stream = 5, 6
    maps = test_maps(DEFAULT_SEED, n_maps, obstacles, size, stream=map_stream)
    grids = [g for _ in NAMES for g in maps]
    labels = [s for s in NAMES for _ in maps]
    sim = simulate_strategies(grids, labels, DEFAULT_STEPS,
                              derive_seeds(DEFAULT_SEED, len(grids), agent_stream))
    return ([Trace(x, y) for x, y in zip(sim.percepts, sim.actions)],
            np.repeat(np.arange(len(NAMES)), n_maps))


def log_loss(log_lik: np.ndarray, truth: np.ndarray) -> float:
    """Mean −log posterior of the true behaviour (equal priors), nats: the selection's own."""
    return loss_of(log_lik, truth)[1]


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        epilog="example: .venv/bin/python tools/per_behaviour_chains.py --maps 100")
    parser.add_argument("--maps", type=int, default=100, help="maps per distribution")
    parser.add_argument("--refine-maps", type=int, default=DEFAULT_REFINE_MAPS,
                        help="validation maps of the second set R (default: the experiment's "
                             f"{DEFAULT_REFINE_MAPS}-map refinement set)")
    args = parser.parse_args()
    started = time.perf_counter()
    train = training_traces(DEFAULT_STEPS, DEFAULT_SEED)
    sets = {"V": flatten(validation_set(DEFAULT_SEED, DEFAULT_VALIDATION_MAPS, DEFAULT_STEPS)[0]),
            "R": flatten(validation_set(DEFAULT_SEED, args.refine_maps, DEFAULT_STEPS)[0]),
            **{name: scored_maps(obstacles, size, args.maps)
               for name, obstacles, size in DISTRIBUTIONS}}
    summed = {}                              # (chain, set) -> (models, traces) log-likelihoods
    for chain in CHAINS:
        models = fit_models(train, chain, STRENGTHS, **PARAMS)
        for name, (traces, _) in sets.items():
            summed[chain, name] = np.stack([r.sum(axis=1)
                                            for r in context_log_proba(models, traces)], axis=1)

    def scores(choice, name):
        return np.stack([summed[choice[j], name][j] for j in range(len(NAMES))])

    def descend(names: tuple[str, ...]) -> list:
        choice = [CHAINS[0]] * len(NAMES)
        for _ in range(len(CHAINS)):
            before = list(choice)
            for j in range(len(NAMES)):
                choice[j] = min(CHAINS, key=lambda c: sum(
                    log_loss(scores(choice[:j] + [c] + choice[j + 1:], s), sets[s][1])
                    for s in names))
            if choice == before:
                break
        return choice

    truth_v = sets["V"][1]
    rules = {
        "committed (one chain)": [CHAINS[0]] * len(NAMES),
        "own likelihood": [max(CHAINS, key=lambda c, j=j: summed[c, "V"][j][truth_v == j].mean())
                           for j in range(len(NAMES))],
        "coordinate descent on V": descend(("V",)),
        "coordinate descent on V + R": descend(("V", "R")),
    }
    print(f"diagnosis maps, streams 5/6: {args.maps} per distribution; rates per strategy "
          f"({', '.join(NAMES)})\n")
    print("| rule | chains that differ from the committed one | V log-loss | R log-loss | "
          + " | ".join(name for name, _, _ in DISTRIBUTIONS) + " |")
    print("|---|---|---|---|" + "---|" * len(DISTRIBUTIONS))
    for rule, choice in rules.items():
        differ = "; ".join(f"{NAMES[j]} `{','.join(c)}`" for j, c in enumerate(choice)
                           if c != CHAINS[0]) or "-"
        rates = []
        for name, _, _ in DISTRIBUTIONS:
            winner, truth = scores(choice, name).argmax(axis=0), sets[name][1]
            rates.append(" ".join(f"{(winner[truth == j] == j).mean():.2f}"
                                  for j in range(len(NAMES))))
        print(f"| {rule} | {differ} | {log_loss(scores(choice, 'V'), truth_v):.4f} | "
              f"{log_loss(scores(choice, 'R'), sets['R'][1]):.4f} | " + " | ".join(rates) + " |")
    print(f"\n_{time.perf_counter() - started:.1f} s_")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
