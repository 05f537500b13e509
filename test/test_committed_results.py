"""The committed grid results are a regression test: recomputing a slice of them (the seeds
and settings recorded in docs/results/*.json) must give the very numbers committed."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from lfo_cloner.experiment import run_experiment as run_cloning
from lfo_recognizer.experiment import run_experiment as run_recognition

RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results"


def committed(name: str) -> dict:
    return json.loads((RESULTS / f"{name}.json").read_text(encoding="utf-8"))


def test_recognition_tables_unchanged():
    data = committed("recognition")
    config = data["config"]
    tables = run_recognition((1, 2, 3), config["seed"], config["maps"], config["steps"],
                             config["obstacles"], config["concatenate"])
    for model, table in tables.items():
        stored = data["models"][str(model)]
        assert table.mean_risk.round(6).tolist() == stored["mean_risk"], model
        assert table.confusion.round(6).tolist() == stored["confusion"], model


def test_cloning_tables_unchanged_for_a_slice():
    data = committed("cloning")
    config = data["config"]
    learners = ["PFA", "DT", "NB"]
    results = run_cloning((2,), config["seed"], config["maps"], config["steps"],
                          config["obstacles"], learners)
    stored = data["models"]["2"]
    columns = [stored["learners"].index(name) for name in learners]
    for key, ours in (("accuracy", results[2].accuracy), ("mc_distance", results[2].distance)):
        assert np.array(stored[key])[:, columns].tolist() == ours.round(6).tolist(), key
