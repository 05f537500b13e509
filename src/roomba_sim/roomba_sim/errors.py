"""The one error type the whole project raises for bad input.

Every module of ``roomba_sim``, ``lfo_recognizer`` and ``lfo_cloner`` reports bad user input
(malformed files, unknown names, inconsistent messages) with a subclass of :class:`LfoError`,
whose message is one line naming the problem and what to do about it.  Command-line tools
catch it, print it on stderr and exit non-zero; nodes log it and keep running where safe.
"""


class LfoError(Exception):
    """Base class of every error the project reports for bad input."""


class MapError(LfoError, ValueError):
    """A map file or map name is invalid."""
