"""Six continuous strategies for the differential-drive robot, one per family of §3.2.

Each acts on a batch of robots at once: ``act(ranges, uniforms)`` takes the lidar ranges
(n, 360), beam i at -π + i° in the robot frame (:mod:`roomba_sim.diff_drive`; a reading of
``RANGE_MAX`` or more, or ``+inf``, means no return), and one uniform random number in
[0, 1) per robot, and returns the commands ``(linear_x, angular_z)``, two (n,) arrays, m/s and
rad/s. Internal state lives in arrays set by ``reset(n)``, so a robot behaves the same alone
(the ``strategy`` node, n = 1) as in a batch (the experiments), given the same uniforms
(``numpy.random.default_rng(seed).random()``, one per step). They see nothing but the
ranges: no odometry, no map. Timed turns are exact because a step is exactly 0.1 s.

Sectors (minimum range over their beams): ``front`` ±25°, ``right`` -120° to -60°,
``front_right`` -60° to -25°. The way ahead is blocked when ``front < BLOCKED`` (0.55 m
from the lidar, 0.35 m from the bumper). Cruising speed ``SPEED`` 0.3 m/s; turns in place at
``TURN_RATE`` π/2 rad/s, i.e. 9° a step, so 90° is 10 steps.
"""

from __future__ import annotations

import math

import numpy as np

from roomba_sim.errors import LfoError

SPEED = 0.3
TURN_RATE = math.pi / 2
BLOCKED = 0.55
#: The longest distance any strategy looks at (the batch engine casts rays this far).
SENSE_RANGE = 1.5


def sector_min(ranges: np.ndarray, low_deg: int, high_deg: int) -> np.ndarray:
    """Minimum range over the beams from ``low_deg`` to ``high_deg`` (inclusive), per robot."""
    r = np.asarray(ranges, dtype=np.float64)
    return r[:, low_deg + 180: high_deg + 181].min(axis=1)


def front(ranges: np.ndarray) -> np.ndarray:
    return sector_min(ranges, -25, 25)


class ContinuousStrategy:
    """Base class: a behaviour mapping lidar ranges (and internal state) to (v, ω)."""

    name = "STRATEGY"
    stochastic = False

    def reset(self, n_robots: int) -> None:
        self._n = n_robots

    def act(self, ranges: np.ndarray, uniforms: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError


class WallWalk(ContinuousStrategy):
    """WALK: follow the wall on the right at ``DISTANCE`` (0.5 m), deterministic.

    Blocked ahead: turn left in place. No wall within ``SEARCH`` (1.2 m) on the right or
    front-right: go straight (to find one). Otherwise drive on at ``SPEED`` steering by
    ω = clip(``GAIN`` · (DISTANCE - d), -1, 1) rad/s with d = min(right, front_right): too
    close turns left, too far (a convex corner, the wall falling away) turns right.
    """

    name = "WALK"
    DISTANCE = 0.5
    SEARCH = 1.2
    GAIN = 3.0

    def act(self, ranges, uniforms):
        ahead = front(ranges)
        side = np.minimum(sector_min(ranges, -120, -60), sector_min(ranges, -60, -25))
        blocked = ahead < BLOCKED
        lost = side > self.SEARCH
        steer = np.clip(self.GAIN * (self.DISTANCE - side), -1.0, 1.0)
        v = np.where(blocked, 0.0, SPEED)
        w = np.where(blocked, TURN_RATE, np.where(lost, 0.0, steer))
        return v, w


class RandomWalk(ContinuousStrategy):
    """RND_WALK: drive at ``SPEED`` with a turn rate that changes at random.

    Each step, with probability ``CHANGE`` (0.1: uniform u < 0.1) the turn rate becomes
    ω = 2u/0.1 - 1, uniform in [-1, 1) rad/s; otherwise it is kept (it starts at 0). Blocked
    ahead: turn in place at TURN_RATE towards the side of the current ω (left when ω ≥ 0).
    """

    name = "RND_WALK"
    stochastic = True
    CHANGE = 0.1

    def reset(self, n_robots):
        self.omega_ = np.zeros(n_robots)

    def act(self, ranges, uniforms):
        u = np.asarray(uniforms, dtype=np.float64)
        change = u < self.CHANGE
        self.omega_ = np.where(change, 2.0 * u / self.CHANGE - 1.0, self.omega_)
        blocked = front(ranges) < BLOCKED
        v = np.where(blocked, 0.0, SPEED)
        w = np.where(blocked, np.where(self.omega_ >= 0, TURN_RATE, -TURN_RATE), self.omega_)
        return v, w


class Crash(ContinuousStrategy):
    """CRASH: go straight at ``SPEED``; blocked ahead, turn left by a fixed 90° in place.

    A turn is ``TURN_STEPS`` (10) steps at TURN_RATE (9° a step) and is not interrupted; if
    the way is still blocked after it, another turn follows.
    """

    name = "CRASH"
    TURN_STEPS = 10

    def reset(self, n_robots):
        self.remaining_ = np.zeros(n_robots, dtype=np.int64)   # turn steps still to do
        self.direction_ = np.ones(n_robots)                    # +1 left, -1 right

    def _new_turn(self, uniforms: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Steps and direction of a turn started now."""
        n = len(uniforms)
        return np.full(n, self.TURN_STEPS, dtype=np.int64), np.ones(n)

    def act(self, ranges, uniforms):
        u = np.asarray(uniforms, dtype=np.float64)
        start = (self.remaining_ == 0) & (front(ranges) < BLOCKED)
        steps, direction = self._new_turn(u)
        self.remaining_ = np.where(start, steps, self.remaining_)
        self.direction_ = np.where(start, direction, self.direction_)
        turning = self.remaining_ > 0
        self.remaining_ = self.remaining_ - turning
        return (np.where(turning, 0.0, SPEED),
                np.where(turning, self.direction_ * TURN_RATE, 0.0))


class RandomCrash(Crash):
    """RND_CRASH: CRASH whose turn has a random angle and side.

    With the uniform u of the step the turn starts, m = floor(38 u): the turn lasts
    2 + m // 2 steps (18° to 180°), to the left when m is even, else to the right.
    """

    name = "RND_CRASH"
    stochastic = True

    def _new_turn(self, uniforms):
        m = np.minimum((uniforms * 38).astype(np.int64), 37)
        return 2 + m // 2, np.where(m % 2 == 0, 1.0, -1.0)


LANE, TURN_OUT, SIDE, TURN_IN = 0, 1, 2, 3


class Zigzag(ContinuousStrategy):
    """ZIGZAG: boustrophedon lanes, deterministic.

    Drive straight along a lane until blocked (the lane's end); then a U-turn with a side
    step: turn 90° in place (10 steps) to the turn side s, drive ``SIDE_STEPS`` (25 steps,
    0.75 m) sideways, turn 90° to s again, and start the next lane, heading back. The turn side
    alternates (the first is to the right, s = -1), so the lanes advance in one sideways
    direction. When the sideways drive is blocked the robot has reached the end of the room
    in that direction: it turns to s at once (so the lane is retraced) and the sideways
    direction flips (the next U-turn goes to s again instead of -s).
    """

    name = "ZIGZAG"
    FLIP_PROBABILITY = 0.0
    SIDE_STEPS = 25
    TURN_STEPS = 10

    def reset(self, n_robots):
        self.phase_ = np.full(n_robots, LANE, dtype=np.int64)
        self.remaining_ = np.zeros(n_robots, dtype=np.int64)
        self.side_ = -np.ones(n_robots)                        # +1 left, -1 right
        self.flip_ = np.zeros(n_robots, dtype=bool)

    def act(self, ranges, uniforms):
        u = np.asarray(uniforms, dtype=np.float64)
        blocked = front(ranges) < BLOCKED
        phase, remaining, side, flip = self.phase_, self.remaining_, self.side_, self.flip_
        # lane end: (RND_ZIGZAG: maybe flip the sideways direction) and start turning out
        lane_end = (phase == LANE) & blocked
        side = np.where(lane_end & (u < self.FLIP_PROBABILITY), -side, side)
        # sideways drive blocked: end of the room this way; turn in at once and flip
        side_blocked = (phase == SIDE) & blocked
        flip = flip | side_blocked
        phase = np.where(lane_end, TURN_OUT, np.where(side_blocked, TURN_IN, phase))
        remaining = np.where(lane_end | side_blocked, self.TURN_STEPS, remaining)
        turning = (phase == TURN_OUT) | (phase == TURN_IN)
        v = np.where(turning, 0.0, SPEED)
        w = np.where(turning, side * TURN_RATE, 0.0)
        active = (phase != LANE)
        remaining = remaining - active
        done = active & (remaining == 0)
        # phase transitions after this step's command
        next_side = np.where(done & (phase == TURN_IN), np.where(flip, side, -side), side)
        flip = np.where(done & (phase == TURN_IN), False, flip)
        remaining = np.where(done & (phase == TURN_OUT), self.SIDE_STEPS, remaining)
        phase = np.where(done, np.where(phase == TURN_OUT, SIDE,
                                        np.where(phase == SIDE, TURN_IN, LANE)), phase)
        remaining = np.where(done & (phase == TURN_IN), self.TURN_STEPS, remaining)
        self.phase_, self.remaining_, self.side_, self.flip_ = phase, remaining, next_side, flip
        return v, w


class RandomZigzag(Zigzag):
    """RND_ZIGZAG: ZIGZAG whose sideways direction also flips at random at a lane's end:
    with the step's uniform u < 0.5 the U-turn goes to the other side than planned."""

    name = "RND_ZIGZAG"
    stochastic = True
    FLIP_PROBABILITY = 0.5


STRATEGY_CLASSES = {cls.name: cls for cls in
                    (WallWalk, RandomWalk, Crash, RandomCrash, Zigzag, RandomZigzag)}
STRATEGY_NAMES = tuple(STRATEGY_CLASSES)


def make_strategy(name: str) -> ContinuousStrategy:
    """A fresh continuous strategy by name (case-insensitive)."""
    cls = STRATEGY_CLASSES.get(str(name).upper())
    if cls is None:
        raise LfoError(f"unknown strategy {name!r}; choose one of {', '.join(STRATEGY_NAMES)}")
    return cls()
