#!/usr/bin/env python3
"""Choose the run n-gram classifier's hyper-parameters on diff-drive validation worlds.

The classifier (:mod:`lfo_recognizer.run_grams`) is fitted on the training worlds with random
start poses (``--train-starts`` runs per world and strategy, each from its own pose) and
scored on the 48 validation worlds with random starts (streams 23/24 and 29, disjoint from the
test worlds), for every point of a small grid: the number of training starts, the longest
n-gram, C and the longest exact run length (``--run-cap``). The rule is the context model's
(``lfo_recognizer.context_select``): the lowest validation log-loss (the true strategy's -log
posterior, nats, averaged). The choice is committed as
``lfo_recognizer.diff_drive.RUN_GRAM_PARAMS``; the test worlds are not touched here.

    PYTHONPATH=src/roomba_sim:src/lfo_recognizer .venv/bin/python tools/run_gram_select.py
"""

from __future__ import annotations

import argparse
import itertools
import time

import numpy as np

from lfo_recognizer import diff_drive as dd
from lfo_recognizer.alphabets import load_alphabet
from lfo_recognizer.run_grams import RESOLUTIONS, RunGramClassifier
from roomba_sim.diff_strategies import STRATEGY_NAMES


def labelled(runs, alphabet):
    by = dd.traces_by_strategy(runs, alphabet)
    return ([t for s in STRATEGY_NAMES for t in by[s]],
            [s for s in STRATEGY_NAMES for _ in by[s]])


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="example, an ablation of the chosen model:\n  tools/run_gram_select.py "
               "--train-starts 64 --n-max 1 3 7 --C 30 --resolutions exact none exact,end")
    parser.add_argument("--train-starts", type=int, nargs="+", default=[16, 64])
    parser.add_argument("--n-max", type=int, nargs="+", default=[3, 5, 7])
    parser.add_argument("--C", type=float, nargs="+", default=[3.0, 30.0])
    parser.add_argument("--run-cap", type=int, nargs="+", default=[32],
                        help="longest exact run length (longer runs share one token)")
    parser.add_argument("--resolutions", nargs="+", default=[",".join(RESOLUTIONS)],
                        metavar="R,R,..", help="token resolutions to try, each a comma list "
                        f"of {', '.join(RESOLUTIONS)} (the ablation; default all four)")
    args = parser.parse_args()
    alphabet = load_alphabet("diff_drive")
    validation, _ = dd.validation_runs(starts="random")
    val_traces, val_labels = labelled(validation, alphabet)
    results = []
    for k in args.train_starts:
        traces, labels = labelled(dd.training_runs(starts="random", train_starts=k), alphabet)
        for resolutions, n_max, c, cap in itertools.product(args.resolutions, args.n_max,
                                                            args.C, args.run_cap):
            started = time.perf_counter()
            model = RunGramClassifier(n_max=n_max, C=c, resolutions=resolutions.split(","),
                                      run_cap=cap)
            log_p = model.fit(traces, labels).predict_log_proba(val_traces)
            truth = np.array([model.classes_.index(s) for s in val_labels])
            named = log_p.argmax(axis=1)
            wrong = int((named != truth).sum())
            loss = float(-log_p[np.arange(len(truth)), truth].mean())
            per = ", ".join(f"{s} {np.mean(named[truth == i] == i):.2f}"
                            for s, i in ((s, model.classes_.index(s)) for s in STRATEGY_NAMES))
            print(f"train_starts {k}, resolutions {resolutions}, n_max {n_max}, C {c:g}, "
                  f"run_cap {cap}: "
                  f"{wrong} wrong of {len(truth)}, log-loss {loss:.4f} ({per}; "
                  f"{time.perf_counter() - started:.0f} s)", flush=True)
            results.append((loss, wrong, k, resolutions, n_max, c, cap))
    loss, wrong, k, resolutions, n_max, c, cap = min(results)
    print(f"chosen: train_starts {k}, resolutions {resolutions}, n_max {n_max}, C {c:g}, "
          f"run_cap {cap} ({wrong} wrong, log-loss {loss:.4f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
