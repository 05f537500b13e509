"""Batch simulation: many (map, strategy, seed) agents stepped at once with numpy.

The hot loop runs once per time step over all agents together; no Python code runs per agent
and step. Agent ``i`` draws its uniforms from ``numpy.random.default_rng(seeds[i])``, so a batch
agent and a single agent with the same map, strategy and seed produce the same trace.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from roomba_sim.strategies import UNIFORM_BUCKETS, Strategy, make_strategy
from roomba_sim.world import MOVES, N_PERCEPTS, Grid, percept_map


@dataclass
class BatchResult:
    """Traces of n agents over m steps: percepts x, actions y and positions (row, col)."""

    percepts: np.ndarray   # (n, m) int64, x_1..x_m
    actions: np.ndarray    # (n, m) int64, y_1..y_m
    positions: np.ndarray  # (n, m, 2) int64, the cell where x_t was perceived


def agent_uniforms(seeds: Sequence[int], steps: int) -> np.ndarray:
    """The (n, steps) uniforms each agent uses, from ``default_rng(seed)`` per agent."""
    return np.stack([np.random.default_rng(int(s)).random(steps) for s in seeds]) if len(
        seeds) else np.zeros((0, steps))


class Policy:
    """Anything that maps (percepts, uniforms) of a batch of agents to actions."""

    def reset(self, n_agents: int) -> None: ...

    def act(self, percepts: np.ndarray, uniforms: np.ndarray) -> np.ndarray: ...


class MixedPolicy(Policy):
    """Runs a different policy on each group of agents (e.g. one group per strategy)."""

    def __init__(self, policies: Sequence[Policy], groups: np.ndarray):
        self.policies = list(policies)
        self.groups = np.asarray(groups)

    def reset(self, n_agents: int) -> None:
        self.members_ = [np.flatnonzero(self.groups == g) for g in range(len(self.policies))]
        for policy, members in zip(self.policies, self.members_):
            policy.reset(len(members))

    def act(self, percepts: np.ndarray, uniforms: np.ndarray) -> np.ndarray:
        actions = np.empty_like(percepts)
        for policy, members in zip(self.policies, self.members_):
            if len(members):
                actions[members] = policy.act(percepts[members], uniforms[members])
        return actions


def simulate(grids: Sequence[Grid], policy: Policy, steps: int, seeds: Sequence[int],
             starts: np.ndarray | None = None) -> BatchResult:
    """Run ``policy`` for ``steps`` steps on one agent per grid, all at once."""
    n = len(grids)
    # the distinct maps once each; every cell's percept, looked up by flat cell index
    # (batch_percepts' values off the border, where agents never stand: it is walled)
    distinct = {id(g): i for i, g in reversed(list(enumerate(grids)))}
    first = sorted(set(distinct.values()))
    slot = {i: k for k, i in enumerate(first)}
    which = np.array([slot[distinct[id(g)]] for g in grids], dtype=np.int64)
    height, width = grids[0].shape if n else (1, 1)
    cells = (percept_map(np.stack([grids[i].occupied for i in first])).reshape(-1) if n
             else np.zeros(1, np.int64))
    pos = (np.array([g.start for g in grids], dtype=np.int64).reshape(n, 2)
           if starts is None else np.asarray(starts, dtype=np.int64).copy())
    flat = which * (height * width) + pos[:, 0] * width + pos[:, 1]
    step = MOVES[:, 0] * width + MOVES[:, 1]
    uniforms = np.ascontiguousarray(agent_uniforms(seeds, steps).T)     # (steps, n)
    percepts = np.empty((steps, n), dtype=np.int64)
    actions = np.empty((steps, n), dtype=np.int64)
    cell_trace = np.empty((steps, n), dtype=np.int64)
    policy.reset(n)
    for t in range(steps):
        x = cells[flat]
        y = np.asarray(policy.act(x, uniforms[t]), dtype=np.int64)
        percepts[t], actions[t], cell_trace[t] = x, y, flat
        flat = flat + step[y] * (((x >> y) & 1) == 0)
    within = cell_trace.T % (height * width)
    positions = np.stack([within // width, within % width], axis=-1)
    percepts, actions = np.ascontiguousarray(percepts.T), np.ascontiguousarray(actions.T)
    return BatchResult(percepts=percepts, actions=actions, positions=positions)


@dataclass(frozen=True)
class StrategyTable:
    """A strategy as lookup tables over (internal state code, percept, uniform bucket)."""

    actions: np.ndarray      # (S, 16, B) action taken
    next_codes: np.ndarray   # (S, 16, B) internal state code afterwards
    initial_code: int


def compile_strategy(strategy: Strategy) -> StrategyTable:
    """Tabulate ``strategy.act`` on every (state, percept, uniform bucket) combination."""
    codes, percepts, buckets = np.meshgrid(np.arange(strategy.n_internal_states),
                                           np.arange(N_PERCEPTS), np.arange(UNIFORM_BUCKETS),
                                           indexing="ij")
    shape = codes.shape
    strategy.reset(1)
    initial = int(strategy.state_codes()[0])
    strategy.set_state_codes(codes.ravel())
    actions = strategy.act(percepts.ravel(), (buckets.ravel() + 0.5) / UNIFORM_BUCKETS)
    return StrategyTable(actions.reshape(shape), strategy.state_codes().reshape(shape), initial)


def simulate_strategies(grids: Sequence[Grid], strategy_names: Sequence[str], steps: int,
                        seeds: Sequence[int]) -> BatchResult:
    """One agent per (grid, strategy name, seed) triple, all strategies in one batch.

    Same traces as :func:`simulate` with a :class:`MixedPolicy` of the strategies, but each
    strategy is first compiled into tables (:func:`compile_strategy`) and the maps into percept
    maps, so a step is a handful of gathers over all agents (see ``bench/bench_experiment.py``).
    """
    n = len(grids)
    if n == 0:
        empty = np.zeros((0, steps), np.int64)
        return BatchResult(empty, empty, np.zeros((0, steps, 2), np.int64))
    names = sorted(set(strategy_names))
    tables = [compile_strategy(make_strategy(name)) for name in names]
    n_codes = max(t.actions.shape[0] for t in tables)
    block = n_codes * N_PERCEPTS * UNIFORM_BUCKETS               # table entries per strategy
    actions = np.zeros((len(names), n_codes, N_PERCEPTS, UNIFORM_BUCKETS), np.int64)
    next_codes = np.zeros_like(actions)
    for i, t in enumerate(tables):
        actions[i, : t.actions.shape[0]] = t.actions
        next_codes[i, : t.actions.shape[0]] = t.next_codes
    # flat key = strategy * block + code * 16 * B + percept * B + bucket
    key = np.arange(actions.size)
    strategy_of_key, percept_of_key = key // block, key // UNIFORM_BUCKETS % N_PERCEPTS
    action_of_key = actions.reshape(-1)
    next_base = strategy_of_key * block + next_codes.reshape(-1) * N_PERCEPTS * UNIFORM_BUCKETS
    height, width = grids[0].shape
    moves_flat = MOVES[:, 0] * width + MOVES[:, 1]
    free = ((percept_of_key >> action_of_key) & 1) == 0
    displacement = moves_flat[action_of_key] * free
    percepts_flat = percept_map(np.stack([g.occupied for g in grids])).reshape(-1)
    bucketed_percepts = percepts_flat * UNIFORM_BUCKETS
    group = np.array([names.index(s) for s in strategy_names], dtype=np.int64)
    base = group * block + np.array([tables[g].initial_code for g in group]) * (
        N_PERCEPTS * UNIFORM_BUCKETS)
    buckets = np.ascontiguousarray(
        (agent_uniforms(seeds, steps) * UNIFORM_BUCKETS).astype(np.int64).T)
    cell = np.arange(n) * height * width + np.array([g.start[0] * width + g.start[1]
                                                     for g in grids])
    cells = np.empty((steps, n), np.int64)
    acts = np.empty((steps, n), np.int64)
    k, move = np.empty(n, np.int64), np.empty(n, np.int64)
    for t in range(steps):                 # in-place gathers: no temporaries in the hot loop
        cells[t] = cell
        np.take(bucketed_percepts, cell, out=k)
        k += base
        k += buckets[t]
        np.take(action_of_key, k, out=acts[t])
        np.take(next_base, k, out=base)
        np.take(displacement, k, out=move)
        cell += move
    local = cells.T % (height * width)
    positions = np.stack([local // width, local % width], axis=-1)
    return BatchResult(percepts_flat[cells.T], np.ascontiguousarray(acts.T), positions)
