"""Tests of the cloning core: Eqs. 6 and 8, learners, iRprop−, rollouts, learner files."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.optimize import check_grad, minimize

from lfo_cloner.learners import (
    ALL_LEARNER_NAMES,
    LEARNER_CLASSES,
    LEARNER_NAMES,
    IRpropMinus,
    Learner,
    LearnerFileError,
    NotFittedError,
    RPropMLP,
    encode_features,
    load_learner,
    make_learner,
    mlp_loss_and_grads,
)
from lfo_cloner.metrics import mc_distance, predictive_accuracy, winner_distribution
from lfo_cloner.rollout import TablePolicy, rollout, stuck_agents
from lfo_recognizer.recognition import derive_seeds, training_traces
from lfo_recognizer.traces import Trace, n_states
from roomba_sim.batch import simulate_strategies
from roomba_sim.errors import LfoError
from roomba_sim.strategies import STRATEGY_NAMES
from roomba_sim.world import random_map


@pytest.fixture(scope="module")
def train():
    return training_traces(steps=600, seed=7)


# ------------------------------------------------------------------------------ Eq. 6
def test_accuracy_deterministic_model1_by_hand():
    table = np.zeros((16, 4))
    table[:, 0] = 1
    table[0], table[1], table[2] = np.eye(4)[3], np.eye(4)[3], np.eye(4)[2]
    x, y = np.array([0, 1, 0, 2]), np.array([3, 3, 1, 0])
    # predictions 3, 3, 3, 2 against 3, 3, 1, 0: two hits of four
    assert predictive_accuracy(table, x, y, 1) == 0.5
    assert predictive_accuracy(table, x, y, 1, rng=np.random.default_rng(0)) == 0.5


def test_accuracy_stochastic_expectation_and_sample():
    table = np.full((16, 4), 0.25)
    table[0] = [0, 0.5, 0, 0.5]
    table[1] = [0, 0, 0, 1]
    table[2] = [1, 0, 0, 0]
    x, y = np.array([0, 1, 0, 2]), np.array([3, 3, 1, 0])
    # P(y|q) per step: 0.5, 1, 0.5, 1 -> 3/4
    assert predictive_accuracy(table, x, y, 1) == pytest.approx(0.75)
    many = predictive_accuracy(table, np.tile(x, (4000, 1)), np.tile(y, (4000, 1)), 1,
                               rng=np.random.default_rng(1))
    assert set(np.unique(many * 4)) <= {2.0, 3.0, 4.0}      # steps 2 and 4 always hit
    assert many.mean() == pytest.approx(0.75, abs=0.01)


def test_accuracy_model2_scores_steps_from_the_second():
    table = np.zeros((256, 4))
    table[:, 0] = 1
    table[16 * 1 + 2] = np.eye(4)[1]
    x, y = np.array([1, 2, 2]), np.array([0, 1, 2])
    # states (1,2) -> 1 (hit, y=1) and (2,2) -> 0 (miss, y=2); step 1 has no state
    assert predictive_accuracy(table, x, y, 2) == 0.5


def test_accuracy_groups_and_shape_errors():
    tables = np.stack([np.eye(4)[np.zeros(16, int)], np.eye(4)[np.full(16, 3)]])
    x = np.zeros((2, 5), int)
    y = np.full((2, 5), 3)
    assert predictive_accuracy(tables, x, y, 1).tolist() == [0.0, 1.0]
    assert predictive_accuracy(tables, x, y, 1, groups=np.array([1, 1])).tolist() == [1.0, 1.0]
    with pytest.raises(LfoError):
        predictive_accuracy(np.ones((250, 4)) / 4, x, y, 2)   # 250 is no |X|² (any |X|)


# ------------------------------------------------------------------------------ Eq. 8
def test_mc_distance_model1_by_hand():
    ref_x, ref_y = np.array([0, 0, 1]), np.array([3, 3, 2])     # o' = 3, 3, 6
    x, y = np.array([0, 1, 2]), np.array([3, 2, 0])             # o  = 3, 6, 8
    expected = -(math.log(3 / 67) + math.log(2 / 67) + math.log(1 / 67)) / 3
    assert mc_distance(x, y, ref_x, ref_y, 1) == pytest.approx(expected)


def test_mc_distance_model3_by_hand():
    # T' observations (x_{t-1}, y_{t-1}, x_t, y_t) from t = 2: (5,3,1,3), (1,3,1,3); m = 2
    ref_x, ref_y = np.array([5, 1, 1]), np.array([3, 3, 3])
    x, y = np.array([5, 1, 2]), np.array([3, 3, 0])
    # T: o_2 = (5,3,1,3) seen once in T'; o_3 = (1,3,2,0) never; |Q||Y| = 4096
    expected = -(math.log(2 / 4098) + math.log(1 / 4098)) / 2
    assert mc_distance(x, y, ref_x, ref_y, 3) == pytest.approx(expected)


def test_mc_distance_vectorised_matches_single():
    rng = np.random.default_rng(3)
    x, y = rng.integers(0, 16, (7, 50)), rng.integers(0, 4, (7, 50))
    rx, ry = rng.integers(0, 16, (7, 50)), rng.integers(0, 4, (7, 50))
    for model in (1, 2, 3):
        batch = mc_distance(x, y, rx, ry, model, chunk=3)
        single = [mc_distance(x[i], y[i], rx[i], ry[i], model) for i in range(7)]
        assert np.allclose(batch, single)


def test_mc_distance_lowest_for_the_same_behaviour():
    maps = [random_map(s) for s in (11, 12, 13)]
    names = list(STRATEGY_NAMES)
    grids = [g for _ in names for g in maps]
    labels = [n for n in names for _ in maps]
    a = simulate_strategies(grids, labels, 1500, derive_seeds(1, len(grids), 9))
    b = simulate_strategies(grids, labels, 1500, derive_seeds(2, len(grids), 9))
    k = len(maps)
    for model in (1, 3):
        for s, name in enumerate(names):
            if name == "WALK":     # deterministic; its own copy is identical, trivially best
                continue
            own = s * k + np.arange(k)
            h = np.array([mc_distance(a.percepts[own], a.actions[own], b.percepts[r * k:
                          (r + 1) * k], b.actions[r * k:(r + 1) * k], model).mean()
                          for r in range(len(names))])
            assert h.argmin() == s, (model, name, h)


def test_winner_distribution_shares_ties():
    h = np.array([[1.0, 2.0, 3.0], [1.0, 1.0, 5.0], [1.0, 3.0, np.nan]])
    # map 0: three-way tie; map 1: learner 1; map 2: learner 0 (NaN never wins)
    assert winner_distribution(h).tolist() == pytest.approx([4 / 3, 4 / 3, 1 / 3])
    assert winner_distribution(h).sum() == pytest.approx(3)


# ------------------------------------------------------------------------------ learners
def test_one_registry_holds_every_learner():
    """Adding a learner touches LEARNER_CLASSES only: every Learner subclass of the module
    is registered under its name, and the name lists are derived from the registry."""
    import inspect

    import lfo_cloner.learners as module
    classes = {cls for _, cls in inspect.getmembers(module, inspect.isclass)
               if issubclass(cls, Learner) and cls is not Learner
               and cls.__module__ == module.__name__}
    assert classes == set(LEARNER_CLASSES.values())
    assert all(LEARNER_CLASSES[cls.name] is cls for cls in classes)
    assert LEARNER_NAMES == ("PFA", "DT", "PNN", "KNN", "RProp", "NB")   # the paper's order
    assert set(ALL_LEARNER_NAMES) == set(LEARNER_CLASSES)
    assert all(make_learner(name.lower()).name == name for name in ALL_LEARNER_NAMES)


@pytest.mark.parametrize("model", [1, 2, 3])
@pytest.mark.parametrize("name", ALL_LEARNER_NAMES)
def test_every_learner_gives_a_full_table(train, name, model):
    learner = make_learner(name, model).fit(train["RND_CRASH"])
    table = learner.action_table()
    assert table.shape == (n_states(model), 4)
    assert np.allclose(table.sum(axis=1), 1)
    if not learner.stochastic:
        assert set(np.unique(table)) <= {0.0, 1.0}
    rng = np.random.default_rng(0)
    assert 0 <= learner.act(5, rng) < 4


def test_pfa_unseen_state_is_uniform(train):
    table = make_learner("PFA", 3).fit(train["WALK"]).action_table()
    unseen = (make_learner("PFA", 3).fit(train["WALK"]).pfa_.state_counts_ == 0)
    assert np.allclose(table[unseen], 0.25)


def test_features_follow_table1():
    assert encode_features(np.array([[0b1010]]), 1).tolist() == [[0, 1, 0, 1]]
    assert encode_features(np.array([[1, 2, 8]]), 3).tolist() == [
        [1, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]]


def test_unknown_learner_and_unfitted():
    with pytest.raises(LfoError, match="unknown learner"):
        make_learner("SVM")
    with pytest.raises(NotFittedError):
        make_learner("DT").action_table()


def _walk_data(n_maps: int = 40):
    maps = [random_map(s) for s in range(1000, 1000 + n_maps)]
    result = simulate_strategies(maps, ["WALK"] * n_maps, 1500, list(range(n_maps)))
    return [Trace(result.percepts[i], result.actions[i]) for i in range(n_maps)]


def test_walk_cloned_by_dt_and_pfa_reproduces_walk_exactly():
    data = _walk_data() + training_traces(1500, 3, ["WALK"])["WALK"]
    new_map = random_map(424242)
    truth = simulate_strategies([new_map], ["WALK"], 1500, [5])
    dt = make_learner("DT", 1).fit(data)
    clone = rollout([new_map], dt.action_table(), 1, 1500, [5])
    assert np.array_equal(clone.actions, truth.actions)
    assert np.array_equal(clone.positions, truth.positions)
    pfa = make_learner("PFA", 1).fit(data)
    # the PFA's most probable action is WALK's in every state WALK visits
    greedy = rollout([new_map], pfa.action_table(), 1, 1500, [5], greedy=True)
    assert np.array_equal(greedy.actions, truth.actions)
    # sampling (the paper's clone) follows WALK on most steps and is exact where P ~ 1
    sampled = rollout([new_map], pfa.action_table(), 1, 1500, [5])
    assert predictive_accuracy(pfa.action_table(), truth.percepts, truth.actions, 1) > 0.9
    assert sampled.actions.shape == truth.actions.shape


@pytest.mark.parametrize("model", [2, 3])
def test_dt_predicts_walk_in_higher_models(model):
    # WALK needs no memory: with enough data a DT predicts its held-out trace (Eq. 6) almost
    # perfectly in Models 2 and 3 too. (Its rollout can still leave WALK's path: one blocked
    # move leads to states (x, [y,] x) that a never-blocked strategy never shows; see rollout.)
    data = _walk_data(60)
    truth = simulate_strategies([random_map(31337)], ["WALK"], 1500, [5])
    dt = make_learner("DT", model).fit(data)
    assert predictive_accuracy(dt.action_table(), truth.percepts[0], truth.actions[0],
                               model) > 0.99


def test_table_policy_first_step_and_stuck():
    # Model 3 table that always says UP: start cell has a wall above, so the agent is stuck
    table = np.eye(4)[np.zeros(1024, int)]
    result = rollout([random_map(1)], table, 3, 50, [0])
    assert (result.actions == 0).all() and stuck_agents(result).all()
    with pytest.raises(LfoError):
        TablePolicy(table[:1000], 2)       # 1000 states: no |X|² for any |X|
    # first step of Model 2: vote of the 16 rows (x_prev, x_1); here 10 say DOWN, 6 say RIGHT
    table = np.eye(4)[np.zeros(256, int)]
    x1 = 5
    table[np.arange(16) * 16 + x1] = np.eye(4)[[1] * 10 + [3] * 6]
    policy = TablePolicy(table, 2)
    policy.reset(1)
    assert policy.states(np.array([x1])) is None
    assert policy.act(np.array([x1]), np.array([0.99])).tolist() == [1]
    assert policy.states(np.array([4])).tolist() == [16 * x1 + 4]
    # a stochastic table samples its first action from the mean row
    stochastic = np.full((256, 4), 0.25)
    stochastic[np.arange(16) * 16 + x1] = [0.5, 0.5, 0, 0]
    policy = TablePolicy(stochastic, 2)
    policy.reset(2)
    assert policy.act(np.array([x1, x1]), np.array([0.1, 0.9])).tolist() == [0, 1]


# ------------------------------------------------------------------------------ iRprop−
def test_irprop_minus_steps_by_hand():
    # f(w) = (w - 3)^2, g = 2 (w - 3), from w = 2.95 with Δ0 = 0.1
    w = np.array([2.95])
    opt = IRpropMinus()
    trajectory = []
    for _ in range(3):
        opt.step([w], [2 * (w - 3)])
        trajectory += [float(w[0]), float(opt.deltas_[0][0])]
    # 1: g < 0, no previous sign -> w += Δ0;  2: sign flips -> Δ halves, g := 0, w stays;
    # 3: previous g is 0 -> keep Δ = 0.05, step back
    assert trajectory == pytest.approx([3.05, 0.1, 3.05, 0.05, 3.0, 0.05])
    w = np.array([0.0])
    opt = IRpropMinus()
    steps = []
    for _ in range(3):
        opt.step([w], [2 * (w - 3)])
        steps.append(float(w[0]))
    assert steps == pytest.approx([0.1, 0.22, 0.364])        # Δ grows by η⁺ = 1.2


XOR_X = np.array([[0, 0], [0, 1], [1, 0], [1, 1]], float)
XOR_Y = np.eye(2)[[0, 1, 1, 0]]


def test_rprop_learns_xor_and_matches_scipy():
    net = RPropMLP(hidden=4, epochs=300, random_state=0).fit_arrays(XOR_X, XOR_Y)
    curve = np.array(net.loss_curve_)
    assert curve[-1] < 0.01 < curve[0]
    assert (net.proba(XOR_X).argmax(axis=1) == [0, 1, 1, 0]).all()
    # gradients are right (finite differences) and the reference optimiser agrees on the minimum
    params = net.init_params(2, 2)
    shapes = [p.shape for p in params]
    sizes = np.cumsum([0] + [p.size for p in params])

    def unflat(v):
        return [v[a:b].reshape(s) for a, b, s in zip(sizes[:-1], sizes[1:], shapes)]

    def fun(v):
        return mlp_loss_and_grads(unflat(v), XOR_X, XOR_Y, np.ones(4))[0]

    def jac(v):
        return np.concatenate([g.ravel() for g in
                               mlp_loss_and_grads(unflat(v), XOR_X, XOR_Y, np.ones(4))[1]])

    v0 = np.concatenate([p.ravel() for p in params])
    assert check_grad(fun, jac, v0) < 1e-6
    reference = minimize(fun, v0, jac=jac, method="L-BFGS-B")
    assert reference.fun < 0.01
    assert abs(curve[-1] - reference.fun) < 0.01


def test_rprop_weighted_rows_equal_repeated_rows():
    X = np.array([[0, 1], [1, 0], [1, 1]], float)
    Y = np.eye(2)[[0, 1, 1]]
    weights = np.array([3, 1, 2])
    a = mlp_loss_and_grads(RPropMLP(hidden=3).init_params(2, 2), X, Y, weights)
    b = mlp_loss_and_grads(RPropMLP(hidden=3).init_params(2, 2), np.repeat(X, weights, 0),
                           np.repeat(Y, weights, 0), np.ones(6))
    assert a[0] == pytest.approx(b[0])
    assert all(np.allclose(g, h) for g, h in zip(a[1], b[1]))


# ------------------------------------------------------------------------------ files
@pytest.mark.parametrize("name", ALL_LEARNER_NAMES)
@pytest.mark.parametrize("model", [1, 3])
def test_learner_json_round_trip(train, tmp_path, name, model):
    learner = make_learner(name, model).fit(train["ZIGZAG"])
    path = learner.save(tmp_path / "learner.json")
    loaded = load_learner(path)
    assert type(loaded) is type(learner) and loaded.model == model
    assert np.array_equal(loaded.action_table(), learner.action_table())
    assert loaded.get_params() == learner.get_params()


def test_corrupt_learner_files(train, tmp_path):
    learner = make_learner("RProp", 2).fit(train["CRASH"])
    path = learner.save(tmp_path / "rprop.json")
    text = path.read_text()
    (tmp_path / "cut.json").write_text(text[: len(text) // 2])
    with pytest.raises(LearnerFileError, match="not valid JSON"):
        load_learner(tmp_path / "cut.json")
    data = json.loads(text)
    data["action_table"][0] = [1.0, 0.0, 0.0, 0.0] if data["action_table"][0][0] == 0 else \
        [0.0, 1.0, 0.0, 0.0]
    (tmp_path / "edited.json").write_text(json.dumps(data))
    with pytest.raises(LearnerFileError, match="checksum"):
        load_learner(tmp_path / "edited.json")
    with pytest.raises(LearnerFileError, match="does not exist"):
        load_learner(tmp_path / "missing.json")
    (tmp_path / "other.json").write_text(json.dumps({"format": "lfo-pfa"}))
    with pytest.raises(LearnerFileError, match="not an lfo-cloner"):
        load_learner(tmp_path / "other.json")
    # a consistent checksum over inconsistent content is still rejected
    from lfo_recognizer.model_files import digest as _digest
    data = json.loads(text)
    data["payload"]["weights"][3] = [50.0, -50.0, 0.0, 0.0]
    data["sha256"] = _digest({k: v for k, v in data.items() if k != "sha256"})
    (tmp_path / "forged.json").write_text(json.dumps(data))
    with pytest.raises(LearnerFileError, match="invalid content"):
        load_learner(tmp_path / "forged.json")
    for error in (LearnerFileError,):
        assert issubclass(error, LfoError)


# ------------------------------------------------------------------------------ experiment
def test_argmax_column_is_the_accuracy_of_the_argmax_of_the_counts():
    """Table 4's ``PFA (argmax)``: Eq. 6 of the most probable action, i.e. of argmax #(q, a)."""
    from lfo_cloner.experiment import accuracy_columns, format_tables, run_experiment
    from lfo_recognizer.pfa import PFA
    from lfo_recognizer.recognition import test_maps, test_traces

    seed, n_maps, steps = 11, 3, 200
    results = run_experiment((1, 2, 3), seed, n_maps, steps, learners=["PFA", "DT"])
    test = test_traces(test_maps(seed, n_maps), steps, seed)
    train = training_traces(steps, seed)
    for model, tables in results.items():
        for s, strategy in enumerate(STRATEGY_NAMES):
            counts = PFA(model).fit(train[strategy]).state_action_counts_
            table = np.zeros(counts.shape)
            for q, row in enumerate(counts):        # first maximum: lowest action code
                table[q, next(a for a in range(4) if row[a] == row.max())] = 1.0
            rows = slice(s * n_maps, (s + 1) * n_maps)
            expected = predictive_accuracy(table, test.percepts[rows], test.actions[rows],
                                           model).mean()
            assert tables.argmax_accuracy[s, 0] == pytest.approx(expected, abs=1e-12)
            ties = (counts == counts.max(axis=1, keepdims=True)) / (
                counts == counts.max(axis=1, keepdims=True)).sum(axis=1, keepdims=True)
            shared = predictive_accuracy(ties, test.percepts[rows], test.actions[rows],
                                         model).mean()
            assert tables.tied_accuracy[s, 0] == pytest.approx(shared, abs=1e-12)
        # a deterministic learner's argmax is itself
        assert np.array_equal(tables.argmax_accuracy[:, 1], tables.accuracy[:, 1])
        names, ours, _ = accuracy_columns(tables)
        assert names == ["PFA", "DT", "PFA (argmax)"]
        assert np.array_equal(ours[:, 2], tables.argmax_accuracy[:, 0])
    assert "PFA (argmax)" in format_tables(results)
