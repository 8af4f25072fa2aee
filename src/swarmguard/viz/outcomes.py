"""Scenario plots for a report: runs where the detector caught, and missed, the antagonist."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from swarmguard.data import Dataset
from swarmguard.detection import sample_actions
from swarmguard.evaluation import Judgement
from swarmguard.viz.scenario import plot_trajectories, save_axes

__all__ = ["save_scenario_figures"]

#: Actions drawn from the model per robot for the arrows of a scenario plot.
_SAMPLED_ACTIONS = 20


def save_scenario_figures(
    judgement: Judgement,
    name: str,
    dataset: Dataset,
    out_dir: Path,
    per_outcome: int = 1,
) -> list[Path]:
    """Plot the first ``per_outcome`` runs of ``dataset`` whose antagonist was flagged and the
    first whose antagonist was missed (or, for normal data, runs with and without a false
    alarm): polygon, cells, trajectories, actions the model expects at the last step, flagged
    robots as squares. Files: ``out_dir/<name>-run<id>-<caught|missed|alarm|quiet>.png``.

    Args:
        judgement: the detector's judgement of test datasets, ``dataset`` among them.
        name: the name ``judgement`` gave ``dataset``.
        out_dir: folder for the figures (created).

    Returns:
        The paths written.
    """
    scores, decisions = judgement.scores, judgement.decisions
    mine = scores.dataset == name
    run_ids = scores.run_id[mine]
    verdict = decisions.verdict[mine]
    antagonist = judgement.truth.is_antagonist[mine]
    chosen: list[tuple[int, str]] = []
    if antagonist.any():
        for outcome, wanted in (("caught", True), ("missed", False)):
            hits = np.unique(run_ids[antagonist & (verdict == wanted)])[:per_outcome]
            chosen += [(int(run), outcome) for run in hits]
    else:
        alarms = np.unique(run_ids[verdict])
        quiet = np.setdiff1d(np.unique(run_ids), alarms)
        chosen += [(int(run), "alarm") for run in alarms[:per_outcome]]
        chosen += [(int(run), "quiet") for run in quiet[:per_outcome]]
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for run_id, outcome in chosen:
        run = dataset.arrays(run_id)
        rows = mine & (scores.run_id == run_id)
        flagged = decisions.verdict[rows][np.argsort(scores.robot[rows])]
        sampled = None
        if len(run.broadcast) > 1:
            sampled = sample_actions(
                judgement.detector.model,
                run.polygon,
                run.broadcast[-2],
                _SAMPLED_ACTIONS,
                seed=run_id,
            )
        ax = plot_trajectories(
            run.polygon,
            run.broadcast,
            run.true,
            run.behaviours,
            run.rois,
            flagged=flagged,
            sampled_actions=sampled,
            title=f"{name}, run {run_id}: {outcome}",
        )
        paths.append(save_axes(ax, out_dir / f"{name}-run{run_id}-{outcome}.png"))
    return paths
