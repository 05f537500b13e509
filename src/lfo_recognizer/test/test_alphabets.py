"""Observation alphabets: specs, the grid preset == today's discretiser, diff-drive binning,
alphabet sizes through traces, PFAs, learners and model files."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from lfo_cloner.learners import LEARNER_NAMES, load_learner, make_learner
from lfo_cloner.policies import load_policy
from lfo_cloner.rollout import TablePolicy
from lfo_recognizer.alphabets import (
    GRID,
    AlphabetError,
    alphabet_from_dict,
    check_alphabet,
    diff_drive_alphabet,
    load_alphabet,
)
from lfo_recognizer.model_files import digest
from lfo_recognizer.pfa import PFA, ModelFileError, load_models
from lfo_recognizer.traces import Trace, TraceError, n_states
from roomba_sim.commands import (
    BACKWARD,
    FORWARD,
    FORWARD_LEFT,
    FORWARD_RIGHT,
    STOP,
    TURN_LEFT,
    TURN_RIGHT,
    diff_drive_action,
    velocity_to_action,
)
from roomba_sim.errors import LfoError
from roomba_sim.sensors import (
    SECTOR_CENTRES,
    ObservationError,
    discretize_ranges,
    sector_membership,
    sector_minima,
)

DIFF = diff_drive_alphabet()


def outcome(fn, *args):
    """fn(*args), or the ObservationError class when it raises one."""
    try:
        return fn(*args)
    except ObservationError:
        return ObservationError


def random_scan(rng: np.random.Generator):
    n = int(rng.choice([1, 3, 4, 4, 7, 90, 360, 720]))
    ranges = rng.uniform(0.0, 3.0, n)
    special = rng.random(n)
    ranges[special < 0.05] = np.nan
    ranges[(special >= 0.05) & (special < 0.1)] = np.inf
    ranges[(special >= 0.1) & (special < 0.13)] = -np.inf
    angle_min = float(rng.choice([0.0, -math.pi, rng.uniform(-4, 4)]))
    increment = float(rng.choice([math.pi / 2, 2 * math.pi / n, rng.uniform(-0.5, 0.5)]))
    range_min = float(rng.choice([0.0, 0.12, -1.0, math.nan]))
    range_max = float(rng.choice([math.inf, 3.5, 2.0, math.nan]))
    return ranges, angle_min, increment, range_min, range_max


# ------------------------------------------------------------------ grid == today
def test_grid_preset_is_todays_discretiser_and_velocity_rule():
    rng = np.random.default_rng(7)
    for _ in range(3000):
        scan = random_scan(rng)
        assert outcome(GRID.percept, *scan) == outcome(discretize_ranges, *scan)
        vx, vy = rng.choice([0.0, 1e-4, -1e-3, 0.5, -1.0, math.nan, math.inf], 2)
        vx, vy = float(vx), float(vy)
        wz = float(rng.normal())
        assert outcome(GRID.action, vx, vy, wz) == outcome(velocity_to_action, vx, vy)
    grid_05 = load_alphabet("grid", obstacle_range=0.5)
    scan = random_scan(rng)
    assert outcome(grid_05.percept, *scan) == outcome(discretize_ranges, *scan, 0.5)
    assert (GRID.n_percepts, GRID.n_actions) == (16, 4)


def test_the_4_beam_fast_path_takes_the_float32_increment_a_laserscan_carries():
    # LaserScan.angle_increment is a float32: after DDS or a bag the sim's pi/2 arrives as
    # float32(pi/2), and the fast path (checked against the general code, which it skips)
    # must still be taken and give the general code's bits
    from roomba_sim.sensors import SIM_ANGLE_INCREMENT_F32

    increment = SIM_ANGLE_INCREMENT_F32
    assert increment != math.pi / 2 and float(np.float32(increment)) == increment
    rng = np.random.default_rng(5)
    values = [0.0, 0.5, 0.999, 1.0, 1.0000001, 2.0, 99.0, 150.0, math.inf, -math.inf, math.nan]
    for _ in range(3000):
        ranges = [float(rng.choice(values)) for _ in range(4)]
        range_min = float(rng.choice([0.0, 0.12, -1.0, math.nan]))
        range_max = float(rng.choice([math.inf, 100.0, 2.0, math.nan]))
        # angle_min 2 pi: the same beam angles, but not the fast path's layout
        general = outcome(discretize_ranges, ranges, 2 * math.pi, increment, range_min,
                          range_max)
        assert outcome(discretize_ranges, ranges, 0.0, increment, range_min,
                       range_max) == general
    calls = []
    import roomba_sim.sensors as sensors

    original = sensors._simple_bits
    try:
        sensors._simple_bits = lambda *a: calls.append(a) or original(*a)
        discretize_ranges([1.0, 5.0, 5.0, 5.0], 0.0, increment, 0.0, 100.0)
    finally:
        sensors._simple_bits = original
    assert len(calls) == 1


@pytest.mark.parametrize("angle_min,increment", [(0.0, 1e308), (0.0, -1e308), (1e308, 1e308)])
def test_an_increment_whose_beam_angles_overflow_is_one_clear_error(angle_min, increment):
    # finite numbers whose last beam angle is not: one ObservationError, no numpy warning
    # (the fuzz test once printed "overflow encountered in multiply" from the general path)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ObservationError, match="not finite"):
            discretize_ranges([1.0] * 5, angle_min, increment)
        with pytest.raises(ObservationError, match="not finite"):
            sector_membership(5, angle_min, increment, np.array([0.0]), np.array([0.5]))
        assert discretize_ranges([0.5], angle_min if angle_min == 0.0 else 0.0, increment) == 8


def test_generic_sector_code_agrees_with_the_grid_discretiser():
    # the sector functions every non-grid alphabet uses give the grid's bits on its layout
    rng = np.random.default_rng(11)
    half = np.full(4, math.pi / 4)
    checked = 0
    for _ in range(2000):
        ranges, angle_min, increment, range_min, range_max = random_scan(rng)
        expected = outcome(discretize_ranges, ranges, angle_min, increment, range_min,
                           range_max)
        if expected is ObservationError or (len(ranges) == 4 and angle_min == 0.0):
            continue
        member = sector_membership(len(ranges), angle_min, increment, SECTOR_CENTRES, half)
        minima = sector_minima(ranges, member, range_min, range_max)
        assert GRID.percept_from_minima(minima) == expected
        checked += 1
    assert checked > 1000


def test_grid_percept_features_are_the_obstacle_bits():
    x = np.arange(16)
    assert np.array_equal(GRID.percept_features(x), (x[:, None] >> np.arange(4)) & 1)


# ---------------------------------------------------------------- diff-drive bins
@pytest.mark.parametrize("v, w, expected", [
    (0.0, 0.0, STOP), (0.019, 0.099, STOP), (-0.019, -0.099, STOP), (-0.0, 0.0, STOP),
    (0.02, 0.0, FORWARD), (0.2, 0.05, FORWARD), (0.2, -0.0999, FORWARD),
    (0.2, 0.1, FORWARD_LEFT), (0.2, -0.1, FORWARD_RIGHT), (0.02, 0.1, FORWARD_LEFT),
    (0.0, 0.1, TURN_LEFT), (0.0, -0.1, TURN_RIGHT), (0.01, 1.0, TURN_LEFT),
    (-0.02, 0.0, BACKWARD), (-0.3, 1.0, BACKWARD), (-0.3, -1.0, BACKWARD),
])
def test_diff_drive_bins(v, w, expected):
    assert diff_drive_action(v, w) == expected
    assert DIFF.action(v, 5.0, w) == expected          # linear.y is ignored by diff drive


@pytest.mark.parametrize("v, w", [(math.nan, 0.0), (0.0, math.nan), (math.inf, 0.0),
                                  (0.2, -math.inf)])
def test_diff_drive_invalid_commands(v, w):
    with pytest.raises(ObservationError):
        DIFF.action(v, 0.0, w)


def test_diff_drive_commands_bin_to_their_action():
    for action in range(DIFF.n_actions):
        vx, vy, wz = DIFF.command(action)
        assert DIFF.action(vx, vy, wz) == action
    for action in range(GRID.n_actions):
        assert GRID.action(*GRID.command(action)) == action


def scan360(front=9.0, left=9.0, right=9.0, back=9.0):
    """A 360-beam scan (angle_min -π, 1° apart) with one object per sector."""
    ranges = np.full(360, 9.0)
    angles = np.degrees(-math.pi + np.radians(1.0) * np.arange(360))
    for centre, value in ((0, front), (90, left), (-90, right), (180, back), (-180, back)):
        ranges[np.abs(angles - centre) < 1.5] = value
    return ranges, -math.pi, math.radians(1.0), 0.12, 8.0


def test_diff_drive_percepts():
    assert DIFF.n_percepts == 24 and DIFF.n_actions == 7
    assert DIFF.percept(*scan360()) == 0
    assert DIFF.levels_of(DIFF.percept(*scan360(front=0.8))).tolist() == [1, 0, 0, 0]
    assert DIFF.levels_of(DIFF.percept(*scan360(front=0.5))).tolist() == [2, 0, 0, 0]
    assert DIFF.levels_of(DIFF.percept(*scan360(right=0.3, back=0.4))).tolist() == [0, 0, 1, 1]
    assert DIFF.levels_of(DIFF.percept(*scan360(left=0.6))).tolist() == [0, 1, 0, 0]
    # REP 117: -inf is an obstacle nearer than range_min; NaN and beyond range_max are nothing
    assert DIFF.levels_of(DIFF.percept(*scan360(front=-math.inf))).tolist() == [2, 0, 0, 0]
    assert DIFF.percept(*scan360(front=math.nan, left=math.inf)) == 0
    assert DIFF.percept(*scan360(left=0.05)) == 0          # below range_min: invalid
    ranges, *rest = scan360()
    with pytest.raises(ObservationError):
        DIFF.percept([], *rest)
    codes = np.arange(24)
    features = DIFF.percept_features(codes)
    assert features.shape == (24, 5)                       # front: 2 thermometer columns
    assert len({tuple(row) for row in features}) == 24


# ------------------------------------------------------------------------- specs
def test_presets_and_files_round_trip(tmp_path):
    for alphabet in (GRID, DIFF, load_alphabet("grid", 0.5)):
        assert alphabet_from_dict(json.loads(json.dumps(alphabet.to_dict()))) == alphabet
    yaml_file = tmp_path / "robot.yaml"
    yaml_file.write_text("name: robot\npercepts:\n  sectors:\n"
                         "    - {name: front, centre_deg: 0, width_deg: 90, thresholds: [0.4]}\n"
                         "    - {name: rear, centre_deg: 180, width_deg: 270,"
                         " thresholds: [0.3, 0.6, 1.2]}\n"
                         "actions: {kind: diff_drive, linear_deadband: 0.05}\n")
    robot = load_alphabet(str(yaml_file))
    assert (robot.n_percepts, robot.n_actions) == (8, 7)
    assert robot.actions.linear_deadband == 0.05 and robot.actions.angular_deadband == 0.1
    json_file = tmp_path / "robot.json"
    json_file.write_text(json.dumps(robot.to_dict()))
    assert load_alphabet(str(json_file)) == robot
    assert load_alphabet(None) == GRID and load_alphabet("") == GRID


@pytest.mark.parametrize("spec, message", [
    ({"name": "x"}, "percepts.sectors"),
    ({"percepts": {"sectors": []}, "actions": {"kind": "grid"}}, "percepts.sectors"),
    ({"percepts": {"sectors": [{"centre_deg": 0, "width_deg": 0, "thresholds": [1]}]},
      "actions": {"kind": "grid"}}, "width_deg"),
    ({"percepts": {"sectors": [{"centre_deg": 0, "width_deg": 90, "thresholds": [1, 0.5]}]},
      "actions": {"kind": "grid"}}, "ascending"),
    ({"percepts": {"sectors": [{"centre_deg": "front", "width_deg": 90, "thresholds": [1]}]},
      "actions": {"kind": "grid"}}, "centre_deg"),
    ({"percepts": {"sectors": [{"centre_deg": 0, "width_deg": 90, "thresholds": [1]}]},
      "actions": {"kind": "ackermann"}}, "actions.kind"),
    ({"percepts": {"sectors": [{"centre_deg": 0, "width_deg": 90, "thresholds": [1]}]},
      "actions": {"kind": "diff_drive", "linear_deadband": 0}}, "positive"),
    ({"percepts": {"sectors": [{"centre_deg": 0, "width_deg": 90, "thresholds": [1]}]},
      "actions": {"kind": "grid", "angular_deadband": 1}}, "unknown grid action key"),
    ({"percepts": {"sectors": [{"centre_deg": 0, "width_deg": 90, "thresholds": [1]}]},
      "actions": {"kind": "grid"}, "colour": 1}, "unknown key"),
    ({"percepts": {"sectors": [{"centre_deg": 0, "width_deg": 10, "thresholds": [1, 2, 3]}] * 7},
      "actions": {"kind": "grid"}}, "at most 4096"),
    ([1, 2], "mapping"),
])
def test_bad_specs_one_line(spec, message):
    with pytest.raises(AlphabetError, match=message) as info:
        alphabet_from_dict(spec)
    assert "\n" not in str(info.value)


def test_bad_names_and_files(tmp_path):
    with pytest.raises(AlphabetError, match="no alphabet 'turtle'"):
        load_alphabet("turtle")
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed\n")
    with pytest.raises(AlphabetError, match="cannot read alphabet file"):
        load_alphabet(str(bad))
    with pytest.raises(AlphabetError, match="grid alphabet only"):
        load_alphabet("diff_drive", obstacle_range=0.5)


# ------------------------------------------------------------------ sizes + models
def diff_traces(seed: int, n: int = 3, steps: int = 400) -> list[Trace]:
    rng = np.random.default_rng(seed)
    return [Trace(rng.integers(0, 24, steps), rng.integers(0, 7, steps), 24, 7)
            for _ in range(n)]


def test_trace_sizes_are_validated():
    assert Trace(np.array([23]), np.array([6]), 24, 7).n_percepts == 24
    with pytest.raises(TraceError, match="0..15"):
        Trace(np.array([23]), np.array([0]))
    with pytest.raises(TraceError, match="0..6"):
        Trace(np.array([0]), np.array([7]), 24, 7)
    with pytest.raises(TraceError, match="positive integer"):
        Trace(np.array([0]), np.array([0]), 0, 4)
    with pytest.raises(TraceError, match="mix alphabets"):
        PFA().fit([Trace(np.zeros(5, int), np.zeros(5, int))] + diff_traces(0, 1))


@pytest.mark.parametrize("model", [1, 2, 3])
def test_pfa_model_file_round_trip_with_alphabet(tmp_path, model):
    pfa = PFA(model=model, label="WANDER", alphabet="diff_drive").fit(diff_traces(1))
    assert pfa.transition_counts_.shape == (n_states(model, 24, 7), 7, 24)
    assert pfa.alphabet_ == DIFF.to_dict()
    loaded = PFA.load(pfa.save(tmp_path / "m.json"))
    assert loaded.alphabet_ == DIFF.to_dict() and loaded.n_percepts_ == 24
    test = diff_traces(2, 2)
    assert np.allclose(loaded.risk(test), pfa.risk(test))
    sample = loaded.sample(50, np.random.default_rng(0))
    assert (sample.n_percepts, sample.n_actions) == (24, 7)
    check_alphabet(loaded.alphabet_, DIFF, "m.json", (24, 7))
    with pytest.raises(AlphabetError, match="trained with alphabet 'diff_drive'") as info:
        check_alphabet(loaded.alphabet_, GRID, "m.json", (24, 7))
    assert "\n" not in str(info.value) and "alphabet:=diff_drive" in str(info.value)
    with pytest.raises(LfoError, match="alphabet 'grid' has 16"):
        PFA(model=model, alphabet="grid").fit(diff_traces(1))


def grid_model_file(tmp_path, legacy: bool):
    rng = np.random.default_rng(3)
    pfa = PFA(model=2, label="OLD").fit(Trace(rng.integers(0, 16, 300), rng.integers(0, 4, 300)))
    content = pfa.to_dict()
    if legacy:                            # what files looked like before alphabets
        content = {k: v for k, v in content.items() if k not in ("alphabet", "sha256")}
        content["sha256"] = digest(content)
    path = tmp_path / f"grid_{legacy}.json"
    path.write_text(json.dumps(content))
    return path, pfa


def test_files_from_before_alphabets_read_as_grid(tmp_path):
    path, pfa = grid_model_file(tmp_path, legacy=True)
    loaded = PFA.load(path)
    assert loaded.alphabet_ is None and np.array_equal(loaded.transition_counts_,
                                                       pfa.transition_counts_)
    check_alphabet(loaded.alphabet_, GRID, "old", (16, 4))
    check_alphabet(loaded.alphabet_, load_alphabet("grid", 0.5), "old", (16, 4))
    with pytest.raises(AlphabetError, match="records no alphabet"):
        check_alphabet(loaded.alphabet_, DIFF, "old", (16, 4))
    new_path, _ = grid_model_file(tmp_path, legacy=False)
    assert PFA.load(new_path).alphabet_ == GRID.to_dict()
    with pytest.raises(AlphabetError, match="trained with alphabet 'grid'"):
        check_alphabet(PFA.load(new_path).alphabet_, load_alphabet("grid", 0.5), "new",
                       (16, 4))


def test_model_files_with_inconsistent_alphabets(tmp_path):
    pfa = PFA(model=2, alphabet="diff_drive").fit(diff_traces(4))
    content = pfa.to_dict()
    content["alphabet"] = GRID.to_dict()           # sizes 24 x 7, alphabet 16 x 4
    del content["sha256"]
    content["sha256"] = digest(content)
    with pytest.raises(ModelFileError, match="invalid content"):
        PFA.from_dict(content)
    grid_path, _ = grid_model_file(tmp_path, legacy=False)
    diff_path = pfa.save(tmp_path / "diff.json")
    with pytest.raises(ModelFileError, match="different alphabets"):
        load_models([grid_path, diff_path])


@pytest.mark.parametrize("name", LEARNER_NAMES + ("PFA-X",))
def test_learners_on_the_diff_drive_alphabet(tmp_path, name):
    traces = diff_traces(5, 2, 300)
    learner = make_learner(name, 3, alphabet=DIFF).fit(traces)
    table = learner.action_table()
    assert table.shape == (n_states(3, 24, 7), 7) and np.allclose(table.sum(axis=1), 1)
    loaded = load_learner(learner.save(tmp_path / "l.json"))
    assert np.array_equal(loaded.action_table(), table)
    policy = load_policy(tmp_path / "l.json")
    assert policy.alphabet == DIFF.to_dict() and policy.sizes == (24, 7)
    table_policy = policy.policy()
    table_policy.reset(3)
    for _ in range(4):
        actions = table_policy.act(np.array([0, 11, 23]), np.array([0.1, 0.5, 0.99]))
        assert ((0 <= actions) & (actions < 7)).all()
    with pytest.raises(LfoError, match="alphabet 'grid' has 16"):
        make_learner(name, 1).fit(traces)


def test_table_policy_takes_sizes_from_the_table():
    policy = TablePolicy(np.full((24 * 24 * 7, 7), 1 / 7), 3)
    assert (policy.n_percepts_, policy.n_actions_) == (24, 7)


@pytest.mark.parametrize("model", [1, 2, 3])
def test_risk_stream_on_the_diff_drive_alphabet(model):
    from lfo_recognizer.recognition import RiskStream
    pfas = [PFA(model, label=str(i), alphabet=DIFF).fit(diff_traces(10 + i)) for i in range(3)]
    trace = diff_traces(20, 1, 120)[0]
    stream = RiskStream(pfas, window=50)
    for x, y in zip(trace.percepts, trace.actions):
        stream.update(int(x), int(y))
    assert np.allclose(stream.risk, [p.risk(trace) for p in pfas], rtol=1e-12)


def test_batch_observer_is_the_alphabet():
    # the continuous experiment's vectorised percepts == Alphabet.percept, scan by scan,
    # including beams on sector edges and scans sent as float32 (a LaserScan's fields)
    from lfo_recognizer.diff_drive import BatchObserver
    from roomba_sim.diff_drive import ANGLE_INCREMENT, ANGLE_MIN, N_BEAMS, RANGE_MAX
    rng = np.random.default_rng(5)
    ranges = rng.choice([0.3, 0.55, 0.7, 0.95, 1.5, np.inf], size=(200, N_BEAMS))
    observed = BatchObserver(DIFF).percepts(ranges)
    single = [DIFF.percept(r, ANGLE_MIN, ANGLE_INCREMENT, 0.0, RANGE_MAX) for r in ranges]
    as_sent = [float(np.float32(v)) for v in (ANGLE_MIN, ANGLE_INCREMENT, 0.0, RANGE_MAX)]
    sent = [DIFF.percept(r.astype(np.float32), *as_sent) for r in ranges]
    assert observed.tolist() == single == sent


def test_context_models_carry_the_alphabet(tmp_path):
    from lfo_recognizer.context import ContextModel, check_compatible
    model = ContextModel(label="A", alphabet=DIFF).fit(diff_traces(6))
    assert model.alphabet_ == DIFF.to_dict()
    loaded = ContextModel.load(model.save(tmp_path / "a.context.json"))
    assert loaded.alphabet_ == DIFF.to_dict()
    from lfo_recognizer.context import load_context_models
    second = ContextModel(label="B", alphabet=DIFF).fit(diff_traces(8))
    reloaded = load_context_models([tmp_path / "a.context.json",
                                    second.save(tmp_path / "b.context.json")])
    assert [m.alphabet_ for m in reloaded] == [DIFF.to_dict()] * 2   # population rebuilt
    check_alphabet(loaded.alphabet_, DIFF, "a", (loaded.n_percepts_, loaded.n_actions_))
    with pytest.raises(AlphabetError, match="trained with alphabet 'diff_drive'"):
        check_alphabet(loaded.alphabet_, GRID, "a", (loaded.n_percepts_, loaded.n_actions_))
    other = ContextModel(label="B").fit(diff_traces(7))           # sizes only, no alphabet
    assert other.alphabet_ is None
    with pytest.raises(ModelFileError, match="different contexts or alphabets"):
        check_compatible([loaded, other])
    with pytest.raises(AlphabetError, match="alphabet 'grid' has 16"):
        ContextModel(alphabet="grid").fit(diff_traces(6))
    grid_model = ContextModel().fit(Trace(np.zeros(50, int), np.zeros(50, int)))
    assert grid_model.alphabet_ == GRID.to_dict()


def test_plot_refuses_a_model_of_another_alphabet(tmp_path):
    from lfo_recognizer import plot
    path = PFA(model=1, label="TB", alphabet=DIFF).fit(diff_traces(9)).save(tmp_path / "tb.json")
    with pytest.raises(AlphabetError, match="pass --alphabet diff_drive"):
        plot.main([str(tmp_path / "some_bag"), "--models", str(path)])
