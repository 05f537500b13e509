"""Batch simulation of the continuous world: many (world, strategy, seed) robots at once.

The continuous analogue of :mod:`roomba_sim.batch`: one :class:`~roomba_sim.diff_drive.BatchEngine`
steps every robot; each strategy acts on its group of robots; robot ``i`` draws its uniforms
from ``numpy.random.default_rng(seeds[i])``, one per step, as the ``strategy`` node does, so a
batch robot and the node driving IR-SIM with the same world and seed make the same run.
Scans are too big to keep (360 floats a step), so ``observe(ranges, v, w)`` turns each step
into symbols (an observation alphabet) on the fly and only those are kept.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from roomba_sim.batch import agent_uniforms
from roomba_sim.diff_drive import RANGE_MAX, BatchEngine, World
from roomba_sim.diff_strategies import make_strategy

Observe = Callable[[np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclass
class ContinuousResult:
    """n robots over m steps: symbols, commands, poses (before each step) and collisions."""

    percepts: np.ndarray    # (n, m) int64
    actions: np.ndarray     # (n, m) int64
    commands: np.ndarray    # (n, m, 2) float32, (v, ω)
    poses: np.ndarray       # (n, m, 3) float32, (x, y, θ) where x_t was sensed
    collisions: np.ndarray  # (n,) int64


def simulate_continuous(worlds: Sequence[World], strategy_names: Sequence[str], steps: int,
                        seeds: Sequence[int], observe: Observe,
                        sense_range: float = RANGE_MAX, progress=None) -> ContinuousResult:
    """Robot i runs ``strategy_names[i]`` in ``worlds[i]`` for ``steps`` steps;
    ``progress`` (e.g. a tqdm bar) gets ``update(1)`` after every step."""
    n = len(worlds)
    engine = BatchEngine(list(worlds), sense_range=sense_range)
    names = sorted(set(strategy_names))
    groups = [np.flatnonzero(np.array(strategy_names) == name) for name in names]
    strategies = [make_strategy(name) for name in names]
    for strategy, members in zip(strategies, groups):
        strategy.reset(len(members))
    uniforms = agent_uniforms(seeds, steps)
    percepts = np.empty((n, steps), np.int64)
    actions = np.empty((n, steps), np.int64)
    commands = np.empty((n, steps, 2), np.float32)
    poses = np.empty((n, steps, 3), np.float32)
    v, w = np.zeros(n), np.zeros(n)
    for t in range(steps):
        ranges = engine.ranges()
        for strategy, members in zip(strategies, groups):
            v[members], w[members] = strategy.act(ranges[members], uniforms[members, t])
        percepts[:, t], actions[:, t] = observe(ranges, v, w)
        commands[:, t, 0], commands[:, t, 1] = v, w
        poses[:, t] = engine.pose
        engine.step(v, w)
        if progress is not None:
            progress.update(1)
    return ContinuousResult(percepts, actions, commands, poses, engine.collisions.copy())
