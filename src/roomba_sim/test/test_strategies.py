"""The six strategies of §3.2 on small hand-made maps (Grid accepts any shape for tests)."""

from __future__ import annotations

import numpy as np
import pytest

from roomba_sim.batch import simulate
from roomba_sim.errors import LfoError
from roomba_sim.strategies import (
    STRATEGY_NAMES,
    Crash,
    RandomCrash,
    RandomWalk,
    RandomZigzag,
    Walk,
    Zigzag,
    make_strategy,
)
from roomba_sim.world import DOWN, LEFT, RIGHT, UP, Grid, random_map

CODES = {"U": UP, "D": DOWN, "L": LEFT, "R": RIGHT}


def room(rows: int, cols: int) -> Grid:
    """An empty walled room with ``rows`` x ``cols`` free cells."""
    occ = np.ones((rows + 2, cols + 2), bool)
    occ[1:-1, 1:-1] = False
    return Grid(occ, name=f"room{rows}x{cols}")


def run(grid: Grid, strategy, steps: int, uniforms=None):
    """Reference loop, one agent, one step at a time: (actions, positions)."""
    uniforms = np.zeros(steps) if uniforms is None else np.asarray(uniforms, float)
    strategy.reset(1)
    r, c = grid.start
    actions, positions = [], []
    for t in range(steps):
        x = grid.percept(r, c)
        a = int(strategy.act(np.array([x]), uniforms[t:t + 1])[0])
        actions.append(a)
        positions.append((r, c))
        r, c = grid.step(r, c, a)
    return actions, positions


def codes(text: str) -> list[int]:
    return [CODES[ch] for ch in text if ch in CODES]


# ---------------------------------------------------------------------------- CRASH
def test_crash_goes_round_an_empty_room_clockwise():
    actions, positions = run(room(5, 5), Crash(), 34)
    # RIGHT along the top wall, then clockwise: DOWN, LEFT, UP, RIGHT, ...
    assert actions == codes("RRRR DDDD LLLL UUUU RRRR DDDD LLLL UUUU RR")
    assert positions[4] == (1, 5) and positions[8] == (5, 5) and positions[16] == (1, 1)


def test_crash_keeps_direction_until_blocked_then_turns_clockwise():
    s = Crash()
    s.reset(6)
    # previous action RIGHT for all six agents
    #   x=0b0111 (only right free)        -> keep RIGHT
    #   x=0b1000 (right blocked)          -> DOWN  (clockwise after RIGHT)
    #   x=0b1010 (right, down blocked)    -> LEFT
    #   x=0b1110 (right, down, left)      -> UP
    #   x=0b1111 (boxed in)               -> keep RIGHT
    #   x=0b0000 (all free)               -> keep RIGHT
    x = np.array([0b0111, 0b1000, 0b1010, 0b1110, 0b1111, 0b0000])
    got = s.act(x, np.zeros(6))
    assert got.tolist() == [RIGHT, DOWN, LEFT, UP, RIGHT, RIGHT]
    # it remembers: next step with everything free, each keeps its new direction
    assert s.act(np.zeros(6, int), np.zeros(6)).tolist() == [RIGHT, DOWN, LEFT, UP, RIGHT,
                                                             RIGHT]
    # previous [R, D, L, U, R, R]: down blocked -> LEFT, left blocked -> UP,
    # up blocked -> RIGHT, up+right blocked -> DOWN, left+right blocked -> DOWN
    x = np.array([0b0111, 0b0010, 0b0100, 0b0001, 0b1001, 0b1100])
    got = s.act(x, np.zeros(6))
    assert got.tolist() == [RIGHT, LEFT, UP, RIGHT, DOWN, DOWN]


def test_crash_ignores_uniforms():
    a = run(room(4, 6), Crash(), 60, np.zeros(60))[0]
    b = run(room(4, 6), Crash(), 60, np.linspace(0, 0.999, 60))[0]
    assert a == b


# ------------------------------------------------------------------------ RND_CRASH
def test_rnd_crash_changes_direction_only_when_blocked():
    grids = [random_map(s) for s in range(20)]
    result = simulate(grids, RandomCrash(), 1500, seeds=list(range(100, 120)))
    x, y = result.percepts, result.actions
    right_free = (x[:, 0] >> RIGHT) & 1 == 0
    assert right_free.sum() >= 15
    assert (y[right_free, 0] == RIGHT).all()            # first action RIGHT when it is free
    changed = y[:, 1:] != y[:, :-1]
    blocked_prev = ((x[:, 1:] >> y[:, :-1]) & 1) == 1
    assert changed.any()
    assert not (changed & ~blocked_prev).any()          # never turns while the way is free
    # every action is free unless the agent is boxed in
    assert not ((((x >> y) & 1) == 1) & (x != 0b1111)).any()
    # the turns are random: different directions are chosen in the same situation
    turns = y[:, 1:][changed]
    assert len(set(turns.tolist())) == 4


def test_rnd_crash_turn_picks_uniformly_among_free_directions():
    s = RandomCrash()
    n = 4000
    s.reset(n)
    x = np.full(n, 0b1000)                              # right blocked: UP, DOWN, LEFT free
    got = s.act(x, np.random.default_rng(0).random(n))
    counts = np.bincount(got, minlength=4) / n
    assert counts[RIGHT] == 0
    np.testing.assert_allclose(counts[[UP, DOWN, LEFT]], 1 / 3, atol=0.03)


# --------------------------------------------------------------------------- ZIGZAG
ZIGZAG_ROOM_4x5 = "DDDR UUUR DDDR UUUR DDDL UUUL DDDL UUUL DDDR UUUR"


def test_zigzag_sweeps_vertically_advances_right_and_turns_back_left():
    actions, positions = run(room(4, 5), Zigzag(), 40)
    assert actions == codes(ZIGZAG_ROOM_4x5)
    # down the first column, ... the right corner (4, 5), then sweeping back to the left
    assert positions[3] == (4, 1) and positions[19] == (4, 5) and positions[35] == (4, 1)


def test_rnd_zigzag_corner_flip_depends_on_the_uniform():
    grid = room(4, 5)
    # same as ZIGZAG when the corner uniform is < 0.5
    flip = np.full(40, 0.9)
    flip[[19, 35]] = 0.1                                # the corners (4, 5) and (4, 1)
    assert run(grid, RandomZigzag(), 40, flip)[0] == codes(ZIGZAG_ROOM_4x5)
    # without a flip it keeps advancing right: blocked, so it goes up the same column
    no_flip = np.full(40, 0.9)
    actions, positions = run(grid, RandomZigzag(), 40, no_flip)
    assert actions[:20] == codes("DDDR UUUR DDDR UUUR DDDU")
    assert positions[20] == (3, 5)
    # outside corners the uniforms never matter
    assert run(grid, RandomZigzag(), 19, np.full(19, 0.1))[0] == \
        run(grid, RandomZigzag(), 19, np.full(19, 0.9))[0]


# ----------------------------------------------------------------------------- WALK
def test_walk_table_picks_a_free_action_in_every_percept():
    table = Walk().act(np.arange(16), np.zeros(16))
    for x in range(15):                                 # 15 = boxed in
        assert not (x >> int(table[x])) & 1, f"WALK walks into an obstacle in percept {x}"
    assert int(table[15]) == UP
    # the documented wall-following choices
    assert int(table[0]) == RIGHT and int(table[0b0001]) == RIGHT    # nothing / wall above
    assert int(table[0b1000]) == DOWN and int(table[0b0010]) == LEFT  # right / below
    assert int(table[0b0100]) == UP                                   # left
    assert int(table[0b1001]) == DOWN and int(table[0b1010]) == LEFT  # corners
    assert int(table[0b0110]) == UP and int(table[0b0101]) == RIGHT
    assert int(table[0b0011]) == RIGHT and int(table[0b1100]) == DOWN  # corridors


def test_walk_follows_the_wall_of_a_room():
    actions, _ = run(room(3, 4), Walk(), 12)
    assert actions == codes("RRR DD LLL UU RR")


# ----------------------------------------------------------------------- RND_WALK
def test_rnd_walk_only_takes_free_actions_uniformly():
    s = RandomWalk()
    n = 8000
    u = np.random.default_rng(1).random(n)
    x = np.full(n, 0b0101)                              # up and left blocked
    counts = np.bincount(s.act(x, u), minlength=4) / n
    assert counts[UP] == 0 and counts[LEFT] == 0
    np.testing.assert_allclose(counts[[DOWN, RIGHT]], 0.5, atol=0.03)
    assert s.act(np.array([15]), np.array([0.3])).item() in (UP, DOWN, LEFT, RIGHT)


# ----------------------------------------------------------------- seeds, registry
@pytest.mark.parametrize("name", ["RND_WALK", "RND_CRASH", "RND_ZIGZAG"])
def test_random_variants_differ_by_seed_and_repeat_for_a_seed(name):
    grid = random_map(11)
    a = simulate([grid], make_strategy(name), 1500, seeds=[1])
    b = simulate([grid], make_strategy(name), 1500, seeds=[1])
    c = simulate([grid], make_strategy(name), 1500, seeds=[2])
    assert np.array_equal(a.actions, b.actions) and np.array_equal(a.positions, b.positions)
    assert not np.array_equal(a.actions, c.actions)


@pytest.mark.parametrize("name", ["WALK", "CRASH", "ZIGZAG"])
def test_deterministic_strategies_ignore_the_seed(name):
    grid = random_map(11)
    a = simulate([grid], make_strategy(name), 500, seeds=[1])
    c = simulate([grid], make_strategy(name), 500, seeds=[2])
    assert np.array_equal(a.actions, c.actions)


def test_make_strategy_names():
    assert STRATEGY_NAMES == ("WALK", "RND_WALK", "CRASH", "RND_CRASH", "ZIGZAG", "RND_ZIGZAG")
    assert isinstance(make_strategy("zigzag"), Zigzag)
    assert make_strategy("rnd_crash").stochastic
    with pytest.raises(LfoError, match="unknown strategy 'SPIN'"):
        make_strategy("SPIN")
