"""Pictures of runs: one run with its cells and trajectories, and a replay beside its original."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarmguard.atomic import write_atomic
from swarmguard.errors import InputError
from swarmguard.geometry import ConvexPolygon, voronoi_cells
from swarmguard.simulation import RunRecord

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "BEHAVIOUR_COLOURS",
    "EXCLUDED_COLOUR",
    "FLAGGED_COLOUR",
    "plot_run",
    "plot_trajectories",
    "save_axes",
    "save_replay_figure",
    "save_run_figure",
]

#: A flagged robot's mark and the flag level's line, in every picture.
FLAGGED_COLOUR = "#d62728"
#: An excluded robot's mark, in every picture.
EXCLUDED_COLOUR = "#404040"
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


def plot_run(
    run: RunRecord,
    ax: Axes | None = None,
    *,
    flagged: ArrayLike | None = None,
    sampled_actions: ArrayLike | None = None,
) -> Axes:
    """Draw a simulated run with :func:`plot_trajectories`.

    Example:
        >>> from swarmguard.simulation import Scenario, SimulationConfig, simulate
        >>> from swarmguard.behaviours import Normal, Spoofing
        >>> from swarmguard.geometry import ConvexPolygon
        >>> square = ConvexPolygon([[0, 0], [6, 0], [6, 6], [0, 6]])
        >>> scenario = Scenario.sample(square, [Normal()] * 3 + [Spoofing()], seed=1)
        >>> run = simulate([scenario], SimulationConfig(max_steps=3)).run(0)
        >>> ax = plot_run(run, flagged=[False, False, False, True])
    """
    return plot_trajectories(
        run.scenario.polygon.vertices,
        run.broadcast_positions,
        run.true_positions,
        run.behaviours,
        run.scenario.rois,
        ax,
        flagged=flagged,
        sampled_actions=sampled_actions,
        title=f"{run.n_steps} steps, {'converged' if run.converged else 'step limit'}",
    )


def plot_trajectories(
    polygon: ArrayLike,
    broadcast: ArrayLike,
    true: ArrayLike,
    behaviours: ArrayLike,
    rois: ArrayLike,
    ax: Axes | None = None,
    *,
    flagged: ArrayLike | None = None,
    sampled_actions: ArrayLike | None = None,
    title: str = "",
) -> Axes:
    """Draw a run: polygon, Voronoi cells of the final broadcast positions, each robot's
    broadcast trajectory (true trajectory dashed where it differs), start (dot), end (circle;
    a square for a flagged robot) and each antagonist's ROI (star).

    Args:
        polygon: (V, 2) float64, metres. broadcast, true: (T + 1, N, 2) float64, metres.
        behaviours: (N,) str. rois: (N, 2) float64, metres, NaN for none.
        ax: axes to draw on; a new figure if None.
        flagged: (N,) bool, robots a detector flagged (drawn as squares), or None.
        sampled_actions: (S, N, 2) float64, metres: actions sampled from a model of normal
            motion at the last step, drawn as faint arrows from each robot's last-but-one
            broadcast position; or None.
        title: the axes' title.

    Returns:
        The axes.

    Raises:
        InputError: arrays whose shapes do not agree.
    """
    import matplotlib.pyplot as plt

    vertices = np.asarray(polygon, dtype=np.float64)
    broadcast, true = np.asarray(broadcast, np.float64), np.asarray(true, np.float64)
    rois, names = np.asarray(rois, np.float64), np.asarray(behaviours).astype(str)
    n_robots = broadcast.shape[1] if broadcast.ndim == 3 else -1
    is_flagged = np.zeros(n_robots, bool) if flagged is None else np.asarray(flagged, bool)
    if (
        broadcast.ndim != 3
        or true.shape != broadcast.shape
        or names.shape != (n_robots,)
        or rois.shape != (n_robots, 2)
        or is_flagged.shape != (n_robots,)
    ):
        raise InputError(
            f"plot_trajectories: broadcast {broadcast.shape}, true {true.shape}, behaviours "
            f"{names.shape}, rois {rois.shape} and flagged {is_flagged.shape} must agree on "
            "(T + 1, N, 2), (N,), (N, 2)"
        )
    if ax is None:
        _, ax = plt.subplots(figsize=(7, 6), layout="constrained")
    outline = np.vstack([vertices, vertices[:1]])
    ax.plot(*outline.T, color="black", linewidth=1.5)
    final = broadcast[-1]
    cells = voronoi_cells(final[None], vertices)
    for robot in range(n_robots):
        cell = cells.polygon(0, robot)
        if len(cell):
            ax.fill(*cell.T, facecolor="none", edgecolor="#bbbbbb", linewidth=0.8)
    if sampled_actions is not None and len(broadcast) > 1:
        samples = np.asarray(sampled_actions, dtype=np.float64)
        if samples.ndim != 3 or samples.shape[1:] != (n_robots, 2):
            raise InputError(f"sampled_actions: expected (S, {n_robots}, 2), got {samples.shape}")
        origins = np.broadcast_to(broadcast[-2], samples.shape).reshape(-1, 2)
        ax.quiver(
            *origins.T,
            *samples.reshape(-1, 2).T,
            angles="xy",
            scale_units="xy",
            scale=1.0,
            color="#1f77b4",
            alpha=0.15,
            width=0.003,
        )
    for robot, behaviour in enumerate(names):
        colour = BEHAVIOUR_COLOURS.get(behaviour, "#333333")
        path, true_path = broadcast[:, robot], true[:, robot]
        label = behaviour.replace("_", " ")
        ax.plot(*path.T, color=colour, linewidth=1.2, marker=".", markersize=3, label=label)
        if not np.array_equal(path, true_path):
            ax.plot(
                *true_path.T, color=colour, linewidth=1.0, linestyle="--", label=f"{label} (true)"
            )
        end = (
            {"marker": "s", "markersize": 12, "label": "flagged"}
            if is_flagged[robot]
            else {
                "marker": "o",
                "markersize": 9,
            }
        )
        ax.plot(*path[-1], markerfacecolor="none", color=colour, linestyle="none", **end)
        if np.all(np.isfinite(rois[robot])):
            ax.plot(
                *rois[robot],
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
    ax.set_title(title)
    return ax


def save_run_figure(
    run: RunRecord,
    path: str | Path,
    *,
    flagged: ArrayLike | None = None,
    sampled_actions: ArrayLike | None = None,
) -> Path:
    """Draw a run with :func:`plot_run` and write it to ``path`` (PNG, PDF or SVG) atomically.

    Returns:
        The path written.
    """
    axes = plot_run(run, flagged=flagged, sampled_actions=sampled_actions)
    return save_figure(axes.figure, path)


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
    return save_figure(fig, path)


def save_axes(ax: Axes, path: str | Path) -> Path:
    """Write the figure of ``ax`` to ``path`` (PNG, PDF or SVG) atomically and close it."""
    return save_figure(ax.figure, path)


def save_figure(fig: Figure, path: str | Path) -> Path:
    """Write ``fig`` to ``path`` (PNG, PDF or SVG, by its suffix) atomically and close it."""
    import matplotlib.pyplot as plt

    kind = Path(path).suffix.lstrip(".") or "png"
    try:
        return write_atomic(path, lambda handle: fig.savefig(handle, dpi=130, format=kind))
    finally:
        plt.close(fig)
