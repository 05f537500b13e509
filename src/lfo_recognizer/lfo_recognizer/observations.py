"""The one observation pipeline: discretise sensors, pair each action with its observation.

Used alike by ``record → train`` (offline, from bags), ``recognize`` and ``clone`` (live), so a
model trained from a bag sees exactly what the live nodes see. Plain Python + numpy; message
objects are read by attribute only (no rclpy import), so anything shaped like a
``sensor_msgs/LaserScan`` or ``geometry_msgs/Twist`` works.

Discretising: an alphabet (:mod:`lfo_recognizer.alphabets`, ``grid`` by default) turns a scan
into a percept and a command into an action. The grid alphabet is ``discretize_scan`` and
``twist_to_action``: the percept's 4 obstacle bits (bit 0 up, 1 down, 2 left,
3 right, as in :mod:`roomba_sim.world`) come from the 90° sectors centred on π/2 (up), 3π/2
(down), π (left) and 0 (right) of the scan frame (REP 103: x forward/east, y left/north). A bit
is set when the minimum valid range in its sector is at most ``obstacle_range``. Per REP 117,
``-inf`` means an object closer than ``range_min`` (obstacle), ``+inf`` no return within range
(free), NaN and other readings outside [range_min, range_max] are invalid and ignored.

Pairing (``ObservationPairer``): a stamped command (TwistStamped) is paired with the scan of the
same stamp, whatever order the two arrive in; pairs are released in stamp order. A plain
command (Twist) is paired with the latest scan received before it. Unpaired, duplicated and
late messages are counted in ``stats``, never silently mixed in.
"""

from __future__ import annotations

import heapq
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from lfo_recognizer.alphabets import Alphabet
from lfo_recognizer.traces import Trace

# The discretiser and the velocity rule live in roomba_sim (the strategy and sim nodes need
# them, and roomba_sim must not import lfo_recognizer); re-exported here: ONE implementation.
from roomba_sim.commands import (  # noqa: E402,F401
    ACTION_VELOCITIES,
    twist_to_action,
    velocity_to_action,
)
from roomba_sim.sensors import (  # noqa: E402,F401
    DEFAULT_OBSTACLE_RANGE,
    SECTOR_CENTRES,
    ObservationError,
    discretize_ranges,
    discretize_scan,
)


def stamp_to_ns(stamp) -> int:
    """A ``builtin_interfaces/Time`` as integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


@dataclass(frozen=True)
class Observation:
    """One paired step: the percept x_t and the action y_t that answered it."""

    stamp_ns: int
    percept: int
    action: int


@dataclass
class PairingStats:
    """What the pairer could not pair, so nothing is silently mixed in."""

    paired: int = 0
    unpaired_scans: int = 0
    unpaired_commands: int = 0
    duplicate_scans: int = 0
    duplicate_commands: int = 0
    late: int = 0
    invalid: int = 0

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


@dataclass
class ObservationPairer:
    """Pairs scans (already discretised) with commands; see the module docstring.

    ``reorder_window``: in stamped mode, how many newer stamps (scans or commands) may arrive
    before a scan still waiting for its command, or a command still waiting for its scan, is
    given up on (counted as unpaired). Complete pairs are released in stamp order, never past
    a message that is still waiting (so a late partner can still be paired).
    """

    stamped: bool = True
    reorder_window: int = 32
    stats: PairingStats = field(default_factory=PairingStats)

    def __post_init__(self):
        self._scans: dict[int, int] = {}        # stamped: stamp -> percept awaiting a command
        self._commands: dict[int, int] = {}     # stamped: stamp -> action awaiting its scan
        self._ready: dict[int, Observation] = {}
        self._released_up_to: int | None = None
        self._newest: list[int] = []            # stamped: min-heap of the newest stamps seen
        self._newest_set: set[int] = set()
        self._latest: tuple[int, int] | None = None   # unstamped: (stamp, percept) of last scan
        self._latest_paired = True

    def reset(self) -> None:
        """Drop everything pending (e.g. after a gap in the stream); stats are kept."""
        stats = self.stats
        self.__post_init__()
        self.stats = stats

    # -------------------------------------------------------------- input
    def add_scan(self, percept: int, stamp_ns: int) -> list[Observation]:
        """Feed one discretised scan; returns the observations that became complete."""
        if not self.stamped:
            if self._latest is not None and not self._latest_paired:
                self.stats.unpaired_scans += 1
            self._latest, self._latest_paired = (stamp_ns, percept), False
            return []
        if stamp_ns in self._scans or stamp_ns in self._ready or self._is_released(stamp_ns):
            self.stats.duplicate_scans += 1
            return []
        if stamp_ns in self._commands:
            self._ready[stamp_ns] = Observation(stamp_ns, percept, self._commands.pop(stamp_ns))
        else:
            self._scans[stamp_ns] = percept
        return self._release(newest=stamp_ns)

    def add_command(self, action: int, stamp_ns: int | None = None) -> list[Observation]:
        """Feed one command (with its header stamp when stamped)."""
        if not self.stamped or stamp_ns is None:
            if self._latest is None:
                self.stats.unpaired_commands += 1
                return []
            if self._latest_paired:
                self.stats.duplicate_commands += 1
                return []
            self._latest_paired = True
            self.stats.paired += 1
            return [Observation(self._latest[0], self._latest[1], action)]
        if stamp_ns in self._commands or stamp_ns in self._ready:
            self.stats.duplicate_commands += 1
            return []
        if self._is_released(stamp_ns):
            self.stats.late += 1
            return []
        if stamp_ns in self._scans:
            self._ready[stamp_ns] = Observation(stamp_ns, self._scans.pop(stamp_ns), action)
        else:
            self._commands[stamp_ns] = action
        return self._release(newest=stamp_ns)

    def flush(self) -> list[Observation]:
        """End of stream: release every complete pair, count the rest as unpaired."""
        self.stats.unpaired_scans += len(self._scans)
        self.stats.unpaired_commands += len(self._commands)
        self._scans.clear()
        self._commands.clear()
        out = [self._ready.pop(s) for s in sorted(self._ready)]
        self.stats.paired += len(out)
        if out:
            self._released_up_to = out[-1].stamp_ns
        if not self.stamped and self._latest is not None and not self._latest_paired:
            self.stats.unpaired_scans += 1
            self._latest_paired = True
        return out

    # ------------------------------------------------------------ helpers
    def _is_released(self, stamp_ns: int) -> bool:
        return self._released_up_to is not None and stamp_ns <= self._released_up_to

    def _release(self, newest: int) -> list[Observation]:
        # remember the reorder_window newest distinct stamps; their oldest is the horizon
        if newest not in self._newest_set:
            if len(self._newest) < self.reorder_window:
                heapq.heappush(self._newest, newest)
                self._newest_set.add(newest)
            elif newest > self._newest[0]:
                self._newest_set.discard(heapq.heapreplace(self._newest, newest))
                self._newest_set.add(newest)
        if len(self._newest) >= self.reorder_window:
            # give up on messages that reorder_window newer stamps have overtaken
            horizon = self._newest[0]
            for stamp in [s for s in self._scans if s < horizon]:
                del self._scans[stamp]
                self.stats.unpaired_scans += 1
            for stamp in [s for s in self._commands if s < horizon]:
                del self._commands[stamp]
                self.stats.unpaired_commands += 1
        oldest_waiting = min(min(self._scans, default=newest + 1),
                             min(self._commands, default=newest + 1))
        out = []
        for stamp in sorted(self._ready):
            if stamp > oldest_waiting:
                break
            out.append(self._ready.pop(stamp))
        if out:
            self._released_up_to = out[-1].stamp_ns
            self.stats.paired += len(out)
        return out


def pair_by_stamp(scans: Iterable[tuple[int, int]], commands: Iterable[tuple[int, int]],
                  pairer: ObservationPairer) -> list[Observation]:
    """Offline, stamped: feed whole recorded streams to ``pairer`` in stamp order.

    With both streams at hand, a command pairs with its scan however far apart they were
    received (a lagging recorder may log commands hundreds of steps after their scans, beyond
    any live reorder window); each step's scan comes just before its command.
    """
    events = sorted([(s, 0, v) for s, v in scans] + [(s, 1, v) for s, v in commands])
    observations: list[Observation] = []
    for stamp, kind, value in events:
        observations += (pairer.add_scan(value, stamp) if kind == 0
                         else pairer.add_command(value, stamp))
    return observations + pairer.flush()


def observations_to_trace(observations: Sequence[Observation],
                          alphabet: Alphabet | None = None) -> Trace:
    """The (x, y) arrays of a list of observations, over ``alphabet`` (default: grid)."""
    sizes = () if alphabet is None else (alphabet.n_percepts, alphabet.n_actions)
    return Trace(np.array([o.percept for o in observations], dtype=np.int64),
                 np.array([o.action for o in observations], dtype=np.int64), *sizes)
