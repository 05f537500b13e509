#!/usr/bin/env python3
"""Other evidence for the switch detector's CUSUM, scored on bench_switch's validation runs.

The CUSUM of :mod:`lfo_recognizer.switching` watches the per-step log-likelihoods of the
recognition models' fixed part (``context_log_proba(models, traces, adaptive=False)``).
This tool fits *evidence* models with other context chains on the same six training maps,
feeds their log-likelihoods to the same detector (segments still named by the recognition
models), and reports, for each candidate, the detection figures on the **validation** runs
only (bench_switch's seed streams 10-12; its test runs are never scored here). The
threshold follows the bench's rule: the smallest of ``bench_switch.THRESHOLDS`` with at
most 2 % false alarms on the non-switching validation runs, else the largest.

Candidates:

* one chain for all six models (each of ``CHAINS``);
* ``per behaviour``: each behaviour's own chain, the one of ``CHAINS`` under which its model
  gives the highest mean log-likelihood per step to that behaviour's own validation traces
  (``context_experiment.validation_set``, 15 default-distribution maps, disjoint from every
  test map): a generative choice, made before any detection is scored.

The findings are in docs/recognition.md ("Why the twins' evidence has the wrong sign").

Usage (after ``make``, in the shell of the README's ROS-native way):
``.venv/bin/python tools/switch_evidence.py [--runs 100]`` (60-90 s on the 2-core machine).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))  # bench_switch

import numpy as np  # noqa: E402
from bench_switch import SEED, STEPS, THRESHOLDS, detect, runs, score  # noqa: E402

from lfo_recognizer.context import DEFAULT_ADAPT, DEFAULT_CONTEXTS, context_log_proba  # noqa: E402
from lfo_recognizer.context_experiment import (  # noqa: E402
    DEFAULT_VALIDATION_MAPS,
    validation_set,
)
from lfo_recognizer.context_select import fit_models  # noqa: E402
from lfo_recognizer.recognition import training_traces  # noqa: E402

#: the candidate chains (coarse to fine); the first is the recognition chain
CHAINS = (tuple(DEFAULT_CONTEXTS), ("y1", "x"), ("y1", "x", "parity"), ("y1", "x", "recency"),
          ("x", "y1", "recency", "parity"), ("y1", "x", "recency", "parity"),
          ("y1", "x", "parity", "recency"), ("y1", "x", "d1"), ("x", "recency", "parity"))
#: the recognition models' per-behaviour strengths (bench_switch --strengths RND_ZIGZAG=1)
STRENGTHS = {"RND_ZIGZAG": 1.0}


def fixed_log_proba(evidence, traces) -> list[np.ndarray]:
    """Per trace, the (models, steps) fixed log-likelihoods; each model scored alone, so the
    models may use different chains."""
    parts = [context_log_proba([model], traces, False) for model in evidence]
    return [np.vstack([part[i] for part in parts]) for i in range(len(traces))]


def evaluate(evidence, models, data) -> tuple[float, dict]:
    """(the threshold the 2 % rule picks, the bench's figures at it) on the validation runs."""
    labels = [m.label for m in models]
    switching, second, at, still = data
    lp_switching, lp_still = fixed_log_proba(evidence, switching), fixed_log_proba(evidence, still)
    for threshold in THRESHOLDS:
        alarms_still, _ = detect(lp_still, labels, threshold, models=models, traces=still)
        if sum(map(bool, alarms_still)) <= 0.02 * len(still):
            break
    alarms, final = detect(lp_switching, labels, threshold, models=models, traces=switching)
    return threshold, score(alarms, second, at, alarms_still, final)


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        epilog="example: .venv/bin/python tools/switch_evidence.py --runs 100")
    parser.add_argument("--runs", type=int, default=100, help="validation runs of each kind")
    args = parser.parse_args()
    started = time.perf_counter()
    train = training_traces(STEPS, SEED)
    models = fit_models(train, DEFAULT_CONTEXTS, STRENGTHS, adapt=DEFAULT_ADAPT)
    labels = [m.label for m in models]
    switching, _, second, at = runs("validation", args.runs, True)
    still, _, _, _ = runs("validation", args.runs, False)
    data = (switching, second, at, still)
    fitted = {chain: fit_models(train, chain, STRENGTHS, adapt=DEFAULT_ADAPT) for chain in CHAINS}

    def report(name: str, evidence) -> None:
        threshold, figures = evaluate(evidence, models, data)
        print(f"  {name}: threshold {threshold:g}, detected {figures['detected']:.2f}, median "
              f"delay {figures['median_delay']:g}, false alarms {figures['false_alarms']:.2f} "
              f"({time.perf_counter() - started:.0f} s)", flush=True)

    print(f"validation runs ({args.runs} switching, {args.runs} not):")
    for chain in CHAINS:
        report(",".join(chain), fitted[chain])
    own, _ = validation_set(SEED, DEFAULT_VALIDATION_MAPS, STEPS)
    chosen = []
    for j, label in enumerate(labels):
        def own_fit(chain, j=j, label=label):
            return np.mean([r.sum() / r.shape[1] for r in
                            context_log_proba([fitted[chain][j]], own[label], False)])
        best = max(CHAINS, key=own_fit)
        chosen.append(fitted[best][j])
        print(f"  {label}: own validation log-likelihood per step {own_fit(best):.4f} with "
              f"{','.join(best)} (the recognition chain: {own_fit(CHAINS[0]):.4f})")
    report("per behaviour", chosen)
    print(f"_{time.perf_counter() - started:.1f} s_")
    return 0


if __name__ == "__main__":
    sys.exit(main())
