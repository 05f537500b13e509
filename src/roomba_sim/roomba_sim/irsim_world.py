"""The continuous world of :mod:`roomba_sim.diff_drive` run by IR-SIM (PyPI ``ir-sim``, MIT).

IR-SIM does the kinematics, the lidar ray casting and the collision detection; this module
writes the world as an IR-SIM YAML file, runs it headless (matplotlib Agg, nothing opens a
window) and adds what IR-SIM lacks: walls at the room's edge (obstacles), the collision
handling of :mod:`roomba_sim.diff_drive` (undo the translation of a colliding step; IR-SIM's
``stop`` mode would freeze the robot for good, ``unobstructed`` lets it pass through), and
the range rounding to 1/64 m. IR-SIM spaces its beams ``angle_range / (number - 1)`` apart, so the
lidar's ``angle_range`` is 359° and its mounting is rotated by -0.5° to put beam i at -π + i°.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import tempfile

import numpy as np

from roomba_sim.diff_drive import (
    N_BEAMS,
    RANGE_MAX,
    RANGE_MIN,
    ROBOT_RADIUS,
    STEP_TIME,
    V_LIMIT,
    W_LIMIT,
    World,
    quantize,
)

_irsim = None


def _import_irsim():
    """Import IR-SIM quietly: it prints its matplotlib backend failures on import."""
    global _irsim
    if _irsim is None:
        import matplotlib
        matplotlib.use("Agg")
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            import irsim
        from loguru import logger
        logger.disable("irsim")           # its INFO lines and per-collision warnings
        _irsim = irsim
    return _irsim


def world_yaml(world: World) -> str:
    """The IR-SIM world file of ``world`` (YAML is JSON, so json.dumps writes it)."""
    import json

    x, y, theta = (float(v) for v in world.start)
    half = math.radians(0.5)
    doc = {
        "world": {"height": 20.0, "width": 30.0, "step_time": STEP_TIME,
                  "collision_mode": "unobstructed", "offset": [0.0, 0.0]},
        "robot": [{
            "kinematics": {"name": "diff"},
            "shape": {"name": "circle", "radius": ROBOT_RADIUS},
            "state": [x, y, theta],
            "vel_min": [-V_LIMIT, -W_LIMIT], "vel_max": [V_LIMIT, W_LIMIT],
            "sensors": [{"type": "lidar2d", "range_min": RANGE_MIN, "range_max": RANGE_MAX,
                         "angle_range": math.radians(N_BEAMS - 1), "number": N_BEAMS,
                         "offset": [0.0, 0.0, -half]}],
        }],
        "obstacle": [{"shape": {"name": "polygon",
                                "vertices": [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]},
                      "state": [0.0, 0.0, 0.0]}
                     for x0, y0, x1, y1 in world.rects.tolist()],
    }
    return json.dumps(doc)


class IrSimWorld:
    """One robot in ``world``, stepped by IR-SIM: ``step(v, w)``, ``ranges()``, ``pose``."""

    def __init__(self, world: World, seed: int = 0):
        irsim = _import_irsim()
        self.world = world
        fd, path = tempfile.mkstemp(suffix=".yaml", prefix="roomba_diff_")
        try:
            with os.fdopen(fd, "w") as f:
                f.write(world_yaml(world))
            with contextlib.redirect_stdout(io.StringIO()):
                self.env = irsim.make(path, headless=True, seed=seed)
        finally:
            os.unlink(path)
        self.robot = self.env.robot
        self.lidar = self.robot.lidar
        self.collisions = 0

    @property
    def pose(self) -> np.ndarray:
        return np.asarray(self.robot.state[:3, 0], dtype=np.float64).copy()

    def step(self, v: float, w: float) -> bool:
        """One 0.1 s step; returns True when it collided (and was undone)."""
        before = self.pose
        self.env.step([float(v), float(w)])
        if not self.robot.collision:
            return False
        after = self.pose
        self.robot.set_state([before[0], before[1], after[2]])
        self.robot.collision_flag = False
        self.robot.sensor_step()
        self.collisions += 1
        return True

    def checkpoint(self) -> tuple:
        """What :meth:`restore` needs to undo the steps taken after this call. IR-SIM has no
        snapshot of its own (a deep copy of the env would copy every obstacle's geometry), so
        this keeps what one of its steps changes, as of ir-sim 2.12 (the version pinned; the
        test of ``DiffDriveSimWorld.speculate`` compares stepping with and without undoing)."""
        robot, world = self.robot, self.env._world
        return (robot.state.copy(), robot._velocity.copy(), robot._drive_velocity.copy(),
                robot.collision_flag, list(robot.collision_obj), robot.arrive_flag,
                robot.stop_flag, len(robot.trajectory), world.count, self.collisions)

    def restore(self, saved: tuple) -> None:
        """Put the robot, the world clock and the collision count back as they were at
        :meth:`checkpoint`. The next :meth:`step` then equals a step taken from there: IR-SIM
        recomputes the geometry index, the lidar and the collision status at every step, and
        the kinematics read only the state (no noise, no acceleration limit in these worlds)."""
        robot, world = self.robot, self.env._world
        (state, velocity, drive_velocity, robot.collision_flag, collision_obj,
         robot.arrive_flag, robot.stop_flag, trajectory, count, self.collisions) = saved
        robot.set_state(state)
        robot._velocity, robot._drive_velocity = velocity, drive_velocity
        robot.collision_obj = collision_obj
        del robot.trajectory[trajectory:]
        world.count = count
        world.sampling = count % world.sample_steps == 0
        world._wp.time, world._wp.count = world.time, count

    def ranges(self) -> np.ndarray:
        """The 360 quantised ranges (RANGE_MAX: no return), beam i at -π + i°."""
        return quantize(np.asarray(self.lidar.range_data, dtype=np.float64))

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.env.end(0)
