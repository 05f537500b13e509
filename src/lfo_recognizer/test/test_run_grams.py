"""The run n-gram classifier: tokens by hand, numpy = scikit-learn, running decisions, files."""

from __future__ import annotations

import json
from collections import Counter

import numpy as np
import pytest

from lfo_recognizer import run_grams
from lfo_recognizer.alphabets import AlphabetError
from lfo_recognizer.pfa import ModelFileError, NotFittedError
from lfo_recognizer.run_grams import (
    RUN_GRAMS_FILE,
    RunGramClassifier,
    RunGramError,
    RunGramStream,
    ngram_increments,
    run_tokens,
    runs_of,
)
from lfo_recognizer.traces import Trace

#: actions 1 1 1 2 2 0, percepts 5 5 5 6 7 8: runs (1, 3), (2, 2), (0, 1)
HAND = Trace(np.array([5, 5, 5, 6, 7, 8]), np.array([1, 1, 1, 2, 2, 0]), 9, 3)


def test_runs_and_tokens_by_hand():
    acts, lengths, starts = runs_of(HAND.actions)
    assert acts.tolist() == [1, 2, 0] and lengths.tolist() == [3, 2, 1]
    assert starts.tolist() == [0, 3, 5]
    assert run_tokens(HAND.percepts, HAND.actions, "exact", 2) == ["1:2", "2:2", "0:1"]
    assert run_tokens(HAND.percepts, HAND.actions, "log2", 32) == ["1:2", "2:2", "0:1"]
    assert run_tokens(HAND.percepts, HAND.actions, "none", 32) == ["1", "2", "0"]
    # the percept at the step after each run; the last run has not ended
    assert run_tokens(HAND.percepts, HAND.actions, "end", 32) == ["1:6", "2:8", "0:-1"]
    with pytest.raises(RunGramError, match="unknown resolution"):
        run_tokens(HAND.percepts, HAND.actions, "cubic", 32)
    assert runs_of(np.zeros(0))[0].size == 0


def test_ngrams_by_hand():
    grams = ngram_increments({"none": ["1", "2", "0"]}, 2)
    assert grams == [["none|1"], ["none|2", "none|1,2"], ["none|0", "none|2,0"]]
    counts = RunGramClassifier(n_max=3, resolutions=("none",)).counts(HAND)
    assert counts == Counter({"none|1": 1, "none|2": 1, "none|0": 1, "none|1,2": 1,
                              "none|2,0": 1, "none|1,2,0": 1})


def behaviours(n: int, seed: int) -> tuple[list[Trace], list[str]]:
    """Two behaviours that differ only in their turns' lengths: always 10 steps, or 2-20."""
    rng = np.random.default_rng(seed)
    traces, labels = [], []
    for label in ("FIXED", "RANDOM"):
        for _ in range(n):
            actions = []
            while len(actions) < 400:
                actions += [0] * int(rng.integers(20, 60))
                turn = 10 if label == "FIXED" else int(rng.integers(2, 21))
                actions += [int(rng.integers(1, 3))] * turn
            actions = np.array(actions[:400])
            percepts = (actions == 0).astype(np.int64)
            traces.append(Trace(percepts, actions, 2, 3))
            labels.append(label)
    return traces, labels


def test_predictions_equal_scikit_learn_and_separate_the_behaviours():
    from sklearn.feature_extraction import DictVectorizer
    from sklearn.feature_extraction.text import TfidfTransformer
    from sklearn.linear_model import LogisticRegression
    from sklearn.pipeline import make_pipeline

    train, labels = behaviours(20, 1)
    test, truth = behaviours(20, 2)
    model = RunGramClassifier(n_max=3, C=10.0).fit(train, labels)
    pipeline = make_pipeline(DictVectorizer(), TfidfTransformer(sublinear_tf=True),
                             LogisticRegression(C=10.0, max_iter=5000))
    pipeline.fit([model.counts(t) for t in train], labels)
    expected = pipeline.predict_proba([model.counts(t) for t in test])
    assert model.classes_ == list(pipeline.classes_)
    np.testing.assert_allclose(model.predict_proba(test), expected, atol=1e-9)
    assert np.mean(np.array(model.predict(test)) == np.array(truth)) >= 0.95


def test_running_decisions_are_the_completed_runs_then_the_whole_trace():
    train, labels = behaviours(10, 3)
    model = RunGramClassifier(n_max=2, C=10.0).fit(train, labels)
    trace = behaviours(1, 4)[0][1]
    steps, decided = model.running_predictions(trace)
    increments = ngram_increments(model.tokens(trace), model.n_max)
    _, _, starts = runs_of(trace.actions)
    assert steps.tolist() == (starts[1:] + 1).tolist() + [len(trace.actions)]
    for j in (0, 3, len(starts) - 2):
        counts = Counter(g for grams in increments[: j + 1] for g in grams)
        expected = model._log_proba(model._counts_matrix([counts])).argmax()
        assert decided[j] == expected
    assert model.classes_[decided[-1]] == model.predict([trace])[0]
    one_run = Trace(np.zeros(5, dtype=np.int64), np.zeros(5, dtype=np.int64), 2, 3)
    assert model.running_predictions(one_run)[0].tolist() == [5]


def test_save_load_round_trip_and_damaged_files(tmp_path):
    train, labels = behaviours(10, 5)
    model = RunGramClassifier(n_max=2, C=3.0).fit(train, labels)
    path = model.save(tmp_path / "m.json")
    loaded = RunGramClassifier.load(path)
    np.testing.assert_array_equal(loaded.predict_proba(train), model.predict_proba(train))
    data = json.loads(path.read_text())
    data["coef"][0][0] += 1.0
    (tmp_path / "edited.json").write_text(json.dumps(data))
    with pytest.raises(ModelFileError, match="checksum"):
        RunGramClassifier.load(tmp_path / "edited.json")
    (tmp_path / "cut.json").write_text(path.read_text()[:100])
    with pytest.raises(ModelFileError, match="not valid JSON"):
        RunGramClassifier.load(tmp_path / "cut.json")
    with pytest.raises(ModelFileError, match="not an lfo-run-grams"):
        RunGramClassifier.from_dict({"format": "lfo-pfa"})


def test_bad_parameters_and_data():
    train, labels = behaviours(2, 6)
    with pytest.raises(NotFittedError):
        RunGramClassifier().predict(train)
    for params in ({"n_max": 0}, {"C": 0.0}, {"resolutions": ("cubic",)}, {"run_cap": 0}):
        with pytest.raises(RunGramError):
            RunGramClassifier(**params).fit(train, labels)
    with pytest.raises(RunGramError, match="two behaviours"):
        RunGramClassifier().fit(train[:2], labels[:2])
    with pytest.raises(RunGramError, match="labels"):
        RunGramClassifier().fit(train, labels[:-1])
    with pytest.raises(RunGramError, match="mix alphabet sizes"):
        RunGramClassifier().fit([*train[:-1], Trace(np.zeros(5), np.zeros(5), 16, 4)], labels)
    with pytest.raises(AlphabetError, match="alphabet 'diff_drive' has 24"):
        RunGramClassifier().fit(train, labels, alphabet="diff_drive")


def test_stream_equals_the_running_batch_decisions():
    train, labels = behaviours(10, 7)
    model = RunGramClassifier(n_max=3, C=10.0).fit(train, labels)
    for trace in behaviours(2, 8)[0][1::2]:
        steps, log_p = model.running_log_proba(trace)
        stream = RunGramStream(model)
        at = {int(s): i for i, s in enumerate(steps[:-1])}
        checked = 0
        for t, (x, a) in enumerate(zip(trace.percepts, trace.actions), start=1):
            stream.update(int(x), int(a))
            if t in at:
                np.testing.assert_allclose(stream.risk, -log_p[at[t]] / np.log(2), atol=1e-9)
                checked += 1
        assert checked == len(steps) - 1 > 10 and stream.steps == len(trace.actions)
        assert stream.recognized() == stream.labels[int(np.argmin(stream.risk))]
        stream.reset()
        assert stream.steps == 0 and np.isfinite(stream.risk).all()


def assert_stream_equals_batch(model: RunGramClassifier, trace: Trace) -> int:
    """Feed ``trace`` to a stream; its risk equals the batch rows at every completed run.
    Returns how many runs were checked."""
    steps, log_p = model.running_log_proba(trace)
    at = {int(s): i for i, s in enumerate(steps[:-1])}
    stream = RunGramStream(model)
    for t, (x, a) in enumerate(zip(trace.percepts.tolist(), trace.actions.tolist()), start=1):
        stream.update(x, a)
        if t in at:
            np.testing.assert_allclose(stream.risk, -log_p[at[t]] / np.log(2), atol=1e-9)
    return len(at)


def random_traces(n: int, steps: int, seed: int) -> list[Trace]:
    """Runs of 1-3 steps of 3 random actions, 4 random percepts: many distinct n-grams."""
    rng = np.random.default_rng(seed)
    traces = []
    for _ in range(n):
        actions: list[int] = []
        while len(actions) < steps:
            actions += [int(rng.integers(3))] * int(rng.integers(1, 4))
        traces.append(Trace(rng.integers(4, size=steps), np.array(actions[:steps]), 4, 3))
    return traces


def test_stream_equals_the_batch_on_long_random_traces(monkeypatch):
    train = random_traces(12, 600, 9)
    model = RunGramClassifier(n_max=5, C=10.0, run_cap=2).fit(train, ["A", "B", "C"] * 4)
    long = random_traces(1, 3000, 10)[0]
    assert assert_stream_equals_batch(model, long) > 1000
    # a loaded model lists its features in column order (longer n-grams before their suffixes)
    assert assert_stream_equals_batch(RunGramClassifier.from_dict(model.to_dict()), long) > 1000
    # counts past the tabulated weight steps are computed
    monkeypatch.setattr(run_grams, "_STEP_TABLE", 3)
    assert assert_stream_equals_batch(model, long) > 1000
    monkeypatch.undo()
    # a refit model rebuilds the stream's tables
    model.fit(random_traces(6, 600, 11), ["A", "B"] * 3)
    assert RunGramStream(model).labels == ["A", "B"]
    assert assert_stream_equals_batch(model, long) > 1000
    # risk is the caller's copy
    stream = RunGramStream(model)
    for x, a in zip(long.percepts[:50].tolist(), long.actions[:50].tolist()):
        stream.update(x, a)
    risk = stream.risk
    risk[:] = 0.0
    assert stream.risk.min() > 0 and stream.window_risk.tolist() == stream.risk.tolist()


def test_stream_equals_the_batch_when_the_vocabulary_has_gaps():
    """A file whose vocabulary lacks some n-grams' suffixes (not what fit writes) or has
    features the stream never writes: the stream still finds exactly the batch's n-grams."""
    train = random_traces(8, 400, 12)
    model = RunGramClassifier(n_max=4, C=10.0).fit(train, ["A", "B"] * 4)
    data = {k: v for k, v in model.to_dict().items() if k not in ("format", "version", "sha256")}
    # every none 2-gram, every other log2 1-gram
    removed = {f for i, f in enumerate(data["features"])
               if (f.startswith("none|") and f.count(",") == 1)
               or (f.startswith("log2|") and "," not in f and i % 2)}
    keep = [i for i, f in enumerate(data["features"]) if f not in removed]
    # junk: texts the stream never writes, a resolution it does not use, n > n_max
    junk = ["exact|01:1", "exact|+1:1", "exact|1:1,", "none|", "none|1 ", "end|1:1:1", "log2|x",
            "cubic|1", "none|" + ",".join(["0", "1"] * 3)]
    data["features"] = [data["features"][i] for i in keep] + junk
    data["idf"] = [data["idf"][i] for i in keep] + [1.0] * len(junk)
    data["coef"] = [[row[i] for i in keep] + [5.0] * len(junk) for row in data["coef"]]
    gappy = RunGramClassifier.from_dict(RUN_GRAMS_FILE.seal(data))
    long = random_traces(1, 2000, 13)[0]
    # the trace has n-grams whose suffix is gone: a walk that stops at a gap would miss them
    beyond = [g for grams in ngram_increments(gappy.tokens(long), gappy.n_max) for g in grams
              if g in gappy.vocabulary_ and g.startswith("none|") and g.count(",") >= 2]
    assert removed and len(beyond) > 100
    assert assert_stream_equals_batch(gappy, long) > 500
