"""Animations of a run, step by step: cells, trajectories, ROIs, p-values, flags, exclusions.

A GIF needs nothing beyond matplotlib (its Pillow writer); an mp4 needs ffmpeg on the PATH.
"""

from __future__ import annotations

import os
import uuid
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarmguard.errors import InputError
from swarmguard.geometry import ConvexPolygon, voronoi_cells
from swarmguard.viz.scenario import BEHAVIOUR_COLOURS, EXCLUDED_COLOUR, FLAGGED_COLOUR

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.lines import Line2D

__all__ = ["ANIMATION_FORMATS", "optional_array", "save_run_animation"]

#: The file suffixes :func:`save_run_animation` writes.
ANIMATION_FORMATS = (".gif", ".mp4")
#: The map's width and the strip's height on the page, inches (the map's height follows the
#: polygon's shape).
_MAP_WIDTH_IN = 6.1
_STRIP_HEIGHT_IN = 1.7


def save_run_animation(
    path: str | os.PathLike[str],
    polygon: ArrayLike,
    broadcast: ArrayLike,
    behaviours: ArrayLike,
    rois: ArrayLike,
    *,
    true: ArrayLike | None = None,
    p_values: ArrayLike | None = None,
    first_flag_step: ArrayLike | None = None,
    excluded: ArrayLike | None = None,
    flag_level: float | None = None,
    title: str = "",
    fps: float = 2.0,
) -> Path:
    """Animate a run, one frame per step boundary, into a GIF or an mp4, atomically.

    Each frame t shows the polygon, the Voronoi cells at t of the robots taking part, each
    robot's broadcast trajectory so far in its behaviour's colour (its true one dashed, where it
    differs: a spoofer's), each antagonist's ROI (star), and each robot as a dot, a square with
    a red edge once it is flagged, or a dark cross once it is excluded; a legend says which is
    which. Given p-values, a strip under the map draws each robot's p-value so far (log scale),
    with the flag level as a red dashed line.

    Args:
        path: the file, ``.gif`` or ``.mp4``.
        polygon: (V, 2) float64, metres. broadcast: (T + 1, N, 2) float64, metres.
        behaviours: (N,) str. rois: (N, 2) float64, metres, NaN for none.
        true: (T + 1, N, 2) float64, metres, the true positions, or None.
        p_values: (N, T) float64, each action's calibrated p-value (NaN: undecided), or None.
        first_flag_step: (N,) int, the action after which each robot was first flagged (-1:
            never), or None.
        excluded: (T + 1, N) bool, robots left out of the tessellation at each boundary, or
            None.
        flag_level: the p-value a robot is flagged at (drawn in the strip), or None.
        title: drawn above every frame. fps: frames per second.

    Returns:
        The file written.

    Raises:
        InputError: another suffix, arrays whose shapes disagree, or an mp4 without ffmpeg.
    """
    import matplotlib.pyplot as plt
    from matplotlib.animation import FFMpegWriter, PillowWriter

    target = Path(path)
    if target.suffix not in ANIMATION_FORMATS:
        raise InputError(f"out: expected a {' or '.join(ANIMATION_FORMATS)} file, got {target}")
    if target.suffix == ".mp4" and not FFMpegWriter.isAvailable():
        raise InputError("out: an mp4 needs ffmpeg on the PATH; install it or write a .gif")
    vertices = ConvexPolygon(polygon).vertices  # counter-clockwise, as the cells need
    positions = np.asarray(broadcast, dtype=np.float64)
    names, targets = np.asarray(behaviours).astype(str), np.asarray(rois, dtype=np.float64)
    if positions.ndim != 3 or positions.shape[2] != 2:
        raise InputError(f"broadcast: expected (T + 1, N, 2) metres, got {positions.shape}")
    frames, n_robots = positions.shape[:2]
    actual = optional_array(true, positions.shape, np.nan, np.float64, "true")
    p = optional_array(p_values, (n_robots, frames - 1), np.nan, np.float64, "p_values")
    first = optional_array(first_flag_step, (n_robots,), -1, np.int64, "first_flag_step")
    left_out = optional_array(excluded, (frames, n_robots), False, bool, "excluded")
    if names.shape != (n_robots,) or targets.shape != (n_robots, 2):
        raise InputError(
            f"behaviours {names.shape} and rois {targets.shape}: expected ({n_robots},) and "
            f"({n_robots}, 2)"
        )
    colours = [BEHAVIOUR_COLOURS.get(name, "#333333") for name in names]
    lying = np.any(np.linalg.norm(actual - positions, axis=-1) > 1e-6, axis=0)  # NaN: False
    strip = bool(np.isfinite(p).any())
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    margin = 0.05 * float(np.max(high - low))
    extent = high - low + 2 * margin
    map_height_in = _MAP_WIDTH_IN * float(np.clip(extent[1] / extent[0], 0.45, 1.3))
    heights = [map_height_in, _STRIP_HEIGHT_IN] if strip else [map_height_in]
    fig = plt.figure(figsize=(_MAP_WIDTH_IN / 0.64, sum(heights) + 1.1 + 0.5 * strip))
    grid = fig.add_gridspec(len(heights), 1, height_ratios=heights)
    ax = fig.add_subplot(grid[0])
    strip_ax = fig.add_subplot(grid[1]) if strip else None
    fig.subplots_adjust(left=0.08, right=0.72, bottom=0.09, top=0.94, hspace=0.3)  # fixed
    fig.legend(
        handles=_legend_handles(names, colours, lying, flag_level if strip else None),
        loc="center left",
        bbox_to_anchor=(0.73, 0.55),
        frameon=False,
        fontsize=9,
    )
    map_view = _MapArtists(ax, vertices, colours, targets, lying, (low - margin, high + margin))
    strip_view = None
    if strip_ax is not None:
        strip_view = _StripArtists(strip_ax, colours, names, frames - 1, p, flag_level)

    cells = voronoi_cells(positions, vertices, ~left_out)  # every frame's, at once

    def draw(t: int) -> None:
        outlines = [cells.polygon(t, robot) for robot in np.flatnonzero(~left_out[t])]
        states = [_state(first[robot], left_out[t, robot], t) for robot in range(n_robots)]
        map_view.update(t, positions, actual, outlines, states, left_out[t])
        map_view.title.set_text(f"{title} step {t}".strip())
        if strip_view is not None:
            strip_view.update(t, p)

    writer = FFMpegWriter(fps=fps) if target.suffix == ".mp4" else PillowWriter(fps=fps)
    target.parent.mkdir(parents=True, exist_ok=True)
    temporary = target.with_name(f".{target.stem}.{uuid.uuid4().hex}.tmp{target.suffix}")
    try:
        with writer.saving(fig, str(temporary), dpi=90):
            for t in range(frames):  # each frame drawn once, as it is grabbed
                draw(t)
                writer.grab_frame()
        os.replace(temporary, target)
    finally:
        plt.close(fig)
        temporary.unlink(missing_ok=True)
    return target


#: How a robot is drawn in each state: marker, size, face, edge colour, edge width.
_STATES = {
    "taking part": ("o", 8, None, "black", 0.6),
    "flagged": ("s", 12, None, FLAGGED_COLOUR, 2.6),
    "excluded": ("X", 12, EXCLUDED_COLOUR, "white", 0.8),
}


def _state(first_flag: int, left_out: bool, t: int) -> str:
    """A robot's state at boundary t: excluded, flagged (after an action already taken), or
    taking part."""
    if left_out:
        return "excluded"
    return "flagged" if 0 <= first_flag < t else "taking part"


class _MapArtists:
    """The map's artists, made once and moved each frame (redrawing axes is what costs)."""

    def __init__(
        self,
        ax: Axes,
        vertices: NDArray[np.float64],
        colours: list[str],
        targets: NDArray[np.float64],
        lying: NDArray[np.bool_],
        bounds: tuple[NDArray[np.float64], NDArray[np.float64]],
    ) -> None:
        from matplotlib.collections import LineCollection

        (low, high), self.colours = bounds, colours
        ax.set_xlim(low[0], high[0])
        ax.set_ylim(low[1], high[1])
        ax.set_aspect("equal")
        outline = np.vstack([vertices, vertices[:1]])
        ax.plot(*outline.T, color="black", linewidth=1.5)
        self.cells = LineCollection([], colors="#bbbbbb", linewidths=0.8)
        ax.add_collection(self.cells)
        self.trails = [ax.plot([], [], color=colour, linewidth=1.0)[0] for colour in colours]
        self.true_trails = {
            robot: ax.plot([], [], color=colours[robot], linewidth=1.0, linestyle="--")[0]
            for robot in np.flatnonzero(lying)
        }
        self.true_dots = {
            robot: ax.plot([], [], marker="o", markersize=4, color=colours[robot])[0]
            for robot in np.flatnonzero(lying)
        }
        for robot in np.flatnonzero(np.all(np.isfinite(targets), axis=1)):
            ax.plot(
                *targets[robot],
                marker="*",
                markersize=15,
                color=colours[robot],
                markeredgecolor="black",
                markeredgewidth=0.6,
                linestyle="none",
            )
        self.robots = [ax.plot([], [], linestyle="none", zorder=5)[0] for _ in range(len(colours))]
        self.title = ax.set_title("", fontsize=10)

    def update(
        self,
        t: int,
        positions: NDArray[np.float64],
        actual: NDArray[np.float64],
        outlines: list[NDArray[np.float64]],
        states: list[str],
        left_out: NDArray[np.bool_],
    ) -> None:
        self.cells.set_segments([np.vstack([cell, cell[:1]]) for cell in outlines if len(cell)])
        for robot, (trail, marker) in enumerate(zip(self.trails, self.robots, strict=True)):
            trail.set_data(*positions[: t + 1, robot].T)
            trail.set_alpha(0.45 if left_out[robot] else 1.0)
            shape, size, face, edge, width = _STATES[states[robot]]
            marker.set_data([positions[t, robot, 0]], [positions[t, robot, 1]])
            marker.set(
                marker=shape,
                markersize=size,
                markeredgecolor=edge,
                markeredgewidth=width,
                markerfacecolor=face or self.colours[robot],
            )
        for robot, trail in self.true_trails.items():
            trail.set_data(*actual[: t + 1, robot].T)
            self.true_dots[robot].set_data([actual[t, robot, 0]], [actual[t, robot, 1]])


class _StripArtists:
    """The strip of p-values under the map: each robot's p-value after each action so far (0
    drawn at the floor), the flag level, and the current step."""

    def __init__(
        self,
        ax: Axes,
        colours: list[str],
        names: NDArray[np.str_],
        steps: int,
        p: NDArray[np.float64],
        flag_level: float | None,
    ) -> None:
        from matplotlib.ticker import NullLocator

        self.floor = _strip_floor(p, flag_level)
        ax.set_yscale("log")
        ax.yaxis.set_minor_locator(NullLocator())
        ax.set_xlim(0, max(steps, 1))
        ax.set_ylim(self.floor, 1.5)
        self.lines = []
        for robot, colour in enumerate(colours):
            antagonist = names[robot] != "normal"
            line = ax.plot(
                [],
                [],
                color=colour,
                linewidth=2.0 if antagonist else 0.9,
                alpha=1.0 if antagonist else 0.7,
                zorder=3 if antagonist else 2,
            )
            self.lines.append(line[0])
        if flag_level is not None:
            ax.axhline(flag_level, color=FLAGGED_COLOUR, linestyle="--", linewidth=1.2)
        self.cursor = ax.axvline(0, color="#888888", linewidth=0.8)
        ax.set_xlabel("step", fontsize=9)
        ax.set_ylabel("p-value", fontsize=9)
        ax.tick_params(labelsize=8)

    def update(self, t: int, p: NDArray[np.float64]) -> None:
        after = np.arange(1, t + 1)
        for robot, line in enumerate(self.lines):
            line.set_data(after, np.maximum(p[robot, :t], self.floor))
        self.cursor.set_xdata([t, t])


def _legend_handles(
    names: NDArray[np.str_], colours: list[str], lying: NDArray[np.bool_], flag_level: float | None
) -> list[Line2D]:
    """One entry per behaviour present, then the states, the ROI, true paths and the flag
    level."""
    from matplotlib.lines import Line2D

    handles = [
        Line2D(
            [],
            [],
            color=colour,
            marker="o",
            markeredgecolor="black",
            markeredgewidth=0.6,
            linewidth=1.5,
            label=name.replace("_", " "),
        )
        for name, colour in dict(zip(names.tolist(), colours, strict=True)).items()
    ]
    for state, label in (("flagged", "flagged"), ("excluded", "excluded (left out)")):
        marker, size, face, edge, width = _STATES[state]
        handles.append(
            Line2D(
                [],
                [],
                marker=marker,
                markersize=size * 0.8,
                linestyle="none",
                markerfacecolor=face or "white",
                markeredgecolor=edge,
                markeredgewidth=width,
                label=label,
            )
        )
    handles.append(
        Line2D(
            [],
            [],
            marker="*",
            markersize=12,
            color="#999999",
            linestyle="none",
            markeredgecolor="black",
            markeredgewidth=0.6,
            label="ROI",
        )
    )
    if lying.any():
        handles.append(Line2D([], [], color="#555555", linestyle="--", label="true path"))
    if flag_level is not None:
        handles.append(Line2D([], [], color=FLAGGED_COLOUR, linestyle="--", label="flag level"))
    return handles


def _strip_floor(p: NDArray[np.float64], flag_level: float | None) -> float:
    """The strip's lowest p-value: a decade below the lowest non-zero one and the flag level."""
    decided = p[np.isfinite(p) & (p > 0)]
    lowest = min([*decided.tolist(), *([flag_level] if flag_level else []), 1.0])
    return 10.0 ** np.floor(np.log10(lowest) - 1.0)


def optional_array(
    values: ArrayLike | None, shape: tuple[int, ...], fill: object, dtype: type, name: str
) -> NDArray:
    """``values`` as an array of ``shape`` and ``dtype``, or that shape filled with ``fill``
    where None.

    Raises:
        InputError: another shape; the message names ``name``.

    Example:
        >>> optional_array(None, (2,), -1, np.int64, "first_flag_step").tolist()
        [-1, -1]
    """
    if values is None:
        return np.full(shape, fill, dtype=dtype)
    array = np.asarray(values, dtype=dtype)
    if array.shape != shape:
        raise InputError(f"{name}: expected shape {shape}, got {array.shape}")
    return array
