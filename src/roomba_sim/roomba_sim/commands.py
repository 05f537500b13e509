"""Velocity commands <-> grid actions (plain Python, no rclpy).

The one rule (``lfo_recognizer.observations`` re-exports it): the dominant axis of the planar
linear velocity picks the move, REP 103 (+x east/right, +y north/up); ties go to x. Action
codes are those of :mod:`roomba_sim.world` (UP=0, DOWN=1, LEFT=2, RIGHT=3).
"""

from __future__ import annotations

import math

from roomba_sim.sensors import ObservationError
from roomba_sim.world import DOWN, LEFT, RIGHT, UP

DEFAULT_DEADBAND = 1e-3
#: Unit velocity (x, y) of each action, for publishing commands.
ACTION_VELOCITIES = {UP: (0.0, 1.0), DOWN: (0.0, -1.0), LEFT: (-1.0, 0.0), RIGHT: (1.0, 0.0)}


def velocity_to_action(linear_x: float, linear_y: float,
                       deadband: float = DEFAULT_DEADBAND) -> int:
    """The grid action of a planar velocity: its dominant axis (REP 103: +x east, +y north).

    Raises :class:`ObservationError` for NaN/inf or a command below ``deadband`` (no motion).
    """
    if not (math.isfinite(linear_x) and math.isfinite(linear_y)):
        raise ObservationError("command velocity is NaN or infinite; ignoring it")
    if max(abs(linear_x), abs(linear_y)) < deadband:
        raise ObservationError("command velocity is zero; it moves the robot nowhere")
    if abs(linear_x) >= abs(linear_y):
        return RIGHT if linear_x > 0 else LEFT
    return UP if linear_y > 0 else DOWN


def twist_to_action(twist, deadband: float = DEFAULT_DEADBAND) -> int:
    """The grid action of a ``geometry_msgs/Twist`` (or the ``twist`` of a TwistStamped)."""
    twist = getattr(twist, "twist", twist)
    return velocity_to_action(float(twist.linear.x), float(twist.linear.y), deadband)
