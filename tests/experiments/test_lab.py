"""The lab experiment's nested choice: a chosen detector calibrated on simulation gets its
threshold again from the own runs' real normal robots, its model, criterion and references
kept; a chosen "lab" detector stands as it is; the choice among real-robot thresholds weighs
"lab" candidates alone."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from swarmguard.data import Dataset, read_dataset, robot_truth
from swarmguard.detection import calibrate_detector, score_dataset
from swarmguard.errors import InputError
from swarmguard.experiments.lab import (
    LAB_DETECTORS,
    NestedCandidate,
    choose_among_real_thresholds,
    choose_on_own_runs,
    threshold_from_own_robots,
)
from swarmguard.models import load_residual_model
from swarmguard.simulation import load_preset
from swarmguard.simulation.generate import DatasetJob, generate_dataset
from swarmguard.training import train_residual_model

ROWS = {row[0]: row for row in LAB_DETECTORS}


@pytest.fixture(scope="module")
def fold(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    """A residual model of a lab, a ``sim joint 5%`` candidate calibrated on its simulated
    normal runs, and noisier runs with Weibull antagonists standing for the real own runs."""
    root = tmp_path_factory.mktemp("nested")
    jobs = {
        "train": DatasetJob(30, load_preset("hera-lab"), seed=1),
        "tuning": DatasetJob(40, load_preset("hera-lab"), seed=2),
        "own": DatasetJob(40, load_preset("hera-lab-cautious"), antagonists=("weibull",), seed=3),
    }
    paths = {name: generate_dataset(root / name, job, workers=1) for name, job in jobs.items()}
    train_residual_model(paths["train"], root / "residual.pt", epochs=4)
    model, metadata = load_residual_model(root / "residual.pt")
    simulated = calibrate_detector(
        model, metadata, read_dataset(paths["tuning"]), criterion="joint", fpr=0.05
    )
    own = read_dataset(paths["own"])
    own_scores = score_dataset(model, own, name="lab")
    candidate = NestedCandidate(
        "sim joint 5%", ROWS["sim joint 5%"], simulated, own_scores, simulated.calibration.criterion
    )
    return {"candidate": candidate, "own": own}


def _unpacked(fold: dict[str, object]) -> tuple[NestedCandidate, Dataset]:
    """The fixture's candidate and own runs, typed."""
    candidate, own = fold["candidate"], fold["own"]
    assert isinstance(candidate, NestedCandidate) and isinstance(own, Dataset)
    return candidate, own


def _as_row(candidate: NestedCandidate, label: str) -> NestedCandidate:
    """The same detector, named as if calibrated as ``label`` of :data:`LAB_DETECTORS`."""
    return dataclasses.replace(candidate, label=label, row=ROWS[label])


def test_a_simulated_threshold_is_set_again_on_the_own_runs_real_normal_robots(
    fold: dict[str, object],
) -> None:
    candidate, own = _unpacked(fold)
    recalibrated = threshold_from_own_robots(candidate, own)
    simulated = candidate.detector.calibration
    assert recalibrated.model is candidate.detector.model
    assert recalibrated.calibration.criterion == simulated.criterion  # references kept
    assert recalibrated.calibration.threshold != simulated.threshold
    assert recalibrated.tuning["runs"] == len(own.runs)
    flagged = recalibrated.decide(candidate.own_scores).verdict
    kinds = robot_truth(own, candidate.own_scores.run_id, candidate.own_scores.robot).behaviour
    normal = np.asarray(kinds == "normal")
    assert normal.sum() > 100 and (~normal).sum() > 10
    assert flagged[normal].mean() <= 0.05  # the conformal threshold, on the robots that set it


def test_a_ninety_percent_sure_candidate_is_set_again_for_the_rate_on_average(
    fold: dict[str, object],
) -> None:
    candidate, own = _unpacked(fold)
    sure = _as_row(candidate, "sim joint 5% 90% sure")
    recalibrated = threshold_from_own_robots(sure, own)
    plain = threshold_from_own_robots(candidate, own)
    assert recalibrated.calibration.confidence is None
    assert recalibrated.calibration.threshold == plain.calibration.threshold


def test_a_candidate_calibrated_on_real_robots_stands_as_it_is(fold: dict[str, object]) -> None:
    candidate, own = _unpacked(fold)
    on_lab = _as_row(candidate, "lab joint 5%")
    assert threshold_from_own_robots(on_lab, own) is candidate.detector


def test_own_runs_without_a_normal_robot_are_refused_by_name(fold: dict[str, object]) -> None:
    candidate, own = _unpacked(fold)
    scores = candidate.own_scores
    kinds = robot_truth(own, scores.run_id, scores.robot).behaviour
    antagonists = dataclasses.replace(
        candidate, own_scores=scores.select(np.asarray(kinds != "normal"))
    )
    with pytest.raises(InputError, match="no normal robot"):
        threshold_from_own_robots(antagonists, own)


def test_the_choice_among_real_robot_thresholds_passes_over_an_in_sample_threshold(
    fold: dict[str, object],
) -> None:
    candidate, own = _unpacked(fold)
    on_own_robots = threshold_from_own_robots(candidate, own)
    # The same threshold, set on the very robots it is judged on, as a "sim" row looks on the
    # runs its labs were fitted to, and as a "lab" row judged on halves it was not set on.
    in_sample = dataclasses.replace(candidate, label="in sample", detector=on_own_robots)
    on_lab = dataclasses.replace(_as_row(in_sample, "lab joint 5%"), label="on real robots")
    own_runs = np.asarray(own.runs["run_id"], dtype=np.int64)
    overall, _ = choose_on_own_runs([in_sample, on_lab], own, own_runs, seed=0)
    assert overall is in_sample
    chosen, reason = choose_among_real_thresholds([in_sample, on_lab], own, own_runs, seed=0)
    assert chosen is on_lab
    assert reason.startswith("on its own runs: FPR")


def test_a_choice_among_real_robot_thresholds_without_one_is_refused(
    fold: dict[str, object],
) -> None:
    candidate, own = _unpacked(fold)
    own_runs = np.asarray(own.runs["run_id"], dtype=np.int64)
    with pytest.raises(InputError, match="threshold from real robots"):
        choose_among_real_thresholds([candidate], own, own_runs, seed=0)
