"""Figures and animations of swarms. matplotlib is imported only when a figure is drawn."""

from __future__ import annotations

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
    "save_figure",
    "save_replay_figure",
    "save_residual_figure",
    "save_run_figure",
]
