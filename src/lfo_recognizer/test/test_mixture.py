"""The chain mixture: the Bayesian average by hand, batch = stream, files, train and recognize."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from test_switching import live_switches, synthetic_switch  # shared with the node's tests

from lfo_recognizer import recognition
from lfo_recognizer.context import (
    ContextModel,
    context_log_proba,
    context_risks,
    load_context_model,
    load_context_models,
    open_stream,
)
from lfo_recognizer.context_select import fit_mixtures
from lfo_recognizer.distributed import MixtureFamily
from lfo_recognizer.mixture import (
    DEFAULT_CHAINS,
    ChainMixture,
    MixtureStream,
    parse_chains,
)
from lfo_recognizer.pfa import ModelFileError
from lfo_recognizer.recognition import training_traces
from lfo_recognizer.traces import Trace
from roomba_sim.errors import LfoError
from roomba_sim.strategies import STRATEGY_NAMES

TRAIN = Trace(np.array([0, 0, 0, 1, 1]), np.array([1, 1, 2, 3, 3]))
PARAMS = {"strength": 1.0, "adapt": 0.0, "population": 0.0}
CHAINS = (("x",), ("y1",))


def test_bayesian_average_by_hand():
    # two one-level components, no adaptation, no population: P_c(y_t | c) by Witten-Bell
    mixture = ChainMixture(CHAINS, **PARAMS).fit(TRAIN)
    test = Trace(np.array([0, 1, 0]), np.array([1, 3, 2]))
    x_model = ContextModel(("x",), **PARAMS).fit(TRAIN)
    y_model = ContextModel(("y1",), **PARAMS).fit(TRAIN)
    # x: x=0 saw 1,1,2 (n 3, u 2), x=1 saw 3,3 (n 2, u 1); parent uniform 1/4
    by_x = [(2 + 2 / 4) / 5, (2 + 1 / 4) / 3, (1 + 2 / 4) / 5]
    np.testing.assert_allclose(np.exp(x_model.log_proba(test)[0]), by_x, rtol=1e-12)
    by_y = np.exp(y_model.log_proba(test)[0])
    # the mixture's log-likelihood of the trace is log of the mean of the components'
    total = math.log((np.prod(by_x) + np.prod(by_y)) / 2)
    rows = mixture.log_proba(test)[0]
    assert rows.sum() == pytest.approx(total, rel=1e-12)
    # its first step is the plain average, later steps weigh by the posterior so far
    assert rows[0] == pytest.approx(math.log((by_x[0] + by_y[0]) / 2), rel=1e-12)
    w_x = by_x[0] / (by_x[0] + by_y[0])
    assert rows[1] == pytest.approx(math.log(w_x * by_x[1] + (1 - w_x) * by_y[1]), rel=1e-12)
    assert mixture.risk(test) == pytest.approx(-total / 3, rel=1e-12)
    # one trace as an (x, y) pair is a float too, and score is minus the mean risk, as for
    # ContextModel and the PFA
    pair_risk = mixture.risk((test.percepts, test.actions))
    assert isinstance(pair_risk, float) and pair_risk == pytest.approx(-total / 3, rel=1e-12)
    longer = Trace(np.concatenate([test.percepts] * 2), np.concatenate([test.actions] * 2))
    assert mixture.score([test, longer]) == pytest.approx(
        -float(np.mean(mixture.risk([test, longer]))), rel=1e-12)


def test_one_chain_is_the_context_model():
    mixture = ChainMixture([("recency", "x")], strength=0.5, adapt=0.3,
                           population=0.3).fit(TRAIN)
    single = ContextModel(("recency", "x"), strength=0.5, adapt=0.3, population=0.3).fit(TRAIN)
    test = Trace(np.array([0, 1, 1, 0, 0]), np.array([1, 3, 0, 2, 1]))
    np.testing.assert_allclose(mixture.log_proba(test)[0], single.log_proba(test)[0],
                               rtol=0, atol=1e-12)


@pytest.fixture(scope="module")
def train():
    return training_traces(steps=400)


@pytest.fixture(scope="module")
def mixtures(train):
    return fit_mixtures(train, DEFAULT_CHAINS[:4], {"RND_ZIGZAG": 1.0}, strength=0.5,
                        adapt=0.3, population=0.3)


@pytest.fixture(scope="module")
def observed():
    result = recognition.test_traces(recognition.test_maps(n_maps=1), steps=250)
    return [Trace(x, y) for x, y in zip(result.percepts, result.actions)]


@pytest.mark.parametrize("adaptive", [True, False])
def test_stream_equals_batch(mixtures, observed, adaptive):
    stream = open_stream(mixtures, window=30)
    assert isinstance(stream, MixtureStream) and stream.labels == list(STRATEGY_NAMES)
    for trace in observed[::2]:
        batch = context_log_proba(mixtures, [trace], adaptive)[0]
        stream.reset()
        rows = []
        for x, y in zip(trace.percepts.tolist(), trace.actions.tolist()):
            stream.update(x, y)
            rows.append(stream.last_log_proba if adaptive else stream.last_fixed_log_proba)
        np.testing.assert_allclose(np.array(rows).T, batch, rtol=0, atol=1e-9)
        if adaptive:
            np.testing.assert_allclose(stream.risk, context_risks(mixtures, [trace])[:, 0],
                                       rtol=0, atol=1e-9)
            np.testing.assert_allclose(stream.window_risk, -batch[:, -30:].mean(axis=1),
                                       rtol=0, atol=1e-9)
            assert stream.recognized() == STRATEGY_NAMES[int(np.argmin(stream.risk))]


def test_predict_proba_is_the_streams_distribution(mixtures, observed):
    model, trace = mixtures[4], observed[4]
    part = Trace(trace.percepts[:80], trace.actions[:80])
    rows = model.predict_proba(part)[0]
    np.testing.assert_allclose(rows.sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.log(rows[np.arange(80), part.actions]),
                               model.log_proba(part)[0], atol=1e-9)


def test_save_load_round_trip_and_population(mixtures, observed, tmp_path):
    paths = [m.save(tmp_path / f"{m.label}.context.json") for m in mixtures]
    data = json.loads(paths[0].read_text())
    assert data["format"] == "lfo-context" and data["version"] == 3
    assert [c["contexts"] for c in data["components"]] == [list(c) for c in DEFAULT_CHAINS[:4]]
    assert isinstance(load_context_model(paths[0]), ChainMixture)
    loaded = load_context_models(paths)
    # the population of each chain is rebuilt from the six behaviours, as fitted
    np.testing.assert_allclose(context_risks(loaded, observed),
                               context_risks(mixtures, observed), rtol=0, atol=1e-12)
    assert [m.strength for m in loaded] == [0.5] * 5 + [1.0]


@pytest.mark.parametrize("damage, message", [
    (lambda d: {**d, "sha256": "0" * 64}, "checksum"),
    (lambda d: {**d, "version": 9}, "version 9"),
    (lambda d: {k: v for k, v in d.items() if k != "components"}, "checksum"),
])
def test_corrupt_files_give_one_line(mixtures, tmp_path, damage, message):
    path = mixtures[0].save(tmp_path / "m.json")
    path.write_text(json.dumps(damage(json.loads(path.read_text()))))
    with pytest.raises(ModelFileError, match=message) as info:
        load_context_model(path)
    assert "\n" not in str(info.value)


def test_invalid_mixtures_are_refused(mixtures, tmp_path):
    from lfo_recognizer.mixture import MIXTURE_FILE
    data = json.loads(mixtures[0].save(tmp_path / "a.json").read_text())
    other = json.loads(mixtures[1].save(tmp_path / "b.json").read_text())
    mixed = {k: v for k, v in data.items() if k not in ("format", "version", "sha256")}
    mixed["components"] = [data["components"][0], other["components"][1]]   # two labels
    (tmp_path / "c.json").write_text(json.dumps(MIXTURE_FILE.seal(mixed)))
    with pytest.raises(ModelFileError, match="components differ"):
        load_context_model(tmp_path / "c.json")
    empty = {**mixed, "components": []}
    (tmp_path / "d.json").write_text(json.dumps(MIXTURE_FILE.seal(empty)))
    with pytest.raises(ModelFileError, match="no components"):
        load_context_model(tmp_path / "d.json")
    # a single-chain reader refuses a mixture file by its version, in one line
    with pytest.raises(ModelFileError, match="version 3"):
        ContextModel.load(tmp_path / "a.json")


def test_single_chain_and_mixture_are_not_mixed(mixtures, train, tmp_path):
    single = ContextModel(("x",), label="WALK").fit(train["WALK"])
    paths = [single.save(tmp_path / "WALK.context.json"),
             mixtures[1].save(tmp_path / "RND_WALK.context.json")]
    with pytest.raises(ModelFileError):
        load_context_models(paths)
    with pytest.raises(ModelFileError, match="different chains"):
        other = ChainMixture(DEFAULT_CHAINS[:2], label="X").fit(train["WALK"])
        MixtureStream([mixtures[0], other])


def test_mixture_family_counts_add_up(train, mixtures):
    family = MixtureFamily("CRASH", "grid", DEFAULT_CHAINS[:4], strength=0.5, adapt=0.3,
                           population=0.3)
    traces = train["CRASH"]
    total = family.count(traces[0])
    for trace in traces[1:]:
        total = total + family.count(trace)
    model = family.build(total, len(traces))
    direct = ChainMixture(DEFAULT_CHAINS[:4], label="CRASH", strength=0.5, adapt=0.3,
                          population=0.3).fit(traces)
    probe = train["ZIGZAG"][:2]
    np.testing.assert_array_equal(model.risk(probe), direct.risk(probe))
    assert model.alphabet_["name"] == "grid"


def test_parse_chains():
    assert parse_chains("recency,x,parity; y1,x") == (("recency", "x", "parity"), ("y1", "x"))
    with pytest.raises(LfoError):
        parse_chains(" ; ")
    with pytest.raises(LfoError, match="unknown context feature 'bogus'"):
        parse_chains("x;bogus")


def test_counts_pickle_compactly_and_add_in_place(train):
    import pickle

    from lfo_recognizer.context import trace_counts
    traces = train["ZIGZAG"]
    parts = [trace_counts(t, ("recency", "x", "parity")) for t in traces]
    total = parts[0] + parts[1]
    running = pickle.loads(pickle.dumps(parts[0]))
    running += parts[1]
    assert running.table.keys() == total.table.keys() and running.n_traces == 2
    assert all(np.array_equal(running.table[k], total.table[k]) for k in total.table)
    before = {k: v.copy() for k, v in parts[1].table.items()}
    running += parts[1]                          # the added table is not changed
    assert all(np.array_equal(parts[1].table[k], v) for k, v in before.items())
    back = pickle.loads(pickle.dumps(total))
    assert back.spec == total.spec and back.n_traces == total.n_traces
    assert all(np.array_equal(back.table[k], total.table[k]) for k in total.table)


def test_switch_detection_with_mixtures_live_equals_batch(mixtures):
    """A synthetic switch (strategy 0's run, then strategy 4's) under chain mixtures: the
    node's path (MixtureStream's fixed evidence, StreamNamer over mixtures) gives the batch
    detector's switches (context_log_proba(..., adaptive=False), TraceNamer)."""
    from lfo_recognizer.switching import StreamNamer, SwitchDetector, TraceNamer
    trace = synthetic_switch()
    x, y = trace.percepts, trace.actions
    labels = [m.label for m in mixtures]
    fixed = context_log_proba(mixtures, [trace], adaptive=False)[0]
    batch = SwitchDetector(labels, 5.0, namer=TraceNamer(mixtures, trace), settle=200)
    expected = [s for s in (batch.update(fixed[:, t]) for t in range(len(trace))) if s]
    # the change is found after it happens, as a zigzag (these small models, fitted on
    # 400-step traces, need not tell the twins apart in 300 steps)
    assert expected and expected[0].step > 300
    assert expected[-1].current in (labels[4], labels[5])
    stream = open_stream(mixtures)
    live = SwitchDetector(labels, 5.0, namer=StreamNamer(mixtures, shared=stream), settle=200)
    assert live_switches(stream, live, x, y) == expected
