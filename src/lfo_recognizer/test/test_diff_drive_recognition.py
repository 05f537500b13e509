"""Recognition on the continuous world: the batch observer, decisions, the experiment's shape."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lfo_recognizer.alphabets import load_alphabet
from lfo_recognizer.context import DIFF_DRIVE_FEATURES
from lfo_recognizer.diff_drive import (
    RUN_GRAM_TRAIN_STARTS,
    BatchObserver,
    decisions,
    diff_drive_training_seeds,
    identifiable_steps,
    traces_by_strategy,
    training_runs,
    validation_world_seeds,
)
from lfo_recognizer.diff_drive import test_runs as held_out_test_runs
from lfo_recognizer.diff_drive import test_world_seeds as held_out_world_seeds
from lfo_recognizer.experiment import main as experiment_main
from lfo_recognizer.pfa import PFA
from roomba_sim import diff_drive as dd
from roomba_sim.diff_batch import simulate_continuous
from roomba_sim.diff_strategies import STRATEGY_NAMES
from roomba_sim.errors import LfoError

BAGS = Path(__file__).resolve().parents[3] / "bags" / "diff_drive"


def test_batch_observer_equals_the_alphabet_scan_by_scan():
    alphabet = load_alphabet("diff_drive")
    observer = BatchObserver(alphabet)
    engine = dd.BatchEngine([dd.random_world(s) for s in range(8)])
    rng = np.random.default_rng(0)
    for _ in range(60):
        v, w = rng.choice([0.0, 0.3, -0.1], 8), rng.choice([0.0, 0.05, 1.0, -1.0, 1.57], 8)
        ranges = engine.ranges()
        x, y = observer(ranges, v, w)
        for i in range(8):
            scan = dd.to_rep117(ranges[i])
            assert x[i] == alphabet.percept(scan, float(np.float32(dd.ANGLE_MIN)),   # a msg's
                                            float(np.float32(dd.ANGLE_INCREMENT)),
                                            float(np.float32(dd.RANGE_MIN)), dd.RANGE_MAX)
            assert y[i] == alphabet.action(v[i], 0.0, w[i])
        engine.step(v, w)


def test_decisions_settle_where_the_label_stops_changing():
    alphabet = load_alphabet("diff_drive")
    runs = training_runs(steps=200, alphabet=alphabet)
    traces = traces_by_strategy(runs, alphabet)
    pfas = [PFA(model=1, label=s, alphabet=alphabet).fit(traces[s]) for s in STRATEGY_NAMES]
    d = decisions(pfas, runs.percepts, runs.actions)
    assert d.labels.shape == (36,) and ((d.steps >= 1) & (d.steps <= 200)).all()
    final = np.argmax([p.log_probability(runs.percepts, runs.actions) for p in pfas], axis=0)
    assert np.array_equal(d.labels, final)


def test_identifiable_steps_by_hand():
    # 3 behaviours x 2 worlds, 4 steps; trace g * 2 + i is behaviour g in world i
    x = np.zeros((6, 4), np.int64)
    y = np.array([[1, 1, 1, 1], [1, 1, 1, 1],      # A
                  [1, 1, 3, 3], [1, 1, 1, 1],      # B: leaves A at step 3 in world 0
                  [1, 2, 2, 2], [1, 1, 1, 1]])     # C: leaves both at step 2 in world 0
    x[1, 3] = 5                                    # world 1: A's percept differs at step 4
    bound = identifiable_steps(x, y, 3)
    # world 0: A vs B 3, A vs C 2 -> 3; B vs C 2 -> B 3; C 2.  world 1: A 4, B and C never (5)
    assert bound.tolist() == [[3, 4], [3, 5], [2, 5]]


def test_seeds_are_disjoint_and_reproducible():
    assert not set(held_out_world_seeds(2016, 100)) & set(dd.TRAINING_SEEDS)
    assert diff_drive_training_seeds() == diff_drive_training_seeds()
    assert len(set(diff_drive_training_seeds())) == 36
    validation = validation_world_seeds(2016, 50)
    assert not set(validation) & (set(held_out_world_seeds(2016, 1000)) | set(dd.TRAINING_SEEDS))
    assert validation == validation_world_seeds(2016, 50)


def test_experiment_selects_the_context_model_on_validation_worlds(tmp_path, capsys):
    out = tmp_path / "r.json"
    assert experiment_main(["--world", "diff_drive", "--maps", "2", "--steps", "120",
                            "--models", "1", "--context", "--validation-maps", "1",
                            "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    names = [m["name"] for m in doc["methods"]]
    assert names[-3:] == ["context model, grid-selected defaults",
                          "context model, selected on diff-drive validation",
                          "run n-gram classifier"]
    # the classifier: trained on the bags' runs from the fixed start, decided per run
    assert doc["run_grams"]["train_starts"] == 1
    grams = doc["methods"][-1]
    assert np.allclose(np.array(grams["confusion"]).sum(axis=0), 1.0)
    assert 1 <= grams["decision_steps_median"] <= 121
    selection = doc["context_selection"]
    assert selection["validation"]["world_seeds"] == validation_world_seeds(2016, 1)
    assert selection["validation"]["steps"] == 120
    assert set(selection["contexts"]) <= set(DIFF_DRIVE_FEATURES) and selection["contexts"]
    assert set(selection["params"]) == {"strength", "adapt", "population"}
    # the trail starts with every candidate alone: the rule, not a hand-picked list
    assert [t["contexts"] for t in selection["trail"][:len(DIFF_DRIVE_FEATURES)]] == \
        [[f] for f in DIFF_DRIVE_FEATURES]
    text = capsys.readouterr().out
    assert f"--contexts {','.join(selection['contexts'])}" in text
    bound = doc["timing"]["identifiable_steps"]
    assert len(bound["median_per_strategy"]) == 6 and 1 <= bound["median"] <= 121
    assert "Lower bound on steps to decision" in text


def test_experiment_cli_writes_the_methods_json(tmp_path, capsys):
    out = tmp_path / "r.json"
    assert experiment_main(["--world", "diff_drive", "--maps", "2", "--steps", "150",
                            "--models", "1", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert [m["name"] for m in doc["methods"]] == ["PFA Model 1", "PFA Model 1, policy score"]
    for m in doc["methods"]:
        assert np.array(m["confusion"]).shape == (6, 6)
        assert np.allclose(np.array(m["confusion"]).sum(axis=0), 1.0)
    assert doc["strategies"] == list(STRATEGY_NAMES) and doc["config"]["worlds"] == 2
    assert "Recognition rate per true strategy" in capsys.readouterr().out


def test_random_starts_move_every_run_and_keep_the_worlds(tmp_path):
    alphabet = load_alphabet("diff_drive")
    fixed = training_runs(steps=30, alphabet=alphabet)
    moved = training_runs(steps=30, alphabet=alphabet, starts="random")
    assert fixed.percepts.shape == moved.percepts.shape == (36, 30)
    assert not np.array_equal(fixed.percepts, moved.percepts)
    # K starts per world: K x 36 runs, the first K of a strategy on the first training world
    more = training_runs(steps=30, alphabet=alphabet, starts="random", train_starts=3)
    assert more.percepts.shape == (108, 30)
    # test worlds: the six strategies share each world's start (their first percept)
    test = held_out_test_runs(3, 5, alphabet=alphabet, starts="random")
    assert (test.percepts[:, 0].reshape(6, 3) == test.percepts[0:3, 0]).all()
    for bad in ({"starts": "corner"}, {"starts": "fixed", "train_starts": 2},
                {"starts": "random", "train_starts": 0}):
        with pytest.raises(LfoError):
            training_runs(steps=5, alphabet=alphabet, **bad)
    out = tmp_path / "r.json"
    assert experiment_main(["--world", "diff_drive", "--maps", "2", "--steps", "40",
                            "--models", "1", "--starts", "random", "--train-starts", "2",
                            "--context", "--validation-maps", "1", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["config"]["starts"] == "random" and doc["config"]["train_starts"] == 2
    assert doc["context_selection"]["validation"]["starts"] == "random"
    assert [m["name"] for m in doc["methods"]][-3:] == [
        "context model, the committed selection (fixed-start validation)",
        "context model, selected on diff-drive validation", "run n-gram classifier"]
    # the classifier's own training starts (chosen on validation), not --train-starts
    assert doc["run_grams"]["train_starts"] == RUN_GRAM_TRAIN_STARTS != 2
    with pytest.raises(LfoError, match="--train-starts"):
        experiment_main(["--world", "diff_drive", "--maps", "1", "--train-starts", "2"])
    with pytest.raises(LfoError, match="is for --world diff_drive"):
        experiment_main(["--starts", "random"])


def test_a_second_test_set_is_a_slice_of_a_longer_one(capsys):
    """--first-world K: worlds K.. of the test streams, each robot the one it is in a run of
    the first K + maps worlds (so a second test set is disjoint from the first)."""
    alphabet = load_alphabet("diff_drive")
    for starts in ("fixed", "random"):
        longer = held_out_test_runs(3, 25, alphabet=alphabet, starts=starts)
        second = held_out_test_runs(1, 25, alphabet=alphabet, starts=starts, first_world=2)
        rows = [s * 3 + 2 for s in range(6)]
        assert np.array_equal(longer.percepts[rows], second.percepts)
        assert np.array_equal(longer.actions[rows], second.actions)
        assert not np.array_equal(longer.actions[[s * 3 for s in range(6)]], second.actions)
    assert experiment_main(["--world", "diff_drive", "--maps", "1", "--steps", "30",
                            "--models", "1", "--first-world", "100", "--quiet"]) == 0
    assert "test worlds 100-100" in capsys.readouterr().out
    for bad in (["--world", "diff_drive", "--first-world", "950"],
                ["--world", "diff_drive", "--first-world", "850", "--maps", "200"],
                ["--first-world", "100"]):
        with pytest.raises(LfoError, match="first-world"):
            experiment_main(bad)


@pytest.mark.skipif(not (BAGS / "CRASH_world101").is_dir(), reason="no diff-drive bags")
def test_a_bag_holds_the_experiments_training_run():
    from lfo_recognizer.bags import read_traces

    alphabet = load_alphabet("diff_drive")
    (trace,), _ = read_traces(BAGS / "CRASH_world101", alphabet=alphabet)
    k = STRATEGY_NAMES.index("CRASH") * len(dd.TRAINING_SEEDS)     # as training_runs seeds it
    run = simulate_continuous([dd.random_world(dd.TRAINING_SEEDS[0])], ["CRASH"], len(trace),
                              [diff_drive_training_seeds()[k]], BatchObserver(alphabet), 1.6)
    assert len(trace) == 3000
    assert np.array_equal(trace.percepts, run.percepts[0])
    assert np.array_equal(trace.actions, run.actions[0])
