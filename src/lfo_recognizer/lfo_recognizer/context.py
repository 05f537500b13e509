"""An adaptive variable-order behaviour model: back-off contexts, Witten–Bell, online counts.

The paper's PFA scores a trace by P(α, π), mostly a model of the map, and its Laplace
smoothing keeps P(a | q) near uniform. :class:`ContextModel` models only what the behaviour
decides, the action given the history, and scores a trace T = (x_1, y_1) .. (x_m, y_m) by

    R(T) = −(1/m) Σ_t log P(y_t | h_t),        h_t = (x_1, y_1, .., x_{t-1}, y_{t-1}, x_t).

**Contexts.** A context is a tuple of features of h_t, over generic integer alphabets
(|X| percepts, |Y| actions; no action names are assumed). The catalogue (:data:`FEATURES`):

* ``x``      x_t                                             (|X| values)
* ``y1``     y_{t-1}                                         (|Y| + 1: "none" at t = 1)
* ``x1``     x_{t-1}                                         (|X| + 1)
* ``d1``     the last action before y_{t-1}'s run, i.e. the last action ≠ y_{t-1}  (|Y| + 1)
* ``d2``     the action of the run before that one                                 (|Y| + 1)
* ``run``    the length of y_{t-1}'s run so far, capped at ``run_cap``           (run_cap + 1)
* ``parity`` that length modulo 2                                                  (3)
* ``recency`` the actions ordered by their last use (a permutation, Lehmer-coded)  (|Y|!):
  e.g. which of two opposite moves came last, without knowing which moves are opposite
* ``run_log2`` the length of y_{t-1}'s run on a log scale: its bit length (1; 2-3; 4-7; ..),
  capped at 8 (≥ 128 steps); 0 at t = 1                                            (9)
* ``prev_run_log2`` the same of the run before it (the run of ``d1``); 0 if none     (9)
* ``prev2_run_log2`` the same of the run before that one (the run of ``d2``); 0 if none (9)
* ``d3``     the action of the run before ``d2``'s                                   (|Y| + 1)
* ``run_long`` the length of y_{t-1}'s run so far, capped at :data:`LONG_RUN_CAP` (32)  (33):
  ``run`` with a memory of seconds rather than grid moves (a timed 10-step turn or a 25-step
  manoeuvre of a continuous robot ends at a known count)
* ``prev_run_long`` the exact length of the run before y_{t-1}'s (``d1``'s run), capped at
  :data:`LONG_RUN_CAP`; 0 if none                                                     (33)
* ``prev2_run_long`` the same of the run before that (``d2``'s run); 0 if none          (33):
  whether a manoeuvre two runs back ran its full timed length (a continuous robot's side
  step of 25 steps, or one cut short), which the bit length of ``prev2_run_log2`` cannot tell
  (16-31 share one value)
* ``long_prev_run``, ``long_prev2_run`` ``prev_run_long``, ``prev2_run_long`` while
  y_{t-1}'s run is at least :data:`LONG_RUN_CAP` long, else 0                        (33):
  the same memory kept only along long runs (a lane after a manoeuvre), so it does not split
  the contexts of behaviours that change action every few steps

* ``parity3`` (t − the step the third most recently used action was last used) mod 2, i.e.
  one plus the length of the stretch made of y_{t-1} and ``d1`` only (``parity`` is that of
  y_{t-1}'s run); 2 if fewer than three actions were used                            (3):
  the zigzag's turn phase (its sweep direction flips at every step that is not a sweep move:
  ``parity`` counts one side step's run, ``parity3`` a left-right pair of them)

``prev2_run_log2`` and ``d3`` reach three runs back: at the end of a long run they still see
how the run-change before it was made (e.g. whether a manoeuvre between two turns ran its
full length), which ``d1``/``prev_run_log2`` alone do not.

``run_log2``, ``prev_run_log2`` and the three-runs-back features see runs far longer than
``run_cap`` (a continuous robot's lane is hundreds of steps); they are candidates of the
diff-drive selection (:data:`DIFF_DRIVE_FEATURES`), not of the grid's. ``parity3`` is a
candidate of the grid selection (:data:`GRID_FEATURES`), added after the committed default
was chosen; the selection does not take it (docs/recognition.md).

A model uses an ordered list of features f_1..f_K; level k's context is c_k = (f_1..f_k), so
the levels form a back-off chain from coarse to fine.

**Smoothing (Witten–Bell, interpolated with the parent).** With n(c, a) the count of action a
in context c, n(c) = Σ_a n(c, a) and u(c) the number of distinct actions seen in c,

    P_k(a | c_k) = (n(c_k, a) + β u(c_k) P_{k-1}(a)) / (n(c_k) + β u(c_k))
    (P_k = P_{k-1} if n(c_k) = 0),

with β = ``strength`` (each model's own: behaviours may differ, see
:mod:`lfo_recognizer.context_select` step 3). A context that always saw the same action
gets P = n / (n + β) for it (confident after a few visits), unlike Laplace's
(n + |Q|) / (n + |Q||Σ|).

**Population prior.** The parent of level k mixes the level below with the same chain fitted on
all behaviours' training data (the population, whose own base is uniform):
P_{k-1} is replaced by (1 − μ) P_{k-1} + μ P^pop_k, μ = ``population``, P_0 = uniform. So a
context no behaviour-specific model has seen costs about the same under every model and only
contexts with evidence decide.

**Adaptive (online Bayesian) counts.** While a trace is scored, its own past is added:
n(c, a) = n_train(c, a) + w · n_trace<t(c, a) (w = ``adapt``), and u(c) counts the actions seen
in either. This is the posterior predictive of a Dirichlet–process–style back-off model given
the training data and the stream so far; it also answers contexts first met at test time.

Training is a sum of per-trace count tables (:func:`trace_counts`, :class:`ContextCounts`,
``+``) and :meth:`ContextModel.from_counts`, so it runs as map/reduce over bags.

Model file (JSON, ``format: lfo-context``, ``version: 1``, :data:`CONTEXT_FILE`; version 2,
:data:`CONTEXT_FILE_V2`, adds ``discount`` when a model has one, see :class:`ContextModel`):
the hyper-parameters, the alphabet sizes (``n_percepts``, ``n_actions``, ``alphabet``), and the
finest-level counts of the behaviour and of the population as sparse ``[context, action, count]``
triples, sealed with a SHA-256 like the PFA files.

For a cloning policy: ``stream = ContextStream([model])`` is the per-step state of one rollout;
``stream.predict_proba(x)[0]`` is P(· | history so far, x_t = x), ``stream.choose(x, rng)``
samples an action from it (``rng=None``: the argmax, ties to the lowest code), and
``stream.update(x, a)`` records the step (with ``adapt`` > 0 the rollout's own steps join the
counts; fit with ``adapt=0`` for a policy that does not adapt to itself).
:meth:`ContextModel.predict_proba` gives the same rows along recorded traces.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lfo_recognizer.alphabets import stored_alphabet
from lfo_recognizer.model_files import FileKind, write_json
from lfo_recognizer.pfa import ModelFileError, NotFittedError
from lfo_recognizer.traces import Trace, as_traces, is_single_trace
from roomba_sim.errors import LfoError

CONTEXT_FORMAT = "lfo-context"
CONTEXT_VERSION = 1
CONTEXT_FILE = FileKind(CONTEXT_FORMAT, CONTEXT_VERSION, "model file", ModelFileError,
                        "train one with 'ros2 run lfo_recognizer train'", "retrain",
                        "lfo_recognizer")
#: version 3: a chain mixture (:mod:`lfo_recognizer.mixture`, ``components``)
MIXTURE_VERSION = 3
#: version 2: a model with ``discount`` > 0 (the field ``discount``); others stay version 1
CONTEXT_FILE_V2 = FileKind(CONTEXT_FORMAT, 2, "model file", ModelFileError,
                           "train one with 'ros2 run lfo_recognizer train'", "retrain",
                           "lfo_recognizer")
FEATURES = ("x", "y1", "x1", "d1", "d2", "run", "parity", "recency")
#: longer-history features (see the module doc); the diff-drive experiment's candidates
LONG_RUN_FEATURES = ("run_log2", "prev_run_log2")
#: three runs back (see the module doc); also candidates of the diff-drive experiment only
DEEP_RUN_FEATURES = ("prev2_run_log2", "d3", "run_long")
#: exact lengths of the two runs before y_{t-1}'s (see the module doc); diff-drive candidates
EXACT_RUN_FEATURES = ("prev_run_long", "prev2_run_long", "long_prev_run", "long_prev2_run")
#: the cap of ``run_long``
LONG_RUN_CAP = 32
DIFF_DRIVE_FEATURES = FEATURES + LONG_RUN_FEATURES + DEEP_RUN_FEATURES + EXACT_RUN_FEATURES
#: the turn-phase feature (see the module doc); a candidate of the grid selection
PHASE_FEATURES = ("parity3",)
GRID_FEATURES = FEATURES + PHASE_FEATURES
ALL_FEATURES = (FEATURES + LONG_RUN_FEATURES + DEEP_RUN_FEATURES + PHASE_FEATURES
                + EXACT_RUN_FEATURES)
#: bit lengths of a run length are capped here (runs of ≥ 2**(LOG2_CAP - 1) steps share one)
LOG2_CAP = 8
#: The contexts and hyper-parameters greedy forward selection chose on the grid validation
#: maps (``experiment`` selects afresh every run, prints and records its choice; see
#: docs/recognition.md). ``train`` and the benchmarks use these.
DEFAULT_CONTEXTS = ("recency", "x", "parity")
DEFAULT_STRENGTH, DEFAULT_ADAPT, DEFAULT_POPULATION = 0.5, 0.3, 0.3
DEFAULT_RUN_CAP = 8
#: test steps scored at once by :func:`context_log_proba` (bounds memory)
CHUNK_STEPS = 200_000


class ContextError(LfoError, ValueError):
    """Bad hyper-parameters or incompatible context models."""


# --------------------------------------------------------------------------- features
def feature_sizes(contexts: Sequence[str], n_percepts: int, n_actions: int,
                  run_cap: int = DEFAULT_RUN_CAP) -> list[int]:
    """The number of values of each feature in ``contexts``."""
    sizes = {"x": n_percepts, "y1": n_actions + 1, "x1": n_percepts + 1, "d1": n_actions + 1,
             "d2": n_actions + 1, "run": run_cap + 1, "parity": 3,
             "recency": math.factorial(n_actions), "run_log2": LOG2_CAP + 1,
             "prev_run_log2": LOG2_CAP + 1, "prev2_run_log2": LOG2_CAP + 1,
             "d3": n_actions + 1, "run_long": LONG_RUN_CAP + 1, "parity3": 3,
             "prev_run_long": LONG_RUN_CAP + 1, "prev2_run_long": LONG_RUN_CAP + 1,
             "long_prev_run": LONG_RUN_CAP + 1, "long_prev2_run": LONG_RUN_CAP + 1}
    unknown = [c for c in contexts if c not in sizes]
    if unknown:
        raise ContextError(f"unknown context feature {unknown[0]!r}; choose from "
                           f"{', '.join(ALL_FEATURES)}")
    if len(set(contexts)) != len(contexts) or not contexts:
        raise ContextError(f"contexts {list(contexts)} must be distinct and not empty")
    return [sizes[c] for c in contexts]


def parse_contexts(text: str) -> tuple[str, ...]:
    """``"recency,x,parity"`` -> the contexts (coarse to fine), checked."""
    contexts = tuple(c.strip() for c in text.split(",") if c.strip())
    feature_sizes(contexts, 2, 2)
    return contexts


def parse_context_params(text: str) -> dict[str, float]:
    """``"strength=0.5,adapt=1,population=0.3"`` (any subset; also ``discount``) -> the
    hyper-parameters."""
    names = ("strength", "adapt", "population", "discount")
    params = {}
    for item in filter(None, (i.strip() for i in text.split(","))):
        name, sep, value = item.partition("=")
        if not sep or name.strip() not in names:
            raise ContextError(f"context parameter {item!r}: use NAME=VALUE with NAME one of "
                               f"{', '.join(names)}")
        try:
            params[name.strip()] = float(value)
        except ValueError:
            raise ContextError(f"context parameter {item!r}: {value!r} is not a number"
                               ) from None
    model = ContextModel(**params)
    if not model.strength > 0 or not model.adapt >= 0 or not 0 <= model.population <= 1 \
            or not 0 <= model.discount <= 1:
        raise ContextError(f"strength must be > 0, adapt >= 0, population in [0, 1] and "
                           f"discount in [0, 1] (got {text!r})")
    return params


def trace_features(percepts: np.ndarray, actions: np.ndarray, n_percepts: int, n_actions: int,
                   run_cap: int = DEFAULT_RUN_CAP) -> dict[str, np.ndarray]:
    """Every feature of :data:`ALL_FEATURES` at every step, for (n, m) or (m,)
    arrays."""
    x = np.atleast_2d(np.asarray(percepts, dtype=np.int64))
    y = np.atleast_2d(np.asarray(actions, dtype=np.int64))
    n, m = x.shape
    feats = {"x": x}
    none_y = np.full((n, 1), n_actions, np.int64)
    feats["y1"] = np.concatenate([none_y, y[:, :-1]], axis=1)
    feats["x1"] = np.concatenate([np.full((n, 1), n_percepts, np.int64), x[:, :-1]], axis=1)
    # start[j]: index where the run holding y_j began
    j = np.arange(m)
    change = np.ones((n, m), bool)
    change[:, 1:] = y[:, 1:] != y[:, :-1]
    start = np.maximum.accumulate(np.where(change, j, 0), axis=1)
    # previous run's action: y[start - 1]; the run before: y[start[start - 1] - 1]
    prev_idx = start - 1
    d1 = np.where(prev_idx >= 0, np.take_along_axis(y, np.maximum(prev_idx, 0), 1), n_actions)
    start2 = np.take_along_axis(start, np.maximum(prev_idx, 0), 1)
    prev2 = np.where(prev_idx >= 0, start2 - 1, -1)
    d2 = np.where(prev2 >= 0, np.take_along_axis(y, np.maximum(prev2, 0), 1), n_actions)
    # the run of d2 began at start3; the one before it (d3) ended at start3 - 1
    start3 = np.take_along_axis(start, np.maximum(prev2, 0), 1)
    prev3 = np.where(prev2 >= 0, start3 - 1, -1)
    d3 = np.where(prev3 >= 0, np.take_along_axis(y, np.maximum(prev3, 0), 1), n_actions)
    length = j - start + 1                                      # run length of y_j
    shift = np.concatenate  # features at t use step t - 1

    feats["d1"] = shift([none_y, d1[:, :-1]], axis=1)
    feats["d2"] = shift([none_y, d2[:, :-1]], axis=1)
    zeros = np.zeros((n, 1), np.int64)
    feats["run"] = shift([zeros, np.minimum(length[:, :-1], run_cap)], axis=1)
    feats["parity"] = shift([zeros + 2, length[:, :-1] % 2], axis=1)
    previous = np.where(prev_idx >= 0, start - start2, 0)       # length of the run before
    feats["run_log2"] = shift([zeros, log2_bucket(length[:, :-1])], axis=1)
    feats["prev_run_log2"] = shift([zeros, log2_bucket(previous[:, :-1])], axis=1)
    previous2 = np.where(prev2 >= 0, start2 - start3, 0)       # length of d2's run
    feats["prev2_run_log2"] = shift([zeros, log2_bucket(previous2[:, :-1])], axis=1)
    feats["d3"] = shift([none_y, d3[:, :-1]], axis=1)
    feats["run_long"] = shift([zeros, np.minimum(length[:, :-1], LONG_RUN_CAP)], axis=1)
    feats["prev_run_long"] = shift([zeros, np.minimum(previous[:, :-1], LONG_RUN_CAP)], axis=1)
    feats["prev2_run_long"] = shift([zeros, np.minimum(previous2[:, :-1], LONG_RUN_CAP)],
                                    axis=1)
    long = feats["run_long"] >= LONG_RUN_CAP
    feats["long_prev_run"] = np.where(long, feats["prev_run_long"], 0)
    feats["long_prev2_run"] = np.where(long, feats["prev2_run_long"], 0)
    # recency: the actions ordered by their last use before t (never used: by code, last),
    # as a Lehmer code; its first element is y_{t-1}, and it tells e.g. which of two
    # opposite moves came last (the grid's "last move along each axis") without naming any
    last = np.stack([np.maximum.accumulate(np.where(y == a, j, -1), axis=1)
                     for a in range(n_actions)], axis=2)                  # (n, m, A)
    last = np.concatenate([np.full((n, 1, n_actions), -1), last[:, :-1]], axis=1)
    order = np.argsort(-last, axis=2, kind="stable")
    feats["recency"] = lehmer_code(order)
    if n_actions >= 3:
        third = np.take_along_axis(last, order[:, :, 2:3], axis=2)[:, :, 0]
        feats["parity3"] = np.where(third >= 0, (j[None, :] - third) % 2, 2)
    else:
        feats["parity3"] = np.full((n, m), 2, np.int64)
    return feats


def log2_bucket(length):
    """The bit length of non-negative run lengths (0 -> 0, 1 -> 1, 2-3 -> 2, ..), capped at
    :data:`LOG2_CAP`."""
    return np.minimum(np.frexp(np.asarray(length, dtype=np.float64))[1], LOG2_CAP
                      ).astype(np.int64)


def lehmer_code(perm: np.ndarray) -> np.ndarray:
    """The rank 0..A!-1 of each permutation along the last axis."""
    n_a = perm.shape[-1]
    code = np.zeros(perm.shape[:-1], np.int64)
    for i in range(n_a):
        smaller_after = (perm[..., i + 1:] < perm[..., i:i + 1]).sum(axis=-1)
        code = code * (n_a - i) + smaller_after
    return code


_FEATURE_CACHE: dict[tuple, tuple[Trace, dict[str, np.ndarray]]] = {}
FEATURE_CACHE_SIZE = 8192


def cached_features(trace: Trace, n_percepts: int, n_actions: int, run_cap: int
                    ) -> dict[str, np.ndarray]:
    """:func:`trace_features` of one trace, memoised per trace object (selection re-scores
    the same traces under many contexts; the cache holds the trace so its id stays unique)."""
    key = (id(trace), n_percepts, n_actions, run_cap)
    hit = _FEATURE_CACHE.get(key)
    if hit is not None and hit[0] is trace:
        return hit[1]
    feats = {k: v[0] for k, v in trace_features(trace.percepts, trace.actions, n_percepts,
                                                n_actions, run_cap).items()}
    if len(_FEATURE_CACHE) >= FEATURE_CACHE_SIZE:
        _FEATURE_CACHE.clear()
    _FEATURE_CACHE[key] = (trace, feats)
    return feats


def context_keys(feats: dict[str, np.ndarray], contexts: Sequence[str],
                 sizes: Sequence[int]) -> np.ndarray:
    """The finest context c_K as one mixed-radix integer (the first feature most significant)."""
    key = np.zeros_like(feats["x"])
    for name, size in zip(contexts, sizes):
        key = key * size + feats[name]
    return key


def level_divisors(sizes: Sequence[int]) -> list[int]:
    """c_k = c_K // divisor[k-1] for k = 1..K."""
    return [int(np.prod(sizes[k:], dtype=np.int64)) for k in range(1, len(sizes) + 1)]


# ----------------------------------------------------------------------------- counts
@dataclass
class ContextCounts:
    """Finest-level counts #(c_K, a) of some traces: sums exactly over traces (``+``)."""

    contexts: tuple[str, ...]
    n_percepts: int
    n_actions: int
    run_cap: int
    table: dict[int, np.ndarray] = field(default_factory=dict)   # c_K -> counts per action
    n_traces: int = 0

    @property
    def spec(self) -> tuple:
        return (self.contexts, self.n_percepts, self.n_actions, self.run_cap)

    @property
    def n_steps(self) -> int:
        return int(sum(int(v.sum()) for v in self.table.values()))

    def __add__(self, other: ContextCounts) -> ContextCounts:
        if other.spec != self.spec:
            raise ContextError("cannot add context counts of different contexts or alphabets")
        table = {k: v.copy() for k, v in self.table.items()}
        for k, v in other.table.items():
            table[k] = table[k] + v if k in table else v.copy()
        return ContextCounts(*self.spec, table, self.n_traces + other.n_traces)

    def __iadd__(self, other: ContextCounts) -> ContextCounts:
        """Add ``other`` into this table (a running sum: no copy of what is already here)."""
        if other.spec != self.spec:
            raise ContextError("cannot add context counts of different contexts or alphabets")
        table = self.table
        for k, v in other.table.items():
            if k in table:
                table[k] += v
            else:
                table[k] = v.copy()
        self.n_traces += other.n_traces
        return self

    def __getstate__(self) -> dict:
        """Pickled as two arrays (what travels from a Dask worker), not one array per context."""
        keys, counts = self.arrays()
        return {"spec": self.spec, "n_traces": self.n_traces, "keys": keys, "counts": counts}

    def __setstate__(self, state: dict) -> None:
        self.contexts, self.n_percepts, self.n_actions, self.run_cap = state["spec"]
        self.n_traces = state["n_traces"]
        self.table = dict(zip(state["keys"].tolist(), state["counts"].copy()))

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(sorted context keys (n,), counts (n, |Y|))."""
        keys = np.array(sorted(self.table), dtype=np.int64)
        counts = (np.stack([self.table[int(k)] for k in keys]) if keys.size
                  else np.zeros((0, self.n_actions), np.int64))
        return keys, counts


def trace_counts(trace, contexts: Sequence[str] = DEFAULT_CONTEXTS, n_percepts: int | None = None,
                 n_actions: int | None = None, run_cap: int = DEFAULT_RUN_CAP,
                 cache: bool = True) -> ContextCounts:
    """The map step: one trace's count table (alphabet sizes from the trace by default).

    ``cache=False`` keeps the trace's features out of the feature cache: training over many
    bags sees each trace once, and the cache would hold up to 8192 of them.
    """
    trace = as_traces(trace)[0]
    n_percepts = n_percepts or getattr(trace, "n_percepts", 16)
    n_actions = n_actions or getattr(trace, "n_actions", 4)
    contexts = tuple(contexts)
    counts = ContextCounts(contexts, n_percepts, n_actions, run_cap, {}, 1)
    if len(trace) == 0:
        return counts
    feats = (cached_features(trace, n_percepts, n_actions, run_cap) if cache else
             {k: v[0] for k, v in trace_features(trace.percepts, trace.actions, n_percepts,
                                                 n_actions, run_cap).items()})
    _count_keys(counts, context_keys(feats, contexts, feature_sizes(
        contexts, n_percepts, n_actions, run_cap)), trace.actions)
    return counts


def _count_keys(counts: ContextCounts, keys: np.ndarray, actions: np.ndarray) -> None:
    contexts, table = count_arrays(keys, actions, counts.n_actions)
    counts.table.update(zip(contexts.tolist(), table))


def count_arrays(keys: np.ndarray, actions: np.ndarray, n_actions: int
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(sorted distinct context keys (n,), counts per action (n, |Y|)) of one trace's steps."""
    cells, number = np.unique(keys * n_actions + actions, return_counts=True)
    contexts, row = np.unique(cells // n_actions, return_inverse=True)
    table = np.zeros((contexts.size, n_actions), np.int64)
    table[row, cells % n_actions] = number
    return contexts.astype(np.int64), table


def sum_counts(parts: Sequence[ContextCounts]) -> ContextCounts:
    """The reduce step: the sum of count tables (exact)."""
    parts = list(parts)
    if not parts:
        raise ContextError("no count tables to add")
    total = parts[0]
    for part in parts[1:]:
        total = total + part
    return total


@dataclass
class LevelTables:
    """Counts of one back-off level: sorted context keys, per-action counts, totals, distinct."""

    keys: np.ndarray       # (n,)
    counts: np.ndarray     # (n, A)
    totals: np.ndarray     # (n,)
    distinct: np.ndarray   # (n,)


def level_tables(counts: ContextCounts) -> list[LevelTables]:
    """Marginal counts of every level k = 1..K (coarser contexts are prefixes)."""
    sizes = feature_sizes(counts.contexts, counts.n_percepts, counts.n_actions, counts.run_cap)
    keys, table = counts.arrays()
    levels = []
    for divisor in level_divisors(sizes):
        coarse = keys // divisor
        unique, inverse = np.unique(coarse, return_inverse=True)
        summed = np.zeros((unique.size, counts.n_actions), np.float64)
        np.add.at(summed, inverse, table)
        levels.append(LevelTables(unique, summed, summed.sum(axis=1),
                                  (summed > 0).sum(axis=1).astype(np.float64)))
    return levels


# ------------------------------------------------------------------------------ model
class ContextModel:
    """A behaviour's action model over back-off contexts (scikit-learn style).

    Parameters
    ----------
    contexts : ordered feature names (coarse to fine) from :data:`ALL_FEATURES`.
    strength : β of the Witten–Bell interpolation (mass given to the parent per distinct action).
    adapt : w, the weight of the scored trace's own past counts (0 = no adaptation).
    population : μ, the weight of the population's prediction in each level's parent
        ((1 − μ) P_{k-1} + μ P_pop,k); 0 = no population prior.
    run_cap : cap of the ``run`` feature.
    label : the behaviour's name, stored in the model file.
    alphabet : the traces' alphabet (an Alphabet, a preset name or file), stored in the model
        file as ``alphabet_`` (None: the grid's when the traces have its sizes), as the PFA's.
    discount : d in [0, 1], absolute discounting of the behaviour's training counts (0 = off,
        the model of the module doc): every training count n_train(c, a) > 0 gives d to the
        parent, so a level's back-off weight is (β u(c) + d u_train(c)) / (n(c) + β u(c)):
        sparse contexts back off more, well-visited ones hardly change. The population's
        chain is not discounted. Written to the model file (version 2) only when d > 0.
    """

    def __init__(self, contexts: Sequence[str] = DEFAULT_CONTEXTS,
                 strength: float = DEFAULT_STRENGTH, adapt: float = DEFAULT_ADAPT,
                 population: float = DEFAULT_POPULATION, run_cap: int = DEFAULT_RUN_CAP,
                 label: str = "", alphabet=None, discount: float = 0.0):
        self.alphabet = alphabet
        self.discount = discount
        self.contexts = tuple(contexts)
        self.strength = strength
        self.adapt = adapt
        self.population = population
        self.run_cap = run_cap
        self.label = label

    # ------------------------------------------------------------------ fitting
    def counts_of(self, traces) -> ContextCounts:
        """The summed count table of ``traces`` under this model's contexts."""
        traces = as_traces(traces)
        if not traces:
            raise ContextError("no traces to fit")
        n_x = getattr(traces[0], "n_percepts", 16)
        n_y = getattr(traces[0], "n_actions", 4)
        return sum_counts([trace_counts(t, self.contexts, n_x, n_y, self.run_cap)
                           for t in traces])

    def fit(self, traces, y=None, background=None) -> ContextModel:
        """Count ``traces``; ``background``: all behaviours' traces (or their ContextCounts),
        the population the prior is fitted on (default: the behaviour's own traces)."""
        own = self.counts_of(traces)
        if background is None:
            pop = own
        elif isinstance(background, ContextCounts):
            pop = background
        else:
            pop = self.counts_of(background)
        return self.set_counts(own, pop)

    @classmethod
    def from_counts(cls, counts: ContextCounts, background: ContextCounts | None = None,
                    **params) -> ContextModel:
        """A fitted model from summed count tables (the reduce side of map/reduce):
        ``counts`` of the behaviour, ``background`` of all behaviours."""
        model = cls(contexts=counts.contexts, run_cap=counts.run_cap, **params)
        return model.set_counts(counts, background or counts)

    def set_counts(self, own: ContextCounts, population: ContextCounts) -> ContextModel:
        if own.spec != population.spec or own.contexts != self.contexts \
                or own.run_cap != self.run_cap:
            raise ContextError("the behaviour's and the population's counts must use this "
                               "model's contexts and alphabet")
        if not self.strength > 0 or not self.adapt >= 0 or not 0 <= self.population <= 1:
            raise ContextError(f"strength must be > 0, adapt >= 0 and population in [0, 1] "
                               f"(got {self.strength}, {self.adapt}, {self.population})")
        if not 0 <= self.discount <= 1:
            raise ContextError(f"discount must be in [0, 1] (got {self.discount})")
        if self.alphabet is not None or getattr(self, "alphabet_", None) is None:
            # (a loaded model keeps its file's alphabet when its population is rebuilt)
            self.alphabet_ = stored_alphabet(self.alphabet, own.n_percepts, own.n_actions)
        self.counts_ = own
        self.population_counts_ = population
        self.n_percepts_ = own.n_percepts
        self.n_actions_ = own.n_actions
        self.sizes_ = feature_sizes(self.contexts, own.n_percepts, own.n_actions, self.run_cap)
        self.divisors_ = level_divisors(self.sizes_)
        self.levels_ = level_tables(own)
        self.population_levels_ = level_tables(population)
        self.n_traces_ = own.n_traces
        self.n_observations_ = own.n_steps
        return self

    def _check_fitted(self) -> None:
        if not hasattr(self, "counts_"):
            raise NotFittedError("this ContextModel is not fitted yet; call fit(traces) or "
                                 "ContextModel.load(path)")

    # ------------------------------------------------------------------ scoring
    def log_proba(self, traces) -> list[np.ndarray]:
        """log P(y_t | h_t) of every step of every trace (adaptive)."""
        self._check_fitted()
        items = as_traces(traces)
        return [row[0] for row in context_log_proba([self], items)]

    def risk(self, traces, log_base: float = math.e) -> np.ndarray | float:
        """R(T) = −(1/m) Σ log P(y_t | h_t) of one trace, or an array for many."""
        self._check_fitted()
        risks = context_risks([self], traces, log_base)[0]
        return float(risks[0]) if is_single_trace(traces) else risks

    def score(self, traces, y=None) -> float:
        """Mean negative risk (higher is better), scikit-learn's convention."""
        return -float(np.mean(self.risk(as_traces(traces))))

    def predict_proba(self, traces) -> list[np.ndarray]:
        """P(· | h_t) before each step of each trace: arrays (m, |Y|), adaptive counts included
        up to (not including) step t. The row for step t is what a cloning policy samples."""
        self._check_fitted()
        return stream_rows(ContextStream([self]), traces)

    # -------------------------------------------------------------- model files
    def to_dict(self) -> dict:
        self._check_fitted()

        def triples(counts: ContextCounts) -> list[list[int]]:
            keys, table = counts.arrays()
            c, a = np.nonzero(table)
            return np.stack([keys[c], a, table[c, a]], axis=1).tolist()

        content = {
            "label": str(self.label), "contexts": list(self.contexts),
            "strength": float(self.strength), "adapt": float(self.adapt),
            "population": float(self.population), "run_cap": int(self.run_cap),
            "n_percepts": int(self.n_percepts_), "n_actions": int(self.n_actions_),
            "alphabet": getattr(self, "alphabet_", None), "n_traces": int(self.n_traces_),
            "population_traces": int(self.population_counts_.n_traces),
            "counts": triples(self.counts_), "population_counts": triples(
                self.population_counts_),
        }
        if self.discount:       # version 2: a reader of version 1 would ignore the discount
            return CONTEXT_FILE_V2.seal({**content, "discount": float(self.discount)})
        return CONTEXT_FILE.seal(content)

    def save(self, path: str | Path) -> Path:
        """Write the model file (compact JSON); returns the path."""
        return write_json(path, self.to_dict())

    @classmethod
    def from_dict(cls, data: dict, source: str = "model") -> ContextModel:
        """Rebuild a fitted model from :meth:`to_dict` output, checking every field."""
        version2 = isinstance(data, dict) and data.get("version") == CONTEXT_FILE_V2.version
        (CONTEXT_FILE_V2 if version2 else CONTEXT_FILE).check(data, source)
        try:
            model = cls(contexts=[str(c) for c in data["contexts"]],
                        strength=float(data["strength"]), adapt=float(data["adapt"]),
                        population=float(data["population"]), run_cap=int(data["run_cap"]),
                        label=str(data["label"]),
                        discount=float(data["discount"]) if version2 else 0.0)
            n_x, n_y = int(data["n_percepts"]), int(data["n_actions"])
            if n_x < 1 or n_y < 1:
                raise ValueError("alphabet size")
            sizes = feature_sizes(model.contexts, n_x, n_y, model.run_cap)
            n_ctx = int(np.prod(sizes, dtype=np.int64))

            def counts(triples, n_traces) -> ContextCounts:
                arr = np.asarray(triples, dtype=np.int64).reshape(-1, 3)
                if ((arr[:, 0] < 0) | (arr[:, 0] >= n_ctx) | (arr[:, 1] < 0)
                        | (arr[:, 1] >= n_y) | (arr[:, 2] <= 0)).any():
                    raise ValueError("count out of range")
                out = ContextCounts(model.contexts, n_x, n_y, model.run_cap, {}, int(n_traces))
                for c, a, k in arr.tolist():
                    row = out.table.setdefault(c, np.zeros(n_y, np.int64))
                    if row[a]:
                        raise ValueError("duplicate count")
                    row[a] = k
                return out

            own = counts(data["counts"], data["n_traces"])
            pop = counts(data["population_counts"], data["population_traces"])
            model.set_counts(own, pop)
            if data.get("alphabet") is not None:
                model.alphabet_ = data["alphabet"]
        except (KeyError, TypeError, ValueError, LfoError) as exc:
            raise ModelFileError(f"{source} has invalid content ({exc}); retrain it") from None
        return model

    @classmethod
    def load(cls, path: str | Path) -> ContextModel:
        """Read a model file written by :meth:`save` (JSON only, nothing is executed)."""
        return cls.from_dict(CONTEXT_FILE.read(path), source=f"model file {str(path)!r}")


def stream_rows(stream, traces) -> list[np.ndarray]:
    """``stream.predict_proba(x_t)[0]`` before each step of each trace, each trace from a
    reset stream: arrays (m, |Y|) (one model's rows, as a cloning policy samples them)."""
    out = []
    for trace in as_traces(traces):
        stream.reset()
        rows = []
        for x, a in zip(trace.percepts.tolist(), trace.actions.tolist()):
            rows.append(stream.predict_proba(x)[0])
            stream.update(x, a)
        out.append(np.array(rows).reshape(-1, stream.n_actions))
    return out


def is_context_file(data) -> bool:
    return isinstance(data, dict) and data.get("format") == CONTEXT_FORMAT


def _mixtures(models) -> bool:
    """True if ``models`` are chain mixtures (:mod:`lfo_recognizer.mixture`)."""
    models = list(models)
    return bool(models) and hasattr(models[0], "components_") and not isinstance(
        models[0], ContextModel)


def load_context_model(path: str | Path):
    """One context model file: a :class:`ContextModel` (versions 1 and 2) or a
    :class:`lfo_recognizer.mixture.ChainMixture` (version 3)."""
    data = CONTEXT_FILE.read(path)
    if isinstance(data, dict) and data.get("format") == CONTEXT_FORMAT \
            and data.get("version") == MIXTURE_VERSION:
        from lfo_recognizer.mixture import ChainMixture
        return ChainMixture.from_dict(data, source=f"model file {str(path)!r}")
    return ContextModel.from_dict(data, source=f"model file {str(path)!r}")


def open_stream(models, window: int = 100):
    """The running risks of one stream under ``models``: a :class:`ContextStream`, or a
    :class:`lfo_recognizer.mixture.MixtureStream` for chain mixtures (the same API)."""
    if _mixtures(models):
        from lfo_recognizer.mixture import MixtureStream
        return MixtureStream(models, window=window)
    return ContextStream(models, window=window)


def load_context_models(paths) -> list[ContextModel]:
    """Load several context model files; they must share contexts and alphabet.

    ``train`` fits one behaviour at a time, so the population prior is rebuilt here from the
    loaded behaviours together: the sum of their counts (what ``experiment`` uses too).
    """
    models = [load_context_model(p) for p in paths]
    if not models:
        raise ModelFileError("no context model files given; pass NAME.context.json files "
                             "written by 'ros2 run lfo_recognizer train'")
    if _mixtures(models):
        from lfo_recognizer.mixture import check_mixtures, rebuild_populations
        check_mixtures(models)
        rebuild_populations(models)
        return models
    check_compatible(models)
    population = sum_counts([m.counts_ for m in models])
    for m in models:
        m.set_counts(m.counts_, population)
    return models


def check_compatible(models: Sequence[ContextModel]) -> None:
    first = models[0]
    for m in models:
        if not isinstance(m, ContextModel):
            raise ModelFileError(f"context model {first.label!r} has one chain and "
                                 f"{m.label!r} is a chain mixture; retrain them together")
        m._check_fitted()
        if (m.contexts, m.n_percepts_, m.n_actions_, m.run_cap,
                getattr(m, "alphabet_", None)) != (
                first.contexts, first.n_percepts_, first.n_actions_, first.run_cap,
                getattr(first, "alphabet_", None)):
            raise ModelFileError(f"context models {first.label!r} and {m.label!r} use different "
                                 f"contexts or alphabets; retrain them together")


# ---------------------------------------------------------------- batch scoring
@dataclass
class UnionTables:
    """Per level, the union of the models' contexts: counts (n, M, A), totals, distinct."""

    keys: list[np.ndarray]
    counts: list[np.ndarray]
    totals: list[np.ndarray]
    distinct: list[np.ndarray]
    by_action: list[np.ndarray] = field(default_factory=list)   # counts as (n, A, M)
    action_bits: list[np.ndarray] = field(default_factory=list)  # (n, M) bit set of seen a


def union_tables(per_model: Sequence[Sequence[LevelTables]]) -> UnionTables:
    n_models, n_levels = len(per_model), len(per_model[0])
    out = UnionTables([], [], [], [])
    for k in range(n_levels):
        keys = np.unique(np.concatenate([levels[k].keys for levels in per_model]))
        n_a = per_model[0][k].counts.shape[1]
        counts = np.zeros((keys.size + 1, n_models, n_a))     # last row: unseen context
        for m, levels in enumerate(per_model):
            counts[np.searchsorted(keys, levels[k].keys), m] = levels[k].counts
        out.keys.append(keys)
        out.counts.append(counts)
        out.totals.append(counts.sum(axis=2))
        out.distinct.append((counts > 0).sum(axis=2).astype(np.float64))
        out.by_action.append(np.ascontiguousarray(counts.transpose(0, 2, 1)))
        bits = (counts > 0).astype(np.int64) @ (1 << np.arange(n_a, dtype=np.int64))
        out.action_bits.append(bits)
    return out


_POPCOUNT16 = np.array([bin(i).count("1") for i in range(1 << 16)], np.float64)
_POPCOUNT = _POPCOUNT16.tolist()


def _popcount(bits: int) -> int:
    return _POPCOUNT[bits] if bits < 65536 else bin(bits).count("1")


_LEHMER: dict[tuple[int, ...], int] = {}


def lehmer_rank(order: Sequence[int]) -> int:
    """:func:`lehmer_code` of one permutation, in plain Python (memoised)."""
    key = tuple(order)
    code = _LEHMER.get(key)
    if code is None:
        code = 0
        for i, v in enumerate(key):
            code = code * (len(key) - i) + sum(1 for w in key[i + 1:] if w < v)
        _LEHMER[key] = code
    return code


def popcount(bits: np.ndarray) -> np.ndarray:
    """The number of set bits of non-negative integers, as float64."""
    table = _POPCOUNT16
    out = table[bits & 0xFFFF]
    bits = bits >> 16
    while bits.any():
        out += table[bits & 0xFFFF]
        bits = bits >> 16
    return out


def _rows(keys: np.ndarray, query: np.ndarray) -> np.ndarray:
    """Row of each query key in ``keys``, or len(keys) (the zero row) if absent."""
    if keys.size == 0:
        return np.zeros(query.shape, np.int64)
    pos = np.minimum(np.searchsorted(keys, query), keys.size - 1)
    return np.where(keys[pos] == query, pos, keys.size)


def _runs(groups: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One stable sort of ``groups``: for each position, how many earlier positions hold the
    same value (cumcount); a dense id of its value; and the first position of each id."""
    order = np.argsort(groups, kind="stable")
    sorted_groups = groups[order]
    first = np.r_[True, sorted_groups[1:] != sorted_groups[:-1]]
    starts = np.maximum.accumulate(np.where(first, np.arange(groups.size), 0))
    count = np.empty(groups.size, np.int64)
    count[order] = np.arange(groups.size) - starts
    ids = np.empty(groups.size, np.int64)
    ids[order] = np.cumsum(first) - 1
    return count, ids, order[first]


def _chain(union: UnionTables, level_keys: list[np.ndarray], actions: np.ndarray,
           trace_ids: np.ndarray, strength: np.ndarray, adapt: np.ndarray,
           base: np.ndarray, priors: list[np.ndarray] | None = None,
           mix: np.ndarray | None = None, discount: np.ndarray | None = None
           ) -> list[np.ndarray]:
    """P_k(y_t | c_k) (N, M) of every level k by the Witten–Bell chain, with adaptive counts.

    The parent of level k is P_{k-1} (``base`` for k = 1), or with ``priors`` (the population's
    P_k) the mixture (1 − μ) P_{k-1} + μ prior_k, μ = ``mix`` per model.

    Adaptive counts of step t are the trace's own steps s < t in the same context:
    n(c, a) gains w · #(earlier (c, a)), n(c) gains w · #(earlier c), and u(c) gains the
    actions first seen in c earlier in the trace that the model had never seen in c.

    ``discount`` (per model, None: none): d subtracted from every training count n(c, a) > 0
    and given to the parent, d · u_train(c) (absolute discounting of the training counts).
    """
    p = base
    out = []
    n_a = union.counts[0].shape[2]
    adaptive = bool((adapt > 0).any())
    for k, ctx in enumerate(level_keys):
        rows = _rows(union.keys[k], ctx)
        n_ca = union.by_action[k][rows, actions]                                     # (N, M)
        n_c = union.totals[k][rows]
        u = union.distinct[k][rows]
        if discount is not None:        # absolute discount of the training counts only
            cut = discount * (n_ca > 0)
            freed = discount * u
        if adaptive:
            group = trace_ids * (int(ctx.max()) + 1) + ctx
            ca_key = group * n_a + actions
            # u(c) = |actions the model saw in c ∪ actions seen earlier in c in this trace|,
            # as bit sets: the earlier actions are those first seen in the group before t
            seen_ca, _, ca_first = _runs(ca_key)
            seen_c, group_id, _ = _runs(group)
            first_time = np.full((int(group_id.max()) + 1, n_a), np.iinfo(np.int64).max)
            first_time[group_id[ca_first], actions[ca_first]] = ca_first
            earlier = first_time[group_id] < np.arange(group.size)[:, None]   # (N, A)
            test_bits = earlier.astype(np.int64) @ (1 << np.arange(n_a, dtype=np.int64))
            u = popcount(union.action_bits[k][rows] | test_bits[:, None])
            n_ca = n_ca + adapt * seen_ca[:, None]
            n_c = n_c + adapt * seen_c[:, None]
        if priors is not None:
            p = (1 - mix) * p + mix * priors[k]
        mass = strength * u
        denom = n_c + mass
        empty = denom == 0                       # no evidence at this level: keep the parent
        if discount is None:
            p = (n_ca + (mass + empty) * p) / (denom + empty)
        else:
            p = (n_ca - cut + (mass + freed + empty) * p) / (denom + empty)
        out.append(p)
    return out


def context_log_proba(models: Sequence[ContextModel], traces, adaptive: bool = True
                      ) -> list[np.ndarray]:
    """log P(y_t | h_t) under every model: one (M, m) array per trace (vectorised).

    ``adaptive=False``: the models' fixed part only (training counts and population prior,
    the trace's own past ignored, as with ``adapt=0``): the evidence of
    :mod:`lfo_recognizer.switching`, ``ContextStream.last_fixed_log_proba`` in a stream.
    Chain mixtures (:class:`lfo_recognizer.mixture.ChainMixture`) are scored by
    :func:`lfo_recognizer.mixture.mixture_log_proba`."""
    if _mixtures(models):
        from lfo_recognizer.mixture import mixture_log_proba
        return mixture_log_proba(models, traces, adaptive)
    check_compatible(models)
    first = models[0]
    traces = as_traces(traces)
    own = union_tables([m.levels_ for m in models])
    shared_pop = all(m.population_counts_ is first.population_counts_
                     or m.population_counts_.table.keys() == first.population_counts_.table.keys()
                     and all(np.array_equal(v, first.population_counts_.table[c])
                             for c, v in m.population_counts_.table.items())
                     for m in models)
    pop = union_tables([m.population_levels_ for m in (models[:1] if shared_pop else models)])
    strength = np.array([m.strength for m in models], np.float64)
    # one population chain per distinct strength when the population is shared (models that
    # differ only in their own strength share it), else one per model
    pop_strength, pop_column = (np.unique(strength, return_inverse=True) if shared_pop
                                else (strength, np.arange(len(models))))
    adapt = np.array([m.adapt if adaptive else 0.0 for m in models], np.float64)
    mix = np.array([m.population for m in models], np.float64)
    discount = np.array([getattr(m, "discount", 0.0) for m in models], np.float64)
    discount = discount if discount.any() else None
    out: list[np.ndarray] = []
    chunk: list[Trace] = []
    size = 0

    def flush():
        if not chunk:
            return
        lengths = [len(t) for t in chunk]
        ys = np.concatenate([t.actions for t in chunk])
        ids = np.repeat(np.arange(len(chunk)), lengths)
        keys = np.concatenate([
            context_keys(cached_features(t, first.n_percepts_, first.n_actions_, first.run_cap),
                         first.contexts, first.sizes_) for t in chunk])
        level_keys = [keys // d for d in first.divisors_]
        uniform = np.full((keys.size, len(models)), 1.0 / first.n_actions_)
        n_pop = pop_strength.size
        priors = [p[:, pop_column] for p in
                  _chain(pop, level_keys, ys, ids, pop_strength, np.zeros(n_pop),
                         uniform[:, :n_pop])]
        log_p = np.log(_chain(own, level_keys, ys, ids, strength, adapt, uniform, priors,
                              mix, discount)[-1]).T
        out.extend(np.split(log_p, np.cumsum(lengths)[:-1], axis=1))
        chunk.clear()

    for trace in traces:
        chunk.append(trace)
        size += len(trace)
        if size >= CHUNK_STEPS:
            flush()
            size = 0
    flush()
    return out


def context_risks(models: Sequence[ContextModel], traces, log_base: float = math.e
                  ) -> np.ndarray:
    """R of every trace under every model: an (M, n) array. Accepts a pair of (n, m) arrays."""
    if isinstance(traces, tuple) and len(traces) == 2 and np.ndim(traces[0]) == 2:
        traces = [Trace(x, y) for x, y in zip(*traces)]
    items = as_traces(traces)
    scale = math.log(log_base)
    rows = context_log_proba(models, items)
    return np.stack([-r.sum(axis=1) / max(r.shape[1], 1) / scale for r in rows],
                    axis=1) if rows else np.zeros((len(models), 0))


# -------------------------------------------------------------------- streaming
class ContextHistory:
    """The per-step state of one stream: what the context features need of the past.

    ``key(x)`` is the finest context c_K of the next step given its percept x; ``push(x, a)``
    records the step. A cloning rollout keeps one per agent (:meth:`ContextModel.action_proba`
    or :class:`ContextStream` read it).
    """

    def __init__(self, model: ContextModel, features: Sequence[str] | None = None):
        """``features``: the features :meth:`key` encodes (default: the model's contexts)."""
        model._check_fitted()
        self.n_percepts, self.n_actions, self.run_cap = (model.n_percepts_, model.n_actions_,
                                                         model.run_cap)
        self.contexts = model.contexts if features is None else tuple(features)
        self.sizes = (model.sizes_ if features is None else
                      feature_sizes(self.contexts, self.n_percepts, self.n_actions, self.run_cap))
        self.reset()

    def reset(self) -> None:
        none = self.n_actions
        self.x1, self.y1, self.d1, self.d2, self.length = self.n_percepts, none, none, none, 0
        self.d3 = none
        self.previous = 0                              # length of the run before y1's
        self.previous2 = 0                             # length of the run before that
        self.order = list(range(self.n_actions))      # actions, most recently used first
        self._recency = lehmer_rank(self.order)
        self.steps = 0
        self.last_use = [-1] * self.n_actions          # step of each action's last use
        self._parity3_used = "parity3" in self.contexts

    def key(self, percept: int) -> int:
        values = self.values(percept)
        key = 0
        for name, size in zip(self.contexts, self.sizes):
            key = key * size + values[name]
        return key

    def values(self, percept: int) -> dict[str, int]:
        """Every feature's value for the next step, given its percept."""
        return {"x": percept, "y1": self.y1, "x1": self.x1, "d1": self.d1, "d2": self.d2,
                  "run": min(self.length, self.run_cap),
                  "parity": self.length % 2 if self.length else 2, "recency": self._recency,
                  "run_log2": min(self.length.bit_length(), LOG2_CAP),
                  "prev_run_log2": min(self.previous.bit_length(), LOG2_CAP),
                  "prev2_run_log2": min(self.previous2.bit_length(), LOG2_CAP),
                  "d3": self.d3, "run_long": min(self.length, LONG_RUN_CAP),
                  "prev_run_long": min(self.previous, LONG_RUN_CAP),
                  "prev2_run_long": min(self.previous2, LONG_RUN_CAP),
                  "long_prev_run": (min(self.previous, LONG_RUN_CAP)
                                    if self.length >= LONG_RUN_CAP else 0),
                  "long_prev2_run": (min(self.previous2, LONG_RUN_CAP)
                                     if self.length >= LONG_RUN_CAP else 0),
                  "parity3": self._parity3() if self._parity3_used else 0}

    def _parity3(self) -> int:
        third = self.last_use[self.order[2]] if self.n_actions >= 3 else -1
        return (self.steps - third) % 2 if third >= 0 else 2

    def push(self, percept: int, action: int) -> None:
        if self.length and action == self.y1:
            self.length += 1
        else:
            if self.length:
                self.d3, self.d2, self.d1 = self.d2, self.d1, self.y1
                self.previous2, self.previous = self.previous, self.length
            self.length = 1
        self.x1, self.y1 = percept, action
        self.last_use[action] = self.steps
        self.steps += 1
        if self.order[0] != action:
            self.order.remove(action)
            self.order.insert(0, action)
            self._recency = lehmer_rank(self.order)


class RunningRisk:
    """The running risks of a stream of per-step log-probabilities, one per model (shared by
    :class:`ContextStream` and :class:`lfo_recognizer.mixture.MixtureStream`): the subclass
    sets ``labels``, ``window`` and ``n_actions``, gives ``predict_proba(percept)``, calls
    :meth:`_reset_risks` when it resets and :meth:`_record` once per observation."""

    def _reset_risks(self) -> None:
        k = len(self.labels)
        self.steps = 0
        self._total = np.zeros(k)
        self._terms = np.zeros((self.window, k))
        self._window_sum = np.zeros(k)
        self.last_log_proba = np.zeros(k)
        self.last_fixed_log_proba = np.zeros(k)

    def _record(self, log_p: np.ndarray, total: np.ndarray | None = None) -> None:
        """Add one step's log P(y_t | h_t) per model (``total``: the new running sum, for a
        stream that computes it directly)."""
        slot = self.steps % self.window
        self._window_sum += log_p - self._terms[slot]
        self._terms[slot] = log_p
        if total is None:
            self._total += log_p
        else:
            self._total = total
        self.steps += 1
        self.last_log_proba = log_p

    def choose(self, percept: int, rng: np.random.Generator | None = None,
               model: int = 0) -> int:
        """An action for ``percept`` under model ``model``: sampled with ``rng``, else the
        most probable (ties to the lowest code). Call ``update`` with it afterwards."""
        p = self.predict_proba(percept)[model]
        if rng is None:
            return int(np.argmax(p))
        return int(rng.choice(self.n_actions, p=p / p.sum()))

    @property
    def risk(self) -> np.ndarray:
        """R over the whole run so far, one value per model (inf before the first step)."""
        if self.steps == 0:
            return np.full(len(self.labels), np.inf)
        return -self._total / self.steps

    @property
    def window_risk(self) -> np.ndarray:
        """R over the last ``window`` observations, one value per model."""
        if self.steps == 0:
            return np.full(len(self.labels), np.inf)
        return -self._window_sum / min(self.steps, self.window)

    def recognized(self, windowed: bool = False) -> str:
        """Label of the model with the smallest risk."""
        risk = self.window_risk if windowed else self.risk
        return self.labels[int(np.argmin(risk))]


class ContextStream(RunningRisk):
    """Running risk of one observation stream under several context models (like RiskStream).

    ``update(x, y)`` costs O(levels × models): per level one dictionary look-up of the context
    (the union of the models' contexts) and of its test-stream counts, then the Witten–Bell
    step for every model, in plain Python floats (a handful of models and levels: numpy's
    per-call overhead would cost more than the arithmetic). The risks equal
    :meth:`ContextModel.risk` of the trace so far (the window risk is the mean of the last
    ``window`` steps' −log P, each predicted from the whole stream so far). ``last_log_proba``
    holds the last step's log P(y_t | h_t) per model; ``last_fixed_log_proba`` the same under
    the models' fixed part (no adaptive counts: ``context_log_proba(.., adaptive=False)``),
    the evidence :mod:`lfo_recognizer.switching` watches.
    For a cloning rollout: ``predict_proba(x)`` is P(· | history, x) per model, then
    ``update(x, action)``.
    """

    def __init__(self, models: Sequence[ContextModel], window: int = 100):
        check_compatible(models)
        self.models = list(models)
        self.labels = [m.label for m in models]
        self.window = max(int(window), 1)
        first = models[0]
        self.history = ContextHistory(first)
        self.divisors = list(first.divisors_)
        self.n_actions = first.n_actions_
        self.n_models = len(models)
        self._strength = [float(m.strength) for m in models]
        self._adapt = [float(m.adapt) for m in models]
        self._mix = [float(m.population) for m in models]
        self._discount = [float(getattr(m, "discount", 0.0)) for m in models]
        own = union_tables([m.levels_ for m in models])
        self._pop = union_tables([m.population_levels_ for m in models])
        # per level: context -> (counts [model][action], totals [model], action bits [model])
        self._rows = [{int(c): (own.counts[k][i].tolist(), own.totals[k][i].tolist(),
                                own.action_bits[k][i].tolist())
                       for i, c in enumerate(keys.tolist())} for k, keys in enumerate(own.keys)]
        zeros = [0.0] * self.n_models
        self._unseen = ([[0.0] * self.n_actions for _ in models], zeros, [0] * self.n_models)
        self._prior: dict[int, list] = {}
        self._fixed: dict[tuple[int, int], np.ndarray] = {}   # (c_K, a) -> fixed log P
        self.reset()

    def reset(self) -> None:
        """Forget the stream (and its adaptive counts): the next observation starts a trace."""
        self.history.reset()
        self._reset_risks()
        # per level: context -> [test-stream counts per action, their sum, bit set of actions]
        self._test: list[dict[int, list]] = [{} for _ in self.divisors]

    def _prior_proba(self, key: int) -> list:
        """The population chain's P_k(· | c_k) of a finest context: [level][model][action]
        (memoised; the same formula as the batch scorer)."""
        p = self._prior.get(key)
        if p is None:
            level = np.full((self.n_models, self.n_actions), 1.0 / self.n_actions)
            strength = np.array(self._strength)[:, None]
            levels = []
            for k, divisor in enumerate(self.divisors):
                row = _rows(self._pop.keys[k], np.array([key // divisor]))[0]
                n_ca, n_c = self._pop.counts[k][row], self._pop.totals[k][row][:, None]
                mass = strength * self._pop.distinct[k][row][:, None]
                denom = n_c + mass
                empty = denom == 0
                level = (n_ca + (mass + empty) * level) / (denom + empty)
                levels.append(level.tolist())
            p = self._prior[key] = levels
        return p

    def _action_proba(self, key: int, action: int, adaptive: bool = True
                      ) -> tuple[list[float], list]:
        """P(action | h_t) per model for the finest context ``key``, and the level contexts
        (``adaptive=False``: without the stream's own counts)."""
        priors = self._prior_proba(key)
        p = [1.0 / self.n_actions] * self.n_models
        contexts = []
        models = range(self.n_models)
        strength, adapt, mix = self._strength, self._adapt, self._mix
        for k, divisor in enumerate(self.divisors):
            c = key // divisor
            contexts.append(c)
            counts, totals, bits = self._rows[k].get(c, self._unseen)
            test = self._test[k].get(c) if adaptive else None
            prior = priors[k]
            if test is None:
                n_ca = [counts[m][action] for m in models]
                n_c = totals
                u = [_popcount(b) for b in bits]
            else:
                seen_a, seen, seen_bits = test[0][action], test[1], test[2]
                n_ca = [counts[m][action] + adapt[m] * seen_a for m in models]
                n_c = [totals[m] + adapt[m] * seen for m in models]
                u = [_popcount(b | seen_bits) for b in bits]
            for m in models:
                parent = (1 - mix[m]) * p[m] + mix[m] * prior[m][action]
                mass = strength[m] * u[m]
                denom = n_c[m] + mass
                d = self._discount[m]
                if d:       # the training counts' absolute discount (ContextModel.discount)
                    p[m] = ((n_ca[m] - d * (counts[m][action] > 0)
                             + (mass + d * _popcount(bits[m])) * parent) / denom
                            if denom > 0 else parent)
                else:
                    p[m] = (n_ca[m] + mass * parent) / denom if denom > 0 else parent
        return p, contexts

    def predict_proba(self, percept: int) -> np.ndarray:
        """P(a | history so far, x_t = percept) for every model and action: (M, |Y|).

        A cloning rollout samples (or takes the argmax of) a row, then calls ``update``."""
        key = self.history.key(percept)
        return np.array([self._action_proba(key, a)[0]
                         for a in range(self.n_actions)]).T

    def update(self, percept: int, action: int) -> None:
        """Add one observation (x_t, y_t)."""
        key = self.history.key(percept)
        p, contexts = self._action_proba(key, action)
        log_p = np.log(p)
        bit = 1 << action
        for k, c in enumerate(contexts):          # the stream so far now includes this step
            test = self._test[k].get(c)
            if test is None:
                test = self._test[k][c] = [[0] * self.n_actions, 0, 0]
            test[0][action] += 1
            test[1] += 1
            test[2] |= bit
        self.history.push(percept, action)
        self._record(log_p)
        fixed = self._fixed.get((key, action))
        if fixed is None:       # depends on (c_K, a) only: memoised
            fixed = self._fixed[key, action] = np.log(self._action_proba(key, action, False)[0])
        self.last_fixed_log_proba = fixed
