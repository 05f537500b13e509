"""Switch detection with learned hidden-state models: an input-output HMM per strategy.

``tools/switch_ceiling.py`` shows that the exact strategies, filters over their internal state,
detect every switch of ``bench/bench_switch.py``; the context models, which keep no internal
state, miss the switches between twins. This script asks how much of that a *learned*
hidden-state model recovers. Per strategy it fits, by EM (Baum-Welch), an input-output HMM
with K hidden states on the same six training maps the bench's models see:
M[c, x, y, c'] = P(action y, next state c' | state c, percept x), a start distribution, and a
Dirichlet pseudo-count ``alpha`` per cell, so that an unseen (state, percept) predicts
uniformly; of ``--restarts`` EM runs (the first starts from "the state is the previous
action", the others from random tables) the one with the best training likelihood is kept.
Then it runs switch_ceiling's oracle GLR detector with these models in place of
the exact ones: A (the no-change hypothesis) is the true first strategy, B' from its learned
start distribution at every tau of a grid. Knowing A makes this a ceiling for what the
learned models could give a real detector, which has to estimate A.

Thresholds are chosen on the non-switching runs of the same kind (the smallest with <= 2 %
false alarms). Only ``--kind validation`` is meant to be read while choosing anything.

Usage: ``python tools/hidden_state_switch.py [--kind validation] [--runs 100] [--states 4]
[--restarts 8] [--iterations 80] [--alpha 0.01]`` (about 2 minutes for 100 runs)
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))  # bench_switch
sys.path.insert(0, str(Path(__file__).resolve().parent))                # switch_ceiling

import numpy as np  # noqa: E402
from bench_switch import SEED, STEPS, runs  # noqa: E402
from switch_ceiling import THRESHOLDS, Exact, oracle_alarms  # noqa: E402

from lfo_recognizer.recognition import training_traces  # noqa: E402
from roomba_sim.strategies import STRATEGY_NAMES  # noqa: E402


class IOHMM(Exact):
    """A strategy as a learned filter: ``m_[c, x, y, c']`` = P(y, c' | c, x), by EM.

    scikit-learn style: hyper-parameters in ``__init__``, ``fit(traces)`` returns self.
    Shares :class:`switch_ceiling.Exact`'s filters (``log_proba``, ``beliefs``, ``glr_taus``),
    which read ``m`` and ``initial``.
    """

    def __init__(self, n_states: int = 4, n_percepts: int = 16, n_actions: int = 4,
                 alpha: float = 0.01, n_iter: int = 80, n_init: int = 8, tol: float = 1e-6,
                 random_state: int = 0):
        self.n_states, self.n_percepts, self.n_actions = n_states, n_percepts, n_actions
        self.alpha, self.n_iter, self.n_init, self.tol = alpha, n_iter, n_init, tol
        self.random_state = random_state

    def _normalise(self, counts: np.ndarray) -> np.ndarray:
        """(R, K, X, Y, K) counts -> P(y, c' | c, x) with the pseudo-count."""
        c = counts + self.alpha
        return c / c.sum(axis=(3, 4), keepdims=True)

    def fit(self, traces) -> IOHMM:
        k, r = self.n_states, self.n_init
        xs = np.stack([t.percepts for t in traces])          # (B, T), equal lengths
        ys = np.stack([t.actions for t in traces])
        b, n = xs.shape
        rng = np.random.default_rng(self.random_state)
        m = self._normalise(rng.gamma(1.0, 1.0, (r, k, self.n_percepts, self.n_actions, k)))
        if k == self.n_actions:
            # restart 0 starts from "the state is the previous action" (hard counts), a
            # structure every crash-like strategy has; the others from random tables
            hard = np.zeros((k, self.n_percepts, self.n_actions, k))
            prev = np.concatenate([np.zeros((b, 1), np.int64), ys[:, :-1]], axis=1)
            np.add.at(hard, (prev.ravel(), xs.ravel(), ys.ravel(), ys.ravel()), 1.0)
            m[0] = self._normalise(hard[None])[0]
        start = rng.dirichlet(np.ones(k), size=r)             # (R, K)
        rows = np.repeat(np.arange(r), b)                     # flattened (R*B) -> restart
        x_rb, y_rb = np.tile(xs, (r, 1)), np.tile(ys, (r, 1))  # (R*B, T)
        previous = np.full(r, -np.inf)
        for _ in range(self.n_iter):
            steps = m[rows[:, None], :, x_rb, y_rb, :]        # (RB, T, K, K)
            alpha = np.zeros((r * b, n + 1, k))
            scale = np.zeros((r * b, n))
            alpha[:, 0] = start[rows]
            for t in range(n):
                w = np.einsum("nk,nkj->nj", alpha[:, t], steps[:, t])
                s = w.sum(axis=1)
                scale[:, t] = s
                alpha[:, t + 1] = w / s[:, None]
            beta = np.ones((r * b, k))
            counts = np.zeros((r, k, self.n_percepts, self.n_actions, k))
            first = np.zeros((r * b, k))
            for t in range(n - 1, -1, -1):
                xi = (alpha[:, t, :, None] * steps[:, t] * beta[:, None, :]
                      / scale[:, t, None, None])            # (RB, K, K), sums to 1
                np.add.at(counts, (rows, slice(None), x_rb[:, t], y_rb[:, t]), xi)
                beta = np.einsum("nkj,nj->nk", steps[:, t], beta) / scale[:, t, None]
                if t == 0:
                    first = xi.sum(axis=2)
            loglik = np.log(scale).sum(axis=1).reshape(r, b).sum(axis=1)
            m = self._normalise(counts)
            start = first.reshape(r, b, k).sum(axis=1)
            start /= start.sum(axis=1, keepdims=True)
            if np.all(loglik - previous < self.tol * b * n):
                break
            previous = loglik
        best = int(np.argmax(loglik))
        self.m, self.initial = m[best], start[best]
        self.m_, self.initial_ = self.m, self.initial
        self.loglik_ = float(loglik[best]) / (b * n)
        self.restart_logliks_ = loglik / (b * n)
        return self


def evaluate(alarm_fn, switch, still, label: str) -> None:
    switch_traces, first, second, at = switch
    still_traces, still_first = still
    still_alarms = [alarm_fn(t, a) for t, a in zip(still_traces, still_first)]
    chosen = None
    for i in range(len(THRESHOLDS)):
        fa = np.mean([s[i] is not None for s in still_alarms])
        if fa <= 0.02 and chosen is None:
            chosen = i
    chosen = len(THRESHOLDS) - 1 if chosen is None else chosen
    fa = np.mean([s[chosen] is not None for s in still_alarms])
    alarmed, named, delays, misses = 0, 0, [], Counter()
    for t, a, b, tau in zip(switch_traces, first, second, at):
        alarm = alarm_fn(t, a)[chosen]
        if alarm is not None and alarm[0] > tau:
            alarmed += 1
            named += alarm[1] == b
            delays.append(alarm[0] - tau)
        else:
            misses[f"{a}->{b}" + ("" if alarm is None else " (early)")] += 1
    n = len(switch_traces)
    print(f"  {label}: threshold {THRESHOLDS[chosen]:g} (false alarms {fa:.2f}): alarmed "
          f"after the switch {alarmed / n:.2f}, alarm names B {named / n:.2f}, median delay "
          f"{np.median(delays) if delays else float('nan'):.0f}; misses: "
          + ", ".join(f"{k} {v}" for k, v in misses.most_common()))


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        epilog="example: .venv/bin/python tools/hidden_state_switch.py --runs 50")
    parser.add_argument("--kind", default="validation", choices=("validation", "test"))
    parser.add_argument("--runs", type=int, default=100)
    parser.add_argument("--states", type=int, default=4)
    parser.add_argument("--restarts", type=int, default=8)
    parser.add_argument("--iterations", type=int, default=80)
    parser.add_argument("--alpha", type=float, default=0.01)
    parser.add_argument("--every", type=int, default=10, help="tau grid spacing")
    args = parser.parse_args()
    started = time.perf_counter()
    train = training_traces(STEPS, SEED)
    models, exact = {}, {}
    for name in STRATEGY_NAMES:
        models[name] = IOHMM(args.states, alpha=args.alpha, n_iter=args.iterations,
                             n_init=args.restarts).fit(train[name])
        exact[name] = Exact(name)
        ex = np.mean([np.mean(exact[name].log_proba(t.percepts, t.actions))
                      for t in train[name]])
        print(f"{name}: learned {models[name].loglik_:.4f} nats/step on its training traces "
              f"(exact {ex:.4f}); restarts "
              + " ".join(f"{v:.3f}" for v in models[name].restart_logliks_), flush=True)
    print(f"_fit {time.perf_counter() - started:.1f} s_", flush=True)
    switch = runs(args.kind, args.runs, True)
    still_traces, still_first, _, _ = runs(args.kind, args.runs, False)
    taus = lambda m: np.arange(0, m, args.every)  # noqa: E731

    # recognition of the non-switching runs by the learned models (a sanity check)
    right = Counter()
    for t, a in zip(still_traces, still_first):
        totals = [models[s].log_proba(t.percepts, t.actions).sum() for s in STRATEGY_NAMES]
        right[a] += STRATEGY_NAMES[int(np.argmax(totals))] == a
    count = Counter(still_first)
    print(f"{args.kind}: whole-run recognition of the non-switching runs by the learned "
          f"models: " + ", ".join(f"{s} {right[s]}/{count[s]}" for s in STRATEGY_NAMES))
    evaluate(lambda t, a: oracle_alarms(models, a, t.percepts, t.actions, taus(len(t)),
                                        THRESHOLDS), switch, (still_traces, still_first),
             "learned, A known")
    print(f"_{time.perf_counter() - started:.1f} s_")
    return 0


if __name__ == "__main__":
    sys.exit(main())
