"""Why the context model loses CRASH on cluttered maps: an identifiability check on maps
whose seeds are disjoint from the experiment's test maps (and from its validation maps).

For every trace of the six strategies on ``--maps`` maps of the chosen distribution (map
seeds from stream ``--map-stream``, agent seeds from ``--agent-stream``; the experiment's
test set uses 0/2, its validation 3/4):

* the **exact** log-likelihood of the trace under each of the six true strategies, with
  their hidden state (forward algorithm over the compiled tables of
  :func:`roomba_sim.batch.compile_strategy`, 12 uniform buckets): the recognition rate of
  its argmax is the ceiling of any recogniser (ties count as wrong);
* the selected context model's recognition (the experiment's defaults);
* for CRASH traces: the loop it ends in (a deterministic robot on a fixed map is eventually
  periodic: the first step T0 from which (x, y) repeats with period p) and, for the traces
  the context model names wrong, how its evidence splits between the steps before T0 and
  the loop, and whether the loop alone is exactly reproducible by the winner.

    PYTHONPATH=src/roomba_sim:src/lfo_recognizer .venv/bin/python \\
        tools/crash_diagnostics.py --obstacles 300 --maps 100

Three tie rules are reported (two labels can have exactly the same likelihood: a robot
trapped in a two-cell pocket makes the same forced moves under every strategy, and two
context models that never met any of a trace's contexts predict it identically):
``experiment``'s argmax (the first label in the paper's order, WALK first), a tie counted
wrong, and 1/k for a k-way tie.
"""

from __future__ import annotations

import argparse

import numpy as np

from lfo_recognizer.context import (
    DEFAULT_ADAPT,
    DEFAULT_CONTEXTS,
    DEFAULT_POPULATION,
    DEFAULT_STRENGTH,
    context_log_proba,
    parse_context_params,
    parse_contexts,
)
from lfo_recognizer.context_experiment import (
    DEFAULT_REFINE_MAPS,
    DEFAULT_VALIDATION_MAPS,
    validation_set,
)
from lfo_recognizer.context_select import fit_models, select
from lfo_recognizer.recognition import (
    DEFAULT_SEED,
    DEFAULT_STEPS,
    derive_seeds,
    test_maps,
    training_traces,
)
from lfo_recognizer.traces import Trace
from roomba_sim.batch import compile_strategy, simulate_strategies
from roomba_sim.strategies import STRATEGY_NAMES, UNIFORM_BUCKETS, make_strategy


def exact_log_likelihood(name: str, percepts: np.ndarray, actions: np.ndarray,
                         uniform_start: bool = False) -> np.ndarray:
    """log P(y_1..y_m | x_1..x_m) under strategy ``name`` with its hidden state, per trace
    (rows of ``percepts``/``actions``); ``uniform_start``: the hidden state at the first
    step is uniform over the strategy's states instead of its initial one."""
    table = compile_strategy(make_strategy(name))
    n_states = table.actions.shape[0]
    n, m = percepts.shape
    alpha = np.zeros((n, n_states))
    if uniform_start:
        alpha[:] = 1.0 / n_states
    else:
        alpha[:, table.initial_code] = 1.0
    total = np.zeros(n)
    for t in range(m):
        acts = table.actions[:, percepts[:, t], :]          # (S, n, B)
        nxt = table.next_codes[:, percepts[:, t], :]
        match = (acts == actions[None, :, t, None]) / UNIFORM_BUCKETS   # (S, n, B)
        new = np.zeros((n, n_states))
        for s in range(n_states):
            for s2 in range(n_states):
                new[:, s2] += alpha[:, s] * (match[s] * (nxt[s] == s2)).sum(axis=1)
        norm = new.sum(axis=1)
        with np.errstate(divide="ignore"):
            total += np.log(norm)
        alpha = np.divide(new, norm[:, None], out=np.zeros_like(new), where=norm[:, None] > 0)
    return total


def exact_ties(log_lik: np.ndarray) -> np.ndarray:
    """(M, n): True where a label's log-likelihood equals the trace's maximum (to 1e-9)."""
    top = log_lik.max(axis=0)
    with np.errstate(invalid="ignore"):
        return (log_lik == top) | np.isclose(log_lik, top, rtol=0, atol=1e-9)


def tie_rules(log_lik: np.ndarray, truth: np.ndarray) -> dict[str, np.ndarray]:
    """Per trace, 1/0 (or 1/k) credit for the true label under three tie rules: argmax's
    first label (what ``experiment`` does), a tie counted wrong, a k-way tie worth 1/k (a
    uniformly random pick among the tied labels)."""
    tied = exact_ties(log_lik)
    k = tied.sum(axis=0)
    hit = tied[truth, np.arange(len(truth))]
    return {"first label (experiment)": (log_lik.argmax(axis=0) == truth).astype(float),
            "tie = wrong": (hit & (k == 1)).astype(float),
            "tie = 1/k": np.where(hit, 1.0 / k, 0.0)}


def loop_start(percepts: np.ndarray, actions: np.ndarray) -> tuple[int, int]:
    """(T0, p): the smallest period p ≤ m/2 with (x, y)[t] = (x, y)[t + p] for all t ≥ T0,
    T0 minimal for that p (the trace's eventual loop); (m, 0) if none."""
    m = len(actions)
    sym = percepts * 16 + actions
    best = (m, 0)
    for p in range(1, m // 2 + 1):
        same = sym[p:] == sym[:-p]
        if not same[-1]:
            continue
        bad = np.flatnonzero(~same)
        t0 = int(bad[-1] + 1) if bad.size else 0
        if m - t0 >= 2 * p and t0 < best[0]:
            best = (t0, p)
    return best


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maps", type=int, default=100)
    parser.add_argument("--obstacles", type=int, default=300)
    parser.add_argument("--obstacle-size", type=int, default=1)
    parser.add_argument("--seed", type=int, default=DEFAULT_SEED)
    parser.add_argument("--map-stream", type=int, default=5)
    parser.add_argument("--agent-stream", type=int, default=6)
    parser.add_argument("--contexts", default=",".join(DEFAULT_CONTEXTS))
    parser.add_argument("--params", default="")
    parser.add_argument("--strengths", default="RND_ZIGZAG=1")
    parser.add_argument("--strategy", default="CRASH", help="whose misses to dissect")
    parser.add_argument("--select", choices=("append", "insert"), default=None,
                        help="instead of --contexts/--params/--strengths, rerun the "
                             "experiment's selection on its default-distribution validation "
                             "maps (15 + 40) with step 1 appending levels (the committed "
                             "rule) or inserting them anywhere (select(insert=True))")
    parser.add_argument("--test-set", action="store_true",
                        help="the experiment's own test maps and agents (streams 0/2): a "
                             "breakdown of committed figures, never a basis for a choice")
    args = parser.parse_args()
    if args.test_set:
        args.map_stream, args.agent_stream = 0, 2
    else:
        if args.map_stream in (0, 3) or args.agent_stream in (2, 4):
            parser.error("streams 0/2 (test) and 3/4 (validation) are reserved")
        seeds = derive_seeds(args.seed, args.maps, args.map_stream)
        reserved = set(derive_seeds(args.seed, 1000, 0)) | set(derive_seeds(args.seed, 1000, 3))
        if set(seeds) & reserved:
            parser.error("map seeds overlap the test or validation maps")
    contexts = parse_contexts(args.contexts)
    params = {"strength": DEFAULT_STRENGTH, "adapt": DEFAULT_ADAPT,
              "population": DEFAULT_POPULATION, **parse_context_params(args.params)}
    strengths = {k.strip().upper(): float(v) for k, _, v in
                 (p.partition("=") for p in args.strengths.split(",") if p.strip())}
    train = training_traces(DEFAULT_STEPS, args.seed)
    if args.select:
        validation, _ = validation_set(args.seed, DEFAULT_VALIDATION_MAPS, DEFAULT_STEPS)
        refine, _ = validation_set(args.seed, DEFAULT_REFINE_MAPS, DEFAULT_STEPS)
        sel = select(train, validation, refine=refine, insert=args.select == "insert")
        contexts, params, strengths = sel.contexts, sel.params, sel.strengths
        print(f"selection ({args.select}): validation log-loss {sel.log_loss:.4f} on "
              f"{DEFAULT_VALIDATION_MAPS} maps, {sel.refine_log_loss:.4f} on "
              f"{DEFAULT_REFINE_MAPS} after step 3")
    maps = test_maps(args.seed, args.maps, args.obstacles, args.obstacle_size,
                     stream=args.map_stream)
    names = list(STRATEGY_NAMES)
    grids = [g for _ in names for g in maps]
    labels = [s for s in names for _ in maps]
    sim = simulate_strategies(grids, labels, DEFAULT_STEPS,
                              derive_seeds(args.seed, len(grids), args.agent_stream))
    traces = [Trace(x, y) for x, y in zip(sim.percepts, sim.actions)]
    truth = np.repeat(np.arange(len(names)), args.maps)
    models = fit_models(train, contexts, strengths, **params)
    rows = context_log_proba(models, traces)
    ctx = np.stack([r.sum(axis=1) for r in rows], axis=1)                # (M, n)
    exact = np.stack([exact_log_likelihood(s, sim.percepts, sim.actions) for s in names])
    print(f"maps: {args.maps} x {args.obstacles} obstacles of {args.obstacle_size}x"
          f"{args.obstacle_size}, seed {args.seed}, streams {args.map_stream}/"
          f"{args.agent_stream}; model {' < '.join(contexts)} {params} {strengths}\n")
    print("| scores | tie rule | " + " | ".join(names) + " | mean |")
    print("|---|---|" + "---|" * (len(names) + 1))
    for label, ll in (("exact likelihood of the true strategies (ceiling)", exact),
                      ("context model", ctx)):
        for rule, rates in tie_rules(ll, truth).items():
            print(f"| {label} | {rule} | "
                  + " | ".join(f"{rates[truth == j].mean():.2f}" for j in range(len(names)))
                  + f" | {rates.mean():.3f} |")
        tied = exact_ties(ll)
        hit = tied[truth, np.arange(len(truth))] & (tied.sum(axis=0) > 1)
        print(f"| {label} | traces tied with another label (true among them) | "
              + " | ".join(str(int(hit[truth == j].sum())) for j in range(len(names)))
              + f" | {int(hit.sum())} |")
    k = names.index(args.strategy.upper())
    ctx_win = ctx.argmax(axis=0)
    ex_tied, ctx_tied = exact_ties(exact), exact_ties(ctx)
    print(f"\n{args.strategy} traces named wrong by the context model (argmax, first label "
          "on ties): T0/period = the loop it ends in; LLR = context log-likelihood of the true "
          "model minus the named one's")
    print("| map | named | kind | T0 | period | exact log-lik of named | "
          "LLR before T0 | LLR in loop |")
    print("|---|---|---|---|---|---|---|---|")
    kinds = {"unidentifiable": 0, "context models tied": 0, "evidence for the named": 0}
    for i in np.flatnonzero((truth == k) & (ctx_win != k)):
        x, y = sim.percepts[i], sim.actions[i]
        t0, p = loop_start(x, y)
        j = int(ctx_win[i])
        if ex_tied[j, i] and ex_tied[k, i]:
            kind = "unidentifiable"
        elif ctx_tied[j, i] and ctx_tied[k, i]:
            kind = "context models tied"
        else:
            kind = "evidence for the named"
        kinds[kind] += 1
        llr = rows[i][k] - rows[i][j]
        print(f"| {i % args.maps} | {names[j]} | {kind} | {t0} | {p} | {exact[j, i]:.1f} | "
              f"{llr[:t0].sum():.2f} | {llr[t0:].sum():.2f} |")
    print("\n" + ", ".join(f"{v} {kind}" for kind, v in kinds.items()))
    loops = np.array([loop_start(sim.percepts[i], sim.actions[i])
                      for i in np.flatnonzero(truth == k)])
    print(f"all {args.strategy} traces: median loop start T0 {np.median(loops[:, 0]):.0f}, "
          f"median period {np.median(loops[:, 1]):.0f}; in a loop from step 0: "
          f"{(loops[:, 0] == 0).mean():.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
