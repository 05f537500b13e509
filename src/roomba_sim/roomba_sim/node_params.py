"""Declared, typed ROS parameters with one-line errors (shared by the nodes of the project).

A node layer helper (it imports rclpy; the core modules never do). Parameters are declared
with ``dynamic_typing`` and checked here, so ``-p rate_hz:=10`` (an integer on the command
line) is accepted for a float parameter, and a wrong type becomes one :class:`ParameterError`
line instead of rclpy's traceback.
"""

from __future__ import annotations

import math

from rcl_interfaces.msg import ParameterDescriptor

from roomba_sim.errors import LfoError


class ParameterError(LfoError, ValueError):
    """A node parameter has the wrong type or an invalid value."""


_TYPE_NAMES = {bool: "a boolean (true/false)", int: "an integer", float: "a number",
               str: "a string"}


def declare(node, name: str, default, description: str = ""):
    """Declare ``name`` with ``default`` (whose type is the parameter's type) and read it."""
    kind = type(default)
    node.declare_parameter(name, default, ParameterDescriptor(
        description=description, dynamic_typing=True))
    value = node.get_parameter(name).value
    ok = (isinstance(value, bool) if kind is bool else
          isinstance(value, int) and not isinstance(value, bool) if kind is int else
          isinstance(value, (int, float)) and not isinstance(value, bool) if kind is float else
          True)
    if not ok or value is None:
        raise ParameterError(f"parameter {name!r} must be {_TYPE_NAMES[kind]}, got {value!r}")
    if kind is float:
        value = float(value)
        if math.isnan(value):
            raise ParameterError(f"parameter {name!r} must be a number, got NaN")
    elif kind is str:
        value = str(value) if not isinstance(value, (list, tuple)) else ",".join(map(str, value))
    return value


def declare_all(node, spec: dict[str, tuple]) -> dict:
    """Declare every ``name: (default, description)`` of ``spec``; return name -> value."""
    return {name: declare(node, name, default, description)
            for name, (default, description) in spec.items()}


def choice(name: str, value: str, choices) -> str:
    """``value`` if it is one of ``choices``, else a :class:`ParameterError` listing them."""
    if value not in choices:
        raise ParameterError(f"parameter {name!r} is {value!r}; choose one of "
                             f"{', '.join(choices)}")
    return value


def at_least(name: str, value, minimum, strict: bool = False):
    """``value`` if it is ≥ ``minimum`` (> when ``strict``), else a :class:`ParameterError`."""
    if value < minimum or (strict and value == minimum) or (
            isinstance(value, float) and math.isinf(value)):
        sign = ">" if strict else ">="
        raise ParameterError(f"parameter {name!r} is {value}; it must be finite and "
                             f"{sign} {minimum}")
    return value



def spin(node, future=None) -> None:
    """Spin ``node`` on the SingleThreadedExecutor (until ``future`` completes, if given).

    (rclpy's experimental EventsExecutor was tried: in these wheels it busy-loops with a
    timer and ignores SIGTERM, so it is not used.)
    """
    import rclpy

    if future is None:
        rclpy.spin(node)
    else:
        rclpy.spin_until_future_complete(node, future)
