"""Shared helpers for the command-line tools: one-line errors, argument types, tables."""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from roomba_sim.errors import LfoError


def run_tool(main: Callable[[Sequence[str] | None], int | None],
             argv: Sequence[str] | None = None) -> int:
    """Run a tool's main; bad input becomes one line on stderr and exit code 2."""
    prog = main.__module__.rsplit(".", 1)[-1]
    try:
        return int(main(argv) or 0)
    except LfoError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        return 0
    except Exception as exc:
        if interrupted(exc):     # Ctrl-C inside a C extension, re-raised as another error
            return 130
        raise


def write_json(path: Path, document: object) -> None:
    """Write ``document`` as indented JSON, or fail with one line (:class:`LfoError`)."""
    try:
        path.write_text(json.dumps(document, indent=1) + "\n")
    except OSError as exc:
        raise LfoError(f"cannot write {path} ({exc.strerror}); choose a writable path") from None


def interrupted(exc: BaseException) -> bool:
    """Whether ``exc`` comes from a ``KeyboardInterrupt`` (pybind11 turns one raised inside
    a call, e.g. ``rclpy.serialization.deserialize_message``, into a ``TypeError``)."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


class ArgumentParser(argparse.ArgumentParser):
    """argparse's parser, but a usage error is one line (``prog: error: ... (see prog
    --help)``) and exit code 2, like every other bad input, instead of the usage block."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def natural(text: str) -> int:
    """argparse type: an integer >= 0 (seeds, counts), checked before any work starts."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value} is negative; give an integer >= 0")
    return value


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0 (ranges in metres, durations)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"{text} must be a finite number > 0")
    return value


def any_case(choices: Sequence[str]) -> Callable[[str], str]:
    """argparse type: the one of ``choices`` that the argument names, in any letter case
    (``--learner dt`` is ``DT``); use with ``choices=choices``."""
    def convert(text: str) -> str:
        return next((c for c in choices if c.lower() == text.lower()), text)
    convert.__name__ = "choice"
    return convert


def output_file(suffixes: Sequence[str]) -> Callable[[str], Path]:
    """argparse type: a path to write whose suffix is one of ``suffixes`` and whose parent
    is a writable directory (or can be created), checked before any work starts."""
    def convert(text: str) -> Path:
        path = Path(text)
        if path.suffix.lower() not in suffixes:
            raise argparse.ArgumentTypeError(
                f"{text!r}: the file name must end in {' or '.join(suffixes)}")
        if path.is_dir():
            raise argparse.ArgumentTypeError(f"{text!r} is a directory; give a file name")
        return path
    convert.__name__ = "file name"
    return convert


def add_bag_arguments(parser: argparse.ArgumentParser, extra_topics: Sequence[str] = ()
                      ) -> None:
    """The options of every tool that reads bags: ``--scan-topic``, ``--cmd-topic`` (then
    ``--NAME-topic`` for each of ``extra_topics``), ``--obstacle-range`` and ``--alphabet``."""
    from lfo_recognizer.observations import DEFAULT_OBSTACLE_RANGE

    # a parser whose formatter adds the defaults itself gets none in the text
    shown = not issubclass(parser.formatter_class, argparse.ArgumentDefaultsHelpFormatter)

    def default(text: str) -> str:
        return f" (default: {text})" if shown else ""

    parser.add_argument("--scan-topic", default="scan",
                        help="sensor_msgs/LaserScan topic" + default("scan"))
    parser.add_argument("--cmd-topic", default="cmd_vel",
                        help="geometry_msgs/Twist or TwistStamped topic" + default("cmd_vel"))
    for name in extra_topics:
        parser.add_argument(f"--{name}-topic", default=name,
                            help=f"the {name} topic" + default(name))
    parser.add_argument("--obstacle-range", type=positive_float, default=DEFAULT_OBSTACLE_RANGE,
                        help="the grid alphabet's threshold: a sector reading at most this "
                             "many metres is an obstacle" + default("%(default)s"))
    parser.add_argument("--alphabet", default="grid", metavar="NAME_OR_FILE",
                        help="observation alphabet: grid, diff_drive or a YAML/JSON alphabet "
                             "file; a model's must match" + default("grid"))


def output_dir(text: str) -> Path:
    """argparse type: a directory to write into: existing, or creatable (not a file)."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} exists and is not a directory")
    parent = next((p for p in [path, *path.parents] if p.exists()), Path("."))
    if not parent.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r}: {parent} is not a directory")
    return path


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A GitHub-flavoured Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)
