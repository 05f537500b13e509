"""Observation alphabets: how a laser scan and a velocity command become the symbols x and y.

An :class:`Alphabet` is data (a named preset or a small YAML/JSON file), written into every
model file and checked by the nodes, so a model is only ever used with the alphabet it was
trained on. Plain Python + numpy (no rclpy).

Percepts: N sectors of the scan frame (REP 103: 0 = forward, + counter-clockwise), each with a
centre, a width and ascending distance thresholds. A sector's *level* is the number of its
thresholds at or above its nearest valid reading (REP 117, as
:func:`roomba_sim.sensors.discretize_ranges`): 0 = nothing within the largest threshold, one
threshold = one bit "obstacle within t". The percept is the mixed-radix number
``x = Σ_i level_i · Π_{j<i} (levels_j)``, so |X| = Π (len(thresholds_i) + 1).

Actions: ``grid`` (the four map-frame moves of the dominant axis of ``linear.x``/``linear.y``,
:func:`roomba_sim.commands.velocity_to_action`; zero commands are dropped, as always) or
``diff_drive`` (:func:`roomba_sim.commands.diff_drive_action`: ``stop``, ``forward``,
``backward``, ``turn_left``, ``turn_right``, ``forward_left``, ``forward_right`` from
``linear.x`` and ``angular.z`` with deadbands; stop is a symbol, NaN/inf are invalid).

Presets:

* ``grid`` (default): the paper's 4 obstacle bits (sectors up/down/left/right = 90°, 270°,
  180°, 0°, 90° wide, threshold ``obstacle_range`` = 1 m) and the 4 grid moves: |X| = 16,
  |Y| = 4. Computed by the very functions the grid simulator and strategies use
  (``discretize_ranges``, ``velocity_to_action``): one implementation.
* ``diff_drive``: for a 0.2 m-radius differential-drive robot with a 360° lidar (TurtleBot,
  Create 3). Sectors ``front`` (0°, 60° wide, thresholds 0.5 and 1.0 m: "turn now" and
  "obstacle ahead", 1.5 and 4 s away at 0.2 m/s), ``left`` and ``right`` (±90°, 120° wide,
  0.6 m: a wall beside the robot, just beyond a wall-follower's usual 0.4–0.5 m), ``back``
  (180°, 60° wide, 0.5 m): |X| = 3·2·2·2 = 24. Actions: the 7 diff-drive bins with deadbands
  0.02 m/s and 0.1 rad/s (a heading correction below 0.1 rad/s is still ``forward``):
  |Y| = 7. Kept small on purpose: Model 3 has |X|²|Y| = 4032 states.

File format (YAML or JSON), e.g.::

    name: my_robot
    percepts:
      sectors:
        - {name: front, centre_deg: 0, width_deg: 60, thresholds: [0.5, 1.0]}
        - {name: left, centre_deg: 90, width_deg: 120, thresholds: [0.6]}
    actions: {kind: diff_drive, linear_deadband: 0.02, angular_deadband: 0.1,
              linear_speed: 0.2, angular_speed: 0.8}

``linear_speed``/``angular_speed`` are what a clone publishes for each action (e.g.
``forward_left`` = (linear_speed, +angular_speed)); grid actions have ``deadband`` only.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from roomba_sim.commands import (
    ACTION_VELOCITIES,
    DEFAULT_ANGULAR_DEADBAND,
    DEFAULT_DEADBAND,
    DEFAULT_LINEAR_DEADBAND,
    DIFF_DRIVE_ACTIONS,
    diff_drive_action,
    velocity_to_action,
)
from roomba_sim.errors import LfoError
from roomba_sim.sensors import (
    DEFAULT_OBSTACLE_RANGE,
    discretize_ranges,
    sector_membership,
    sector_minima,
)
from roomba_sim.world import ACTION_NAMES

ACTION_KINDS = ("grid", "diff_drive")
PRESETS = ("grid", "diff_drive")
#: distinct (beam count, angle_min, angle_increment) whose sector membership is memoised
_MEMBERSHIP_CACHE = 64
#: a beam this close (rad) to a sector edge is in the sector. LaserScan angles are float32, so
#: a beam meant to lie on an edge (e.g. -30° of a 1° scan from -180°) is up to ~3e-7 rad off
#: it, on either side depending on rounding; 1e-6 keeps such a beam in the sector either way.
#: (The grid layout keeps discretize_ranges's 1e-9, i.e. today's behaviour exactly.)
EDGE_TOLERANCE = 1e-6


class AlphabetError(LfoError, ValueError):
    """An alphabet spec is malformed, unknown, or does not match a model's."""


@dataclass(frozen=True)
class Sector:
    """One sector of the scan frame and its ascending distance thresholds (metres)."""

    name: str
    centre_deg: float
    width_deg: float
    thresholds: tuple[float, ...]

    @property
    def levels(self) -> int:
        return len(self.thresholds) + 1


@dataclass(frozen=True)
class ActionBins:
    """How a command becomes an action (``kind`` grid or diff_drive)."""

    kind: str
    deadband: float = DEFAULT_DEADBAND                   # grid: |v| below it is no motion
    linear_deadband: float = DEFAULT_LINEAR_DEADBAND     # diff_drive
    angular_deadband: float = DEFAULT_ANGULAR_DEADBAND
    linear_speed: float = 0.2                            # what a clone publishes
    angular_speed: float = 0.8

    @property
    def names(self) -> tuple[str, ...]:
        return ACTION_NAMES if self.kind == "grid" else DIFF_DRIVE_ACTIONS

    def to_dict(self) -> dict:
        if self.kind == "grid":
            return {"kind": "grid", "deadband": self.deadband}
        return {k: v for k, v in asdict(self).items() if k != "deadband"}


@dataclass(frozen=True)
class Alphabet:
    """Percept sectors + action bins; see the module docstring."""

    name: str
    sectors: tuple[Sector, ...]
    actions: ActionBins

    def __post_init__(self):
        levels = [s.levels for s in self.sectors]
        object.__setattr__(self, "_radix", np.cumprod([1] + levels[:-1]).astype(np.int64))
        object.__setattr__(self, "_centres", np.radians([s.centre_deg for s in self.sectors]))
        object.__setattr__(self, "_half_widths",
                           np.radians([s.width_deg for s in self.sectors]) / 2)
        object.__setattr__(self, "_thresholds", [np.array(s.thresholds) for s in self.sectors])
        grid_threshold = None
        if (len(self.sectors) == 4 and all(s.levels == 2 for s in self.sectors)
                and [(s.centre_deg % 360, s.width_deg) for s in self.sectors]
                == [(90.0, 90.0), (270.0, 90.0), (180.0, 90.0), (0.0, 90.0)]
                and len({s.thresholds for s in self.sectors}) == 1):
            grid_threshold = self.sectors[0].thresholds[0]
        object.__setattr__(self, "_grid_threshold", grid_threshold)
        object.__setattr__(self, "_membership", {})

    def __eq__(self, other) -> bool:
        return isinstance(other, Alphabet) and self.to_dict() == other.to_dict()

    def __hash__(self) -> int:
        return hash(repr(self.to_dict()))

    # ------------------------------------------------------------------ sizes
    @property
    def n_percepts(self) -> int:
        return int(np.prod([s.levels for s in self.sectors]))

    @property
    def n_actions(self) -> int:
        return len(self.actions.names)

    @property
    def action_names(self) -> tuple[str, ...]:
        return self.actions.names

    def describe(self) -> str:
        """One line: name, sizes, sectors."""
        sectors = ", ".join(f"{s.name} {s.centre_deg:g}°/{s.width_deg:g}° "
                            f"{'/'.join(f'{t:g}' for t in s.thresholds)} m"
                            for s in self.sectors)
        return (f"{self.name!r} ({self.n_percepts} percepts from {sectors}; "
                f"{self.n_actions} {self.actions.kind} actions)")

    # --------------------------------------------------------------- percepts
    def percept(self, ranges: Sequence[float] | np.ndarray, angle_min: float,
                angle_increment: float, range_min: float = 0.0,
                range_max: float = math.inf) -> int:
        """The percept x of one scan (raises ObservationError for an unusable scan)."""
        if self._grid_threshold is not None:       # the grid layout: the one grid discretiser
            return discretize_ranges(ranges, angle_min, angle_increment, range_min, range_max,
                                     self._grid_threshold)
        membership = self.membership(len(ranges), angle_min, angle_increment)
        return self.percept_from_minima(sector_minima(ranges, membership, range_min, range_max))

    def membership(self, n_beams: int, angle_min: float, angle_increment: float) -> np.ndarray:
        """(n_beams, n_sectors) beam-in-sector mask of a scan layout (memoised)."""
        key = (n_beams, angle_min, angle_increment)
        membership = self._membership.get(key)
        if membership is None:
            membership = sector_membership(n_beams, angle_min, angle_increment, self._centres,
                                           self._half_widths, EDGE_TOLERANCE)
            if len(self._membership) >= _MEMBERSHIP_CACHE:
                self._membership.clear()
            self._membership[key] = membership
        return membership

    def percept_from_minima(self, minima: Sequence[float]) -> int:
        """The percept of the nearest reading of every sector (metres, +inf = nothing)."""
        levels = [int((m <= t).sum()) for m, t in zip(minima, self._thresholds)]
        return int(np.dot(levels, self._radix))

    def percept_of_scan(self, scan) -> int:
        """The percept of a ``sensor_msgs/LaserScan``-like message (read by attribute)."""
        return self.percept(scan.ranges, scan.angle_min, scan.angle_increment, scan.range_min,
                            scan.range_max)

    def levels_of(self, percepts) -> np.ndarray:
        """(..., n_sectors) sector levels of percept codes (inverse of the mixed radix)."""
        x = np.asarray(percepts, dtype=np.int64)
        return np.stack([x // r % s.levels for r, s in zip(self._radix, self.sectors)], axis=-1)

    def percept_features(self, percepts) -> np.ndarray:
        """0/1 feature columns of percept codes: per sector, ``level >= k`` for k = 1..L-1.

        For one-threshold sectors this is one bit per sector (the grid's 4 obstacle bits, in
        bit order); more levels get a thermometer code, which keeps their order.
        """
        levels = self.levels_of(percepts)
        columns = [(levels[..., i:i + 1] >= np.arange(1, s.levels)).astype(np.int64)
                   for i, s in enumerate(self.sectors)]
        return np.concatenate(columns, axis=-1)

    # ---------------------------------------------------------------- actions
    def action(self, linear_x: float, linear_y: float = 0.0, angular_z: float = 0.0) -> int:
        """The action y of one command (raises ObservationError when it is not a symbol)."""
        bins = self.actions
        if bins.kind == "grid":
            return velocity_to_action(linear_x, linear_y, bins.deadband)
        return diff_drive_action(linear_x, angular_z, bins.linear_deadband,
                                 bins.angular_deadband)

    def action_of_twist(self, twist) -> int:
        """The action of a ``geometry_msgs/Twist`` (or the ``twist`` of a TwistStamped)."""
        twist = getattr(twist, "twist", twist)
        return self.action(float(twist.linear.x), float(twist.linear.y),
                           float(twist.angular.z))

    def command(self, action: int) -> tuple[float, float, float]:
        """(linear.x, linear.y, angular.z) a driver publishes for ``action``."""
        bins = self.actions
        if bins.kind == "grid":
            vx, vy = ACTION_VELOCITIES[int(action)]
            return vx, vy, 0.0
        v, w = bins.linear_speed, bins.angular_speed
        return {0: (0.0, 0.0, 0.0), 1: (v, 0.0, 0.0), 2: (-v, 0.0, 0.0), 3: (0.0, 0.0, w),
                4: (0.0, 0.0, -w), 5: (v, 0.0, w), 6: (v, 0.0, -w)}[int(action)]

    # ------------------------------------------------------------------ files
    def to_dict(self) -> dict:
        """The JSON-able spec (what model files store)."""
        return {"name": self.name,
                "percepts": {"sectors": [{"name": s.name, "centre_deg": s.centre_deg,
                                          "width_deg": s.width_deg,
                                          "thresholds": list(s.thresholds)}
                                         for s in self.sectors]},
                "actions": self.actions.to_dict()}

    def with_obstacle_range(self, obstacle_range: float) -> Alphabet:
        """The grid alphabet with its threshold set to ``obstacle_range`` (metres)."""
        if self._grid_threshold is None:
            raise AlphabetError(f"obstacle_range applies to the grid alphabet only; alphabet "
                                f"{self.name!r} has its own thresholds: set them in an "
                                f"alphabet file")
        sectors = tuple(replace(s, thresholds=(float(obstacle_range),)) for s in self.sectors)
        return replace(self, sectors=sectors)


# ------------------------------------------------------------------------------ presets
def grid_alphabet(obstacle_range: float = DEFAULT_OBSTACLE_RANGE) -> Alphabet:
    """The paper's alphabet (bits 0..3 = up, down, left, right; the four grid moves)."""
    t = (float(obstacle_range),)
    return Alphabet("grid", (Sector("up", 90.0, 90.0, t), Sector("down", 270.0, 90.0, t),
                             Sector("left", 180.0, 90.0, t), Sector("right", 0.0, 90.0, t)),
                    ActionBins("grid"))


def diff_drive_alphabet() -> Alphabet:
    """The differential-drive preset (see the module docstring for the choice)."""
    return Alphabet("diff_drive",
                    (Sector("front", 0.0, 60.0, (0.5, 1.0)), Sector("left", 90.0, 120.0, (0.6,)),
                     Sector("right", 270.0, 120.0, (0.6,)), Sector("back", 180.0, 60.0, (0.5,))),
                    ActionBins("diff_drive"))


GRID = grid_alphabet()


def _number(value, what: str, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or \
            not math.isfinite(value) or (positive and value <= 0):
        raise AlphabetError(f"{what} must be a {'positive ' if positive else ''}finite number, "
                            f"not {value!r}")
    return float(value)


def alphabet_from_dict(data, source: str = "alphabet") -> Alphabet:
    """Parse and validate a spec (see the module docstring); one-line AlphabetError."""
    if not isinstance(data, dict):
        raise AlphabetError(f"{source} must be a mapping with name, percepts and actions")
    unknown = set(data) - {"name", "percepts", "actions"}
    if unknown:
        raise AlphabetError(f"{source} has unknown key {sorted(unknown)[0]!r}; use name, "
                            f"percepts and actions")
    name = data.get("name", "custom")
    if not isinstance(name, str) or not name:
        raise AlphabetError(f"{source}: name must be a non-empty string")
    percepts = data.get("percepts")
    sectors_data = percepts.get("sectors") if isinstance(percepts, dict) else None
    if not isinstance(sectors_data, list) or not sectors_data:
        raise AlphabetError(f"{source}: percepts.sectors must be a non-empty list of "
                            f"{{name, centre_deg, width_deg, thresholds}}")
    sectors = []
    for i, s in enumerate(sectors_data):
        where = f"{source}: sector {i + 1}"
        if not isinstance(s, dict) or set(s) - {"name", "centre_deg", "width_deg",
                                               "thresholds"}:
            raise AlphabetError(f"{where} must be a mapping of name, centre_deg, width_deg, "
                                f"thresholds")
        width = _number(s.get("width_deg"), f"{where} width_deg", positive=True)
        if width > 360:
            raise AlphabetError(f"{where} width_deg {width:g} is more than 360")
        thresholds = s.get("thresholds")
        if not isinstance(thresholds, list) or not thresholds:
            raise AlphabetError(f"{where} thresholds must be a non-empty list of metres")
        thresholds = tuple(_number(t, f"{where} threshold", positive=True) for t in thresholds)
        if list(thresholds) != sorted(set(thresholds)):
            raise AlphabetError(f"{where} thresholds must be strictly ascending")
        sectors.append(Sector(str(s.get("name", f"sector{i + 1}")),
                              _number(s.get("centre_deg"), f"{where} centre_deg"), width,
                              thresholds))
    if np.prod([s.levels for s in sectors], dtype=float) > 4096:
        raise AlphabetError(f"{source} has {np.prod([s.levels for s in sectors]):g} percepts; "
                            f"keep the product of levels at most 4096")
    actions = data.get("actions")
    if not isinstance(actions, dict) or actions.get("kind") not in ACTION_KINDS:
        raise AlphabetError(f"{source}: actions.kind must be one of {', '.join(ACTION_KINDS)}")
    kind = actions["kind"]
    allowed = {"kind", "deadband"} if kind == "grid" else {
        "kind", "linear_deadband", "angular_deadband", "linear_speed", "angular_speed"}
    if set(actions) - allowed:
        raise AlphabetError(f"{source}: unknown {kind} action key "
                            f"{sorted(set(actions) - allowed)[0]!r}; use "
                            f"{', '.join(sorted(allowed))}")
    values = {k: _number(v, f"{source} actions.{k}", positive=True)
              for k, v in actions.items() if k != "kind"}
    return Alphabet(name, tuple(sectors), ActionBins(kind, **values))


def load_alphabet(spec=None, obstacle_range: float | None = None) -> Alphabet:
    """An alphabet from a preset name, a YAML/JSON file, a spec dict, or None (``grid``).

    ``obstacle_range`` (when not None and not the default) sets the grid alphabet's threshold;
    it is an error for any other alphabet.
    """
    if isinstance(spec, Alphabet):
        alphabet = spec
    elif spec is None or spec == "" or spec == "grid":
        alphabet = GRID
    elif spec == "diff_drive":
        alphabet = diff_drive_alphabet()
    elif isinstance(spec, dict):
        alphabet = alphabet_from_dict(spec)
    else:
        path = Path(str(spec))
        if not path.is_file():
            raise AlphabetError(f"no alphabet {str(spec)!r}: give a preset "
                                f"({', '.join(PRESETS)}) or a YAML/JSON alphabet file")
        import yaml
        try:
            data = yaml.safe_load(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
            raise AlphabetError(f"cannot read alphabet file {str(path)!r} "
                                f"({exc.__class__.__name__}); give a YAML or JSON file") from None
        alphabet = alphabet_from_dict(data, source=f"alphabet file {str(path)!r}")
    if obstacle_range is not None and obstacle_range != DEFAULT_OBSTACLE_RANGE:
        alphabet = alphabet.with_obstacle_range(obstacle_range)
    return alphabet


def model_alphabet(data, source: str = "model") -> Alphabet | None:
    """The alphabet a model file stores (None for files from before alphabets: grid)."""
    if data is None:
        return None
    return alphabet_from_dict(data, source=f"{source}'s alphabet")


def stored_alphabet(spec, n_percepts: int, n_actions: int) -> dict | None:
    """The spec an estimator fitted on traces of these sizes stores as ``alphabet_``.

    ``spec`` (an Alphabet, preset name, file or dict) must have the traces' sizes; None gives
    the grid's spec for traces of the grid's sizes and None (sizes only) otherwise.
    """
    if spec is None:
        return GRID.to_dict() if (n_percepts, n_actions) == (16, 4) else None
    alphabet = load_alphabet(spec)
    if (alphabet.n_percepts, alphabet.n_actions) != (n_percepts, n_actions):
        raise AlphabetError(f"traces have {n_percepts} percepts and {n_actions} actions but "
                            f"alphabet {alphabet.name!r} has {alphabet.n_percepts} and "
                            f"{alphabet.n_actions}; extract them with that alphabet")
    return alphabet.to_dict()


def check_alphabet(stored: dict | None, alphabet: Alphabet, source: str,
                   sizes: tuple[int, int] = (16, 4), parameter: str = "-p alphabet:=") -> None:
    """Refuse, with one line, a model whose stored alphabet is not ``alphabet``.

    ``stored`` is the model's spec (None: a file from before alphabets, which implies ``grid``
    with any threshold, since it did not record one); ``sizes`` its (|X|, |Y|).
    """
    if stored is None:
        if (sizes == (16, 4) and alphabet._grid_threshold is not None
                and alphabet.actions == GRID.actions):
            return
        raise AlphabetError(f"{source} records no alphabet ({sizes[0]} percepts, {sizes[1]} "
                            f"actions: read as the grid alphabet), but this uses "
                            f"{alphabet.describe()}; pass {parameter}grid or retrain the model "
                            f"with --alphabet")
    trained = model_alphabet(stored, source)
    if trained != alphabet:
        raise AlphabetError(f"{source} was trained with alphabet {trained.describe()}, but this "
                            f"uses {alphabet.describe()}; pass {parameter}{trained.name} (or its "
                            f"file) or retrain the model")
