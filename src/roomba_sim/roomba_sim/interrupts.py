"""Writes that a Ctrl-C must not cut in half.

Python raises ``KeyboardInterrupt`` at whatever bytecode the main thread is running when
SIGINT arrives. Inside ``record``'s bag writer that can be the middle of an MCAP chunk: the
bag is then closed after half a record, and the file is corrupt (seen once in a README test
under load: ``corrupt MCAP file near byte 46404``). Every executable runs with
:func:`deferring_sigint` as its SIGINT handler (:mod:`roomba_sim.launcher`); code inside
``with uninterrupted():`` gets the ``KeyboardInterrupt`` when the block is done, everything
else at once, as before. Without that handler (e.g. a script using the core), the block is
plain Python and a Ctrl-C interrupts as usual.
"""

from __future__ import annotations


class _Uninterrupted:
    """The context manager of :func:`uninterrupted` (a class: it runs once per message)."""

    depth = 0
    pending = False

    def __enter__(self) -> None:
        _Uninterrupted.depth += 1

    def __exit__(self, *exc) -> None:
        _Uninterrupted.depth -= 1
        if _Uninterrupted.pending and not _Uninterrupted.depth:
            _Uninterrupted.pending = False
            raise KeyboardInterrupt


_UNINTERRUPTED = _Uninterrupted()


def uninterrupted() -> _Uninterrupted:
    """``with uninterrupted():`` a SIGINT arriving inside is raised when the block ends."""
    return _UNINTERRUPTED


def deferring_sigint(signum, frame) -> None:
    """SIGINT handler: ``KeyboardInterrupt`` now, or at the end of an uninterrupted block."""
    if _Uninterrupted.depth:
        _Uninterrupted.pending = True
        return
    raise KeyboardInterrupt
