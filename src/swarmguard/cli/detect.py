"""``swarmguard calibrate``, ``evaluate`` and ``experiment``: detectors from tuning runs,
measured, and the paper's whole experiment with a bar per stage."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from rich.progress import Progress

from swarmguard.cli.progress import progress_bar
from swarmguard.data import Dataset, read_dataset
from swarmguard.detection import (
    Criterion,
    Detector,
    JointCriterion,
    RobotScores,
    calibrate_detector,
    check_size_bands,
    save_detector,
    score_dataset,
)
from swarmguard.errors import ConfigurationError, InputError, ModelFileError
from swarmguard.evaluation import judge
from swarmguard.models import MotionModel, ResidualModel, load_model, load_residual_model
from swarmguard.pretrained import RENAMED_DETECTORS, SHIPPED_DETECTORS, load_named_detector
from swarmguard.viz import save_report, save_scenario_figures

__all__ = [
    "calibrate_with_progress",
    "evaluate_with_progress",
    "load_model_or_detector",
    "parse_positive_numbers",
    "parse_runs",
    "run_experiment_with_progress",
    "score_with_progress",
]


def score_with_progress(
    model: MotionModel | ResidualModel,
    dataset: Dataset,
    progress: Progress,
    runs: list[int] | None = None,
    name: str | None = None,
) -> RobotScores:
    """Score every robot of ``dataset`` (of its ``runs`` only, if given), advancing a bar by
    runs; the scores record the dataset as ``name`` (default: its folder's name)."""
    total = len(dataset.runs) if runs is None else len(runs)
    task = progress.add_task(f"scoring {dataset.path.name}", total=total)
    return score_dataset(
        model, dataset, runs=runs, name=name, on_runs=lambda done: progress.advance(task, done)
    )


def parse_runs(text: str | None) -> list[int] | None:
    """Run ids from ``"0-40,45,50-52"`` (ranges inclusive); None for None.

    Raises:
        ConfigurationError: not a list of ids and ranges.

    Example:
        >>> parse_runs("0-3,7")
        [0, 1, 2, 3, 7]
    """
    if text is None:
        return None
    runs: set[int] = set()
    for part in text.split(","):
        first, dash, last = part.strip().partition("-")
        try:
            low = int(first)
            high = int(last) if dash else low
        except ValueError:
            raise ConfigurationError(
                f"--runs: expected run ids and ranges such as 0-40,45, got {text!r}"
            ) from None
        if high < low:
            raise ConfigurationError(f"--runs: the range {part.strip()!r} is empty")
        runs.update(range(low, high + 1))
    return sorted(runs)


def parse_positive_numbers(option: str, text: str) -> tuple[float, ...]:
    """Positive numbers from ``"1,4,16"`` (lighter penalties, margins), checked before any
    work.

    Raises:
        ConfigurationError: not a list of positive numbers.

    Example:
        >>> parse_positive_numbers("--nested-penalties", "1, 4")
        (1.0, 4.0)
    """
    try:
        values = tuple(float(part) for part in text.split(","))
    except ValueError:
        values = ()
    if not values or not all(value > 0 for value in values):
        raise ConfigurationError(
            f"{option}: expected positive numbers such as 1,4,16, got {text!r}"
        )
    return values


def parse_size_bands(text: str | None) -> list[int] | None:
    """Swarm sizes that end a band, from ``"20,100"``, checked before anything is scored;
    None for None.

    Raises:
        ConfigurationError: not a list of whole numbers.
        InputError: not ascending or below 1 (:func:`~swarmguard.detection.check_size_bands`).

    Example:
        >>> parse_size_bands("20, 100")
        [20, 100]
    """
    if text is None:
        return None
    try:
        bands = [int(part) for part in text.split(",")]
    except ValueError:
        raise ConfigurationError(
            f"--size-bands: expected ascending swarm sizes such as 20,100, got {text!r}"
        ) from None
    return check_size_bands(bands).tolist()


def load_model_or_detector(
    name_or_path: str,
) -> tuple[MotionModel | ResidualModel, dict, Criterion | None]:
    """The model, its training facts and, for a detector, its criterion, from a model file, a
    detector file or a shipped detector's name (so a shipped model can be recalibrated on a
    lab's own runs)."""
    if (
        name_or_path in SHIPPED_DETECTORS
        or name_or_path in RENAMED_DETECTORS
        or name_or_path.endswith(".detector")
    ):
        detector = load_named_detector(name_or_path)
        return detector.model, detector.model_metadata, detector.calibration.criterion
    if not Path(name_or_path).is_file():
        raise ModelFileError(
            f"--model: {name_or_path!r} is no file and not a shipped detector "
            f"({', '.join(SHIPPED_DETECTORS)}); give a model file (swarmguard train) or a detector"
        )
    try:
        return (*load_model(name_or_path), None)
    except ModelFileError as not_a_flow:
        try:
            return (*load_residual_model(name_or_path), None)
        except ModelFileError:
            raise not_a_flow from None


def calibrate_with_progress(
    model_path: str,
    data: Path | list[Path],
    criterion: str,
    fpr: float,
    mode: str,
    out: Path,
    confidence: float | None = None,
    runs: list[int] | None = None,
    allow_training_data: bool = False,
    size_bands: list[int] | None = None,
    by_swarm_size: bool = False,
    swarm_fdr: float | None = None,
) -> Detector:
    """Calibrate ``criterion`` for ``fpr`` on the normal robots of ``data`` (of its ``runs``
    only, if given; one dataset then); write ``out``; refuse the model's own training data
    unless ``allow_training_data``. Several datasets, or ``size_bands``, make strata that each
    hold the rate (:func:`~swarmguard.detection.calibrate_detector`). Recalibrating a joint
    detector's model with the joint criterion keeps that detector's references (typically from
    thousands of simulated robots), so that every robot of ``data`` (typically a lab's few real
    ones) sets the threshold. With ``swarm_fdr`` the detector decides the robots of a swarm
    together (:meth:`~swarmguard.detection.Detector.controlling_swarm_fdr`)."""
    folders = [data] if isinstance(data, Path) else list(data)
    if runs is not None and len(folders) != 1:
        raise InputError(f"runs: picks runs of one dataset, got {len(folders)} datasets")
    model, metadata, source_criterion = load_model_or_detector(model_path)
    references = (
        source_criterion
        if criterion == "joint" and isinstance(source_criterion, JointCriterion)
        else None
    )
    datasets = [read_dataset(folder) for folder in folders]
    with progress_bar() as progress:
        scores = [score_with_progress(model, dataset, progress, runs) for dataset in datasets]
    detector = calibrate_detector(
        model,
        metadata,
        datasets,
        scores=scores,
        criterion=criterion,
        fpr=fpr,
        mode=mode,
        confidence=confidence,
        references=references,
        allow_training_data=allow_training_data,
        size_bands=size_bands or (),
        by_swarm_size=by_swarm_size,
    )
    if swarm_fdr is not None:
        detector = detector.controlling_swarm_fdr(swarm_fdr)
    save_detector(out, detector)
    return detector


def evaluate_with_progress(
    detectors: list[str],
    data: list[Path],
    out: Path,
    seed: int = 0,
    runs: list[int] | None = None,
    swarm_fdr: float | None = None,
) -> list[Path]:
    """Measure each detector on the test datasets; write the report, its figures and, for the
    first detector, scenario plots of caught and missed antagonists under ``out/scenarios``.
    With ``swarm_fdr`` every detector decides the robots of a swarm together
    (:meth:`~swarmguard.detection.Detector.controlling_swarm_fdr`).

    Returns:
        The paths written.
    """
    if not detectors or not data:
        raise InputError("evaluate: give at least one --detector and one --data folder")
    names = [name if name in SHIPPED_DETECTORS else Path(name).stem for name in detectors]
    if len(set(names)) != len(names):
        raise InputError(f"--detector: file names must differ, got {names}")
    datasets = {path.name: read_dataset(path) for path in data}
    if len(datasets) != len(data):
        raise InputError("--data: dataset folder names must differ (they name the datasets)")
    detector_by_name = {
        name: load_named_detector(path) for name, path in zip(names, detectors, strict=True)
    }
    if swarm_fdr is not None:
        detector_by_name = {
            name: detector.controlling_swarm_fdr(swarm_fdr)
            for name, detector in detector_by_name.items()
        }
    with progress_bar() as progress:
        judged = judge(
            detector_by_name,
            datasets,
            scorer=lambda model, name, dataset: score_with_progress(
                model, dataset, progress, runs, name
            ),
        )
    first = next(iter(judged.values()))
    written = []
    for name, dataset in datasets.items():
        written += save_scenario_figures(first, name, dataset, out / "scenarios")
    metrics = {name: judgement.metrics(seed) for name, judgement in judged.items()}
    title = f"swarmguard evaluation on {', '.join(datasets)}"
    return save_report(metrics, out, title=title) + written


def run_experiment_with_progress(run: Callable[..., Path], out: Path, **settings: object) -> Path:
    """An experiment (:func:`swarmguard.experiments.run_paper_experiment` or
    :func:`~swarmguard.experiments.run_lab_experiment`) with one bar per stage."""
    tasks: dict[str, int] = {}
    with progress_bar() as progress:

        def advance(stage: str, done: int, total: int) -> None:
            if stage not in tasks:
                tasks[stage] = progress.add_task(stage, total=total or None)
            progress.advance(tasks[stage], done)

        return run(out, on_progress=advance, **settings)
