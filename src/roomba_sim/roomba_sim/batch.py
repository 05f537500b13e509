"""Batch simulation: many (map, strategy, seed) agents stepped at once with numpy.

The hot loop runs once per time step over all agents together; no Python code runs per agent
and step. Agent ``i`` draws its uniforms from ``numpy.random.default_rng(seeds[i])``, so a batch
agent and a single agent with the same map, strategy and seed produce the same trace.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from roomba_sim.strategies import Strategy, make_strategy
from roomba_sim.world import MOVES, Grid, batch_percepts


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
    occupied = np.stack([g.occupied for g in grids]) if n else np.zeros((0, 1, 1), bool)
    pos = (np.array([g.start for g in grids], dtype=np.int64).reshape(n, 2)
           if starts is None else np.asarray(starts, dtype=np.int64).copy())
    uniforms = agent_uniforms(seeds, steps)
    percepts = np.empty((n, steps), dtype=np.int64)
    actions = np.empty((n, steps), dtype=np.int64)
    positions = np.empty((n, steps, 2), dtype=np.int64)
    policy.reset(n)
    for t in range(steps):
        x = batch_percepts(occupied, pos[:, 0], pos[:, 1])
        y = np.asarray(policy.act(x, uniforms[:, t]), dtype=np.int64)
        percepts[:, t], actions[:, t], positions[:, t] = x, y, pos
        moving = ((x >> y) & 1) == 0
        pos = pos + MOVES[y] * moving[:, None]
    return BatchResult(percepts=percepts, actions=actions, positions=positions)


def simulate_strategies(grids: Sequence[Grid], strategy_names: Sequence[str], steps: int,
                        seeds: Sequence[int]) -> BatchResult:
    """One agent per (grid, strategy name, seed) triple, all strategies in one batch."""
    names = sorted(set(strategy_names))
    policies: list[Strategy] = [make_strategy(name) for name in names]
    groups = np.array([names.index(s) for s in strategy_names], dtype=np.int64)
    return simulate(grids, MixedPolicy(policies, groups), steps, seeds)
