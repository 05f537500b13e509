"""Cloning on the continuous world: command tables, stuck robots, the experiment's JSON shape,
and a clone that must reproduce its strategy."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lfo_cloner.diff_drive import (
    DIFF_DRIVE_CONTEXT_PARAMS,
    DIFF_DRIVE_CONTEXTS,
    command_table,
    continuous_rollout,
    run_diff_drive,
    stuck_robots,
)
from lfo_cloner.experiment import main as experiment_main
from lfo_cloner.metrics import mc_distance
from lfo_cloner.rollout import TablePolicy
from lfo_recognizer.alphabets import load_alphabet
from lfo_recognizer.diff_drive import test_runs as held_out_runs
from lfo_recognizer.diff_drive import test_world_seeds as held_out_world_seeds
from lfo_recognizer.diff_drive import training_runs
from roomba_sim.commands import FORWARD, TURN_LEFT
from roomba_sim.diff_drive import random_world
from roomba_sim.diff_strategies import STRATEGY_NAMES
from roomba_sim.errors import LfoError

RESULTS = Path(__file__).resolve().parents[3] / "docs" / "results"


def test_command_tables_stay_in_their_bins():
    alphabet = load_alphabet("diff_drive")
    own = command_table(alphabet)
    assert own.shape == (6, 7, 2)
    assert own[0, FORWARD].tolist() == [0.2, 0.0] and own[0, TURN_LEFT].tolist() == [0.0, 0.8]
    runs = training_runs(steps=200, alphabet=alphabet)
    learned = command_table(alphabet, "demonstrator", runs)
    for s in range(len(STRATEGY_NAMES)):
        for a in range(7):                       # every bin's mean command is in the bin
            assert alphabet.action(learned[s, a, 0], 0.0, learned[s, a, 1]) == a
    walk = runs.commands[:6].reshape(-1, 2)
    assert learned[0, FORWARD, 0] == pytest.approx(0.3)        # the strategies cruise at 0.3
    assert (walk[:, 0] == 0.3).any()
    with pytest.raises(LfoError):
        command_table(alphabet, "fast")


def test_diff_drive_experiment_needs_a_table_learner_beside_ctx():
    with pytest.raises(LfoError, match="at least one of PFA"):
        run_diff_drive(models=(1,), n_worlds=1, steps=20, learners=["ctx"])


def test_a_robot_turning_in_place_is_stuck_and_one_driving_is_not():
    alphabet = load_alphabet("diff_drive")
    worlds = [random_world(3), random_world(3)]
    table = np.zeros((2, alphabet.n_percepts, alphabet.n_actions))
    table[0, :, TURN_LEFT] = 1.0
    table[1, :, FORWARD] = 1.0
    runs = continuous_rollout(worlds, TablePolicy(table, 1, np.array([0, 1])), 60, [1, 2],
                              alphabet, command_table(alphabet), np.zeros(2, np.int64))
    assert stuck_robots(runs).tolist() == [True, False]
    assert (runs.actions[0] == TURN_LEFT).all() and (runs.actions[1] == FORWARD).all()
    # forward at the alphabet's 0.2 m/s: 0.02 m a step, east from the start, unless it hit
    moved = runs.poses[1, -1, 0] - runs.poses[1, 0, 0]
    assert moved == pytest.approx(59 * 0.02, abs=1e-4) or runs.collisions[1] > 0


def test_ctx_settings_are_the_diff_drive_recognition_selection():
    selection = json.loads((RESULTS / "diff_drive_recognition.json").read_text())[
        "context_selection"]
    assert list(DIFF_DRIVE_CONTEXTS) == selection["contexts"]
    assert DIFF_DRIVE_CONTEXT_PARAMS == selection["params"]


def test_tiny_experiment_json_and_a_trivially_clonable_strategy(tmp_path):
    """40 steps from the start of a held-out world: CRASH drives straight ahead (the start has
    1.5 m clearance), so its DT clone, sending CRASH's own mean forward command, must drive
    the same path, see the same percepts and score H equal to the reference's H(T', T')."""
    out = tmp_path / "c.json"
    assert experiment_main(["--world", "diff_drive", "--maps", "2", "--steps", "40",
                            "--training-steps", "300", "--models", "1", "3",
                            "--commands", "demonstrator",
                            "--learners", "PFA", "DT", "NB", "CTX", "--quiet",
                            "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    grid = json.loads((RESULTS / "cloning.json").read_text())
    assert set(doc) >= set(grid) and doc["strategies"] == grid["strategies"]
    assert doc["config"]["world"] == "diff_drive" and doc["config"]["worlds"] == 2
    for model in ("1", "3"):
        m = doc["models"][model]
        assert set(m) >= set(grid["models"][model]) - {"context"} | {"context"}
        assert set(m["context"]) >= set(grid["models"][model]["context"])
        assert m["learners"] == ["PFA", "DT", "NB"]
        assert np.array(m["accuracy"]).shape == (6, 3)
        assert np.array(m["mc_distance_per_map"]).shape == (6, 3, 2)
        assert np.array(m["winners"]).sum(axis=1) == pytest.approx([2.0] * 6, abs=1e-3)
    params = doc["models"]["1"]["context"]["params"]
    selection = params["rollout_selection"]
    assert len(selection["trail"]) == 4
    assert params["rollout"] == min(selection["trail"], key=lambda t: t["mean_h"])["settings"]
    assert not set(selection["validation"]["world_seeds"]) & set(held_out_world_seeds(2016, 1000))
    crash = STRATEGY_NAMES.index("CRASH")
    reference = held_out_runs(2, 40)
    rows = slice(crash * 2, crash * 2 + 2)
    assert (reference.actions[rows] == FORWARD).all()             # the case is trivial
    for model in (1, 3):
        m = doc["models"][str(model)]
        own = mc_distance(reference.percepts[rows], reference.actions[rows],
                          reference.percepts[rows], reference.actions[rows], model,
                          n_percepts=24, n_actions=7)
        assert m["accuracy"][crash][1] == 1.0
        assert m["mc_distance_per_map"][crash][1] == pytest.approx(own.tolist(), abs=1e-5)
        assert m["stuck_clones"][crash][1] == 0


def test_random_starts_clone_from_where_the_test_robots_started(tmp_path):
    from lfo_recognizer.diff_drive import held_out_worlds

    worlds = held_out_worlds(2, starts="random")
    reference = held_out_runs(2, 5, starts="random")
    assert all(w.start != worlds[0].start for w in worlds[1:])
    for i, pose in enumerate(reference.poses[:, 0]):       # pose before the first step
        assert pose == pytest.approx(worlds[i % 2].start, abs=1e-5)
    out = tmp_path / "c.json"
    assert experiment_main(["--world", "diff_drive", "--maps", "2", "--steps", "30",
                            "--training-steps", "60", "--models", "1", "--learners", "DT",
                            "--starts", "random", "--train-starts", "2", "--quiet",
                            "--json", str(out)]) == 0
    config = json.loads(out.read_text())["config"]
    assert config["starts"] == "random" and config["train_starts"] == 2
    with pytest.raises(LfoError, match="--starts"):
        experiment_main(["--starts", "random"])
