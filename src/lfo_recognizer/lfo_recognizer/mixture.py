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
from pathlib import Path

import numpy as np

from lfo_recognizer.context import (
    CONTEXT_FORMAT,
    DEFAULT_ADAPT,
    DEFAULT_CONTEXTS,
    DEFAULT_POPULATION,
    DEFAULT_RUN_CAP,
    DEFAULT_STRENGTH,
    ContextCounts,
    ContextError,
    ContextModel,
    ContextStream,
    sum_counts,
)
from lfo_recognizer.model_files import FileKind, write_json
from lfo_recognizer.pfa import ModelFileError, NotFittedError
from lfo_recognizer.traces import Trace, as_traces

MIXTURE_VERSION = 3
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
    chains = tuple(tuple(f.strip() for f in part.split(",") if f.strip())
                   for part in text.split(";") if part.strip())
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
        return float(values[0]) if isinstance(traces, Trace) else values

    def score(self, traces, y=None) -> float:
        """Mean log-likelihood per step (higher is better, scikit-learn convention)."""
        rows = self.log_proba(traces)
        return float(np.concatenate(rows).mean()) if rows else 0.0

    def predict_proba(self, traces) -> list[np.ndarray]:
        """P(· | h_t) before each step of each trace: arrays (m, |Y|) (the rows a cloning
        policy samples), the posterior-weighted average of the components' rows."""
        self._check_fitted()
        out = []
        stream = MixtureStream([self])
        for trace in as_traces(traces):
            stream.reset()
            rows = []
            for x, a in zip(trace.percepts.tolist(), trace.actions.tolist()):
                rows.append(stream.predict_proba(x)[0])
                stream.update(x, a)
            out.append(np.array(rows).reshape(-1, self.n_actions_))
        return out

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


def is_mixture(models) -> bool:
    """True if ``models`` (a model or a sequence of them) are chain mixtures."""
    if isinstance(models, ChainMixture):
        return True
    return bool(models) and isinstance(list(models)[0], ChainMixture)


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
    its per-step values are the differences. ``adaptive=False``: the components' fixed parts
    (the switch detector's evidence), averaged the same way."""
    from lfo_recognizer.context import context_log_proba

    check_mixtures(models)
    traces = as_traces(traces)
    per_chain = [context_log_proba(parts, traces, adaptive) for parts in components_of(models)]
    out = []
    for i in range(len(traces)):
        cumulative = np.cumsum(np.stack([rows[i] for rows in per_chain]), axis=2)  # C, M, m
        total = _log_mean_exp(cumulative)                                           # M, m
        out.append(np.diff(total, axis=1, prepend=0.0) if total.size else total)
    return out


def _log_mean_exp(values: np.ndarray) -> np.ndarray:
    """log((1/C) Σ_c exp(values[c])) over the first axis, stably."""
    top = values.max(axis=0)
    top = np.where(np.isfinite(top), top, 0.0)
    return top + np.log(np.exp(values - top).mean(axis=0))


class MixtureStream:
    """:class:`~lfo_recognizer.context.ContextStream` for chain mixtures: one stream per
    chain, combined by each behaviour's posterior over its chains (the same API, the same
    risks as the batch :func:`mixture_log_proba`)."""

    def __init__(self, models: Sequence[ChainMixture], window: int = 100):
        check_mixtures(models)
        self.models = list(models)
        self.labels = [m.label for m in models]
        self.window = max(int(window), 1)
        self.n_actions = models[0].n_actions_
        self.streams = [ContextStream(parts, window=self.window)
                        for parts in components_of(self.models)]
        self.reset()

    def reset(self) -> None:
        """Forget the stream: the next observation starts a trace."""
        k = len(self.labels)
        for stream in self.streams:
            stream.reset()
        self.steps = 0
        self._total = np.zeros(k)
        self._terms = np.zeros((self.window, k))
        self._window_sum = np.zeros(k)
        self._fixed_sums = np.zeros((len(self.streams), k))
        self._fixed_total = np.zeros(k)
        self.last_log_proba = np.zeros(k)
        self.last_fixed_log_proba = np.zeros(k)

    def _component_totals(self) -> np.ndarray:
        """Σ_t log P_{j,c}(y_t | h_t) so far: (C, M)."""
        return np.stack([s._total for s in self.streams])

    def predict_proba(self, percept: int) -> np.ndarray:
        """P(a | history so far, x_t = percept) per model: (M, |Y|), each behaviour's
        components weighted by its posterior over them."""
        totals = self._component_totals()
        weights = np.exp(totals - totals.max(axis=0))
        weights /= weights.sum(axis=0)                                     # C, M
        rows = np.stack([s.predict_proba(percept) for s in self.streams])  # C, M, A
        return np.einsum("cm,cma->ma", weights, rows)

    def choose(self, percept: int, rng: np.random.Generator | None = None,
               model: int = 0) -> int:
        """An action for ``percept`` under model ``model`` (as ContextStream.choose)."""
        p = self.predict_proba(percept)[model]
        if rng is None:
            return int(np.argmax(p))
        return int(rng.choice(self.n_actions, p=p / p.sum()))

    def update(self, percept: int, action: int) -> None:
        """Add one observation (x_t, y_t)."""
        for stream in self.streams:
            stream.update(percept, action)
        total = _log_mean_exp(self._component_totals())
        log_p = total - self._total
        self._fixed_sums += np.stack([s.last_fixed_log_proba for s in self.streams])
        fixed_total = _log_mean_exp(self._fixed_sums)
        self.last_fixed_log_proba = fixed_total - self._fixed_total
        self._fixed_total = fixed_total
        slot = self.steps % self.window
        self._window_sum += log_p - self._terms[slot]
        self._terms[slot] = log_p
        self._total = total
        self.steps += 1
        self.last_log_proba = log_p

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


__all__ = ["DEFAULT_CHAINS", "MIXTURE_FILE", "ChainMixture", "MixtureStream", "check_mixtures",
           "components_of", "is_mixture", "mixture_log_proba", "parse_chains",
           "rebuild_populations"]
