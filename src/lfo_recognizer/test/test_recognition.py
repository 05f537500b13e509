"""RiskStream against PFA.risk, and the §3.4 recognition experiment (determinism, JSON, CLI)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lfo_recognizer import experiment, recognition
from lfo_recognizer.cli import run_tool
from lfo_recognizer.pfa import PFA
from lfo_recognizer.recognition import RiskStream, recognition_tables, training_traces
from lfo_recognizer.traces import Trace
from roomba_sim.errors import LfoError
from roomba_sim.strategies import STRATEGY_NAMES

WINDOW = 40


@pytest.fixture(scope="module")
def train():
    return training_traces(steps=600)


@pytest.fixture(scope="module")
def observed():
    """A few test traces (one per strategy) on random maps."""
    result = recognition.test_traces(recognition.test_maps(n_maps=1), steps=150)
    return [Trace(result.percepts[i], result.actions[i]) for i in range(len(STRATEGY_NAMES))]


def _pfas(train, model):
    return [PFA(model=model, label=name).fit(train[name]) for name in STRATEGY_NAMES]


def _sub(trace, start, stop):
    return Trace(trace.percepts[start:stop], trace.actions[start:stop])


@pytest.mark.parametrize("score", ["joint", "policy"])
@pytest.mark.parametrize("model", [1, 2, 3])
def test_stream_risk_equals_pfa_risk(model, score, train, observed):
    pfas = _pfas(train, model)
    stream = RiskStream(pfas, window=WINDOW, score=score)
    assert stream.labels == list(STRATEGY_NAMES)
    for trace in observed[::2]:
        stream.reset()
        m = len(trace)
        for t in range(m):
            stream.update(int(trace.percepts[t]), int(trace.actions[t]))
            n = t + 1                           # observations so far
            if n <= (0 if model == 1 else 1):
                assert np.isinf(stream.risk).all()
                continue
            if n in (2, 3, WINDOW - 1, WINDOW, WINDOW + 1, WINDOW + 2, 97, m):
                expected = [p.risk(_sub(trace, 0, n), score=score) for p in pfas]
                np.testing.assert_allclose(stream.risk, expected, rtol=1e-10)
                lo = max(0, n - WINDOW)
                expected_w = [p.risk(_sub(trace, lo, n), score=score) for p in pfas]
                np.testing.assert_allclose(stream.window_risk, expected_w, rtol=1e-9,
                                           err_msg=f"window risk after {n} observations")
        assert stream.steps == m
        assert stream.recognized() == STRATEGY_NAMES[int(np.argmin(stream.risk))]
        assert stream.recognized(windowed=True) == \
            STRATEGY_NAMES[int(np.argmin(stream.window_risk))]


@pytest.mark.parametrize("model", [1, 2, 3])
def test_reset_separates_traces(model, train, observed):
    pfas = _pfas(train, model)
    first, second = observed[0], observed[3]
    stream = RiskStream(pfas, window=WINDOW)
    for x, y in zip(first.percepts, first.actions):
        stream.update(int(x), int(y))
    stream.reset()
    assert stream.steps == 0 and np.isinf(stream.risk).all()
    for x, y in zip(second.percepts, second.actions):
        stream.update(int(x), int(y))
    np.testing.assert_allclose(stream.risk, [p.risk(second) for p in pfas], rtol=1e-10)
    np.testing.assert_allclose(stream.window_risk,
                               [p.risk(_sub(second, len(second) - WINDOW, None)) for p in pfas],
                               rtol=1e-9)
    # without reset the two traces are joined by a transition and the risk differs
    joined = RiskStream(pfas, window=WINDOW)
    for trace in (first, second):
        for x, y in zip(trace.percepts, trace.actions):
            joined.update(int(x), int(y))
    both = Trace(np.concatenate([first.percepts, second.percepts]),
                 np.concatenate([first.actions, second.actions]))
    np.testing.assert_allclose(joined.risk, [p.risk(both) for p in pfas], rtol=1e-10)


def test_stream_rejects_unknown_score(train):
    with pytest.raises(LfoError, match="unknown score"):
        RiskStream(_pfas(train, 1), score="nope")


def test_recognition_tables_shapes_and_confusion_columns(train):
    maps = recognition.test_maps(n_maps=4)
    test = recognition.test_traces(maps, steps=300)
    tables = recognition_tables(_pfas(train, 2), test, n_maps=4)
    assert tables.model == 2
    assert tables.mean_risk.shape == (6, 6) and tables.confusion.shape == (6, 6)
    assert tables.risks.shape == (6, 6, 4)
    np.testing.assert_allclose(tables.confusion.sum(axis=0), 1.0)
    np.testing.assert_allclose(tables.mean_risk, tables.risks.mean(axis=2))
    # RND_WALK is recognised on every map (it is in the paper too)
    assert tables.confusion[STRATEGY_NAMES.index("RND_WALK"),
                            STRATEGY_NAMES.index("RND_WALK")] == 1.0


# ------------------------------------------------------------------- experiment
def test_run_experiment_is_deterministic():
    a = experiment.run_experiment(models=(1, 3), n_maps=5, steps=300)
    b = experiment.run_experiment(models=(1, 3), n_maps=5, steps=300)
    assert set(a) == {1, 3}
    for m in a:
        np.testing.assert_array_equal(a[m].mean_risk, b[m].mean_risk)
        np.testing.assert_array_equal(a[m].confusion, b[m].confusion)
    c = experiment.run_experiment(models=(1,), n_maps=5, steps=300, seed=1)
    assert not np.array_equal(a[1].mean_risk, c[1].mean_risk)


def test_experiment_cli_json_has_the_tables(tmp_path, capsys):
    out1, out2 = tmp_path / "a.json", tmp_path / "b.json"
    for out in (out1, out2):
        code = run_tool(experiment.main, ["--maps", "5", "--steps", "200", "--quiet",
                                          "--json", str(out)])
        assert code == 0
    printed = capsys.readouterr().out
    assert "Table 2, Model 1" in printed and "Table 3, Model 3" in printed
    data = json.loads(out1.read_text())
    assert data == json.loads(out2.read_text())     # same numbers twice
    assert data["strategies"] == list(STRATEGY_NAMES)
    assert data["config"]["maps"] == 5 and data["config"]["steps"] == 200
    assert set(data["models"]) == {"1", "2", "3"}
    for table in data["models"].values():
        for key in ("mean_risk", "confusion", "paper_mean_risk", "paper_confusion",
                    "policy_mean_risk", "policy_confusion"):
            assert np.shape(table[key]) == (6, 6), key
        np.testing.assert_allclose(np.sum(table["confusion"], axis=0), 1.0, atol=1e-5)
    methods = {m["method"]: m for m in data["methods"]}
    assert {"pfa-model1-joint", "pfa-model3-policy", "context"} <= set(methods)
    for m in methods.values():
        assert m["labels"] == list(STRATEGY_NAMES) and np.shape(m["confusion"]) == (6, 6)
        np.testing.assert_allclose(m["diagonal"], np.diag(m["confusion"]))
    validation = data["config"]["validation"]
    assert validation["disjoint_from_test_maps"] and validation["map_seeds"]
    assert data["context"]["selection"]["contexts"]
    assert isinstance(data["context"]["selection"]["strengths"], dict)
    assert validation["refine_maps"] >= len(validation["map_seeds"])
    assert validation["refine_map_seeds"][:len(validation["map_seeds"])] == \
        validation["map_seeds"]
    assert "Table 3, context model" in printed


def test_experiment_cli_bad_input_is_one_line_error(capsys):
    assert run_tool(experiment.main, ["--maps", "0", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--maps must be at least 1" in err


def test_experiment_help():
    src = Path(__file__).resolve().parents[2]
    env_path = f"{src / 'roomba_sim'}:{src / 'lfo_recognizer'}"
    proc = subprocess.run([sys.executable, "-m", "lfo_recognizer.experiment", "--help"],
                          capture_output=True, text=True, timeout=60,
                          env={"PYTHONPATH": env_path, "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stderr
    assert "--maps" in proc.stdout and "--json" in proc.stdout and "--models" in proc.stdout
    with pytest.raises(SystemExit) as exc:
        experiment.main(["--help"])
    assert exc.value.code == 0
