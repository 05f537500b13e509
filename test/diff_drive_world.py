"""A small synthetic differential-drive world for the TurtleBot-style system test.

Plain numpy, no rclpy: a walled room with seeded rectangular boxes, a 0.2 m-radius robot
with unicycle kinematics (step 0.1 s: 10 Hz) and a 360-beam lidar (angle_min -π, 1° apart,
range 0.12-8 m, REP 117: +inf for no return, a few NaN beams, 1 cm noise) cast against the
walls and boxes. Three scripted drivers, clearly different in how they use (v, ω), all driven
by the lidar only:

* ``WALL``: follows the wall on its right at 0.5 m (proportional ω on the right distance);
  turns left in place when something is ahead, drifts right when there is no wall beside it.
* ``CRASH``: drives straight at 0.25 m/s; when an obstacle is within 0.5 m ahead it turns
  left in place by about 90°, then goes straight again.
* ``WANDER``: random forward arcs and straight runs of random length, with stops; when
  blocked it backs up and turns right in place.

Used only when no recorded diff-drive bags are available (see test_turtlebot.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

BEAMS = 360
ANGLE_MIN = -math.pi
ANGLE_INCREMENT = 2 * math.pi / BEAMS
RANGE_MIN, RANGE_MAX = 0.12, 8.0
RADIUS = 0.2
DT = 0.1
ROOM = (0.0, 0.0, 8.0, 6.0)
BEAM_ANGLES = ANGLE_MIN + ANGLE_INCREMENT * np.arange(BEAMS)
STRATEGIES = ("WALL", "CRASH", "WANDER")


@dataclass
class World:
    """The room and its boxes (x_min, y_min, x_max, y_max), metres."""

    boxes: np.ndarray
    room: tuple[float, float, float, float] = ROOM

    def ranges(self, x: float, y: float, heading: float) -> np.ndarray:
        """Exact distances along every beam to the nearest wall or box."""
        dx, dy = np.cos(heading + BEAM_ANGLES), np.sin(heading + BEAM_ANGLES)
        x0, y0, x1, y1 = self.room
        with np.errstate(divide="ignore", invalid="ignore"):
            tx = np.where(dx > 0, (x1 - x) / dx, np.where(dx < 0, (x0 - x) / dx, np.inf))
            ty = np.where(dy > 0, (y1 - y) / dy, np.where(dy < 0, (y0 - y) / dy, np.inf))
            best = np.minimum(tx, ty)
            inv_x, inv_y = 1 / dx, 1 / dy
            for bx0, by0, bx1, by1 in self.boxes:
                ax, bx = (bx0 - x) * inv_x, (bx1 - x) * inv_x
                ay, by = (by0 - y) * inv_y, (by1 - y) * inv_y
                near = np.maximum(np.minimum(ax, bx), np.minimum(ay, by))
                far = np.minimum(np.maximum(ax, bx), np.maximum(ay, by))
                hit = (near <= far) & (near > 0)
                best = np.where(hit & (near < best), near, best)
        return best

    def clearance(self, x: float, y: float) -> float:
        """Distance from (x, y) to the nearest wall or box surface."""
        x0, y0, x1, y1 = self.room
        d = min(x - x0, x1 - x, y - y0, y1 - y)
        for bx0, by0, bx1, by1 in self.boxes:
            ex = max(bx0 - x, 0.0, x - bx1)
            ey = max(by0 - y, 0.0, y - by1)
            d = min(d, math.hypot(ex, ey))
        return d


def random_world(seed: int, n_boxes: int = 4) -> World:
    """A room with ``n_boxes`` seeded boxes (0.4-1.2 m sides), none over the start pose."""
    rng = np.random.default_rng(seed)
    boxes = []
    while len(boxes) < n_boxes:
        w, h = rng.uniform(0.4, 1.2, 2)
        bx, by = rng.uniform(0.8, ROOM[2] - 0.8 - w), rng.uniform(0.8, ROOM[3] - 0.8 - h)
        if bx < 2.0 and by < 2.0:                    # keep the start corner free
            continue
        boxes.append((bx, by, bx + w, by + h))
    return World(np.array(boxes))


@dataclass
class Driver:
    """A scripted strategy: ``command(ranges) -> (v, ω)``; deterministic for a seed."""

    strategy: str
    seed: int
    rng: np.random.Generator = field(init=False)
    timer: int = 0
    mode: tuple[float, float] = (0.2, 0.0)
    escape: list = field(default_factory=list)

    def __post_init__(self):
        self.rng = np.random.default_rng(self.seed)

    def command(self, ranges: np.ndarray) -> tuple[float, float]:
        def sector(lo: float, hi: float) -> float:
            a = np.degrees(BEAM_ANGLES)
            values = ranges[(a >= lo) & (a <= hi)]
            values = values[np.isfinite(values) & (values >= RANGE_MIN)]
            return float(values.min()) if values.size else math.inf

        front, right = sector(-25, 25), sector(-110, -70)
        if self.strategy == "WALL":
            if front < 0.6:
                return 0.0, 0.8
            if right > 1.2:
                return 0.2, -0.15                        # no wall: drift right to find one
            return 0.2, float(np.clip(1.5 * (0.5 - right), -0.6, 0.6))
        if self.strategy == "CRASH":
            if self.timer > 0:
                self.timer -= 1
                return 0.0, 0.8
            if front < 0.5:
                self.timer = 19                           # 20 steps at 0.8 rad/s: ~92°
                return 0.0, 0.8
            return 0.25, 0.0
        # WANDER
        if self.escape:
            return self.escape.pop(0)
        if front < 0.45:
            self.escape = [(-0.15, 0.0)] * 4 + [(0.0, -0.9)] * int(self.rng.integers(8, 16))
            return self.escape.pop(0)
        if self.timer <= 0:
            choice = self.rng.choice(4, p=[0.35, 0.25, 0.25, 0.15])
            self.mode = [(0.2, 0.0), (0.2, 0.5), (0.2, -0.5), (0.0, 0.0)][choice]
            self.timer = int(self.rng.integers(10, 40))
        self.timer -= 1
        return self.mode


@dataclass
class Run:
    """One recorded run: per step the lidar ranges and the (v, ω) command that answered."""

    ranges: np.ndarray          # (steps, 360), float32 as published
    commands: np.ndarray        # (steps, 2)
    collisions: int


def simulate(strategy: str, world_seed: int, steps: int, seed: int = 0) -> Run:
    """Run ``strategy`` for ``steps`` steps in ``random_world(world_seed)`` from (1, 1)."""
    world = random_world(world_seed)
    noise = np.random.default_rng([seed, world_seed, 1])
    driver = Driver(strategy, seed)
    x, y, heading = 1.0, 1.0, float(noise.uniform(0, 2 * math.pi))
    out_ranges, out_commands, collisions = [], [], 0
    for _ in range(steps):
        r = world.ranges(x, y, heading) + noise.normal(0, 0.01, BEAMS)
        r[r > RANGE_MAX] = math.inf
        r[noise.random(BEAMS) < 0.02] = math.nan
        r = r.astype(np.float32)
        v, w = driver.command(r)
        out_ranges.append(r)
        out_commands.append((v, w))
        nx, ny = x + v * math.cos(heading) * DT, y + v * math.sin(heading) * DT
        if world.clearance(nx, ny) > RADIUS:
            x, y = nx, ny
        else:
            collisions += 1
        heading = (heading + w * DT) % (2 * math.pi)
    return Run(np.array(out_ranges), np.array(out_commands), collisions)
