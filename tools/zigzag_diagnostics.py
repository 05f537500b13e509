"""Where the context model loses ZIGZAG to RND_ZIGZAG: a per-step evidence decomposition on
the *validation* maps (seed streams disjoint from the test maps; nothing here is used by
``experiment``'s selection, which runs on its own 15 validation maps).

For every ZIGZAG trace, the per-step log-likelihood ratio log P_ZIGZAG(y_t) − log
P_RND_ZIGZAG(y_t) (adaptive, as the recogniser scores) is summed by kind of step:

* ``corner``: a true flip decision (ZIGZAG's hidden sweep directions v and h both blocked,
  their opposites free: RND_ZIGZAG flips with probability 1/2, so at most log 2 per step);
  ``other``: any other step (both strategies act alike there);
* each by whether the ZIGZAG (Z) and RND_ZIGZAG (R) models met the step's finest context in
  training: ``ZsRs`` / ``ZsRu`` / ``ZuRs`` / ``ZuRu`` (s = seen, u = unseen),

separately for the traces recognised right and wrong, with the gains (> 0) and losses (< 0).
ZIGZAG's hidden state is replayed from ``roomba_sim.strategies.Zigzag`` (deterministic).

    PYTHONPATH=src/roomba_sim:src/lfo_recognizer .venv/bin/python \\
        tools/zigzag_diagnostics.py --maps 100 --contexts recency,x,parity,parity3
"""

from __future__ import annotations

import argparse
from collections import Counter

import numpy as np

from lfo_recognizer.context import (
    DEFAULT_ADAPT,
    DEFAULT_CONTEXTS,
    DEFAULT_POPULATION,
    DEFAULT_STRENGTH,
    cached_features,
    context_keys,
    context_log_proba,
    parse_context_params,
    parse_contexts,
)
from lfo_recognizer.context_experiment import validation_set
from lfo_recognizer.context_select import fit_models
from lfo_recognizer.recognition import DEFAULT_SEED, DEFAULT_STEPS, training_traces
from roomba_sim.strategies import STRATEGY_NAMES, Zigzag
from roomba_sim.world import OPPOSITE


def corner_steps(percepts: np.ndarray) -> np.ndarray:
    """True at ZIGZAG's genuine flip decisions along a ZIGZAG trace's percepts."""
    agent = Zigzag()
    agent.reset(1)
    out = np.zeros(len(percepts), bool)
    for t, x in enumerate(percepts.tolist()):
        v, h = int(agent.vertical_[0]), int(agent.horizontal_[0])
        blocked = [bool(x >> a & 1) for a in range(4)]
        out[t] = (blocked[v] and blocked[h] and not blocked[int(OPPOSITE[h])]
                  and not blocked[int(OPPOSITE[v])])
        agent.act(np.array([x]), np.array([0.0]))
    return out


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        epilog="example: python tools/zigzag_diagnostics.py --maps 100 "
               "--contexts recency,x,parity,parity3 --params adapt=1")
    parser.add_argument("--maps", type=int, default=100, help="validation maps (100)")
    parser.add_argument("--contexts", default=",".join(DEFAULT_CONTEXTS),
                        help="context features, coarse to fine (the default model's)")
    parser.add_argument("--params", default="", help="strength=..,adapt=..,population=.. "
                        "(default: the model defaults)")
    parser.add_argument("--strengths", default="", metavar="NAME=VALUE,..",
                        help="per-behaviour strengths, e.g. RND_ZIGZAG=1 (the experiment's "
                             "selection)")
    args = parser.parse_args()
    if args.maps < 1:
        parser.error("--maps must be at least 1")
    try:
        contexts = parse_contexts(args.contexts)
        params = {"strength": DEFAULT_STRENGTH, "adapt": DEFAULT_ADAPT,
                  "population": DEFAULT_POPULATION, **parse_context_params(args.params)}
        strengths = {k.strip().upper(): float(v) for k, _, v in
                     (i.partition("=") for i in args.strengths.split(",") if i.strip())}
    except ValueError as exc:
        parser.error(str(exc))
    if not set(strengths) <= set(STRATEGY_NAMES) or min(strengths.values(), default=1) <= 0:
        parser.error(f"--strengths: NAME=VALUE with NAME one of {', '.join(STRATEGY_NAMES)} "
                     f"and VALUE > 0")
    train = training_traces(DEFAULT_STEPS, DEFAULT_SEED)
    validation, _ = validation_set(DEFAULT_SEED, args.maps, DEFAULT_STEPS)
    models = fit_models(train, contexts, strengths, **params)
    zig, rnd = STRATEGY_NAMES.index("ZIGZAG"), STRATEGY_NAMES.index("RND_ZIGZAG")
    traces = [t for name in STRATEGY_NAMES for t in validation[name]]
    rows = context_log_proba(models, traces)
    winners = np.array([int(np.argmax(r.sum(axis=1))) for r in rows]).reshape(
        len(STRATEGY_NAMES), args.maps)
    rates = (winners == np.arange(len(STRATEGY_NAMES))[:, None]).mean(axis=1)
    print(f"contexts {' < '.join(contexts)}, {params}, strengths {strengths or 'all equal'}, "
          f"{args.maps} validation maps")
    print("recognition rate: " + ", ".join(f"{n} {r:.2f}" for n, r in zip(STRATEGY_NAMES,
                                                                           rates)))
    sums: Counter = Counter()
    first = STRATEGY_NAMES.index("ZIGZAG") * args.maps
    own, other = models[zig].counts_.table, models[rnd].counts_.table
    for i, trace in enumerate(validation["ZIGZAG"]):
        llr = rows[first + i][zig] - rows[first + i][rnd]
        keys = context_keys(cached_features(trace, models[zig].n_percepts_,
                                            models[zig].n_actions_, models[zig].run_cap),
                            contexts, models[zig].sizes_)
        corner = corner_steps(trace.percepts)
        outcome = "right" if winners[zig, i] == zig else "wrong"
        sums[outcome, "traces", ""] += 1
        for t, key in enumerate(keys.tolist()):
            kind = (("corner " if corner[t] else "")
                    + f"Z{'s' if key in own else 'u'}R{'s' if key in other else 'u'}")
            sums[outcome, kind, "gain" if llr[t] > 0 else "loss"] += llr[t]
            sums[outcome, kind, "steps"] += 1
        sums[outcome, "corners", ""] += int(corner.sum())
    for outcome in ("right", "wrong"):
        n, corners = sums[outcome, "traces", ""], sums[outcome, "corners", ""]
        print(f"ZIGZAG traces recognised {outcome}: {n}, genuine corners {corners} "
              f"(at most {corners * np.log(2):.1f} nats)")
        for corner in ("corner ", ""):
            for kind in ("ZsRs", "ZsRu", "ZuRs", "ZuRu"):
                gain, loss = (sums[outcome, corner + kind, "gain"],
                              sums[outcome, corner + kind, "loss"])
                if gain or loss:
                    print(f"  {corner or 'other '}{kind}  steps "
                          f"{sums[outcome, corner + kind, 'steps']:6d}  gain {gain:8.1f}  "
                          f"loss {loss:8.1f} nats")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
