"""The console-script entry points of every executable: Ctrl-C while Python is still
importing (rclpy, numpy, matplotlib: up to a second or more on a loaded machine) ends it as
Ctrl-C does later, with no ``KeyboardInterrupt`` traceback: exit code 130 for a tool, 0 for a
node (every node exits 0 on SIGINT).

``setup.py`` names ``PKG.entry:EXE`` (a module of :func:`guarded` wrappers) instead of the
tool's module, so the SIGINT handler below is installed before the heavy imports start. (Only
the console-script wrapper's own start-up, about 0.1 s, comes before it.)
"""

from __future__ import annotations

# First thing (only PKG.entry imports this module): the C module ``_signal``, since importing
# ``signal`` builds its enums, which on a loaded machine is itself a window for a Ctrl-C.
import _signal

_interrupted_code = 130


def _exit_interrupted(signum, frame):
    # Only active while the tool or node is imported, when nothing has started: exit at once.
    # An exception raised here can be caught by the module being imported and re-reported
    # (rclpy wraps a failed import of its C extension in a troubleshooting traceback, seen
    # once with a Ctrl-C 0.3 s after the start of `record`).
    import os
    import sys
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError, AttributeError):
            pass
    os._exit(_interrupted_code)


_signal.signal(_signal.SIGINT, _exit_interrupted)

import signal  # noqa: E402  (after the handler is in place)


def guarded(target: str, interrupted: int = 130):
    """A console-script function running ``"package.module:function"``: its import under
    :func:`_exit_interrupted` (exit code ``interrupted``), then the function with Python's
    usual SIGINT handling, except inside :func:`roomba_sim.interrupts.uninterrupted` blocks
    (the tools catch ``KeyboardInterrupt`` themselves; a node's ``rclpy.init`` wakes its
    executor, then hands the signal on to this handler)."""
    module_name, function = target.split(":")

    def entry() -> int:
        global _interrupted_code
        _interrupted_code = interrupted
        signal.signal(signal.SIGINT, _exit_interrupted)
        import importlib
        main = getattr(importlib.import_module(module_name), function)
        from roomba_sim.interrupts import deferring_sigint
        signal.signal(signal.SIGINT, deferring_sigint)
        try:
            return main() or 0
        except KeyboardInterrupt:          # before a tool's or rclpy's own handling began
            return interrupted

    entry.__name__ = entry.__qualname__ = function
    entry.__doc__ = (f"Run {target} (Ctrl-C during start-up: exit code {interrupted}, no "
                     f"traceback).")
    return entry

