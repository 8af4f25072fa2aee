"""One evaluation pipeline: score → decide → join the truth → outcomes → metrics.

Every place that measures detectors (``swarmguard evaluate``, the paper's and the lab's
experiments) goes through :func:`judge` or :func:`evaluate`, so a rate means the same wherever it
is reported. Detectors that share one model object are scored once per dataset.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import pandas as pd

from swarmguard.data import Dataset, RobotTruth, robot_truth
from swarmguard.detection import (
    Decisions,
    Detector,
    RobotScores,
    concatenate_scores,
    score_dataset,
)
from swarmguard.detection.envelope import OutsideEnvelopeWarning
from swarmguard.errors import InputError
from swarmguard.evaluation.metrics import Metrics, RobotOutcomes, summarise
from swarmguard.evaluation.outcomes import robot_outcomes
from swarmguard.models import MotionModel

__all__ = ["Judgement", "Scorer", "evaluate", "judge"]

#: ``scorer(model, name, dataset)``: the model's scores of the dataset's robots, recorded as
#: dataset ``name`` (e.g. read from a cache, or of some runs only).
Scorer = Callable[[MotionModel, str, Dataset], RobotScores]


@dataclass(frozen=True, eq=False)
class Judgement:
    """One detector's view of the test datasets and what it got right.

    Attributes:
        detector: the detector. scores: its scores of every test robot, datasets one after
            another. decisions: its decisions on them. truth: who those robots are.
        outcomes: the decisions joined with the truth.
    """

    detector: Detector
    scores: RobotScores
    decisions: Decisions
    truth: RobotTruth
    outcomes: RobotOutcomes

    def metrics(self, seed: int = 0) -> Metrics:
        """The outcomes' rates against the detector's calibrated FPR, bootstrap seeded."""
        return summarise(self.outcomes, target_fpr=self.detector.calibration.fpr, seed=seed)


def judge(
    detectors: Mapping[str, Detector],
    datasets: Mapping[str, Dataset],
    *,
    runs: Sequence[int] | None = None,
    scorer: Scorer | None = None,
) -> dict[str, Judgement]:
    """Every detector's decisions on every test dataset, joined with the datasets' truth.

    Args:
        detectors: by the name reports give them.
        datasets: the test datasets by the name the scores record.
        runs: score only these run ids of every dataset (default: all; ignored with ``scorer``).
        scorer: how to score (default: :func:`~swarmguard.detection.score_dataset`).

    Warns:
        OutsideEnvelopeWarning: once per detector and dataset whose judged runs leave the
            swarm sizes, run lengths or areas the detector was calibrated on.

    Raises:
        InputError: no detector or no dataset.
    """
    if not detectors or not datasets:
        raise InputError("evaluate: give at least one detector and one test dataset")

    def default(model: MotionModel, name: str, dataset: Dataset) -> RobotScores:
        return score_dataset(model, dataset, runs=runs, name=name)

    score = scorer or default
    cache: dict[int, tuple[RobotScores, RobotTruth, dict[str, pd.DataFrame]]] = {}
    judgements = {}
    for label, detector in detectors.items():
        key = id(detector.model)
        if key not in cache:
            parts = {n: (score(detector.model, n, d), d) for n, d in datasets.items()}
            cache[key] = (
                concatenate_scores([scores for scores, _ in parts.values()]),
                RobotTruth.concatenate(
                    [robot_truth(d, s.run_id, s.robot) for s, d in parts.values()]
                ),
                {n: d.runs[d.runs.run_id.isin(s.run_id)] for n, (s, d) in parts.items()},
            )
        scores, truth, judged_runs = cache[key]
        for name, table in judged_runs.items():
            said = detector.runs_outside_envelope(table)
            if said is not None:
                warnings.warn(
                    f"detector {label!r} on {name}: {said}; its false-positive rate is not "
                    "promised there",
                    OutsideEnvelopeWarning,
                    stacklevel=2,
                )
        decisions = detector.decide(scores)
        outcomes = robot_outcomes(scores, decisions, truth)
        judgements[label] = Judgement(detector, scores, decisions, truth, outcomes)
    return judgements


def evaluate(
    detectors: Mapping[str, Detector],
    datasets: Mapping[str, Dataset],
    *,
    runs: Sequence[int] | None = None,
    scorer: Scorer | None = None,
    seed: int = 0,
) -> dict[str, Metrics]:
    """Every detector's metrics on the test datasets (see :func:`judge`; ``seed`` seeds the
    bootstrap intervals)."""
    judged = judge(detectors, datasets, runs=runs, scorer=scorer)
    return {label: judgement.metrics(seed) for label, judgement in judged.items()}
