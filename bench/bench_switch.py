"""Switch detection: detection rate, delay and false alarms of the CUSUM rule on simulated runs.

A switching run is a robot on a random test map that runs strategy A and, at a random step
(uniform in 300..1200 of 1500), changes to strategy B != A (fresh internal state, same
position). Context models (the chain mixtures of :mod:`lfo_recognizer.mixture`, as ``train``
writes them, fitted on the six training maps and ``--train-maps`` (100) random maps more: the
detector's fixed evidence is the training counts alone, and six maps leave the twins' models
alike where they differ; ``--train-maps 0``: the six, as before) score every step, exactly as
the live stream does,
and :class:`lfo_recognizer.switching.SwitchDetector` watches the per-step log-likelihoods of
the models' fixed part (``ContextStream.last_fixed_log_proba``; ``--evidence adaptive``: the
adaptive ones the risks use, the detector's evidence before issue 8's fix). Segments are named
by the adaptive models restarted at the change point (``TraceNamer``, the batch twin of the
node's ``StreamNamer``; ``--naming fixed``: by the segment's fixed sums, the rule before; the
first segment by its fixed sums, ``--name-first``: by the namer too), alarms the namer does
not confirm vetoed (``--no-veto``: kept) and, with ``--debias``, the CUSUM debiased by the
fixed models' steady lead in the segment; the first segment's label settles after
``--settle`` steps (default 600; -1: it follows its winner silently throughout, the rule
before); ``--glr EVERY,WINDOW`` adds the GLR test over fresh adaptive models started at a
grid of change points (its threshold chosen on validation after the CUSUM's, among
``--glr-thresholds``; ``--glr-reference``: its no-change hypothesis); an alarm waits
``--confirm`` (20) steps after the CUSUM crossed and is reported only if the namer then still
names another behaviour (0: at once, the rule before); see :mod:`lfo_recognizer.switching`.

* detected: an alarm (or a correction) after the switch makes B the current behaviour
  (``first_alarm_right``:
  the first alarm after the switch already names B; ``early_alarms``: runs with an alarm
  before the switch; ``alarmed``: runs with any alarm after the switch, whatever it names);
* delay: the step of that alarm − the switch step (median over detected runs);
* false alarms: the fraction of non-switching runs (one strategy throughout) with any alarm;
* final_right: the label current at the run's end is B (stricter: no later detour away).

``segment_named`` (a ceiling on naming, not a detector figure): the fraction of switching test
runs whose steps from the true switch on, scored alone as a fresh trace by the adaptive models
(the recognizer's own whole-run rule), are recognised as B.

The threshold is chosen first on validation runs (seeds of their own): the smallest candidate
with at most 2 % false alarms there (``--threshold``: a given one, e.g. 9, ``recognize``'s
default, chosen on 300 validation runs). Then the test runs are reported once.
Targets (issue 8): detection >= 95 %, median delay <= 100 steps, false alarms <= 5 %.

``--model``: the behaviour models, chain mixtures (default: what ``train`` writes for the
grid, :mod:`lfo_recognizer.mixture`) or one chain (``chain``: ``recency,x,parity``, the
models before).

``--strengths NAME=VALUE,..``: per-behaviour strengths (as ``train --label NAME
--context-params strength=VALUE`` writes them), e.g. the recognition experiment's selection
``RND_ZIGZAG=1``.

``--failures``: per test run that is not detected, its switch and alarms (the diagnosis).
``--validation-only``: stop after the validation runs (with ``--failures``: list the
validation runs not detected and the non-switching validation runs with an alarm), for
choosing a variant without looking at the test runs.

Usage: ``python bench/bench_switch.py [--runs 25 | --full (100 runs)] [--model mixture|chain]
[--evidence fixed|adaptive] [--naming restart|fixed] [--name-first] [--debias]
[--no-veto] [--margin 2] [--settle 600] [--flip-margin inf] [--glr 50,300]
[--glr-reference best|label|fresh] [--confirm 20] [--train-maps 100] [--threshold NATS]
[--strengths RND_ZIGZAG=1] [--failures] [--validation-only]``; the issue's figure:
``python bench/bench_switch.py --full --strengths RND_ZIGZAG=1 --threshold 9``
(about 15 s on the 2-core machine; --full, the documented figures, about a minute alone and
nearer two when the machine is shared).
"""

from __future__ import annotations

import argparse
import math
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

from lfo_recognizer.context import (  # noqa: E402
    DEFAULT_ADAPT,
    DEFAULT_CONTEXTS,
    context_log_proba,
)
from lfo_recognizer.context_select import fit_mixtures, fit_models  # noqa: E402
from lfo_recognizer.recognition import (  # noqa: E402
    derive_seeds,
    test_maps,
    training_traces,
)
from lfo_recognizer.switching import (  # noqa: E402
    DEFAULT_CONFIRM,
    DEFAULT_MARGIN,
    DEFAULT_SETTLE,
    DEFAULT_THRESHOLD,
    SwitchDetector,
    TraceGLR,
    TraceNamer,
)
from lfo_recognizer.traces import Trace  # noqa: E402
from roomba_sim.batch import Policy, simulate, simulate_strategies  # noqa: E402
from roomba_sim.strategies import STRATEGY_NAMES, make_strategy  # noqa: E402
from roomba_sim.world import random_map  # noqa: E402

STEPS = 1500
THRESHOLDS = (6.0, 9.0, 12.0, 16.0, 20.0, 25.0)
SEED = 2016
#: seed streams: (maps, agents, plans) for validation and for test; disjoint from the
#: recognition experiment's 0-4
STREAMS = {"validation": (10, 11, 12), "test": (13, 14, 15)}
#: seed streams (maps, agents) of the extra training maps (``--train-maps``)
TRAIN_STREAMS = (40, 41)
#: random training maps besides the six (the detector's fixed evidence is the training counts
#: alone, so it needs more maps than recognition; docs/recognition.md, Switch detection)
TRAIN_MAPS = 100


def training_set(extra_maps: int) -> dict[str, list[Trace]]:
    """Per strategy, its traces on the six training maps and on ``extra_maps`` random maps
    (one run of ``STEPS`` steps each, seeds of their own)."""
    train = training_traces(STEPS, SEED)
    if extra_maps:
        maps = test_maps(SEED, extra_maps, stream=TRAIN_STREAMS[0])
        names = [s for s in STRATEGY_NAMES for _ in maps]
        result = simulate_strategies([g for _ in STRATEGY_NAMES for g in maps], names, STEPS,
                                     derive_seeds(SEED, len(names), TRAIN_STREAMS[1]))
        for name, x, y in zip(names, result.percepts, result.actions):
            train[name].append(Trace(x, y))
    return train


class SwitchingPolicy(Policy):
    """Strategy ``first[i]`` until step ``at[i]``, then ``second[i]`` from its initial state."""

    def __init__(self, first, second, at):
        self.first, self.second, self.at = list(first), list(second), np.asarray(at)

    def reset(self, n_agents: int) -> None:
        self.t = 0
        self.strategies = {name: make_strategy(name) for name in set(self.first + self.second)}
        for s in self.strategies.values():
            s.reset(n_agents)
        self.initial = {}
        for name in self.strategies:
            fresh = make_strategy(name)
            fresh.reset(1)
            self.initial[name] = fresh.state_codes()[0]

    def act(self, percepts, uniforms):
        n = percepts.size
        starting = self.at == self.t
        for name, s in self.strategies.items():
            mine = np.array([b == name for b in self.second]) & starting
            if mine.any():
                codes = s.state_codes()
                codes[mine] = self.initial[name]
                self.carry(name, codes, mine)
                s.set_state_codes(codes)
        actions = {name: s.act(percepts, uniforms) for name, s in self.strategies.items()}
        out = np.empty(n, np.int64)
        for i in range(n):
            name = self.first[i] if self.t < self.at[i] else self.second[i]
            out[i] = actions[name][i]
        self.t += 1
        return out

    def carry(self, name: str, codes: np.ndarray, starting: np.ndarray) -> None:
        """Hook: the internal state codes ``name`` starts from (default: its initial one)."""


class KeepStatePolicy(SwitchingPolicy):
    """A switch between twins (ZIGZAG <-> RND_ZIGZAG, CRASH <-> RND_CRASH, WALK <->
    RND_WALK, which share their state codes) that keeps A's internal state: a change of the
    rule alone (tools/switch_ceiling.py --keep-state)."""

    def carry(self, name, codes, starting):
        for i in np.flatnonzero(starting):
            a = self.first[i]
            if a != name and a.replace("RND_", "") == name.replace("RND_", ""):
                codes[i] = self.strategies[a].state_codes()[i]


def runs(kind: str, n_runs: int, switching: bool, policy=SwitchingPolicy):
    map_stream, agent_stream, plan_stream = STREAMS[kind]
    rng = np.random.default_rng(derive_seeds(SEED, 1, plan_stream + (0 if switching else 100)))
    first = [STRATEGY_NAMES[i] for i in rng.integers(len(STRATEGY_NAMES), size=n_runs)]
    if switching:
        second = [STRATEGY_NAMES[(STRATEGY_NAMES.index(a) + 1
                                  + rng.integers(len(STRATEGY_NAMES) - 1))
                                 % len(STRATEGY_NAMES)] for a in first]
        at = rng.integers(300, 1201, size=n_runs)
    else:
        second, at = list(first), np.full(n_runs, STEPS + 1)
    maps = [random_map(s) for s in derive_seeds(SEED, n_runs, map_stream
                                                + (0 if switching else 100))]
    result = simulate(maps, policy(first, second, at), STEPS,
                      derive_seeds(SEED, n_runs, agent_stream + (0 if switching else 100)))
    traces = [Trace(x, y) for x, y in zip(result.percepts, result.actions)]
    return traces, first, second, at


_GLRS: dict = {}


def detect(log_proba, labels, threshold, margin=DEFAULT_MARGIN, models=None, traces=None,
           glr=None, **rule):
    """Per run, the list of (step, from, to) alarms and corrections, and the final labels
    (``models``: name segments by them restarted at the change point, over ``traces``;
    ``glr``: (every, window) of the GLR test's grid, with ``glr_threshold`` in ``rule``)."""
    out, final = [], []
    for i, rows in enumerate(log_proba):
        namer = None if models is None else TraceNamer(models, traces[i])
        extra = {}
        if glr is not None:
            key = (id(traces[i]), glr)
            if key not in _GLRS:
                _GLRS[key] = (traces[i], TraceGLR(models, traces[i], *glr))
            extra["glr"] = _GLRS[key][1]
        detector = SwitchDetector(labels, threshold, margin=margin, namer=namer, **rule,
                                  **extra)
        alarms = []
        update = detector.update
        for t in range(rows.shape[1]):
            switch = update(rows[:, t])
            if switch:
                alarms.append((switch.step, switch.previous, switch.current))
        out.append(alarms)
        final.append(detector.current_label)
    return out, final


def score(alarms_switch, second, at, alarms_still, final=None):
    """Detection: an alarm after the switch makes B the current behaviour; ``first_right``:
    the first alarm after the switch already names B (no detour through a third label)."""
    detected, first_right, delays, early, alarmed = 0, 0, [], 0, 0
    for alarms, to, step in zip(alarms_switch, second, at):
        before = [a for a in alarms if a[0] <= step]
        after = [a for a in alarms if a[0] > step]
        early += bool(before)
        alarmed += bool(after)
        reaching = [a for a in after if a[2] == to]
        if reaching:
            detected += 1
            delays.append(reaching[0][0] - step)
            first_right += after[0][2] == to
    false = sum(bool(a) for a in alarms_still)
    n = len(alarms_switch)
    return {"detected": detected / n, "first_alarm_right": first_right / n,
            "median_delay": float(np.median(delays)) if delays else float("inf"),
            "p90_delay": float(np.percentile(delays, 90)) if delays else float("inf"),
            "early_alarms": early / n, "alarmed": alarmed / n,
            "false_alarms": false / max(len(alarms_still), 1),
            **({} if final is None else
               {"final_right": float(np.mean([f == b for f, b in zip(final, second)]))})}


def print_failures(first, second, at, alarms) -> None:
    for a, b, step, found in zip(first, second, at, alarms):
        if not any(s > step and to == b for s, _, to in found):
            print(f"  not detected: {a}->{b} at {step}: "
                  + (", ".join(f"{f}->{to} at {s}" for s, f, to in found) or "no alarm"))


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        epilog="example (the documented figures): python bench/bench_switch.py --full "
               "--strengths RND_ZIGZAG=1 --threshold 9")
    parser.add_argument("--runs", type=int, default=25, help="runs of each kind (25)")
    parser.add_argument("--full", action="store_true",
                        help="the documented size: 100 runs of each kind")
    parser.add_argument("--adapt", type=float, default=DEFAULT_ADAPT,
                        help="the models' adaptive-count weight (default: the model default, "
                             "as recognize uses it; 0 = no adaptation)")
    parser.add_argument("--model", choices=("mixture", "chain"), default="mixture",
                        help="the behaviour models: chain mixtures (default, what train "
                             "writes) or one context chain (recency,x,parity; the model before)")
    parser.add_argument("--evidence", choices=("fixed", "adaptive"), default="fixed",
                        help="the detector's per-step log-likelihoods: the models' fixed part "
                             "(default, as recognize uses it) or the adaptive predictions")
    parser.add_argument("--margin", type=float, default=DEFAULT_MARGIN,
                        help=f"nats a look-alike must lead before a correction "
                             f"({DEFAULT_MARGIN:g}; 1e9 = no corrections)")
    parser.add_argument("--naming", choices=("restart", "fixed"), default="restart",
                        help="name segments by the adaptive models restarted at the change "
                             "point (default) or by the segment's fixed sums (the rule before)")
    for flag, text, default in (
            ("name-first", "name the first segment by the adaptive models too", False),
            ("debias", "subtract the fixed models' steady lead over the label", False),
            ("veto", "drop an alarm whose segment the namer still gives the label", True)):
        parser.add_argument(f"--{flag}", action=argparse.BooleanOptionalAction,
                            default=default, help=f"with --naming restart: {text} (default: "
                                                  f"{'yes' if default else 'no'})")
    parser.add_argument("--glr", default="", metavar="EVERY,WINDOW",
                        help="with --naming restart: add the GLR test, fresh adaptive models "
                             "started every EVERY steps, each for WINDOW steps (default: off)")
    parser.add_argument("--glr-thresholds", default="4,6,8,10,12,16,20,25",
                        help="GLR thresholds tried on validation, smallest first (the CUSUM "
                             "threshold is chosen first, without the GLR)")
    parser.add_argument("--glr-reference", choices=("best", "label", "fresh"), default="best",
                        help="the GLR's no-change hypothesis: the best adaptive model through "
                             "the window (default), the segment's label through it, or the "
                             "label's fresh model since tau")
    parser.add_argument("--settle", type=int, default=DEFAULT_SETTLE, metavar="STEPS",
                        help=f"the first segment's label follows its winner silently for "
                             f"STEPS steps, then only alarms change it ({DEFAULT_SETTLE}; -1: "
                             f"silently throughout, the rule before)")
    parser.add_argument("--flip-margin", type=float, default=math.inf,
                        help="after --settle, report a change of the first segment's winner "
                             "by this lead (nats) as a switch (default inf: never)")
    parser.add_argument("--confirm", type=int, default=None, metavar="STEPS",
                        help=f"an alarm waits STEPS steps after the CUSUM crosses, then the "
                             f"namer must still name another behaviour ({DEFAULT_CONFIRM}; 0: "
                             f"alarm at once, the rule before; with --naming restart)")
    parser.add_argument("--train-maps", type=int, default=TRAIN_MAPS, metavar="N",
                        help=f"fit the models on N random maps besides the six training maps "
                             f"({TRAIN_MAPS}; 0: the six alone, the recognition experiment's "
                             f"training set)")
    parser.add_argument("--threshold", type=float, default=None, metavar="NATS",
                        help="use this CUSUM threshold instead of choosing one on the "
                             "validation runs (e.g. recognize's default, "
                             f"{DEFAULT_THRESHOLD:g})")
    parser.add_argument("--validation-only", action="store_true",
                        help="stop after the validation runs (for choosing a variant)")
    parser.add_argument("--failures", action="store_true",
                        help="list the test runs not detected (switch, alarms)")
    parser.add_argument("--strengths", default="", metavar="NAME=VALUE,..",
                        help="per-behaviour strengths (default: the model default for all)")
    args = parser.parse_args()
    if args.train_maps < 0 or (args.confirm or 0) < 0 or (args.threshold is not None
                                                   and not args.threshold > 0):
        parser.error("--train-maps and --confirm must be >= 0, --threshold > 0")
    if args.full:
        args.runs = 100
    strengths = {}
    for item in filter(None, (i.strip() for i in args.strengths.split(","))):
        name, _, value = item.partition("=")
        try:
            strengths[name.strip().upper()] = float(value)
        except ValueError:
            parser.error(f"--strengths {item!r}: use NAME=VALUE")
        if name.strip().upper() not in STRATEGY_NAMES or not strengths[name.strip().upper()] > 0:
            parser.error(f"--strengths {item!r}: NAME is one of {', '.join(STRATEGY_NAMES)} "
                         f"and VALUE > 0")
    adaptive = args.evidence == "adaptive"
    started = time.perf_counter()
    train = training_set(args.train_maps)
    if args.model == "mixture":
        models = fit_mixtures(train, None, strengths, adapt=args.adapt)
    else:
        models = fit_models(train, DEFAULT_CONTEXTS, strengths, adapt=args.adapt)
    labels = [m.label for m in models]
    rule = ({} if args.naming == "fixed" else
            {"models": models, "name_first": args.name_first, "debias": args.debias,
             "veto": args.veto})
    rule.update(settle=None if args.settle < 0 else args.settle, flip_margin=args.flip_margin)
    if args.confirm is None:
        args.confirm = DEFAULT_CONFIRM if args.naming == "restart" else 0
    if args.confirm and args.naming != "restart":
        parser.error("--confirm needs --naming restart (0 turns it off)")
    rule["confirm"] = args.confirm
    scored = {}
    for kind in ("validation", "test"):
        switch_traces, first, second, at = runs(kind, args.runs, True)
        still_traces, still_first, _, _ = runs(kind, args.runs, False)
        scored[kind] = (context_log_proba(models, switch_traces, adaptive), second, at,
                        context_log_proba(models, still_traces, adaptive), switch_traces,
                        still_traces, first, still_first)

    glr = None
    if args.glr:
        if args.naming != "restart":
            parser.error("--glr needs --naming restart")
        try:
            glr = tuple(int(v) for v in args.glr.split(","))
            assert len(glr) == 2
        except (ValueError, AssertionError):
            parser.error("--glr EVERY,WINDOW: two integers")

    def evaluate(kind, threshold, glr_threshold=None):
        lp_switch, second, at, lp_still, switch_traces, still_traces = scored[kind][:6]
        extra = ({} if glr_threshold is None else
                 {"glr": glr, "glr_threshold": glr_threshold,
                  "glr_reference": args.glr_reference})
        alarms, final = detect(lp_switch, labels, threshold, args.margin,
                               traces=switch_traces, **rule, **extra)
        still, _ = detect(lp_still, labels, threshold, args.margin, traces=still_traces,
                          **rule, **extra)
        return score(alarms, second, at, still, final), alarms, still

    chosen = THRESHOLDS[-1] if args.threshold is None else args.threshold
    print("validation runs " + ("(threshold choice):" if args.threshold is None else
                                f"(threshold {args.threshold:g}, given):"))
    for threshold in THRESHOLDS if args.threshold is None else [args.threshold]:
        figures, _, _ = evaluate("validation", threshold)
        print(f"  threshold {threshold:5.1f} nats: " + ", ".join(
            f"{k} {v:.3g}" for k, v in figures.items()))
        if figures["false_alarms"] <= 0.02:
            chosen = threshold
            break
    chosen_glr = None
    if glr is not None:
        candidates = [float(v) for v in args.glr_thresholds.split(",")]
        chosen_glr = candidates[-1]
        for glr_threshold in candidates:
            figures, _, _ = evaluate("validation", chosen, glr_threshold)
            print(f"  + GLR {glr} threshold {glr_threshold:5.1f} nats: " + ", ".join(
                f"{k} {v:.3g}" for k, v in figures.items()))
            if figures["false_alarms"] <= 0.02:
                chosen_glr = glr_threshold
                break
    if args.validation_only:
        if args.failures:
            _, alarms, still = evaluate("validation", chosen, chosen_glr)
            _, second, at, _, _, _, first, still_first = scored["validation"]
            print_failures(first, second, at, alarms)
            for a, found in zip(still_first, still):
                if found:
                    print(f"  false alarm: {a}: "
                          + ", ".join(f"{f}->{to} at {s}" for s, f, to in found))
        print(f"_{time.perf_counter() - started:.1f} s_ (validation only)")
        return 0
    figures, alarms, _ = evaluate("test", chosen, chosen_glr)
    print(f"test runs ({args.runs} switching, {args.runs} not), threshold {chosen:g} nats"
          + ("" if chosen_glr is None else f", GLR {glr} threshold {chosen_glr:g} nats")
          + ": " + ", ".join(f"{k} {v:.3g}" for k, v in figures.items()))
    _, second, at, _, switch_traces, _, first, _ = scored["test"]
    if args.failures:
        print_failures(first, second, at, alarms)
    segments = [Trace(t.percepts[a:], t.actions[a:]) for t, a in zip(switch_traces, at)]
    named = np.mean([labels[int(np.argmax(rows.sum(axis=1)))] == to for rows, to in
                     zip(context_log_proba(models, segments), second)])
    print(f"segment_named {named:.3g} (the adaptive recognizer on the steps after the true "
          f"switch alone: a ceiling on naming B)")
    print(f"_{time.perf_counter() - started:.1f} s_")
    ok = (figures["detected"] >= 0.95 and figures["median_delay"] <= 100
          and figures["false_alarms"] <= 0.05)
    print("PASS" if ok else "MISS: targets are detection >= 0.95, median delay <= 100, "
                            "false alarms <= 0.05")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
