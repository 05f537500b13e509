"""Behaviour recognition by minimum risk (paper §2.4, §3.4): batch tables and live streams."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from lfo_recognizer.pfa import PFA, SCORES
from lfo_recognizer.traces import Trace, check_model, state_of
from roomba_sim.batch import BatchResult, simulate_strategies
from roomba_sim.errors import LfoError
from roomba_sim.strategies import STRATEGY_NAMES
from roomba_sim.world import DEFAULT_OBSTACLES, Grid, random_map, training_maps

DEFAULT_SEED = 2016
DEFAULT_STEPS = 1500
DEFAULT_TEST_MAPS = 100


def derive_seeds(seed: int, count: int, stream: int) -> list[int]:
    """``count`` reproducible 32-bit seeds from ``seed`` for one named stream of randomness.

    Streams: 0 = random test maps, 1 = agents on training maps, 2 = agents on test maps, etc.
    """
    return np.random.SeedSequence([seed, stream]).generate_state(count).tolist()


def test_maps(seed: int = DEFAULT_SEED, n_maps: int = DEFAULT_TEST_MAPS,
              obstacles: int = DEFAULT_OBSTACLES, obstacle_size: int = 1,
              stream: int = 0) -> list[Grid]:
    """The random test maps of §3.4 (shared with the cloning experiment).

    ``obstacle_size`` K > 1 gives K×K square obstacles (:func:`block_map`); ``stream`` picks
    another seed stream (the validation maps use :data:`VALIDATION_STREAMS`).
    """
    return [block_map(s, obstacles, obstacle_size)
            for s in derive_seeds(seed, n_maps, stream=stream)]


#: seed streams (maps, agents) of the validation set; 0 and 2 are the test set's
VALIDATION_STREAMS = (3, 4)


def block_map(seed: int, obstacles: int = DEFAULT_OBSTACLES, size: int = 1) -> Grid:
    """A random map with ``obstacles`` K×K square obstacles (K = ``size``; 1 = random_map).

    Squares are placed at uniformly random interior positions (they may overlap); the start
    cell (1, 1) and its two neighbours stay free.
    """
    if size < 1:
        raise LfoError(f"obstacle size {size} must be at least 1")
    if size == 1:
        return random_map(seed, obstacles)
    rng = np.random.default_rng(seed)
    base = random_map(seed, 0)
    occupied = base.occupied.copy()
    height, width = occupied.shape
    if height - 2 < size or width - 2 < size:
        raise LfoError(f"obstacle size {size} does not fit in a {height}x{width} map")
    rows = rng.integers(1, height - size, size=obstacles)
    cols = rng.integers(1, width - size, size=obstacles)
    for r, c in zip(rows.tolist(), cols.tolist()):
        occupied[r:r + size, c:c + size] = True
    occupied[1, 1] = occupied[1, 2] = occupied[2, 1] = False
    return Grid(occupied=occupied, name=f"blocks{size}_{seed}")


def training_traces(steps: int = DEFAULT_STEPS, seed: int = DEFAULT_SEED,
                    strategies: Sequence[str] = STRATEGY_NAMES) -> dict[str, list[Trace]]:
    """Per strategy, its traces of ``steps`` steps on the six training maps."""
    maps = training_maps()
    grids = [g for _ in strategies for g in maps]
    names = [s for s in strategies for _ in maps]
    result = simulate_strategies(grids, names, steps, derive_seeds(seed, len(grids), stream=1))
    traces: dict[str, list[Trace]] = {s: [] for s in strategies}
    for i, name in enumerate(names):
        traces[name].append(Trace(result.percepts[i], result.actions[i]))
    return traces


def test_traces(maps: Sequence[Grid], steps: int = DEFAULT_STEPS, seed: int = DEFAULT_SEED,
                strategies: Sequence[str] = STRATEGY_NAMES) -> BatchResult:
    """Every strategy on every map; agent ``s * len(maps) + i`` is strategy s on map i."""
    grids = [g for _ in strategies for g in maps]
    names = [s for s in strategies for _ in maps]
    return simulate_strategies(grids, names, steps, derive_seeds(seed, len(grids), stream=2))


@dataclass
class RecognitionTables:
    """Table 2 (mean risk) and Table 3 (confusion) for one memory model."""

    model: int
    mean_risk: np.ndarray   # (pfa m, strategy n)
    confusion: np.ndarray   # (recognised m, true strategy n)
    risks: np.ndarray       # (pfa m, strategy n, map i)


def recognition_tables(pfas: Sequence[PFA], test: BatchResult, n_maps: int,
                       score: str = "joint", log_base: float = 2.0) -> RecognitionTables:
    """Risks of every test trace under every PFA, averaged and turned into a confusion matrix.

    Risks are in bits by default (``log_base=2``), the unit of the paper's Table 2: its Model 3
    row for WALK (≈ 11.9) is just under log2(4096) = 12, the cost of a step in a state never
    seen in training, and above anything possible in nats (log 4096 ≈ 8.3).
    """
    k = len(pfas)
    risks = np.stack([p.risk((test.percepts, test.actions), score=score, log_base=log_base)
                      for p in pfas])
    risks = risks.reshape(k, k, n_maps)
    winners = risks.argmin(axis=0)                                            # (n, i)
    confusion = np.stack([(winners == m).mean(axis=1) for m in range(k)])
    return RecognitionTables(pfas[0].model, risks.mean(axis=2), confusion, risks)


class RiskStream:
    """Running risk of one observation stream under several PFAs of one memory model.

    ``update(x, y)`` costs O(number of PFAs): one table look-up per PFA. With
    ``score="joint"`` the risk over the whole run is −(1/m) log P(α, π) of the m observations
    so far (Eq. 5), and over the last ``window`` observations the same formula applied to that
    sub-trace (its first state scored by ι). With ``score="policy"`` it is
    −(1/n) Σ log P(y_t | q_t) over the n steps that have a state. ``reset()`` starts a new trace
    (e.g. after a gap), so steps on both sides of a gap are never joined by a transition.
    ``last_log_proba`` is the term the last step added, per PFA (for switch detection).
    """

    def __init__(self, pfas: Sequence[PFA], window: int = 100, score: str = "joint"):
        if score not in SCORES:
            raise LfoError(f"unknown score {score!r}; choose one of {', '.join(SCORES)}")
        self.model = check_model(pfas[0].model)
        sizes = {(p.n_percepts_, p.n_actions_) for p in pfas}
        if len(sizes) > 1 or len({p.model for p in pfas}) > 1:
            raise LfoError("PFAs of one risk stream need one memory model and one alphabet")
        self.n_percepts, self.n_actions = sizes.pop()
        self.labels = [p.label for p in pfas]
        self.window = max(int(window), 1)
        # a window of W observations holds W states (Model 1) or W - 1 (Models 2 and 3)
        self._capacity = max(self.window - (0 if self.model == 1 else 1), 1)
        self.score = score
        self._log_iota = np.stack([p.initial_log_prob_ for p in pfas], axis=1)        # (Q, k)
        self._log_phi = np.stack([p.transition_log_prob_ for p in pfas], axis=-1)     # (Q,A,X,k)
        self._log_policy = np.log(np.stack([p.action_proba_ for p in pfas], axis=-1))  # (Q,A,k)
        self.reset()

    def reset(self) -> None:
        """Forget the stream: the next observation starts a new trace."""
        k = len(self.labels)
        self.steps = 0
        self._total = np.zeros(k)
        self._prev: tuple[int, int, int | None] | None = None     # (x, y, q) of the last step
        self._initial = np.zeros((self._capacity, k))              # joint: log ι(q_t) per step
        self._terms = np.zeros((self._capacity, k))                # the term step t added
        self._window_sum = np.zeros(k)
        self._scored = 0                                           # steps that have a state
        self.last_log_proba = np.zeros(k)

    def update(self, percept: int, action: int) -> None:
        """Add one observation (x_t, y_t)."""
        prev_x, prev_y, prev_q = self._prev if self._prev else (None, None, None)
        q = state_of(prev_x, prev_y, percept, self.model, self.n_percepts, self.n_actions)
        self.steps += 1
        if q is not None:
            if self.score == "policy":
                term = self._log_policy[q, action]
            elif prev_q is None:
                term = self._log_iota[q]
            else:
                term = self._log_phi[prev_q, prev_y, percept]
            slot = self._scored % self._capacity
            self._window_sum += term - self._terms[slot]
            self._terms[slot] = term
            self._initial[slot] = self._log_iota[q]
            self._total += term
            self._scored += 1
        self.last_log_proba = term if q is not None else np.zeros(len(self.labels))
        self._prev = (percept, action, q)

    @property
    def risk(self) -> np.ndarray:
        """R over the whole run so far, one value per PFA (inf before the first state)."""
        if self._scored == 0:
            return np.full(len(self.labels), np.inf)
        return -self._total / (self.steps if self.score == "joint" else self._scored)

    @property
    def window_risk(self) -> np.ndarray:
        """R over the last ``window`` observations, one value per PFA."""
        if self._scored == 0:
            return np.full(len(self.labels), np.inf)
        n = min(self._scored, self._capacity)
        log_p = self._window_sum
        if self.score == "joint" and self._scored > self._capacity:
            # the window's first step is scored by ι, not by the transition that led into it
            first = self._scored % self._capacity
            log_p = log_p - self._terms[first] + self._initial[first]
        # Eq. 5 divides by the observations in the window; the policy score by its states
        return -log_p / (min(self.steps, self.window) if self.score == "joint" else n)

    def recognized(self, windowed: bool = False) -> str:
        """Label of the PFA with the smallest risk."""
        risk = self.window_risk if windowed else self.risk
        return self.labels[int(np.argmin(risk))]
