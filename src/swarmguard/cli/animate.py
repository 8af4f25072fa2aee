"""``swarmguard animate``: one run of a dataset as a GIF or mp4, or as a Rerun recording, with a
detector's view."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from swarmguard.data import Dataset, RunArrays, read_dataset
from swarmguard.detection import OnlineDetector, expected_actions, score_run
from swarmguard.pretrained import load_named_detector
from swarmguard.viz.animation import save_run_animation

__all__ = ["EXPECTED_ACTION_SAMPLES", "animate_run", "record_run"]

#: Actions drawn from the model per robot and step; their mean is the action it expects.
EXPECTED_ACTION_SAMPLES = 16


def animate_run(data: Path, run_id: int, out: Path, detector: str | None = None) -> Path:
    """Animate run ``run_id`` of the dataset ``data`` into ``out``; with ``detector`` (a shipped
    name or a file), each robot's p-value and the detector's flags step by step."""
    dataset = read_dataset(data)
    run = dataset.arrays(run_id)
    p_values = first_flag_step = flag_level = None
    if detector is not None:
        viewer = load_named_detector(detector)
        scores = score_run(viewer.model, run.polygon, run.broadcast, run_id=run_id)
        decisions = viewer.decide(scores)
        p_values, first_flag_step = decisions.p_values, decisions.first_flag_step
        flag_level = viewer.calibration.flag_level(len(run.behaviours))
    return save_run_animation(
        out,
        run.polygon,
        run.broadcast,
        run.behaviours,
        run.rois,
        true=run.true,
        p_values=p_values,
        first_flag_step=first_flag_step,
        flag_level=flag_level,
        title=f"{dataset.path.name}, run {run_id}" + (f", {detector}" if detector else ""),
    )


def record_run(data: Path, run_id: int, out: Path, detector: str | None = None) -> Path:
    """Record run ``run_id`` of the dataset ``data`` into the Rerun recording ``out`` (.rrd):
    the map step by step and, with ``detector``, each robot's log p, statistic and p-value as
    the online detector gives them, its flags, and the action its model expects.

    A robot missing from a boundary (a watched run's lost broadcast) is left out of it there.
    """
    from swarmguard.viz.rerun_view import SwarmRecording

    dataset = read_dataset(data)
    run = dataset.arrays(run_id)
    ids = _robot_ids(dataset, run_id, run)
    judge = None if detector is None else load_named_detector(detector)
    flag_level = None if judge is None else judge.calibration.flag_level(len(ids))
    known = run.labels >= 0
    behaviours = {int(r): str(b) for r, b, k in zip(ids, run.behaviours, known, strict=True) if k}
    antagonists = known & (run.labels > 0)
    with SwarmRecording(
        run.polygon,
        path=out,
        behaviours=behaviours,
        rois={int(r): roi for r, roi, a in zip(ids, run.rois, antagonists, strict=True) if a},
        flag_level=flag_level,
        name=f"{dataset.path.name} run {run_id}",
    ) as recording:
        online = None if judge is None else OnlineDetector(judge)
        true_known = not np.allclose(run.true, run.broadcast, equal_nan=True)
        for step in range(len(run.broadcast)):
            here = np.all(np.isfinite(run.broadcast[step]), axis=1)
            if not here.any():
                continue
            positions = run.broadcast[step, here]
            decided = {}
            if online is not None:
                update = online.update(step, ids[here], positions, run.polygon)
                decided = {
                    "flagged": update.flagged,
                    "log_likelihood": update.log_likelihood,
                    "statistic": update.statistic,
                    "p_values": update.p_values,
                    "expected_actions": expected_actions(
                        online.detector.model,
                        run.polygon,
                        positions,
                        EXPECTED_ACTION_SAMPLES,
                        step,
                    ),
                }
            recording.log_boundary(
                step,
                ids[here],
                positions,
                time_s=float(run.time_s[step]) if np.isfinite(run.time_s[step]) else None,
                true=run.true[step, here] if true_known else None,
                **decided,
            )
    return out


def _robot_ids(dataset: Dataset, run_id: int, run: RunArrays) -> np.ndarray:
    """(N,) int64: each robot's id on the bus where the dataset knows it, else its index."""
    robots = dataset.robots
    if robots is None or "hardware_id" not in robots:
        return np.arange(len(run.behaviours))
    hardware = robots.loc[robots["run_id"] == run_id, "hardware_id"].to_numpy(np.int64)
    if len(hardware) != len(run.behaviours) or np.any(hardware < 0):
        return np.arange(len(run.behaviours))
    return hardware
