"""PFA counts, Laplace estimates and risks (paper §2.3–2.4) checked against hand computations,
plus model-file round trips and corruption handling."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from lfo_recognizer.pfa import PFA, ModelFileError, load_models
from lfo_recognizer.recognition import training_traces
from lfo_recognizer.traces import Trace, concatenate

# The hand-worked trace, m = 6 steps (t = 1..6):
#   t : 1  2  3  4  5  6
#   x : 0  1  0  0  1  2
#   y : 3  0  3  3  1  2
X = [0, 1, 0, 0, 1, 2]
Y = [3, 0, 3, 3, 1, 2]
TRACE = Trace(np.array(X), np.array(Y))


def _close(a, b):
    assert a == pytest.approx(b, rel=1e-12, abs=1e-15)


# ------------------------------------------------------------------------------- Model 1
def test_model1_counts_and_estimates_by_hand():
    pfa = PFA(model=1).fit(TRACE)
    # q_t = x_t: states 0,1,0,0,1,2  ->  #0 = 3, #1 = 2, #2 = 1, N = 6, |Q| = 16.
    expected_q = np.zeros(16, int)
    expected_q[[0, 1, 2]] = [3, 2, 1]
    np.testing.assert_array_equal(pfa.state_counts_, expected_q)
    # #(q, a): (0,3) at t=1,3,4; (1,0) at t=2; (1,1) at t=5; (2,2) at t=6.
    expected_qa = np.zeros((16, 4), int)
    expected_qa[0, 3], expected_qa[1, 0], expected_qa[1, 1], expected_qa[2, 2] = 3, 1, 1, 1
    np.testing.assert_array_equal(pfa.state_action_counts_, expected_qa)
    # #(q, a, q') for t = 1..5: (0,3,1) (1,0,0) (0,3,0) (0,3,1) (1,1,2).
    expected_qaq = np.zeros((16, 4, 16), int)
    expected_qaq[0, 3, 1] = 2
    expected_qaq[0, 3, 0] = 1
    expected_qaq[1, 0, 0] = 1
    expected_qaq[1, 1, 2] = 1
    np.testing.assert_array_equal(pfa.transition_counts_, expected_qaq)

    iota = np.exp(pfa.initial_log_prob_)
    # ι(q) = (#q + 1) / (6 + 16)
    _close(iota[0], 4 / 22)
    _close(iota[1], 3 / 22)
    _close(iota[2], 2 / 22)
    _close(iota[7], 1 / 22)
    phi = np.exp(pfa.transition_log_prob_)
    # φ(q, a, q') = (#(q,a,q') + 1) / (#q + 16*4)
    _close(phi[0, 3, 1], 3 / 67)
    _close(phi[0, 3, 0], 2 / 67)
    _close(phi[1, 0, 0], 2 / 66)
    _close(phi[1, 1, 2], 2 / 66)
    _close(phi[2, 2, 5], 1 / 65)
    _close(phi[9, 0, 9], 1 / 64)
    # P(a | q) = (#(q,a) + 16) / (#q + 64)
    p = pfa.predict_proba([0, 1, 2, 9])
    np.testing.assert_allclose(p[0], [16 / 67, 16 / 67, 16 / 67, 19 / 67], rtol=1e-12)
    np.testing.assert_allclose(p[1], [17 / 66, 17 / 66, 16 / 66, 16 / 66], rtol=1e-12)
    np.testing.assert_allclose(p[2], [16 / 65, 16 / 65, 17 / 65, 16 / 65], rtol=1e-12)
    np.testing.assert_allclose(p[3], [0.25] * 4, rtol=1e-12)


def test_model1_risk_by_hand():
    pfa = PFA(model=1).fit(TRACE)
    # R(T) = -(1/6) [log ι(0) + log φ(0,3,1) + log φ(1,0,0) + log φ(0,3,0) + log φ(0,3,1)
    #                + log φ(1,1,2)]
    log_p = (math.log(4 / 22) + math.log(3 / 67) + math.log(2 / 66) + math.log(2 / 67)
             + math.log(3 / 67) + math.log(2 / 66))
    _close(pfa.risk(TRACE), -log_p / 6)
    # An unseen trace x = 0 1 5, y = 3 2 0:  ι(0) φ(0,3,1) φ(1,2,5)
    other = Trace(np.array([0, 1, 5]), np.array([3, 2, 0]))
    _close(pfa.risk(other), -(math.log(4 / 22) + math.log(3 / 67) + math.log(1 / 66)) / 3)
    # policy score: -(1/3) [log P(3|0) + log P(2|1) + log P(0|5)]
    _close(pfa.risk(other, score="policy"),
           -(math.log(19 / 67) + math.log(16 / 66) + math.log(16 / 64)) / 3)


# ------------------------------------------------------------------------------- Model 2
def test_model2_counts_estimates_and_risk_by_hand():
    pfa = PFA(model=2).fit(TRACE)
    # q_t = (x_{t-1}, x_t) -> 16 x_{t-1} + x_t for t = 2..6:
    #   (0,1)=1, (1,0)=16, (0,0)=0, (0,1)=1, (1,2)=18;  N = 5, |Q| = 256.
    expected_q = np.zeros(256, int)
    expected_q[[1, 16, 0, 18]] = [2, 1, 1, 1]
    np.testing.assert_array_equal(pfa.state_counts_, expected_q)
    # #(q, a) with a = y_t, t = 2..6: (1,0) (16,3) (0,3) (1,1) (18,2)
    expected_qa = np.zeros((256, 4), int)
    for q, a in [(1, 0), (16, 3), (0, 3), (1, 1), (18, 2)]:
        expected_qa[q, a] = 1
    np.testing.assert_array_equal(pfa.state_action_counts_, expected_qa)
    # #(q, a, q') for t = 2..5, stored by the next percept x_{t+1}:
    #   (1,0,x=0) (16,3,x=0) (0,3,x=1) (1,1,x=2)
    expected_qax = np.zeros((256, 4, 16), int)
    for q, a, x in [(1, 0, 0), (16, 3, 0), (0, 3, 1), (1, 1, 2)]:
        expected_qax[q, a, x] = 1
    np.testing.assert_array_equal(pfa.transition_counts_, expected_qax)

    iota = np.exp(pfa.initial_log_prob_)        # (#q + 1) / (5 + 256)
    _close(iota[1], 3 / 261)
    _close(iota[16], 2 / 261)
    _close(iota[200], 1 / 261)
    phi = np.exp(pfa.transition_log_prob_)      # (#(q,a,q') + 1) / (#q + 1024)
    _close(phi[1, 0, 0], 2 / 1026)
    _close(phi[1, 0, 1], 1 / 1026)
    _close(phi[16, 3, 0], 2 / 1025)
    # P(a | q) = (#(q,a) + 256) / (#q + 1024)
    np.testing.assert_allclose(pfa.predict_proba([1])[0],
                               [257 / 1026, 257 / 1026, 256 / 1026, 256 / 1026], rtol=1e-12)
    np.testing.assert_allclose(pfa.predict_proba([16])[0],
                               [256 / 1025, 256 / 1025, 256 / 1025, 257 / 1025], rtol=1e-12)

    # R = -(1/m) log[ι(q_2) φ(q_2,y_2,q_3) ... φ(q_5,y_5,q_6)], m = 6 observations
    log_p = (math.log(3 / 261) + math.log(2 / 1026) + math.log(2 / 1025) + math.log(2 / 1025)
             + math.log(2 / 1026))
    _close(pfa.risk(TRACE), -log_p / 6)
    # policy: -(1/5) Σ_{t=2..6} log P(y_t | q_t)
    policy = (2 * math.log(257 / 1026) + 3 * math.log(257 / 1025))
    _close(pfa.risk(TRACE, score="policy"), -policy / 5)


# ------------------------------------------------------------------------------- Model 3
def test_model3_counts_estimates_and_risk_by_hand():
    pfa = PFA(model=3).fit(TRACE)
    # q_t = (x_{t-1}, y_{t-1}, x_t) -> (4 x_{t-1} + y_{t-1}) 16 + x_t, t = 2..6:
    #   (0,3,1)=49, (1,0,0)=64, (0,3,0)=48, (0,3,1)=49, (1,1,2)=82;  N = 5, |Q| = 1024.
    expected_q = np.zeros(1024, int)
    expected_q[[49, 64, 48, 82]] = [2, 1, 1, 1]
    np.testing.assert_array_equal(pfa.state_counts_, expected_q)
    expected_qa = np.zeros((1024, 4), int)
    for q, a in [(49, 0), (64, 3), (48, 3), (49, 1), (82, 2)]:
        expected_qa[q, a] = 1
    np.testing.assert_array_equal(pfa.state_action_counts_, expected_qa)
    expected_qax = np.zeros((1024, 4, 16), int)
    for q, a, x in [(49, 0, 0), (64, 3, 0), (48, 3, 1), (49, 1, 2)]:
        expected_qax[q, a, x] = 1
    np.testing.assert_array_equal(pfa.transition_counts_, expected_qax)

    iota = np.exp(pfa.initial_log_prob_)        # (#q + 1) / (5 + 1024)
    _close(iota[49], 3 / 1029)
    _close(iota[82], 2 / 1029)
    _close(iota[0], 1 / 1029)
    phi = np.exp(pfa.transition_log_prob_)      # (#(q,a,q') + 1) / (#q + 4096)
    _close(phi[49, 0, 0], 2 / 4098)
    _close(phi[64, 3, 0], 2 / 4097)
    _close(phi[82, 2, 3], 1 / 4097)
    # P(a | q) = (#(q,a) + 1024) / (#q + 4096)
    np.testing.assert_allclose(pfa.predict_proba([49])[0],
                               [1025 / 4098, 1025 / 4098, 1024 / 4098, 1024 / 4098],
                               rtol=1e-12)
    np.testing.assert_allclose(pfa.predict_proba([3])[0], [0.25] * 4, rtol=1e-12)

    log_p = (math.log(3 / 1029) + math.log(2 / 4098) + math.log(2 / 4097) + math.log(2 / 4097)
             + math.log(2 / 4098))
    _close(pfa.risk(TRACE), -log_p / 6)
    policy = (2 * math.log(1025 / 4098) + 3 * math.log(1025 / 4097))
    _close(pfa.risk(TRACE, score="policy"), -policy / 5)


# ---------------------------------------------------------------- trace boundaries
A = Trace(np.array([0, 1]), np.array([3, 3]))
B = Trace(np.array([2, 3]), np.array([0, 0]))


@pytest.mark.parametrize("model", [1, 2, 3])
def test_separate_traces_have_no_transition_across_the_boundary(model):
    separate = PFA(model=model).fit([A, B])
    merged = PFA(model=model, concatenate=True).fit([A, B])
    # the boundary step: last step of A (x=1, y=3) followed by the first percept of B (x=2)
    boundary_q = {1: 1, 2: 0 * 16 + 1, 3: (0 * 4 + 3) * 16 + 1}[model]
    assert separate.transition_counts_[boundary_q, 3, 2] == 0
    assert merged.transition_counts_[boundary_q, 3, 2] == 1
    # Model 1: each trace has one transition inside it; merged has 3.
    # Models 2/3: each 2-step trace has one state and no transition; merged has 3 states.
    assert separate.transition_counts_.sum() == {1: 2, 2: 0, 3: 0}[model]
    assert merged.transition_counts_.sum() == {1: 3, 2: 2, 3: 2}[model]
    assert separate.state_counts_.sum() == {1: 4, 2: 2, 3: 2}[model]
    assert merged.state_counts_.sum() == {1: 4, 2: 3, 3: 3}[model]
    # concatenate=True is the same as fitting the concatenated trace
    np.testing.assert_array_equal(merged.transition_counts_,
                                  PFA(model=model).fit(concatenate([A, B])).transition_counts_)


# ------------------------------------------------------------------ estimator API
@pytest.fixture(scope="module")
def train():
    return training_traces(steps=1500)


@pytest.mark.parametrize("model", [1, 2, 3])
def test_predict_proba_rows_sum_to_one(model, train):
    pfa = PFA(model=model).fit(train["CRASH"])
    p = pfa.predict_proba(np.arange(pfa.n_states_))
    assert p.shape == (pfa.n_states_, 4)
    np.testing.assert_allclose(p.sum(axis=1), 1.0, rtol=1e-12)
    assert (p > 0).all()


@pytest.mark.parametrize("model", [1, 2, 3])
def test_sample_is_valid_and_reproducible(model, train):
    pfa = PFA(model=model).fit(train["ZIGZAG"])
    a = pfa.sample(200, np.random.default_rng(7))
    b = pfa.sample(200, np.random.default_rng(7))
    c = pfa.sample(200, np.random.default_rng(8))
    assert isinstance(a, Trace) and len(a) == 200
    assert a.percepts.min() >= 0 and a.percepts.max() < 16
    assert a.actions.min() >= 0 and a.actions.max() < 4
    np.testing.assert_array_equal(a.percepts, b.percepts)
    np.testing.assert_array_equal(a.actions, b.actions)
    assert not (np.array_equal(a.percepts, c.percepts) and np.array_equal(a.actions, c.actions))
    # a sample of the automaton fits it better than a uniformly random trace
    rng = np.random.default_rng(0)
    noise = Trace(rng.integers(0, 16, 200), rng.integers(0, 4, 200))
    assert pfa.risk(a) < pfa.risk(noise)


def test_sample_follows_the_learned_policy():
    # A deterministic behaviour: always RIGHT in percept 0, so samples mostly go RIGHT.
    pfa = PFA(model=1).fit(Trace(np.zeros(5000, int), np.full(5000, 3)))
    s = pfa.sample(2000, np.random.default_rng(1))
    at_zero = s.actions[s.percepts == 0]
    assert at_zero.size > 100
    # P(RIGHT | 0) = (5000 + 16) / (5000 + 64) ≈ 0.9905
    assert np.mean(at_zero == 3) > 0.97


def test_score_is_minus_mean_risk(train):
    pfa = PFA(model=2).fit(train["WALK"])
    tests = train["RND_WALK"][:3]
    risks = pfa.risk(tests)
    assert risks.shape == (3,)
    assert pfa.score(tests) == pytest.approx(-float(np.mean(risks)), rel=1e-12)
    # sanity: every risk equals the single-trace risk
    for t, r in zip(tests, risks):
        assert pfa.risk(t) == pytest.approx(r, rel=1e-12)


@pytest.mark.parametrize("model", [1, 2, 3])
def test_risk_of_batched_2d_arrays_equals_per_trace_risk(model, train):
    pfa = PFA(model=model).fit(train["CRASH"])
    traces = train["RND_CRASH"]
    x = np.stack([t.percepts for t in traces])
    y = np.stack([t.actions for t in traces])
    for score in ("joint", "policy"):
        np.testing.assert_allclose(pfa.risk((x, y), score=score),
                                   [pfa.risk(t, score=score) for t in traces], rtol=1e-12)


def test_unknown_score_is_rejected():
    from roomba_sim.errors import LfoError
    with pytest.raises(LfoError, match="unknown score"):
        PFA(model=1).fit(TRACE).risk(TRACE, score="bogus")


# ---------------------------------------------------------------------- model files
@pytest.mark.parametrize("model", [1, 2, 3])
def test_save_load_round_trip_gives_identical_risks(model, train, tmp_path):
    pfa = PFA(model=model, label="RND_ZIGZAG").fit(train["RND_ZIGZAG"])
    path = pfa.save(tmp_path / f"m{model}.json")
    back = PFA.load(path)
    assert back.model == model and back.label == "RND_ZIGZAG"
    tests = [t for name in ("WALK", "ZIGZAG", "RND_ZIGZAG") for t in train[name]]
    np.testing.assert_array_equal(back.risk(tests), pfa.risk(tests))
    np.testing.assert_array_equal(back.risk(tests, score="policy"),
                                  pfa.risk(tests, score="policy"))
    np.testing.assert_array_equal(back.transition_counts_, pfa.transition_counts_)


def test_model3_file_from_9000_steps_is_small(train, tmp_path):
    traces = train["RND_WALK"]
    assert sum(len(t) for t in traces) == 9000
    path = PFA(model=3, label="RND_WALK").fit(traces).save(tmp_path / "m3.json")
    assert path.stat().st_size < 500_000


@pytest.fixture
def model_file(tmp_path):
    pfa = PFA(model=2, label="T").fit(TRACE)
    return pfa.save(tmp_path / "model.json")


def _rewrite(path, edit):
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))


def test_truncated_file_is_rejected(model_file):
    text = model_file.read_text()
    model_file.write_text(text[: len(text) // 2])
    with pytest.raises(ModelFileError, match="not valid JSON"):
        PFA.load(model_file)


def test_flipped_count_fails_the_checksum(model_file):
    def flip(data):
        data["transition_counts"][0][1] += 1
    _rewrite(model_file, flip)
    with pytest.raises(ModelFileError, match="checksum"):
        PFA.load(model_file)


def test_wrong_version_is_rejected(model_file):
    _rewrite(model_file, lambda d: d.update(version=99))
    with pytest.raises(ModelFileError, match="version 99"):
        PFA.load(model_file)


def test_wrong_format_is_rejected(model_file):
    _rewrite(model_file, lambda d: d.update(format="something-else"))
    with pytest.raises(ModelFileError, match="not an lfo-pfa model file"):
        PFA.load(model_file)
    model_file.write_text("[1, 2, 3]")
    with pytest.raises(ModelFileError, match="not an lfo-pfa model file"):
        PFA.load(model_file)


def test_not_json_is_rejected(tmp_path):
    path = tmp_path / "x.json"
    path.write_text("this is not json at all\n")
    with pytest.raises(ModelFileError, match="not valid JSON"):
        PFA.load(path)
    path.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ModelFileError):
        PFA.load(path)


def test_missing_file_is_rejected(tmp_path):
    with pytest.raises(ModelFileError, match="does not exist"):
        PFA.load(tmp_path / "nope.json")


def test_consistent_checksum_but_bad_counts_is_rejected(model_file):
    # a hand-edited file whose checksum was recomputed must still be checked for consistency
    from lfo_recognizer.model_files import digest as _digest

    def edit(data):
        data["state_counts"][0][1] += 5
        data.pop("sha256")
        data["sha256"] = _digest(data)
    _rewrite(model_file, edit)
    with pytest.raises(ModelFileError, match="inconsistent"):
        PFA.load(model_file)


def test_load_models_rejects_mixed_memory_models(tmp_path):
    p1 = PFA(model=1, label="a").fit(TRACE).save(tmp_path / "a.json")
    p2 = PFA(model=2, label="b").fit(TRACE).save(tmp_path / "b.json")
    p1b = PFA(model=1, label="c").fit(A).save(tmp_path / "c.json")
    with pytest.raises(ModelFileError, match="mix memory models"):
        load_models([p1, p2])
    loaded = load_models([p1, p1b], model=1)
    assert [p.label for p in loaded] == ["a", "c"]
    with pytest.raises(ModelFileError, match="not 2"):
        load_models([p1, p1b], model=2)
    with pytest.raises(ModelFileError, match="no model files"):
        load_models([])
