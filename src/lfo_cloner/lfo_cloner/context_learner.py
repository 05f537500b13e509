"""The adaptive context model (:mod:`lfo_recognizer.context`) as a behavioural-cloning learner.

Why it is not in :data:`lfo_cloner.learners.LEARNER_CLASSES`: every learner there is a
per-state action table, P(a | q) over the memory-model states q of Models 1–3, which the
rollout, the metrics and the learner files all index by q. The context model's prediction
P(a | h_t) depends on the whole history h_t (its contexts, e.g. the actions ordered by their
last use, reach back arbitrarily far) and its counts adapt to the stream so far, so there is
no table to give. It gets its own path instead, with the same two uses:

* **Table 4** (Eq. 6): :meth:`ContextCloner.predict_proba` gives P(· | h_t) at every step of
  each test trace (:func:`context_predict_proba`, vectorised over all steps of all traces, the
  batch scorer's formulas of :func:`lfo_recognizer.context._chain` applied to every action),
  and :meth:`ContextCloner.accuracy` scores it by a draw per step (sampled), by the argmax
  (ties to the lowest code) or in expectation, on the steps the memory model scores
  (t = 2..m for Models 2 and 3, for comparability; the history still starts at t = 1).
* **Table 5**: :class:`ContextPolicy` is a :class:`roomba_sim.batch.Policy` (the
  ``act(percepts, uniforms)`` interface of :class:`lfo_cloner.rollout.TablePolicy`) in which
  every agent carries its own history and its own adaptive counts, vectorised across agents:
  one step costs a few numpy operations per back-off level for all agents together. A
  sampled action is drawn exactly as ``ContextStream.choose(x, rng)`` draws it from the same
  uniform (``Generator.choice``'s normalised cumulative look-up), so one agent's rollout
  reproduces :class:`~lfo_recognizer.context.ContextStream` step by step (tested).

Training data: like every other learner, only the cloned strategy's own training traces
(no population of other behaviours; the population prior then backs off to the same counts,
``ContextModel.fit``'s default). Hyper-parameters: the context model's defaults, chosen on the
recognition experiment's validation maps (seeds disjoint from the test maps); never tuned on
the cloning test maps. The model file is the context model's own (``lfo-context``).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import numpy as np

from lfo_recognizer.context import (
    CHUNK_STEPS,
    DEFAULT_ADAPT,
    DEFAULT_CONTEXTS,
    DEFAULT_POPULATION,
    DEFAULT_RUN_CAP,
    DEFAULT_STRENGTH,
    LONG_RUN_CAP,
    ContextModel,
    LevelTables,
    context_keys,
    lehmer_code,
    log2_bucket,
    trace_features,
)
from lfo_recognizer.traces import as_traces, first_state_index
from roomba_sim.batch import Policy
from roomba_sim.errors import LfoError

CONTEXT_LEARNER_NAME = "CTX"
#: a level's per-agent test-stream counts are a dense (agents, contexts, |Y|) array up to this
#: many entries, and one row per visited (agent, context) beyond (see AgentCounts)
MAX_DENSE_ENTRIES = 8_000_000
#: the recency feature steps by a table of A! x A codes up to this many orders (else sorts)
MAX_RECENCY_TABLE = 40_320


class AgentCounts:
    """Each agent's counts of its own actions per context of one back-off level.

    Dense when ``n_agents * n_contexts * n_actions <= dense_limit`` (the grid's contexts);
    otherwise one row per (agent, context) actually visited, found through a dictionary (a
    diff-drive chain such as ``x < y1 < d3 < run_long < parity`` has 152,064 contexts, which
    a rollout visits a few hundred of per agent). Both give the same counts.
    """

    def __init__(self, n_agents: int, n_contexts: int, n_actions: int,
                 dense_limit: int = MAX_DENSE_ENTRIES):
        self.n_contexts = n_contexts
        if n_agents * n_contexts * n_actions <= dense_limit:
            self.dense: np.ndarray | None = np.zeros((n_agents, n_contexts, n_actions), np.int64)
            return
        self.dense = None
        self.slots: dict[int, int] = {}
        self.rows = np.zeros((max(64, 4 * n_agents), n_actions), np.int64)

    def get(self, agents: np.ndarray, contexts: np.ndarray) -> np.ndarray:
        """(n, |Y|) counts of agent i in context c_i."""
        if self.dense is not None:
            return self.dense[agents, contexts]
        keys = (agents * self.n_contexts + contexts).tolist()
        slots = np.fromiter((self.slots.get(k, -1) for k in keys), np.int64, len(keys))
        out = self.rows[np.maximum(slots, 0)]
        out[slots < 0] = 0
        return out

    def add(self, agents: np.ndarray, contexts: np.ndarray, actions: np.ndarray) -> None:
        """Count action a_i of agent i in context c_i (agents distinct)."""
        if self.dense is not None:
            self.dense[agents, contexts, actions] += 1
            return
        keys = (agents * self.n_contexts + contexts).tolist()
        slots = np.empty(len(keys), np.int64)
        for i, key in enumerate(keys):
            slot = self.slots.get(key)
            if slot is None:
                slot = self.slots[key] = len(self.slots)
            slots[i] = slot
        if len(self.slots) > len(self.rows):
            grown = np.zeros((2 * len(self.slots), self.rows.shape[1]), np.int64)
            grown[:len(self.rows)] = self.rows
            self.rows = grown
        self.rows[slots, actions] += 1


class ContextCloner:
    """A cloning learner from one behaviour's traces (scikit-learn style, see module doc)."""

    name = CONTEXT_LEARNER_NAME
    stochastic = True
    in_paper = False

    def __init__(self, contexts: Sequence[str] = DEFAULT_CONTEXTS,
                 strength: float = DEFAULT_STRENGTH, adapt: float = DEFAULT_ADAPT,
                 population: float = DEFAULT_POPULATION, run_cap: int = DEFAULT_RUN_CAP,
                 alphabet=None, discount: float = 0.0):
        self.contexts = tuple(contexts)
        self.discount = discount
        self.strength = strength
        self.adapt = adapt
        self.population = population
        self.run_cap = run_cap
        self.alphabet = alphabet

    def fit(self, traces, y=None) -> ContextCloner:
        self.model_ = ContextModel(self.contexts, self.strength, self.adapt, self.population,
                                   self.run_cap, alphabet=self.alphabet,
                                   discount=self.discount).fit(traces)
        return self

    def _check_fitted(self) -> ContextModel:
        if not hasattr(self, "model_"):
            raise LfoError("this CTX learner is not fitted yet; call fit(traces)")
        return self.model_

    def predict_proba(self, traces) -> list[np.ndarray]:
        """P(· | h_t) before every step of every trace: one (m, |Y|) array per trace."""
        return context_predict_proba(self._check_fitted(), traces)

    def accuracy(self, percepts, actions, model: int = 1, rng: np.random.Generator | None = None,
                 greedy: bool = False) -> np.ndarray:
        """Eq. 6 of each row of (n, m) traces on the steps memory model ``model`` scores:
        a draw per step with ``rng``, the argmax with ``greedy``, else the expectation."""
        x = np.atleast_2d(np.asarray(percepts, dtype=np.int64))
        y = np.atleast_2d(np.asarray(actions, dtype=np.int64))
        return accuracy_from_proba(np.stack(self.predict_proba((x, y))), y, model, rng, greedy)

    def policy(self, greedy: bool = False) -> ContextPolicy:
        return ContextPolicy([self._check_fitted()], greedy=greedy)


def accuracy_from_proba(proba: np.ndarray, actions: np.ndarray, model: int = 1,
                        rng: np.random.Generator | None = None, greedy: bool = False
                        ) -> np.ndarray:
    """Eq. 6 per trace from per-step predictions ``proba`` (n, m, |Y|) of actions (n, m), on
    the steps memory model ``model`` scores (see :meth:`ContextCloner.accuracy`)."""
    off = first_state_index(model)
    proba, target = proba[:, off:], np.asarray(actions, dtype=np.int64)[:, off:]
    if greedy:
        return (np.argmax(proba, axis=-1) == target).mean(axis=1)
    if rng is None:
        return np.take_along_axis(proba, target[..., None], -1)[..., 0].mean(axis=1)
    return (sample_like_choice(proba, rng.random(target.shape)) == target).mean(axis=1)


def sample_like_choice(proba: np.ndarray, uniforms: np.ndarray) -> np.ndarray:
    """The action ``Generator.choice(A, p=p / p.sum())`` picks with uniform u, per row."""
    cdf = np.cumsum(proba, axis=-1)
    cdf /= cdf[..., -1:]
    return (uniforms[..., None] >= cdf).sum(axis=-1)


def choose_actions(proba: np.ndarray, uniforms: np.ndarray, greedy: np.ndarray) -> np.ndarray:
    """Each agent's action from its row of ``proba``: the argmax (ties to the lowest code)
    where ``greedy``, else sampled with its uniform as ``Generator.choice`` would."""
    if greedy.all():
        return np.argmax(proba, axis=1)
    actions = np.minimum(sample_like_choice(proba, uniforms), proba.shape[1] - 1)
    if greedy.any():
        actions = np.where(greedy, np.argmax(proba, axis=1), actions)
    return actions


# ------------------------------------------------------------------ batch predictions
def _dense(levels: Sequence[LevelTables], sizes: Sequence[int], n_actions: int
           ) -> list[np.ndarray]:
    """Per level k, the counts of every context c_k = 0..prod(sizes[:k])-1: (n_ctx, |Y|)."""
    out = []
    for k, level in enumerate(levels):
        table = np.zeros((int(np.prod(sizes[:k + 1], dtype=np.int64)), n_actions))
        table[level.keys] = level.counts
        out.append(table)
    return out


def _step(n_ca, n_c, u, parent_p, prior, strength, mix, freed=None):
    """One Witten–Bell level for all actions, in the order of ContextStream's arithmetic
    (``freed``: the discounted mass d · u_train(c) also given to the parent)."""
    parent = (1 - mix) * parent_p + mix * prior
    mass = strength * u
    denom = n_c + mass
    empty = denom == 0
    if freed is not None:
        return (n_ca + (mass + freed + empty)[..., None] * parent) / (denom + empty)[..., None]
    return (n_ca + (mass + empty)[..., None] * parent) / (denom + empty)[..., None]


def _population_priors(model: ContextModel) -> list[np.ndarray]:
    """P^pop_k(· | c_k) of every context of every level (no adaptation, uniform base)."""
    n_a = model.n_actions_
    pop = _dense(model.population_levels_, model.sizes_, n_a)
    priors, p = [], None
    for k, counts in enumerate(pop):
        n_ctx = counts.shape[0]
        parent = (np.full((n_ctx, n_a), 1.0 / n_a) if p is None
                  else np.repeat(p, model.sizes_[k], axis=0))
        mass = model.strength * (counts > 0).sum(axis=1)
        denom = counts.sum(axis=1) + mass
        empty = denom == 0
        p = (counts + (mass + empty)[:, None] * parent) / (denom + empty)[:, None]
        priors.append(p)
    return priors


def context_predict_proba(model: ContextModel, traces) -> list[np.ndarray]:
    """P(a | h_t) for every action a before every step t: one (m, |Y|) array per trace.

    Equal to :meth:`ContextModel.predict_proba` (the per-step stream), vectorised: per level,
    a step's adaptive counts are those of the earlier steps of its trace in the same context,
    from one stable sort by (trace, context) and an exclusive cumulative sum of one-hot actions.
    Accepts a pair of (n, m) arrays like ``context_risks``.
    """
    model._check_fitted()
    if isinstance(traces, tuple) and len(traces) == 2 and np.ndim(traces[0]) == 2:
        items = list(zip(*[np.asarray(a, dtype=np.int64) for a in traces]))
    else:
        items = [(t.percepts, t.actions) for t in as_traces(traces)]
    n_a = model.n_actions_
    own = _dense(model.levels_, model.sizes_, n_a)
    priors = _population_priors(model)
    out: list[np.ndarray] = []
    per_chunk = max(1, CHUNK_STEPS // max(1, max((len(x) for x, _ in items), default=1)))
    for start in range(0, len(items), per_chunk):
        chunk = items[start:start + per_chunk]
        lengths = [len(x) for x, _ in chunk]
        keys = np.concatenate([
            context_keys({k: v[0] for k, v in trace_features(
                x, y, model.n_percepts_, n_a, model.run_cap).items()},
                model.contexts, model.sizes_) for x, y in chunk])
        ys = np.concatenate([y for _, y in chunk])
        ids = np.repeat(np.arange(len(chunk)), lengths)
        onehot = np.eye(n_a)[ys]
        p = np.full((keys.size, n_a), 1.0 / n_a)
        for k, divisor in enumerate(model.divisors_):
            ctx = keys // divisor
            counts = own[k][ctx]                                          # (N, |Y|)
            earlier = np.zeros_like(onehot)
            if model.adapt > 0:
                group = ids * own[k].shape[0] + ctx
                order = np.argsort(group, kind="stable")
                sorted_group = group[order]
                first = np.r_[True, sorted_group[1:] != sorted_group[:-1]]
                before = np.cumsum(onehot[order], axis=0) - onehot[order]  # exclusive
                start_of = np.maximum.accumulate(np.where(first, np.arange(ys.size), 0))
                earlier[order] = before - before[start_of]
            n_ca = counts + model.adapt * earlier
            n_c = counts.sum(axis=1) + model.adapt * earlier.sum(axis=1)
            u = ((counts > 0) | (earlier > 0)).sum(axis=1)
            if getattr(model, "discount", 0.0):    # ContextModel.discount (training counts)
                n_ca = n_ca - model.discount * (counts > 0)
                freed = model.discount * (counts > 0).sum(axis=1)
                p = _step(n_ca, n_c, u, p, priors[k][ctx], model.strength, model.population,
                          freed)
            else:
                p = _step(n_ca, n_c, u, p, priors[k][ctx], model.strength, model.population)
        out.extend(np.split(p, np.cumsum(lengths)[:-1]))
    return out


# -------------------------------------------------------------------------- rollouts
class ContextPolicy(Policy):
    """Agents acting by a context model each, with their own history and adaptive counts.

    Parameters
    ----------
    models : fitted context models sharing contexts and alphabet (e.g. one per strategy).
    groups : (n,) index into ``models`` of each agent (default: agent i uses model i; a single
        model serves every agent).
    greedy : act by the most probable action (ties: lowest code) instead of sampling; one flag
        for all, or one per model (the agents of a model act by its flag; a model may be listed
        twice, once sampled and once greedy).

    The per-agent test-stream counts of each level are an :class:`AgentCounts`: dense
    (n agents × prod(feature sizes) × |Y|; 600 agents × 1152 × 4 with the grid's default
    contexts) while that is small, one row per visited context beyond.
    """

    def __init__(self, models: Sequence[ContextModel], groups: np.ndarray | None = None,
                 greedy: bool | Sequence[bool] = False):
        self.models = list(models)
        first = self.models[0]
        for m in self.models:
            m._check_fitted()
            if (m.contexts, m.n_percepts_, m.n_actions_, m.run_cap) != (
                    first.contexts, first.n_percepts_, first.n_actions_, first.run_cap):
                raise LfoError("context models of one policy must share contexts and alphabet")
        self.greedy = greedy
        flags = np.asarray(greedy, dtype=bool)
        if flags.ndim > 1 or (flags.ndim == 1 and flags.size != len(self.models)):
            raise LfoError(f"{flags.size} greedy flags for {len(self.models)} models; give "
                           f"one flag or one per model")
        self.greedy_ = np.broadcast_to(flags, (len(self.models),))
        self.groups = None if groups is None else np.asarray(groups, dtype=np.int64)
        self.n_actions_ = first.n_actions_
        self.n_percepts_ = first.n_percepts_
        self.contexts = first.contexts
        self.sizes = first.sizes_
        self.divisors = first.divisors_
        # per level: (models, contexts, |Y|) training counts and population priors
        self.own_ = [np.stack(t) for t in zip(*[_dense(m.levels_, m.sizes_, m.n_actions_)
                                                 for m in self.models])]
        self.priors_ = [np.stack(t) for t in zip(*[_population_priors(m) for m in self.models])]
        self.strength_ = np.array([m.strength for m in self.models])
        self.adapt_ = np.array([m.adapt for m in self.models])
        self.mix_ = np.array([m.population for m in self.models])
        self.discount_ = np.array([getattr(m, "discount", 0.0) for m in self.models])

    def reset(self, n_agents: int) -> None:
        groups = np.arange(n_agents) if self.groups is None else self.groups
        if self.groups is None and len(self.models) == 1:
            groups = np.zeros(n_agents, dtype=np.int64)
        if groups.shape != (n_agents,):
            raise LfoError(f"{n_agents} agents but {groups.size} model groups; give one group "
                           f"index per agent")
        self.groups_ = groups
        none = self.n_actions_
        self.x1_ = np.full(n_agents, self.n_percepts_, np.int64)
        self.y1_ = np.full(n_agents, none, np.int64)
        self.d1_ = np.full(n_agents, none, np.int64)
        self.d2_ = np.full(n_agents, none, np.int64)
        self.d3_ = np.full(n_agents, none, np.int64)
        self.length_ = np.zeros(n_agents, np.int64)
        self.previous_ = np.zeros(n_agents, np.int64)       # length of d1's run
        self.previous2_ = np.zeros(n_agents, np.int64)      # length of d2's run
        self.last_use_ = np.full((n_agents, self.n_actions_), -1, np.int64)
        self.t_ = 0
        # the recency code steps through a table of A! x A codes (no sort a step) when small
        self.recency_next_ = (recency_transitions(self.n_actions_) if "recency" in self.contexts
                              and math.factorial(self.n_actions_) <= MAX_RECENCY_TABLE else None)
        self.recency_ = np.zeros(n_agents, np.int64)            # the identity order's code
        self.test_ = [AgentCounts(n_agents, t.shape[1], self.n_actions_) for t in self.own_]

    def keys(self, percepts: np.ndarray) -> np.ndarray:
        """The finest context c_K of every agent for this step's percepts (every feature of
        :data:`lfo_recognizer.context.ALL_FEATURES`, as ``ContextHistory.key`` gives it)."""
        length = self.length_
        order = (np.argsort(-self.last_use_, axis=1, kind="stable")
                 if "parity3" in self.contexts or self.recency_next_ is None else None)
        values = {"x": percepts, "y1": self.y1_, "x1": self.x1_, "d1": self.d1_, "d2": self.d2_,
                  "d3": self.d3_, "run": np.minimum(length, self.run_cap),
                  "parity": np.where(length > 0, length % 2, 2),
                  "recency": self.recency_ if order is None else lehmer_code(order),
                  "run_log2": log2_bucket(length),
                  "prev_run_log2": log2_bucket(self.previous_),
                  "prev2_run_log2": log2_bucket(self.previous2_),
                  "run_long": np.minimum(length, LONG_RUN_CAP),
                  "prev_run_long": np.minimum(self.previous_, LONG_RUN_CAP),
                  "prev2_run_long": np.minimum(self.previous2_, LONG_RUN_CAP),
                  "long_prev_run": np.where(length >= LONG_RUN_CAP,
                                            np.minimum(self.previous_, LONG_RUN_CAP), 0),
                  "long_prev2_run": np.where(length >= LONG_RUN_CAP,
                                             np.minimum(self.previous2_, LONG_RUN_CAP), 0)}
        if "parity3" in self.contexts:
            if self.n_actions_ >= 3:
                third = np.take_along_axis(self.last_use_, order[:, 2:3], axis=1)[:, 0]
                values["parity3"] = np.where(third >= 0, (self.t_ - third) % 2, 2)
            else:
                values["parity3"] = np.full(length.shape, 2, np.int64)
        return context_keys(values, self.contexts, self.sizes)

    @property
    def run_cap(self) -> int:
        return self.models[0].run_cap

    def predict_proba(self, percepts: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
        """P(· | each agent's history, x_t = percept): (n, |Y|), and the level contexts."""
        key = self.keys(np.asarray(percepts, dtype=np.int64))
        g = self.groups_
        agents = np.arange(key.size)
        p = np.full((key.size, self.n_actions_), 1.0 / self.n_actions_)
        contexts = []
        for k, divisor in enumerate(self.divisors):
            c = key // divisor
            contexts.append(c)
            counts = self.own_[k][g, c]
            seen = self.test_[k].get(agents, c)
            adapt = self.adapt_[g][:, None]
            n_ca = counts + adapt * seen
            n_c = counts.sum(axis=1) + adapt[:, 0] * seen.sum(axis=1)
            u = ((counts > 0) | (seen > 0)).sum(axis=1)
            freed = None
            if self.discount_.any():   # ContextModel.discount: the training counts' discount
                d = self.discount_[g]
                n_ca = n_ca - d[:, None] * (counts > 0)
                freed = d * (counts > 0).sum(axis=1)
            p = _step(n_ca, n_c, u, p, self.priors_[k][g, c], self.strength_[g],
                      self.mix_[g][:, None], freed)
        return p, contexts

    def act(self, percepts: np.ndarray, uniforms: np.ndarray) -> np.ndarray:
        percepts = np.asarray(percepts, dtype=np.int64)
        p, contexts = self.predict_proba(percepts)
        actions = choose_actions(p, uniforms, self.greedy_[self.groups_])
        self.update(percepts, actions, contexts)
        return actions

    def update(self, percepts: np.ndarray, actions: np.ndarray,
               contexts: list[np.ndarray]) -> None:
        """Record each agent's step (x_t, y_t): adaptive counts, then the history."""
        agents = np.arange(actions.size)
        for k, c in enumerate(contexts):
            self.test_[k].add(agents, c, actions)
        same = (self.length_ > 0) & (actions == self.y1_)
        change = ~same & (self.length_ > 0)
        self.d3_ = np.where(change, self.d2_, self.d3_)
        self.d2_ = np.where(change, self.d1_, self.d2_)
        self.d1_ = np.where(change, self.y1_, self.d1_)
        self.previous2_ = np.where(change, self.previous_, self.previous2_)
        self.previous_ = np.where(change, self.length_, self.previous_)
        self.length_ = np.where(same, self.length_ + 1, 1)
        self.x1_, self.y1_ = percepts.copy(), actions.copy()
        self.last_use_[agents, actions] = self.t_
        if self.recency_next_ is not None:
            self.recency_ = self.recency_next_[self.recency_, actions]
        self.t_ += 1


class MixturePolicy(Policy):
    """Agents acting by chain mixtures (:class:`lfo_recognizer.mixture.ChainMixture`, the
    recogniser's default model files): one :class:`ContextPolicy` per chain, and each agent's
    action drawn from its components' predictions weighted by their posterior, i.e. each
    component's likelihood of the agent's own actions so far (the mixture's predictive, as
    :class:`lfo_recognizer.mixture.MixtureStream` gives it for one stream). Parameters as
    :class:`ContextPolicy`."""

    def __init__(self, mixtures: Sequence, groups: np.ndarray | None = None,
                 greedy: bool | Sequence[bool] = False):
        from lfo_recognizer.mixture import check_mixtures, components_of

        check_mixtures(list(mixtures))
        self.models = list(mixtures)
        self.parts = [ContextPolicy(parts, groups, greedy)
                      for parts in components_of(self.models)]
        self.greedy_ = self.parts[0].greedy_
        self.n_actions_ = self.parts[0].n_actions_

    def reset(self, n_agents: int) -> None:
        for part in self.parts:
            part.reset(n_agents)
        self.groups_ = self.parts[0].groups_
        self.log_weights_ = np.zeros((len(self.parts), n_agents))   # Σ log P_c(own actions)

    def predict_proba(self, percepts: np.ndarray) -> tuple[np.ndarray, list]:
        """P(· | each agent's history, x_t) under its mixture: (n, |Y|), and the per-chain
        predictions and contexts for :meth:`update`."""
        parts = [part.predict_proba(percepts) for part in self.parts]
        rows = np.stack([p for p, _ in parts])                             # C, n, A
        weights = np.exp(self.log_weights_ - self.log_weights_.max(axis=0))
        weights /= weights.sum(axis=0)
        return np.einsum("cn,cna->na", weights, rows), parts

    def act(self, percepts: np.ndarray, uniforms: np.ndarray) -> np.ndarray:
        percepts = np.asarray(percepts, dtype=np.int64)
        p, parts = self.predict_proba(percepts)
        actions = choose_actions(p, uniforms, self.greedy_[self.groups_])
        agents = np.arange(actions.size)
        for c, (part, (rows, contexts)) in enumerate(zip(self.parts, parts)):
            self.log_weights_[c] += np.log(rows[agents, actions])
            part.update(percepts, actions, contexts)
        return actions


def recency_transitions(n_actions: int) -> np.ndarray:
    """(A!, A): the Lehmer code of the actions ordered by last use after action a, from the
    order with code r (a moves to the front; the others keep their order)."""
    perms = np.array(list(itertools.permutations(range(n_actions))), dtype=np.int64)
    out = np.empty((len(perms), n_actions), np.int64)
    for a in range(n_actions):
        rest = perms[perms != a].reshape(len(perms), n_actions - 1)
        out[:, a] = lehmer_code(np.concatenate([np.full((len(perms), 1), a), rest], axis=1))
    return out
