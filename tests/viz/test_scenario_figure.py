"""The run figure draws every robot and writes its file atomically."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

from swarmguard.behaviours import Normal, Spoofing
from swarmguard.geometry import ConvexPolygon
from swarmguard.simulation import Scenario, SimulationConfig, simulate
from swarmguard.viz import plot_run, save_run_figure

AREA = ConvexPolygon([[0, 0], [8, 0], [8, 6], [0, 6]])


def spoofing_run():
    scenario = Scenario.sample(AREA, [Normal(), Normal(), Spoofing()], seed=2)
    return simulate([scenario], SimulationConfig(dynamics="kinematic", max_steps=6)).run(0)


def test_plot_shows_broadcast_true_and_roi() -> None:
    ax = plot_run(spoofing_run())
    labels = ax.get_legend_handles_labels()[1]
    assert {"normal", "spoofing", "spoofing (true)", "spoofing ROI"} <= set(labels)
    matplotlib.pyplot.close(ax.figure)


def test_save_writes_the_file_and_no_partial(tmp_path: Path) -> None:
    path = save_run_figure(spoofing_run(), tmp_path / "figures" / "run.png")
    assert path.stat().st_size > 10_000
    assert [p.name for p in path.parent.iterdir()] == ["run.png"]
