"""``swarmguard animate``: one run of a dataset as a GIF or mp4, with a detector's view."""

from __future__ import annotations

from pathlib import Path

from swarmguard.data import read_dataset
from swarmguard.detection import score_run
from swarmguard.pretrained import load_named_detector
from swarmguard.viz.animation import save_run_animation

__all__ = ["animate_run"]


def animate_run(data: Path, run_id: int, out: Path, detector: str | None = None) -> Path:
    """Animate run ``run_id`` of the dataset ``data`` into ``out``; with ``detector`` (a shipped
    name or a file), each robot's p-value and the detector's flags step by step."""
    dataset = read_dataset(data)
    run = dataset.arrays(run_id)
    p_values = first_flag_step = None
    if detector is not None:
        viewer = load_named_detector(detector)
        scores = score_run(viewer.model, run.polygon, run.broadcast, run_id=run_id)
        decisions = viewer.decide(scores)
        p_values, first_flag_step = decisions.p_values, decisions.first_flag_step
    return save_run_animation(
        out,
        run.polygon,
        run.broadcast,
        run.behaviours,
        run.rois,
        p_values=p_values,
        first_flag_step=first_flag_step,
        title=f"{dataset.path.name}, run {run_id}" + (f", {detector}" if detector else ""),
    )
