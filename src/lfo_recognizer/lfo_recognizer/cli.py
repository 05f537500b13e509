"""Shared helpers for the command-line tools: one-line errors, progress bars, tables."""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence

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


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A GitHub-flavoured Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)
