"""Benchmark: the §3.4 recognition experiment and the batched simulator.

Prints figures, not a test. Run from the workspace root::

    .venv/bin/python bench/bench_experiment.py

Targets: the whole experiment (three memory models, 100 maps x 6 strategies x 1500 steps)
under 10 s, and the batched simulator at least 100x faster per agent-step than a plain
per-agent, per-step Python loop over Grid.percept / Grid.step doing the same work.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

try:
    import lfo_recognizer  # noqa: F401
    import roomba_sim  # noqa: F401
except ImportError:                     # not installed: use the sources next to this script
    _SRC = Path(__file__).resolve().parents[1] / "src"
    sys.path[:0] = [str(_SRC / "roomba_sim"), str(_SRC / "lfo_recognizer")]

import numpy as np  # noqa: E402

from lfo_recognizer.experiment import run_experiment  # noqa: E402
from lfo_recognizer.recognition import (  # noqa: E402
    DEFAULT_SEED,
    DEFAULT_STEPS,
    DEFAULT_TEST_MAPS,
    derive_seeds,
    test_maps,
)
from roomba_sim.batch import simulate_strategies  # noqa: E402
from roomba_sim.strategies import STRATEGY_NAMES, make_strategy  # noqa: E402

EXPERIMENT_TARGET_S = 10.0
SPEEDUP_TARGET = 100.0


def per_agent_loop(grids, names, steps, seeds) -> np.ndarray:
    """The straightforward simulator: one agent at a time, one step at a time."""
    actions = np.empty((len(grids), steps), dtype=np.int64)
    for i, (grid, name, seed) in enumerate(zip(grids, names, seeds)):
        strategy = make_strategy(name)
        strategy.reset(1)
        uniforms = np.random.default_rng(int(seed)).random(steps)
        r, c = grid.start
        for t in range(steps):
            x = grid.percept(r, c)
            a = int(strategy.act(np.array([x]), uniforms[t:t + 1])[0])
            actions[i, t] = a
            r, c = grid.step(r, c, a)
    return actions


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--loop-agents", type=int, default=60,
                        help="agents simulated by the per-agent loop (a subset of the 600)")
    args = parser.parse_args(argv)

    # 1. the whole experiment, three memory models
    started = time.perf_counter()
    tables = run_experiment(models=(1, 2, 3))
    experiment_s = time.perf_counter() - started
    rates = {m: float(np.trace(t.confusion) / 6) for m, t in tables.items()}

    # 2. batched simulator: 100 maps x 6 strategies = 600 agents x 1500 steps
    maps = test_maps(DEFAULT_SEED, DEFAULT_TEST_MAPS)
    grids = [g for _ in STRATEGY_NAMES for g in maps]
    names = [s for s in STRATEGY_NAMES for _ in maps]
    seeds = derive_seeds(DEFAULT_SEED, len(grids), stream=2)
    steps = DEFAULT_STEPS
    started = time.perf_counter()
    batch = simulate_strategies(grids, names, steps, seeds)
    batch_s = time.perf_counter() - started
    batch_rate = len(grids) * steps / batch_s

    # 3. the per-agent loop over a subset: the same number of agents of every strategy
    per = max(args.loop_agents // len(STRATEGY_NAMES), 1)
    subset = [s * len(maps) + i for s in range(len(STRATEGY_NAMES)) for i in range(per)]
    started = time.perf_counter()
    loop_actions = per_agent_loop([grids[i] for i in subset], [names[i] for i in subset],
                                  steps, [seeds[i] for i in subset])
    loop_s = time.perf_counter() - started
    loop_rate = len(subset) * steps / loop_s
    same = bool(np.array_equal(loop_actions, batch.actions[subset]))
    ratio = batch_rate / loop_rate

    print("# bench_experiment")
    print(f"experiment (models 1-3, {DEFAULT_TEST_MAPS} maps x 6 strategies x {steps} steps): "
          f"{experiment_s:.2f} s  [target < {EXPERIMENT_TARGET_S:.0f} s: "
          f"{'met' if experiment_s < EXPERIMENT_TARGET_S else 'NOT met'}]")
    print("  mean recognition rate: "
          + ", ".join(f"model {m} {r:.3f}" for m, r in rates.items()))
    print(f"batched simulator: {len(grids)} agents x {steps} steps in {batch_s:.3f} s = "
          f"{batch_rate:,.0f} agent-steps/s")
    print(f"per-agent loop:    {len(subset)} agents x {steps} steps in {loop_s:.3f} s = "
          f"{loop_rate:,.0f} agent-steps/s  (same actions as the batch: {same})")
    print(f"speed-up: {ratio:.0f}x  [target >= {SPEEDUP_TARGET:.0f}x: "
          f"{'met' if ratio >= SPEEDUP_TARGET else 'NOT met'}]")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
