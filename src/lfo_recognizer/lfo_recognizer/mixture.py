"""A behaviour model that averages context models over several back-off chains (Bayes).

A :class:`~lfo_recognizer.context.ContextModel` backs off along one chain of contexts, coarse
to fine. Which chain suits a behaviour depends on the behaviour and on the map: CRASH's state
is its last move (``y1, x``), ZIGZAG's its sweep directions (``recency``), and a chain whose
coarse level is a rarely met context (the 24-valued ``recency``) leaves a trace of unseen
contexts with the same prediction under every model. :class:`ChainMixture` gives every
behaviour all the chains of a fixed candidate list (:data:`DEFAULT_CHAINS`), one
``ContextModel`` per chain (a *component*, same hyper-parameters), and scores a trace by the
Bayesian model average with a uniform prior over the C components:

    P_j(T) = (1/C) Σ_c P_{j,c}(T),        log P_j(T) = logsumexp_c log P_{j,c}(T) − log C.

Its per-step predictive is the posterior-weighted mixture
P_j(y_t | h_t) = Σ_c w_{j,c}(t) P_{j,c}(y_t | h_t), w_{j,c}(t) ∝ P_{j,c}(y_1..y_{t−1} | x..),
so Σ_t log P_j(y_t | h_t) = log P_j(T) exactly (the chain rule): the risk stays
−(1/m) Σ_t log P(y_t | h_t), it streams at O(C × levels × models) per observation
(:class:`MixtureStream`), and its risk equals the batch one. The average costs at most
log C nats over a whole trace against the best chain for that trace (not per step), so each
behaviour's model is as good as its best chain on every trace, without choosing one chain for
all behaviours and maps. Context-tree weighting averages over tree structures the same way.

Each component is a ``ContextModel`` with its own adaptive counts and population prior; the
population of component c is the sum of every behaviour's counts under chain c (as
:func:`lfo_recognizer.context.load_context_models` rebuilds it for single models).

Model file: ``format: lfo-context``, ``version: 3`` (:data:`MIXTURE_FILE`), with the label and
``components``, each a complete sealed ``lfo-context`` version 1/2 file of one chain.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lfo_recognizer.context import (
    _POPCOUNT,
    CONTEXT_FORMAT,
    DEFAULT_ADAPT,
    DEFAULT_CONTEXTS,
    DEFAULT_POPULATION,
    DEFAULT_RUN_CAP,
    DEFAULT_STRENGTH,
    MIXTURE_VERSION,
    ContextCounts,
    ContextError,
    ContextHistory,
    ContextModel,
    RunningRisk,
    _rows,
    parse_contexts,
    stream_rows,
    sum_counts,
    union_tables,
)
from lfo_recognizer.model_files import FileKind, write_json
from lfo_recognizer.pfa import ModelFileError, NotFittedError
from lfo_recognizer.traces import as_traces, is_single_trace

MIXTURE_FILE = FileKind(CONTEXT_FORMAT, MIXTURE_VERSION, "model file", ModelFileError,
                        "train one with 'ros2 run lfo_recognizer train'", "retrain",
                        "lfo_recognizer")
#: The candidate chains (coarse to fine) every behaviour averages over, in this order: the
#: recognition experiment's selected chain first, then the candidates that tools/
#: per_behaviour_chains.py and tools/switch_evidence.py compared one at a time (listed there
#: before the mixture was built; docs/recognition.md). No selection among them: the average
#: weighs them by each trace's own likelihood.
DEFAULT_CHAINS: tuple[tuple[str, ...], ...] = (
    tuple(DEFAULT_CONTEXTS), ("y1", "x"), ("y1", "x", "parity"), ("y1", "x", "recency"),
    ("x", "y1", "recency", "parity"), ("y1", "x", "recency", "parity"),
    ("x", "recency", "parity"), ("recency", "x"), ("y1", "x", "parity", "recency"))


def parse_chains(text: str) -> tuple[tuple[str, ...], ...]:
    """``"recency,x,parity;y1,x"`` -> chains (``;`` between chains, ``,`` within one)."""
    chains = tuple(parse_contexts(part) for part in text.split(";") if part.strip())
    if not chains or not all(chains):
        raise ContextError(f"chains {text!r}: give chains as 'f1,f2;f1,f2,f3'")
    return chains


class ChainMixture:
    """A behaviour's action model: the Bayesian average of context models over several chains
    (module doc; scikit-learn style, like :class:`~lfo_recognizer.context.ContextModel`).

    Parameters
    ----------
    chains : the components' context chains (coarse to fine), at least one.
    strength, adapt, population, run_cap, label, alphabet, discount :
        as :class:`~lfo_recognizer.context.ContextModel`, shared by every component.
    """

    def __init__(self, chains: Sequence[Sequence[str]] = DEFAULT_CHAINS,
                 strength: float = DEFAULT_STRENGTH, adapt: float = DEFAULT_ADAPT,
                 population: float = DEFAULT_POPULATION, run_cap: int = DEFAULT_RUN_CAP,
                 label: str = "", alphabet=None, discount: float = 0.0):
        self.chains = tuple(tuple(c) for c in chains)
        self.strength = strength
        self.adapt = adapt
        self.population = population
        self.run_cap = run_cap
        self.label = label
        self.alphabet = alphabet
        self.discount = discount

    def _component(self, chain) -> ContextModel:
        return ContextModel(chain, strength=self.strength, adapt=self.adapt,
                            population=self.population, run_cap=self.run_cap,
                            label=self.label, alphabet=self.alphabet, discount=self.discount)

    # ------------------------------------------------------------------ fitting
    def fit(self, traces, y=None, background=None) -> ChainMixture:
        """Fit every component on ``traces``; ``background``: all behaviours' traces (or a
        list of their ContextCounts, one per chain), the population of the priors."""
        if not self.chains:
            raise ContextError("a chain mixture needs at least one chain")
        traces = as_traces(traces)
        parts = []
        for i, chain in enumerate(self.chains):
            pop = background[i] if _is_counts_list(background) else background
            parts.append(self._component(chain).fit(traces, background=pop))
        return self.set_components(parts)

    def counts_of(self, traces) -> list[ContextCounts]:
        """The summed count tables of ``traces``, one per chain."""
        return [self._component(chain).counts_of(traces) for chain in self.chains]

    @classmethod
    def from_counts(cls, counts: Sequence[ContextCounts],
                    background: Sequence[ContextCounts] | None = None,
                    **params) -> ChainMixture:
        """A fitted mixture from per-chain count tables (the reduce side of map/reduce)."""
        model = cls(chains=[c.contexts for c in counts], **params)
        background = background or counts
        return model.set_components([
            model._component(own.contexts).set_counts(own, pop)
            for own, pop in zip(counts, background)])

    def set_components(self, components: Sequence[ContextModel]) -> ChainMixture:
        components = list(components)
        if not components:
            raise ContextError("a chain mixture needs at least one component")
        self.chains = tuple(m.contexts for m in components)
        self.components_ = components
        first = components[0]
        self.n_percepts_, self.n_actions_ = first.n_percepts_, first.n_actions_
        self.alphabet_ = getattr(first, "alphabet_", None)
        self.n_traces_ = first.n_traces_
        self.n_observations_ = first.n_observations_
        return self

    def _check_fitted(self) -> None:
        if not hasattr(self, "components_"):
            raise NotFittedError("this ChainMixture is not fitted yet; call fit(traces) or "
                                 "load a model file")

    # ------------------------------------------------------------------ scoring
    def log_proba(self, traces) -> list[np.ndarray]:
        """log P(y_t | h_t) of every step of every trace (the mixture's predictive)."""
        self._check_fitted()
        return [row[0] for row in mixture_log_proba([self], as_traces(traces))]

    def risk(self, traces, log_base: float = math.e) -> np.ndarray | float:
        """R(T) = −(1/m) Σ_t log P(y_t | h_t) per trace (a float for one trace)."""
        items = as_traces(traces)
        values = np.array([-r.sum() / max(r.size, 1) for r in self.log_proba(items)])
        values /= math.log(log_base)
        return float(values[0]) if is_single_trace(traces) else values

    def score(self, traces, y=None) -> float:
        """Mean negative risk (higher is better), scikit-learn's convention; as
        :meth:`ContextModel.score`."""
        return -float(np.mean(self.risk(as_traces(traces))))

    def predict_proba(self, traces) -> list[np.ndarray]:
        """P(· | h_t) before each step of each trace: arrays (m, |Y|) (the rows a cloning
        policy samples), the posterior-weighted average of the components' rows."""
        self._check_fitted()
        return stream_rows(MixtureStream([self]), traces)

    # -------------------------------------------------------------- model files
    def to_dict(self) -> dict:
        self._check_fitted()
        return MIXTURE_FILE.seal({"label": str(self.label),
                                  "components": [m.to_dict() for m in self.components_]})

    def save(self, path: str | Path) -> Path:
        """Write the model file (compact JSON); returns the path."""
        return write_json(path, self.to_dict())

    @classmethod
    def from_dict(cls, data: dict, source: str = "model") -> ChainMixture:
        """Rebuild a fitted mixture from :meth:`to_dict` output, checking every field."""
        MIXTURE_FILE.check(data, source)
        parts = data.get("components")
        if not isinstance(parts, list) or not parts:
            raise ModelFileError(f"{source} has invalid content (no components); retrain it")
        components = [ContextModel.from_dict(p, source=f"{source}, component {i + 1}")
                      for i, p in enumerate(parts)]
        first = components[0]
        for m in components[1:]:
            if ((m.label, m.n_percepts_, m.n_actions_, m.strength, m.adapt, m.population,
                 m.run_cap, getattr(m, "alphabet_", None)) !=
                    (first.label, first.n_percepts_, first.n_actions_, first.strength,
                     first.adapt, first.population, first.run_cap,
                     getattr(first, "alphabet_", None))):
                raise ModelFileError(f"{source} has invalid content (components differ in "
                                     f"label, alphabet or hyper-parameters); retrain it")
        if str(data.get("label")) != first.label:
            raise ModelFileError(f"{source} has invalid content (label); retrain it")
        model = cls(chains=[m.contexts for m in components], strength=first.strength,
                    adapt=first.adapt, population=first.population, run_cap=first.run_cap,
                    label=first.label, discount=first.discount)
        return model.set_components(components)

    @classmethod
    def load(cls, path: str | Path) -> ChainMixture:
        """Read a model file written by :meth:`save` (JSON only, nothing is executed)."""
        return cls.from_dict(MIXTURE_FILE.read(path), source=f"model file {str(path)!r}")


def _is_counts_list(background) -> bool:
    return (isinstance(background, (list, tuple)) and bool(background)
            and isinstance(background[0], ContextCounts))


def check_mixtures(models: Sequence[ChainMixture]) -> None:
    """Mixtures scored together must share their chains (in order) and alphabet."""
    first = models[0]
    for m in models:
        if not isinstance(m, ChainMixture):
            raise ModelFileError(f"context model {m.label!r} has one chain and "
                                 f"{first.label!r} a chain mixture; retrain them together")
        m._check_fitted()
        if (m.chains, m.n_percepts_, m.n_actions_, m.alphabet_) != (
                first.chains, first.n_percepts_, first.n_actions_, first.alphabet_):
            raise ModelFileError(f"context models {first.label!r} and {m.label!r} use different "
                                 f"chains or alphabets; retrain them together")


def components_of(models: Sequence[ChainMixture]) -> list[list[ContextModel]]:
    """Per chain, the behaviours' components (each list scores like single-chain models)."""
    return [[m.components_[c] for m in models] for c in range(len(models[0].chains))]


def rebuild_populations(models: Sequence[ChainMixture]) -> None:
    """Each component's population = the sum of every behaviour's counts under its chain."""
    for parts in components_of(models):
        population = sum_counts([m.counts_ for m in parts])
        for m in parts:
            m.set_counts(m.counts_, population)


def mixture_log_proba(models: Sequence[ChainMixture], traces, adaptive: bool = True
                      ) -> list[np.ndarray]:
    """log P(y_t | h_t) of the mixtures' predictive: one (M, m) array per trace.

    Per chain, every behaviour's component is scored at once
    (:func:`lfo_recognizer.context.context_log_proba`); the mixture's cumulative
    log-likelihood is the log-mean-exp over chains of the components' cumulative sums, and
    its per-step values are the differences.

    ``adaptive=False``: the switch detector's evidence, the components' fixed parts averaged
    **per step** with fixed uniform weights, log((1/C) Σ_c P_{j,c}(y_t | h_t)). The posterior
    weights of the average above learn from the stream like the adaptive counts do, which a
    CUSUM's pre- and post-change densities must not (:mod:`lfo_recognizer.switching`); on the
    bench's validation runs the per-step average detected more switches at the same false
    alarms (docs/recognition.md)."""
    from lfo_recognizer.context import context_log_proba

    check_mixtures(models)
    traces = as_traces(traces)
    per_chain = [context_log_proba(parts, traces, adaptive) for parts in components_of(models)]
    out = []
    for i in range(len(traces)):
        steps = np.stack([rows[i] for rows in per_chain])                           # C, M, m
        if not adaptive:
            out.append(_log_mean_exp(steps) if steps.size else steps[0])
            continue
        total = _log_mean_exp(np.cumsum(steps, axis=2))                             # M, m
        out.append(np.diff(total, axis=1, prepend=0.0) if total.size else total)
    return out


def _log_mean_exp(values: np.ndarray) -> np.ndarray:
    """log((1/C) Σ_c exp(values[c])) over the first axis, stably (values are finite)."""
    top = values.max(axis=0)
    return top + np.log(np.exp(values - top).sum(axis=0)) - math.log(values.shape[0])


@dataclass
class _Node:
    """One context of the chains' prefix trie: a back-off level shared by every chain that
    starts with its prefix (its predictions depend on the prefix only)."""

    parent: int                          # index of the parent node, -1 for a first level
    feature: str                         # the feature this level appends
    size: int                            # its number of values
    rows: dict                           # context -> (counts [model][action], totals, bits)
    population: object                   # UnionTables of one level: the population's counts
    priors: dict = field(default_factory=dict)    # context -> population P(· | c) [model][a]
    test: dict = field(default_factory=dict)      # context -> [counts per action, sum, bits]


class MixtureStream(RunningRisk):
    """:class:`~lfo_recognizer.context.ContextStream` for chain mixtures (the same API, the
    same risks as the batch :func:`mixture_log_proba`).

    The chains' levels form a prefix trie: chains that start alike (``y1 < x`` begins five of
    the nine default chains) share their first levels, whose counts, priors and predictions
    depend on the prefix only, so each shared level is computed once per observation. One
    :class:`~lfo_recognizer.context.ContextHistory` gives every feature; each chain's
    prediction is that of its last level, and each behaviour's components are combined by its
    posterior over them (the chains' running log-likelihoods)."""

    def __init__(self, models: Sequence[ChainMixture], window: int = 100):
        check_mixtures(models)
        self.models = list(models)
        self.labels = [m.label for m in models]
        self.window = max(int(window), 1)
        first = models[0]
        self.n_actions = first.n_actions_
        self.n_models = len(models)
        part = first.components_[0]
        self.history = ContextHistory(part, sorted({f for c in first.chains for f in c}))
        self._strength = [float(m.strength) for m in models]
        self._adapt = [float(m.adapt) for m in models]
        self._mix = [float(m.population) for m in models]
        self._discount = [float(getattr(m, "discount", 0.0)) for m in models]
        self._params = list(zip(self._strength, self._adapt, self._mix, self._discount))
        if first.n_actions_ > 16:
            raise ContextError("chain mixtures stream at most 16 actions")
        self.nodes: list[_Node] = []
        self.leaves: list[int] = []
        index: dict[tuple[str, ...], int] = {}
        for c, chain in enumerate(first.chains):
            parts = [m.components_[c] for m in models]
            for k in range(len(chain)):
                prefix = chain[:k + 1]
                if prefix in index:
                    continue
                own = union_tables([[m.levels_[k]] for m in parts])
                rows = {int(key): (own.counts[0][i].tolist(), own.totals[0][i].tolist(),
                                   own.action_bits[0][i].tolist())
                        for i, key in enumerate(own.keys[0].tolist())}
                index[prefix] = len(self.nodes)
                self.nodes.append(_Node(index[prefix[:-1]] if k else -1, chain[k],
                                        parts[0].sizes_[k], rows,
                                        union_tables([[m.population_levels_[k]]
                                                      for m in parts])))
            self.leaves.append(index[chain])
        zeros = [0.0] * self.n_models
        self._unseen = ([[0.0] * self.n_actions for _ in models], zeros, [0] * self.n_models)
        self._uniform = [1.0 / self.n_actions] * self.n_models
        self._fixed: dict[tuple, np.ndarray] = {}
        self.reset()

    def reset(self) -> None:
        """Forget the stream: the next observation starts a trace."""
        self.history.reset()
        for node in self.nodes:
            node.test = {}
        self._chains = np.zeros((len(self.leaves), len(self.labels)))   # Σ_t log P_{j,c}
        self._reset_risks()

    # ------------------------------------------------------------------ one step
    def _keys(self, percept: int) -> list[int]:
        values = self.history.values(percept)
        keys = []
        for node in self.nodes:
            base = keys[node.parent] if node.parent >= 0 else 0
            keys.append(base * node.size + values[node.feature])
        return keys

    def _prior(self, i: int, key: int) -> list:
        """The population chain's P(· | c) at node i: [model][action] (memoised)."""
        node = self.nodes[i]
        p = node.priors.get(key)
        if p is None:
            parent = (np.array(self._prior(node.parent, key // node.size))
                      if node.parent >= 0 else
                      np.full((self.n_models, self.n_actions), 1.0 / self.n_actions))
            pop = node.population
            row = _rows(pop.keys[0], np.array([key]))[0]
            n_ca, n_c = pop.counts[0][row], pop.totals[0][row][:, None]
            mass = np.array(self._strength)[:, None] * pop.distinct[0][row][:, None]
            denom = n_c + mass
            empty = denom == 0
            p = node.priors[key] = ((n_ca + (mass + empty) * parent) / (denom + empty)).tolist()
        return p

    def _proba(self, keys: list[int], action: int, adaptive: bool = True) -> list[list[float]]:
        """P_k(action | c_k) per node and model (the Witten-Bell chain of ContextStream,
        the same formula and order of operations)."""
        out: list[list[float]] = []
        params = self._params
        popcount = _POPCOUNT
        for i, node in enumerate(self.nodes):
            key = keys[i]
            p = out[node.parent] if node.parent >= 0 else self._uniform
            counts, totals, bits = node.rows.get(key, self._unseen)
            test = node.test.get(key) if adaptive else None
            prior = node.priors.get(key) or self._prior(i, key)
            level = []
            if test is None:
                seen_a = seen = seen_bits = 0
            else:
                seen_a, seen, seen_bits = test[0][action], test[1], test[2]
            for m, (strength, adapt, mix, d) in enumerate(params):
                parent = (1 - mix) * p[m] + mix * prior[m][action]
                if test is None:
                    n_ca, n_c, u = counts[m][action], totals[m], popcount[bits[m]]
                else:
                    n_ca = counts[m][action] + adapt * seen_a
                    n_c = totals[m] + adapt * seen
                    u = popcount[bits[m] | seen_bits]
                mass = strength * u
                denom = n_c + mass
                if denom <= 0:
                    level.append(parent)
                elif d:     # the training counts' absolute discount (ContextModel.discount)
                    level.append((n_ca - d * (counts[m][action] > 0)
                                  + (mass + d * popcount[bits[m]]) * parent) / denom)
                else:
                    level.append((n_ca + mass * parent) / denom)
            out.append(level)
        return out

    def predict_proba(self, percept: int) -> np.ndarray:
        """P(a | history so far, x_t = percept) per model: (M, |Y|), each behaviour's
        components weighted by its posterior over them."""
        keys = self._keys(percept)
        rows = np.array([[self._proba(keys, a)[leaf] for leaf in self.leaves]
                         for a in range(self.n_actions)])                   # A, C, M
        weights = np.exp(self._chains - self._chains.max(axis=0))
        weights /= weights.sum(axis=0)                                      # C, M
        return np.einsum("cm,acm->ma", weights, rows)

    def update(self, percept: int, action: int) -> None:
        """Add one observation (x_t, y_t)."""
        keys = self._keys(percept)
        levels = self._proba(keys, action)
        self._chains += np.log([levels[leaf] for leaf in self.leaves])
        bit = 1 << action
        for node, key in zip(self.nodes, keys):
            test = node.test.get(key)
            if test is None:
                test = node.test[key] = [[0] * self.n_actions, 0, 0]
            test[0][action] += 1
            test[1] += 1
            test[2] |= bit
        self.history.push(percept, action)
        memo = (*keys, action)
        fixed = self._fixed.get(memo)
        if fixed is None:       # depends on the contexts and the action only: memoised
            fixed_levels = self._proba(keys, action, adaptive=False)
            fixed = self._fixed[memo] = _log_mean_exp(
                np.log([fixed_levels[leaf] for leaf in self.leaves]))
        self.last_fixed_log_proba = fixed
        total = _log_mean_exp(self._chains)
        self._record(total - self._total, total)


__all__ = ["DEFAULT_CHAINS", "MIXTURE_FILE", "ChainMixture", "MixtureStream", "check_mixtures",
           "components_of", "mixture_log_proba", "parse_chains",
           "rebuild_populations"]
