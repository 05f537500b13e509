"""Traces and the memory-model states of the paper's §2.3–2.4.

A trace is the pair of arrays (x_1..x_m, y_1..y_m): percepts in 0..|X|-1 and actions in
0..|Y|-1 of an alphabet (:mod:`lfo_recognizer.alphabets`; the grid's |X| = 16, |Y| = 4 are the
defaults). With X = |X| and Y = |Y|, the state q^M_t of memory model M is

* Model 1: ``q = x_t``                                      (|Q| = X), defined for t = 1..m;
* Model 2: ``q = (x_{t-1}, x_t) -> X x_{t-1} + x_t``         (|Q| = X²), for t = 2..m;
* Model 3: ``q = (x_{t-1}, y_{t-1}, x_t) -> (Y x_{t-1} + y_{t-1}) X + x_t`` (|Q| = X²Y), t = 2..m

(the grid's 16, 256 and 1024 states). Every function takes the sizes as ``n_percepts`` and
``n_actions`` (default: the grid's).

Given q_t, the action a = y_t and the next percept x_{t+1}, the next state q_{t+1} is fixed,
so transition counts #(q, a, q') are stored as counts over (q, a, x').
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from roomba_sim.errors import LfoError

#: The grid alphabet's sizes, the defaults (other alphabets pass theirs).
GRID_PERCEPTS, GRID_ACTIONS = 16, 4

MEMORY_MODELS = (1, 2, 3)


class TraceError(LfoError, ValueError):
    """A trace is malformed (lengths, value ranges)."""


@dataclass(frozen=True)
class Trace:
    """One observed run: ``percepts[t] = x_{t+1}``, ``actions[t] = y_{t+1}``, over an alphabet
    of ``n_percepts`` percepts and ``n_actions`` actions."""

    percepts: np.ndarray
    actions: np.ndarray
    n_percepts: int = GRID_PERCEPTS
    n_actions: int = GRID_ACTIONS

    def __post_init__(self):
        for name in ("n_percepts", "n_actions"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise TraceError(f"trace {name} must be a positive integer, not {value!r}")
            object.__setattr__(self, name, int(value))
        x = np.asarray(self.percepts, dtype=np.int64).reshape(-1)
        y = np.asarray(self.actions, dtype=np.int64).reshape(-1)
        if x.shape != y.shape:
            raise TraceError(f"trace has {x.size} percepts but {y.size} actions; "
                             f"pair every action with one percept")
        if x.size and (x.min() < 0 or x.max() >= self.n_percepts):
            raise TraceError(f"trace percepts must lie in 0..{self.n_percepts - 1}")
        if y.size and (y.min() < 0 or y.max() >= self.n_actions):
            raise TraceError(f"trace actions must lie in 0..{self.n_actions - 1}")
        object.__setattr__(self, "percepts", x)
        object.__setattr__(self, "actions", y)

    def __len__(self) -> int:
        return int(self.percepts.size)


def is_single_trace(data) -> bool:
    """True for one trace (a Trace or an (x, y) pair), as :func:`as_traces` reads it."""
    return isinstance(data, Trace) or (isinstance(data, tuple) and len(data) == 2
                                       and np.ndim(data[0]) == 1)


def as_traces(data) -> list[Trace]:
    """Accept a Trace, an (x, y) pair or an iterable of either."""
    if isinstance(data, Trace):
        return [data]
    if is_single_trace(data):
        return [Trace(*data)]
    if isinstance(data, Iterable):
        return [t if isinstance(t, Trace) else Trace(*t) for t in data]
    raise TraceError("expected a Trace, an (x, y) pair of arrays or a list of them")


def alphabet_sizes(traces: Iterable[Trace]) -> tuple[int, int]:
    """The (|X|, |Y|) the traces share (the grid's for no trace); mixed sizes are an error."""
    sizes = {(t.n_percepts, t.n_actions) for t in traces}
    if len(sizes) > 1:
        raise TraceError(f"traces mix alphabets of sizes {sorted(sizes)} (percepts, actions); "
                         f"give traces of one alphabet")
    return sizes.pop() if sizes else (GRID_PERCEPTS, GRID_ACTIONS)


def concatenate(traces: Iterable[Trace]) -> Trace:
    """Merge traces into one, as the paper does in §3.3."""
    traces = list(traces)
    n_x, n_y = alphabet_sizes(traces)
    if not traces:
        return Trace(np.zeros(0, np.int64), np.zeros(0, np.int64), n_x, n_y)
    return Trace(np.concatenate([t.percepts for t in traces]),
                 np.concatenate([t.actions for t in traces]), n_x, n_y)


def check_model(model: int) -> int:
    if model not in MEMORY_MODELS:
        raise LfoError(f"memory model {model!r} does not exist; choose 1, 2 or 3")
    return int(model)


def n_states(model: int, n_percepts: int = GRID_PERCEPTS, n_actions: int = GRID_ACTIONS) -> int:
    """|Q| of memory model 1, 2 or 3: X, X², X²Y (the grid's 16, 256, 1024)."""
    return {1: n_percepts, 2: n_percepts ** 2,
            3: n_percepts ** 2 * n_actions}[check_model(model)]


def percepts_of_table(n_q: int, n_actions: int, model: int) -> int:
    """|X| of a memory model with |Q| = ``n_q`` states and ``n_actions`` actions."""
    per_x = n_q if check_model(model) == 1 else n_q // (1 if model == 2 else n_actions)
    n_x = per_x if model == 1 else int(round(per_x ** 0.5))
    if n_states(model, n_x, n_actions) != n_q:
        raise TraceError(f"{n_q} states is not a Model {model} state count for {n_actions} "
                         f"actions")
    return n_x


def first_state_index(model: int) -> int:
    """0-based index t of the first step that has a state: 0 for Model 1, 1 otherwise."""
    return 0 if check_model(model) == 1 else 1


def memory_states(percepts: np.ndarray, actions: np.ndarray, model: int,
                  n_percepts: int = GRID_PERCEPTS, n_actions: int = GRID_ACTIONS) -> np.ndarray:
    """q^M_t along the last axis: length m (Model 1) or m - 1 (Models 2 and 3)."""
    x = np.asarray(percepts, dtype=np.int64)
    y = np.asarray(actions, dtype=np.int64)
    if check_model(model) == 1:
        return x
    if model == 2:
        return x[..., :-1] * n_percepts + x[..., 1:]
    return (x[..., :-1] * n_actions + y[..., :-1]) * n_percepts + x[..., 1:]


def state_of(previous_percept: int | None, previous_action: int | None, percept: int,
             model: int, n_percepts: int = GRID_PERCEPTS,
             n_actions: int = GRID_ACTIONS) -> int | None:
    """The state of one step, or None when the memory it needs is not there yet."""
    if model == 1:
        return percept
    if previous_percept is None:
        return None
    if model == 2:
        return previous_percept * n_percepts + percept
    return (previous_percept * n_actions + previous_action) * n_percepts + percept


def next_state(states: np.ndarray, actions: np.ndarray, next_percepts: np.ndarray,
               model: int, n_percepts: int = GRID_PERCEPTS,
               n_actions: int = GRID_ACTIONS) -> np.ndarray:
    """q_{t+1} from q_t, y_t and x_{t+1} (vectorised)."""
    if check_model(model) == 1:
        return np.asarray(next_percepts)
    current = np.asarray(states) % n_percepts
    if model == 2:
        return current * n_percepts + next_percepts
    return (current * n_actions + actions) * n_percepts + next_percepts


def state_features(model: int, n_percepts: int = GRID_PERCEPTS,
                   n_actions: int = GRID_ACTIONS) -> np.ndarray:
    """Table 1 features of every state q in 0..|Q|-1, as rows of (x_{t-1}, y_{t-1}, x_t) parts.

    Model 1: [x_t]; Model 2: [x_{t-1}, x_t]; Model 3: [x_{t-1}, y_{t-1}, x_t].
    """
    q = np.arange(n_states(model, n_percepts, n_actions))
    if model == 1:
        return q[:, None]
    if model == 2:
        return np.stack([q // n_percepts, q % n_percepts], axis=1)
    return np.stack([q // (n_percepts * n_actions), q // n_percepts % n_actions,
                     q % n_percepts], axis=1)
