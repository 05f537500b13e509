"""The six agent strategies of the paper's §3.2, batched over many agents.

Every strategy acts on a batch of agents at once: ``act(percepts, uniforms)`` takes the
percepts ``x_t`` (n,) and one uniform random number in [0, 1) per agent (n,), and returns the
actions ``y_t`` (n,). Internal state (previous action, sweep directions) lives in arrays set by
``reset(n)``. The randomness comes only from ``uniforms``, so agent ``i`` behaves the same
whether it runs alone or in a batch, as long as it gets the same stream of uniforms (the
batch simulator and the ``strategy`` node both draw them from ``numpy.random.default_rng(seed)``).

Percept bits and action codes are those of :mod:`roomba_sim.world`
(UP=0, DOWN=1, LEFT=2, RIGHT=3; bit ``a`` of ``x`` set = action ``a`` blocked).
"""

from __future__ import annotations

import numpy as np

from roomba_sim.errors import LfoError
from roomba_sim.world import DOWN, LEFT, N_ACTIONS, N_PERCEPTS, OPPOSITE, RIGHT, UP

#: ``_FREE_ACTIONS[x, k]`` is the k-th free action seen in percept x (all four when boxed in).
_FREE_ACTIONS = np.zeros((N_PERCEPTS, N_ACTIONS), dtype=np.int64)
_N_FREE = np.zeros(N_PERCEPTS, dtype=np.int64)
for _x in range(N_PERCEPTS):
    _free = [a for a in range(N_ACTIONS) if not _x >> a & 1] or list(range(N_ACTIONS))
    _N_FREE[_x] = len(_free)
    _FREE_ACTIONS[_x, : len(_free)] = _free
#: Clockwise successor in the map frame: UP -> RIGHT -> DOWN -> LEFT -> UP.
CLOCKWISE = np.array([RIGHT, LEFT, UP, DOWN], dtype=np.int64)


def is_blocked(percepts: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """True where ``actions`` would hit an obstacle given ``percepts``."""
    return (percepts >> actions) & 1 == 1


def random_free_action(percepts: np.ndarray, uniforms: np.ndarray) -> np.ndarray:
    """A uniformly random free action per agent (any of the four when boxed in)."""
    k = np.minimum((uniforms * _N_FREE[percepts]).astype(np.int64), _N_FREE[percepts] - 1)
    return _FREE_ACTIONS[percepts, k]


def _first_free_clockwise(percepts: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """Turn clockwise from ``actions`` until a free direction (keep it when boxed in)."""
    turned = actions.copy()
    for _ in range(3):
        turned = np.where(is_blocked(percepts, turned), CLOCKWISE[turned], turned)
    return np.where(is_blocked(percepts, turned), actions, turned)


#: Every strategy uses its uniform u only through floor(UNIFORM_BUCKETS * u) (choices among
#: 1-4 free actions, a coin flip), which lets :func:`roomba_sim.batch.compile_strategy` turn a
#: strategy into lookup tables.
UNIFORM_BUCKETS = 12


class Strategy:
    """Base class: a behaviour mapping percepts (and internal state) to actions.

    The internal state of each agent is also exposed as an integer code in
    ``0..n_internal_states-1`` (``state_codes``/``set_state_codes``) so the batch simulator can
    compile the strategy into tables; ``act`` stays the one definition of the behaviour.
    """

    name = "STRATEGY"
    stochastic = False
    n_internal_states = 1

    def reset(self, n_agents: int) -> None:
        """Set every agent's internal state to its initial value."""
        self._n = n_agents

    def state_codes(self) -> np.ndarray:
        """The internal state of every agent as an integer code."""
        return np.zeros(self._n, dtype=np.int64)

    def set_state_codes(self, codes: np.ndarray) -> None:
        """Set every agent's internal state from integer codes."""
        self._n = len(codes)

    def act(self, percepts: np.ndarray, uniforms: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class Walk(Strategy):
    """WALK: a fixed action per percept (Type 2, deterministic).

    The table follows walls clockwise: with nothing around, or a wall only above, go RIGHT;
    a wall only on the right: DOWN; only below: LEFT; only on the left: UP. In the corners
    keep turning clockwise (up+right: DOWN, right+down: LEFT, down+left: UP, left+up: RIGHT).
    Corridors: up+down: RIGHT, left+right: DOWN. Dead ends reverse (open only below: DOWN,
    open only above: UP, open only left: LEFT, open only right: RIGHT). Boxed in: UP.
    """

    name = "WALK"
    TABLE = np.array(
        [RIGHT, RIGHT, LEFT, RIGHT, UP, RIGHT, UP, RIGHT,
         DOWN, DOWN, LEFT, LEFT, DOWN, DOWN, UP, UP],
        dtype=np.int64,
    )

    def act(self, percepts: np.ndarray, uniforms: np.ndarray) -> np.ndarray:
        return self.TABLE[percepts]


class RandomWalk(Strategy):
    """RND_WALK: a uniformly random free action every step (Type 2, stochastic)."""

    name = "RND_WALK"
    stochastic = True

    def act(self, percepts: np.ndarray, uniforms: np.ndarray) -> np.ndarray:
        return random_free_action(percepts, uniforms)


class Crash(Strategy):
    """CRASH: keep the previous action while it is free (Type 3, deterministic).

    The first action is RIGHT. When the way ahead is blocked, turn clockwise
    (UP -> RIGHT -> DOWN -> LEFT) to the first free direction. Boxed in: keep the action.
    """

    name = "CRASH"
    FIRST_ACTION = RIGHT

    n_internal_states = 4

    def reset(self, n_agents: int) -> None:
        self.previous_ = np.full(n_agents, self.FIRST_ACTION, dtype=np.int64)

    def state_codes(self) -> np.ndarray:
        return self.previous_.copy()

    def set_state_codes(self, codes: np.ndarray) -> None:
        self.previous_ = np.asarray(codes, dtype=np.int64).copy()

    def _turn(self, percepts: np.ndarray, uniforms: np.ndarray) -> np.ndarray:
        return _first_free_clockwise(percepts, self.previous_)

    def act(self, percepts: np.ndarray, uniforms: np.ndarray) -> np.ndarray:
        blocked = is_blocked(percepts, self.previous_)
        actions = np.where(blocked, self._turn(percepts, uniforms), self.previous_)
        self.previous_ = actions
        return actions


class RandomCrash(Crash):
    """RND_CRASH: keep the previous action while it is free (Type 3, stochastic).

    The first action is RIGHT. When the way ahead is blocked, pick a uniformly random free
    direction; the direction only ever changes when blocked.
    """

    name = "RND_CRASH"
    stochastic = True

    def _turn(self, percepts: np.ndarray, uniforms: np.ndarray) -> np.ndarray:
        return random_free_action(percepts, uniforms)


class Zigzag(Strategy):
    """ZIGZAG: vertical sweeps that advance sideways (Type 3 with internal state).

    Internal state: the vertical direction ``v`` (starts DOWN) and the horizontal direction
    ``h`` (starts RIGHT) in which the sweeps advance. Each step:

    1. if ``v`` is free, move ``v``;
    2. otherwise (end of a sweep) reverse ``v``, and if ``h`` is free move one cell ``h``;
    3. otherwise the agent is in a corner: flip ``h`` (ZIGZAG always does; RND_ZIGZAG does
       with probability 1/2), then move the first free of ``h``, the new ``v``, the
       opposite of ``h`` (boxed in: stay, trying ``v``).

    So on an empty map the agent sweeps columns down and up, advancing right, and after
    reaching a right corner it sweeps back towards the left.
    """

    name = "ZIGZAG"
    FLIP_PROBABILITY = 1.0

    n_internal_states = 4

    def reset(self, n_agents: int) -> None:
        self.vertical_ = np.full(n_agents, DOWN, dtype=np.int64)
        self.horizontal_ = np.full(n_agents, RIGHT, dtype=np.int64)

    def state_codes(self) -> np.ndarray:
        """Code = (v is UP) + 2 (h is LEFT); the initial state (DOWN, RIGHT) is 0."""
        return (self.vertical_ == UP).astype(np.int64) + 2 * (self.horizontal_ == LEFT)

    def set_state_codes(self, codes: np.ndarray) -> None:
        codes = np.asarray(codes, dtype=np.int64)
        self.vertical_ = np.where(codes % 2 == 1, UP, DOWN)
        self.horizontal_ = np.where(codes // 2 == 1, LEFT, RIGHT)

    def act(self, percepts: np.ndarray, uniforms: np.ndarray) -> np.ndarray:
        v, h = self.vertical_, self.horizontal_
        sweep_end = is_blocked(percepts, v)
        corner = sweep_end & is_blocked(percepts, h)
        flip = corner & (uniforms < self.FLIP_PROBABILITY)
        h = np.where(flip, OPPOSITE[h], h)
        reversed_v = OPPOSITE[v]
        fallback = np.where(~is_blocked(percepts, h), h,
                            np.where(~is_blocked(percepts, reversed_v), reversed_v,
                                     np.where(~is_blocked(percepts, OPPOSITE[h]),
                                              OPPOSITE[h], v)))
        actions = np.where(sweep_end, fallback, v)
        self.vertical_ = np.where(sweep_end, reversed_v, v)
        self.horizontal_ = h
        return actions


class RandomZigzag(Zigzag):
    """RND_ZIGZAG: ZIGZAG whose corner flip of ``h`` happens with probability 1/2.

    It uses the agent's uniform ``u``: flip when ``u < 0.5``.
    """

    name = "RND_ZIGZAG"
    stochastic = True
    FLIP_PROBABILITY = 0.5


STRATEGY_CLASSES = {cls.name: cls for cls in
                    (Walk, RandomWalk, Crash, RandomCrash, Zigzag, RandomZigzag)}
#: The six strategy names in the paper's order.
STRATEGY_NAMES = tuple(STRATEGY_CLASSES)


def make_strategy(name: str) -> Strategy:
    """A fresh strategy by name (case-insensitive); raise :class:`LfoError` if unknown."""
    cls = STRATEGY_CLASSES.get(str(name).upper())
    if cls is None:
        raise LfoError(f"unknown strategy {name!r}; choose one of {', '.join(STRATEGY_NAMES)}")
    return cls()
