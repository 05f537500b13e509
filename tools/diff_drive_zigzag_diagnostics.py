"""ZIGZAG vs RND_ZIGZAG on the diff-drive *validation* worlds: the ceiling and the evidence.

Nothing here is used by ``experiment``; it reproduces the diagnosis in docs/diff_drive.md
("Selecting the context model on diff-drive validation"). Validation worlds come from the
experiment's validation streams (23/24) or, with ``--streams 25/26``, from the extra check's.

* **Ceiling**: RND_ZIGZAG equals ZIGZAG whenever its coin at a lane end keeps the planned
  side (u >= 0.5), so a trace that never flipped is 2^k times likelier under ZIGZAG (k lane
  ends) and even a Bayes-optimal recogniser names it ZIGZAG. An instrumented copy of the
  strategies counts lane ends and flips per trace.
* **Evidence**: the per-step log-likelihood ratio log P_ZIGZAG(y_t) - log P_RND_ZIGZAG(y_t)
  of the context models (adaptive, as the recogniser scores) along the ZIGZAG and RND_ZIGZAG
  traces, summed by the strategy's phase at that step (lane, turn out, side step, turn in,
  the lane-end decision, a blocked side step), gains and losses apart.

    PYTHONPATH=src/roomba_sim:src/lfo_recognizer .venv/bin/python \\
        tools/diff_drive_zigzag_diagnostics.py --worlds 48 \\
        --contexts y1,d3,long_prev2_run,x1 --params strength=8,adapt=0.3,population=0.3
"""

from __future__ import annotations

import argparse

import numpy as np

import roomba_sim.diff_batch as diff_batch
from lfo_recognizer import diff_drive as dd
from lfo_recognizer.alphabets import load_alphabet
from lfo_recognizer.context import context_log_proba, parse_context_params, parse_contexts
from lfo_recognizer.context_select import fit_models
from lfo_recognizer.recognition import DEFAULT_SEED, derive_seeds
from roomba_sim import diff_strategies as ds
from roomba_sim.diff_drive import random_world

PHASES = ("lane", "turn out", "side step", "turn in", "lane-end decision", "side blocked")
DECISION, SIDE_BLOCKED = 4, 5


def instrumented(cls, log: dict):
    """``cls`` recording, per step, the phase the command was issued in and whether the
    step's coin flipped the side (RND_ZIGZAG at a lane end)."""

    class Recorded(cls):
        def act(self, ranges, uniforms):
            blocked = ds.front(ranges) < ds.BLOCKED
            phase = self.phase_.copy()
            lane_end = (phase == ds.LANE) & blocked
            out = super().act(ranges, uniforms)
            phase = np.where(lane_end, DECISION, np.where((phase == ds.SIDE) & blocked,
                                                          SIDE_BLOCKED, phase))
            flip = lane_end & (np.asarray(uniforms) < cls.FLIP_PROBABILITY)
            log.setdefault(cls.name, []).append((phase, flip))
            return out

    return Recorded


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", type=int, default=48, help="validation worlds (48)")
    parser.add_argument("--streams", default="23/24", help="world/robot seed streams "
                        "(23/24: the experiment's validation; 25/26: the extra check)")
    parser.add_argument("--contexts", default=",".join(dd.DIFF_DRIVE_CONTEXTS))
    parser.add_argument("--params", default=",".join(
        f"{k}={v:g}" for k, v in dd.DIFF_DRIVE_CONTEXT_PARAMS.items()))
    args = parser.parse_args()
    contexts = parse_contexts(args.contexts)
    params = {**dd.DIFF_DRIVE_CONTEXT_PARAMS, **parse_context_params(args.params)}
    world_stream, agent_stream = (int(s) for s in args.streams.split("/"))
    n = args.worlds
    seeds = derive_seeds(DEFAULT_SEED, n, world_stream)
    if set(seeds) & (set(dd.test_world_seeds(DEFAULT_SEED, 1000)) | set(dd.TRAINING_SEEDS)):
        parser.error("these streams overlap the test or training worlds")
    alphabet = load_alphabet("diff_drive")
    train = dd.traces_by_strategy(dd.training_runs(dd.DEFAULT_STEPS, DEFAULT_SEED, alphabet),
                                  alphabet)
    worlds = [random_world(w) for w in seeds]
    names = [s for s in ds.STRATEGY_NAMES for _ in worlds]
    log: dict = {}
    original = diff_batch.make_strategy
    diff_batch.make_strategy = lambda name: (
        instrumented(ds.STRATEGY_CLASSES[name], log)() if name in ("ZIGZAG", "RND_ZIGZAG")
        else original(name))
    try:
        runs = dd._runs([w for _ in ds.STRATEGY_NAMES for w in worlds], names,
                        dd.DEFAULT_STEPS, derive_seeds(DEFAULT_SEED, 6 * n, agent_stream),
                        alphabet)
    finally:
        diff_batch.make_strategy = original
    validation = dd.traces_by_strategy(runs, alphabet)
    phase = {s: np.array([p for p, _ in log[s]]).T for s in ("ZIGZAG", "RND_ZIGZAG")}
    flips = np.array([f for _, f in log["RND_ZIGZAG"]]).T.sum(axis=1)
    ends = (phase["RND_ZIGZAG"] == DECISION).sum(axis=1)
    print(f"{n} worlds, streams {args.streams}. RND_ZIGZAG: median {np.median(ends):.0f} lane "
          f"ends, {int((flips == 0).sum())} of {n} traces never flipped, E[2^-k] = "
          f"{np.mean(0.5 ** ends):.3f} (ceiling about {1 - np.mean(0.5 ** ends):.3f})")
    models = fit_models(train, contexts, **params)
    z, r = ds.STRATEGY_NAMES.index("ZIGZAG"), ds.STRATEGY_NAMES.index("RND_ZIGZAG")
    traces = [t for s in ds.STRATEGY_NAMES for t in validation[s]]
    rows = context_log_proba(models, traces)
    winners = np.array([int(np.argmax(row.sum(axis=1))) for row in rows]).reshape(6, n)
    print(f"contexts {' < '.join(contexts)}, {params}: recognition "
          + ", ".join(f"{s} {(winners[i] == i).mean():.2f}"
                      for i, s in enumerate(ds.STRATEGY_NAMES)))
    for index, name in ((z, "ZIGZAG"), (r, "RND_ZIGZAG")):
        gain, loss = np.zeros(len(PHASES)), np.zeros(len(PHASES))
        for j in range(n):
            row = rows[index * n + j]
            llr = row[z] - row[r]
            for k in range(len(PHASES)):
                step = llr[phase[name][j] == k]
                gain[k] += step[step > 0].sum()
                loss[k] += step[step < 0].sum()
        print(f"{name} traces, log P_ZIGZAG - log P_RND_ZIGZAG summed over {n} traces "
              f"(gain / loss, nats): " + ", ".join(
                  f"{p} {g:+.0f} / {lo:+.0f}" for p, g, lo in zip(PHASES, gain, loss)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
