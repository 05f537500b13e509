"""The batched simulator: agent i of a batch is the same agent simulated alone."""

from __future__ import annotations

import numpy as np
import pytest

from roomba_sim.batch import agent_uniforms, simulate, simulate_strategies
from roomba_sim.strategies import STRATEGY_NAMES, make_strategy
from roomba_sim.world import MOVES, random_map, training_maps

STEPS = 400


def reference(grid, name, steps, seed):
    """Straightforward per-step loop with Grid.percept/Grid.step, one agent."""
    strategy = make_strategy(name)
    strategy.reset(1)
    uniforms = np.random.default_rng(seed).random(steps)
    r, c = grid.start
    xs, ys, pos = [], [], []
    for t in range(steps):
        x = grid.percept(r, c)
        y = int(strategy.act(np.array([x]), uniforms[t:t + 1])[0])
        xs.append(x)
        ys.append(y)
        pos.append((r, c))
        r, c = grid.step(r, c, y)
    return np.array(xs), np.array(ys), np.array(pos)


@pytest.fixture(scope="module")
def mixed_batch():
    maps = training_maps() + [random_map(s) for s in range(3)]
    grids = [g for g in maps for _ in STRATEGY_NAMES]
    names = [n for _ in maps for n in STRATEGY_NAMES]
    seeds = list(range(1000, 1000 + len(grids)))
    return grids, names, seeds, simulate_strategies(grids, names, STEPS, seeds)


def test_batch_shapes(mixed_batch):
    grids, _, _, result = mixed_batch
    n = len(grids)
    assert result.percepts.shape == (n, STEPS) and result.actions.shape == (n, STEPS)
    assert result.positions.shape == (n, STEPS, 2)
    assert result.percepts.min() >= 0 and result.percepts.max() < 16
    assert result.actions.min() >= 0 and result.actions.max() < 4


def test_batch_agent_equals_agent_alone(mixed_batch):
    grids, names, seeds, result = mixed_batch
    for i in range(0, len(grids), 5):
        alone = simulate([grids[i]], make_strategy(names[i]), STEPS, [seeds[i]])
        np.testing.assert_array_equal(result.actions[i], alone.actions[0], err_msg=names[i])
        np.testing.assert_array_equal(result.percepts[i], alone.percepts[0])
        np.testing.assert_array_equal(result.positions[i], alone.positions[0])


def test_batch_agent_equals_reference_loop(mixed_batch):
    grids, names, seeds, result = mixed_batch
    for i in range(len(grids)):
        x, y, pos = reference(grids[i], names[i], STEPS, seeds[i])
        np.testing.assert_array_equal(result.percepts[i], x, err_msg=f"agent {i} {names[i]}")
        np.testing.assert_array_equal(result.actions[i], y, err_msg=f"agent {i} {names[i]}")
        np.testing.assert_array_equal(result.positions[i], pos)


def test_trajectory_independent_of_batch_composition(mixed_batch):
    grids, names, seeds, result = mixed_batch
    # a different batch: reversed order and only every other agent
    keep = list(range(len(grids)))[::-2]
    other = simulate_strategies([grids[i] for i in keep], [names[i] for i in keep], STEPS,
                                [seeds[i] for i in keep])
    np.testing.assert_array_equal(other.actions, result.actions[keep])
    np.testing.assert_array_equal(other.positions, result.positions[keep])


def test_positions_follow_the_actions(mixed_batch):
    grids, _, _, result = mixed_batch
    occ = np.stack([g.occupied for g in grids])
    idx = np.arange(len(grids))[:, None]
    pos = result.positions
    assert not occ[idx, pos[..., 0], pos[..., 1]].any()          # always on a free cell
    assert (pos[:, 0] == np.array([g.start for g in grids])).all()
    moved = pos[:, 1:] - pos[:, :-1]
    free = ((result.percepts[:, :-1] >> result.actions[:, :-1]) & 1) == 0
    expected = MOVES[result.actions[:, :-1]] * free[..., None]
    np.testing.assert_array_equal(moved, expected)


def test_agent_uniforms_come_from_each_seed():
    u = agent_uniforms([3, 4], 10)
    np.testing.assert_array_equal(u[0], np.random.default_rng(3).random(10))
    np.testing.assert_array_equal(u[1], np.random.default_rng(4).random(10))
    assert agent_uniforms([], 5).shape == (0, 5)


def test_custom_starts():
    grid = training_maps()[0]
    result = simulate([grid], make_strategy("CRASH"), 5, [0], starts=np.array([[10, 10]]))
    assert result.positions[0, 0].tolist() == [10, 10]
    assert result.positions[0, 4].tolist() == [10, 14]               # CRASH goes RIGHT
