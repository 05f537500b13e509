"""Choosing the context model's contexts and hyper-parameters on validation data.

The rule (documented in docs/recognition.md): **greedy forward selection on the validation
log-loss of the recogniser**. With one model per behaviour and a validation trace T of true
behaviour b, the recogniser's posterior (equal priors) is softmax_j(log P_j(T)), and its
log-loss is −log softmax_j(log P_j(T))[b] (nats, averaged over the validation traces): the
conditional likelihood of the labels, a smooth measure of the margin recognition needs.
Two alternatives were tried on the validation maps and rejected: the generative likelihood of
each model's own behaviour (it rewards contexts that predict actions well whether or not they
tell behaviours apart), and the count of misrecognised traces (piecewise constant, so greedy
steps stall: it stopped at the single feature ``d1`` with 18 of 90 traces wrong). The error
count is still recorded in the trail.

1. Start from no feature. Each round, append (as the next, finer level) the candidate feature
   that lowers the log-loss most; stop when none lowers it by more than ``tol`` nats. With
   ``insert=True`` a round tries every candidate at every position of the chain (coarsest
   first, between two levels, or finest), not only as the finest level: the finest context
   of a nested chain does not depend on the order, but the back-off path does, and a
   coarse level that is rarely met (say the 24-valued ``recency``) leaves every finer level
   unseen with it, so a trace of unseen contexts gets the same prediction from every model.
2. Then choose (strength, adapt, population) on a small grid by the same log-loss.
3. Optionally (``refine``: validation traces for this step; the grid experiment passes its
   40-map refinement set) refine each behaviour's own strength β, one behaviour at a time
   in a single pass: try β/2 and 2β for that behaviour and keep the better if it lowers the
   log-loss on ``refine`` by more than ``tol``. A behaviour's β is how far its fine contexts
   may stray from their parents: a random behaviour whose coin flips are the same in every
   context is modelled better with a larger β (its adaptive counts then do not learn a
   deterministic look-alike's stream), a deterministic one with a small β. The validation
   log-loss decides, not a hand-set value per behaviour. A per-behaviour parameter is
   resolved by that behaviour's traces and its look-alikes', so this step gets more maps
   than steps 1-2 (measured in docs/recognition.md); it stays cheap because one behaviour's
   log-likelihoods do not depend on the others' parameters, so each candidate rescores one
   model.

The validation set must be disjoint from the test set (``experiment`` draws its maps and agents
from their own seed streams and records them).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from itertools import product

import numpy as np

from lfo_recognizer.context import GRID_FEATURES, ContextModel, context_risks
from lfo_recognizer.traces import Trace

#: the hyper-parameter grid searched after the contexts
GRID = {"strength": (0.5, 2.0), "adapt": (0.3, 1.0), "population": (0.3, 1.0)}
#: step 3: each behaviour's strength times these is tried (one pass)
PER_MODEL_FACTORS = (0.5, 2.0)
#: the hyper-parameters used while the contexts are chosen
START = {"strength": 1.0, "adapt": 1.0, "population": 0.5}


@dataclass
class Selection:
    """What validation chose, and the trail that led there."""

    contexts: tuple[str, ...]
    params: dict
    errors: int
    log_loss: float
    trail: list[dict] = field(default_factory=list)
    #: behaviours whose own strength differs from ``params["strength"]`` (step 3)
    strengths: dict[str, float] = field(default_factory=dict)
    #: step 3's log-loss on its refinement traces (None: step 3 not run)
    refine_log_loss: float | None = None

    def as_dict(self) -> dict:
        return {"contexts": list(self.contexts), "params": self.params,
                "strengths": self.strengths, "errors": self.errors,
                "log_loss": round(self.log_loss, 6),
                "refine_log_loss": None if self.refine_log_loss is None
                else round(self.refine_log_loss, 6), "trail": self.trail}


def fit_models(train: dict[str, list[Trace]], contexts: Sequence[str],
               strengths: dict[str, float] | None = None, **params) -> list[ContextModel]:
    """One context model per behaviour, all backing off to the pooled population counts;
    ``strengths``: per-behaviour strengths replacing ``params["strength"]``."""
    return _fit_each(lambda **kw: ContextModel(contexts, **kw), train, strengths, params)


def fit_mixtures(train: dict[str, list[Trace]], chains: Sequence[Sequence[str]] | None = None,
                 strengths: dict[str, float] | None = None, **params) -> list:
    """One :class:`lfo_recognizer.mixture.ChainMixture` per behaviour (``chains``: default
    :data:`lfo_recognizer.mixture.DEFAULT_CHAINS`), each component backing off to the pooled
    population counts of its chain; ``strengths`` as :func:`fit_models`."""
    from lfo_recognizer.mixture import DEFAULT_CHAINS, ChainMixture

    chains = DEFAULT_CHAINS if chains is None else chains
    return _fit_each(lambda **kw: ChainMixture(chains, **kw), train, strengths, params)


def _fit_each(make, train: dict[str, list[Trace]], strengths: dict[str, float] | None,
              params: dict) -> list:
    """``make(label=.., **params).fit(traces, background=population)`` per behaviour, the
    population counted once over every behaviour's traces."""
    pooled = [t for traces in train.values() for t in traces]
    population = make(**params).counts_of(pooled)
    strengths = strengths or {}
    return [make(label=name, **{**params, **(
        {"strength": strengths[name]} if name in strengths else {})}).fit(
            traces, background=population) for name, traces in train.items()]


def validation_loss(models: Sequence[ContextModel], traces: Sequence[Trace],
                    truth: np.ndarray) -> tuple[int, float]:
    """(misrecognised traces, mean −log posterior of the true behaviour in nats)."""
    return loss_of(log_likelihoods(models, traces), truth)


def log_likelihoods(models: Sequence[ContextModel], traces: Sequence[Trace]) -> np.ndarray:
    """log P_j(T) of every trace under every model: (M, n)."""
    lengths = np.array([len(t) for t in traces])
    return -context_risks(models, traces) * lengths


def loss_of(log_lik: np.ndarray, truth: np.ndarray) -> tuple[int, float]:
    """(errors, log-loss) of log-likelihoods (M, n) against the true model indices."""
    top = log_lik.max(axis=0)
    log_post = log_lik - top - np.log(np.exp(log_lik - top).sum(axis=0))
    errors = int((log_lik.argmax(axis=0) != truth).sum())
    return errors, float(-log_post[truth, np.arange(log_lik.shape[1])].mean())


def select(train: dict[str, list[Trace]], validation: dict[str, list[Trace]],
           candidates: Sequence[str] = GRID_FEATURES, tol: float = 1e-3, max_levels: int = 5,
           grid: dict = GRID, progress=None, refine: dict[str, list[Trace]] | None = None,
           insert: bool = False, contexts: Sequence[str] | None = None) -> Selection:
    """Greedy forward selection of contexts, then the hyper-parameter grid (see module doc)."""
    names = list(train)
    traces = [t for name in names for t in validation[name]]
    truth = np.array([i for i, name in enumerate(names) for _ in validation[name]])
    trail: list[dict] = []

    def evaluate(contexts, params, strengths=None) -> tuple[int, float]:
        errors, loss = validation_loss(fit_models(train, contexts, strengths, **params),
                                       traces, truth)
        trail.append({"contexts": list(contexts), **params,
                      **({"strengths": dict(strengths)} if strengths else {}),
                      "errors": errors, "log_loss": round(loss, 6)})
        if progress is not None:
            progress.update()
        return errors, loss

    def better(a: tuple[int, float], b: tuple[int, float]) -> bool:
        """A log-loss lower by more than ``tol`` (the error count is recorded, not used)."""
        return a[1] < b[1] - tol

    chosen: list[str] = list(contexts or [])
    best = (len(traces) + 1, np.inf) if contexts is None else evaluate(chosen, START)
    while contexts is None and len(chosen) < max_levels:
        positions = range(len(chosen) + 1) if insert else (len(chosen),)
        chains = [tuple(chosen[:i] + [f] + chosen[i:]) for f in candidates
                  if f not in chosen for i in positions]
        scores = {chain: evaluate(list(chain), START) for chain in chains}
        if not scores:
            break
        chain = min(scores, key=lambda c: scores[c][1])
        if not better(scores[chain], best):
            break
        best = scores[chain]
        chosen = list(chain)
    params = dict(START)
    for values in product(*grid.values()):
        candidate = dict(zip(grid, values))
        score = evaluate(chosen, candidate)
        if better(score, best):
            params, best = candidate, score
    strengths: dict[str, float] = {}
    refined = None
    if refine is not None:
        r_traces = [t for name in names for t in refine[name]]
        r_truth = np.array([i for i, name in enumerate(names) for _ in refine[name]])
        models = fit_models(train, chosen, **params)
        log_lik = log_likelihoods(models, r_traces)
        refined = loss_of(log_lik, r_truth)
        trail.append({"contexts": list(chosen), **params, "refine": True,
                      "errors": refined[0], "log_loss": round(refined[1], 6)})
        for i, name in enumerate(names):
            for factor in PER_MODEL_FACTORS:
                value = params["strength"] * factor
                model = ContextModel(chosen, label=name, **{**params, "strength": value}).fit(
                    train[name], background=models[i].population_counts_)
                trial = log_lik.copy()
                trial[i] = log_likelihoods([model], r_traces)[0]
                score = loss_of(trial, r_truth)
                trail.append({"contexts": list(chosen), **params, "refine": True,
                              "strengths": {**strengths, name: value}, "errors": score[0],
                              "log_loss": round(score[1], 6)})
                if progress is not None:
                    progress.update()
                if better(score, refined):
                    strengths, refined, best_row = {**strengths, name: value}, score, trial[i]
            if name in strengths:
                log_lik[i] = best_row
    return Selection(tuple(chosen), params, best[0], best[1], trail, strengths,
                     None if refined is None else refined[1])
