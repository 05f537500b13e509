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
   that lowers the log-loss most; stop when none lowers it by more than ``tol`` nats.
2. Then choose (strength, adapt, population) on a small grid by the same log-loss.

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

    def as_dict(self) -> dict:
        return {"contexts": list(self.contexts), "params": self.params,
                "errors": self.errors, "log_loss": round(self.log_loss, 6),
                "trail": self.trail}


def fit_models(train: dict[str, list[Trace]], contexts: Sequence[str], **params
               ) -> list[ContextModel]:
    """One context model per behaviour, all backing off to the pooled population counts."""
    pooled = [t for traces in train.values() for t in traces]
    first = ContextModel(contexts, **params)
    population = first.counts_of(pooled)
    return [ContextModel(contexts, label=name, **params).fit(traces, background=population)
            for name, traces in train.items()]


def validation_loss(models: Sequence[ContextModel], traces: Sequence[Trace],
                    truth: np.ndarray) -> tuple[int, float]:
    """(misrecognised traces, mean −log posterior of the true behaviour in nats)."""
    lengths = np.array([len(t) for t in traces])
    log_lik = -context_risks(models, traces) * lengths                  # (M, n)
    top = log_lik.max(axis=0)
    log_post = log_lik - top - np.log(np.exp(log_lik - top).sum(axis=0))
    errors = int((log_lik.argmax(axis=0) != truth).sum())
    return errors, float(-log_post[truth, np.arange(len(traces))].mean())


def select(train: dict[str, list[Trace]], validation: dict[str, list[Trace]],
           candidates: Sequence[str] = GRID_FEATURES, tol: float = 1e-3, max_levels: int = 5,
           grid: dict = GRID, progress=None) -> Selection:
    """Greedy forward selection of contexts, then the hyper-parameter grid (see module doc)."""
    names = list(train)
    traces = [t for name in names for t in validation[name]]
    truth = np.array([i for i, name in enumerate(names) for _ in validation[name]])
    trail: list[dict] = []

    def evaluate(contexts, params) -> tuple[int, float]:
        errors, loss = validation_loss(fit_models(train, contexts, **params), traces, truth)
        trail.append({"contexts": list(contexts), **params, "errors": errors,
                      "log_loss": round(loss, 6)})
        if progress is not None:
            progress.update()
        return errors, loss

    def better(a: tuple[int, float], b: tuple[int, float]) -> bool:
        """A log-loss lower by more than ``tol`` (the error count is recorded, not used)."""
        return a[1] < b[1] - tol

    chosen: list[str] = []
    best = (len(traces) + 1, np.inf)
    while len(chosen) < max_levels:
        scores = {f: evaluate(chosen + [f], START) for f in candidates if f not in chosen}
        if not scores:
            break
        feature = min(scores, key=lambda f: scores[f][1])
        if not better(scores[feature], best):
            break
        best = scores[feature]
        chosen.append(feature)
    params = dict(START)
    for values in product(*grid.values()):
        candidate = dict(zip(grid, values))
        score = evaluate(chosen, candidate)
        if better(score, best):
            params, best = candidate, score
    return Selection(tuple(chosen), params, best[0], best[1], trail)
