"""Velocity commands <-> actions (plain Python, no rclpy).

Grid (``velocity_to_action``; ``lfo_recognizer.observations`` re-exports it): the dominant axis
of the planar linear velocity picks the move, REP 103 (+x east/right, +y north/up); ties go to
x. Action codes are those of :mod:`roomba_sim.world` (UP=0, DOWN=1, LEFT=2, RIGHT=3).

Differential drive (``diff_drive_action``): ``linear.x`` (v, m/s, + forward) and
``angular.z`` (ω, rad/s, + counter-clockwise = left) give one of :data:`DIFF_DRIVE_ACTIONS`.
A component whose magnitude is below its deadband counts as zero; exactly on the deadband
counts as moving. Stop is a symbol (never dropped); NaN/inf commands are invalid.
"""

from __future__ import annotations

import math

from roomba_sim.sensors import ObservationError
from roomba_sim.world import DOWN, LEFT, RIGHT, UP

DEFAULT_DEADBAND = 1e-3
#: The differential-drive actions, in code order.
DIFF_DRIVE_ACTIONS = ("stop", "forward", "backward", "turn_left", "turn_right", "forward_left",
                      "forward_right")
STOP, FORWARD, BACKWARD, TURN_LEFT, TURN_RIGHT, FORWARD_LEFT, FORWARD_RIGHT = range(7)
DEFAULT_LINEAR_DEADBAND = 0.02     # m/s
DEFAULT_ANGULAR_DEADBAND = 0.1     # rad/s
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


def diff_drive_action(linear_x: float, angular_z: float,
                      linear_deadband: float = DEFAULT_LINEAR_DEADBAND,
                      angular_deadband: float = DEFAULT_ANGULAR_DEADBAND) -> int:
    """The differential-drive action of (v, ω); see the module docstring.

    v ≤ -deadband is ``backward`` whatever ω; |v| < deadband is ``stop`` or a turn in place;
    v ≥ deadband is ``forward`` or a forward arc. Raises :class:`ObservationError` for NaN/inf.
    """
    if not (math.isfinite(linear_x) and math.isfinite(angular_z)):
        raise ObservationError("command velocity is NaN or infinite; ignoring it")
    if linear_x <= -linear_deadband:
        return BACKWARD
    turning = abs(angular_z) >= angular_deadband
    if linear_x < linear_deadband:
        if not turning:
            return STOP
        return TURN_LEFT if angular_z > 0 else TURN_RIGHT
    if not turning:
        return FORWARD
    return FORWARD_LEFT if angular_z > 0 else FORWARD_RIGHT
