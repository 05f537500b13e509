"""Recognition on the continuous differential-drive world (issue 9, part 5).

The grid experiment's protocol on :mod:`roomba_sim.diff_drive`: each strategy of
:mod:`roomba_sim.diff_strategies` runs 3000 steps on each of the six seeded training worlds
(the runs recorded in ``bags/diff_drive/``); the test set is every strategy on 100 held-out
random worlds (world seeds from their own stream, never a training seed). Runs go through the
vectorised engine (:class:`roomba_sim.diff_drive.BatchEngine`, checked against IR-SIM in
``test_diff_drive.py``), and every step becomes symbols of an observation alphabet
(:mod:`lfo_recognizer.alphabets`, the ``diff_drive`` preset by default: 24 percepts, 7
actions) as it is simulated, so no scan is kept.

Start poses (``starts``): ``"fixed"`` (the default, as the bags: every run starts at (1, 19)
facing east) or ``"random"``: every validation and test world gets a seeded random pose
(:func:`roomba_sim.diff_drive.random_start`: at least 1 m from every rectangle, a uniform
heading) that all six strategies share, and the training set is ``train_starts`` runs per
training world and strategy, each from its own random pose. Those training runs are
simulated, not read from ``bags/diff_drive/``: 16 a world would be 576 bags (docs/diff_drive.md,
"Start poses").

Steps to decision: for a test trace, the first step after which the label of the smallest
running risk R(x_1..t) never changes again (a trace whose final label is wrong has no
decision; its steps count as the whole trace in the median).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from lfo_recognizer.alphabets import Alphabet, load_alphabet
from lfo_recognizer.pfa import PFA
from lfo_recognizer.recognition import DEFAULT_SEED, derive_seeds
from lfo_recognizer.traces import Trace, first_state_index, memory_states
from roomba_sim.diff_batch import ContinuousResult, simulate_continuous
from roomba_sim.diff_drive import (
    ANGLE_INCREMENT,
    ANGLE_MIN,
    DEFAULT_OBSTACLES,
    N_BEAMS,
    RANGE_MAX,
    TRAINING_SEEDS,
    World,
    random_world,
    with_random_starts,
)
from roomba_sim.diff_strategies import SENSE_RANGE, STRATEGY_NAMES
from roomba_sim.errors import LfoError

DEFAULT_STEPS = 3000
DEFAULT_TEST_WORLDS = 100
#: randomness streams of this experiment (the grid's use 0-4)
WORLD_STREAM, TRAINING_STREAM, TEST_STREAM = 20, 21, 22
#: the context model's validation worlds and their robots (seeds disjoint from the test's)
VALIDATION_WORLD_STREAM, VALIDATION_AGENT_STREAM = 23, 24
#: validation worlds x steps the context model is selected on (selection fits and scores
#: about 90 candidate models on them: 48 worlds take about 3 min at load 2)
DEFAULT_VALIDATION_WORLDS, DEFAULT_VALIDATION_STEPS = 48, 3000
#: the hyper-parameter grid searched after the contexts on this world: the grid world's
#: (``context_select.GRID``, 0.5/2 x 0.3/1 x 0.3/1) widened with strength 8 and adapt 3
#: (the continuous robot's long contexts are sparse for its random strategies)
DIFF_DRIVE_GRID = {"strength": (0.5, 2.0, 8.0), "adapt": (0.3, 1.0, 3.0),
                   "population": (0.3, 1.0)}
#: start poses (module doc); the streams of the random poses of the validation and training
#: worlds (the first and second seed of one stream), of the test worlds, and of the robots of
#: the training runs when a training world has more than one start. lfo_cloner.diff_drive's
#: streams 30-34 are drawn with other seeds (seed + model) or offsets, so no generator is
#: shared.
STARTS = ("fixed", "random")
START_STREAM, TRAINING_ROBOT_STREAM, TEST_START_STREAM = 29, 30, 31
#: training runs per training world and strategy with random starts (64 gave no more than 16
#: on validation: docs/diff_drive.md, "Random start poses on the test worlds")
DEFAULT_TRAIN_STARTS = 16
#: The context model's contexts and hyper-parameters that this experiment selected on the
#: diff-drive validation worlds (docs/results/diff_drive_recognition.json, "context_selection";
#: seeds disjoint from the test worlds; a test checks they agree): the demo's act 3 and the
#: cloning experiment's CTX clone use them.
DIFF_DRIVE_CONTEXTS = ("y1", "d3", "long_prev2_run", "x1")
DIFF_DRIVE_CONTEXT_PARAMS = {"strength": 8.0, "adapt": 0.3, "population": 0.3}
#: the run n-gram classifier (:mod:`lfo_recognizer.run_grams`): its hyper-parameters and its
#: random-start training runs per training world and strategy, chosen on the random-start
#: validation worlds by ``tools/run_gram_select.py`` (the lowest validation log-loss)
RUN_GRAM_PARAMS = {"n_max": 7, "C": 300.0, "run_cap": 48}
RUN_GRAM_TRAIN_STARTS = 64


def diff_drive_training_seeds(seed: int = DEFAULT_SEED) -> list[int]:
    """Robot seeds of the 36 training runs; run 6 s + m is strategy s in training world m."""
    return derive_seeds(seed, len(STRATEGY_NAMES) * len(TRAINING_SEEDS), TRAINING_STREAM)


def test_world_seeds(seed: int = DEFAULT_SEED, n_worlds: int = DEFAULT_TEST_WORLDS) -> list[int]:
    """Seeds of the held-out test worlds (disjoint from the training worlds')."""
    seeds = derive_seeds(seed, n_worlds, WORLD_STREAM)
    assert not set(seeds) & set(TRAINING_SEEDS)
    return seeds


class BatchObserver:
    """``observe(ranges, v, w) -> (x, y)`` for many robots: the alphabet's symbols.

    Percepts: the alphabet's sectors over this lidar's layout (its own
    :meth:`Alphabet.membership`), each sector's nearest reading against its thresholds, as
    :meth:`Alphabet.percept` computes for one LaserScan (float32 angles;
    ``test_diff_drive_recognition.py`` checks they agree, and that a bag's trace equals the
    training run). Actions: :meth:`Alphabet.action` itself, robot by robot.
    """

    def __init__(self, alphabet: Alphabet):
        self.alphabet = alphabet
        # the angles a LaserScan carries (float32), as every reader of the real messages
        # sees them: a beam on a sector's edge falls where it falls for the recognizer
        self.membership = alphabet.membership(N_BEAMS, float(np.float32(ANGLE_MIN)),
                                              float(np.float32(ANGLE_INCREMENT)))
        self.beams = [np.flatnonzero(self.membership[:, i])
                      for i in range(self.membership.shape[1])]
        levels = [s.levels for s in alphabet.sectors]
        self.radix = np.cumprod([1] + levels[:-1]).astype(np.int64)
        width = max(len(s.thresholds) for s in alphabet.sectors)
        self.thresholds = np.full((len(levels), width), -np.inf)
        for i, s in enumerate(alphabet.sectors):
            self.thresholds[i, : len(s.thresholds)] = s.thresholds
        self.max_threshold = float(max(max(s.thresholds) for s in alphabet.sectors))
        self._actions: dict[tuple[float, float], int] = {}

    def percepts(self, ranges: np.ndarray) -> np.ndarray:
        r = np.asarray(ranges, dtype=np.float64)
        # the nearest reading of each sector's beams (+inf for a sector without beams)
        minima = np.stack([r[:, beams].min(axis=1) if beams.size else np.full(len(r), np.inf)
                           for beams in self.beams], axis=1)                  # (n, S)
        levels = (minima[:, :, None] <= self.thresholds[None]).sum(axis=2)
        return levels @ self.radix

    def actions(self, v: np.ndarray, w: np.ndarray) -> np.ndarray:
        out = np.empty(len(v), dtype=np.int64)
        for i, key in enumerate(zip(v.tolist(), w.tolist())):
            code = self._actions.get(key)
            if code is None:
                code = self._actions[key] = self.alphabet.action(key[0], 0.0, key[1])
            out[i] = code
        return out

    def __call__(self, ranges, v, w):
        return self.percepts(ranges), self.actions(v, w)


def observe_commands(ranges, v, w):
    """An observer that keeps no symbols (for runs where only the commands matter)."""
    zeros = np.zeros(len(v), dtype=np.int64)
    return zeros, zeros


def _runs(worlds, strategies, steps, seeds, alphabet, progress=None) -> ContinuousResult:
    observer = BatchObserver(alphabet)
    sense = max(SENSE_RANGE, observer.max_threshold) + 0.1
    if sense >= RANGE_MAX:
        sense = RANGE_MAX
    return simulate_continuous(worlds, strategies, steps, seeds, observer, sense_range=sense,
                               progress=progress)


def _bar(description: str, progress: bool, total: int | None = None, unit: str = "step"):
    """A tqdm bar on stderr for one phase of the experiment (a no-op unless ``progress``)."""
    import sys

    from tqdm import tqdm

    return tqdm(total=total, desc=description, unit=unit, file=sys.stderr, leave=False,
                disable=not progress)


def check_starts(starts: str, train_starts: int = 1) -> None:
    """One clear error for an unknown start protocol or a training-start count it cannot use."""
    if starts not in STARTS:
        raise LfoError(f"starts={starts!r} is not one of {', '.join(STARTS)}")
    if train_starts < 1 or (starts == "fixed" and train_starts != 1):
        raise LfoError(f"train_starts={train_starts}: the fixed start has one training run per "
                       f"world and strategy; random starts need at least 1")


def add_start_arguments(parser) -> None:
    """``--starts`` and ``--train-starts`` of both experiments' ``--world diff_drive``."""
    import argparse

    parser.add_argument("--starts", choices=STARTS, default="fixed",
                        help="diff_drive: start poses: fixed (1, 19, east, as the bags) or "
                             "random per world (training runs then simulated, not the bags)")
    parser.add_argument("--train-starts", type=int, metavar="K", default=argparse.SUPPRESS,
                        help="diff_drive with --starts random: training runs per training "
                             f"world and strategy (default {DEFAULT_TRAIN_STARTS})")


def starts_of(args) -> tuple[str, int]:
    """(starts, train_starts) of parsed :func:`add_start_arguments` options, checked."""
    starts = getattr(args, "starts", None) or "fixed"
    given = getattr(args, "train_starts", None)
    if starts == "fixed" and given is not None:
        raise LfoError("--train-starts needs --starts random (the fixed start has one training "
                       "run per world and strategy: the bags)")
    if given is not None and given < 1:
        raise LfoError(f"--train-starts must be at least 1, not {given}")
    train_starts = given or (DEFAULT_TRAIN_STARTS if starts == "random" else 1)
    check_starts(starts, train_starts)
    return starts, train_starts


def training_runs(steps: int = DEFAULT_STEPS, seed: int = DEFAULT_SEED,
                  alphabet: Alphabet | str = "diff_drive", starts: str = "fixed",
                  train_starts: int = 1, progress=None) -> ContinuousResult:
    """The training runs, strategy-major: with the fixed start the 36 of ``bags/diff_drive/``;
    with random starts ``train_starts`` per training world and strategy (world-major within a
    strategy), each from its own random pose."""
    check_starts(starts, train_starts)
    alphabet = load_alphabet(alphabet)
    worlds = [random_world(w) for _ in STRATEGY_NAMES for w in TRAINING_SEEDS
              for _ in range(train_starts)]
    names = [s for s in STRATEGY_NAMES for _ in range(len(TRAINING_SEEDS) * train_starts)]
    robots = diff_drive_training_seeds(seed)
    if starts == "random":
        worlds = with_random_starts(worlds, derive_seeds(seed, 2, START_STREAM)[1])
        if train_starts > 1:
            robots = derive_seeds(seed, len(names), TRAINING_ROBOT_STREAM)
    return _runs(worlds, names, steps, robots, alphabet, progress)


def held_out_worlds(n_worlds: int = DEFAULT_TEST_WORLDS, seed: int = DEFAULT_SEED,
                    obstacles: int = DEFAULT_OBSTACLES, starts: str = "fixed",
                    first_world: int = 0) -> list[World]:
    """The held-out test worlds, with their start poses (the recognition and cloning
    experiments' both): worlds ``first_world`` .. ``first_world + n_worlds - 1`` of the test
    streams, so ``first_world=100`` is a second test set, disjoint from the default one, and
    each world is the same whichever range it is drawn in."""
    check_starts(starts)
    check_first_world(first_world, n_worlds)
    seeds = test_world_seeds(seed, first_world + n_worlds)
    worlds = [random_world(w, obstacles) for w in seeds]
    if starts == "random":
        worlds = with_random_starts(worlds, derive_seeds(seed, 1, TEST_START_STREAM)[0])
    return worlds[first_world:]


#: the validation worlds are checked disjoint from this many first test worlds
CHECKED_TEST_WORLDS = 1000


def check_first_world(first_world: int, n_worlds: int = DEFAULT_TEST_WORLDS) -> None:
    """A later test set, worlds ``first_world`` .. ``first_world + n_worlds - 1``, must lie
    among the first :data:`CHECKED_TEST_WORLDS` (the ones the validation worlds are checked
    disjoint from); the default set (``first_world`` 0) is any number of worlds, as before."""
    if first_world < 0 or (first_world > 0
                           and first_world + n_worlds > CHECKED_TEST_WORLDS):
        raise LfoError(f"--first-world {first_world} with {n_worlds} worlds: the test worlds "
                       f"must lie in 0..{CHECKED_TEST_WORLDS - 1}, so give at most "
                       f"{CHECKED_TEST_WORLDS - n_worlds}")


def validation_worlds(n_worlds: int = DEFAULT_VALIDATION_WORLDS, seed: int = DEFAULT_SEED,
                      starts: str = "fixed") -> list[World]:
    """The validation worlds (default obstacles), with their start poses."""
    check_starts(starts)
    worlds = [random_world(w) for w in validation_world_seeds(seed, n_worlds)]
    if starts == "random":
        worlds = with_random_starts(worlds, derive_seeds(seed, 1, START_STREAM)[0])
    return worlds


def test_runs(n_worlds: int = DEFAULT_TEST_WORLDS, steps: int = DEFAULT_STEPS,
              seed: int = DEFAULT_SEED, obstacles: int = DEFAULT_OBSTACLES,
              alphabet: Alphabet | str = "diff_drive", starts: str = "fixed", progress=None,
              first_world: int = 0) -> ContinuousResult:
    """Every strategy on every test world; robot ``s * n_worlds + i`` is strategy s on world i
    (with random starts all six from world i's one random pose). With ``first_world`` the
    worlds of :func:`held_out_worlds`, and each robot is the one it would be in a run of the
    first ``first_world + n_worlds`` worlds."""
    alphabet = load_alphabet(alphabet)
    worlds = held_out_worlds(n_worlds, seed, obstacles, starts, first_world)
    all_worlds = [w for _ in STRATEGY_NAMES for w in worlds]
    names = [s for s in STRATEGY_NAMES for _ in worlds]
    total = first_world + n_worlds
    every = derive_seeds(seed, len(STRATEGY_NAMES) * total, TEST_STREAM)
    seeds = [every[s * total + first_world + i] for s in range(len(STRATEGY_NAMES))
             for i in range(n_worlds)]
    return _runs(all_worlds, names, steps, seeds, alphabet, progress)


def validation_world_seeds(seed: int = DEFAULT_SEED,
                           n_worlds: int = DEFAULT_VALIDATION_WORLDS) -> list[int]:
    """Seeds of the context model's validation worlds: disjoint from the training worlds and
    from the first 1000 test-world seeds (checked)."""
    seeds = derive_seeds(seed, n_worlds, VALIDATION_WORLD_STREAM)
    held_out = (set(test_world_seeds(seed, max(CHECKED_TEST_WORLDS, n_worlds)))
                | set(TRAINING_SEEDS))
    if set(seeds) & held_out:
        raise LfoError("validation world seeds overlap the test or training worlds; choose "
                       "another seed")
    return seeds


def validation_runs(n_worlds: int = DEFAULT_VALIDATION_WORLDS,
                    steps: int = DEFAULT_VALIDATION_STEPS, seed: int = DEFAULT_SEED,
                    alphabet: Alphabet | str = "diff_drive", starts: str = "fixed",
                    progress=None) -> tuple[ContinuousResult, dict]:
    """Every strategy on the validation worlds (default obstacles), and their record."""
    alphabet = load_alphabet(alphabet)
    world_seeds = validation_world_seeds(seed, n_worlds)
    worlds = validation_worlds(n_worlds, seed, starts)
    all_worlds = [w for _ in STRATEGY_NAMES for w in worlds]
    names = [s for s in STRATEGY_NAMES for _ in worlds]
    robot_seeds = derive_seeds(seed, len(all_worlds), VALIDATION_AGENT_STREAM)
    record = {"seed": seed, "world_stream": VALIDATION_WORLD_STREAM,
              "agent_stream": VALIDATION_AGENT_STREAM, "worlds": n_worlds, "steps": steps,
              "obstacles": DEFAULT_OBSTACLES, "starts": starts,
              "world_seeds": [int(w) for w in world_seeds],
              "disjoint_from_test_and_training_worlds": True}
    return _runs(all_worlds, names, steps, robot_seeds, alphabet, progress), record


def traces_by_strategy(runs: ContinuousResult, alphabet: Alphabet) -> dict[str, list[Trace]]:
    n = len(runs.percepts) // len(STRATEGY_NAMES)
    return {name: [Trace(runs.percepts[s * n + i], runs.actions[s * n + i],
                         alphabet.n_percepts, alphabet.n_actions) for i in range(n)]
            for s, name in enumerate(STRATEGY_NAMES)}


def running_log_probability(pfa: PFA, percepts: np.ndarray, actions: np.ndarray,
                            score: str = "joint") -> np.ndarray:
    """(n, m) log P of every prefix x_1..t of n traces (Eq. 5's numerator, t = 1..m; 0 for
    the prefix before Models 2-3 have a state); ``score="policy"``: Σ log P(y_t | q_t)."""
    off = first_state_index(pfa.model)
    q = memory_states(percepts, actions, pfa.model, pfa.n_percepts_, pfa.n_actions_)
    terms = np.zeros(percepts.shape)
    if score == "policy":
        terms[:, off:] = np.log(pfa.action_proba_[q, actions[:, off:]])
        return np.cumsum(terms, axis=1)
    terms[:, off] = pfa.initial_log_prob_[q[:, 0]]
    terms[:, off + 1:] = pfa.transition_log_prob_[q[:, :-1], actions[:, off:-1],
                                                  percepts[:, off + 1:]]
    return np.cumsum(terms, axis=1)


@dataclass
class Decisions:
    """Per test trace: the final label (index) and the step from which it never changes."""

    labels: np.ndarray     # (n,) index of the PFA with the smallest risk over the trace
    steps: np.ndarray      # (n,) 1-based step of the decision


def decisions(pfas: Sequence[PFA], percepts: np.ndarray, actions: np.ndarray,
              score: str = "joint") -> Decisions:
    """Running minimum-risk labels of every trace and when each settles."""
    m = percepts.shape[1]
    # risk R = -log P / t: the argmin over PFAs of -log P / t is the argmax of log P
    log_p = np.stack([running_log_probability(p, percepts, actions, score) for p in pfas])
    winner = log_p.argmax(axis=0)                                    # (n, m)
    changed = winner[:, 1:] != winner[:, :-1]
    last_change = np.where(changed.any(axis=1),
                           m - 1 - np.argmax(changed[:, ::-1], axis=1), 0)
    return Decisions(labels=winner[:, -1], steps=last_change + 1)


def identifiable_steps(percepts: np.ndarray, actions: np.ndarray, n_groups: int) -> np.ndarray:
    """A lower bound on any recogniser's steps to decision, per trace: (n_groups, n_worlds).

    Trace g * n_worlds + i is behaviour g in world i. Two behaviours that start in the same
    world and have produced the same symbols (x_1, y_1 .. x_t, y_t) so far cannot be told
    apart at step t, so a trace's label settles (for the right reason) no earlier than the
    first step at which its prefix differs from every other behaviour's in that world
    (1-based; m + 1 if it never does). One trace of a group sharing a prefix can still be
    "decided" earlier, when the shared prefix's label happens to be its own.
    """
    n, m = actions.shape
    n_worlds = n // n_groups
    x = np.asarray(percepts).reshape(n_groups, n_worlds, m)
    y = np.asarray(actions).reshape(n_groups, n_worlds, m)
    bound = np.ones((n_groups, n_worlds), dtype=np.int64)
    for g in range(n_groups):
        for h in range(n_groups):
            if h == g:
                continue
            differs = (x[g] != x[h]) | (y[g] != y[h])                  # (n_worlds, m)
            first = np.where(differs.any(axis=1), differs.argmax(axis=1) + 1, m + 1)
            bound[g] = np.maximum(bound[g], first)
    return bound


@dataclass
class MethodResult:
    """One recognition method on the test set."""

    name: str
    mean_risk: np.ndarray          # (method's model m, true strategy n), bits
    confusion: np.ndarray          # (recognised m, true n)
    decision_steps: np.ndarray     # (n_strategies, n_worlds), m + 1 when finally wrong

    def to_json(self) -> dict:
        correct = self.decision_steps
        return {"name": self.name, "mean_risk": self.mean_risk.round(6).tolist(),
                "confusion": self.confusion.round(6).tolist(),
                "recognition_rate": np.diag(self.confusion).round(6).tolist(),
                "decision_steps_median": float(np.median(correct)),
                "decision_steps_median_per_strategy":
                    np.median(correct, axis=1).tolist()}


def evaluate_pfas(name: str, pfas: Sequence[PFA], test: ContinuousResult,
                  n_worlds: int, score: str = "joint") -> MethodResult:
    """Table 2/3 analogues and steps to decision of one set of PFAs (one per strategy)."""
    from lfo_recognizer.recognition import recognition_tables

    tables = recognition_tables(pfas, test, n_worlds, score)
    d = decisions(pfas, test.percepts, test.actions, score)
    k = len(pfas)
    truth = np.repeat(np.arange(k), n_worlds)
    m = test.percepts.shape[1]
    steps = np.where(d.labels == truth, d.steps, m + 1).reshape(k, n_worlds)
    return MethodResult(name, tables.mean_risk, tables.confusion, steps)


def evaluate_context(train: dict[str, list[Trace]], test: ContinuousResult, n_worlds: int,
                     alphabet: Alphabet, name: str = "context model", contexts=None,
                     params: dict | None = None) -> MethodResult:
    """The context model (:mod:`lfo_recognizer.context`; by default its contexts and
    hyper-parameters selected on the grid's validation maps) as one more method: one model
    per strategy, the population prior from all strategies' training traces."""
    from lfo_recognizer.context import DEFAULT_CONTEXTS, ContextModel, context_log_proba

    everything = [t for s in STRATEGY_NAMES for t in train[s]]
    population = ContextModel(contexts or DEFAULT_CONTEXTS, **(params or {})
                              ).counts_of(everything)
    models = [ContextModel(contexts or DEFAULT_CONTEXTS, label=s, alphabet=alphabet,
                           **(params or {})).fit(train[s], background=population)
              for s in STRATEGY_NAMES]
    k, m = len(models), test.percepts.shape[1]
    traces = [Trace(x, y, alphabet.n_percepts, alphabet.n_actions)
              for x, y in zip(test.percepts, test.actions)]
    log_p = np.stack([np.cumsum(row, axis=1) for row in context_log_proba(models, traces)],
                     axis=1)                                          # (k models, n, m)
    risks = (-log_p[:, :, -1] / m / np.log(2)).reshape(k, k, n_worlds)
    winners = risks.argmin(axis=0)
    confusion = np.stack([(winners == j).mean(axis=1) for j in range(k)])
    winner = log_p.argmax(axis=0)
    changed = winner[:, 1:] != winner[:, :-1]
    last = np.where(changed.any(axis=1), m - 1 - np.argmax(changed[:, ::-1], axis=1), 0)
    truth = np.repeat(np.arange(k), n_worlds)
    steps = np.where(winner[:, -1] == truth, last + 1, m + 1).reshape(k, n_worlds)
    return MethodResult(name, risks.mean(axis=2), confusion, steps)


def evaluate_run_grams(train: dict[str, list[Trace]], test: ContinuousResult, n_worlds: int,
                       alphabet: Alphabet, name: str = "run n-gram classifier",
                       params: dict | None = None) -> MethodResult:
    """The run n-gram classifier fitted on ``train``, on the test runs. ``mean_risk`` is its
    mean -log2 P(strategy | trace); steps to decision come from its decisions after each
    completed run (:meth:`RunGramClassifier.running_log_proba`, whose last row is the whole
    trace's)."""
    from lfo_recognizer.run_grams import RunGramClassifier

    traces = [t for s in STRATEGY_NAMES for t in train[s]]
    labels = [s for s in STRATEGY_NAMES for _ in train[s]]
    model = RunGramClassifier(**(params or RUN_GRAM_PARAMS)).fit(traces, labels)
    order = [model.classes_.index(s) for s in STRATEGY_NAMES]
    k, m = len(STRATEGY_NAMES), test.percepts.shape[1]
    truth = np.repeat(np.arange(k), n_worlds)
    log_p = np.empty((len(truth), k))
    steps = np.empty(len(truth), dtype=np.int64)
    for i, (x, y) in enumerate(zip(test.percepts, test.actions)):
        at, running = model.running_log_proba(Trace(x, y, alphabet.n_percepts,
                                                    alphabet.n_actions))
        log_p[i] = running[-1, order]
        right = running.argmax(axis=1) == order[truth[i]]
        # the first decision of the final streak of right ones (none: finally wrong)
        wrong_after = np.flatnonzero(~right)
        first = 0 if wrong_after.size == 0 else wrong_after[-1] + 1
        steps[i] = at[first] if right[-1] else m + 1
    risks = (-log_p.T / np.log(2)).reshape(k, k, n_worlds)
    winners = log_p.argmax(axis=1).reshape(k, n_worlds)
    confusion = np.stack([(winners == j).mean(axis=1) for j in range(k)])
    return MethodResult(name, risks.mean(axis=2), confusion, steps.reshape(k, n_worlds))


def select_context(train: dict[str, list[Trace]], seed: int, alphabet: Alphabet,
                   n_worlds: int = DEFAULT_VALIDATION_WORLDS,
                   steps: int = DEFAULT_VALIDATION_STEPS, starts: str = "fixed",
                   progress: bool = False):
    """The grid's rule (:func:`lfo_recognizer.context_select.select`: greedy forward
    selection, then the hyper-parameter grid, on the recogniser's validation log-loss) on
    diff-drive validation worlds, over :data:`~lfo_recognizer.context.DIFF_DRIVE_FEATURES`,
    with :data:`DIFF_DRIVE_GRID` for the hyper-parameters.
    Returns (Selection, validation record)."""
    from lfo_recognizer.context import DIFF_DRIVE_FEATURES
    from lfo_recognizer.context_select import select

    with _bar(f"validation: {6 * n_worlds} runs", progress, steps) as bar:
        runs, record = validation_runs(n_worlds, steps, seed, alphabet, starts, bar)
    validation = traces_by_strategy(runs, alphabet)
    record["grid"] = {k: list(v) for k, v in DIFF_DRIVE_GRID.items()}
    with _bar("context selection", progress, unit="model") as bar:
        return select(train, validation, candidates=DIFF_DRIVE_FEATURES,
                      grid=DIFF_DRIVE_GRID, progress=bar), record


def run_recognition(models: Sequence[int] = (1, 2, 3), seed: int = DEFAULT_SEED,
                    n_worlds: int = DEFAULT_TEST_WORLDS, steps: int = DEFAULT_STEPS,
                    obstacles: int = DEFAULT_OBSTACLES,
                    alphabet: Alphabet | str = "diff_drive",
                    context: bool = False,
                    validation_worlds: int = DEFAULT_VALIDATION_WORLDS,
                    starts: str = "fixed", train_starts: int = 1, progress: bool = False,
                    first_world: int = 0) -> tuple[list[MethodResult], dict]:
    """Train on the six training worlds, test on ``n_worlds`` held-out ones; with ``context``,
    the context model twice: with the grid-selected defaults, and selected on
    ``validation_worlds`` diff-drive validation worlds (of at most
    :data:`DEFAULT_VALIDATION_STEPS` steps, and never longer than the test traces);
    ``starts`` and ``train_starts`` as the module doc; ``progress``: a bar per phase on
    stderr; ``first_world``: the first test world (:func:`held_out_worlds`)."""
    import time

    check_starts(starts, train_starts)
    check_first_world(first_world, n_worlds)
    alphabet = load_alphabet(alphabet)
    started = time.perf_counter()
    with _bar(f"training: {6 * len(TRAINING_SEEDS) * train_starts} runs", progress,
              steps) as bar:
        train = traces_by_strategy(training_runs(steps, seed, alphabet, starts, train_starts,
                                                 bar), alphabet)
    t_train = time.perf_counter()
    with _bar(f"test: {6 * n_worlds} runs", progress, steps) as bar:
        test = test_runs(n_worlds, steps, seed, obstacles, alphabet, starts, bar, first_world)
    t_test = time.perf_counter()
    methods, info = [], {}
    for model in models:
        pfas = [PFA(model=model, label=name, alphabet=alphabet).fit(train[name])
                for name in STRATEGY_NAMES]
        methods.append(evaluate_pfas(f"PFA Model {model}", pfas, test, n_worlds))
        methods.append(evaluate_pfas(f"PFA Model {model}, policy score", pfas, test, n_worlds,
                                     "policy"))
    selection = None
    if context:
        methods.append(evaluate_context(train, test, n_worlds, alphabet,
                                        "context model, grid-selected defaults"))
        t_select = time.perf_counter()
        if starts == "random":
            # the contexts and hyper-parameters committed from the fixed start's validation:
            # chosen before any random-start run, so a transfer test of that choice
            methods.append(evaluate_context(
                train, test, n_worlds, alphabet,
                "context model, the committed selection (fixed-start validation)",
                DIFF_DRIVE_CONTEXTS, DIFF_DRIVE_CONTEXT_PARAMS))
        selection, record = select_context(train, seed, alphabet, validation_worlds,
                                           min(steps, DEFAULT_VALIDATION_STEPS), starts,
                                           progress)
        info["select_s"] = round(time.perf_counter() - t_select, 2)
        methods.append(evaluate_context(train, test, n_worlds, alphabet,
                                        "context model, selected on diff-drive validation",
                                        selection.contexts, selection.params))
        t_grams = time.perf_counter()
        gram_train, gram_starts = train, train_starts
        if starts == "random" and train_starts != RUN_GRAM_TRAIN_STARTS:
            gram_starts = RUN_GRAM_TRAIN_STARTS
            with _bar(f"classifier training: {6 * len(TRAINING_SEEDS) * gram_starts} runs",
                      progress, steps) as bar:
                gram_train = traces_by_strategy(training_runs(
                    steps, seed, alphabet, starts, gram_starts, bar), alphabet)
        methods.append(evaluate_run_grams(gram_train, test, n_worlds, alphabet))
        info["run_grams_s"] = round(time.perf_counter() - t_grams, 2)
        info["run_grams"] = {**RUN_GRAM_PARAMS, "train_starts": gram_starts,
                             "chosen_by": "tools/run_gram_select.py on the 48 random-start "
                                          "validation worlds (streams 23/24, starts 29)"}
    info.update({"simulate_training_s": round(t_train - started, 2),
            "simulate_test_s": round(t_test - t_train, 2),
            "score_s": round(time.perf_counter() - t_test - info.get("select_s", 0)
                             - info.get("run_grams_s", 0), 2),
            "identifiable_steps": _bound_summary(identifiable_steps(
                test.percepts, test.actions, len(STRATEGY_NAMES))),
            "collisions_per_run": (test.collisions.reshape(len(STRATEGY_NAMES), -1)
                                   .mean(axis=1).round(2).tolist()),
            "alphabet": alphabet.to_dict()})
    if selection is not None:
        info["context_selection"] = {**selection.as_dict(), "validation": record}
    return methods, info


def _bound_summary(bound: np.ndarray) -> dict:
    return {"median": float(np.median(bound)),
            "median_per_strategy": np.median(bound, axis=1).tolist(),
            "share_at_most_300": round(float((bound <= 300).mean()), 4)}


def format_results(methods: Sequence[MethodResult], config: dict) -> str:
    """Markdown: per method the recognition rates, steps to decision and the confusion."""
    from lfo_recognizer.cli import markdown_table

    names = list(STRATEGY_NAMES)
    first = config.get("first_world", 0)
    out = [f"# Behaviour recognition on the diff-drive world: seed {config['seed']}, "
           f"{config['worlds']} held-out worlds, {config['steps']} steps, alphabet "
           f"{config['alphabet']}"
           + (", random start poses" if config.get("starts") == "random" else "")
           + (f", test worlds {first}-{first + config['worlds'] - 1}" if first else "") + "\n"]
    rows = [[m.name] + [f"{v:.2f}" for v in np.diag(m.confusion)]
            + [f"{np.diag(m.confusion).mean():.3f}", f"{np.median(m.decision_steps):.0f}"]
            for m in methods]
    out.append("### Recognition rate per true strategy (diagonal of the confusion), mean, "
               "median steps to decision\n")
    out.append(markdown_table(["method"] + names + ["mean", "median steps"], rows) + "\n")
    bound = config.get("identifiable_steps")
    if bound:
        per = ", ".join(f"{n} {v:.0f}" for n, v in zip(names, bound["median_per_strategy"]))
        out.append(f"Lower bound on steps to decision (the first step at which a trace's "
                   f"symbols differ from every other strategy's in the same world, "
                   f"`identifiable_steps`): median {bound['median']:.0f} ({per}); "
                   f"{100 * bound['share_at_most_300']:.0f}% of the traces are identifiable "
                   f"by step 300.\n")
    for m in methods:
        out.append(f"### {m.name}: confusion (recognised row, true column)\n")
        out.append(markdown_table(["recognised \\ true"] + names,
                                  [[names[i]] + [f"{v:.2f}" for v in m.confusion[i]]
                                   for i in range(len(names))]) + "\n")
    return "\n".join(out)


def results_to_json(methods: Sequence[MethodResult], config: dict, info: dict) -> dict:
    apart = ("context_selection", "run_grams")
    timing = {k: v for k, v in info.items() if k not in apart}
    return {"experiment": "recognition on the continuous diff-drive world (issue 9)",
            "config": config, "strategies": list(STRATEGY_NAMES), "timing": timing,
            **{k: info[k] for k in apart if k in info},
            "methods": [m.to_json() for m in methods]}


def format_selection(selection: dict) -> str:
    """What the diff-drive validation chose, and how a user trains with it."""
    v = selection["validation"]
    p = selection["params"]
    contexts = ",".join(selection["contexts"])
    params = ",".join(f"{k}={p[k]:g}" for k in ("strength", "adapt", "population"))
    return (f"### Context model selected on diff-drive validation\n\n"
            f"Greedy forward selection on the recogniser's validation log-loss (the grid's "
            f"rule, `context_select.select`, candidates `context.DIFF_DRIVE_FEATURES`, "
            f"hyper-parameter grid `diff_drive.DIFF_DRIVE_GRID`) on "
            f"{v['worlds']} validation worlds x {v['steps']} steps (seed {v['seed']}, streams "
            f"{v['world_stream']}/{v['agent_stream']}, disjoint from the test and training "
            f"worlds): contexts {' < '.join(selection['contexts'])}; {params.replace(',', ', ')} "
            f"(validation log-loss {selection['log_loss']:.4f} nats, {selection['errors']} of "
            f"{6 * v['worlds']} traces wrong).\n\n"
            f"Train with it: `train BAGS --alphabet diff_drive --contexts {contexts} "
            f"--context-params {params}`\n")


def plot_confusions(methods: Sequence[MethodResult], directory,
                    name: str = "diff_drive_confusion.png") -> list:
    """One PNG (``name`` in ``directory``) of every method's confusion matrix."""
    from pathlib import Path

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    cols = 2
    rows = (len(methods) + 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(12, 5 * rows), constrained_layout=True,
                             squeeze=False)
    for ax, m in zip(axes.ravel(), methods):
        ax.imshow(m.confusion, vmin=0, vmax=1, cmap="viridis")
        ax.set_xticks(range(6), STRATEGY_NAMES, rotation=45, ha="right")
        ax.set_yticks(range(6), STRATEGY_NAMES)
        ax.set_xlabel("true strategy")
        ax.set_ylabel("recognised as")
        ax.set_title(m.name)
        for (i, j), value in np.ndenumerate(m.confusion):
            ax.text(j, i, f"{value:.2f}", ha="center", va="center",
                    color="white" if value < 0.5 else "black", fontsize=8)
    for ax in axes.ravel()[len(methods):]:
        ax.axis("off")
    path = directory / name
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return [path]


def main(args) -> int:
    """``experiment --world diff_drive`` (the parsed arguments of experiment.py)."""
    import sys

    from lfo_recognizer.cli import write_json

    steps = args.steps or DEFAULT_STEPS
    obstacles = DEFAULT_OBSTACLES if args.obstacles is None else args.obstacles
    alphabet = load_alphabet(args.alphabet or "diff_drive")
    validation = getattr(args, "validation_maps", None) or DEFAULT_VALIDATION_WORLDS
    starts, train_starts = starts_of(args)
    methods, info = run_recognition(args.models, args.seed, args.maps, steps, obstacles,
                                    alphabet, context=getattr(args, "context", False),
                                    validation_worlds=validation, starts=starts,
                                    train_starts=train_starts,
                                    progress=not getattr(args, "quiet", False),
                                    first_world=args.first_world)
    config = {"seed": args.seed, "worlds": args.maps, "steps": steps, "obstacles": obstacles,
              "alphabet": alphabet.name,
              "training": "6 training worlds (seeds 101-106) x steps per strategy"}
    if starts == "random":
        # only here, so that the fixed start's output stays what is committed
        config.update(starts="random", train_starts=train_starts,
                      training=f"6 training worlds (seeds 101-106) x {train_starts} random "
                               f"starts x steps per strategy (simulated, not the bags)")
    if args.first_world:
        config["first_world"] = args.first_world
    print(format_results(methods, {**config,
                                   "identifiable_steps": info["identifiable_steps"]}))
    if "context_selection" in info:
        print(format_selection(info["context_selection"]))
    if "run_grams" in info:
        g = info["run_grams"]
        print(f"### Run n-gram classifier\n\nLogistic regression on TF-IDF counts of n-grams "
              f"(n <= {g['n_max']}) of the action runs (`lfo_recognizer.run_grams`), C "
              f"{g['C']:g}, exact run lengths capped at {g['run_cap']}, trained on "
              f"{g['train_starts']} run(s) per training world and "
              f"strategy; chosen by {g['chosen_by']}. Steps to decision: its decision after "
              f"each completed run.\n")
    print(f"_simulated in {info['simulate_training_s'] + info['simulate_test_s']:.1f} s, "
          f"scored in {info['score_s']:.1f} s_")
    if args.json:
        write_json(args.json, results_to_json(methods, config, info))
    if args.plots:
        name = ("diff_drive_confusion_random_starts.png" if starts == "random"
                else "diff_drive_confusion.png")
        for path in plot_confusions(methods, args.plots, name):
            print(f"wrote {path}", file=sys.stderr)
    return 0
