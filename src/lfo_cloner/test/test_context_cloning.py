"""The context model as a cloning learner (CTX): Eq. 6 by hand, vectorised predictions equal to
the stream's, the rollout policy equal to ContextStream.choose, and its rows in the experiment."""

from __future__ import annotations

import numpy as np
import pytest

from lfo_cloner.context_learner import ContextCloner, ContextPolicy, context_predict_proba
from lfo_cloner.experiment import run_experiment, tables_to_json
from lfo_recognizer.context import DEFAULT_CONTEXTS, ContextStream
from lfo_recognizer.recognition import test_maps as random_maps
from lfo_recognizer.recognition import training_traces
from lfo_recognizer.traces import Trace
from roomba_sim.batch import simulate
from roomba_sim.errors import LfoError


@pytest.fixture(scope="module")
def train():
    return training_traces(steps=400, seed=7)


def test_accuracy_by_hand_on_a_tiny_trace():
    # one context (x), no adaptation, no population: P(a|x) = (n(x,a) + β u(x)/4)/(n(x) + β u(x))
    learner = ContextCloner(contexts=("x",), strength=0.5, adapt=0.0, population=0.0)
    learner.fit([Trace([0, 0, 1, 0], [1, 1, 2, 3])])
    # x=0: n = 3 (a1: 2, a3: 1), u = 2 -> P(1) = 2.25/4, P(3) = 1.25/4, P(0) = P(2) = 0.25/4
    # x=1: n = 1 (a2), u = 1 -> P(2) = 1.125/1.5, the others 0.125/1.5
    proba = learner.predict_proba([Trace([0, 1, 0], [3, 2, 1])])[0]
    assert proba == pytest.approx(np.array([[0.0625, 0.5625, 0.0625, 0.3125],
                                            [0.125 / 1.5, 0.125 / 1.5, 0.75, 0.125 / 1.5],
                                            [0.0625, 0.5625, 0.0625, 0.3125]]), abs=1e-12)
    x, y = np.array([[0, 1, 0]]), np.array([[3, 2, 1]])
    assert learner.accuracy(x, y, 1)[0] == pytest.approx((0.3125 + 0.75 + 0.5625) / 3)
    assert learner.accuracy(x, y, 1, greedy=True)[0] == pytest.approx(2 / 3)   # 1, 2, 1
    assert learner.accuracy(x, y, 2)[0] == pytest.approx((0.75 + 0.5625) / 2)  # steps 2..3
    assert learner.accuracy(x, y, 3, greedy=True)[0] == 1.0
    sampled = learner.accuracy(np.tile(x, (4000, 1)), np.tile(y, (4000, 1)), 1,
                               rng=np.random.default_rng(0))
    assert sampled.mean() == pytest.approx((0.3125 + 0.75 + 0.5625) / 3, abs=0.01)


@pytest.mark.parametrize("strategy", ["WALK", "RND_CRASH", "ZIGZAG"])
def test_vectorised_predictions_equal_the_stream(train, strategy):
    """Default hyper-parameters (adaptive counts, population prior): the batch rows equal
    ContextModel.predict_proba, which steps a ContextStream, on other behaviours' traces too."""
    learner = ContextCloner().fit(train[strategy])
    traces = train["RND_WALK"][:2] + train[strategy][:2]
    for ours, stream in zip(learner.predict_proba(traces),
                            learner.model_.predict_proba(traces), strict=True):
        assert np.abs(ours - stream).max() < 1e-12
    x = np.stack([t.percepts for t in traces])
    y = np.stack([t.actions for t in traces])
    stream_rows = learner.model_.predict_proba(traces)
    for model in (1, 2):
        off = model - 1
        hits = [np.mean(np.argmax(p[off:], axis=1) == t.actions[off:])
                for p, t in zip(stream_rows, traces)]
        assert learner.accuracy(x, y, model, greedy=True) == pytest.approx(hits, abs=1e-12)
    assert len(context_predict_proba(learner.model_, (x, y))) == len(traces)


@pytest.mark.parametrize("greedy", [False, True])
@pytest.mark.parametrize("strategy", ["WALK", "RND_ZIGZAG"])
def test_rollout_policy_reproduces_context_stream_choose(train, strategy, greedy):
    learner = ContextCloner().fit(train[strategy])
    grid = random_maps(3, 1)[0]
    seed = 1234
    result = simulate([grid], learner.policy(greedy), 400, [seed])
    stream = ContextStream([learner.model_])
    rng = None if greedy else np.random.default_rng(seed)     # the agent's own uniforms
    for x, action in zip(result.percepts[0].tolist(), result.actions[0].tolist()):
        chosen = stream.choose(x, rng)
        assert chosen == action
        stream.update(x, chosen)


@pytest.mark.parametrize("greedy", [False, True])
def test_discounted_model_batch_rollout_and_stream_agree(train, greedy):
    """ContextModel.discount > 0: the vectorised rows and the rollout policy equal the stream."""
    learner = ContextCloner(discount=0.5).fit(train["RND_CRASH"])
    assert learner.model_.discount == 0.5
    traces = train["RND_WALK"][:1] + train["RND_CRASH"][:1]
    for ours, stream in zip(learner.predict_proba(traces),
                            learner.model_.predict_proba(traces), strict=True):
        assert np.abs(ours - stream).max() < 1e-12
    plain = ContextCloner().fit(train["RND_CRASH"])
    assert np.abs(plain.predict_proba(traces)[0] - learner.predict_proba(traces)[0]).max() > 1e-6
    grid = random_maps(3, 1)[0]
    result = simulate([grid], learner.policy(greedy), 300, [99])
    stream = ContextStream([learner.model_])
    rng = None if greedy else np.random.default_rng(99)
    for x, action in zip(result.percepts[0].tolist(), result.actions[0].tolist()):
        chosen = stream.choose(x, rng)
        assert chosen == action
        stream.update(x, chosen)


def test_policy_keys_equal_the_stream_history_for_every_feature():
    """Every feature the recognizer knows (grid and diff-drive candidates) gives the rollout
    policy the context keys ContextHistory gives the stream, agent by agent."""
    from lfo_recognizer.context import ALL_FEATURES, ContextHistory
    rng = np.random.default_rng(5)
    n_agents, steps = 3, 400
    y = [np.repeat(rng.integers(0, 4, 60), rng.integers(1, 45, 60))[:steps]
         for _ in range(n_agents)]
    x = [rng.integers(0, 16, steps) for _ in range(n_agents)]
    for start in range(0, len(ALL_FEATURES), 3):                 # key sizes stay small
        contexts = tuple(ALL_FEATURES[start:start + 3])
        model = ContextCloner(contexts=contexts).fit([Trace(x[0], y[0])]).model_
        policy = ContextPolicy([model])
        policy.reset(n_agents)
        histories = [ContextHistory(model) for _ in range(n_agents)]
        for t in range(steps):
            percepts = np.array([x[i][t] for i in range(n_agents)])
            actions = np.array([y[i][t] for i in range(n_agents)])
            expected = [h.key(int(p)) for h, p in zip(histories, percepts)]
            assert policy.keys(percepts).tolist() == expected, (contexts, t)
            policy.update(percepts, actions, [policy.keys(percepts) // d
                                              for d in policy.divisors])
            for h, p, a in zip(histories, percepts, actions):
                h.push(int(p), int(a))


def test_agent_counts_sparse_equals_dense():
    from lfo_cloner.context_learner import AgentCounts
    rng = np.random.default_rng(2)
    dense, sparse = AgentCounts(5, 40, 3), AgentCounts(5, 40, 3, dense_limit=0)
    assert dense.dense is not None and sparse.dense is None
    agents = np.arange(5)
    for _ in range(300):                   # rows grow past the first allocation (64)
        c, a = rng.integers(0, 40, 5), rng.integers(0, 3, 5)
        assert np.array_equal(dense.get(agents, c), sparse.get(agents, c))
        dense.add(agents, c, a)
        sparse.add(agents, c, a)
    assert np.array_equal(dense.dense.sum(axis=(0, 1)), sparse.rows.sum(axis=0))


def test_policy_agents_keep_their_own_state(train):
    """Two agents of one batch act as each would alone (no shared history or counts)."""
    learners = [ContextCloner().fit(train[s]) for s in ("RND_WALK", "ZIGZAG")]
    grids = random_maps(5, 2)
    both = simulate(grids, ContextPolicy([c.model_ for c in learners], np.array([0, 1])), 200,
                    [11, 12])
    for i, learner in enumerate(learners):
        alone = simulate(grids[i:i + 1], learner.policy(), 200, [11 + i])
        assert np.array_equal(alone.actions[0], both.actions[i])
    with pytest.raises(LfoError):
        simulate(grids, ContextPolicy([learners[0].model_], np.array([0])), 5, [1, 2])


def test_experiment_has_the_context_rows_and_leaves_the_others_alone():
    kwargs = dict(models=(1, 2), seed=5, n_maps=3, steps=80, obstacles=60)
    with_ctx = run_experiment(learners=["PFA", "DT", "CTX"], **kwargs)
    without = run_experiment(learners=["PFA", "DT"], **kwargs)
    for model in (1, 2):
        a, b = with_ctx[model], without[model]
        assert a.learners == b.learners == ["PFA", "DT"]
        for field in ("accuracy", "expected_accuracy", "argmax_accuracy", "distance",
                      "winners", "stuck"):
            assert np.array_equal(getattr(a, field), getattr(b, field)), field
        assert b.context is None
    data = tables_to_json(with_ctx, {})
    for model in ("1", "2"):
        ctx = data["models"][model]["context"]
        assert ctx["columns"] == ["CTX", "CTX (argmax)"]
        for key in ("accuracy", "argmax_accuracy", "expected_accuracy", "mc_distance",
                    "mc_distance_argmax", "winners_vs_learners", "stuck_clones"):
            assert len(ctx[key]) == 6, key
        assert all(0 <= v <= 1 for v in ctx["argmax_accuracy"])
        assert all(0 <= v <= 3 for v in ctx["winners_vs_learners"])
    assert data["models"]["1"]["context"]["params"]["contexts"] == list(DEFAULT_CONTEXTS)


def test_clone_policy_file_can_be_a_context_model(train, tmp_path):
    """The clone node's load_policy takes an lfo-context file and acts as the CTX clone."""
    from lfo_cloner.policies import load_policy

    learner = ContextCloner().fit(train["CRASH"])
    learner.model_.label = "CRASH"
    path = learner.model_.save(tmp_path / "CRASH.context.json")
    loaded = load_policy(path)
    assert loaded.name == "CTX CRASH" and loaded.memory == "context model"
    assert loaded.sizes == (16, 4) and loaded.table is None
    grid = random_maps(9, 1)
    for greedy in (False, True):
        ours = simulate(grid, learner.policy(greedy), 150, [5])
        theirs = simulate(grid, loaded.policy(greedy), 150, [5])
        assert np.array_equal(ours.actions, theirs.actions)


def test_experiment_needs_a_table_learner_beside_ctx():
    with pytest.raises(LfoError, match="at least one"):
        run_experiment(models=(1,), n_maps=1, steps=20, learners=["ctx"])


def test_rollout_settings_are_chosen_by_validation_h(train):
    """The candidates (adapt as for recognition or 0; contexts as selected or x first), the
    choice = the lowest mean validation H, and the batched evaluation of candidates sharing
    contexts equals evaluating one candidate alone."""
    from lfo_cloner.experiment import (
        grid_validation,
        rollout_candidates,
        select_rollout_settings,
    )
    from lfo_cloner.metrics import mc_distance
    from roomba_sim.strategies import STRATEGY_NAMES

    base = {"contexts": ["recency", "x", "parity"], "strength": 0.5, "adapt": 0.3,
            "population": 0.3, "run_cap": 8}
    candidates = rollout_candidates(base)
    assert [(c["contexts"], c["adapt"]) for c in candidates] == [
        (["recency", "x", "parity"], 0.3), (["recency", "x", "parity"], 0.0),
        (["x", "recency", "parity"], 0.3), (["x", "recency", "parity"], 0.0)]
    assert rollout_candidates({**base, "contexts": ["x", "y1"], "adapt": 0.0}) == [
        {**base, "contexts": ["x", "y1"], "adapt": 0.0}]
    reference, rollout, record = grid_validation(7, 200, n_maps=2)
    assert record["map_stream"] != 0          # not the test maps' stream
    chosen, trail = select_rollout_settings(train, base, rollout, reference, 2, (1, 3))
    assert len(trail) == 4 and chosen == min(trail, key=lambda t: t["mean_h"])["settings"]
    alone = [ContextCloner(("x", "recency", "parity"), adapt=0.0).fit(train[s]).model_
             for s in STRATEGY_NAMES]
    h = np.mean([mc_distance(r.percepts, r.actions, reference.percepts, reference.actions, m)
                 .mean() for r in (rollout(alone, False), rollout(alone, True))
                 for m in (1, 3)])
    assert trail[3]["mean_h"] == pytest.approx(h, abs=1e-12)


@pytest.mark.parametrize("greedy", [False, True])
def test_mixture_policy_reproduces_mixture_stream_choose(train, greedy, tmp_path):
    """A chain mixture file (what train writes for the grid) clones by MixturePolicy: each
    agent's components weighted by their posterior over its own rollout, as MixtureStream."""
    from lfo_cloner.context_learner import MixturePolicy
    from lfo_cloner.policies import load_policy
    from lfo_recognizer.mixture import DEFAULT_CHAINS, ChainMixture, MixtureStream
    mixture = ChainMixture(DEFAULT_CHAINS[:4], label="RND_CRASH").fit(train["RND_CRASH"])
    loaded = load_policy(mixture.save(tmp_path / "RND_CRASH.context.json"))
    policy = loaded.policy(greedy)
    assert isinstance(policy, MixturePolicy) and loaded.memory == "context model"
    grid = random_maps(3, 1)[0]
    seed = 4321
    result = simulate([grid], policy, 400, [seed])
    stream = MixtureStream([mixture])
    rng = None if greedy else np.random.default_rng(seed)
    for x, action in zip(result.percepts[0].tolist(), result.actions[0].tolist()):
        chosen = stream.choose(x, rng)
        assert chosen == action
        stream.update(x, chosen)
