"""The worlds the ``sim`` node can run (``world:=grid|diff_drive``), behind one interface.

Plain Python (no rclpy): the node keeps the ROS side (modes, stamps, topics) and asks its
world for the scan layout, the ranges, the pose, how a ``cmd_vel`` message becomes a command,
how a command steps the robot, and the occupancy grid.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from roomba_sim import diff_drive as dd
from roomba_sim.commands import twist_to_action
from roomba_sim.sensors import (
    SIM_ANGLE_INCREMENT,
    SIM_ANGLE_MIN,
    SIM_RANGE_MAX,
    SIM_RANGE_MIN,
    ObservationError,
    grid_ranges,
)
from roomba_sim.world import load_map, random_map

WORLDS = ("grid", "diff_drive")


class GridSimWorld:
    """The grid world of :mod:`roomba_sim.world` (4 beams; a command is a grid action)."""

    scan_layout = (SIM_ANGLE_MIN, SIM_ANGLE_MIN + 3 * SIM_ANGLE_INCREMENT, SIM_ANGLE_INCREMENT,
                   SIM_RANGE_MIN, SIM_RANGE_MAX)
    has_obstacle_bits = True

    def __init__(self, map_name: str, seed: int, obstacles: int):
        self.grid = random_map(seed, obstacles) if map_name == "random" else load_map(map_name)
        self.row, self.col = self.grid.start
        self.collisions = 0

    def describe(self) -> str:
        return f"map {self.grid.name}, start (row {self.row}, col {self.col})"

    def parse(self, msg):
        """A grid action; raises ObservationError (NaN, or zero: no motion)."""
        return twist_to_action(msg)

    def step(self, command) -> None:
        if command is not None:
            self.row, self.col = self.grid.step(self.row, self.col, command)

    def ranges(self) -> list[float]:
        return grid_ranges(self.grid, self.row, self.col)

    def obstacle_bits(self) -> int:
        return self.grid.percept(self.row, self.col)

    def pose(self) -> tuple[float, float, float]:
        return float(self.col), float(self.grid.shape[0] - 1 - self.row), 0.0

    def occupancy(self) -> tuple[np.ndarray, float, tuple[float, float]]:
        """(rows from the bottom, resolution, origin) of the map topic."""
        return self.grid.occupied[::-1], 1.0, (-0.5, -0.5)


class DiffDriveSimWorld:
    """The continuous world of :mod:`roomba_sim.diff_drive` run by IR-SIM (``backend:=irsim``)
    or by the vectorised engine with one robot (``backend:=numpy``, the same runs)."""

    scan_layout = (dd.ANGLE_MIN, dd.ANGLE_MAX, dd.ANGLE_INCREMENT, dd.RANGE_MIN, dd.RANGE_MAX)
    has_obstacle_bits = False

    def __init__(self, seed: int, obstacles: int, backend: str = "irsim", start: str = ""):
        world = dd.random_world(seed, obstacles)
        self.world = dataclasses.replace(world, start=dd.parse_start(start, world, seed))
        self.backend = backend
        if backend == "irsim":
            from roomba_sim.irsim_world import IrSimWorld
            self.sim = IrSimWorld(self.world, seed=seed)
        else:
            self.sim = dd.BatchEngine([self.world])
        self.collided = False
        self.speculation: tuple | None = None     # (command, checkpoint, collided)
        self.speculated = self.speculation_hits = 0
        self._commit()

    @property
    def collisions(self) -> int:
        return self._collisions

    @property
    def can_speculate(self) -> bool:
        """IR-SIM steps can be taken ahead and undone (:meth:`speculate`); the vectorised
        engine is fast enough not to need it."""
        return self.backend == "irsim"

    def describe(self) -> str:
        x, y, theta = self.pose()
        return (f"world {self.world.name} ({len(self.world.obstacles)} obstacles, "
                f"{self.backend}), start ({x:g}, {y:g}, {theta:g})")

    def parse(self, msg) -> tuple[float, float]:
        """(linear.x, angular.z) of a Twist/TwistStamped; raises ObservationError on NaN."""
        twist = getattr(msg, "twist", msg)
        v, w = float(twist.linear.x), float(twist.angular.z)
        if not (math.isfinite(v) and math.isfinite(w)):
            raise ObservationError("command velocity is NaN or infinite; ignoring it")
        return v, w

    def step(self, command) -> None:
        v, w = command if command is not None else (0.0, 0.0)
        pending, self.speculation = self.speculation, None
        if pending is not None and pending[0] == (v, w):
            self.collided = pending[2]             # the step is already taken
            self.speculation_hits += 1
        else:
            if pending is not None:
                self.sim.restore(pending[1])
            self.collided = self._engine_step(v, w)
        self._commit()

    def speculate(self, command) -> None:
        """Take the next step now, assuming it will be ``command`` (IR-SIM only), so the sim
        can step while the strategy's answer is on its way. :meth:`step` with the same command
        then costs nothing; with another, it undoes this step and takes that one: either way
        it equals a step taken from the committed state. ``pose``/``ranges``/``collisions``
        stay those of the committed step until then."""
        if not self.can_speculate or self.speculation is not None:
            return
        v, w = command if command is not None else (0.0, 0.0)
        saved = self.sim.checkpoint()
        self.speculation = ((v, w), saved, self._engine_step(v, w))
        self.speculated += 1

    def _engine_step(self, v: float, w: float) -> bool:
        if self.backend == "irsim":
            return self.sim.step(v, w)
        return bool(self.sim.step(np.array([v]), np.array([w]))[0])

    def _commit(self) -> None:
        """Read the state just stepped to: what pose/ranges/collisions report."""
        r = self.sim.ranges() if self.backend == "irsim" else self.sim.ranges()[0]
        self._ranges = dd.to_rep117(r)
        p = self.sim.pose if self.backend == "irsim" else self.sim.pose[0]
        self._pose = float(p[0]), float(p[1]), float(p[2])
        self._collisions = int(np.sum(self.sim.collisions))

    def ranges(self) -> np.ndarray:
        return self._ranges

    def pose(self) -> tuple[float, float, float]:
        return self._pose

    def occupancy(self) -> tuple[np.ndarray, float, tuple[float, float]]:
        t = dd.WALL_THICKNESS
        return dd.occupancy(self.world, 0.1), 0.1, (-t, -t)
