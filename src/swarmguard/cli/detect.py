"""``swarmguard calibrate``, ``evaluate`` and ``experiment``: detectors from tuning runs,
measured, and the paper's whole experiment with a bar per stage."""

from __future__ import annotations

from pathlib import Path

from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from swarmguard.data import Dataset, read_dataset
from swarmguard.detection import (
    Detector,
    RobotScores,
    calibrate_detector,
    concatenate_scores,
    save_detector,
    score_dataset,
)
from swarmguard.errors import InputError
from swarmguard.evaluation import robot_outcomes, summarise, write_report
from swarmguard.evaluation.scenarios import save_scenario_figures
from swarmguard.experiments import run_paper_experiment
from swarmguard.models import MotionModel, load_model
from swarmguard.pretrained import SHIPPED_DETECTORS, load_named_detector

__all__ = [
    "calibrate_with_progress",
    "evaluate_with_progress",
    "run_experiment_with_progress",
    "score_with_progress",
]


def score_with_progress(model: MotionModel, dataset: Dataset, progress: Progress) -> RobotScores:
    """Score every robot of ``dataset``, advancing a bar by runs."""
    task = progress.add_task(f"scoring {dataset.path.name}", total=len(dataset.runs))
    return score_dataset(model, dataset, on_runs=lambda runs: progress.advance(task, runs))


def scoring_progress() -> Progress:
    """A bar of runs scored."""
    return Progress(
        TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn()
    )


def calibrate_with_progress(
    model_path: Path,
    data: Path,
    criterion: str,
    fpr: float,
    mode: str,
    out: Path,
    confidence: float | None = None,
) -> Detector:
    """Calibrate ``criterion`` for ``fpr`` on the normal robots of ``data``; write ``out``."""
    model, metadata = load_model(model_path)
    dataset = read_dataset(data)
    with scoring_progress() as progress:
        scores = score_with_progress(model, dataset, progress)
    detector = calibrate_detector(
        model,
        metadata,
        scores,
        criterion=criterion,
        fpr=fpr,
        mode=mode,
        confidence=confidence,
        fingerprint=dataset.fingerprint,
    )
    save_detector(out, detector)
    return detector


def evaluate_with_progress(
    detectors: list[str], data: list[Path], out: Path, seed: int = 0
) -> list[Path]:
    """Measure each detector on the test datasets; write the report, its figures and, for the
    first detector, scenario plots of caught and missed antagonists under ``out/scenarios``.

    Returns:
        The paths written.
    """
    if not detectors or not data:
        raise InputError("evaluate: give at least one --detector and one --data folder")
    names = [name if name in SHIPPED_DETECTORS else Path(name).stem for name in detectors]
    if len(set(names)) != len(names):
        raise InputError(f"--detector: file names must differ, got {names}")
    datasets = [read_dataset(path) for path in data]
    if len({dataset.path.name for dataset in datasets}) != len(datasets):
        raise InputError("--data: dataset folder names must differ (they name the datasets)")
    metrics, written = {}, []
    with scoring_progress() as progress:
        for index, (name, path) in enumerate(zip(names, detectors, strict=True)):
            detector = load_named_detector(path)
            scores = concatenate_scores(
                [score_with_progress(detector.model, dataset, progress) for dataset in datasets]
            )
            decisions = detector.decide(scores)
            metrics[name] = summarise(
                robot_outcomes(scores, decisions), target_fpr=detector.calibration.fpr, seed=seed
            )
            if index == 0:
                for dataset in datasets:
                    written += save_scenario_figures(
                        detector, dataset, scores, decisions, out / "scenarios"
                    )
    title = f"swarmguard evaluation on {', '.join(d.path.name for d in datasets)}"
    return write_report(metrics, out, title=title) + written


def run_experiment_with_progress(out: Path, **settings: object) -> Path:
    """:func:`swarmguard.experiments.run_paper_experiment` with one bar per stage."""
    tasks: dict[str, int] = {}
    with scoring_progress() as progress:

        def advance(stage: str, done: int, total: int) -> None:
            if stage not in tasks:
                tasks[stage] = progress.add_task(stage, total=total)
            progress.advance(tasks[stage], done)

        return run_paper_experiment(out, on_progress=advance, **settings)  # type: ignore[arg-type]
