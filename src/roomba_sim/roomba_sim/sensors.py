"""Laser scans of the grid world, both ways: cell -> ranges (the sim) and ranges -> bits.

Plain Python + numpy (no rclpy). ``discretize_ranges`` is THE discretiser of the project:
``lfo_recognizer.observations`` re-exports it, so the strategy node, the recorder/trainer, the
recogniser and the cloner all turn a scan into the paper's 4 obstacle bits the same way.

Scan frame (REP 103): x forward = map east (right), y = map north (up); the grid robot never
turns, so the scan frame stays aligned with the map. The simulator's 4 beams are at 0, π/2, π,
3π/2 = right, up, left, down. A beam reads ``k - 0.5`` metres when the nearest obstacle in its
direction is ``k`` cells away (cells are 1 m), so it reads 0.5 m, i.e. at most one cell,
exactly when that obstacle bit is set.

Discretising: the bits come from the 90° sectors centred on π/2 (up), 3π/2 (down), π (left)
and 0 (right). A bit is set when the minimum valid range in its sector is at most
``obstacle_range``. Per REP 117, ``-inf`` means an object closer than ``range_min``
(obstacle), ``+inf`` no return within range (free), NaN and other readings outside
[range_min, range_max] are invalid and ignored.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from roomba_sim.errors import LfoError
from roomba_sim.world import DOWN, LEFT, MOVES, RIGHT, UP, Grid

DEFAULT_OBSTACLE_RANGE = 1.0
#: Sector centre angle (radians) of each percept bit: up, down, left, right.
SECTOR_CENTRES = np.array([math.pi / 2, 3 * math.pi / 2, math.pi, 0.0])
#: The simulator's beams, in scan order (angle_min 0, increment π/2): right, up, left, down.
BEAM_ACTIONS = (RIGHT, UP, LEFT, DOWN)
SIM_ANGLE_MIN = 0.0
SIM_ANGLE_INCREMENT = math.pi / 2
#: The same increment as a LaserScan carries it (a float32 field): what a scan that went
#: through DDS or a bag holds, so the 4-beam fast path must accept it too.
SIM_ANGLE_INCREMENT_F32 = float(np.float32(SIM_ANGLE_INCREMENT))
SIM_RANGE_MIN = 0.0
SIM_RANGE_MAX = 100.0


class ObservationError(LfoError, ValueError):
    """A sensor or command message cannot be turned into an observation."""


def grid_ranges(grid: Grid, row: int, col: int) -> list[float]:
    """The simulator's 4 beam ranges (right, up, left, down) from cell (row, col), metres."""
    occ = grid.occupied
    out = []
    for action in BEAM_ACTIONS:
        dr, dc = int(MOVES[action][0]), int(MOVES[action][1])
        k, r, c = 1, row + dr, col + dc
        while not occ[r, c]:              # the border is all walls, so this ends
            k, r, c = k + 1, r + dr, c + dc
        out.append(k - 0.5)
    return out


def _simple_bits(r: Sequence[float], lo: float, hi: float, obstacle_range: float) -> int:
    # fast path for the simulator's exact 4-beam layout (right, up, left, down)
    bits = 0
    for value, bit in zip(r, (3, 0, 2, 1)):
        if value == -math.inf or (lo <= value <= hi and value <= obstacle_range):
            bits |= 1 << bit
    return bits


def beam_angles(n_beams: int, angle_min: float, angle_increment: float) -> np.ndarray:
    """The angle of every beam in [0, 2π); ObservationError for angles that are not finite
    (NaN, infinite, or a finite increment so large that the last beam's angle overflows) and
    for several beams at one angle."""
    last = angle_min + angle_increment * max(n_beams - 1, 0)
    if not (math.isfinite(angle_min) and math.isfinite(angle_increment) and math.isfinite(last)):
        raise ObservationError("scan angles are not finite; check angle_min/angle_increment")
    if n_beams > 1 and angle_increment == 0.0:
        raise ObservationError(f"scan has {n_beams} beams but angle_increment 0; set the "
                               f"angle between beams")
    return np.mod(angle_min + angle_increment * np.arange(n_beams), 2 * math.pi)


def discretize_ranges(ranges: Sequence[float] | np.ndarray, angle_min: float,
                      angle_increment: float, range_min: float = 0.0,
                      range_max: float = math.inf,
                      obstacle_range: float = DEFAULT_OBSTACLE_RANGE) -> int:
    """The 4 obstacle bits of a laser scan of any number of beams."""
    if not (math.isfinite(obstacle_range) and obstacle_range > 0):
        raise ObservationError("obstacle_range must be a positive number of metres")
    if not (math.isfinite(angle_min) and math.isfinite(angle_increment)):
        raise ObservationError("scan angles are not finite; check angle_min/angle_increment")
    lo = range_min if math.isfinite(range_min) and range_min >= 0 else 0.0
    hi = range_max if not math.isnan(range_max) else math.inf
    if len(ranges) == 4 and angle_min == 0.0 and angle_increment in (
            SIM_ANGLE_INCREMENT, SIM_ANGLE_INCREMENT_F32):
        return _simple_bits(ranges, lo, hi, obstacle_range)   # NaN compares False: ignored
    r = np.asarray(ranges, dtype=np.float64).reshape(-1)
    if r.size == 0:
        raise ObservationError("scan has no ranges; publish at least one beam per sector")
    angles = beam_angles(r.size, angle_min, angle_increment)
    too_close = np.isneginf(r)                                  # REP 117: obstacle nearer than min
    valid = np.isfinite(r) & (r >= lo) & (r <= hi)
    hit = too_close | (valid & (r <= obstacle_range))
    # angular distance of every beam to every sector centre, in [0, π]
    offset = np.abs(np.mod(angles[:, None] - SECTOR_CENTRES[None, :] + math.pi, 2 * math.pi)
                    - math.pi)
    in_sector = offset < math.pi / 4 + 1e-9
    bits = (in_sector & hit[:, None]).any(axis=0)
    return int(bits[0]) | int(bits[1]) << 1 | int(bits[2]) << 2 | int(bits[3]) << 3


def discretize_scan(scan, obstacle_range: float = DEFAULT_OBSTACLE_RANGE) -> int:
    """The 4 obstacle bits of a ``sensor_msgs/LaserScan``-like message (read by attribute)."""
    return discretize_ranges(scan.ranges, scan.angle_min, scan.angle_increment,
                             scan.range_min, scan.range_max, obstacle_range)


def sector_membership(n_beams: int, angle_min: float, angle_increment: float,
                      centres: np.ndarray, half_widths: np.ndarray,
                      tolerance: float = 1e-9) -> np.ndarray:
    """(n_beams, n_sectors) True where a beam lies in a sector (its edges included).

    A beam belongs to a sector when its angular distance to the sector's centre is at most the
    half width + ``tolerance`` (1e-9 rad, as :func:`discretize_ranges`), so a beam on a shared
    edge is in both.
    """
    angles = beam_angles(n_beams, angle_min, angle_increment)
    offset = np.abs(np.mod(angles[:, None] - np.asarray(centres)[None, :] + math.pi,
                           2 * math.pi) - math.pi)
    return offset < np.asarray(half_widths)[None, :] + tolerance


def sector_minima(ranges: Sequence[float] | np.ndarray, membership: np.ndarray,
                  range_min: float = 0.0, range_max: float = math.inf) -> np.ndarray:
    """The nearest valid reading of every sector (REP 117 as :func:`discretize_ranges`).

    ``-inf`` (closer than range_min) counts as nearest of all, ``+inf`` and invalid readings
    (NaN, outside [range_min, range_max]) as nothing seen; a sector without any is ``+inf``.
    """
    lo = range_min if math.isfinite(range_min) and range_min >= 0 else 0.0
    hi = range_max if not math.isnan(range_max) else math.inf
    r = np.asarray(ranges, dtype=np.float64).reshape(-1)
    if r.size == 0:
        raise ObservationError("scan has no ranges; publish at least one beam per sector")
    valid = np.isfinite(r) & (r >= lo) & (r <= hi)
    seen = np.where(np.isneginf(r), -math.inf, np.where(valid, r, math.inf))
    return np.where(membership, seen[:, None], math.inf).min(axis=0)
