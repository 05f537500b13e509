"""The console-script entry points of every executable: Ctrl-C while Python is still
importing (rclpy, numpy, matplotlib: up to a second or more on a loaded machine) exits with
code 130 and no ``KeyboardInterrupt`` traceback, as Ctrl-C later does.

``setup.py`` names ``PKG.entry:EXE`` (a module of :func:`guarded` wrappers) instead of the
tool's module, so the SIGINT handler below is installed before the heavy imports start. (Only
the console-script wrapper's own start-up, about 0.1 s, comes before it.)
"""

from __future__ import annotations

import signal


def _exit_130(signum, frame):
    raise SystemExit(130)


signal.signal(signal.SIGINT, _exit_130)   # first: this module is imported by PKG.entry only


def guarded(target: str):
    """A console-script function running ``"package.module:function"``: its import under
    :func:`_exit_130`, then the function with Python's usual SIGINT handling (the tools catch
    ``KeyboardInterrupt`` themselves; a node's ``rclpy.init`` installs its own handler)."""
    module_name, function = target.split(":")

    def entry() -> int:
        signal.signal(signal.SIGINT, _exit_130)
        import importlib
        main = getattr(importlib.import_module(module_name), function)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        try:
            return main() or 0
        except KeyboardInterrupt:          # before a tool's or rclpy's own handling began
            return 130

    entry.__name__ = entry.__qualname__ = function
    entry.__doc__ = f"Run {target} (Ctrl-C during start-up: exit code 130, no traceback)."
    return entry

