"""A discriminative trace classifier: logistic regression on n-grams of the action runs.

The generative recognisers (the paper's PFA, :mod:`lfo_recognizer.context`) sum a
log-likelihood over every step, so two behaviours that differ only at a few decisions in
thousands of steps (CRASH against RND_CRASH: one turn's length; ZIGZAG against RND_ZIGZAG:
the side of a U-turn at a lane's end) are told apart by a few nats that the estimation noise of
every other step can drown. :class:`RunGramClassifier` is the other family: it learns which
patterns of a trace tell the behaviours apart, and weighs only those.

**Tokens.** A trace's actions are cut into runs (maximal stretches of one action). Each run
becomes one token per *resolution*:

* ``exact``: the action and the run's length, capped at ``run_cap`` (longer runs share one
  value): a timed 10-step turn or a 25-step manoeuvre;
* ``log2``: the action and the bit length of the run's length (1; 2-3; 4-7; ..);
* ``none``: the action alone;
* ``end``: the action and the percept at the step after the run (what the robot saw when it
  changed its action; -1 for the trace's last run).

**Features.** The counts of every n-gram of consecutive tokens, n = 1..``n_max``, of each
resolution, as sublinear TF-IDF (1 + log count, times the smoothed inverse document frequency)
normalised to unit length: scikit-learn's ``DictVectorizer`` and ``TfidfTransformer``. Only
action codes and percept codes enter the tokens, so any alphabet works.

**Classifier.** Multinomial logistic regression (scikit-learn's ``LogisticRegression``, L2,
inverse strength ``C``). The fitted vocabulary, IDF weights and coefficients are kept as
arrays, so :meth:`predict_proba` is a sparse product and a softmax in numpy, and a model file is
plain JSON (``format: lfo-run-grams``, version 1, sealed with a SHA-256 like the other model
files; never a pickle).

**Running decisions.** :meth:`running_predictions` classifies every prefix of a trace that
ends where a run ends (the step at which the action changes), and the whole trace last: the
decision a live user would see, updated once per completed run. :class:`RunGramStream` makes
the same decisions one observation at a time, for ``recognize -p method:=run_grams``: a step
that continues a run costs an integer comparison; a completed run, a walk down a suffix trie of
the vocabulary's n-grams over integer token ids (built once per model, no strings built) and
a product over the few columns it finds.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import MappingProxyType

import numpy as np

from lfo_recognizer.alphabets import stored_alphabet
from lfo_recognizer.model_files import FileKind, write_json
from lfo_recognizer.pfa import ModelFileError, NotFittedError
from lfo_recognizer.traces import Trace
from roomba_sim.errors import LfoError

RUN_GRAMS_FILE = FileKind("lfo-run-grams", 1, "model file", ModelFileError,
                          "fit one with lfo_recognizer.run_grams.RunGramClassifier", "refit",
                          "lfo_recognizer")
RESOLUTIONS = ("exact", "log2", "none", "end")
#: completed runs per block of :meth:`RunGramClassifier.running_log_proba`'s prefixes
RUNNING_BLOCK = 256
_LN2 = math.log(2.0)
#: the action of a :class:`RunGramStream` before its first observation
_NO_ACTION = object()


class RunGramError(LfoError, ValueError):
    """Bad hyper-parameters or training data of a run n-gram classifier."""


def runs_of(actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(action, length, first step) of every maximal run of one action."""
    actions = np.asarray(actions, dtype=np.int64)
    if actions.size == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty, empty
    starts = np.r_[0, np.flatnonzero(np.diff(actions)) + 1]
    lengths = np.diff(np.r_[starts, actions.size])
    return actions[starts], lengths, starts


def run_tokens(percepts: np.ndarray, actions: np.ndarray, resolution: str,
               run_cap: int) -> list[str]:
    """One token per run of ``actions`` at one resolution (see the module doc)."""
    acts, lengths, starts = runs_of(actions)
    if resolution == "exact":
        return [f"{a}:{min(n, run_cap)}" for a, n in zip(acts.tolist(), lengths.tolist())]
    if resolution == "log2":
        return [f"{a}:{n.bit_length()}" for a, n in zip(acts.tolist(), lengths.tolist())]
    if resolution == "none":
        return [str(a) for a in acts.tolist()]
    if resolution == "end":
        ends = np.r_[np.asarray(percepts, dtype=np.int64)[starts[1:]], -1]
        return [f"{a}:{e}" for a, e in zip(acts.tolist(), ends.tolist())]
    raise RunGramError(f"unknown resolution {resolution!r}; choose from {', '.join(RESOLUTIONS)}")


def ngram_increments(tokens: dict[str, list[str]], n_max: int) -> list[list[str]]:
    """Per run j, the n-grams (every resolution, n = 1..n_max) that end at run j."""
    n_runs = len(next(iter(tokens.values()))) if tokens else 0
    out: list[list[str]] = [[] for _ in range(n_runs)]
    for resolution, toks in tokens.items():
        for j in range(n_runs):
            for n in range(1, min(n_max, j + 1) + 1):
                out[j].append(f"{resolution}|{','.join(toks[j - n + 1: j + 1])}")
    return out


class RunGramClassifier:
    """Logistic regression on run n-grams of whole traces (see the module doc).

    ``n_max``: the longest n-gram; ``resolutions``: which tokens (:data:`RESOLUTIONS`);
    ``C``: the inverse L2 strength; ``run_cap``: the longest exact run length.
    Learned: ``classes_`` (labels), ``vocabulary_`` (feature → column), ``idf_``, ``coef_``
    (classes × features), ``intercept_``, ``n_percepts_``, ``n_actions_``, ``alphabet_``.
    """

    def __init__(self, n_max: int = 7, resolutions: Sequence[str] = RESOLUTIONS,
                 C: float = 30.0, run_cap: int = 32, max_iter: int = 5000):
        self.n_max = n_max
        self.resolutions = tuple(resolutions)
        self.C = C
        self.run_cap = run_cap
        self.max_iter = max_iter

    def _check_params(self) -> None:
        if not isinstance(self.n_max, (int, np.integer)) or self.n_max < 1:
            raise RunGramError(f"n_max must be a positive integer, not {self.n_max!r}")
        if not self.resolutions or set(self.resolutions) - set(RESOLUTIONS):
            raise RunGramError(f"resolutions {list(self.resolutions)!r}: choose one or more of "
                               f"{', '.join(RESOLUTIONS)}")
        if not self.C > 0:
            raise RunGramError(f"C must be positive, not {self.C!r}")
        if not isinstance(self.run_cap, (int, np.integer)) or self.run_cap < 1:
            raise RunGramError(f"run_cap must be a positive integer, not {self.run_cap!r}")

    def tokens(self, trace: Trace) -> dict[str, list[str]]:
        return {r: run_tokens(trace.percepts, trace.actions, r, self.run_cap)
                for r in self.resolutions}

    def counts(self, trace: Trace) -> Counter:
        """The n-gram counts of one whole trace."""
        return Counter(g for grams in ngram_increments(self.tokens(trace), self.n_max)
                       for g in grams)

    def fit(self, traces: Sequence[Trace], labels: Sequence[str],
            alphabet=None) -> RunGramClassifier:
        """Fit on labelled traces (at least two labels); ``alphabet`` (an Alphabet, preset
        name or file: the one the traces were extracted with) is stored in the model file."""
        # scikit-learn's vectoriser, TF-IDF and logistic regression: the standard text
        # classifier, used as is; only their fitted arrays are kept (see predict_proba)
        from sklearn.feature_extraction import DictVectorizer
        from sklearn.feature_extraction.text import TfidfTransformer
        from sklearn.linear_model import LogisticRegression

        self._check_params()
        traces, labels = list(traces), [str(label) for label in labels]
        if len(traces) != len(labels):
            raise RunGramError(f"{len(traces)} traces but {len(labels)} labels")
        if len(set(labels)) < 2:
            raise RunGramError("a classifier needs traces of at least two behaviours")
        sizes = {(t.n_percepts, t.n_actions) for t in traces}
        if len(sizes) > 1:
            raise RunGramError(f"the traces mix alphabet sizes {sorted(sizes)}; extract them "
                               f"all with one alphabet")
        vectorizer = DictVectorizer()
        counts = vectorizer.fit_transform([self.counts(t) for t in traces])
        tfidf = TfidfTransformer(sublinear_tf=True)
        features = tfidf.fit_transform(counts)
        regression = LogisticRegression(C=self.C, max_iter=self.max_iter)
        regression.fit(features, labels)
        self.classes_ = [str(c) for c in regression.classes_]
        self.vocabulary_ = {str(k): int(v) for k, v in vectorizer.vocabulary_.items()}
        self.idf_ = tfidf.idf_.astype(np.float64)
        coef = regression.coef_.astype(np.float64)
        intercept = regression.intercept_.astype(np.float64)
        if len(self.classes_) == 2:    # scikit-learn keeps one row for two classes
            coef, intercept = np.vstack([-coef, coef]) / 2, np.r_[-intercept, intercept] / 2
        self.coef_, self.intercept_ = coef, intercept
        (self.n_percepts_, self.n_actions_), = sizes
        self.alphabet_ = stored_alphabet(alphabet, self.n_percepts_, self.n_actions_)
        return self

    def _check_fitted(self) -> None:
        if not hasattr(self, "coef_"):
            raise NotFittedError("this RunGramClassifier is not fitted; call fit() or load()")

    def _counts_matrix(self, rows: Sequence[Counter]):
        """n-gram counts over the fitted vocabulary, one CSR row per Counter (unknown
        n-grams dropped, as scikit-learn's DictVectorizer does)."""
        from scipy.sparse import csr_matrix

        indptr, indices, values = [0], [], []
        for row in rows:
            for gram, count in row.items():
                column = self.vocabulary_.get(gram)
                if column is not None:
                    indices.append(column)
                    values.append(count)
            indptr.append(len(indices))
        return csr_matrix((np.asarray(values, dtype=np.float64),
                           np.asarray(indices, dtype=np.int64), np.asarray(indptr)),
                          shape=(len(rows), len(self.idf_)))

    def _tfidf(self, counts):
        """Sublinear TF-IDF rows of a CSR count matrix, scaled to unit length (what
        scikit-learn's TfidfTransformer(sublinear_tf=True) computes)."""
        from scipy.sparse import csr_matrix, diags

        matrix = csr_matrix(counts, dtype=np.float64, copy=True)
        matrix.eliminate_zeros()
        matrix.data = (1.0 + np.log(matrix.data)) * self.idf_[matrix.indices]
        norms = np.sqrt(np.asarray(matrix.multiply(matrix).sum(axis=1)).ravel())
        norms[norms == 0] = 1.0
        return diags(1.0 / norms) @ matrix

    def _log_proba(self, counts) -> np.ndarray:
        scores = np.asarray(self._tfidf(counts) @ self.coef_.T) + self.intercept_
        scores -= scores.max(axis=1, keepdims=True)
        return scores - np.log(np.exp(scores).sum(axis=1, keepdims=True))

    def predict_log_proba(self, traces: Sequence[Trace]) -> np.ndarray:
        """log P(behaviour | trace): (n traces, n classes), columns in ``classes_`` order."""
        self._check_fitted()
        return self._log_proba(self._counts_matrix([self.counts(t) for t in traces]))

    def predict_proba(self, traces: Sequence[Trace]) -> np.ndarray:
        return np.exp(self.predict_log_proba(traces))

    def predict(self, traces: Sequence[Trace]) -> list[str]:
        return [self.classes_[i] for i in self.predict_log_proba(traces).argmax(axis=1)]

    def running_log_proba(self, trace: Trace) -> tuple[np.ndarray, np.ndarray]:
        """(steps, log P(behaviour | prefix)): after each completed run, and for the whole
        trace last. ``steps[i]`` is how many steps had been observed when row i was computed
        (a run is complete at the first step of the next one)."""
        from scipy.sparse import csr_matrix, tril

        self._check_fitted()
        increments = ngram_increments(self.tokens(trace), self.n_max)
        _, _, starts = runs_of(trace.actions)
        # run j's "end" token is known once run j + 1 starts: the prefixes of the completed
        # runs are cumulative sums of the per-run n-gram counts (in blocks of RUNNING_BLOCK
        # runs, so memory stays bounded on long traces), then the whole trace
        per_run = self._counts_matrix([Counter(grams) for grams in increments[:-1]])
        blocks, before = [], csr_matrix((1, per_run.shape[1]))
        for first in range(0, per_run.shape[0], RUNNING_BLOCK):
            block = per_run[first:first + RUNNING_BLOCK]
            n = block.shape[0]
            cumulative = (tril(np.ones((n, n)), format="csr") @ block
                          + csr_matrix(np.ones((n, 1))) @ before)
            blocks.append(self._log_proba(cumulative))
            before = cumulative[n - 1]
        blocks.append(self._log_proba(self._counts_matrix([self.counts(trace)])))
        steps = np.r_[starts[1:] + 1, len(trace.actions)].astype(np.int64)
        return steps, np.vstack(blocks)

    def running_predictions(self, trace: Trace) -> tuple[np.ndarray, np.ndarray]:
        """(steps, class index) of :meth:`running_log_proba`: the decision after each
        completed run, and for the whole trace last."""
        steps, log_p = self.running_log_proba(trace)
        return steps, log_p.argmax(axis=1)

    def to_dict(self) -> dict:
        self._check_fitted()
        features = sorted(self.vocabulary_, key=self.vocabulary_.get)
        return RUN_GRAMS_FILE.seal({
            "n_max": int(self.n_max), "resolutions": list(self.resolutions), "C": float(self.C),
            "run_cap": int(self.run_cap), "classes": self.classes_, "features": features,
            "idf": self.idf_.tolist(), "coef": self.coef_.tolist(),
            "intercept": self.intercept_.tolist(), "n_percepts": int(self.n_percepts_),
            "n_actions": int(self.n_actions_), "alphabet": self.alphabet_})

    def save(self, path: str | Path) -> Path:
        return write_json(path, self.to_dict())

    @classmethod
    def from_dict(cls, data: dict, source: str = "model") -> RunGramClassifier:
        data = RUN_GRAMS_FILE.check(data, source)
        try:
            model = cls(int(data["n_max"]), data["resolutions"], float(data["C"]),
                        int(data["run_cap"]))
            model._check_params()
            features = [str(f) for f in data["features"]]
            model.classes_ = [str(c) for c in data["classes"]]
            model.vocabulary_ = {f: i for i, f in enumerate(features)}
            model.idf_ = np.asarray(data["idf"], dtype=np.float64)
            model.coef_ = np.asarray(data["coef"], dtype=np.float64)
            model.intercept_ = np.asarray(data["intercept"], dtype=np.float64)
            model.n_percepts_, model.n_actions_ = int(data["n_percepts"]), int(data["n_actions"])
            model.alphabet_ = data.get("alphabet")
        except (KeyError, TypeError, ValueError, RunGramError) as exc:
            raise ModelFileError(f"{source} is a damaged {RUN_GRAMS_FILE.fmt} file "
                                 f"({exc.__class__.__name__}: {exc}); refit it") from None
        k, v = len(model.classes_), len(features)
        if (model.idf_.shape != (v,) or model.coef_.shape != (k, v)
                or model.intercept_.shape != (k,)):
            raise ModelFileError(f"{source}: its arrays do not match its {k} classes and {v} "
                                 f"features; refit it")
        return model

    @classmethod
    def load(cls, path: str | Path) -> RunGramClassifier:
        return cls.from_dict(RUN_GRAMS_FILE.read(path), str(path))

    def _stream_source(self) -> tuple:
        """What :class:`_StreamTables` are built from: the fitted objects, then the
        parameters."""
        return (self.vocabulary_, self.idf_, self.coef_, self.intercept_,
                (self.n_max, self.resolutions, self.run_cap))

    def _stream_tables(self) -> _StreamTables:
        """The tables of :class:`RunGramStream`, built once per fitted model (kept in a
        private attribute, not in the model file; rebuilt if a fitted object or a parameter
        was replaced, as by a new :meth:`fit`)."""
        self._check_fitted()
        tables = getattr(self, "_stream_cache", None)
        source = self._stream_source()
        if (tables is None or any(a is not b for a, b in zip(tables.source[:-1], source[:-1]))
                or tables.source[-1] != source[-1]):
            tables = self._stream_cache = _StreamTables(self)
        return tables


#: how many count steps :data:`_WEIGHT_STEPS` tabulates (higher counts are computed)
_STEP_TABLE = 4096
#: the child of a trie node without children (never modified)
_LEAF: Mapping[int, tuple] = MappingProxyType({})


def _weight_step(count: int) -> tuple[float, float]:
    """(w(c + 1) - w(c), w(c + 1)² - w(c)²) of the sublinear term frequency w(c) = 1 + ln c
    (w(0) = 0): how a column's weight and squared weight (per idf) change at one more count."""
    old = 1.0 + math.log(count) if count > 0 else 0.0
    new = 1.0 + math.log(count + 1)
    return new - old, new * new - old * old


_WEIGHT_STEPS = [_weight_step(c) for c in range(_STEP_TABLE)]


def _token_key(text: str, parts: int) -> int | tuple[int, int] | None:
    """The key of a token's text (``parts`` 1: ``action``, 2: ``(action, value)``), or None
    if the stream never writes that text (not ``parts`` canonical integers)."""
    texts = text.split(":")
    if len(texts) != parts:
        return None
    try:
        values = [int(t) for t in texts]
    except ValueError:
        return None
    if any(str(v) != t for v, t in zip(values, texts)):
        return None
    return values[0] if parts == 1 else (values[0], values[1])


class _StreamTables:
    """What :class:`RunGramStream` needs of a fitted model, built once from its arrays.

    Per resolution, ``tokens`` maps a run's key to a token id: ``(action, min(length,
    run_cap))`` (exact), ``(action, length.bit_length())`` (log2), ``action`` (none),
    ``(action, end percept)`` (end); and ``tries`` is the reverse suffix trie of the
    vocabulary's n-grams over token ids: node = {token id: (column or -1, child node, idf,
    idf²)}, the root's keys the newest token. Walking it from the newest token back gives the
    columns of the n-grams that end at a run (n = 1, 2, ..); the walk stops where the trie has
    no node. A node without an n-gram (column -1) is kept when a longer n-gram goes through it
    (a vocabulary with a gap), so the walk gives exactly the n-grams that the vocabulary has.
    """

    def __init__(self, model: RunGramClassifier):
        self.source = model._stream_source()
        self.coef_T = np.ascontiguousarray(model.coef_.T, dtype=np.float64)
        self.intercept = [float(b) for b in model.intercept_]
        resolutions = list(dict.fromkeys(model.resolutions))
        self.lanes = [RESOLUTIONS.index(r) for r in resolutions]
        self.tokens: list[dict] = [{} for _ in resolutions]
        self.tries: list[dict] = [{} for _ in resolutions]
        lane_of = {r: i for i, r in enumerate(resolutions)}
        parts = [1 if r == "none" else 2 for r in resolutions]
        idf = model.idf_.tolist()
        # a token text's id per resolution (-1: a text the stream never writes)
        ids_of: list[dict[str, int]] = [{} for _ in resolutions]
        for feature, column in model.vocabulary_.items():
            resolution, _, body = feature.partition("|")
            lane = lane_of.get(resolution)
            texts = body.split(",")
            if lane is None or len(texts) > model.n_max:
                continue                   # a feature the stream never looks up
            known, tokens = ids_of[lane], self.tokens[lane]
            ids = []
            for text in texts:
                token = known.get(text)
                if token is None:
                    key = _token_key(text, parts[lane])
                    token = known[text] = (-1 if key is None
                                           else tokens.setdefault(key, len(tokens)))
                ids.append(token)
            if -1 in ids:
                continue
            node = self.tries[lane]
            for token in reversed(ids[1:]):    # from the newest token back to the second
                entry = node.get(token)
                if entry is None:
                    entry = node[token] = (-1, {}, 0.0, 0.0)    # -1 until its own gram
                elif entry[1] is _LEAF:
                    entry = node[token] = (entry[0], {}, entry[2], entry[3])
                node = entry[1]
            entry = node.get(ids[0])
            node[ids[0]] = (int(column), _LEAF if entry is None else entry[1], idf[column],
                            idf[column] ** 2)


class RunGramStream:
    """The live decision of a :class:`RunGramClassifier` over one observation stream, with
    the interface of the recognizer's risk streams (``labels``, ``update``, ``risk``,
    ``window_risk``, ``recognized``, ``steps``, ``reset``).

    ``risk`` is -log2 P(behaviour | the runs completed so far), one value per label (a new
    array at each read): the smallest is the decision. It changes when a run ends (the first
    step of a new action), and equals :meth:`RunGramClassifier.running_log_proba`'s rows (a
    test checks it).

    Cost: an update that continues the current run is an integer comparison and an
    increment. A completed run is looked up without building strings: its token ids (one
    dict look-up per resolution) are walked back down a reverse suffix trie of the
    vocabulary (built once per model, :class:`_StreamTables`), at most ``n_max`` nodes per
    resolution, giving the columns of the n-grams that end at it; the TF-IDF dot products
    (one row gather of ``coef_.T`` and a product, labels wide) and the squared norm are kept
    and changed by those columns only. The softmax is computed when ``risk`` is next read.
    The classifier has no window: ``window_risk`` is ``risk``.
    """

    def __init__(self, model: RunGramClassifier, window: int = 100):
        model._check_fitted()
        self.model = model
        self.labels = list(model.classes_)
        self.window = window
        self._tables = model._stream_tables()
        self.reset()

    def reset(self) -> None:
        self.steps = 0
        self._action: object = _NO_ACTION
        self._run_start = 0                # the step at which the current run began
        tables = self._tables
        # per resolution: which key of a run, its token ids, its trie, the last n_max ids
        self._lanes = [(kind, tokens, trie, deque(maxlen=self.model.n_max))
                       for kind, tokens, trie in zip(tables.lanes, tables.tokens, tables.tries)]
        self._counts = [0] * len(self.model.idf_)
        self._dot = np.zeros(len(self.labels))
        self._norm2 = 0.0
        self._risk: np.ndarray | None = None

    def _complete_run(self, action: int, length: int, end_percept: int) -> None:
        """Add the n-grams that end at a completed run to the dot products and the norm."""
        keys = ((action, min(length, self.model.run_cap)), (action, length.bit_length()),
                action, (action, end_percept))
        counts, steps = self._counts, _WEIGHT_STEPS
        columns: list[int] = []
        weights: list[float] = []
        norm2 = 0.0
        for kind, token_ids, node, history in self._lanes:
            history.append(token_ids.get(keys[kind], -1))
            for token in reversed(history):    # the n-grams ending here, n = 1, 2, ..
                entry = node.get(token)
                if entry is None:
                    break
                column, node, idf, idf2 = entry
                if column >= 0:
                    # the column's weight goes from w(c) idf to w(c + 1) idf, w(c) = 1 + ln c
                    count = counts[column]
                    counts[column] = count + 1
                    step, step2 = (steps[count] if count < _STEP_TABLE
                                   else _weight_step(count))
                    columns.append(column)
                    weights.append(idf * step)
                    norm2 += idf2 * step2
        if columns:
            self._dot += np.array(weights) @ self._tables.coef_T.take(columns, axis=0)
            self._norm2 += norm2
            self._risk = None

    def _start_run(self, percept: int, action: int) -> None:
        """An observation whose action differs from the run's (or the first one)."""
        action = int(action)
        previous = self._action
        if action == previous:             # equal once made an int: the run goes on
            return
        if previous is not _NO_ACTION:
            self._complete_run(previous, self.steps - self._run_start, int(percept))
        self._action, self._run_start = action, self.steps

    def update(self, percept: int, action: int) -> None:
        """Record one observation (x_t, y_t)."""
        if action != self._action:
            self._start_run(percept, action)
        self.steps += 1

    def _risk_now(self) -> np.ndarray:
        """-log2 of the softmax of the scores, computed when ``risk`` is read after a change."""
        norm2 = self._norm2
        norm = math.sqrt(norm2) if norm2 > 0 else 1.0
        scores = [d / norm + b for d, b in zip(self._dot.tolist(), self._tables.intercept)]
        top = max(scores)
        log_total = top + math.log(sum([math.exp(s - top) for s in scores]))
        risk = self._risk = np.array([(log_total - s) / _LN2 for s in scores])
        return risk

    @property
    def risk(self) -> np.ndarray:
        risk = self._risk
        return (self._risk_now() if risk is None else risk).copy()

    @property
    def window_risk(self) -> np.ndarray:
        return self.risk

    def recognized(self, windowed: bool = False) -> str:
        risk = self._risk
        return self.labels[int(np.argmin(self._risk_now() if risk is None else risk))]
