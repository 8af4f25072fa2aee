"""Figures and animations of swarms and of what detectors make of them, and the reports that
embed them. matplotlib is imported only when a figure is drawn."""

from __future__ import annotations

from swarmguard.viz.countermeasure import save_countermeasure_figures
from swarmguard.viz.metrics import save_report
from swarmguard.viz.outcomes import save_scenario_figures
from swarmguard.viz.redteam import save_redteam_frontier
from swarmguard.viz.residuals import save_residual_figure
from swarmguard.viz.scenario import (
    plot_run,
    plot_trajectories,
    save_axes,
    save_figure,
    save_replay_figure,
    save_run_figure,
)

__all__ = [
    "plot_run",
    "plot_trajectories",
    "save_axes",
    "save_countermeasure_figures",
    "save_figure",
    "save_redteam_frontier",
    "save_replay_figure",
    "save_report",
    "save_residual_figure",
    "save_run_figure",
    "save_scenario_figures",
]
