"""Pictures of runs: one run with its cells and trajectories, and a replay beside its original."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from swarmguard.atomic import write_atomic
from swarmguard.geometry import ConvexPolygon, voronoi_cells
from swarmguard.simulation import RunRecord

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["plot_run", "save_replay_figure", "save_run_figure"]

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
    return _save(plot_run(run).figure, path)


def save_replay_figure(
    polygon: ConvexPolygon,
    published: NDArray[np.float64],
    replayed: NDArray[np.float64],
    path: str | Path,
    title: str = "",
) -> Path:
    """Draw published (solid) and replayed (dashed) broadcast trajectories of one run and write
    the figure to ``path`` atomically.

    Args:
        polygon: the run's area.
        published: (T + 1, N, 2) float64, metres.
        replayed: (T' + 1, N, 2) float64, metres.
        path: PNG, PDF or SVG file.
        title: the figure's title.

    Returns:
        The path written.
    """
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 6), layout="constrained")
    outline = np.vstack([polygon.vertices, polygon.vertices[:1]])
    ax.plot(*outline.T, color="black", linewidth=1.5)
    for robot in range(published.shape[1]):
        line = ax.plot(
            *published[:, robot].T, linewidth=1.4, label="published" if robot == 0 else None
        )
        ax.plot(
            *replayed[:, robot].T,
            linestyle="--",
            linewidth=1.0,
            color=line[0].get_color(),
            label="replayed" if robot == 0 else None,
        )
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title)
    return _save(fig, path)


def _save(fig: Figure, path: str | Path) -> Path:
    import matplotlib.pyplot as plt

    kind = Path(path).suffix.lstrip(".") or "png"
    try:
        return write_atomic(path, lambda handle: fig.savefig(handle, dpi=130, format=kind))
    finally:
        plt.close(fig)
