"""Regenerate the six training maps of §3.1 as text files (run once; the files are committed).

The paper shows its maps only as a figure, so ours are designed after their descriptions:
usage ``python tools/make_maps.py src/roomba_sim/roomba_sim/maps``.
"""

import argparse
import sys
from pathlib import Path

import numpy as np

H, W = 40, 60


def room() -> np.ndarray:
    g = np.zeros((H, W), dtype=bool)
    g[[0, -1], :] = True
    g[:, [0, -1]] = True
    return g


def box(g, r0, c0, r1, c1):
    """Fill rows r0..r1 and columns c0..c1 (inclusive)."""
    g[r0:r1 + 1, c0:c1 + 1] = True


def empty():
    return room()


def messy_room():
    """An untidy bedroom full of clutter, entered through a narrow corridor at the top-left."""
    g = room()
    box(g, 3, 1, 3, 58)          # wall between the entry corridor (rows 1-2) and the room
    box(g, 1, 14, 2, 58)         # the corridor ends at column 13 ...
    g[3, 12:14] = False          # ... where a narrow opening leads down into the room
    rng = np.random.default_rng(7)
    for _ in range(110):         # clothes, shoes, boxes: clutter of 1x1 to 2x2
        h, w = rng.integers(1, 3), rng.integers(1, 3)
        r, c = rng.integers(6, H - 1 - h), rng.integers(1, W - 1 - w)
        box(g, r, c, r + h - 1, c + w - 1)
    box(g, 20, 8, 26, 20)        # the bed
    box(g, 6, 40, 9, 52)         # a desk
    g[4:6, 11:15] = False        # keep the way in clear
    return g


def office():
    """Six offices connected by small passages, with desks and cabinets."""
    g = room()
    box(g, 13, 1, 13, 58)
    box(g, 26, 1, 26, 58)
    box(g, 1, 20, 38, 20)
    box(g, 1, 40, 38, 40)
    for r in (13, 26):           # doors between the rows of offices
        for c in (18, 19, 21, 22, 38, 39, 41, 42, 57, 58):   # doors in the room corners,
            g[r, c] = False                                  # where wall-followers find them
    for c in (20, 40):           # doors between the columns of offices
        for r in (1, 2, 11, 12, 14, 15, 24, 25, 27, 28, 37, 38):
            g[r, c] = False
    for r0 in (3, 16, 29):       # desks and cabinets
        for c0 in (4, 24, 44):
            box(g, r0 + 2, c0 + 1, r0 + 4, c0 + 6)
            box(g, r0 + 7, c0 + 10, r0 + 8, c0 + 13)
    return g


def passage():
    """A big empty main room and an intricate pathway leading to a small room."""
    g = room()
    box(g, 1, 38, 38, 38)        # the main room is columns 1-37
    g[1, 38] = False             # entrance to the pathway, in line with the top wall
    # a winding 1-cell-wide pathway in columns 39-58, rows 1-29
    box(g, 1, 39, 29, 58)
    path = [(1, 39), (1, 56), (2, 56), (6, 56), (6, 41), (10, 41), (10, 56), (14, 56), (14, 41),
            (18, 41), (18, 56), (22, 56), (22, 41), (26, 41), (26, 50), (30, 50)]
    for (r0, c0), (r1, c1) in zip(path, path[1:]):
        g[min(r0, r1):max(r0, r1) + 1, min(c0, c1):max(c0, c1) + 1] = False
    box(g, 30, 39, 30, 58)
    g[30, 50] = False
    g[31:39, 39:59] = False      # the small room
    box(g, 31, 39, 38, 39)
    return g


def museum():
    """A central sculpture and several sculptures along the four sides, small gaps between."""
    g = room()
    box(g, 15, 22, 24, 37)       # the main sculpture
    for c in range(4, 56, 7):    # sculptures along the top and bottom walls
        box(g, 2, c, 4, c + 3)
        box(g, 35, c, 37, c + 3)
    for r in range(8, 32, 6):    # sculptures along the left and right walls
        box(g, r, 2, r + 2, 4)
        box(g, r, 55, r + 2, 57)
    for r in range(8, 33, 6):    # small pedestals around the main sculpture
        for c in range(9, 52, 6):
            if not (13 <= r <= 26 and 20 <= c <= 39):
                box(g, r, c, r, c + 1)
    return g


def maze():
    """Narrow pathways as wide as the agent (a perfect maze) and a little hidden room."""
    g = np.ones((H, W), dtype=bool)
    rows, cols = (H - 2) // 2, (W - 2) // 2     # maze cells at odd coordinates
    rng = np.random.default_rng(3)
    seen = np.zeros((rows, cols), dtype=bool)
    stack = [(0, 0)]
    seen[0, 0] = True
    g[1, 1] = False
    while stack:
        r, c = stack[-1]
        options = [(r + dr, c + dc) for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1))
                   if 0 <= r + dr < rows and 0 <= c + dc < cols and not seen[r + dr, c + dc]]
        if not options:
            stack.pop()
            continue
        nr, nc = options[rng.integers(len(options))]
        seen[nr, nc] = True
        g[2 * nr + 1, 2 * nc + 1] = False
        g[r + nr + 1, c + nc + 1] = False
        stack.append((nr, nc))
    g[31:37, 47:57] = False       # the little room, reachable through the maze's pathways
    g[[0, -1], :] = True
    g[:, [0, -1]] = True
    return g


MAPS = {"empty": empty, "messy_room": messy_room, "office": office, "passage": passage,
        "museum": museum, "maze": maze}

def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        epilog="example: python tools/make_maps.py src/roomba_sim/roomba_sim/maps")
    parser.add_argument("out", type=Path, help="directory to write NAME.txt into")
    args = parser.parse_args()
    if not args.out.is_dir():
        print(f"make_maps: {args.out} is not a directory", file=sys.stderr)
        return 2
    for name, build in MAPS.items():
        grid = build()
        text = "\n".join("".join("#" if v else "." for v in row) for row in grid) + "\n"
        (args.out / f"{name}.txt").write_text(text)
        print(name, int(grid.sum()), "obstacle cells")
    return 0


if __name__ == "__main__":
    sys.exit(main())
