"""The continuous world: geometry, lidar, collisions, the engine against IR-SIM, strategies."""

from __future__ import annotations

import math

import numpy as np
import pytest

from roomba_sim import diff_drive as dd
from roomba_sim.diff_batch import simulate_continuous
from roomba_sim.diff_strategies import (
    BLOCKED,
    STRATEGY_NAMES,
    TURN_RATE,
    Crash,
    RandomCrash,
    RandomZigzag,
    WallWalk,
    Zigzag,
    make_strategy,
    sector_min,
)
from roomba_sim.errors import LfoError, MapError


def empty_world(start=dd.START) -> dd.World:
    return dd.World(rects=dd.wall_rects(), name="empty", start=start)


def narrow_world() -> dd.World:
    """A 6 m wide room (x from 0 to 6): short lanes."""
    return dd.World(rects=np.vstack([dd.wall_rects(), [[6.0, 0.0, 30.0, 20.0]]]))


def nothing(ranges, v, w):
    zeros = np.zeros(len(v), dtype=np.int64)
    return zeros, zeros


def drive(world: dd.World, strategy, steps: int, uniforms=None):
    """Run one robot; returns poses (steps, 3) before each step, commands and ranges."""
    engine = dd.BatchEngine([world])
    strategy.reset(1)
    poses, commands, scans = [], [], []
    for t in range(steps):
        r = engine.ranges()
        u = np.array([0.99 if uniforms is None else uniforms[t]])
        v, w = strategy.act(r, u)
        poses.append(engine.pose[0].copy())
        commands.append((float(v[0]), float(w[0])))
        scans.append(r[0])
        engine.step(v, w)
    return np.array(poses), np.array(commands), np.array(scans), engine


# ------------------------------------------------------------------ the world
def test_room_walls_and_random_obstacles():
    walls = dd.wall_rects()
    assert walls.shape == (4, 4)
    world = dd.random_world(7)
    assert np.array_equal(world.rects[:4], walls)
    assert len(world.obstacles) == dd.DEFAULT_OBSTACLES
    assert np.array_equal(world.rects, dd.random_world(7).rects)          # seeded
    assert not np.array_equal(world.rects, dd.random_world(8).rects)
    sides = world.obstacles[:, 2:] - world.obstacles[:, :2]
    assert sides.min() >= 0.5 - 1e-9 and sides.max() <= 2.5 + 1e-9
    x, y, _ = dd.START
    assert dd.rect_distance(world.obstacles, x, y).min() > dd.START_CLEARANCE
    assert len(dd.random_world(7, obstacles=3).obstacles) == 3
    with pytest.raises(MapError):
        dd.random_world(1, obstacles=-1)


def test_random_starts_are_clear_seeded_and_shared_by_nothing_else():
    worlds = [dd.random_world(s) for s in range(20)]
    moved = dd.with_random_starts(worlds, 5)
    assert [w.start for w in moved] == [w.start for w in dd.with_random_starts(worlds, 5)]
    assert [w.start for w in moved] != [w.start for w in dd.with_random_starts(worlds, 6)]
    for before, after in zip(worlds, moved):
        x, y, theta = after.start
        assert dd.rect_distance(after.rects, x, y).min() > dd.RANDOM_START_CLEARANCE
        assert -math.pi <= theta < math.pi
        assert np.array_equal(before.rects, after.rects) and before.start == dd.START
    headings = np.array([w.start[2] for w in dd.with_random_starts(worlds * 10, 1)])
    assert np.histogram(headings, bins=4, range=(-math.pi, math.pi))[0].min() > 25
    # no free pose: one clear error, not an endless loop
    full = dd.World(rects=np.concatenate([dd.wall_rects(), [[0.0, 0.0, 30.0, 20.0]]]))
    with pytest.raises(MapError, match="no free start pose"):
        dd.random_start(full, np.random.default_rng(0))


def test_the_sim_nodes_start_parameter():
    world = dd.random_world(3)
    assert dd.parse_start("", world) == dd.START
    assert dd.parse_start(" 5, 10.5, 1.5 ", world) == (5.0, 10.5, 1.5)
    assert dd.parse_start("5,10.5,4", world)[2] == pytest.approx(4 - 2 * math.pi)
    pose = dd.parse_start("random", world, seed=3)
    assert pose == dd.parse_start("RANDOM", world, seed=3) != dd.parse_start("random", world, 4)
    assert dd.rect_distance(world.rects, *pose[:2]).min() > dd.RANDOM_START_CLEARANCE
    x0, y0, x1, y1 = world.obstacles[0]
    for bad, message in (("1,2", "is not"), ("a,b,c", "is not"), ("nan,1,0", "finite"),
                         ("-3,5,0", "outside the room"), ("29.9,5,0", "outside the room"),
                         (f"{(x0 + x1) / 2},{(y0 + y1) / 2},0", "inside")):
        with pytest.raises(MapError, match=message):
            dd.parse_start(bad, world)
    # the sim's world starts there, on either backend
    from roomba_sim.sim_worlds import DiffDriveSimWorld

    for backend in ("numpy", "irsim"):
        sim = DiffDriveSimWorld(3, dd.DEFAULT_OBSTACLES, backend, start="6,7,-1")
        assert sim.pose() == pytest.approx((6.0, 7.0, -1.0))
        sim.step((0.3, 0.0))
        assert sim.pose()[0] == pytest.approx(6.0 + 0.03 * math.cos(-1.0))


def test_beam_angles_and_ranges_in_the_empty_room():
    assert dd.N_BEAMS == 360
    assert dd.BEAM_ANGLES[180] == 0.0 and math.isclose(dd.BEAM_ANGLES[1] - dd.BEAM_ANGLES[0],
                                                       math.radians(1))
    r = dd.BatchEngine([empty_world((1.0, 19.0, 0.0))]).ranges()[0]
    assert r[270] == 1.0                  # +90°: the north wall, 1 m away
    assert r[0] == 1.0                    # -180°: the west wall
    assert r[180] == dd.RANGE_MAX         # ahead: 29 m, beyond the lidar's 8 m
    assert r[90] == dd.RANGE_MAX          # -90°: the south wall, 19 m
    assert math.isclose(r[225], math.sqrt(2), abs_tol=dd.RANGE_RESOLUTION)   # the NW... 45°
    turned = dd.BatchEngine([empty_world((1.0, 19.0, math.pi / 2))]).ranges()[0]
    assert turned[180] == 1.0 and turned[90] == dd.RANGE_MAX   # facing north: wall ahead
    rep = dd.to_rep117(r)
    assert rep.dtype == np.float32 and np.isposinf(rep[180]) and rep[0] == 1.0


def test_sense_range_keeps_every_range_below_it():
    world = dd.random_world(3)
    full, near = dd.BatchEngine([world] * 5), dd.BatchEngine([world] * 5, sense_range=1.5)
    rng = np.random.default_rng(1)
    for _ in range(200):
        v, w = rng.uniform(-0.2, 0.6, 5), rng.uniform(-1.5, 1.5, 5)
        full.step(v, w)
        near.step(v, w)
        a, b = full.ranges(), near.ranges()
        close = a < 1.5
        assert np.array_equal(a[close], b[close]) and (b[~close] == dd.RANGE_MAX).all()


def test_collision_undoes_the_translation_and_keeps_the_turn():
    engine = dd.BatchEngine([empty_world((29.75, 10.0, 0.0))])   # 0.05 m from the east wall
    hit = engine.step(np.array([1.0]), np.array([1.0]))            # would move 0.1 m
    assert hit[0] and engine.collisions[0] == 1
    assert engine.pose[0, 0] == 29.75 and engine.pose[0, 1] == 10.0
    assert math.isclose(engine.pose[0, 2], 0.1)
    engine.step(np.array([-0.5]), np.array([0.0]))                 # backing off is free
    assert engine.collisions[0] == 1
    assert math.isclose(engine.pose[0, 0], 29.75 - 0.05 * math.cos(0.1))


def test_kinematics_are_irsims_euler_steps_with_limits():
    engine = dd.BatchEngine([empty_world((10.0, 10.0, 3.1))])
    engine.step(np.array([5.0]), np.array([1.0]))                  # v clipped to 1 m/s
    x, y, theta = engine.pose[0]
    assert math.isclose(x, 10 + math.cos(3.1) * 0.1) and math.isclose(y, 10 + math.sin(3.1) * 0.1)
    assert math.isclose(theta, 3.2 - 2 * math.pi)                  # wrapped to [-π, π)


def test_engine_agrees_with_irsim():
    pytest.importorskip("irsim")
    from roomba_sim.irsim_world import IrSimWorld

    world = dd.random_world(3)
    ir, engine = IrSimWorld(world), dd.BatchEngine([world])
    rng = np.random.default_rng(0)
    assert np.array_equal(ir.ranges(), engine.ranges()[0])
    for _ in range(400):
        v, w = rng.uniform(-0.2, 0.6), rng.uniform(-1.5, 1.5)
        assert ir.step(v, w) == bool(engine.step(np.array([v]), np.array([w]))[0])
        assert np.allclose(ir.pose, engine.pose[0], rtol=0, atol=1e-9)
        assert np.allclose(ir.ranges(), engine.ranges()[0], rtol=0, atol=1e-6)
    assert ir.collisions == engine.collisions[0] > 10                  # it did hit things
    ir.close()


def test_a_step_taken_ahead_and_undone_leaves_no_trace():
    """The sim node's lockstep speculation: whether the guessed command is right (the step
    is kept) or wrong (undone, then the right one taken), every committed step equals the
    step of a world that never guessed: pose, ranges, collisions, bit for bit."""
    pytest.importorskip("irsim")
    from roomba_sim.sim_worlds import DiffDriveSimWorld

    plain, ahead = (DiffDriveSimWorld(0, dd.DEFAULT_OBSTACLES, "irsim", "random")
                    for _ in range(2))
    commands, guesses = np.random.default_rng(0), np.random.default_rng(1)
    for _ in range(400):
        # mostly straight on, so it runs into walls and obstacles
        command = ((0.5, 0.0) if commands.random() < 0.8 else
                   (float(commands.uniform(-0.5, 0.5)), float(commands.uniform(-2, 2))))
        for world in (plain, ahead):
            world.step(command)
        assert ahead.pose() == plain.pose() and ahead.collided == plain.collided
        assert np.array_equal(ahead.ranges(), plain.ranges())
        assert ahead.collisions == plain.collisions
        right = guesses.random() < 0.5
        ahead.speculate(command if right else (0.5, float(guesses.uniform(-1, 1))))
        assert ahead.pose() == plain.pose()          # a pending guess is not reported
    assert plain.collisions > 20                    # undoing a collision was exercised
    assert 0 < ahead.speculation_hits < ahead.speculated == 400
    assert len(ahead.sim.robot.trajectory) == len(plain.sim.robot.trajectory) + 1
    numpy_world = DiffDriveSimWorld(3, dd.DEFAULT_OBSTACLES, "numpy")
    numpy_world.speculate((0.5, 0.0))                # the vectorised engine never guesses
    assert numpy_world.speculated == 0 and numpy_world.pose() == (1.0, 19.0, 0.0)


# -------------------------------------------------------------- the strategies
def test_walk_keeps_the_wall_on_its_right_at_the_set_distance():
    poses, commands, scans, engine = drive(empty_world((2.0, 0.9, 0.0)), WallWalk(), 400)
    right = sector_min(scans, -120, -60)
    assert engine.collisions[0] == 0
    assert abs(np.median(right[150:300]) - WallWalk.DISTANCE) < 0.05
    assert poses[300, 0] > poses[0, 0] + 8                  # along the south wall, eastwards
    assert (np.abs(poses[150:300, 1] - WallWalk.DISTANCE) < 0.15).all()   # it weaves a little


def test_crash_turns_left_by_its_fixed_angle_at_an_obstacle():
    poses, commands, scans, engine = drive(empty_world((25.0, 10.0, 0.0)), Crash(), 200)
    turning = commands[:, 1] != 0
    first = int(np.argmax(turning))
    assert sector_min(scans[first:first + 1], -25, 25)[0] < BLOCKED
    assert (commands[:first, 0] > 0).all() and (commands[:first, 1] == 0).all()
    assert turning[first:first + Crash.TURN_STEPS].all() and not turning[first + 10]
    assert (commands[first:first + 10, 1] == TURN_RATE).all()
    assert math.isclose(poses[first + 10, 2], math.pi / 2, abs_tol=1e-9)   # exactly 90° left
    assert engine.collisions[0] == 0


def test_rnd_crash_turns_by_a_random_angle_and_side():
    angles = set()
    for seed in range(12):
        u = np.random.default_rng(seed).random(300)
        poses, commands, _, _ = drive(empty_world((25.0, 10.0, 0.0)), RandomCrash(), 200, u)
        turning = np.flatnonzero(commands[:, 1] != 0)
        first = turning[0]
        run = first + np.argmax(commands[first:, 1] == 0)
        angles.add(round(float(np.degrees(commands[first:run, 1].sum() * dd.STEP_TIME))))
    assert len(angles) >= 5 and all(18 <= abs(a) <= 180 and a % 9 == 0 for a in angles)
    assert any(a < 0 for a in angles) and any(a > 0 for a in angles)


def test_zigzag_sweeps_lanes_with_side_steps():
    poses, commands, _, engine = drive(narrow_world(), Zigzag(), 1000)
    lane = (commands[:, 1] == 0) & (commands[:, 0] > 0)
    headings = np.round(np.degrees(poses[lane, 2])) % 360
    assert set(headings) <= {0.0, 180.0, 270.0}              # east, west lanes; side steps S
    lane_y = sorted({round(float(y), 2) for y, h in zip(poses[lane, 1], headings)
                     if h in (0.0, 180.0)}, reverse=True)
    assert lane_y[:4] == [19.0, 18.25, 17.5, 16.75]          # one side step (0.75 m) a lane
    assert engine.collisions[0] == 0


def test_rnd_zigzag_flips_the_side_only_with_small_uniforms():
    world = narrow_world()
    never = drive(world, Zigzag(), 800)[1]
    assert np.array_equal(drive(world, RandomZigzag(), 800, np.full(800, 0.9))[1], never)
    flips = drive(world, RandomZigzag(), 800, np.full(800, 0.1))[1]
    assert not np.array_equal(flips, never)


@pytest.mark.parametrize("name", STRATEGY_NAMES)
def test_batch_robot_equals_robot_alone(name):
    worlds = [dd.random_world(s) for s in (1, 2, 3)]
    batch = simulate_continuous(worlds, [name] * 3, 300, [11, 12, 13], nothing, 1.6)
    alone = simulate_continuous(worlds[1:2], [name], 300, [12], nothing)
    assert np.array_equal(batch.poses[1], alone.poses[0])
    assert np.array_equal(batch.commands[1], alone.commands[0])
    again = simulate_continuous(worlds[1:2], [name], 300, [12], nothing)
    assert np.array_equal(again.commands, alone.commands)          # deterministic per seed


def test_random_strategies_depend_on_the_seed():
    world = [narrow_world()]
    for name in ("RND_WALK", "RND_CRASH", "RND_ZIGZAG"):
        a = simulate_continuous(world, [name], 600, [1], nothing).commands
        b = simulate_continuous(world, [name], 600, [2], nothing).commands
        assert not np.array_equal(a, b), name


def test_make_strategy_names():
    assert STRATEGY_NAMES == ("WALK", "RND_WALK", "CRASH", "RND_CRASH", "ZIGZAG", "RND_ZIGZAG")
    assert make_strategy("walk").name == "WALK"
    with pytest.raises(LfoError):
        make_strategy("SPIRAL")


def test_scan_to_ranges_reads_rep117():
    r = np.full(360, np.inf, dtype=np.float32)
    r[0], r[1], r[2] = np.nan, -np.inf, 0.5
    out = dd.scan_to_ranges(r, dd.ANGLE_MIN, dd.ANGLE_INCREMENT)
    assert out[0] == dd.RANGE_MAX and out[1] == 0.0 and out[2] == 0.5 and out[3] == dd.RANGE_MAX
    with pytest.raises(LfoError):
        dd.scan_to_ranges(r[:4], 0.0, math.pi / 2)
