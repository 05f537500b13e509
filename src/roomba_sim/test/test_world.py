"""Maps, percepts and moves of the grid world (paper §3.1), and one-line MapErrors."""

from __future__ import annotations

import numpy as np
import pytest

from roomba_sim.errors import LfoError, MapError
from roomba_sim.world import (
    DOWN,
    HEIGHT,
    LEFT,
    RIGHT,
    TRAINING_MAPS,
    UP,
    WIDTH,
    Grid,
    batch_percepts,
    load_map,
    parse_map,
    random_map,
    training_maps,
)


def empty_text() -> list[str]:
    rows = ["." * WIDTH for _ in range(HEIGHT)]
    rows = ["#" + r[1:-1] + "#" for r in rows]
    rows[0] = rows[-1] = "#" * WIDTH
    return rows


# ------------------------------------------------------------------- training maps
@pytest.mark.parametrize("name", TRAINING_MAPS)
def test_training_map_is_valid(name):
    grid = load_map(name)
    assert grid.name == name
    assert grid.shape == (40, 60) == (HEIGHT, WIDTH)
    occ = grid.occupied
    assert occ.dtype == bool
    assert occ[0].all() and occ[-1].all() and occ[:, 0].all() and occ[:, -1].all()
    r, c = grid.start
    assert not occ[r, c]
    # the start is the first free cell in row-major order
    assert (r, c) == divmod(int(np.flatnonzero(~occ)[0]), WIDTH)
    # the text format round-trips
    assert parse_map(grid.to_text(), name).occupied.tolist() == occ.tolist()


def test_training_maps_in_paper_order_and_distinct():
    grids = training_maps()
    assert [g.name for g in grids] == list(TRAINING_MAPS) == [
        "empty", "messy_room", "office", "passage", "museum", "maze"]
    assert len({g.to_text() for g in grids}) == 6
    assert not grids[0].occupied[1:-1, 1:-1].any()      # "empty" is an empty room


# --------------------------------------------------------------------- random maps
def test_random_map_is_reproducible_with_150_obstacles_and_free_start():
    a, b, c = random_map(5), random_map(5), random_map(6)
    assert np.array_equal(a.occupied, b.occupied)
    assert not np.array_equal(a.occupied, c.occupied)
    for g in (a, c):
        assert g.shape == (40, 60)
        occ = g.occupied
        assert occ[0].all() and occ[-1].all() and occ[:, 0].all() and occ[:, -1].all()
        assert occ[1:-1, 1:-1].sum() == 150
        assert g.start == (1, 1) and not occ[1, 1]
    # a Generator seed works too and is reproducible
    d = random_map(np.random.default_rng(3), obstacles=10)
    e = random_map(np.random.default_rng(3), obstacles=10)
    assert np.array_equal(d.occupied, e.occupied) and d.occupied[1:-1, 1:-1].sum() == 10


def test_random_map_rejects_bad_obstacle_counts():
    with pytest.raises(MapError, match="out of range"):
        random_map(1, obstacles=-1)
    with pytest.raises(MapError, match="out of range"):
        random_map(1, obstacles=38 * 58)


# ----------------------------------------------------------------- percepts, moves
def test_percept_bits_and_blocked_moves():
    occ = np.ones((5, 5), bool)
    occ[1:4, 1:4] = False
    occ[2, 3] = True            # obstacle right of the centre
    grid = Grid(occ)
    # centre (2,2): up free, down free, left free, right blocked -> bit 3 only
    assert grid.percept(2, 2) == 8
    # corner (1,1): wall above (bit 0) and on the left (bit 2)
    assert grid.percept(1, 1) == 0b0101
    # (1,3): wall up and right, obstacle below -> 1 | 2 | 8
    assert grid.percept(1, 3) == 11
    assert grid.step(2, 2, RIGHT) == (2, 2)       # blocked: stays
    assert grid.step(2, 2, UP) == (1, 2)
    assert grid.step(2, 2, DOWN) == (3, 2)
    assert grid.step(2, 2, LEFT) == (2, 1)
    assert grid.step(1, 1, UP) == (1, 1)
    assert grid.start == (1, 1)


def test_batch_percepts_match_grid_percept():
    grids = [random_map(s) for s in range(4)]
    occ = np.stack([g.occupied for g in grids])
    rng = np.random.default_rng(0)
    rows, cols = rng.integers(1, HEIGHT - 1, 4), rng.integers(1, WIDTH - 1, 4)
    got = batch_percepts(occ, rows, cols)
    assert got.tolist() == [g.percept(int(r), int(c)) for g, r, c in zip(grids, rows, cols)]


# ----------------------------------------------------------------------- MapError
def _check_one_line(exc_info):
    message = str(exc_info.value)
    assert "\n" not in message and message
    assert isinstance(exc_info.value, LfoError) and isinstance(exc_info.value, ValueError)
    return message


def test_wrong_number_of_rows(tmp_path):
    path = tmp_path / "short.txt"
    path.write_text("\n".join(empty_text()[:39]) + "\n")
    with pytest.raises(MapError) as exc:
        load_map(path)
    message = _check_one_line(exc)
    assert "39 rows" in message and "40" in message and "'short'" in message


def test_wrong_row_width(tmp_path):
    rows = empty_text()
    rows[7] = rows[7] + "."
    path = tmp_path / "wide.txt"
    path.write_text("\n".join(rows) + "\n")
    with pytest.raises(MapError) as exc:
        load_map(path)
    message = _check_one_line(exc)
    assert "row 8" in message and "61 characters" in message


def test_unknown_character():
    rows = empty_text()
    rows[3] = rows[3][:10] + "X" + rows[3][11:]
    with pytest.raises(MapError) as exc:
        parse_map("\n".join(rows))
    message = _check_one_line(exc)
    assert "unknown character 'X'" in message and "row 4" in message


def test_no_free_start():
    with pytest.raises(MapError) as exc:
        parse_map("\n".join(["#" * WIDTH] * HEIGHT))
    assert "no free cell" in _check_one_line(exc)


@pytest.mark.parametrize("where", ["top", "bottom", "left", "right"])
def test_open_border(where):
    rows = empty_text()
    if where == "top":
        rows[0] = "#" * 5 + "." + "#" * (WIDTH - 6)
    elif where == "bottom":
        rows[-1] = "#" * (WIDTH - 2) + ".#"
    elif where == "left":
        rows[20] = "." + rows[20][1:]
    else:
        rows[20] = rows[20][:-1] + "."
    with pytest.raises(MapError) as exc:
        parse_map("\n".join(rows))
    assert "not closed" in _check_one_line(exc)


def test_missing_file_and_unknown_name(tmp_path):
    with pytest.raises(MapError) as exc:
        load_map(tmp_path / "nowhere.txt")
    message = _check_one_line(exc)        # a path: it names the file, not the map names first
    assert "nowhere.txt' does not exist; check the path" in message
    with pytest.raises(MapError) as exc:
        load_map("offices")
    message = _check_one_line(exc)
    assert "'offices'" in message and "office" in message


def test_binary_file_is_a_map_error(tmp_path):
    path = tmp_path / "bin.txt"
    path.write_bytes(b"\xff\xfe\xfa" * 100)
    with pytest.raises(MapError) as exc:
        load_map(path)
    assert "cannot read" in _check_one_line(exc)


def test_valid_custom_map_file_loads(tmp_path):
    rows = empty_text()
    rows[1] = "#" * 10 + rows[1][10:]
    path = tmp_path / "custom.txt"
    path.write_text("\n".join(rows) + "\n\n")       # trailing blank lines are fine
    grid = load_map(path)
    assert grid.name == "custom" and grid.start == (1, 10)
