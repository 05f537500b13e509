"""Probabilistic Finite Automata learned from traces (paper §2.2–2.4), and their model files.

Counts (for every trace, never across trace boundaries unless ``concatenate=True``):
``#q`` = occurrences of state q, ``#(q, a)`` = occurrences of q followed by action a,
``#(q, a, q')`` = transitions q --a--> q' between consecutive steps. With N = Σ #q (the
paper's m for Model 1), |Q| states and |Σ| actions (4 on the grid; the sizes come from the
traces' alphabet, :mod:`lfo_recognizer.alphabets`), the Laplace-smoothed estimates are

    ι(q) = (#q + 1) / (N + |Q|)
    φ(q, a, q') = (#(q, a, q') + 1) / (#q + |Q||Σ|)
    P(a | q) = Σ_q' φ(q, a, q') = (#(q, a) + |Q|) / (#q + |Q||Σ|)

and the risk of a trace T of m steps is R(T) = −(1/m) log P(α, π) with
P(α, π) = ι(q_1) Π φ(q_i, a_i, q_{i+1}) (Eqs. 2 and 5).

Model file (JSON, ``format: lfo-pfa``, ``version: 1``): the non-zero counts only, as
``[index, count]`` pairs (state q; flat q·|Σ|+a; flat (q·|Σ|+a)·|X|+x'), the alphabet's sizes
``n_percepts``/``n_actions`` and its spec ``alphabet`` (files written before alphabets have no
``alphabet`` key and are read as the grid alphabet), plus a SHA-256 of the content, so a
truncated or tampered file is rejected with one clear :class:`ModelFileError`.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from lfo_recognizer.alphabets import Alphabet, model_alphabet, stored_alphabet
from lfo_recognizer.model_files import FileKind, digest, write_json
from lfo_recognizer.traces import (
    GRID_ACTIONS,
    GRID_PERCEPTS,
    Trace,
    alphabet_sizes,
    as_traces,
    check_model,
    concatenate,
    first_state_index,
    memory_states,
    n_states,
    next_state,
)
from roomba_sim.errors import LfoError

MODEL_FORMAT = "lfo-pfa"
MODEL_VERSION = 1
#: refuse model files whose count arrays would exceed this many transition entries
MAX_TRANSITIONS = 50_000_000
#: Recognition scores: Eq. 5 of the paper ("joint") and the action-only variant ("policy").
SCORES = ("joint", "policy")


class ModelFileError(LfoError):
    """A model file is missing, truncated, tampered with or of another version."""


PFA_FILE = FileKind(MODEL_FORMAT, MODEL_VERSION, "model file", ModelFileError,
                    "train one with 'ros2 run lfo_recognizer train'", "retrain",
                    "lfo_recognizer")


class NotFittedError(LfoError):
    """The estimator was used before ``fit``."""


class PFA:
    """A PFA over memory-model states, estimated by counting (scikit-learn style).

    Parameters
    ----------
    model : 1, 2 or 3, the memory model of §2.1.
    concatenate : merge the training traces into one before counting, as in the paper's §3.3
        (creates transitions across trace boundaries); the default keeps traces apart.
    label : the behaviour's name, stored in the model file.
    alphabet : the traces' alphabet (an :class:`~lfo_recognizer.alphabets.Alphabet`, a preset
        name or file), stored in the model file as ``alphabet_``; None: the grid alphabet when
        the traces have its sizes, else sizes only (no alphabet in the file).
    """

    def __init__(self, model: int = 1, concatenate: bool = False, label: str = "",
                 alphabet: Alphabet | str | None = None):
        self.model = model
        self.concatenate = concatenate
        self.label = label
        self.alphabet = alphabet

    # ----------------------------------------------------------------- fitting
    def fit(self, traces, y=None) -> PFA:
        """Count states, state-actions and transitions over ``traces``."""
        model = check_model(self.model)
        traces = as_traces(traces)
        n_x, n_y = alphabet_sizes(traces)
        self._set_alphabet(n_x, n_y)
        if self.concatenate:
            traces = [concatenate(traces)]
        codes = [_count_codes(trace, model) for trace in traces]
        counts = {name: np.bincount(cat([c[name] for c in codes]), minlength=size)
                  for name, size in _count_sizes(model, n_x, n_y).items()}
        return self._set_counts(counts, len(traces), n_x, n_y)

    @classmethod
    def from_counts(cls, counts: dict[str, np.ndarray], n_traces: int, model: int = 1,
                    concatenate: bool = False, label: str = "",
                    alphabet: Alphabet | str | None = None, n_percepts: int = GRID_PERCEPTS,
                    n_actions: int = GRID_ACTIONS) -> PFA:
        """A fitted PFA from summed :func:`trace_counts` tables (what ``fit`` counts itself)
        of traces over ``n_percepts`` x ``n_actions`` symbols.

        Counting is a sum over traces, so the tables of separate traces (or bags, on separate
        machines) add up to exactly the counts of ``fit`` on all of them.
        """
        pfa = cls(model=model, concatenate=concatenate, label=label, alphabet=alphabet)
        check_model(model)
        pfa._set_alphabet(n_percepts, n_actions)
        return pfa._set_counts(counts, n_traces, n_percepts, n_actions)

    def _set_alphabet(self, n_x: int, n_y: int) -> None:
        self.alphabet_ = stored_alphabet(self.alphabet, n_x, n_y)

    def _set_counts(self, counts: dict[str, np.ndarray], n_traces: int, n_x: int,
                    n_y: int) -> PFA:
        n_q = n_states(self.model, n_x, n_y)
        self.n_percepts_, self.n_actions_ = n_x, n_y
        self.state_counts_ = np.asarray(counts["state"], dtype=np.int64).reshape(n_q)
        self.state_action_counts_ = np.asarray(counts["state_action"], dtype=np.int64
                                               ).reshape(n_q, n_y)
        self.transition_counts_ = np.asarray(counts["transition"], dtype=np.int64
                                             ).reshape(n_q, n_y, n_x)
        self.n_traces_ = int(n_traces)
        self._derive()
        return self

    def _derive(self) -> None:
        n_q = self.state_counts_.size
        self.n_states_ = n_q
        self.n_observations_ = int(self.state_counts_.sum())
        denom = self.state_counts_ + n_q * self.n_actions_
        self.initial_log_prob_ = np.log((self.state_counts_ + 1) / (self.n_observations_ + n_q))
        self.transition_log_prob_ = np.log((self.transition_counts_ + 1) / denom[:, None, None])
        self.action_proba_ = (self.state_action_counts_ + n_q) / denom[:, None]

    def _check_fitted(self) -> None:
        if not hasattr(self, "state_counts_"):
            raise NotFittedError("this PFA is not fitted yet; call fit(traces) or PFA.load(path)")

    # ---------------------------------------------------------------- scoring
    def log_probability(self, percepts: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """log P(α, π^M) of one trace (1-D arrays) or of many equal-length traces (2-D)."""
        self._check_fitted()
        x = np.asarray(percepts, dtype=np.int64)
        y = np.asarray(actions, dtype=np.int64)
        off = first_state_index(self.model)
        if x.shape[-1] <= off:
            return np.zeros(x.shape[:-1])
        q = memory_states(x, y, self.model, self.n_percepts_, self.n_actions_)
        a = y[..., off:]
        steps = self.transition_log_prob_[q[..., :-1], a[..., :-1], x[..., off + 1:]]
        return self.initial_log_prob_[q[..., 0]] + steps.sum(axis=-1)

    def policy_log_probability(self, percepts: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Σ_t log P(y_t | q_t): the actions' log-likelihood alone (percept dynamics left out)."""
        self._check_fitted()
        x = np.asarray(percepts, dtype=np.int64)
        y = np.asarray(actions, dtype=np.int64)
        off = first_state_index(self.model)
        if x.shape[-1] <= off:
            return np.zeros(x.shape[:-1])
        q = memory_states(x, y, self.model, self.n_percepts_, self.n_actions_)
        return np.log(self.action_proba_[q, y[..., off:]]).sum(axis=-1)

    def risk(self, traces, score: str = "joint", log_base: float = math.e) -> np.ndarray | float:
        """R^M(T) = −(1/m) log P(α, π^M) (Eq. 5) of one trace, or an array for many.

        ``score="policy"`` gives −(1/n) Σ log P(y_t | q_t) over the n steps that have a state
        instead: the same PFA, but without φ's model of how the percepts evolve, which depends
        on the map more than on the behaviour (our extension; see docs/recognition.md).
        ``log_base``: e (nats, the default) or 2 (bits, the unit of the paper's Table 2).
        Accepts a Trace, an (x, y) pair of 1-D arrays, a pair of 2-D (n, m) arrays, or a list.
        """
        if score not in SCORES:
            raise LfoError(f"unknown score {score!r}; choose one of {', '.join(SCORES)}")
        off = first_state_index(self.model) if score == "policy" else 0
        log_p = self.log_probability if score == "joint" else self.policy_log_probability
        scale = math.log(log_base)
        if isinstance(traces, tuple) and len(traces) == 2 and np.ndim(traces[0]) == 2:
            x, y = traces
            return -log_p(x, y) / max(np.shape(x)[-1] - off, 1) / scale
        items = as_traces(traces)
        risks = np.array([-log_p(t.percepts, t.actions) / max(len(t) - off, 1) / scale
                          for t in items])
        single = isinstance(traces, Trace) or (isinstance(traces, tuple) and len(items) == 1)
        return float(risks[0]) if single else risks

    def score(self, traces, y=None) -> float:
        """Mean negative risk (higher is better), scikit-learn's convention."""
        return -float(np.mean(self.risk(as_traces(traces))))

    def predict_proba(self, states: np.ndarray) -> np.ndarray:
        """P(a | q) for each state index q: an array of shape (len(states), |Y|)."""
        self._check_fitted()
        return self.action_proba_[np.asarray(states, dtype=np.int64)]

    def sample(self, n_steps: int, rng: np.random.Generator) -> Trace:
        """Draw a trace of ``n_steps`` from the automaton.

        q_1 ~ ι; then a ~ P(a | q) and x' ~ φ(q, a, ·) over the successors consistent with the
        memory model (renormalised; φ also gives smoothing mass to impossible successors).
        """
        self._check_fitted()
        model, n_x, n_y = self.model, self.n_percepts_, self.n_actions_
        q = int(rng.choice(self.n_states_, p=np.exp(self.initial_log_prob_) /
                           np.exp(self.initial_log_prob_).sum()))
        if model == 1:
            xs, ys = [q], []
        elif model == 2:
            xs, ys = [q // n_x, q % n_x], [int(rng.integers(n_y))]
        else:
            prev = q // n_x
            xs, ys = [prev // n_y, q % n_x], [prev % n_y]
        while len(xs) < n_steps + 1:
            a = int(rng.choice(n_y, p=self.action_proba_[q]))
            weights = np.exp(self.transition_log_prob_[q, a])
            x_next = int(rng.choice(n_x, p=weights / weights.sum()))
            ys.append(a)
            xs.append(x_next)
            q = int(next_state(q, a, x_next, model, n_x, n_y))
        ys.append(int(rng.choice(n_y, p=self.action_proba_[q])))
        start = 0 if model == 1 else 1
        return Trace(np.array(xs[start:start + n_steps]), np.array(ys[start:start + n_steps]),
                     n_x, n_y)

    # ------------------------------------------------------------- model files
    def to_dict(self) -> dict:
        self._check_fitted()

        def sparse(counts: np.ndarray) -> list[list[int]]:
            flat = counts.reshape(-1)
            index = np.flatnonzero(flat)
            return np.stack([index, flat[index]], axis=1).tolist()

        content = {
            "format": MODEL_FORMAT, "version": MODEL_VERSION, "memory_model": int(self.model),
            "label": str(self.label), "concatenate": bool(self.concatenate),
            "n_percepts": int(self.n_percepts_), "n_actions": int(self.n_actions_),
            "alphabet": self.alphabet_, "n_traces": int(self.n_traces_),
            "state_counts": sparse(self.state_counts_),
            "state_action_counts": sparse(self.state_action_counts_),
            "transition_counts": sparse(self.transition_counts_),
        }
        content["sha256"] = digest(content)
        return content

    def save(self, path: str | Path) -> Path:
        """Write the model file (compact JSON); returns the path."""
        return write_json(path, self.to_dict())

    @classmethod
    def from_dict(cls, data: dict, source: str = "model") -> PFA:
        """Rebuild a fitted PFA from :meth:`to_dict` output, checking every field."""
        PFA_FILE.check(data, source)
        try:
            model = check_model(data["memory_model"])
            n_x, n_y = data["n_percepts"], data["n_actions"]
            if not all(type(n) is int and n >= 1 for n in (n_x, n_y)):
                raise ValueError("alphabet size")
            if "alphabet" not in data:                  # written before alphabets: the grid
                if (n_x, n_y) != (GRID_PERCEPTS, GRID_ACTIONS):
                    raise ValueError("alphabet size")
                alphabet = None
            else:
                alphabet = data["alphabet"]
                spec = model_alphabet(alphabet, source)
                if spec is not None and (spec.n_percepts, spec.n_actions) != (n_x, n_y):
                    raise ValueError("alphabet sizes disagree with the alphabet")
            n_q = n_states(model, n_x, n_y)
            if n_q * n_y * n_x > MAX_TRANSITIONS:
                raise ValueError(f"{n_q * n_y * n_x} transitions is too many")
            pfa = cls(model=model, concatenate=bool(data["concatenate"]), label=str(data["label"]))
            pfa.n_percepts_, pfa.n_actions_ = n_x, n_y
            pfa.alphabet_ = alphabet
            pfa.state_counts_ = _dense(data["state_counts"], (n_q,))
            pfa.state_action_counts_ = _dense(data["state_action_counts"], (n_q, n_y))
            pfa.transition_counts_ = _dense(data["transition_counts"], (n_q, n_y, n_x))
            pfa.n_traces_ = int(data["n_traces"])
        except (KeyError, TypeError, ValueError, LfoError) as exc:
            raise ModelFileError(f"{source} has invalid content ({exc}); retrain it") from None
        if (not np.array_equal(pfa.state_action_counts_.sum(axis=1), pfa.state_counts_)
                or (pfa.transition_counts_.sum(axis=2) > pfa.state_action_counts_).any()):
            raise ModelFileError(f"{source} has inconsistent counts; retrain it")
        pfa._derive()
        return pfa

    @classmethod
    def load(cls, path: str | Path) -> PFA:
        """Read a model file written by :meth:`save` (JSON only, nothing is executed)."""
        data = PFA_FILE.read(path)
        return cls.from_dict(data, source=f"model file {str(path)!r}")


def _count_sizes(model: int, n_x: int = GRID_PERCEPTS, n_y: int = GRID_ACTIONS
                 ) -> dict[str, int]:
    n_q = n_states(model, n_x, n_y)
    return {"state": n_q, "state_action": n_q * n_y, "transition": n_q * n_y * n_x}


def _count_codes(trace: Trace, model: int) -> dict[str, np.ndarray]:
    """Flat codes of one trace's states q, state-actions (q, a) and transitions (q, a, x')."""
    off = first_state_index(model)
    if len(trace) <= off:
        return {name: np.zeros(0, np.int64) for name in _count_sizes(model)}
    n_x, n_y = trace.n_percepts, trace.n_actions
    q = memory_states(trace.percepts, trace.actions, model, n_x, n_y)
    a = trace.actions[off:]
    return {"state": q, "state_action": q * n_y + a,
            "transition": (q[:-1] * n_y + a[:-1]) * n_x + trace.percepts[off + 1:]}


def trace_counts(trace: Trace, model: int) -> dict[str, np.ndarray]:
    """The count tables of one trace, flat: ``state`` #q, ``state_action`` #(q, a) (index
    q·|Σ|+a) and ``transition`` #(q, a, x') (index (q·|Σ|+a)·|X|+x'), sized by the trace's
    alphabet. Summed over traces they are the counts of :meth:`PFA.fit`;
    :meth:`PFA.from_counts` builds the PFA from them."""
    sizes = _count_sizes(check_model(model), trace.n_percepts, trace.n_actions)
    return {name: np.bincount(codes, minlength=sizes[name])
            for name, codes in _count_codes(trace, model).items()}


def cat(parts: list[np.ndarray]) -> np.ndarray:
    """Concatenate integer arrays (an empty int array for none)."""
    return np.concatenate(parts) if parts else np.zeros(0, np.int64)


def _dense(pairs, shape: tuple[int, ...]) -> np.ndarray:
    size = int(np.prod(shape))
    arr = np.asarray(pairs, dtype=np.int64).reshape(-1, 2) if len(pairs) else np.zeros(
        (0, 2), np.int64)
    index, count = arr[:, 0], arr[:, 1]
    if (index < 0).any() or (index >= size).any() or (count <= 0).any() or \
            np.unique(index).size != index.size:
        raise ValueError("count index out of range")
    dense = np.zeros(size, dtype=np.int64)
    dense[index] = count
    return dense.reshape(shape)


def load_models(paths, model: int | None = None) -> list[PFA]:
    """Load several model files; they must share one memory model (``model`` if given)."""
    pfas = [PFA.load(p) for p in paths]
    if not pfas:
        raise ModelFileError("no model files given; pass .json files written by "
                             "'ros2 run lfo_recognizer train'")
    orders = sorted({p.model for p in pfas})
    if len(orders) > 1:
        raise ModelFileError(f"model files mix memory models {orders}; pick one with the "
                             f"'model' parameter (-p model:=N, or --model N) or pass files of "
                             f"one memory model")
    if model is not None and orders[0] != model:
        raise ModelFileError(f"model files are memory model {orders[0]}, not {model}")
    alphabets = {json.dumps(p.alphabet_, sort_keys=True) for p in pfas}
    if len(alphabets) > 1 or len({(p.n_percepts_, p.n_actions_) for p in pfas}) > 1:
        raise ModelFileError("model files were trained with different alphabets; pass models "
                             "of one alphabet at a time")
    return pfas
