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
same stamp, whatever order the two arrive in and however many newer messages overtake it,
within ``pair_timeout`` seconds of its arrival; pairs are released in stamp order. A plain
command (Twist) is paired with the latest scan received before it; given the messages'
publication order (``order_ns``, e.g. DDS source timestamps), a command that overtook the scan
it answers (two topics, a busy receiver) waits up to ``pair_timeout`` for that scan instead of
being dropped. Unpaired, duplicated and late messages are counted in ``stats``, never silently
mixed in.
"""

from __future__ import annotations

import heapq
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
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

    Stamped mode: a scan waits for the command of its stamp, and a command for its scan, for
    up to ``pair_timeout`` seconds of ``clock`` (or of the ``now`` passed to each call),
    measured from its arrival; then it is given up (counted unpaired). The wait is not bounded
    by how many newer stamps arrive meanwhile, so one topic may run any distance ahead of the
    other. Complete pairs are released in stamp order, never past a message that is still
    waiting (so its partner can still be paired): only a partner that is truly missing
    delays output, and by at most ``pair_timeout``. Memory is bounded: when more than
    ``max_pending`` entries (waiting messages and complete pairs held behind them) are held,
    the oldest waiting message is given up (counted unpaired). ``None`` for either means no
    bound (the offline, whole-bag pairing of :func:`pair_by_stamp`).

    ``in_order`` (stamped mode): each topic arrives in stamp order, as one DDS writer's
    samples do (``recognize`` assumes it by default). Then a command's arrival gives up at
    once every scan stamped before it that still waits (its command would have come first:
    the driver skipped that scan), and a scan's every such command; without it one skipped
    scan holds every later pair back for ``pair_timeout`` (10 s), then releases them in one
    burst. A message that breaks the order only waits out ``pair_timeout`` as before.
    """

    stamped: bool = True
    pair_timeout: float | None = 10.0
    max_pending: int | None = 10_000
    in_order: bool = False
    clock: Callable[[], float] = time.monotonic
    stats: PairingStats = field(default_factory=PairingStats)

    def __post_init__(self):
        # stamped: stamp -> (percept, arrival) of a scan awaiting its command, and
        # stamp -> (action, arrival) of a command awaiting its scan
        self._scans: dict[int, tuple[int, float]] = {}
        self._commands: dict[int, tuple[int, float]] = {}
        self._waiting: list[int] = []               # min-heap of their stamps (lazy deletion)
        self._arrivals: deque[tuple[float, int]] = deque()   # (arrival, stamp), arrival order
        # in_order: stamps of waiting scans / commands in arrival order (lazy deletion)
        self._scan_order: deque[int] = deque()
        self._command_order: deque[int] = deque()
        self._ready: dict[int, Observation] = {}     # complete pairs held behind a waiting one
        self._ready_stamps: list[int] = []           # min-heap of the keys of _ready
        self._given_up: dict[int, bool] = {}         # recent stamps given up -> was a scan
        self._released_up_to: int | None = None
        self._latest: tuple[int, int] | None = None   # unstamped: (stamp, percept) of last scan
        self._latest_paired = True
        self._latest_order: int | None = None         # unstamped: its publication order
        # unstamped: (action, order, arrival) of commands that arrived before a scan
        # published before them: the scan they answer may still be on its way
        self._early: deque[tuple[int, int, float]] = deque()

    def reset(self) -> None:
        """Drop everything pending (e.g. after a gap in the stream); stats are kept."""
        stats = self.stats
        self.__post_init__()
        self.stats = stats

    @property
    def pending(self) -> int:
        """Entries held: messages waiting for their partner and complete pairs behind them."""
        return len(self._scans) + len(self._commands) + len(self._ready) + len(self._early)

    # -------------------------------------------------------------- input
    def add_scan(self, percept: int, stamp_ns: int, now: float | None = None,
                 order_ns: int | None = None) -> list[Observation]:
        """Feed one discretised scan received at ``now`` (default: ``clock()``); returns the
        observations that became complete. ``order_ns``: unstamped mode, its publication
        order (comparable with the commands')."""
        if not self.stamped:
            return self._add_unstamped_scan(percept, stamp_ns, order_ns)
        now = self.clock() if now is None else now
        if (stamp_ns in self._scans or stamp_ns in self._ready or self._is_released(stamp_ns)
                or self._given_up.get(stamp_ns)):
            self.stats.duplicate_scans += 1          # e.g. a lockstep sim's re-sent scan
            return self.expire(now)
        if stamp_ns in self._given_up:                # its command was given up already
            self.stats.late += 1
            return self.expire(now)
        command = self._commands.pop(stamp_ns, None)
        if command is not None:
            self._add_ready(Observation(stamp_ns, percept, command[0]))
        else:
            self._wait(self._scans, stamp_ns, percept, now)
            if self.in_order:
                self._scan_order.append(stamp_ns)
        if self.in_order:
            self._give_up_before(stamp_ns, self._command_order, self._commands)
        return self.expire(now)

    def add_command(self, action: int, stamp_ns: int | None = None, now: float | None = None,
                    order_ns: int | None = None) -> list[Observation]:
        """Feed one command (with its header stamp when stamped) received at ``now``;
        ``order_ns``: unstamped mode, its publication order (comparable with the scans')."""
        if not self.stamped or stamp_ns is None:
            return self._add_unstamped_command(action, now, order_ns)
        now = self.clock() if now is None else now
        given_up = self._given_up.get(stamp_ns)
        if stamp_ns in self._commands or stamp_ns in self._ready or given_up is False:
            self.stats.duplicate_commands += 1
            return self.expire(now)
        if self._is_released(stamp_ns) or given_up:
            self.stats.late += 1
            return self.expire(now)
        scan = self._scans.pop(stamp_ns, None)
        if scan is not None:
            self._add_ready(Observation(stamp_ns, scan[0], action))
        else:
            self._wait(self._commands, stamp_ns, action, now)
            if self.in_order:
                self._command_order.append(stamp_ns)
        if self.in_order:
            self._give_up_before(stamp_ns, self._scan_order, self._scans)
        return self.expire(now)

    def expire(self, now: float | None = None) -> list[Observation]:
        """Give up what waited ``pair_timeout`` s by ``now`` (or beyond ``max_pending``);
        return the complete pairs that are no longer held back. Call it on a timer too, so
        a lost last message does not hold the pairs before it for longer."""
        if self._early:
            now = self.clock() if now is None else now
            while self._early and (
                    (self.pair_timeout is not None
                     and self._early[0][2] <= now - self.pair_timeout)
                    or (self.max_pending is not None and self.pending > self.max_pending)):
                self._drop_early()
        if self.pair_timeout is not None:
            now = self.clock() if now is None else now
            oldest = now - self.pair_timeout
            arrivals = self._arrivals
            while arrivals:
                arrival, stamp = arrivals[0]
                holds = self._holds(arrival, stamp)
                if holds and arrival > oldest:
                    break
                arrivals.popleft()                    # paired meanwhile, or timed out
                if holds:
                    self._give_up(stamp)
        if self.max_pending is not None:
            while self.pending > self.max_pending and self._oldest_waiting() is not None:
                self._give_up(self._oldest_waiting())
        return self._release()

    def flush(self) -> list[Observation]:
        """End of stream: release every complete pair, count the rest as unpaired."""
        self.stats.unpaired_scans += len(self._scans)
        self.stats.unpaired_commands += len(self._commands)
        self._scans.clear()
        self._commands.clear()
        self._waiting.clear()
        self._arrivals.clear()
        out = self._release()
        while self._early:
            self._drop_early()
        if not self.stamped and self._latest is not None and not self._latest_paired:
            self.stats.unpaired_scans += 1
            self._latest_paired = True
        return out

    # --------------------------------------------------------- unstamped
    def _add_unstamped_scan(self, percept: int, stamp_ns: int, order: int | None
                            ) -> list[Observation]:
        if self._latest is not None and not self._latest_paired:
            self.stats.unpaired_scans += 1
        self._latest, self._latest_paired = (stamp_ns, percept), False
        self._latest_order = order
        # commands published before this scan never got one of their own: they answered
        # a scan that was already paired
        while self._early and order is not None and self._early[0][1] < order:
            self._drop_early()
        if not self._early:
            return []
        action = self._early.popleft()[0]         # the command that overtook this scan
        self._latest_paired = True
        self.stats.paired += 1
        return [Observation(stamp_ns, percept, action)]

    def _add_unstamped_command(self, action: int, now: float | None, order: int | None
                               ) -> list[Observation]:
        if order is not None and self._latest_order is not None and order < self._latest_order:
            self.stats.duplicate_commands += 1    # it answered a scan before the latest one
            return []
        # every early command was published after the latest scan (so this one too)
        if self._latest is not None and not self._latest_paired and not self._early:
            self._latest_paired = True
            self.stats.paired += 1
            return [Observation(self._latest[0], self._latest[1], action)]
        if order is None:                         # no publication order: nothing to wait for
            if self._latest is None:
                self.stats.unpaired_commands += 1
            else:
                self.stats.duplicate_commands += 1
            return []
        now = self.clock() if now is None else now
        self._early.append((action, order, now))
        return self.expire(now)

    def _drop_early(self) -> None:
        """A command that waited for a scan published before it, in vain."""
        self._early.popleft()
        if self._latest is None:
            self.stats.unpaired_commands += 1
        else:
            self.stats.duplicate_commands += 1

    # ------------------------------------------------------------ helpers
    def _is_released(self, stamp_ns: int) -> bool:
        return self._released_up_to is not None and stamp_ns <= self._released_up_to

    def _wait(self, waiting: dict, stamp_ns: int, value: int, now: float) -> None:
        waiting[stamp_ns] = (value, now)
        heapq.heappush(self._waiting, stamp_ns)
        if self.pair_timeout is not None:
            self._arrivals.append((now, stamp_ns))
        held = len(self._scans) + len(self._commands)
        if len(self._waiting) > 2 * held + 64:        # drop the lazily deleted entries
            self._waiting = sorted(set(self._scans) | set(self._commands))
        if len(self._arrivals) > 2 * held + 64:
            self._arrivals = deque(a for a in self._arrivals if self._holds(*a))

    def _holds(self, arrival: float, stamp_ns: int) -> bool:
        """Whether (arrival, stamp) is still a waiting message."""
        entry = self._scans.get(stamp_ns) or self._commands.get(stamp_ns)
        return entry is not None and entry[1] == arrival

    def _add_ready(self, observation: Observation) -> None:
        self._ready[observation.stamp_ns] = observation
        heapq.heappush(self._ready_stamps, observation.stamp_ns)

    def _oldest_waiting(self) -> int | None:
        waiting = self._waiting
        while waiting and waiting[0] not in self._scans and waiting[0] not in self._commands:
            heapq.heappop(waiting)
        return waiting[0] if waiting else None

    def _give_up(self, stamp_ns: int) -> None:
        if self._scans.pop(stamp_ns, None) is not None:
            self.stats.unpaired_scans += 1
            was_scan = True
        elif self._commands.pop(stamp_ns, None) is not None:
            self.stats.unpaired_commands += 1
            was_scan = False
        else:
            return                                    # paired meanwhile (lazy deletion)
        self._given_up[stamp_ns] = was_scan           # so its partner counts as late
        if len(self._given_up) > (self.max_pending or 10_000):
            del self._given_up[next(iter(self._given_up))]

    def _give_up_before(self, stamp_ns: int, order: deque[int], waiting: dict) -> None:
        """in_order: the partner topic has reached ``stamp_ns``; what of this topic waits
        with an earlier stamp will never be answered."""
        while order and (order[0] < stamp_ns or order[0] not in waiting):
            stale = order.popleft()
            if stale < stamp_ns:
                self._give_up(stale)

    def _release(self) -> list[Observation]:
        ready = self._ready_stamps
        if not ready:
            return []
        oldest_waiting = self._oldest_waiting()
        out = []
        while ready and (oldest_waiting is None or ready[0] < oldest_waiting):
            out.append(self._ready.pop(heapq.heappop(ready)))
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

    A fresh pairer without timeout or bound (the whole-bag pairing of ``read_traces``) takes
    :func:`_pair_whole_streams`, which gives the same observations, statistics and final
    state as feeding the events one by one, with numpy.
    """
    scans, commands = list(scans), list(commands)
    if _whole_stream_pairer(pairer):
        observations = _pair_whole_streams(scans, commands, pairer)
        if observations is not None:
            return observations
    return _pair_by_feeding(scans, commands, pairer)


def _pair_by_feeding(scans: list[tuple[int, int]], commands: list[tuple[int, int]],
                     pairer: ObservationPairer) -> list[Observation]:
    """:func:`pair_by_stamp` one event at a time (any pairer)."""
    events = sorted([(s, 0, v) for s, v in scans] + [(s, 1, v) for s, v in commands])
    observations: list[Observation] = []
    for stamp, kind, value in events:
        observations += (pairer.add_scan(value, stamp) if kind == 0
                         else pairer.add_command(value, stamp))
    return observations + pairer.flush()


def _whole_stream_pairer(pairer: ObservationPairer) -> bool:
    """A stamped pairer with no timeout, no bound, no order rule, holding nothing yet."""
    return (pairer.stamped and pairer.pair_timeout is None and pairer.max_pending is None
            and not pairer.in_order and pairer.pending == 0 and not pairer._waiting
            and not pairer._given_up and pairer._released_up_to is None)


def _stamp_groups(events: list[tuple[int, int]]):
    """(stamps, smallest value, count) per distinct stamp of (stamp, value) events, by stamp."""
    a = np.array(events, dtype=np.int64).reshape(-1, 2)
    a = a[np.lexsort((a[:, 1], a[:, 0]))]
    first = np.ones(len(a), dtype=bool)
    first[1:] = a[1:, 0] != a[:-1, 0]
    starts = np.flatnonzero(first)
    return a[starts, 0], a[starts, 1], np.diff(np.append(starts, len(a)))


def _pair_whole_streams(scans: list[tuple[int, int]], commands: list[tuple[int, int]],
                        pairer: ObservationPairer) -> list[Observation] | None:
    """What feeding every event in (stamp, kind, value) order to a fresh pairer without
    timeout or bound gives, computed per stamp (None: a stamp outside int64, feed instead).

    With nothing ever timed out, the events of one stamp decide it alone: its first scan
    (smallest percept) waits, its first command (smallest action) pairs with it; further
    scans of the stamp are duplicates; a stamp with scans only or commands only is unpaired
    at the flush and, waiting until then, holds back the release of every later pair. So a
    further command of a paired stamp is late (its pair was released) before the first
    unpaired stamp, and a duplicate (its pair still held) after it; further commands of an
    unpaired stamp are duplicates.
    """
    try:
        scan_t, scan_v, scan_n = _stamp_groups(scans)
        cmd_t, cmd_v, cmd_n = _stamp_groups(commands)
    except OverflowError:
        return None
    scan_paired = np.isin(scan_t, cmd_t, assume_unique=True)
    cmd_paired = np.isin(cmd_t, scan_t, assume_unique=True)
    unpaired = np.concatenate([scan_t[~scan_paired], cmd_t[~cmd_paired]])
    held = (cmd_t > unpaired.min()) if len(unpaired) else np.zeros(len(cmd_t), dtype=bool)
    extra = cmd_n - 1
    stats = pairer.stats
    stats.paired += int(scan_paired.sum())
    stats.unpaired_scans += int((~scan_paired).sum())
    stats.unpaired_commands += int((~cmd_paired).sum())
    stats.duplicate_scans += int((scan_n - 1).sum())
    stats.duplicate_commands += int(extra[~cmd_paired | held].sum())
    stats.late += int(extra[cmd_paired & ~held].sum())
    stamps = scan_t[scan_paired].tolist()
    if stamps:
        pairer._released_up_to = stamps[-1]
    return [Observation(t, x, y) for t, x, y in zip(stamps, scan_v[scan_paired].tolist(),
                                                   cmd_v[cmd_paired].tolist())]


def observations_to_trace(observations: Sequence[Observation],
                          alphabet: Alphabet | None = None) -> Trace:
    """The (x, y) arrays of a list of observations, over ``alphabet`` (default: grid)."""
    sizes = () if alphabet is None else (alphabet.n_percepts, alphabet.n_actions)
    return Trace(np.array([o.percept for o in observations], dtype=np.int64),
                 np.array([o.action for o in observations], dtype=np.int64), *sizes)
