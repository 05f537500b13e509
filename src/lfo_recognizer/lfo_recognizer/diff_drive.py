"""Recognition on the continuous differential-drive world (issue 9, part 5).

The grid experiment's protocol on :mod:`roomba_sim.diff_drive`: each strategy of
:mod:`roomba_sim.diff_strategies` runs 3000 steps on each of the six seeded training worlds
(the runs recorded in ``bags/diff_drive/``); the test set is every strategy on 100 held-out
random worlds (world seeds from their own stream, never a training seed). Runs go through the
vectorised engine (:class:`roomba_sim.diff_drive.BatchEngine`, checked against IR-SIM in
``test_diff_drive.py``), and every step becomes symbols of an observation alphabet
(:mod:`lfo_recognizer.alphabets`, the ``diff_drive`` preset by default: 24 percepts, 7
actions) as it is simulated, so no scan is kept.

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
    random_world,
)
from roomba_sim.diff_strategies import SENSE_RANGE, STRATEGY_NAMES
from roomba_sim.sensors import sector_membership

DEFAULT_STEPS = 3000
DEFAULT_TEST_WORLDS = 100
#: randomness streams of this experiment (the grid's use 0-2)
WORLD_STREAM, TRAINING_STREAM, TEST_STREAM = 20, 21, 22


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
    :func:`~roomba_sim.sensors.sector_membership`), each sector's nearest reading against its
    thresholds, as :meth:`Alphabet.percept` computes for one scan (``test_diff_drive.py``
    checks they agree). Actions: :meth:`Alphabet.action` itself, robot by robot.
    """

    def __init__(self, alphabet: Alphabet):
        self.alphabet = alphabet
        centres = np.radians([s.centre_deg for s in alphabet.sectors])
        half = np.radians([s.width_deg for s in alphabet.sectors]) / 2
        self.membership = sector_membership(N_BEAMS, ANGLE_MIN, ANGLE_INCREMENT, centres, half)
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
        minima = np.where(self.membership[None], r[:, :, None], np.inf).min(axis=1)  # (n, S)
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


def _runs(worlds, strategies, steps, seeds, alphabet) -> ContinuousResult:
    observer = BatchObserver(alphabet)
    sense = max(SENSE_RANGE, observer.max_threshold) + 0.1
    if sense >= RANGE_MAX:
        sense = RANGE_MAX
    return simulate_continuous(worlds, strategies, steps, seeds, observer, sense_range=sense)


def training_runs(steps: int = DEFAULT_STEPS, seed: int = DEFAULT_SEED,
                  alphabet: Alphabet | str = "diff_drive") -> ContinuousResult:
    """The 36 training runs (strategy-major, as ``bags/diff_drive/``)."""
    alphabet = load_alphabet(alphabet)
    worlds = [random_world(w) for _ in STRATEGY_NAMES for w in TRAINING_SEEDS]
    names = [s for s in STRATEGY_NAMES for _ in TRAINING_SEEDS]
    return _runs(worlds, names, steps, diff_drive_training_seeds(seed), alphabet)


def test_runs(n_worlds: int = DEFAULT_TEST_WORLDS, steps: int = DEFAULT_STEPS,
              seed: int = DEFAULT_SEED, obstacles: int = DEFAULT_OBSTACLES,
              alphabet: Alphabet | str = "diff_drive") -> ContinuousResult:
    """Every strategy on every test world; robot ``s * n_worlds + i`` is strategy s on world i."""
    alphabet = load_alphabet(alphabet)
    worlds = [random_world(w, obstacles) for w in test_world_seeds(seed, n_worlds)]
    all_worlds = [w for _ in STRATEGY_NAMES for w in worlds]
    names = [s for s in STRATEGY_NAMES for _ in worlds]
    seeds = derive_seeds(seed, len(all_worlds), TEST_STREAM)
    return _runs(all_worlds, names, steps, seeds, alphabet)


def traces_by_strategy(runs: ContinuousResult, alphabet: Alphabet) -> dict[str, list[Trace]]:
    n = len(runs.percepts) // len(STRATEGY_NAMES)
    return {name: [Trace(runs.percepts[s * n + i], runs.actions[s * n + i],
                         alphabet.n_percepts, alphabet.n_actions) for i in range(n)]
            for s, name in enumerate(STRATEGY_NAMES)}


def running_log_probability(pfa: PFA, percepts: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """(n, m) log P of every prefix x_1..t of n traces (Eq. 5's numerator, t = 1..m; 0 for
    the prefix before Models 2-3 have a state)."""
    off = first_state_index(pfa.model)
    q = memory_states(percepts, actions, pfa.model, pfa.n_percepts_, pfa.n_actions_)
    terms = np.zeros(percepts.shape)
    terms[:, off] = pfa.initial_log_prob_[q[:, 0]]
    terms[:, off + 1:] = pfa.transition_log_prob_[q[:, :-1], actions[:, off:-1],
                                                  percepts[:, off + 1:]]
    return np.cumsum(terms, axis=1)


@dataclass
class Decisions:
    """Per test trace: the final label (index) and the step from which it never changes."""

    labels: np.ndarray     # (n,) index of the PFA with the smallest risk over the trace
    steps: np.ndarray      # (n,) 1-based step of the decision


def decisions(pfas: Sequence[PFA], percepts: np.ndarray, actions: np.ndarray) -> Decisions:
    """Running minimum-risk labels of every trace and when each settles."""
    m = percepts.shape[1]
    # risk R = -log P / t: the argmin over PFAs of -log P / t is the argmax of log P
    log_p = np.stack([running_log_probability(p, percepts, actions) for p in pfas])
    winner = log_p.argmax(axis=0)                                    # (n, m)
    changed = winner[:, 1:] != winner[:, :-1]
    last_change = np.where(changed.any(axis=1),
                           m - 1 - np.argmax(changed[:, ::-1], axis=1), 0)
    return Decisions(labels=winner[:, -1], steps=last_change + 1)
