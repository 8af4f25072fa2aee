"""The picture of one run: polygon, final Voronoi cells, trajectories, ROIs."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from swarmguard.geometry import voronoi_cells
from swarmguard.simulation import RunRecord

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = ["plot_run", "save_run_figure"]

#: One colour per behaviour, normal robots in grey.
BEHAVIOUR_COLOURS = {
    "normal": "#7f7f7f",
    "brute_force": "#2c3586",
    "weibull": "#db7093",
    "aggressive_weibull": "#9f0048",
    "spoofing": "#00a67a",
    "sneaky": "#e69500",
    "lagging_wheel": "#8c564b",
    "stopped": "#17becf",
}


def plot_run(run: RunRecord, ax: Axes | None = None) -> Axes:
    """Draw a run: polygon, Voronoi cells of the final broadcast positions, each robot's
    broadcast trajectory (true trajectory dashed where it differs), start (dot), end (circle)
    and each antagonist's ROI (star).

    Args:
        run: one simulated run.
        ax: axes to draw on; a new figure if None.

    Returns:
        The axes.
    """
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(7, 6), layout="constrained")
    polygon = run.scenario.polygon
    outline = np.vstack([polygon.vertices, polygon.vertices[:1]])
    ax.plot(*outline.T, color="black", linewidth=1.5)
    final = run.broadcast_positions[-1]
    cells = voronoi_cells(final[None], polygon.vertices)
    for robot in range(len(final)):
        cell = cells.polygon(0, robot)
        if len(cell):
            ax.fill(*cell.T, facecolor="none", edgecolor="#bbbbbb", linewidth=0.8)
    for robot, behaviour in enumerate(run.behaviours):
        colour = BEHAVIOUR_COLOURS.get(str(behaviour), "#333333")
        broadcast, true = run.broadcast_positions[:, robot], run.true_positions[:, robot]
        label = str(behaviour).replace("_", " ")
        ax.plot(*broadcast.T, color=colour, linewidth=1.2, marker=".", markersize=3, label=label)
        if not np.array_equal(broadcast, true):
            ax.plot(*true.T, color=colour, linewidth=1.0, linestyle="--", label=f"{label} (true)")
        ax.plot(*broadcast[-1], marker="o", markersize=9, markerfacecolor="none", color=colour)
        roi = run.scenario.rois[robot]
        if np.all(np.isfinite(roi)):
            ax.plot(
                *roi,
                marker="*",
                markersize=14,
                color=colour,
                linestyle="none",
                label=f"{label} ROI",
            )
    handles, labels = ax.get_legend_handles_labels()
    unique = dict(zip(labels, handles, strict=True))
    ax.legend(unique.values(), unique.keys(), loc="best", fontsize=8)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{run.n_steps} steps, {'converged' if run.converged else 'step limit'}")
    return ax


def save_run_figure(run: RunRecord, path: str | Path) -> Path:
    """Draw a run with :func:`plot_run` and write it to ``path`` (PNG, PDF or SVG) atomically.

    Returns:
        The path written.
    """
    import matplotlib.pyplot as plt

    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    ax = plot_run(run)
    partial = target.with_name(f".{target.name}.partial")
    try:
        ax.figure.savefig(partial, dpi=130, format=target.suffix.lstrip(".") or "png")
        partial.replace(target)
    finally:
        plt.close(ax.figure)
        partial.unlink(missing_ok=True)
    return target
