"""Declared, typed ROS parameters with one-line errors (shared by the nodes of the project).

A node layer helper (it imports rclpy; the core modules never do). Parameters are declared
with ``dynamic_typing`` and checked here, so ``-p rate_hz:=10`` (an integer on the command
line) is accepted for a float parameter, and a wrong type becomes one :class:`ParameterError`
line instead of rclpy's traceback.

One source of truth per node: a spec ``{name: (default, meaning)}`` (``PARAMETERS`` in the
node's module). :func:`declare_all` declares it (read-only: every parameter is read at
start-up, so ``ros2 param set`` is refused with a reason instead of "successful" and no
effect) and warns once about every override that names no declared parameter, with the
closest name; :func:`run_node` prints it for ``-h``/``--help`` without starting anything.
"""

from __future__ import annotations

import difflib
import math
import sys
import textwrap

from rcl_interfaces.msg import ParameterDescriptor

from roomba_sim.errors import LfoError


class ParameterError(LfoError, ValueError):
    """A node parameter has the wrong type or an invalid value."""


_TYPE_NAMES = {bool: "a boolean (true/false)", int: "an integer", float: "a number",
               str: "a string", list: "a list of strings"}
#: why a start-up parameter cannot be set at run time (shown by ``ros2 param describe``)
READ_ONLY_REASON = "read at start-up only; restart the node with -p NAME:=VALUE to change it"


def declare(node, name: str, default, description: str = "", read_only: bool = True):
    """Declare ``name`` with ``default`` (whose type is the parameter's type) and read it.

    A list default makes a string-array parameter (a plain string is split at commas).
    ``read_only`` (the default: the nodes read their parameters once, in ``__init__``) makes
    ``ros2 param set`` fail with "Trying to set a read-only parameter".
    """
    kind = type(default)
    node.declare_parameter(name, default, ParameterDescriptor(
        description=description, dynamic_typing=True, read_only=read_only,
        additional_constraints=READ_ONLY_REASON if read_only else ""))
    value = node.get_parameter(name).value
    if kind is list:
        if value is None:                            # -p "topics:=[]" leaves it unset
            return []
        if isinstance(value, str):
            return [v.strip() for v in value.split(",")]
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
            raise ParameterError(f"parameter {name!r} must be a list of strings, e.g. "
                                 f"-p \"{name}:=[a, b]\", got {value!r}")
        return list(value)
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
    """Declare every ``name: (default, description)`` of ``spec``; return name -> value.

    Then warn (once per name) about every override (``-p``, params file) that names no
    declared parameter, so a node must declare all its parameters in this one call.
    """
    values = {name: declare(node, name, default, description)
              for name, (default, description) in spec.items()}
    warn_unknown(node, list(spec))
    return values


def warn_unknown(node, names: list[str] | None = None) -> list[str]:
    """Warn about each override naming no parameter ``node`` declared, with the closest
    declared name or else ``names`` (the node's own, in spec order); return the unknown."""
    declared = list(node._parameters)
    unknown = [name for name in getattr(node, "_parameter_overrides", {})
               if name not in node._parameters]
    for name in unknown:
        close = difflib.get_close_matches(name, declared, n=1, cutoff=0.6)
        hint = (f" (did you mean {close[0]!r}?)" if close else
                f"; this node has {', '.join(names or declared)}")
        node.get_logger().warning(f"unknown parameter {name!r}{hint}; it is ignored")
    return unknown


def choice(name: str, value: str, choices) -> str:
    """The one of ``choices`` that ``value`` names (case-insensitive), else a
    :class:`ParameterError` listing them."""
    for option in choices:
        if str(value).lower() == str(option).lower():
            return option
    raise ParameterError(f"parameter {name!r} is {value!r}; choose one of "
                         f"{', '.join(choices)}")


def at_least(name: str, value, minimum, strict: bool = False):
    """``value`` if it is ≥ ``minimum`` (> when ``strict``), else a :class:`ParameterError`."""
    if value < minimum or (strict and value == minimum) or (
            isinstance(value, float) and math.isinf(value)):
        sign = ">" if strict else ">="
        raise ParameterError(f"parameter {name!r} is {value}; it must be finite and "
                             f"{sign} {minimum}")
    return value



class StopRequest:
    """The SIGINT handler while a node runs: Ctrl-C becomes a request to stop, which
    :func:`spin` answers at its loop's next turn, instead of a ``KeyboardInterrupt``.

    Python raises ``KeyboardInterrupt`` at whatever bytecode the main thread is running.
    Inside rclpy's executor that left a half-built ``Task`` (``'Task' object has no
    attribute '_exception'``, printed at exit by ``record``) and turned ``take_message`` into
    pybind11's ``RuntimeError: Unable to convert call argument '0'`` (a traceback and exit 1
    from ``strategy``), both seen in CI. Installed before ``rclpy.init``, so rclpy's own
    handler first wakes the executor, then calls this one; the guard condition then ends
    the wait that follows.
    """

    def __init__(self) -> None:
        self.requested = False
        self.guard = None

    def __call__(self, signum, frame) -> None:
        self.requested = True
        guard = self.guard
        if guard is not None:
            try:
                guard.trigger()
            except Exception:      # noqa: BLE001  (the node is being destroyed: nothing waits)
                pass

    def attach(self, node) -> None:
        """Wake ``node``'s executor on a request (a guard condition with no work)."""
        self.guard = node.create_guard_condition(lambda: None)


def spin(node, future=None, stop: StopRequest | None = None) -> None:
    """Spin ``node`` on the SingleThreadedExecutor until ``stop`` is requested (SIGINT), the
    context shuts down (SIGTERM), or ``future`` completes, if given.

    (rclpy's experimental EventsExecutor was tried: in these wheels it busy-loops with a
    timer, ignores SIGTERM and refuses guard conditions, which the SIGINT wake-up uses, so it
    is not used; docs/diff_drive.md, Bench.)
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException

    executor = rclpy.get_global_executor()
    executor.add_node(node)
    if future is not None:
        future.add_done_callback(lambda _: executor.wake())
    try:
        while node.context.ok() and not (stop is not None and stop.requested):
            if future is None:
                executor.spin_once()
            elif future.done():
                break
            else:
                executor.spin_once_until_future_complete(future)
    except RuntimeError:
        # SIGTERM shut the context down while the executor was building its wait set:
        # rclpy raises RCLError ("the given context is not valid") instead of
        # ExternalShutdownException. Report it as the shutdown it is (the node exits 0).
        if node.context.ok():
            raise
        raise ExternalShutdownException() from None
    finally:
        executor.remove_node(node)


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


def logger_name(name: str, args=None) -> str:
    """The logger name rcl gives node ``name`` (``robot1.recognize`` under
    ``-r __ns:=/robot1``), from the remappings on the command line: for errors raised before
    the node exists."""
    argv = list(sys.argv if args is None else args)
    namespace = ""
    ros = False
    for i, arg in enumerate(argv):
        if arg == "--ros-args":
            ros = True
        elif arg == "--":
            ros = False
        elif ros and arg in ("-r", "--remap") and i + 1 < len(argv):
            rule = argv[i + 1]
            if ":__" in rule.split(":=")[0]:          # node-specific: NODE:__ns:=...
                target, rule = rule.split(":", 1)
                if target != name:
                    continue
            if rule.startswith("__ns:="):
                namespace = rule.removeprefix("__ns:=")
            elif rule.startswith("__node:=") or rule.startswith("__name:="):
                name = rule.split(":=", 1)[1]
    parts = [p for p in namespace.split("/") if p]
    return ".".join([*parts, name])


def _user_args(args) -> list[str]:
    """The arguments before ``--ros-args`` (``args`` as ``sys.argv``: program name first)."""
    argv = list(sys.argv if args is None else args)[1:]
    return argv[:argv.index("--ros-args")] if "--ros-args" in argv else argv


def _shown(value) -> str:
    """A default as it is typed on the command line."""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, list):
        return "[" + ", ".join(v or "''" for v in value) + "]"
    return "''" if value == "" else str(value)


def help_text(package: str, name: str, spec: dict[str, tuple], description: str = "",
              example: str = "") -> str:
    """The ``--help`` of a node: usage, what it does, its parameters, an example."""
    rows = [(key, _shown(value), meaning) for key, (value, meaning) in spec.items()]
    width = max((len(key) for key, _, _ in rows), default=0)
    dwidth = max((len(default) for _, default, _ in rows), default=0)
    lines = [f"usage: ros2 run {package} {name} [-h] [--ros-args [-p NAME:=VALUE]... "
             f"[--params-file FILE] [-r FROM:=TO]...]", ""]
    if description:
        text = description.strip()
        lines += textwrap.wrap(text[:1].upper() + text[1:], 99) + [""]
    lines.append("parameters (NAME, default, meaning; read at start-up, so `ros2 param set` "
                 "is refused):")
    indent = 6 + width + dwidth
    for key, default, meaning in rows:
        wrapped = textwrap.wrap(meaning, max(40, 99 - indent)) or [""]
        lines.append(f"  {key:<{width}}  {default:<{dwidth}}  {wrapped[0]}")
        lines += [" " * indent + more for more in wrapped[1:]]
    example = example or (f"ros2 run {package} {name} --ros-args " + " ".join(
        f"-p {k}:={d}" for k, d, _ in [r for r in rows if r[1] != "''"][:2]))
    lines += ["", "example:", f"  {example}",
              "", "Ctrl-C or SIGTERM stops it cleanly (exit code 0; bad input: one line, "
              "exit code 2)."]
    return "\n".join(lines)


def run_node(name: str, make_node, args=None, until=None, finish=None,
             parameters: dict[str, tuple] | None = None, example: str = "") -> int:
    """The ``main()`` of every node: init (bad ``--ros-args`` -> one line), build the node,
    spin (until the future ``until(node)`` completes, if given), and always shut down.

    ``-h``/``--help`` (before any ``--ros-args``) prints :func:`help_text` of ``parameters``
    (the spec the node declares) and ``example``, and returns 0 without initialising ROS.
    Bad input (:class:`LfoError`) is one ``[ERROR]`` line and exit code 2; SIGINT (a
    :class:`StopRequest`) and SIGTERM (``ExternalShutdownException``) are a clean exit 0.
    ``finish(node)`` runs before the node is destroyed (e.g. to close a bag or log a summary).
    """
    user_args = _user_args(args)
    if "-h" in user_args or "--help" in user_args:
        module = sys.modules.get(getattr(make_node, "__module__", ""))
        doc = (getattr(module, "__doc__", "") or "").strip().split("\n\n")[0]
        doc = doc.split(": ", 1)[-1] if doc.startswith("``ros2 run") else doc
        package = getattr(make_node, "__module__", name).split(".")[0]
        print(help_text(package, name, parameters or {}, " ".join(doc.split()), example))
        return 0
    import signal

    stop = StopRequest()
    previous_handler = signal.signal(signal.SIGINT, stop)   # before rclpy.init: it chains
    try:
        if not init(name, args):
            return 2
        return _run(name, args, make_node, until, finish, stop)
    finally:
        signal.signal(signal.SIGINT, previous_handler)


def _run(name: str, args, make_node, until, finish, stop: StopRequest) -> int:
    """:func:`run_node` once ``rclpy.init`` succeeded: build, spin, finish, shut down."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    node, code = None, 0
    try:
        node = make_node()
        stop.attach(node)
        spin(node, until(node) if until else None, stop)
    except LfoError as exc:
        logger = node.get_logger() if node is not None else rclpy.logging.get_logger(
            logger_name(name, args))
        logger.error(str(exc))
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        # SIGINT/SIGTERM between rclpy.init and the node's creation: rclpy raises RCLError
        # ("the given context is not valid") from Node.__init__; it is the shutdown it is.
        if rclpy.ok():
            raise
    finally:
        if node is not None:
            if finish is not None:
                finish(node)
            stop.guard = None
            node.destroy_node()
        rclpy.try_shutdown()
    return code
