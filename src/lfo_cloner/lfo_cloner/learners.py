"""Behavioural-cloning learners of the paper's §2.2 behind one interface.

Every learner is a scikit-learn style estimator (hyper-parameters in ``__init__``, learned
attributes end in ``_``) over the memory-model states of :mod:`lfo_recognizer.traces`:

* ``fit(traces)`` learns from a list of :class:`~lfo_recognizer.traces.Trace` (the memory model
  is chosen in ``__init__``) and returns ``self``;
* ``action_table()`` is the (|Q|, |Y|) array of action probabilities for *every* possible state
  q (|Q| = 16, 256, 1024 on the grid; |X|, |X|², |X|²|Y| in general), computed once at the end
  of ``fit`` by evaluating the learner on every possible input
  (:func:`lfo_recognizer.traces.state_features`); deterministic learners give one-hot rows
  (the argmax action; ties go to the lowest action code, UP < DOWN < LEFT < RIGHT);
* ``act(q, rng)`` samples an action for state q from that table.

Features (Table 1 of the paper), as 0/1 columns in the order of the table:
Model 1: the 4 obstacle bits of x_t; Model 2: the bits of x_{t-1}, then of x_t (8 columns);
Model 3: the bits of x_{t-1}, one-hot y_{t-1} (4 columns), the bits of x_t (12 columns).
Other alphabets (``alphabet`` hyper-parameter, :mod:`lfo_recognizer.alphabets`): a percept's
columns are :meth:`~lfo_recognizer.alphabets.Alphabet.percept_features` (one bit per
one-threshold sector, a thermometer code for more levels) and y_{t-1} is one-hot over |Y|;
|X| and |Y| come from the traces, which must fit the alphabet.

Training pairs (q_t, y_t) are taken inside each trace (t = 1..m for Model 1, t = 2..m for
Models 2 and 3), never across trace boundaries. The PFA counts the same way
(``PFA(concatenate=False)``).

Unseen states: the table covers every state, so a learner is never asked something it cannot
answer. For the PFA an unseen state gets the Laplace-smoothed P(a|q) = |Q| / (|Q||Σ|) = 1/4 per
action (uniform). The classifiers answer unseen inputs by their own generalisation (the tree's
splits, the nearest training patterns, the kernel sums, the network, the per-bit likelihoods).

Saving (no pickle anywhere): ``to_dict()`` / ``from_dict()`` give a checksummed JSON form
(``format: lfo-cloner``). The PFA stores its counts (the :mod:`lfo_recognizer.pfa` model file
content); the RProp network stores its weights; PNN stores its unique training patterns with
per-class counts. DT, kNN and NB store the action table itself: their input domain is finite,
so the table *is* the learned function, exactly; the scikit-learn estimator object is not
stored, and ``estimator_`` is absent after ``from_dict`` (refit from the traces to get it back:
every learner is deterministic, with ``random_state=0`` where randomness exists).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lfo_recognizer.alphabets import GRID, Alphabet, load_alphabet, model_alphabet
from lfo_recognizer.model_files import FileKind, digest, write_json
from lfo_recognizer.pfa import PFA
from lfo_recognizer.traces import (
    alphabet_sizes,
    as_traces,
    check_model,
    first_state_index,
    memory_states,
    n_states,
    state_features,
)
from roomba_sim.errors import LfoError

LEARNER_FORMAT = "lfo-cloner"
LEARNER_VERSION = 1


class LearnerFileError(LfoError):
    """A learner file is missing, truncated, tampered with or of another version."""


LEARNER_FILE = FileKind(LEARNER_FORMAT, LEARNER_VERSION, "learner file", LearnerFileError,
                        "write one with Learner.save() or 'ros2 run lfo_cloner fit'", "refit",
                        "lfo_cloner")


class NotFittedError(LfoError):
    """A learner was used before ``fit``."""


# ------------------------------------------------------------------------------ features
def encode_features(parts: np.ndarray, model: int, alphabet: Alphabet = GRID) -> np.ndarray:
    """0/1 feature rows (Table 1) from rows of (x_t), (x_{t-1}, x_t) or (x_{t-1}, y_{t-1}, x_t)."""
    parts = np.asarray(parts, dtype=np.int64).reshape(len(parts), -1)
    percept_bits = alphabet.percept_features
    if check_model(model) == 1:
        columns = [percept_bits(parts[:, 0])]
    elif model == 2:
        columns = [percept_bits(parts[:, 0]), percept_bits(parts[:, 1])]
    else:
        columns = [percept_bits(parts[:, 0]),
                   np.eye(alphabet.n_actions, dtype=np.int64)[parts[:, 1]],
                   percept_bits(parts[:, 2])]
    return np.concatenate(columns, axis=1).astype(np.float64)


def state_feature_matrix(model: int, alphabet: Alphabet = GRID) -> np.ndarray:
    """Feature rows of every state q = 0..|Q|-1 (row q is state q)."""
    return encode_features(state_features(model, alphabet.n_percepts, alphabet.n_actions),
                           model, alphabet)


def training_pairs(traces, model: int) -> tuple[np.ndarray, np.ndarray]:
    """All (q_t, y_t) pairs of the traces, inside each trace: (states, actions)."""
    off = first_state_index(model)
    qs, ys = [], []
    for trace in as_traces(traces):
        if len(trace) <= off:
            continue
        qs.append(memory_states(trace.percepts, trace.actions, model, trace.n_percepts,
                                trace.n_actions))
        ys.append(trace.actions[off:])
    if not qs:
        raise LfoError(f"no training step has a Model {model} state; give traces of at least "
                       f"{off + 1} steps")
    return np.concatenate(qs), np.concatenate(ys)


def one_hot_argmax(scores: np.ndarray) -> np.ndarray:
    """One-hot rows of the argmax (ties: lowest action code)."""
    table = np.zeros(scores.shape, dtype=np.float64)
    table[np.arange(len(scores)), np.argmax(scores, axis=1)] = 1.0
    return table


def _full_scores(classes: np.ndarray, scores: np.ndarray, n_actions: int) -> np.ndarray:
    """Scores over the |Y| actions from scores over the classes seen in training."""
    full = np.full((len(scores), n_actions), -np.inf)
    full[:, classes] = scores
    return full


# ------------------------------------------------------------------------------ base class
class Learner:
    """Common interface; subclasses implement ``_fit(q, y)`` returning the (|Q|, |Y|) table.

    ``alphabet`` (every learner's last hyper-parameter): the traces' alphabet (an Alphabet, a
    preset name or file); None: the grid. Stored in the learner file.
    """

    name = "LEARNER"
    stochastic = False
    #: one of the paper's six (in the default experiment and Tables 4-6) or one of ours
    in_paper = True

    def __init__(self, model: int = 1, alphabet: Alphabet | str | None = None):
        self.model = model
        self.alphabet = alphabet

    # scikit-learn style introspection of hyper-parameters
    def get_params(self) -> dict:
        import inspect
        names = [p for p in inspect.signature(type(self).__init__).parameters if p != "self"]
        return {p: getattr(self, p) for p in names}

    def fit(self, traces, y=None) -> Learner:
        """Learn from traces; then tabulate the action probabilities of every state."""
        check_model(self.model)
        traces = as_traces(traces)
        self._set_alphabet(load_alphabet(self.alphabet))
        sizes = alphabet_sizes(traces)
        if sizes != (self.n_percepts_, self.n_actions_):
            raise LfoError(f"traces have {sizes[0]} percepts and {sizes[1]} actions but "
                           f"alphabet {self.alphabet_['name']!r} has {self.n_percepts_} and "
                           f"{self.n_actions_}; pass the traces' alphabet")
        q, actions = training_pairs(traces, self.model)
        self.n_samples_ = int(q.size)
        self.action_table_ = np.asarray(self._fit(q, actions, traces), dtype=np.float64)
        return self

    def _fit(self, q: np.ndarray, y: np.ndarray, traces) -> np.ndarray:
        raise NotImplementedError

    def _set_alphabet(self, alphabet: Alphabet) -> None:
        self.alphabet_object_ = alphabet
        self.alphabet_ = alphabet.to_dict()
        self.n_percepts_, self.n_actions_ = alphabet.n_percepts, alphabet.n_actions

    def _states(self) -> np.ndarray:
        """Table 1 parts of every state (rows of x_t / x_{t-1}, x_t / x_{t-1}, y_{t-1}, x_t)."""
        return state_features(self.model, self.n_percepts_, self.n_actions_)

    def _encode(self, parts: np.ndarray) -> np.ndarray:
        return encode_features(parts, self.model, self.alphabet_object_)

    def _feature_matrix(self) -> np.ndarray:
        return state_feature_matrix(self.model, self.alphabet_object_)

    def _check_fitted(self) -> None:
        if not hasattr(self, "action_table_"):
            raise NotFittedError(f"this {self.name} learner is not fitted yet; call "
                                 f"fit(traces) or {type(self).__name__}.from_dict(data)")

    def action_table(self) -> np.ndarray:
        """P(a | q) for every state q: shape (|Q|, |Y|), rows sum to 1."""
        self._check_fitted()
        return self.action_table_

    def predict_proba(self, states) -> np.ndarray:
        return self.action_table()[np.asarray(states, dtype=np.int64)]

    def predict(self, states) -> np.ndarray:
        """The most probable action of each state (ties: lowest action code)."""
        return np.argmax(self.predict_proba(states), axis=-1)

    def act(self, q: int, rng: np.random.Generator) -> int:
        """Sample an action for state q from the table (cumulative-probability look-up)."""
        cumulative = np.cumsum(self.action_table()[int(q)])
        return int(min(np.searchsorted(cumulative, rng.random(), side="right"),
                       cumulative.size - 1))

    def predict_features(self, features: np.ndarray) -> np.ndarray:
        """Actions straight from the fitted estimator on feature rows (no table; for benches)."""
        self._check_fitted()
        if not hasattr(self, "estimator_"):
            raise NotFittedError(f"{self.name} has no estimator object (loaded from JSON); "
                                 f"refit it from traces")
        return self.estimator_.predict(features)

    # ------------------------------------------------------------------ JSON form
    def _payload(self) -> dict:
        """Learner-specific content beyond the table (override)."""
        return {}

    def _restore(self, payload: dict) -> None:
        """Rebuild learned attributes from ``_payload()`` output (override)."""

    def to_dict(self) -> dict:
        self._check_fitted()
        content = {
            "format": LEARNER_FORMAT, "version": LEARNER_VERSION, "learner": self.name,
            "memory_model": int(self.model),
            "params": {k: v for k, v in self.get_params().items()
                       if k not in ("model", "alphabet")},
            "alphabet": self.alphabet_, "n_samples": self.n_samples_,
            "action_table": self.action_table_.tolist(),
            "payload": self._payload(),
        }
        content["sha256"] = digest(content)
        return content

    @classmethod
    def from_dict(cls, data: dict, source: str = "learner") -> Learner:
        return learner_from_dict(data, source)

    def save(self, path: str | Path) -> Path:
        """Write the learner file (compact JSON); returns the path."""
        return write_json(path, self.to_dict())

    @classmethod
    def load(cls, path: str | Path) -> Learner:
        return load_learner(path)


# ------------------------------------------------------------------------------ learners
class PFAPolicy(Learner):
    """The PFA of §2.3 used as a stochastic policy: the table is P(a|q) = (#(q,a)+|Q|)/(#q+|Q||Σ|).

    Counts are taken inside each trace (``PFA(concatenate=False)``: no transition across trace
    boundaries). Unseen states get the uniform 1/4.
    """

    name = "PFA"
    stochastic = True

    def _fit(self, q, y, traces):
        self.pfa_ = PFA(model=self.model, concatenate=False,
                        alphabet=self.alphabet_object_).fit(traces)
        return self.pfa_.action_proba_

    def _payload(self):
        return {"pfa": self.pfa_.to_dict()}

    def _restore(self, payload):
        self.pfa_ = PFA.from_dict(payload["pfa"], source="learner file's PFA")
        if self.pfa_.model != self.model:
            raise ValueError("PFA memory model differs")
        if not np.allclose(self.pfa_.action_proba_, self.action_table_):
            raise ValueError("PFA counts disagree with the action table")


class SuccessorPFAPolicy(PFAPolicy):
    """``PFA-X`` (our variant, not in the paper): the same counts, smoothed over the successors
    a state can actually have.

    In Models 2 and 3, φ(q, a, q') is zero by construction unless q' starts with q's last
    percept, so only |X| = 16 successors q' are possible. Summing Laplace's +1 over those
    instead of over all |Q| gives P(a|q) = (#(q,a) + |X|) / (#q + |X||Σ|). For Model 1 this is
    the paper's formula; for Model 3 (|Q| = 1024) the paper's formula adds 1024 pseudo-counts
    per action, which swamps 9000 training steps and makes every row nearly uniform.
    """

    name = "PFA-X"
    in_paper = False

    def _fit(self, q, y, traces):
        super()._fit(q, y, traces)
        counts = self.pfa_.state_action_counts_
        n_x, n_y = self.n_percepts_, self.n_actions_
        return (counts + n_x) / (counts.sum(axis=1, keepdims=True) + n_x * n_y)

    def _restore(self, payload):
        self.pfa_ = PFA.from_dict(payload["pfa"], source="learner file's PFA")
        counts = self.pfa_.state_action_counts_
        n_x, n_y = self.n_percepts_, self.n_actions_
        expected = (counts + n_x) / (counts.sum(axis=1, keepdims=True) + n_x * n_y)
        if self.pfa_.model != self.model or not np.allclose(expected, self.action_table_):
            raise ValueError("PFA counts disagree with the action table")


class DecisionTree(Learner):
    """scikit-learn's CART ``DecisionTreeClassifier`` (gini, grown fully, ``random_state=0``).

    The paper used a C4.5-like tree [20]; with 4-12 binary features a full tree is the exact
    majority vote of each seen state, and generalises to unseen states by its splits.
    """

    name = "DT"

    def __init__(self, model: int = 1, criterion: str = "gini", max_depth: int | None = None,
                 random_state: int = 0, alphabet: Alphabet | str | None = None):
        super().__init__(model, alphabet)
        self.criterion = criterion
        self.max_depth = max_depth
        self.random_state = random_state

    def _fit(self, q, y, traces):
        from sklearn.tree import DecisionTreeClassifier
        self.estimator_ = DecisionTreeClassifier(criterion=self.criterion,
                                                 max_depth=self.max_depth,
                                                 random_state=self.random_state)
        self.estimator_.fit(self._encode(self._states()[q]), y)
        proba = self.estimator_.predict_proba(self._feature_matrix())
        return one_hot_argmax(_full_scores(self.estimator_.classes_, proba, self.n_actions_))


class KNN(Learner):
    """scikit-learn's ``KNeighborsClassifier`` (Euclidean = sqrt(Hamming) on the bits).

    k = 5 (scikit-learn's default; the paper does not give its k), uniform votes, brute force.
    A state seen at least k times has k copies of itself at distance 0, so its vote is among k
    of its own occurrences (which ones is fixed by the training order); rarer and unseen states
    borrow votes from the nearest patterns in Hamming distance.
    """

    name = "KNN"

    def __init__(self, model: int = 1, n_neighbors: int = 5,
                 alphabet: Alphabet | str | None = None):
        super().__init__(model, alphabet)
        self.n_neighbors = n_neighbors

    def _fit(self, q, y, traces):
        from sklearn.neighbors import KNeighborsClassifier
        self.estimator_ = KNeighborsClassifier(n_neighbors=min(self.n_neighbors, q.size),
                                               algorithm="brute")
        self.estimator_.fit(self._encode(self._states()[q]), y)
        proba = self.estimator_.predict_proba(self._feature_matrix())
        return one_hot_argmax(_full_scores(self.estimator_.classes_, proba, self.n_actions_))


class NaiveBayes(Learner):
    """scikit-learn's ``BernoulliNB`` (alpha = 1) on the 0/1 features of Table 1.

    Chosen over ``CategoricalNB``: with the whole percept as one categorical feature, Model 1
    NB would be the exact per-state count table (no naive assumption left, i.e. the PFA's
    argmax); Bernoulli NB treats each obstacle bit (and each bit of one-hot y_{t-1}) as
    independent given the action, the classic naive-Bayes baseline on binary sensors.
    """

    name = "NB"

    def __init__(self, model: int = 1, alpha: float = 1.0,
                 alphabet: Alphabet | str | None = None):
        super().__init__(model, alphabet)
        self.alpha = alpha

    def _fit(self, q, y, traces):
        from sklearn.naive_bayes import BernoulliNB
        self.estimator_ = BernoulliNB(alpha=self.alpha)
        self.estimator_.fit(self._encode(self._states()[q]), y)
        scores = self.estimator_.predict_joint_log_proba(self._feature_matrix())
        return one_hot_argmax(_full_scores(self.estimator_.classes_, scores, self.n_actions_))


class PNN(Learner):
    """Specht's probabilistic neural network (1990), a Parzen-window Bayes classifier.

    Class score of input x: s_c(x) = Σ_{i: y_i = c} exp(−‖x − x_i‖² / (2σ²)) over the training
    patterns x_i of class c (the sum, not the mean, so the class frequencies act as priors);
    the prediction is argmax_c s_c. On 0/1 features ‖x − x_i‖² is the Hamming distance d, and a
    pattern weighs e^(−d/(2σ²)). σ = 0.25 (e^−8 ≈ 3.4e-4 per differing bit): a seen input is
    decided by its own exact matches unless a neighbour one bit away is ~3000 times more
    frequent, and an unseen input by its nearest patterns. With σ = 0.5 (weight 0.135) the
    frequent neighbours outvoted rare seen states (WALK on open floor, Model 1 accuracy 0.60
    instead of 0.97) and most Model 3 clones got stuck.

    Implemented in numpy because scikit-learn has no PNN (``KernelDensity`` per class would do
    the same far more slowly). Training is one pass: the patterns are stored, compressed to
    unique patterns with per-class counts (the sums are identical).
    """

    name = "PNN"

    def __init__(self, model: int = 1, sigma: float = 0.25,
                 alphabet: Alphabet | str | None = None):
        super().__init__(model, alphabet)
        self.sigma = sigma

    def _fit(self, q, y, traces):
        features = self._feature_matrix()
        keys, inverse = np.unique(q, return_inverse=True)
        counts = np.zeros((keys.size, self.n_actions_))
        np.add.at(counts, (inverse.reshape(-1), y), 1.0)
        self.patterns_ = features[keys]
        self.pattern_counts_ = counts
        self.pattern_states_ = keys
        return one_hot_argmax(self.class_scores(features))

    def class_scores(self, features: np.ndarray) -> np.ndarray:
        """s_c(x) for feature rows x: shape (len(features), |Y|)."""
        features = np.asarray(features, float)
        out = np.empty((len(features), self.pattern_counts_.shape[1]))
        rows = max(1, 4_000_000 // max(1, self.patterns_.size))   # bound the (rows, P, d) block
        for start in range(0, len(features), rows):
            block = features[start:start + rows]
            d2 = ((block[:, None, :] - self.patterns_[None]) ** 2).sum(-1)
            out[start:start + rows] = np.exp(-d2 / (2 * self.sigma ** 2)) @ self.pattern_counts_
        return out

    def predict_features(self, features):
        return np.argmax(self.class_scores(features), axis=1)

    def _payload(self):
        return {"pattern_states": self.pattern_states_.tolist(),
                "pattern_counts": self.pattern_counts_.astype(int).tolist()}

    def _restore(self, payload):
        keys = np.asarray(payload["pattern_states"], dtype=np.int64)
        counts = np.asarray(payload["pattern_counts"], dtype=np.float64).reshape(
            keys.size, self.n_actions_)
        if keys.size and (keys.min() < 0 or keys.max() >= len(self.action_table_)):
            raise ValueError("pattern state out of range")
        self.pattern_states_ = keys
        self.pattern_counts_ = counts
        self.patterns_ = self._feature_matrix()[keys]


# ------------------------------------------------------------------------------ RProp MLP
class IRpropMinus:
    """The iRprop− optimiser (Igel & Hüsken 2000), a variant of Riedmiller & Braun's Rprop [22].

    Per weight w with gradient g and step size Δ (initially ``delta0``):
    if g·g_prev > 0: Δ ← min(η⁺Δ, Δmax); if g·g_prev < 0: Δ ← max(η⁻Δ, Δmin) and g ← 0;
    then w ← w − sign(g)·Δ and g_prev ← g. Only the gradient's sign is used.
    """

    def __init__(self, eta_plus: float = 1.2, eta_minus: float = 0.5, delta0: float = 0.1,
                 delta_min: float = 1e-6, delta_max: float = 50.0):
        self.eta_plus, self.eta_minus = eta_plus, eta_minus
        self.delta0, self.delta_min, self.delta_max = delta0, delta_min, delta_max
        self.deltas_: list[np.ndarray] | None = None

    def step(self, params: list[np.ndarray], grads: list[np.ndarray]) -> None:
        """Update ``params`` in place from their gradients."""
        if self.deltas_ is None:
            self.deltas_ = [np.full_like(p, self.delta0, dtype=float) for p in params]
            self.previous_ = [np.zeros_like(p, dtype=float) for p in params]
        for i, (p, g) in enumerate(zip(params, grads)):
            g = np.array(g, dtype=float)
            sign = g * self.previous_[i]
            delta = self.deltas_[i]
            delta[sign > 0] = np.minimum(delta[sign > 0] * self.eta_plus, self.delta_max)
            delta[sign < 0] = np.maximum(delta[sign < 0] * self.eta_minus, self.delta_min)
            g[sign < 0] = 0.0
            p -= np.sign(g) * delta
            self.previous_[i] = g


def _mlp_forward(params, X):
    W1, b1, W2, b2 = params
    hidden = np.tanh(X @ W1 + b1)
    logits = hidden @ W2 + b2
    logits = logits - logits.max(axis=1, keepdims=True)
    proba = np.exp(logits)
    proba /= proba.sum(axis=1, keepdims=True)
    return hidden, proba


def mlp_loss_and_grads(params, X, Y, weights):
    """Weighted mean softmax cross-entropy of a tanh MLP and its gradients (backprop)."""
    W1, b1, W2, b2 = params
    hidden, proba = _mlp_forward(params, X)
    w = weights / weights.sum()
    loss = -float((w * np.log(np.maximum((proba * Y).sum(axis=1), 1e-300))).sum())
    d_logits = (proba - Y) * w[:, None]
    d_hidden = (d_logits @ W2.T) * (1 - hidden ** 2)
    grads = [X.T @ d_hidden, d_hidden.sum(axis=0), hidden.T @ d_logits, d_logits.sum(axis=0)]
    return loss, grads


class RPropMLP(Learner):
    """A one-hidden-layer MLP (tanh, softmax output) trained full-batch by iRprop− [22].

    Loss: mean softmax cross-entropy over all training pairs. Training pairs are compressed to
    unique (state, action) rows weighted by their counts: the loss and gradients are exactly
    those of the full batch, at a fraction of the cost. Weights start as N(0, 1/fan_in) from
    ``default_rng(random_state)``; ``epochs`` full-batch iRprop− steps. Prediction: argmax.
    """

    name = "RProp"

    def __init__(self, model: int = 1, hidden: int = 16, epochs: int = 300,
                 random_state: int = 0, alphabet: Alphabet | str | None = None):
        super().__init__(model, alphabet)
        self.hidden = hidden
        self.epochs = epochs
        self.random_state = random_state

    def init_params(self, n_in: int, n_out: int) -> list[np.ndarray]:
        rng = np.random.default_rng(self.random_state)
        return [rng.normal(0, 1 / np.sqrt(n_in), (n_in, self.hidden)), np.zeros(self.hidden),
                rng.normal(0, 1 / np.sqrt(self.hidden), (self.hidden, n_out)), np.zeros(n_out)]

    def fit_arrays(self, X: np.ndarray, Y: np.ndarray, weights: np.ndarray | None = None):
        """Train on feature rows X and one-hot targets Y (weights = row multiplicities)."""
        X, Y = np.asarray(X, float), np.asarray(Y, float)
        weights = np.ones(len(X)) if weights is None else np.asarray(weights, float)
        self.params_ = self.init_params(X.shape[1], Y.shape[1])
        optimiser = IRpropMinus()
        self.loss_curve_ = []
        for _ in range(self.epochs):
            loss, grads = mlp_loss_and_grads(self.params_, X, Y, weights)
            self.loss_curve_.append(loss)
            optimiser.step(self.params_, grads)
        self.loss_curve_.append(mlp_loss_and_grads(self.params_, X, Y, weights)[0])
        return self

    def _fit(self, q, y, traces):
        features = self._feature_matrix()
        n_y = self.n_actions_
        keys, counts = np.unique(q * n_y + y, return_counts=True)
        self.fit_arrays(features[keys // n_y], np.eye(n_y)[keys % n_y], counts)
        return one_hot_argmax(self.proba(features))

    def proba(self, features: np.ndarray) -> np.ndarray:
        """The network's softmax output on feature rows."""
        return _mlp_forward(self.params_, np.asarray(features, float))[1]

    def predict_features(self, features):
        return np.argmax(self.proba(features), axis=1)

    def _payload(self):
        return {"weights": [p.tolist() for p in self.params_]}

    def _restore(self, payload):
        n_in = self._feature_matrix().shape[1]
        n_y = self.n_actions_
        shapes = [(n_in, self.hidden), (self.hidden,), (self.hidden, n_y), (n_y,)]
        self.params_ = [np.asarray(w, dtype=float).reshape(s)
                        for w, s in zip(payload["weights"], shapes, strict=True)]
        if not np.array_equal(one_hot_argmax(self.proba(self._feature_matrix())),
                              self.action_table_):
            raise ValueError("network weights disagree with the action table")


#: The one registry of learners: adding a learner means adding its class here (nothing else;
#: ``fit``, ``clone``, learner files and the cloning experiment take it from here). The
#: paper's six first, in the column order of its Tables 4-6; then ours (``in_paper = False``).
#: The context model (``CTX``) is not here: it is not a per-state table (its prediction
#: depends on the whole history and adapts to the stream); see lfo_cloner.context_learner.
LEARNER_CLASSES: dict[str, type[Learner]] = {
    cls.name: cls for cls in (PFAPolicy, DecisionTree, PNN, KNN, RPropMLP, NaiveBayes,
                              SuccessorPFAPolicy)}
#: The paper's six learners, in the column order of its Tables 4-6 (the default experiment).
LEARNER_NAMES = tuple(name for name, cls in LEARNER_CLASSES.items() if cls.in_paper)
#: Our extra learners (see :class:`SuccessorPFAPolicy`); not in the default experiment.
EXTRA_LEARNER_NAMES = tuple(name for name, cls in LEARNER_CLASSES.items() if not cls.in_paper)
#: Every learner name.
ALL_LEARNER_NAMES = LEARNER_NAMES + EXTRA_LEARNER_NAMES


def make_learner(name: str, model: int = 1, **params) -> Learner:
    """A fresh learner by name (PFA, DT, PNN, KNN, RProp, NB, PFA-X; case-insensitive)."""
    lookup = {k.upper(): v for k, v in LEARNER_CLASSES.items()}
    cls = lookup.get(str(name).upper())
    if cls is None:
        raise LfoError(f"unknown learner {name!r}; choose one of "
                       f"{', '.join(ALL_LEARNER_NAMES)}")
    try:
        return cls(model=check_model(model), **params)
    except TypeError as exc:
        raise LfoError(f"bad hyper-parameters for {cls.name} ({exc}); see "
                       f"help(lfo_cloner.learners.{cls.__name__})") from None


# ------------------------------------------------------------------------------ files
def learner_from_dict(data: dict, source: str = "learner") -> Learner:
    """Rebuild a fitted learner from ``to_dict()`` output, checking every field."""
    LEARNER_FILE.check(data, source)
    try:
        learner = make_learner(data["learner"], data["memory_model"], **data["params"])
        stored = data.get("alphabet")         # absent: a file from before alphabets, the grid
        alphabet = GRID if stored is None else model_alphabet(stored, source)
        learner.alphabet = None if alphabet == GRID else alphabet
        learner._set_alphabet(alphabet)
        table = np.asarray(data["action_table"], dtype=np.float64)
        expected = (n_states(learner.model, alphabet.n_percepts, alphabet.n_actions),
                    alphabet.n_actions)
        if table.shape != expected or (table < 0).any() or \
                not np.allclose(table.sum(axis=1), 1.0):
            raise ValueError("action table has the wrong shape or is not a distribution")
        learner.action_table_ = table
        learner.n_samples_ = int(data["n_samples"])
        learner._restore(data["payload"])
    except (KeyError, TypeError, ValueError, LfoError) as exc:
        raise LearnerFileError(f"{source} has invalid content ({exc}); refit it") from None
    return learner


def load_learner(path: str | Path) -> Learner:
    """Read a learner file written by ``Learner.save`` (JSON only, nothing is executed)."""
    data = LEARNER_FILE.read(path)
    return learner_from_dict(data, source=f"learner file {str(path)!r}")
