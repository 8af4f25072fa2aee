"""Animations of a run, step by step: cells, trajectories, ROIs, p-values, flags, exclusions.

A GIF needs nothing beyond matplotlib (its Pillow writer); an mp4 needs ffmpeg on the PATH.
"""

from __future__ import annotations

import os
import uuid
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarmguard.errors import InputError
from swarmguard.geometry import voronoi_cells
from swarmguard.viz.scenario import BEHAVIOUR_COLOURS

__all__ = ["ANIMATION_FORMATS", "save_run_animation"]

#: The file suffixes :func:`save_run_animation` writes.
ANIMATION_FORMATS = (".gif", ".mp4")


def save_run_animation(
    path: str | os.PathLike[str],
    polygon: ArrayLike,
    broadcast: ArrayLike,
    behaviours: ArrayLike,
    rois: ArrayLike,
    *,
    p_values: ArrayLike | None = None,
    first_flag_step: ArrayLike | None = None,
    excluded: ArrayLike | None = None,
    title: str = "",
    fps: float = 2.0,
) -> Path:
    """Animate a run, one frame per step boundary, into a GIF or an mp4, atomically.

    Each frame t shows the polygon, the Voronoi cells of the broadcast positions at t (of the
    robots not excluded), each robot's broadcast trajectory so far, each antagonist's ROI
    (star), and, given a detector's view, each robot's p-value after its last action and a
    square once it is flagged; an excluded robot is drawn hollow and grey.

    Args:
        path: the file, ``.gif`` or ``.mp4``.
        polygon: (V, 2) float64, metres. broadcast: (T + 1, N, 2) float64, metres.
        behaviours: (N,) str. rois: (N, 2) float64, metres, NaN for none.
        p_values: (N, T) float64, each action's calibrated p-value (NaN: undecided), or None.
        first_flag_step: (N,) int, the action after which each robot was first flagged (-1:
            never), or None.
        excluded: (T + 1, N) bool, robots left out of the tessellation at each boundary, or
            None.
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
    vertices = np.asarray(polygon, dtype=np.float64)
    positions = np.asarray(broadcast, dtype=np.float64)
    names, targets = np.asarray(behaviours).astype(str), np.asarray(rois, dtype=np.float64)
    if positions.ndim != 3 or positions.shape[2] != 2:
        raise InputError(f"broadcast: expected (T + 1, N, 2) metres, got {positions.shape}")
    frames, n_robots = positions.shape[:2]
    p = _optional(p_values, (n_robots, frames - 1), np.nan, np.float64, "p_values")
    first = _optional(first_flag_step, (n_robots,), -1, np.int64, "first_flag_step")
    left_out = _optional(excluded, (frames, n_robots), False, bool, "excluded")
    if names.shape != (n_robots,) or targets.shape != (n_robots, 2):
        raise InputError(
            f"behaviours {names.shape} and rois {targets.shape}: expected ({n_robots},) and "
            f"({n_robots}, 2)"
        )
    colours = [BEHAVIOUR_COLOURS.get(name, "#333333") for name in names]
    fig, ax = plt.subplots(figsize=(7, 6))
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.06, top=0.94)  # fixed: no layout solver
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    margin = 0.05 * float(np.max(high - low))

    def draw(t: int) -> None:
        ax.clear()
        ax.set_xlim(low[0] - margin, high[0] + margin)
        ax.set_ylim(low[1] - margin, high[1] + margin)
        ax.set_aspect("equal")
        outline = np.vstack([vertices, vertices[:1]])
        ax.plot(*outline.T, color="black", linewidth=1.5)
        cells = voronoi_cells(positions[t][None], vertices, ~left_out[t][None])
        for robot in range(n_robots):
            cell = cells.polygon(0, robot)
            if len(cell):
                ax.fill(*cell.T, facecolor="none", edgecolor="#bbbbbb", linewidth=0.8)
        for robot in range(n_robots):
            colour = "#999999" if left_out[t, robot] else colours[robot]
            ax.plot(*positions[: t + 1, robot].T, color=colour, linewidth=1.0)
            flagged = 0 <= first[robot] < t  # flagged after an action already taken
            marker = "s" if flagged else "o"
            face = "none" if left_out[t, robot] else colour
            ax.plot(*positions[t, robot], marker=marker, markersize=10 if flagged else 7,
                    markerfacecolor=face, color=colour, linestyle="none")  # fmt: skip
            if np.all(np.isfinite(targets[robot])):
                ax.plot(*targets[robot], marker="*", markersize=13, color=colour)
            if t > 0 and np.isfinite(p[robot, t - 1]):
                ax.annotate(f"p={p[robot, t - 1]:.2f}", positions[t, robot], fontsize=7,
                            xytext=(4, 4), textcoords="offset points")  # fmt: skip
        ax.set_title(f"{title} step {t}".strip())

    writer = FFMpegWriter(fps=fps) if target.suffix == ".mp4" else PillowWriter(fps=fps)
    target.parent.mkdir(parents=True, exist_ok=True)
    temporary = target.with_name(f".{target.stem}.{uuid.uuid4().hex}.tmp{target.suffix}")
    try:
        with writer.saving(fig, str(temporary), dpi=100):
            for t in range(frames):  # each frame drawn once, as it is grabbed
                draw(t)
                writer.grab_frame()
        os.replace(temporary, target)
    finally:
        plt.close(fig)
        temporary.unlink(missing_ok=True)
    return target


def _optional(
    values: ArrayLike | None, shape: tuple[int, ...], fill: object, dtype: type, name: str
) -> NDArray:
    if values is None:
        return np.full(shape, fill, dtype=dtype)
    array = np.asarray(values, dtype=dtype)
    if array.shape != shape:
        raise InputError(f"{name}: expected shape {shape}, got {array.shape}")
    return array
