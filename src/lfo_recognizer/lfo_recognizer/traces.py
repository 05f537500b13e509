"""Traces and the memory-model states of the paper's §2.3–2.4.

A trace is the pair of arrays (x_1..x_m, y_1..y_m): percepts in 0..15 and actions in 0..3
(codes of :mod:`roomba_sim.world`). The state q^M_t of memory model M is

* Model 1: ``q = x_t``                                  (|Q| = 16), defined for t = 1..m;
* Model 2: ``q = (x_{t-1}, x_t)  -> 16 x_{t-1} + x_t``   (|Q| = 256), for t = 2..m;
* Model 3: ``q = (x_{t-1}, y_{t-1}, x_t) -> 64 x_{t-1} + 16 y_{t-1} + x_t`` (|Q| = 1024), t = 2..m.

Given q_t, the action a = y_t and the next percept x_{t+1}, the next state q_{t+1} is fixed,
so transition counts #(q, a, q') are stored as counts over (q, a, x').
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from roomba_sim.errors import LfoError
from roomba_sim.world import N_ACTIONS, N_PERCEPTS

MEMORY_MODELS = (1, 2, 3)


class TraceError(LfoError, ValueError):
    """A trace is malformed (lengths, value ranges)."""


@dataclass(frozen=True)
class Trace:
    """One observed run: ``percepts[t] = x_{t+1}``, ``actions[t] = y_{t+1}``."""

    percepts: np.ndarray
    actions: np.ndarray

    def __post_init__(self):
        x = np.asarray(self.percepts, dtype=np.int64).reshape(-1)
        y = np.asarray(self.actions, dtype=np.int64).reshape(-1)
        if x.shape != y.shape:
            raise TraceError(f"trace has {x.size} percepts but {y.size} actions; "
                             f"pair every action with one percept")
        if x.size and (x.min() < 0 or x.max() >= N_PERCEPTS):
            raise TraceError(f"trace percepts must lie in 0..{N_PERCEPTS - 1}")
        if y.size and (y.min() < 0 or y.max() >= N_ACTIONS):
            raise TraceError(f"trace actions must lie in 0..{N_ACTIONS - 1}")
        object.__setattr__(self, "percepts", x)
        object.__setattr__(self, "actions", y)

    def __len__(self) -> int:
        return int(self.percepts.size)


def as_traces(data) -> list[Trace]:
    """Accept a Trace, an (x, y) pair or an iterable of either."""
    if isinstance(data, Trace):
        return [data]
    if isinstance(data, tuple) and len(data) == 2 and np.ndim(data[0]) == 1:
        return [Trace(*data)]
    if isinstance(data, Iterable):
        return [t if isinstance(t, Trace) else Trace(*t) for t in data]
    raise TraceError("expected a Trace, an (x, y) pair of arrays or a list of them")


def concatenate(traces: Iterable[Trace]) -> Trace:
    """Merge traces into one, as the paper does in §3.3."""
    traces = list(traces)
    if not traces:
        return Trace(np.zeros(0, np.int64), np.zeros(0, np.int64))
    return Trace(np.concatenate([t.percepts for t in traces]),
                 np.concatenate([t.actions for t in traces]))


def check_model(model: int) -> int:
    if model not in MEMORY_MODELS:
        raise LfoError(f"memory model {model!r} does not exist; choose 1, 2 or 3")
    return int(model)


def n_states(model: int) -> int:
    """|Q| of memory model 1, 2 or 3 (16, 256, 1024)."""
    return {1: N_PERCEPTS, 2: N_PERCEPTS ** 2, 3: N_PERCEPTS ** 2 * N_ACTIONS}[check_model(model)]


def first_state_index(model: int) -> int:
    """0-based index t of the first step that has a state: 0 for Model 1, 1 otherwise."""
    return 0 if check_model(model) == 1 else 1


def memory_states(percepts: np.ndarray, actions: np.ndarray, model: int) -> np.ndarray:
    """q^M_t along the last axis: length m (Model 1) or m - 1 (Models 2 and 3)."""
    x = np.asarray(percepts, dtype=np.int64)
    y = np.asarray(actions, dtype=np.int64)
    if check_model(model) == 1:
        return x
    if model == 2:
        return x[..., :-1] * N_PERCEPTS + x[..., 1:]
    return (x[..., :-1] * N_ACTIONS + y[..., :-1]) * N_PERCEPTS + x[..., 1:]


def state_of(previous_percept: int | None, previous_action: int | None, percept: int,
             model: int) -> int | None:
    """The state of one step, or None when the memory it needs is not there yet."""
    if model == 1:
        return percept
    if previous_percept is None:
        return None
    if model == 2:
        return previous_percept * N_PERCEPTS + percept
    return (previous_percept * N_ACTIONS + previous_action) * N_PERCEPTS + percept


def next_state(states: np.ndarray, actions: np.ndarray, next_percepts: np.ndarray,
               model: int) -> np.ndarray:
    """q_{t+1} from q_t, y_t and x_{t+1} (vectorised)."""
    if check_model(model) == 1:
        return np.asarray(next_percepts)
    current = np.asarray(states) % N_PERCEPTS
    if model == 2:
        return current * N_PERCEPTS + next_percepts
    return (current * N_ACTIONS + actions) * N_PERCEPTS + next_percepts


def state_features(model: int) -> np.ndarray:
    """Table 1 features of every state q in 0..|Q|-1, as rows of (x_{t-1}, y_{t-1}, x_t) parts.

    Model 1: [x_t]; Model 2: [x_{t-1}, x_t]; Model 3: [x_{t-1}, y_{t-1}, x_t].
    """
    q = np.arange(n_states(model))
    if model == 1:
        return q[:, None]
    if model == 2:
        return np.stack([q // N_PERCEPTS, q % N_PERCEPTS], axis=1)
    return np.stack([q // (N_PERCEPTS * N_ACTIONS), q // N_PERCEPTS % N_ACTIONS,
                     q % N_PERCEPTS], axis=1)
