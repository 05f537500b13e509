"""The run picture (``plot``, the demo): units on the axes, lower = more likely said, the
trajectory coloured by time, the map legend off the map, the risk legend ranked."""

from __future__ import annotations

import matplotlib
import numpy as np
import pytest
from matplotlib.collections import LineCollection

from lfo_recognizer.plot import plot_run
from roomba_sim.world import random_map

matplotlib.use("Agg")


@pytest.fixture
def figure(monkeypatch, tmp_path):
    """Draw a run and keep the figure plot_run closes."""
    import matplotlib.pyplot as plt
    kept = []
    monkeypatch.setattr(plt, "close", kept.append)
    positions = np.array([[1 + i % 50, 38 - i // 50] for i in range(200)], dtype=float)
    risks = np.tile([0.9, 0.4, 0.7], (200, 1)) + np.linspace(0, 0.1, 200)[:, None]
    path = plot_run(random_map(1), positions, risks, ["A", "B", "C"], tmp_path / "run.png")
    assert path.stat().st_size > 10_000
    return kept[0]


def test_risk_axis_has_its_unit_and_says_lower_is_more_likely(figure):
    ax_map, ax_risk = figure.axes[:2]      # then the colour bar
    assert "nats" in ax_risk.get_ylabel() and "lower = more likely" in ax_risk.get_ylabel()
    assert ax_map.get_xlabel() == "x [m]" and ax_map.get_ylabel() == "y [m]"


def test_risk_legend_is_ranked_lowest_first(figure):
    ax_risk = figure.axes[1]
    names = [t.get_text().split()[0] for t in ax_risk.get_legend().get_texts()]
    assert names == ["B", "C", "A"]


def test_trajectory_is_coloured_by_time_and_the_legend_is_off_the_map(figure):
    ax_map = figure.axes[0]
    (line,) = [c for c in ax_map.collections if isinstance(c, LineCollection)]
    assert np.array_equal(line.get_array(), np.arange(1, 200))
    figure.canvas.draw()
    legend = ax_map.get_legend().get_window_extent()
    assert legend.y1 <= ax_map.get_window_extent().y0     # below the map, not over it
