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
    from rclpy.executors import ExternalShutdownException

    try:
        if future is None:
            rclpy.spin(node)
        else:
            rclpy.spin_until_future_complete(node, future)
    except RuntimeError:
        # SIGTERM/SIGINT shut the context down while the executor was building its wait
        # set: rclpy raises RCLError ("the given context is not valid") instead of
        # ExternalShutdownException. Report it as the shutdown it is (the node exits 0).
        if node.context.ok():
            raise
        raise ExternalShutdownException() from None


def init(name: str, args=None) -> bool:
    """``rclpy.init(args)``; on unparseable ``--ros-args`` (a malformed ``-p NAME:=VALUE``,
    a missing or broken ``--params-file``, an unknown ROS flag) log one ``[ERROR]`` line as
    ``name`` and return False instead of raising rclpy's ``RCLError`` with a traceback.
    (rcl itself may print one more line, ``Failed to parse global arguments``.)
    """
    import rclpy
    from rclpy.logging import get_logger

    try:
        rclpy.init(args=args)
    except RuntimeError as exc:       # RCLError, UnknownROSArgsError (both RuntimeError)
        text = str(exc).removeprefix("failed to initialize rcl: ").split(". Error:")[0]
        if type(exc).__name__ == "UnknownROSArgsError":
            text = f"unknown ROS arguments {text}"
        get_logger(name).error(f"cannot parse the command line: {text}; check the "
                               f"-p NAME:=VALUE (YAML values) and --params-file arguments")
        return False
    return True


def run_node(name: str, make_node, args=None, until=None, finish=None) -> int:
    """The ``main()`` of every node: init (bad ``--ros-args`` -> one line), build the node,
    spin (until the future ``until(node)`` completes, if given), and always shut down.

    Bad input (:class:`LfoError`) is one ``[ERROR]`` line and exit code 2; SIGINT and SIGTERM
    (``KeyboardInterrupt``/``ExternalShutdownException``) are a clean exit 0. ``finish(node)``
    runs before the node is destroyed (e.g. to close a bag or log a summary).
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException

    if not init(name, args):
        return 2
    node, code = None, 0
    try:
        node = make_node()
        spin(node, until(node) if until else None)
    except LfoError as exc:
        rclpy.logging.get_logger(name).error(str(exc))
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            if finish is not None:
                finish(node)
            node.destroy_node()
        rclpy.try_shutdown()
    return code
