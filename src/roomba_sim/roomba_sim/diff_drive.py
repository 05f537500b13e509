"""The continuous world: a differential-drive Roomba with a 360° lidar in a walled room.

Plain Python + numpy (no rclpy, no IR-SIM): the world's geometry, and :class:`BatchEngine`,
a vectorised simulator of many robots at once (each in its own world) used by the
experiments. :mod:`roomba_sim.irsim_world` runs the same world through IR-SIM for the ROS
node; ``test_diff_drive.py`` checks that the two agree (same poses, same ranges).

World (map frame, REP 103, metres): the room is ``[0, 30] × [0, 20]`` (x east, y north),
closed by four 0.2 m walls just outside it, with ``obstacles`` axis-aligned rectangles
(sides 0.5–2.5 m) placed at random by ``seed`` (none within 1.5 m of the start). The robot
is a disc of radius 0.2 m starting at (1, 19) facing east, like the grid robot's top-left
start. Every rectangle is ``(x0, y0, x1, y1)``; walls come first.

Robot: a differential drive commanded by (linear.x v, angular.z ω), integrated by
Euler steps of 0.1 s as IR-SIM does (x += v cos θ dt, y += v sin θ dt, θ += ω dt wrapped to
[-π, π)), v clipped to [-1, 1] m/s and ω to [-2, 2] rad/s. **Collisions**: when the robot
after a step overlaps a wall or obstacle the step's translation is undone and its rotation
kept (a bumper stops the wheels; turning in place barely changes the footprint), and the step
is counted as a collision. The footprint is IR-SIM's: the 64-gon inscribed in the disc
(shapely's ``Point.buffer``), vertex k at heading θ + kπ/32; touching counts.

Lidar: 360 beams, 1° apart, beam ``i`` at ``-π + i°`` (beam 180 straight ahead), ranges
0.1–8 m, in the robot frame (REP 117 in the ROS message: ``+inf`` for no return within 8 m).
Ranges are rounded to ``RANGE_RESOLUTION`` (1/64 m, about 1.6 cm, within a low-cost 2D
lidar's accuracy; a power of two keeps the float32 mantissas short), which
also makes the recorded bags compress well.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from roomba_sim.errors import MapError

ROOM_WIDTH = 30.0      # x, metres
ROOM_HEIGHT = 20.0     # y, metres
WALL_THICKNESS = 0.2
ROBOT_RADIUS = 0.2
STEP_TIME = 0.1
START = (1.0, 19.0, 0.0)
START_CLEARANCE = 1.5
DEFAULT_OBSTACLES = 25
OBSTACLE_SIDES = (0.5, 2.5)
V_LIMIT = 1.0
W_LIMIT = 2.0
N_BEAMS = 360
ANGLE_INCREMENT = math.radians(1.0)
ANGLE_MIN = -math.pi
ANGLE_MAX = ANGLE_MIN + (N_BEAMS - 1) * ANGLE_INCREMENT
RANGE_MIN = 0.1
RANGE_MAX = 8.0
RANGE_RESOLUTION = 1 / 64
#: Beam angles in the robot frame, beam i at -π + i°.
BEAM_ANGLES = ANGLE_MIN + ANGLE_INCREMENT * np.arange(N_BEAMS)
#: The six training worlds' seeds (like the grid's six training maps).
TRAINING_SEEDS = (101, 102, 103, 104, 105, 106)


@dataclass(frozen=True)
class World:
    """A room: ``rects`` (K, 4) of (x0, y0, x1, y1), the 4 walls first, then obstacles."""

    rects: np.ndarray
    name: str = "world"
    start: tuple[float, float, float] = START

    @property
    def obstacles(self) -> np.ndarray:
        return self.rects[4:]


def wall_rects() -> np.ndarray:
    """The four walls just outside the room ``[0, W] × [0, H]``."""
    t, w, h = WALL_THICKNESS, ROOM_WIDTH, ROOM_HEIGHT
    return np.array([[-t, -t, w + t, 0.0], [-t, h, w + t, h + t],
                     [-t, 0.0, 0.0, h], [w, 0.0, w + t, h]])


def random_world(seed: int, obstacles: int = DEFAULT_OBSTACLES) -> World:
    """The room with ``obstacles`` random rectangles (they may overlap each other and touch
    the walls, never the start's 1.5 m clearance)."""
    if not 0 <= obstacles <= 200:
        raise MapError(f"obstacles={obstacles} is out of range; choose 0 to 200")
    rng = np.random.default_rng([int(seed), 9])
    out = []
    sx, sy, _ = START
    while len(out) < obstacles:
        w, h = rng.uniform(*OBSTACLE_SIDES, size=2)
        x0 = rng.uniform(0.0, ROOM_WIDTH - w)
        y0 = rng.uniform(0.0, ROOM_HEIGHT - h)
        rect = np.round([x0, y0, x0 + w, y0 + h], 2)
        if rect_distance(rect[None], sx, sy)[0] > START_CLEARANCE:
            out.append(rect)
    rects = np.concatenate([wall_rects(), np.array(out).reshape(-1, 4)])
    return World(rects=rects, name=f"diff_{seed}")


def training_worlds() -> list[World]:
    """The six seeded training worlds (``TRAINING_SEEDS``)."""
    return [random_world(s) for s in TRAINING_SEEDS]


#: the least distance of a random start pose from every wall and obstacle (m)
RANDOM_START_CLEARANCE = 1.0


def random_start(world: World, rng: np.random.Generator,
                 clearance: float = RANDOM_START_CLEARANCE) -> tuple[float, float, float]:
    """A start pose in ``world`` at least ``clearance`` m from every rectangle (walls too),
    drawn uniformly over the room by rejection, with a uniform heading in [-π, π)."""
    for _ in range(10_000):
        x = float(rng.uniform(clearance, ROOM_WIDTH - clearance))
        y = float(rng.uniform(clearance, ROOM_HEIGHT - clearance))
        if rect_distance(world.rects, x, y).min() > clearance:
            return x, y, float(rng.uniform(-math.pi, math.pi))
    raise MapError(f"{world.name}: no free start pose {clearance:g} m from every obstacle")


def with_random_starts(worlds: Sequence[World], seed: int,
                       clearance: float = RANDOM_START_CLEARANCE) -> list[World]:
    """``worlds`` with seeded random start poses (:func:`random_start`, drawn in order from
    one generator seeded by ``seed``)."""
    rng = np.random.default_rng(seed)
    return [dataclasses.replace(w, start=random_start(w, rng, clearance)) for w in worlds]


#: the seed stream of the sim node's ``start:=random`` pose (its world seed, this)
START_POSE_STREAM = 29


def parse_start(text: str, world: World, seed: int = 0) -> tuple[float, float, float]:
    """A start pose for ``world`` from the sim node's ``start`` parameter: ``""`` the world's
    own (:data:`START`), ``"random"`` a :func:`random_start` seeded by ``seed``, or
    ``"X,Y,YAW"`` (metres, metres, radians, in the map frame). Raises :class:`MapError`
    with one line for anything else, or a pose whose footprint is outside the room or
    overlaps an obstacle."""
    text = str(text).strip()
    if not text:
        return tuple(float(v) for v in world.start)
    if text.lower() == "random":
        return random_start(world, np.random.default_rng([int(seed), START_POSE_STREAM]))
    try:
        x, y, theta = (float(v) for v in text.split(","))
    except ValueError:
        raise MapError(f"start {text!r} is not '', 'random' or 'X,Y,YAW' (m, m, rad), e.g. "
                       f"'5.0,10.0,1.57'") from None
    if not all(math.isfinite(v) for v in (x, y, theta)):
        raise MapError(f"start {text!r}: every number must be finite")
    if not (ROBOT_RADIUS < x < ROOM_WIDTH - ROBOT_RADIUS
            and ROBOT_RADIUS < y < ROOM_HEIGHT - ROBOT_RADIUS):
        raise MapError(f"start ({x:g}, {y:g}) is outside the room [0, {ROOM_WIDTH:g}] x "
                       f"[0, {ROOM_HEIGHT:g}] m (the robot's {ROBOT_RADIUS:g} m radius "
                       f"included)")
    clear = float(rect_distance(world.rects, x, y).min())
    if clear <= ROBOT_RADIUS:
        raise MapError(f"start ({x:g}, {y:g}) puts the robot ({ROBOT_RADIUS:g} m radius) "
                       f"{'inside' if clear == 0 else f'{clear:.2f} m from'} a wall or "
                       f"obstacle of {world.name}; choose a free point")
    return x, y, float(wrap_to_pi(np.array([theta]))[0])


def rect_distance(rects: np.ndarray, x, y) -> np.ndarray:
    """Distance from point(s) (x, y) to rectangles (..., 4), broadcasting; 0 inside."""
    dx = np.maximum(np.maximum(rects[..., 0] - x, x - rects[..., 2]), 0.0)
    dy = np.maximum(np.maximum(rects[..., 1] - y, y - rects[..., 3]), 0.0)
    return np.hypot(dx, dy)


FOOTPRINT_VERTICES = 64


def footprint_overlaps(rects: np.ndarray, x: np.ndarray, y: np.ndarray,
                       theta: np.ndarray) -> np.ndarray:
    """Whether IR-SIM's footprint polygon at (x, y, θ) meets each rectangle (m, 4), by the
    separating axis theorem: the axes x, y and the 32 edge normals of the regular 64-gon."""
    k = np.arange(FOOTPRINT_VERTICES)
    vertex_angles = theta[:, None] + k * (2 * math.pi / FOOTPRINT_VERTICES)
    vx = x[:, None] + ROBOT_RADIUS * np.cos(vertex_angles)                  # (m, 64)
    vy = y[:, None] + ROBOT_RADIUS * np.sin(vertex_angles)
    overlap = ((vx.min(axis=1) <= rects[:, 2]) & (vx.max(axis=1) >= rects[:, 0])
               & (vy.min(axis=1) <= rects[:, 3]) & (vy.max(axis=1) >= rects[:, 1]))
    normals = theta[:, None] + (k[: FOOTPRINT_VERTICES // 2] + 0.5) * (
        2 * math.pi / FOOTPRINT_VERTICES)                                    # (m, 32)
    nx, ny = np.cos(normals), np.sin(normals)
    centre = x[:, None] * nx + y[:, None] * ny
    apothem = ROBOT_RADIUS * math.cos(math.pi / FOOTPRINT_VERTICES)
    corners_x = rects[:, [0, 2, 2, 0]][:, None, :]
    corners_y = rects[:, [1, 1, 3, 3]][:, None, :]
    projection = corners_x * nx[:, :, None] + corners_y * ny[:, :, None]   # (m, 32, 4)
    separated = ((projection.min(axis=2) > centre + apothem)
                 | (projection.max(axis=2) < centre - apothem)).any(axis=1)
    return overlap & ~separated


def wrap_to_pi(theta: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-π, π) exactly as IR-SIM's ``WrapToPi`` does."""
    return (theta + math.pi) % (2 * math.pi) - math.pi


def occupancy(world: World, resolution: float = 0.1) -> np.ndarray:
    """(rows, cols) bool raster of the room and its walls, ``[-0.2, 30.2] × [-0.2, 20.2]``
    (row 0 at y = -0.2), True where a rectangle covers a cell centre; for ``map`` and plots."""
    t = WALL_THICKNESS
    cols = round((ROOM_WIDTH + 2 * t) / resolution)
    rows = round((ROOM_HEIGHT + 2 * t) / resolution)
    xs = (np.arange(cols) + 0.5) * resolution - t
    ys = (np.arange(rows) + 0.5) * resolution - t
    occ = np.zeros((rows, cols), dtype=bool)
    for x0, y0, x1, y1 in world.rects:
        occ[np.ix_((ys >= y0) & (ys <= y1), (xs >= x0) & (xs <= x1))] = True
    return occ


def quantize(ranges: np.ndarray) -> np.ndarray:
    """Ranges rounded to ``RANGE_RESOLUTION``, clipped to [RANGE_MIN, RANGE_MAX] and made
    float32 values (as a LaserScan carries them), so a strategy reading the message and one
    reading the engine see the same numbers."""
    r = np.clip(np.round(ranges / RANGE_RESOLUTION) * RANGE_RESOLUTION, RANGE_MIN, RANGE_MAX)
    return r.astype(np.float32).astype(np.float64)


def to_rep117(ranges: np.ndarray) -> np.ndarray:
    """float32 ranges for a LaserScan: no return within RANGE_MAX is ``+inf`` (REP 117)."""
    out = np.asarray(ranges, dtype=np.float32).copy()
    out[np.asarray(ranges) >= RANGE_MAX] = np.inf
    return out


def scan_to_ranges(ranges, angle_min: float, angle_increment: float) -> np.ndarray:
    """The 360 ranges of a LaserScan as the strategies and alphabets read them: no return
    (``+inf``, beyond RANGE_MAX) and NaN read RANGE_MAX, ``-inf`` (closer than range_min)
    reads 0. Raises ObservationError unless the layout is this lidar's (360 beams, 1° apart
    from -π)."""
    from roomba_sim.sensors import ObservationError

    r = np.asarray(ranges, dtype=np.float64)
    if (r.size != N_BEAMS or abs(angle_increment - ANGLE_INCREMENT) > 1e-6
            or abs(angle_min - ANGLE_MIN) > 1e-3):
        raise ObservationError(f"scan has {r.size} beams {angle_increment:.4f} rad apart from "
                               f"{angle_min:.4f}; the diff-drive world needs {N_BEAMS} beams "
                               f"1 degree apart from -pi")
    r = np.where(np.isnan(r) | (r > RANGE_MAX), RANGE_MAX, r)
    return np.where(np.isneginf(r), 0.0, r)


class BatchEngine:
    """Many robots at once, robot ``i`` in ``worlds[i]``: kinematics, collisions and lidar.

    ``sense_range`` (default the lidar's 8 m) bounds the ray casting: beams are cast only
    against the rectangles within that distance, and any range beyond it reads RANGE_MAX. The
    experiments pass the longest distance their strategies and alphabet look at, which makes
    a step a few gathers over the 2-6 nearby rectangles instead of all of them. Ranges
    below ``sense_range`` are exact either way.
    """

    def __init__(self, worlds: list[World], sense_range: float = RANGE_MAX):
        n = len(worlds)
        k = max((len(w.rects) for w in worlds), default=4)
        self.rects = np.tile(_FAR, (n, k, 1))
        for i, w in enumerate(worlds):
            self.rects[i, : len(w.rects)] = w.rects
        self.sense_range = float(min(sense_range, RANGE_MAX))
        self.pose = np.array([w.start for w in worlds], dtype=np.float64).reshape(n, 3)
        self.collisions = np.zeros(n, dtype=np.int64)
        self._cos, self._sin = np.cos(BEAM_ANGLES), np.sin(BEAM_ANGLES)

    @property
    def n(self) -> int:
        return self.pose.shape[0]

    def colliding(self, x: np.ndarray, y: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """True where the robot at (x, y, θ) overlaps any rectangle."""
        near = rect_distance(self.rects, x[:, None], y[:, None]) <= ROBOT_RADIUS
        robots, rects = np.nonzero(near)          # the 64-gon lies inside the disc
        hit = np.zeros(len(x), dtype=bool)
        if robots.size:
            overlap = footprint_overlaps(self.rects[robots, rects], x[robots], y[robots],
                                         theta[robots])
            hit[robots[overlap]] = True
        return hit

    def step(self, v: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Advance every robot by one command; returns the collision flags of this step."""
        v = np.clip(np.asarray(v, dtype=np.float64), -V_LIMIT, V_LIMIT)
        w = np.clip(np.asarray(w, dtype=np.float64), -W_LIMIT, W_LIMIT)
        x, y, theta = self.pose.T
        nx = x + np.cos(theta) * v * STEP_TIME
        ny = y + np.sin(theta) * v * STEP_TIME
        new_theta = wrap_to_pi(theta + w * STEP_TIME)
        hit = self.colliding(nx, ny, new_theta)
        self.pose = np.stack([np.where(hit, x, nx), np.where(hit, y, ny), new_theta], axis=1)
        self.collisions += hit
        return hit

    def ranges(self) -> np.ndarray:
        """(n, 360) quantised ranges of every robot's lidar (RANGE_MAX: no return)."""
        x, y, theta = self.pose.T
        if self.n == 0:
            return np.zeros((0, N_BEAMS))
        c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
        dx = c * self._cos - s * self._sin                                  # (n, B)
        dy = s * self._cos + c * self._sin
        dx[np.abs(dx) < 1e-12] = 1e-12           # no division by zero; such a beam runs
        dy[np.abs(dy) < 1e-12] = 1e-12           # along an edge and hits it far or never
        ix, iy = 1.0 / dx, 1.0 / dy
        x, y = x[:, None], y[:, None]
        # the room's walls: the robot is always inside, so each beam leaves through one
        t = np.minimum(np.where(dx > 0, ROOM_WIDTH - x, -x) * ix,
                       np.where(dy > 0, ROOM_HEIGHT - y, -y) * iy)
        obstacles = self.rects[:, 4:]
        # only the (robot, obstacle) pairs within sense_range: a few per robot, not all K
        robots, rects = np.nonzero(rect_distance(obstacles, x, y) < self.sense_range)
        if robots.size:
            box = obstacles[robots, rects]                                  # (P, 4)
            px, py = x[robots], y[robots]                                   # (P, 1)
            pix, piy = ix[robots], iy[robots]                               # (P, B)
            a = (box[:, 0:1] - px) * pix
            b = (box[:, 2:3] - px) * pix
            t_near, t_far = np.minimum(a, b), np.maximum(a, b)
            a = (box[:, 1:2] - py) * piy
            b = (box[:, 3:4] - py) * piy
            np.maximum(t_near, np.minimum(a, b), out=t_near)
            np.minimum(t_far, np.maximum(a, b), out=t_far)
            miss = (t_far < t_near) | (t_far < 0.0)
            np.maximum(t_near, 0.0, out=t_near)
            t_near[miss] = np.inf
            first = np.flatnonzero(np.r_[True, robots[1:] != robots[:-1]])  # pairs by robot
            owners = robots[first]
            t[owners] = np.minimum(t[owners], np.minimum.reduceat(t_near, first, axis=0))
        q = quantize(t)
        q[q >= self.sense_range] = RANGE_MAX
        return q


_FAR = np.array([1e6, 1e6, 1e6 + 1, 1e6 + 1])      # padding rectangle: never near, never hit
