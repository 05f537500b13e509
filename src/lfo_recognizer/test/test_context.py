"""The context model: formulas by hand, batch = stream, counts add up, files, switch detection."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from lfo_recognizer import recognition
from lfo_recognizer.context import (
    DEEP_RUN_FEATURES,
    DIFF_DRIVE_FEATURES,
    EXACT_RUN_FEATURES,
    FEATURES,
    LONG_RUN_CAP,
    ContextError,
    ContextHistory,
    ContextModel,
    ContextStream,
    context_keys,
    context_risks,
    parse_context_params,
    sum_counts,
    trace_counts,
    trace_features,
)
from lfo_recognizer.context_select import fit_models
from lfo_recognizer.pfa import ModelFileError
from lfo_recognizer.recognition import training_traces
from lfo_recognizer.switching import SwitchDetector
from lfo_recognizer.traces import Trace
from roomba_sim.strategies import STRATEGY_NAMES

TRAIN = Trace(np.array([0, 0, 0, 1]), np.array([1, 1, 2, 3]))


def one_level(**params) -> ContextModel:
    return ContextModel(("x",), **{"strength": 1.0, "adapt": 0.0, "population": 0.0,
                                   **params}).fit(TRAIN)


def test_witten_bell_by_hand():
    # x=0: n(0,1)=2, n(0,2)=1 -> n=3, u=2; x=1: n(1,3)=1 -> n=1, u=1; parent uniform 1/4
    model = one_level()
    test = Trace(np.array([0, 1, 2]), np.array([1, 3, 0]))
    expected = [(2 + 2 * 0.25) / (3 + 2), (1 + 0.25) / (1 + 1), 0.25]
    np.testing.assert_allclose(np.exp(model.log_proba(test)[0]), expected, rtol=1e-12)
    assert model.risk(test) == pytest.approx(-np.mean(np.log(expected)), rel=1e-12)
    assert model.risk(test, log_base=2) == pytest.approx(model.risk(test) / math.log(2))


def test_adaptive_counts_by_hand():
    # w = 1: step 2 sees step 1's (x=0, a=3): n(0,3) = 1, n(0) = 4, u(0) = 3
    model = one_level(adapt=1.0)
    test = Trace(np.array([0, 0]), np.array([3, 3]))
    expected = [(0 + 2 * 0.25) / (3 + 2), (1 + 3 * 0.25) / (4 + 3)]
    np.testing.assert_allclose(np.exp(model.log_proba(test)[0]), expected, rtol=1e-12)


def test_population_prior_by_hand():
    # μ = 1: the parent is the population's P_1(a | x); x = 1 unseen by the behaviour
    other = Trace(np.array([1, 1]), np.array([0, 0]))
    population = [TRAIN, other]
    model = ContextModel(("x",), strength=1.0, adapt=0.0, population=1.0).fit(
        TRAIN, background=population)
    # population at x=1: n(1,3)=1, n(1,0)=2 -> n=3, u=2: P_pop(0 | 1) = (2 + 2/4) / 5
    p_pop = (2 + 2 * 0.25) / 5
    # behaviour at x=1: n(1,3)=1 -> P(0 | 1) = (0 + 1 * p_pop) / (1 + 1)
    test = Trace(np.array([1]), np.array([0]))
    assert np.exp(model.log_proba(test)[0][0]) == pytest.approx(p_pop / 2, rel=1e-12)


def test_unseen_context_costs_the_same_under_every_model():
    a = Trace(np.array([0, 0, 0]), np.array([1, 1, 1]))
    b = Trace(np.array([0, 0, 0]), np.array([2, 2, 2]))
    models = [ContextModel(("x",), population=1.0, adapt=0.0, label=n).fit(t, background=[a, b])
              for n, t in (("A", a), ("B", b))]
    risks = context_risks(models, [Trace(np.array([5, 6]), np.array([3, 0]))])
    assert risks[0, 0] == pytest.approx(risks[1, 0], rel=1e-12)


def assert_stream_keys_equal_batch(model, x, y, features) -> None:
    """ContextHistory, fed step by step, gives every step the key the batch features give."""
    keys = context_keys(features, model.contexts, model.sizes_)[0]
    history = ContextHistory(model)
    for t in range(len(y)):
        assert history.key(int(x[t])) == keys[t], t
        history.push(int(x[t]), int(y[t]))


def test_features_by_hand():
    y = np.array([3, 3, 1, 1, 3, 2])
    f = trace_features(np.zeros(6, np.int64), y, 16, 4)
    none = 4
    assert f["y1"][0].tolist() == [none, 3, 3, 1, 1, 3]
    assert f["d1"][0].tolist() == [none, none, none, 3, 3, 1]
    assert f["d2"][0].tolist() == [none, none, none, none, none, 3]
    assert f["run"][0].tolist() == [0, 1, 2, 1, 2, 1]
    assert f["parity"][0].tolist() == [2, 1, 0, 1, 0, 1]
    # recency: order by last use, never-used by code; Lehmer code of that permutation
    assert f["recency"][0, 0] == 0                           # (0, 1, 2, 3)
    assert f["recency"][0, 1] == 3 * 6                       # (3, 0, 1, 2)
    assert f["recency"][0, 3] == 1 * 6 + 2 * 2              # (1, 3, 0, 2)
    # bit lengths of the run of y_{t-1} and of the run before it
    assert f["run_log2"][0].tolist() == [0, 1, 2, 1, 2, 1]
    assert f["prev_run_log2"][0].tolist() == [0, 0, 0, 2, 2, 2]


def test_long_run_features_cap_and_stream():
    y = np.array([0] * 300 + [1] * 5 + [0] * 2 + [2])
    f = trace_features(np.zeros(len(y), np.int64), y, 16, 4)
    assert f["run_log2"][0, [1, 2, 4, 64, 128, 300]].tolist() == [1, 2, 3, 7, 8, 8]
    assert f["prev_run_log2"][0, [300, 301, 305, 306, 307]].tolist() == [0, 8, 8, 3, 3]
    x = np.zeros(len(y), np.int64)
    model = ContextModel(("run_log2", "prev_run_log2", "x"), adapt=0.5).fit(Trace(x, y))
    assert_stream_keys_equal_batch(model, x, y, f)


def test_deep_run_features_by_hand():
    # runs: 3 x2, 1 x1, 2 x3, 0 x1 (lengths 2, 1, 3, 1)
    y = np.array([3, 3, 1, 2, 2, 2, 0])
    f = trace_features(np.zeros(7, np.int64), y, 16, 4)
    none = 4
    # the action of the run before d2's: at t=5 (y1 = 2, d1 = 1, d2 = 3) there is none yet
    assert f["d2"][0].tolist() == [none, none, none, none, 3, 3, 3]
    assert f["d3"][0].tolist() == [none] * 7
    # the length of d2's run (bit length): d2 = 3 ran 2 steps -> 2
    assert f["prev2_run_log2"][0].tolist() == [0, 0, 0, 0, 2, 2, 2]
    # exact run length of y_{t-1}, capped at LONG_RUN_CAP
    assert f["run_long"][0].tolist() == [0, 1, 2, 1, 1, 2, 3]
    y = np.array([0, 1, 2, 3, 3])            # four runs: d3 appears at t=4
    f = trace_features(np.zeros(5, np.int64), y, 16, 4)
    assert f["d3"][0].tolist() == [none, none, none, none, 0]
    assert f["prev2_run_log2"][0].tolist() == [0, 0, 0, 1, 1]
    y = np.array([1] * 40 + [2])
    f = trace_features(np.zeros(41, np.int64), y, 16, 4)
    assert f["run_long"][0, [31, 32, 33, 40]].tolist() == [31, 32, 32, 32]
    assert LONG_RUN_CAP == 32 and set(DEEP_RUN_FEATURES) <= set(DIFF_DRIVE_FEATURES)
    assert not set(DEEP_RUN_FEATURES) & set(FEATURES)     # the grid's candidates unchanged


def test_deep_run_features_stream_equals_batch():
    rng = np.random.default_rng(3)
    y = np.repeat(rng.integers(0, 4, 30), rng.integers(1, 40, 30))
    x = rng.integers(0, 16, len(y))
    contexts = ("d3", "prev2_run_log2", "run_long", "x")
    model = ContextModel(contexts, adapt=0.5).fit(Trace(x, y))
    assert_stream_keys_equal_batch(model, x, y, trace_features(x, y, 16, 4))


def test_exact_run_features_by_hand():
    # runs: 3 x 2, 1 x 40, 2 x 1 (codes); at t the features describe the runs before y_{t-1}'s
    y = np.array([3, 3] + [1] * 40 + [2, 0])
    f = trace_features(np.zeros(len(y), np.int64), y, 16, 4)
    # d1's run (the 3s, 2 steps) while y1 = 1; then the 1s' run, capped at LONG_RUN_CAP
    assert f["prev_run_long"][0, [0, 2, 3, 41, 42, 43]].tolist() == [0, 0, 2, 2, 2, 32]
    # d2's run: none until y1 = 2 (then the 3s' run, 2 steps); its long_ variant only while
    # y_{t-1}'s run is at least LONG_RUN_CAP steps long (here never at the same time)
    assert f["prev2_run_long"][0, [42, 43]].tolist() == [0, 2]
    assert f["long_prev_run"][0, [33, 34, 42, 43]].tolist() == [0, 2, 2, 0]
    assert f["long_prev2_run"][0].tolist() == [0] * len(y)
    y = np.array([0] * 25 + [1] * 3 + [2] * 40)     # d2 = the 25 zeros, while the 2s run long
    f = trace_features(np.zeros(len(y), np.int64), y, 16, 4)
    assert f["long_prev2_run"][0, [59, 60]].tolist() == [0, 25]
    assert f["long_prev_run"][0, [59, 60]].tolist() == [0, 3]
    assert set(EXACT_RUN_FEATURES) <= set(DIFF_DRIVE_FEATURES)
    assert not set(EXACT_RUN_FEATURES) & set(FEATURES)     # the grid's candidates unchanged


def test_exact_run_features_stream_equals_batch():
    rng = np.random.default_rng(4)
    y = np.repeat(rng.integers(0, 4, 40), rng.integers(1, 60, 40))
    x = rng.integers(0, 16, len(y))
    for contexts in (("prev_run_long", "long_prev2_run", "x"),
                     ("long_prev_run", "prev2_run_long", "y1")):
        model = ContextModel(contexts, adapt=0.5).fit(Trace(x, y))
        assert_stream_keys_equal_batch(model, x, y, trace_features(x, y, 16, 4))


def test_parity3_by_hand_and_stream():
    # DOWN DOWN RIGHT LEFT LEFT RIGHT (codes 1 1 3 2 2 3): the third most recently used action
    # is DOWN from t = 4 on, last used at step 1, so parity3 = (t - 1) mod 2; 2 before three
    # distinct actions were used
    y = np.array([1, 1, 3, 2, 2, 3, 2])
    f = trace_features(np.zeros(len(y), np.int64), y, 16, 4)
    assert f["parity3"][0].tolist() == [2, 2, 2, 2, 1, 0, 1]
    assert trace_features(np.zeros(3, np.int64), np.array([0, 1, 0]), 2, 2)[
        "parity3"][0].tolist() == [2, 2, 2]
    x = np.zeros(len(y), np.int64)
    model = ContextModel(("recency", "parity3", "x"), adapt=0.5).fit(Trace(x, y))
    assert_stream_keys_equal_batch(model, x, y, f)


@pytest.fixture(scope="module")
def train():
    return training_traces(steps=400)


@pytest.fixture(scope="module")
def models(train):
    return fit_models(train, ("recency", "x", "parity"), strength=0.5, adapt=0.3,
                      population=0.3)


def test_per_behaviour_strengths_score_separably(train, observed):
    # fit_models' per-behaviour strengths, and step 3's shortcut: one model's log-likelihoods
    # do not depend on the other models' parameters (each has its own population chain)
    contexts = ("recency", "x", "parity")
    params = {"strength": 0.5, "adapt": 0.3, "population": 0.3}
    models = fit_models(train, contexts, {"RND_ZIGZAG": 1.0}, **params)
    assert [m.strength for m in models] == [0.5] * 5 + [1.0]
    together = context_risks(models, observed)
    alone = ContextModel(contexts, label="RND_ZIGZAG", **{**params, "strength": 1.0}).fit(
        train["RND_ZIGZAG"], background=models[0].population_counts_)
    np.testing.assert_allclose(together[5], context_risks([alone], observed)[0], atol=1e-12)
    same = fit_models(train, contexts, **params)
    np.testing.assert_allclose(together[:5], context_risks(same, observed)[:5], atol=1e-12)


@pytest.fixture(scope="module")
def observed():
    result = recognition.test_traces(recognition.test_maps(n_maps=1), steps=250)
    return [Trace(x, y) for x, y in zip(result.percepts, result.actions)]


def test_stream_equals_batch(models, observed):
    stream = ContextStream(models, window=30)
    assert stream.labels == list(STRATEGY_NAMES)
    for trace in observed[::2]:
        stream.reset()
        assert np.isinf(stream.risk).all()
        for t in range(len(trace)):
            stream.update(int(trace.percepts[t]), int(trace.actions[t]))
            n = t + 1
            if n in (1, 2, 29, 30, 31, 97, len(trace)):
                sub = Trace(trace.percepts[:n], trace.actions[:n])
                np.testing.assert_allclose(stream.risk, context_risks(models, [sub])[:, 0],
                                           rtol=0, atol=1e-9)
                rows = np.stack([r for r in context_log_proba_rows(models, sub)])
                np.testing.assert_allclose(stream.window_risk, -rows[:, -30:].mean(axis=1),
                                           rtol=0, atol=1e-9)
        assert stream.recognized() == STRATEGY_NAMES[int(np.argmin(stream.risk))]


def context_log_proba_rows(models, trace):
    from lfo_recognizer.context import context_log_proba
    return context_log_proba(models, [trace])[0]


def test_predict_proba_is_the_streams_distribution(models, observed):
    model, trace = models[2], observed[2]
    rows = model.predict_proba(Trace(trace.percepts[:60], trace.actions[:60]))[0]
    np.testing.assert_allclose(rows.sum(axis=1), 1.0, atol=1e-12)
    chosen = rows[np.arange(60), trace.actions[:60]]
    np.testing.assert_allclose(np.log(chosen), model.log_proba(
        Trace(trace.percepts[:60], trace.actions[:60]))[0], atol=1e-9)


def test_counts_add_up_exactly(train, models):
    traces = train["CRASH"]
    parts = [trace_counts(t, models[0].contexts) for t in traces]
    total = sum_counts(parts)
    direct = models[0].counts_of(traces)
    assert total.table.keys() == direct.table.keys()
    assert all(np.array_equal(total.table[k], direct.table[k]) for k in total.table)
    assert total.n_traces == len(traces) and total.n_steps == sum(len(t) for t in traces)
    population = models[2].population_counts_
    rebuilt = ContextModel.from_counts(total, population, strength=0.5, adapt=0.3,
                                       population=0.3)
    fitted = ContextModel(models[0].contexts, strength=0.5, adapt=0.3, population=0.3).fit(
        traces, background=population)
    probe = train["ZIGZAG"][:2]
    np.testing.assert_array_equal(rebuilt.risk(probe), fitted.risk(probe))


def test_save_load_round_trip(models, observed, tmp_path):
    path = models[3].save(tmp_path / "RND_CRASH.context.json")
    data = json.loads(path.read_text())
    assert data["format"] == "lfo-context" and data["version"] == 1
    assert data["n_percepts"] == 16 and data["n_actions"] == 4 and "alphabet" in data
    loaded = ContextModel.load(path)
    assert loaded.label == "RND_CRASH" and loaded.contexts == models[3].contexts
    np.testing.assert_array_equal(loaded.risk(observed), models[3].risk(observed))


@pytest.mark.parametrize("damage, message", [
    (lambda text: text[: len(text) // 2], "not valid JSON"),
    (lambda text: text.replace('"adapt":0.3', '"adapt":0.4'), "checksum"),
    (lambda text: text.replace('"lfo-context"', '"lfo-pfa"'), "not an lfo-context"),
    (lambda text: "[1, 2]", "not an lfo-context"),
])
def test_corrupt_files_give_one_line(models, tmp_path, damage, message):
    path = models[0].save(tmp_path / "m.json")
    path.write_text(damage(path.read_text()))
    with pytest.raises(ModelFileError, match=message) as info:
        ContextModel.load(path)
    assert "\n" not in str(info.value)


def test_invalid_content_is_refused(models, tmp_path):
    from lfo_recognizer.context import CONTEXT_FILE
    data = models[0].to_dict()
    data = {k: v for k, v in data.items() if k not in ("sha256", "format", "version")}
    data["counts"] = [[10 ** 9, 0, 5]]
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(CONTEXT_FILE.seal(data)))
    with pytest.raises(ModelFileError, match="invalid content"):
        ContextModel.load(path)
    with pytest.raises(ModelFileError, match="does not exist"):
        ContextModel.load(tmp_path / "missing.json")


def test_switch_detector_on_a_synthetic_stream():
    labels = ["A", "B", "C"]
    detector = SwitchDetector(labels, threshold=10.0)
    a_better = np.log([0.9, 0.5, 0.4])
    b_better = np.log([0.5, 0.9, 0.4])
    switches = []
    for t in range(400):
        s = detector.update(a_better if t < 200 else b_better)
        if s:
            switches.append(s)
    assert detector.current_label == "B"
    assert len(switches) == 1 and (switches[0].previous, switches[0].current) == ("A", "B")
    # S_B grows by log(0.9/0.5) per step from step 201: crosses 10 nats after 18 steps
    assert switches[0].step == 200 + math.ceil(10 / math.log(0.9 / 0.5) + 1e-12)
    assert switches[0].message(1.5) == "A->B at 1.5"


def test_switch_detector_no_false_alarm_on_a_steady_stream():
    rng = np.random.default_rng(0)
    detector = SwitchDetector(["A", "B"], threshold=10.0)
    alarms = [detector.update(np.log([0.8, 0.6]) + rng.normal(0, 0.05, 2)) for _ in range(2000)]
    assert not any(alarms) and detector.current_label == "A"


def test_recognize_parameters_pick_the_model_files(train, tmp_path):
    from lfo_recognizer.pfa import PFA
    from lfo_recognizer.recognition import RiskStream
    from lfo_recognizer.recognize_node import make_stream
    for name, traces in list(train.items())[:3]:
        ContextModel(label=name).fit(traces).save(tmp_path / f"{name}.context.json")
        for m in (1, 2, 3):
            PFA(model=m, label=name).fit(traces).save(tmp_path / f"{name}.model{m}.json")
    params = {"models": str(tmp_path), "method": "context", "model": 1, "score": "policy"}
    stream, text = make_stream(params, 50)
    assert isinstance(stream, ContextStream) and "3 context models" in text
    # the population prior of separately trained files is the sum of the loaded behaviours
    total = sum(m.counts_.n_steps for m in stream.models)
    assert all(m.population_counts_.n_steps == total for m in stream.models)
    stream, text = make_stream({**params, "method": "pfa", "model": 2}, 50)
    assert isinstance(stream, RiskStream) and stream.model == 2
    files = ",".join(str(tmp_path / f"{n}.model3.json") for n in list(train)[:3])
    stream, _ = make_stream({**params, "models": files}, 50)      # the files say what they are
    assert isinstance(stream, RiskStream) and stream.model == 3
    mixed = f"{tmp_path / 'WALK.model1.json'},{tmp_path / 'WALK.model3.json'}"
    with pytest.raises(ModelFileError, match="-p model:=N"):
        make_stream({**params, "models": mixed}, 50)
    with pytest.raises(ModelFileError, match="mix kinds \\(context models, PFAs"):
        make_stream({**params, "models": f"{tmp_path / 'WALK.model1.json'},"
                                         f"{tmp_path / 'WALK.context.json'}"}, 50)
    only_pfa = tmp_path / "pfa_only"
    only_pfa.mkdir()
    for p in tmp_path.glob("*.model1.json"):
        (only_pfa / p.name).write_text(p.read_text())
    warnings = []
    stream, _ = make_stream({**params, "models": str(only_pfa)}, 50, warnings.append)
    assert isinstance(stream, RiskStream) and "no *.context.json" in warnings[0]


def test_choose_samples_and_takes_the_argmax(models, observed):
    stream = ContextStream([models[2]])                    # CRASH
    trace = observed[2]
    for x, a in zip(trace.percepts[:50].tolist(), trace.actions[:50].tolist()):
        p = stream.predict_proba(x)[0]
        assert stream.choose(x) == int(np.argmax(p))
        assert 0 <= stream.choose(x, np.random.default_rng(0)) < 4
        stream.update(x, a)
    rng = np.random.default_rng(1)
    draws = [stream.choose(int(trace.percepts[50]), rng) for _ in range(2000)]
    p = stream.predict_proba(int(trace.percepts[50]))[0]
    np.testing.assert_allclose(np.bincount(draws, minlength=4) / 2000, p, atol=0.05)


def test_selection_insert_and_given_contexts(train, observed):
    # step 1 appends by default; insert=True also tries each candidate before the chosen
    # levels; contexts=... skips step 1 (steps 2-3 run on the given chain)
    from lfo_recognizer.context_select import select

    validation = {name: observed[i:i + 1] for i, name in enumerate(STRATEGY_NAMES)}
    grid = {"strength": (0.5,), "adapt": (0.3,), "population": (0.3,)}
    kwargs = {"candidates": ("x", "y1"), "max_levels": 2, "grid": grid, "tol": -1.0}
    appended = select(train, validation, **kwargs)
    first = appended.trail[0]["contexts"] if appended.trail[0]["log_loss"] <= \
        appended.trail[1]["log_loss"] else appended.trail[1]["contexts"]
    assert [r["contexts"] for r in appended.trail[2:3]] == [first + [
        ({"x", "y1"} - set(first)).pop()]]
    inserted = select(train, validation, insert=True, **kwargs)
    chains = [r["contexts"] for r in inserted.trail[2:4]]
    other = ({"x", "y1"} - set(first)).pop()
    assert chains == [[other] + first, first + [other]]
    assert set(inserted.contexts) == {"x", "y1"}
    given = select(train, validation, contexts=("y1", "x"), grid=grid)
    assert given.contexts == ("y1", "x")
    assert given.trail[0]["contexts"] == ["y1", "x"] and len(given.trail) == 2


@pytest.fixture(scope="module")
def discounted(train):
    # mixed discounts (one model undiscounted) exercise both branches of the stream
    models = fit_models(train, ("recency", "x", "parity"), strength=0.5, adapt=0.3,
                        population=0.3, discount=0.5)
    models[1].discount = 0.0
    return models


def test_discount_stream_equals_batch(discounted, observed):
    stream = ContextStream(discounted, window=30)
    for trace in observed[1::3]:
        stream.reset()
        for t in range(len(trace)):
            stream.update(int(trace.percepts[t]), int(trace.actions[t]))
            n = t + 1
            if n in (1, 2, 31, 97, len(trace)):
                sub = Trace(trace.percepts[:n], trace.actions[:n])
                np.testing.assert_allclose(stream.risk, context_risks(discounted, [sub])[:, 0],
                                           rtol=0, atol=1e-9)


def test_discount_rows_sum_to_one_and_change_the_model(discounted, models, observed):
    trace = Trace(observed[2].percepts[:80], observed[2].actions[:80])
    rows = discounted[2].predict_proba(trace)[0]
    np.testing.assert_allclose(rows.sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.log(rows[np.arange(80), trace.actions]),
                               discounted[2].log_proba(trace)[0], atol=1e-9)
    assert not np.allclose(discounted[2].log_proba(trace)[0], models[2].log_proba(trace)[0])
    # discount 0 is the undiscounted model exactly (and the same file, version 1)
    plain = ContextModel(models[2].contexts, 0.5, 0.3, 0.3, label=models[2].label,
                         discount=0.0).fit([trace], background=models[2].population_counts_)
    same = ContextModel(models[2].contexts, 0.5, 0.3, 0.3, label=models[2].label).fit(
        [trace], background=models[2].population_counts_)
    assert plain.to_dict() == same.to_dict() and plain.to_dict()["version"] == 1
    assert np.array_equal(plain.log_proba(observed[3])[0], same.log_proba(observed[3])[0])


def test_discount_by_hand():
    # one level, context seen with action 0 twice and action 1 once (no population, no
    # adaptation): P(0) = (2 - d + (b u + d u) / A) / (n + b u), u = 2, n = 3, A = 2
    x = np.zeros(4, np.int64)
    y = np.array([0, 0, 1, 0])
    train = Trace(x[:3], y[:3], 1, 2)
    d, b = 0.5, 1.0
    model = ContextModel(("x",), strength=b, adapt=0.0, population=0.0,
                         discount=d).fit([train])
    expected = (2 - d + (b * 2 + d * 2) / 2) / (3 + b * 2)
    assert model.log_proba(Trace(x[:1], y[:1], 1, 2))[0][0] == pytest.approx(np.log(expected))


def test_discount_file_round_trip_and_version(discounted, models, tmp_path):
    path = discounted[2].save(tmp_path / "d.json")
    data = json.loads(path.read_text())
    assert data["version"] == 2 and data["discount"] == 0.5
    loaded = ContextModel.load(path)
    assert loaded.discount == 0.5
    assert models[2].to_dict()["version"] == 1 and "discount" not in models[2].to_dict()
    assert ContextModel.load(models[2].save(tmp_path / "p.json")).discount == 0.0
    for bad in (-0.1, 1.5):
        with pytest.raises(ContextError, match="discount"):
            ContextModel(("x",), discount=bad).fit([Trace(np.zeros(3, np.int64),
                                                          np.zeros(3, np.int64), 1, 2)])
    assert parse_context_params("discount=0.25") == {"discount": 0.25}
    with pytest.raises(ContextError, match="discount"):
        parse_context_params("discount=2")
