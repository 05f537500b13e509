"""Behavioural-cloning metrics of the paper's §2.4: predictive accuracy (Eq. 6), the Monte Carlo
distance (Eqs. 7–8) and the winner distribution of Table 6. All vectorised over many traces.

Steps that count. A Model 2 or 3 state needs x_{t-1} (and y_{t-1}), so on a trace of m steps
the states q_2..q_m exist (:func:`lfo_recognizer.traces.memory_states`) and both metrics use
exactly those m − 1 steps (Model 1: all m). The first step's state is a convention of the
rollout (see :mod:`lfo_cloner.rollout`), not something observed, so it is not scored.

Predictive accuracy (Eq. 6) of a model with action table P(a|q) on a held-out trace:

* deterministic model: the fraction of steps whose predicted action equals y_t;
* stochastic model, as in the paper: the prediction is a random variable, so one draw per step
  (``rng``) gives the paper's sampled value; its exact expectation is Σ_t P(y_t|q_t) / m
  (``rng=None``). For one-hot tables both are the same number.

Monte Carlo distance (Eq. 8): with observations o_i = (q_i, y_i) of the clone's trace T
(n of them) and o'_j of the reference trace T' (m of them; o = (x, y) for Model 1,
(x_{t-1}, x_t, y) for Model 2, (x_{t-1}, y_{t-1}, x_t, y) for Model 3, coded q·|Y| + y),

    H(T, T') = −(1/n) Σ_i log[(#{j : o'_j = o_i} + 1) / (m + |Q|·|Y|)],

the cross-entropy of T under the Laplace-smoothed empirical distribution of T'. ``m`` counts
the observations of T' (the steps that have a state), so the smoothed distribution sums to 1.
"""

from __future__ import annotations

import numpy as np

from lfo_recognizer.traces import (
    GRID_ACTIONS,
    GRID_PERCEPTS,
    first_state_index,
    memory_states,
    n_states,
    percepts_of_table,
)
from roomba_sim.errors import LfoError


def _as_2d(percepts, actions) -> tuple[np.ndarray, np.ndarray, bool]:
    x = np.asarray(percepts, dtype=np.int64)
    y = np.asarray(actions, dtype=np.int64)
    if x.shape != y.shape or x.ndim not in (1, 2):
        raise LfoError(f"percepts {x.shape} and actions {y.shape} must be equal-shaped 1-D "
                       f"(one trace) or 2-D (traces x steps) arrays")
    single = x.ndim == 1
    return np.atleast_2d(x), np.atleast_2d(y), single


def observations(percepts, actions, model: int, n_percepts: int = GRID_PERCEPTS,
                 n_actions: int = GRID_ACTIONS) -> np.ndarray:
    """Observation codes q_t·|Y| + y_t of the steps that have a state, along the last axis."""
    x = np.asarray(percepts, dtype=np.int64)
    y = np.asarray(actions, dtype=np.int64)
    q = memory_states(x, y, model, n_percepts, n_actions)
    return q * n_actions + y[..., first_state_index(model):]


def sample_actions(tables: np.ndarray, uniforms: np.ndarray) -> np.ndarray:
    """Actions drawn from probability rows ``tables`` (..., |Y|) with uniforms (...) in [0, 1)."""
    cumulative = np.cumsum(tables, axis=-1)
    drawn = (uniforms[..., None] >= cumulative).sum(axis=-1)
    return np.minimum(drawn, tables.shape[-1] - 1)


def predictive_accuracy(tables: np.ndarray, percepts, actions, model: int,
                        rng: np.random.Generator | None = None,
                        groups: np.ndarray | None = None) -> np.ndarray | float:
    """Eq. 6 of one trace (1-D arrays) or of each row of (n, m) arrays.

    ``tables`` is one action table (|Q|, |Y|) for all traces, or (k, |Q|, |Y|) with trace i scored
    by ``tables[groups[i]]`` (``groups`` defaults to 0..n-1). With ``rng`` the stochastic
    prediction is sampled once per step (the paper's value); without it the exact expectation
    Σ_t P(y_t | q_t) / m is returned.
    """
    x, y, single = _as_2d(percepts, actions)
    tables = np.asarray(tables, dtype=np.float64)
    if tables.ndim == 2:
        tables = tables[None]
        groups = np.zeros(len(x), dtype=np.int64)
    elif groups is None:
        groups = np.arange(len(x))
    try:
        n_y = tables.shape[2]
        n_x = percepts_of_table(tables.shape[1], n_y, model)
    except (IndexError, LfoError):
        raise LfoError(f"action tables have shape {tables.shape[1:]}, not (|Q|, |Y|) of a "
                       f"Model {model} alphabet") from None
    off = first_state_index(model)
    if x.shape[1] <= off:
        raise LfoError(f"traces of {x.shape[1]} steps have no Model {model} state; give at "
                       f"least {off + 1} steps")
    q = memory_states(x, y, model, n_x, n_y)
    target = y[:, off:]
    g = np.asarray(groups)[:, None]
    if rng is None:
        acc = tables[g, q, target].mean(axis=1)                         # P(y_t | q_t)
    else:   # sample_actions on the gathered rows: the rows of the tables' cumulative sums
        cumulative = np.cumsum(tables, axis=-1)[g, q]                   # (n, steps, |Y|)
        drawn = (rng.random(q.shape)[..., None] >= cumulative).sum(axis=-1)
        acc = (np.minimum(drawn, n_y - 1) == target).mean(axis=1)
    return float(acc[0]) if single else acc


def mc_distance(percepts, actions, ref_percepts, ref_actions, model: int,
                chunk: int = 256, n_percepts: int = GRID_PERCEPTS,
                n_actions: int = GRID_ACTIONS) -> np.ndarray | float:
    """H(T, T') of Eq. 8 for one pair (1-D arrays) or for each row pair of 2-D arrays.

    T = (percepts, actions) is the clone's trace, T' = (ref_percepts, ref_actions) the
    reference behaviour's trace on the same map, over an alphabet of ``n_percepts`` and
    ``n_actions`` (default: the grid's). Rows are processed ``chunk`` pairs at a time with one
    ``bincount`` each.
    """
    x, y, single = _as_2d(percepts, actions)
    rx, ry, ref_single = _as_2d(ref_percepts, ref_actions)
    if len(x) != len(rx):
        raise LfoError(f"{len(x)} clone traces but {len(rx)} reference traces; pair them up")
    off = first_state_index(model)
    if x.shape[1] <= off or rx.shape[1] <= off:
        raise LfoError(f"traces need at least {off + 1} steps for Model {model}")
    size = n_states(model, n_percepts, n_actions) * n_actions
    obs = observations(x, y, model, n_percepts, n_actions)
    ref = observations(rx, ry, model, n_percepts, n_actions)
    m = ref.shape[1]
    out = np.empty(len(x))
    for start in range(0, len(x), chunk):
        stop = min(start + chunk, len(x))
        offsets = (np.arange(stop - start) * size)[:, None]
        counts = np.bincount((ref[start:stop] + offsets).ravel(),
                             minlength=(stop - start) * size)
        hits = counts[obs[start:stop] + offsets]
        out[start:stop] = -np.log((hits + 1) / (m + size)).mean(axis=1)
    return float(out[0]) if single and ref_single else out


def winner_distribution(distances: np.ndarray, atol: float = 1e-12) -> np.ndarray:
    """Table 6: per map, the learner(s) with the smallest H share one point.

    ``distances`` is (learners, maps) (more leading axes allowed: the learner axis is the
    second-to-last); returns the points per learner, summed over maps. NaN counts as +inf.
    Ties (within ``atol``) share the point fractionally: three tied learners get 1/3 each.
    """
    d = np.where(np.isnan(distances), np.inf, np.asarray(distances, dtype=np.float64))
    best = d.min(axis=-2, keepdims=True)
    tied = np.isclose(d, best, rtol=0.0, atol=atol) | (d == best)
    return (tied / tied.sum(axis=-2, keepdims=True)).sum(axis=-1)
