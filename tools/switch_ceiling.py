"""How many of bench_switch's switches can be detected at all: the exact strategies as models.

The bench's learned context models only approximate the six strategies. This script scores
the same simulated runs (``bench_switch.runs``) by the strategies themselves: each strategy,
compiled to its lookup tables (``roomba_sim.batch.compile_strategy``), is an exact model
P(y_t | x_1..t, y_1..t-1) by a forward filter over its internal state (4 states for the
zigzags and crashes). Two figures per run kind:

* **no evidence at the true switch** (``undetectable``): from the true switch step tau on,
  the exact log-likelihood ratio L(t) = sum_{tau<=s<=t} log P_B(y_s) - log P_A(y_s) (B from
  its initial state at tau, A continuing) never exceeds 0 (``--margins``: never exceeds h
  nats). For a deterministic A this means every action after the switch is what A would
  have done: A explains the rest of the run perfectly and no detector can see the switch.
  For a stochastic A, h bounds what an honest threshold can detect.
* **oracle detector** (a ceiling on detecting the change, whatever it is named, for a rule
  that has to control false alarms): knows A and the exact strategies; GLR over a grid of
  candidate tau (every ``--every`` steps) and every alternative B' != A from its initial
  state at tau (``--keep-state``: a twin B' from A's filtered state at tau): alarm when
  max_{tau, B'} L exceeds h. h is the smallest of ``THRESHOLDS``
  with <= 2 % false alarms on the non-switching runs of the same kind (A throughout);
  alarmed = the first alarm comes after the switch. (Naming is not scored: with tau on a
  grid, a deterministic B started off the true switch step cannot explain the steps, so the
  argmax at the alarm is no fair name; with the true tau a deterministic B explains its
  steps exactly.)

The bench's switch starts B from its initial state, so a change of internal state at the
switch (CRASH's heading reset to RIGHT, ZIGZAG's sweep directions to DOWN/RIGHT) is itself
evidence for the exact models; the learned context models, which keep no such state, see
little of it.

``--keep-state``: the same runs, but a switch between twins keeps A's internal state (B
continues A's sweep directions or heading): a change of the rule alone, where a deterministic
A explains every step until B makes a choice A would not (a corner where RND_ZIGZAG does not
flip, a blocked step where RND_CRASH does not turn clockwise, a RND_WALK step off WALK's
table).

Usage: ``python tools/switch_ceiling.py [--kind validation|test] [--runs 100] [--every 10]
[--keep-state]`` (only validation is meant to be read; the test kind exists for the record).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))  # bench_switch

import numpy as np  # noqa: E402
from bench_switch import KeepStatePolicy, SwitchingPolicy, runs  # noqa: E402

from roomba_sim.batch import compile_strategy  # noqa: E402
from roomba_sim.strategies import STRATEGY_NAMES, UNIFORM_BUCKETS, make_strategy  # noqa: E402
from roomba_sim.world import N_ACTIONS, N_PERCEPTS  # noqa: E402

THRESHOLDS = (1.0, 2.0, 3.0, 4.0, 6.0, 8.0, 10.0, 12.0, 16.0)


class Exact:
    """One strategy as a filter over its internal state: ``M[c, x, y, c']`` is
    P(action y and next state c' | state c, percept x)."""

    def __init__(self, name: str):
        table = compile_strategy(make_strategy(name))
        s = table.actions.shape[0]
        m = np.zeros((s, N_PERCEPTS, N_ACTIONS, s))
        for c in range(s):
            for x in range(N_PERCEPTS):
                for b in range(UNIFORM_BUCKETS):
                    m[c, x, table.actions[c, x, b], table.next_codes[c, x, b]] += 1
        self.m = m / UNIFORM_BUCKETS
        self.initial = np.zeros(s)
        self.initial[table.initial_code] = 1.0

    def log_proba(self, xs, ys, belief=None) -> np.ndarray:
        """Per step log P(y_t | past), the filter started in ``belief`` (default: initial)."""
        belief = self.initial.copy() if belief is None else belief.copy()
        out = np.full(len(xs), -np.inf)
        for t, (x, y) in enumerate(zip(xs, ys)):
            w = belief @ self.m[:, x, y, :]
            p = w.sum()
            if p <= 0:
                break
            out[t] = np.log(p)
            belief = w / p
        return out

    def beliefs(self, xs, ys) -> np.ndarray:
        """(n + 1, S): the filtered state distribution before each step (uniform once the
        strategy cannot explain the steps)."""
        out = np.zeros((len(xs) + 1, self.initial.size))
        belief = self.initial.copy()
        out[0] = belief
        for t, (x, y) in enumerate(zip(xs, ys)):
            w = belief @ self.m[:, x, y, :]
            p = w.sum()
            belief = w / p if p > 0 else np.full(belief.size, 1.0 / belief.size)
            out[t + 1] = belief
        return out

    def glr_taus(self, xs, ys, taus, starts=None) -> np.ndarray:
        """(len(taus), n): log P(y_t | the strategy started at tau) for t >= tau, else 0
        (``starts``: (len(taus), S) state distributions at tau; default: the initial state)."""
        n, k = len(xs), len(taus)
        out = np.zeros((k, n))
        beliefs = np.zeros((k, self.initial.size))
        alive = np.zeros(k, bool)
        dead = np.zeros(k, bool)
        for t in range(n):
            starting = taus == t
            beliefs[starting] = self.initial if starts is None else starts[starting]
            alive |= starting
            w = beliefs @ self.m[:, xs[t], ys[t], :]
            p = w.sum(axis=1)
            now_dead = alive & (p <= 0)
            dead |= now_dead
            ok = alive & ~dead
            out[ok, t] = np.log(p[ok])
            out[dead, t] = -np.inf
            beliefs[ok] = w[ok] / p[ok, None]
        return out


def twin_detail(models, a, b, xs, ys, tau, pa, start=None) -> str:
    """For a switch between twins: when the exact evidence for it appears."""
    pb = models[b].log_proba(xs[tau:], ys[tau:], start)
    with np.errstate(invalid="ignore"):
        llr = np.cumsum(np.nan_to_num(pb - pa[tau:], nan=-np.inf, posinf=np.inf))
    first = " / ".join(str(int(np.flatnonzero(llr > h)[0]) + 1) if (llr > h).any() else "-"
                       for h in (0.0, 5.0))
    dead = np.flatnonzero(~np.isfinite(pa[tau:]))
    return (f"{a}->{b} at {tau} ({len(xs) - tau} steps left): {first}; A cannot explain "
            f"step {int(dead[0]) + 1 if dead.size else '-'} after the switch")


def twins(a: str, b: str) -> bool:
    return a != b and a.replace("RND_", "") == b.replace("RND_", "")


def oracle_alarms(models, a: str, xs, ys, taus, thresholds, keep_state=False):
    """Per threshold, the first (step, B') at which max_{tau, B'} L exceeds it, or None."""
    pa = np.cumsum(models[a].log_proba(xs, ys))
    a_beliefs = models[a].beliefs(xs, ys)[taus] if keep_state else None
    best = np.full(len(xs), -np.inf)
    who = np.full(len(xs), -1)
    for j, name in enumerate(STRATEGY_NAMES):
        if name == a:
            continue
        pb = models[name].glr_taus(xs, ys, taus,
                                   a_beliefs if keep_state and twins(a, name) else None)
        with np.errstate(invalid="ignore"):
            llr = np.cumsum(pb, axis=1)
            before = np.concatenate([[0.0], pa])[taus]          # sum of log P_A before tau
            llr = llr - (pa[None, :] - before[:, None])
        llr[np.arange(len(xs))[None, :] < taus[:, None]] = -np.inf
        llr = np.nan_to_num(llr, nan=-np.inf, posinf=np.inf)
        top = llr.max(axis=0)
        better = top > best
        best[better], who[better] = top[better], j
    result = []
    for h in thresholds:
        over = np.flatnonzero(best > h)
        result.append(None if over.size == 0 else (int(over[0]) + 1,
                                                    STRATEGY_NAMES[who[over[0]]]))
    return result


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kind", default="validation", choices=("validation", "test"))
    parser.add_argument("--runs", type=int, default=100)
    parser.add_argument("--every", type=int, default=10, help="oracle tau grid spacing (10)")
    parser.add_argument("--keep-state", action="store_true",
                        help="switches between twins keep A's internal state (a change of "
                             "rule alone; not the bench's runs)")
    parser.add_argument("--margins", default="0,1,3,5,8", help="h for 'never exceeds h'")
    args = parser.parse_args()
    started = time.perf_counter()
    models = {name: Exact(name) for name in STRATEGY_NAMES}
    switch_traces, first, second, at = runs(
        args.kind, args.runs, True, KeepStatePolicy if args.keep_state else SwitchingPolicy)
    still_traces, still_first, _, _ = runs(args.kind, args.runs, False)
    margins = [float(h) for h in args.margins.split(",")]
    weak = {h: Counter() for h in margins}
    maxima = []
    details = []
    for t, a, b, tau in zip(switch_traces, first, second, at):
        xs, ys = t.percepts, t.actions
        pa = models[a].log_proba(xs, ys)
        start = (models[a].beliefs(xs[:tau], ys[:tau])[-1]
                 if args.keep_state and twins(a, b) else None)
        if twins(a, b):
            details.append(twin_detail(models, a, b, xs, ys, int(tau), pa, start))
        assert np.isfinite(pa[:tau]).all(), "A's exact model must explain the steps before"
        pb = models[b].log_proba(xs[tau:], ys[tau:], start)
        with np.errstate(invalid="ignore"):
            diff = np.nan_to_num(pb - pa[tau:], nan=-np.inf, posinf=np.inf)
        top = float(np.max(np.cumsum(diff))) if diff.size else 0.0
        maxima.append(top)
        for h in margins:
            if top <= h:
                weak[h][f"{a}->{b}"] += 1
    n = len(switch_traces)
    print(f"{args.kind} runs: {n} switching, {len(still_traces)} not")
    for h in margins:
        total = sum(weak[h].values())
        print(f"  max exact LLR at the true switch <= {h:g} nats: {total} of {n} "
              f"({total / n:.2f}): " + ", ".join(f"{k} {v}" for k, v in weak[h].most_common()))
    print(f"  twin switches ({len(details)}): first step after the switch at which the exact "
          f"LLR exceeds 0 / 5 nats (-: never):")
    for line in details:
        print("    " + line)
    taus = lambda m: np.arange(0, m, args.every)  # noqa: E731
    still = [oracle_alarms(models, a, t.percepts, t.actions, taus(len(t)), THRESHOLDS,
                           args.keep_state)
             for t, a in zip(still_traces, still_first)]
    chosen = None
    for i, h in enumerate(THRESHOLDS):
        fa = np.mean([s[i] is not None for s in still])
        print(f"  oracle threshold {h:g}: false alarms {fa:.2f}")
        if fa <= 0.02 and chosen is None:
            chosen = i
    chosen = len(THRESHOLDS) - 1 if chosen is None else chosen
    alarmed, delays, misses = 0, [], Counter()
    for t, a, b, tau in zip(switch_traces, first, second, at):
        alarm = oracle_alarms(models, a, t.percepts, t.actions, taus(len(t)), THRESHOLDS,
                              args.keep_state)[chosen]
        if alarm is not None and alarm[0] > tau:
            alarmed += 1
            delays.append(alarm[0] - tau)
        else:
            misses[f"{a}->{b}" + ("" if alarm is None else " (early)")] += 1
    print(f"oracle GLR (exact strategies, A known, tau every {args.every}), threshold "
          f"{THRESHOLDS[chosen]:g}: alarmed after the switch (none before) {alarmed / n:.2f}, "
          f"median delay "
          f"{np.median(delays) if delays else float('nan'):.0f} steps; misses: "
          + ", ".join(f"{k} {v}" for k, v in misses.most_common()))
    print(f"_{time.perf_counter() - started:.1f} s_")
    return 0


if __name__ == "__main__":
    sys.exit(main())
