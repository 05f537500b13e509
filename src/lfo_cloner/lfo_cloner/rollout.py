"""Vectorised rollouts of cloned behaviours (paper §3.5.2): many (learner, strategy, map)
agents stepped together by :func:`roomba_sim.batch.simulate`.

Each agent i acts from the action table of its learner (``tables[groups[i]]``, shape (|Q|, 4)):
it keeps its memory state q (the previous percept and action), and samples its action from
the table row of q with its own uniform u_t (from ``default_rng(seed_i)``, as every simulated
agent): a = #{k : u_t ≥ Σ_{j≤k} P(j|q)}, a cumulative-probability look-up, so a one-hot row
gives its action whatever u is. The map decides the next percept; a blocked move stays in
place (:func:`roomba_sim.batch.simulate`). No Python runs per agent and step.

First step of Models 2 and 3. There is no x_0 (nor y_0), so q_1 does not exist, exactly as in
training, where the first step of a trace gives no (q, y) pair (Table 1's "—"). The clone's
first action comes from the *vote of every history that ends in x_1*: the mean of the table
rows of all states q with current percept x_1 (16 rows for Model 2, 64 for Model 3); for a
deterministic learner (one-hot table) the argmax of that mean (ties: lowest code), for a
stochastic one a sample from it. Inventing a history instead (e.g. x_0 := x_1, y_0 := RIGHT)
puts the clone in a state no strategy ever produces ("moved, yet sees the same walls"), which
training never covers; our first version did that, and e.g. the DT clone of WALK then chose a
blocked move on step 1 and stayed stuck for the whole run. From step 2 on the state is the
real (x_{t-1}, [y_{t-1},] x_t). The metrics never score step 1 for these models.

Empty traces (the paper's dashes in Table 5): the paper's clones produced an empty trace when
the learned action was infeasible. Here a blocked move simply leaves the agent in place and
the trace always has ``steps`` observations. A deterministic clone that picks a blocked action
sees the same percept again, hence (for every memory model) the same state, and stays stuck
for the rest of the run, repeating one observation; :func:`stuck_agents` flags these runs,
which are where the paper would have shown a dash or a very short trace.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from lfo_recognizer.traces import check_model, percepts_of_table
from roomba_sim.batch import BatchResult, Policy, simulate
from roomba_sim.errors import LfoError
from roomba_sim.world import Grid


class TablePolicy(Policy):
    """A :class:`roomba_sim.batch.Policy` acting from per-agent action tables.

    Parameters
    ----------
    tables : (k, |Q|, |Y|) action probabilities (or one (|Q|, |Y|) table for every agent);
        the alphabet's sizes |X| and |Y| follow from the shape (|Q| = |X|, |X|², |X|²|Y|).
    groups : (n,) index into ``tables`` of each agent (default: agent i uses table i).
    model : the memory model the tables are indexed by.
    greedy : act by each row's most probable action (ties: lowest code) instead of sampling;
        the default samples, as the paper does for stochastic models.
    """

    def __init__(self, tables: np.ndarray, model: int, groups: np.ndarray | None = None,
                 greedy: bool = False):
        self.model = check_model(model)
        tables = np.asarray(tables, dtype=np.float64)
        if tables.ndim == 2:
            tables = tables[None]
        try:
            self.n_actions_ = tables.shape[2]
            self.n_percepts_ = percepts_of_table(tables.shape[1], self.n_actions_, model)
        except (IndexError, LfoError):
            raise LfoError(f"action tables have shape {tables.shape[1:]}, not (|Q|, |Y|) of "
                           f"a Model {model} alphabet") from None
        if greedy:
            tables = np.eye(self.n_actions_)[np.argmax(tables, axis=-1)]
        self.greedy = greedy
        self.cumulative_ = np.cumsum(tables, axis=-1)
        self.first_cumulative_ = np.cumsum(first_step_tables(tables, model), axis=-1)
        self.groups = None if groups is None else np.asarray(groups, dtype=np.int64)

    def reset(self, n_agents: int) -> None:
        groups = np.arange(n_agents) if self.groups is None else self.groups
        if groups.shape != (n_agents,):
            raise LfoError(f"{n_agents} agents but {groups.size} table groups; give one group "
                           f"index per agent")
        if self.groups is None and len(self.cumulative_) == 1:
            groups = np.zeros(n_agents, dtype=np.int64)
        self.groups_ = groups
        self.previous_percept_: np.ndarray | None = None
        self.previous_action_: np.ndarray | None = None

    def states(self, percepts: np.ndarray) -> np.ndarray | None:
        """The memory state of every agent at this step (None: first step of Models 2, 3)."""
        if self.model == 1:
            return percepts
        if self.previous_percept_ is None:
            return None
        n_x = self.n_percepts_
        if self.model == 2:
            return self.previous_percept_ * n_x + percepts
        return (self.previous_percept_ * self.n_actions_ + self.previous_action_) * n_x + percepts

    def act(self, percepts: np.ndarray, uniforms: np.ndarray) -> np.ndarray:
        percepts = np.asarray(percepts, dtype=np.int64)
        q = self.states(percepts)
        if q is None:
            cumulative = self.first_cumulative_[self.groups_, percepts]
        else:
            cumulative = self.cumulative_[self.groups_, q]                   # (n, |Y|)
        actions = np.minimum((uniforms[:, None] >= cumulative).sum(axis=1), self.n_actions_ - 1)
        self.previous_percept_ = percepts
        self.previous_action_ = actions
        return actions


def first_step_tables(tables: np.ndarray, model: int) -> np.ndarray:
    """(k, |X|, |Y|) first-step action rows: the mean of the rows of all states ending in x_1.

    Model 1 has a real first state, so its rows are returned as they are. One-hot tables
    (deterministic learners) get the one-hot argmax of that mean.
    """
    tables = np.asarray(tables, dtype=np.float64)
    if model == 1:
        return tables
    n_y = tables.shape[2]
    n_x = percepts_of_table(tables.shape[1], n_y, model)
    mean = tables.reshape(len(tables), -1, n_x, n_y).mean(axis=1)
    deterministic = np.isin(tables, (0.0, 1.0)).all(axis=(1, 2))
    argmax = np.eye(n_y)[np.argmax(mean, axis=-1)]
    return np.where(deterministic[:, None, None], argmax, mean)


def rollout(grids: Sequence[Grid], tables: np.ndarray, model: int, steps: int,
            seeds: Sequence[int], groups: np.ndarray | None = None,
            greedy: bool = False) -> BatchResult:
    """Run one cloned agent per grid (agent i with ``tables[groups[i]]``) for ``steps`` steps."""
    policy = TablePolicy(tables, model, groups, greedy)
    return simulate(grids, policy, steps, seeds)


def stuck_agents(result: BatchResult, tail: float = 0.5) -> np.ndarray:
    """True for agents that never moved during the last ``tail`` fraction of their run.

    These are clones stuck against an obstacle (a dash-like run of the paper's Table 5).
    """
    steps = result.positions.shape[1]
    start = min(int(steps * (1 - tail)), steps - 1)
    last = result.positions[:, start:]
    return (last == last[:, :1]).all(axis=(1, 2))
