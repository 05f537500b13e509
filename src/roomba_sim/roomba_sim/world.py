"""The grid world of the paper's §3.1: 40×60 maps surrounded by walls.

Map files are plain text, one character per cell, 40 lines of 60 characters:
``#`` is an obstacle (or wall) and ``.`` is free floor. The border must be all ``#``.
The agent starts at the top-left free cell (first free cell in row-major order).

Percepts and actions (shared by every package of the project):

* The percept ``x`` is 4 obstacle bits: bit 0 = up, bit 1 = down, bit 2 = left,
  bit 3 = right (``x = up | down << 1 | left << 2 | right << 3``), so 0 ≤ x < 16.
* The actions are ``UP = 0``, ``DOWN = 1``, ``LEFT = 2``, ``RIGHT = 3``, in the same order as
  the bits: action ``a`` is blocked exactly when bit ``a`` of ``x`` is set.
* "Up" is towards row 0 of the map file (north); a blocked move leaves the agent in place.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from roomba_sim.errors import MapError

HEIGHT = 40
WIDTH = 60
N_PERCEPTS = 16
N_ACTIONS = 4
UP, DOWN, LEFT, RIGHT = 0, 1, 2, 3
ACTION_NAMES = ("UP", "DOWN", "LEFT", "RIGHT")
#: (row, column) displacement of each action.
MOVES = np.array([[-1, 0], [1, 0], [0, -1], [0, 1]], dtype=np.int64)
OPPOSITE = np.array([DOWN, UP, RIGHT, LEFT], dtype=np.int64)
OBSTACLE, FREE = "#", "."
TRAINING_MAPS = ("empty", "messy_room", "office", "passage", "museum", "maze")
DEFAULT_OBSTACLES = 150


@dataclass(frozen=True)
class Grid:
    """A map: ``occupied[r, c]`` is True for walls and obstacles."""

    occupied: np.ndarray
    name: str = "map"

    @property
    def start(self) -> tuple[int, int]:
        """The top-left free cell, where every agent starts."""
        free = np.flatnonzero(~self.occupied)
        return divmod(int(free[0]), self.occupied.shape[1])

    @property
    def shape(self) -> tuple[int, int]:
        return self.occupied.shape

    def percept(self, row: int, col: int) -> int:
        """The 4 obstacle bits seen from cell (row, col)."""
        occ = self.occupied
        return int(occ[row - 1, col]) | int(occ[row + 1, col]) << 1 | int(
            occ[row, col - 1]
        ) << 2 | int(occ[row, col + 1]) << 3

    def step(self, row: int, col: int, action: int) -> tuple[int, int]:
        """The cell reached by ``action`` from (row, col); a blocked move stays put."""
        if self.percept(row, col) >> action & 1:
            return row, col
        dr, dc = MOVES[action]
        return row + int(dr), col + int(dc)

    def to_text(self) -> str:
        """The map in the file format (inverse of :func:`parse_map`)."""
        rows = ("".join(OBSTACLE if cell else FREE for cell in row) for row in self.occupied)
        return "\n".join(rows) + "\n"


def parse_map(text: str, name: str = "map") -> Grid:
    """Parse a map file's text; raise :class:`MapError` naming the first problem found."""
    lines = text.splitlines()
    while lines and not lines[-1].strip():
        lines.pop()
    if len(lines) != HEIGHT:
        raise MapError(f"map {name!r} has {len(lines)} rows; a map needs exactly {HEIGHT} rows "
                       f"of {WIDTH} characters")
    for number, line in enumerate(lines, start=1):
        if len(line) != WIDTH:
            raise MapError(f"map {name!r} row {number} has {len(line)} characters; every row "
                           f"needs exactly {WIDTH}")
        bad = set(line) - {OBSTACLE, FREE}
        if bad:
            raise MapError(f"map {name!r} row {number} has unknown character "
                           f"{sorted(bad)[0]!r}; use {OBSTACLE!r} for obstacles and "
                           f"{FREE!r} for free cells")
    occupied = np.array([[ch == OBSTACLE for ch in line] for line in lines], dtype=bool)
    border = np.concatenate([occupied[0], occupied[-1], occupied[:, 0], occupied[:, -1]])
    if not border.all():
        raise MapError(f"map {name!r} is not closed: every border cell must be {OBSTACLE!r}")
    if occupied.all():
        raise MapError(f"map {name!r} has no free cell to start from; mark at least one "
                       f"cell with {FREE!r}")
    return Grid(occupied=occupied, name=name)


def _map_resource(name: str):
    return resources.files("roomba_sim").joinpath("maps", f"{name}.txt")


def load_map(name_or_path: str | Path) -> Grid:
    """Load a training map by name (see :data:`TRAINING_MAPS`) or a map file by path."""
    key = str(name_or_path)
    name = next((m for m in TRAINING_MAPS if m.lower() == key.lower()), None)
    if name is not None and not Path(key).is_file():        # names are case-insensitive
        return parse_map(_map_resource(name).read_text(encoding="utf-8"), name=name)
    path = Path(key)
    if path.is_dir():
        raise MapError(f"map {key!r} is a directory; give a map file (40 lines of 60 "
                       f"characters) or one of {', '.join(TRAINING_MAPS)}")
    if not path.is_file():
        if "/" in key or "\\" in key or path.suffix:
            raise MapError(f"map file {key!r} does not exist; check the path (or use one of "
                           f"{', '.join(TRAINING_MAPS)})")
        raise MapError(f"no map {key!r}: give one of {', '.join(TRAINING_MAPS)}, "
                       f"'random' or the path of a map file")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise MapError(f"cannot read map file {key!r} ({exc}); give a UTF-8 text file") from None
    return parse_map(text, name=path.stem)


def training_maps() -> list[Grid]:
    """The six training maps of §3.1, in the paper's order."""
    return [load_map(name) for name in TRAINING_MAPS]


def random_map(seed: int | np.random.Generator, obstacles: int = DEFAULT_OBSTACLES) -> Grid:
    """An empty walled room with ``obstacles`` single-cell obstacles at distinct random cells.

    The start cell (1, 1) is kept free, so every agent starts in the top-left corner.
    """
    rng = np.random.default_rng(seed)
    interior = (HEIGHT - 2) * (WIDTH - 2)
    if not 0 <= obstacles < interior:
        raise MapError(f"obstacles={obstacles} is out of range; choose 0 to {interior - 1}")
    occupied = np.zeros((HEIGHT, WIDTH), dtype=bool)
    occupied[[0, -1], :] = True
    occupied[:, [0, -1]] = True
    cells = rng.choice(np.arange(1, interior), size=obstacles, replace=False)  # 0 is the start
    rows, cols = np.divmod(cells, WIDTH - 2)
    occupied[rows + 1, cols + 1] = True
    name = f"random_{seed}" if isinstance(seed, (int, np.integer)) else "random"
    return Grid(occupied=occupied, name=name)


def percept_map(occupied: np.ndarray) -> np.ndarray:
    """The percept of every cell of one or many maps ((..., H, W); 0 on the border)."""
    occ = np.asarray(occupied, dtype=np.int64)
    out = np.zeros(occ.shape, dtype=np.int64)
    out[..., 1:-1, 1:-1] = (occ[..., :-2, 1:-1] | occ[..., 2:, 1:-1] << 1
                            | occ[..., 1:-1, :-2] << 2 | occ[..., 1:-1, 2:] << 3)
    return out


def batch_percepts(occupied: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Percepts of many agents at once: ``occupied`` is (n, H, W), rows/cols are (n,)."""
    idx = np.arange(occupied.shape[0])
    return (occupied[idx, rows - 1, cols].astype(np.int64)
            | occupied[idx, rows + 1, cols] << 1
            | occupied[idx, rows, cols - 1] << 2
            | occupied[idx, rows, cols + 1] << 3)
