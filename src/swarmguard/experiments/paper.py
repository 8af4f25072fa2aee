"""The paper's experiment (SPEC §7–§9): simulate its protocol, train the models, calibrate every
criterion at 5 % and 1 % on the tuning runs, measure on the test runs, report beside the paper.

Every stage resumes: datasets and training pick up where they stopped, scores are cached per
model and dataset (recomputed when the model file changes), so rerunning the same command after
an interrupt finishes the job. Everything follows from one seed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import multiprocessing
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Executor, Future, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
import torch

from swarmguard.atomic import write_atomic
from swarmguard.data import Dataset, read_dataset
from swarmguard.detection import (
    DEFAULT_FPRS,
    RobotScores,
    calibrate_detector,
    save_detector,
    score_dataset,
)
from swarmguard.errors import ConfigurationError, InputError
from swarmguard.evaluation import Metrics, judge
from swarmguard.experiments.progress import Progress, no_progress
from swarmguard.models import MotionModel, load_model
from swarmguard.simulation.generate import (
    PAPER_PROTOCOL,
    DatasetJob,
    generate_dataset,
    paper_jobs,
    worker_pool,
)
from swarmguard.training import (
    RECOMMENDED_TRAINING,
    TrainingConfig,
    TrainingResult,
    train,
    training_data_for,
)
from swarmguard.viz import save_report, save_scenario_figures

__all__ = [
    "CONFIDENCE_REPORTED",
    "CRITERIA_REPORTED",
    "EXPERIMENT_TRAIN_RUNS",
    "EXPERIMENT_TUNING_RUNS",
    "FPRS_REPORTED",
    "PUBLISHED",
    "detector_plan",
    "run_paper_experiment",
]

#: Training runs the experiment simulates by default: four times the paper's 350. Simulation is
#: cheap and the models overfit 350 runs: the ``paper`` model's validation log-likelihood is
#: 0.65 below its training figure after its recommended epochs on 350 runs, and detection
#: follows (docs/detection.md). ``train_runs=350`` is the published protocol.
EXPERIMENT_TRAIN_RUNS = 1400

#: Tuning runs the experiment calibrates on by default: four times the paper's 100. A threshold
#: drawn from 100 runs (about 1,170 normal robots) meets its rate only on average: calibrated on
#: five such sets, the ``paper`` model's mean criterion at 5 % flagged 3.9–6.0 % of the normal
#: test robots (docs/detection.md). ``tuning_runs=100`` is the published protocol.
EXPERIMENT_TUNING_RUNS = 400

#: The criteria every model is calibrated and measured with.
CRITERIA_REPORTED = ("naive", "binomial", "mean")

#: The false-positive rates every criterion is calibrated for.
FPRS_REPORTED = DEFAULT_FPRS

#: How sure the confidence-bounded detector is that its realised rate holds (see
#: :func:`swarmguard.detection.conformal_threshold`): the headline needs a realised FPR <= 5 %,
#: which a threshold that holds its rate only on average misses half the time.
CONFIDENCE_REPORTED = 0.9

#: The published model and criteria measured on the published data (SPEC §9): mean criterion,
#: FPR_max 5 %, decision at the end of each run (its verdict); FPR 4.5–5.6 % on the test runs.
#: Flagged at some step, that detector reached 14 % of the normal robots: that is what an
#: anytime verdict counts, and why ours are calibrated for it.
PUBLISHED = {
    "tpr": {
        "brute_force": 1.0,
        "sneaky": 0.96,
        "weibull": 0.86,
        "aggressive_weibull": 0.905,
        "spoofing": 0.92,
    },
    "fpr": 0.05,
}


def run_paper_experiment(
    out: str | Path,
    *,
    scale: float = 1.0,
    seed: int = 0,
    train_runs: int = EXPERIMENT_TRAIN_RUNS,
    tuning_runs: int = EXPERIMENT_TUNING_RUNS,
    models: Sequence[str] = ("paper", "baseline", "set", "lloyd"),
    workers: int | None = None,
    max_minutes: float | None = None,
    on_progress: Progress = no_progress,
) -> Path:
    """Run the whole experiment into ``out`` and return the report's Markdown file.

    ``out/data`` holds the datasets, ``out/models`` the trained models (with curves),
    ``out/scores`` cached per-action log-likelihoods, ``out/detectors`` one detector file per
    model, criterion and rate, and ``out/report`` ``report.md``, ``metrics.json``, the figures,
    scenario plots and ``timings.json`` (the minutes this invocation spent on each stage, and
    each model's whole training time and best epoch, however many invocations it took).

    Args:
        out: the experiment's folder.
        scale: multiplies every count of the protocol (e.g. 0.02 for a quick look).
        seed: of the protocol, the training and the bootstrap.
        train_runs: normal runs to train on, before ``scale`` (the paper: 350); the
            validation and test datasets are the paper's.
        tuning_runs: normal runs to calibrate on, before ``scale`` (the paper: 100).
        models: which models to train and compare.
        workers: simulation processes (default: all cores).
        max_minutes: training time per model (default: each model's recommended limit).
        on_progress: called as stages advance (for progress bars).

    Raises:
        ConfigurationError: an unknown model, a bad scale or a bad run count.
    """
    jobs = paper_jobs(seed, scale, train_runs=train_runs, tuning_runs=tuning_runs)
    unknown = sorted(set(models) - set(RECOMMENDED_TRAINING))
    if unknown or not models:
        raise ConfigurationError(
            f"models: expected some of {', '.join(RECOMMENDED_TRAINING)}, got {list(models)}"
        )
    root = Path(out)
    n_workers = workers or os.cpu_count() or 1
    timings: dict[str, float] = {"workers": n_workers}
    started = time.monotonic()
    with worker_pool(n_workers) as pool:
        datasets = _simulate(root / "data", jobs, n_workers, pool, on_progress)
        timings["simulate_minutes"] = (time.monotonic() - started) / 60
        configs = {name: _training_config(name, seed, max_minutes) for name in models}
        parallel = pool if n_workers > 1 else None
        scored = [name for name in datasets if name == "tuning" or name.startswith("test-")]
        results = _train_and_score(root, configs, scored, parallel, n_workers, on_progress)
    for name, result in results.items():
        timings[f"train_minutes_{name}"] = sum(r.seconds for r in result.history) / 60
        timings[f"best_epoch_{name}"] = result.best_epoch
        timings[f"epochs_{name}"] = len(result.history)
        timings[f"epochs_planned_{name}"] = configs[name].epochs
        timings[f"val_loglik_2d_{name}"] = result.best_validation_loglik
    timings["train_wall_minutes"] = results.train_minutes
    timings["score_wall_minutes"] = results.score_minutes
    evaluated = time.monotonic()
    model_paths = {name: results[name].model_path for name in models}
    report = _evaluate(root, datasets, model_paths, seed, on_progress)
    timings["evaluate_minutes"] = (time.monotonic() - evaluated) / 60
    timings["total_minutes"] = (time.monotonic() - started) / 60
    text = report.read_text() + _time_section(timings, models)
    write_atomic(report, lambda handle: handle.write(text.encode()))
    text = json.dumps(timings, indent=2)
    write_atomic(root / "report" / "timings.json", lambda handle: handle.write(text.encode()))
    return report


def _training_config(name: str, seed: int, max_minutes: float | None) -> TrainingConfig:
    """The model's recommended training, with the experiment's seed (and time limit)."""
    config = dataclasses.replace(RECOMMENDED_TRAINING[name], seed=seed)
    return config if max_minutes is None else dataclasses.replace(config, max_minutes=max_minutes)


def _simulate(
    folder: Path,
    jobs: dict[str, DatasetJob],
    n_workers: int,
    pool: Executor,
    on_progress: Progress,
) -> dict[str, Dataset]:
    for name, job in jobs.items():
        generate_dataset(
            folder / name,
            job,
            workers=n_workers,
            pool=pool,
            progress=lambda n, name=name, total=job.runs: on_progress(f"simulate {name}", n, total),
        )
    return {name: read_dataset(folder / name) for name in jobs}


class _Trained(dict[str, TrainingResult]):
    """Each model's training, by name, and the wall minutes the stage took: training (until
    the last model was trained) and the scoring that was left after it."""

    train_minutes: float = 0.0
    score_minutes: float = 0.0


@dataclass(frozen=True)
class _TrainingTask:
    """Train one model of the experiment (in this process or a worker's)."""

    name: str
    data: Path
    model_path: Path
    config: TrainingConfig
    threads: int | None  # torch's threads in a worker process; None: as they are


@dataclass(frozen=True)
class _ScoringTask:
    """Score one dataset with one trained model into the experiment's score cache."""

    model_name: str
    model_path: Path
    data: Path
    cache: Path
    threads: int | None


class _Events(Protocol):
    """Where a task says how far it is: a queue to the experiment's process, or its callback."""

    def put(self, event: tuple[str, int, int]) -> None: ...


@dataclass(frozen=True)
class _Direct:
    """Events of a task run in the experiment's own process, passed on at once."""

    on_progress: Progress

    def put(self, event: tuple[str, int, int]) -> None:
        self.on_progress(*event)


def _run_training(task: _TrainingTask, events: _Events) -> TrainingResult:
    if task.threads is not None:
        torch.set_num_threads(task.threads)
    stage, epochs = f"train {task.name}", task.config.epochs
    return train(
        training_data_for(task.name, read_dataset(task.data), seed=task.config.seed),
        task.name,
        task.model_path,
        task.config,
        on_epoch=lambda record, best: events.put((stage, 1, epochs)),
    )


def _run_scoring(task: _ScoringTask, events: _Events) -> None:
    if task.threads is not None:
        torch.set_num_threads(task.threads)
    model, _ = load_model(task.model_path)
    dataset = read_dataset(task.data)
    stage, total = f"score {task.model_name} {task.data.name}", len(dataset.runs)
    _cached_scores(
        task.cache,
        _model_digest(task.model_path),
        model,
        dataset,
        lambda n: events.put((stage, n, total)),
    )


def _train_and_score(
    root: Path,
    configs: dict[str, TrainingConfig],
    scored: list[str],
    pool: Executor | None,
    n_workers: int,
    on_progress: Progress,
) -> _Trained:
    """Train every model and score the ``scored`` datasets with each into the score cache.

    With a ``pool``, each worker process trains with ``cores / workers`` torch threads (one on
    this 2-core machine, where a batch of 512 samples keeps a second thread nearly idle:
    ``paper`` trains as fast on one), the longest training first, and each model's scoring
    starts as soon as it is trained, beside the trainings left; without, one after the other.
    """
    trained = _Trained()
    started = time.monotonic()
    folders = [root / "data" / name for name in scored]
    threads = None if pool is None else max(1, (os.cpu_count() or 1) // n_workers)
    longest_first = sorted(configs, key=lambda n: -(configs[n].max_minutes or configs[n].epochs))
    tasks = {
        name: _TrainingTask(
            name, root / "data" / "training", root / "models" / f"{name}.pt", configs[name], threads
        )
        for name in longest_first
    }

    def scoring(name: str) -> list[_ScoringTask]:
        model_path = trained[name].model_path
        return [
            _ScoringTask(
                name, model_path, folder, root / "scores" / name / f"{folder.name}.npz", threads
            )
            for folder in folders
        ]

    if pool is None:
        events = _Direct(on_progress)
        for name, task in tasks.items():
            trained[name] = _run_training(task, events)
        trained.train_minutes = (time.monotonic() - started) / 60
        trained_at = time.monotonic()
        for name in tasks:
            for score_task in scoring(name):
                _run_scoring(score_task, events)
        trained.score_minutes = (time.monotonic() - trained_at) / 60
        return trained
    with multiprocessing.get_context("forkserver").Manager() as manager:
        queue = manager.Queue()
        training = {pool.submit(_run_training, task, queue): name for name, task in tasks.items()}
        pending: set[Future] = set(training)
        trained_at = started
        while pending:
            done, pending = wait(pending, timeout=0.25, return_when=FIRST_COMPLETED)
            while not queue.empty():
                on_progress(*queue.get())
            for future in done:
                result = future.result()  # a worker's error is the experiment's
                if future in training:
                    trained[training[future]] = result
                    pending |= {
                        pool.submit(_run_scoring, t, queue) for t in scoring(training[future])
                    }
                    if len(trained) == len(tasks):
                        trained_at = time.monotonic()
                        trained.train_minutes = (trained_at - started) / 60
        while not queue.empty():
            on_progress(*queue.get())
    trained.score_minutes = (time.monotonic() - trained_at) / 60
    return trained


def _model_digest(path: Path) -> str:
    """What the score cache is keyed to: the model file's bytes."""
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def _time_section(timings: dict[str, float], models: Sequence[str]) -> str:
    """The report's lines on the wall time of each stage of this invocation."""
    each = ", ".join(_training_time(name, timings) for name in models)
    workers = timings["workers"]
    scored = "after the last training (the rest beside it)" if workers > 1 else "after training"
    return (
        "\n## Time\n\n"
        f"This invocation, with {workers:g} worker process{'es' if workers != 1 else ''}, in "
        f"minutes of wall time: simulate {timings['simulate_minutes']:.1f}; train "
        f"{timings['train_wall_minutes']:.1f} (each model's training in all its invocations: "
        f"{each}); score {timings['score_wall_minutes']:.1f} {scored}; calibrate and evaluate "
        f"{timings['evaluate_minutes']:.1f}; "
        f"{timings['total_minutes']:.1f} in all. The datasets, models and scores an earlier "
        "invocation left are reused.\n"
    )


def _training_time(name: str, timings: dict[str, float]) -> str:
    """A model's minutes of training, and the epochs it had if its time limit cut them."""
    text = f"`{name}` {timings[f'train_minutes_{name}']:.1f}"
    trained, planned = timings[f"epochs_{name}"], timings[f"epochs_planned_{name}"]
    return text + (
        f" ({trained:g} of {planned:g} epochs: its time limit)" if trained < planned else ""
    )


def detector_plan() -> list[tuple[str, float, str, float | None]]:
    """(criterion, fpr, mode, confidence) of every detector measured: each criterion at each
    rate with anytime calibration; the mean criterion at 5 % calibrated for the end of the run
    as the paper decides (for the comparison with the published numbers); and the mean criterion
    at 5 %, anytime, :data:`CONFIDENCE_REPORTED` sure that its realised rate is at most 5 %."""
    plan = [(c, fpr, "anytime", None) for c in CRITERIA_REPORTED for fpr in FPRS_REPORTED]
    return [*plan, ("mean", 0.05, "final", None), ("mean", 0.05, "anytime", CONFIDENCE_REPORTED)]


def _evaluate(
    root: Path,
    datasets: dict[str, Dataset],
    model_paths: dict[str, Path],
    seed: int,
    on_progress: Progress,
) -> Path:
    tests = [name for name in datasets if name.startswith("test-")]
    metrics: dict[str, Metrics] = {}
    skipped: list[str] = []
    for model_name, path in model_paths.items():
        model, metadata = load_model(path)
        digest = _model_digest(path)

        def cached(
            model: MotionModel,
            name: str,
            dataset: Dataset,
            model_name: str = model_name,
            digest: str = digest,
        ) -> RobotScores:
            stage, total = f"score {model_name} {name}", len(dataset.runs)
            return _cached_scores(
                root / "scores" / model_name / f"{name}.npz",
                digest,
                model,
                dataset,
                lambda n: on_progress(stage, n, total),
            )

        tuning_scores = cached(model, "tuning", datasets["tuning"])
        detectors = {}
        for criterion, fpr, mode, confidence in detector_plan():
            label = f"{model_name} {criterion} {fpr:.0%}" + (" final" if mode == "final" else "")
            label += "" if confidence is None else f" {confidence:.0%} sure"
            try:
                detector = calibrate_detector(
                    model,
                    metadata,
                    datasets["tuning"],
                    scores=tuning_scores,
                    criterion=criterion,
                    fpr=fpr,
                    mode=mode,
                    confidence=confidence,
                )
            except InputError as error:  # too few tuning robots for the rate
                skipped.append(f"{label}: {error}")
                continue
            save_detector(root / "detectors" / f"{label.replace(' ', '-')}.detector", detector)
            detectors[label] = detector
        judged = judge(detectors, {name: datasets[name] for name in tests}, scorer=cached)
        metrics.update({label: judgement.metrics(seed) for label, judgement in judged.items()})
        pictured = judged.get(f"{model_name} mean 5%")
        if pictured is not None:
            for name in tests:
                save_scenario_figures(
                    pictured, name, datasets[name], root / "report" / "scenarios" / model_name
                )
    save_report(
        metrics,
        root / "report",
        title="The paper's experiment (SPEC sections 7-9), reproduced by swarmguard",
        published=PUBLISHED,
    )
    report = root / "report" / "report.md"
    text = report.read_text() + _protocol_section(datasets)
    if skipped:
        text += "\n## Not measured\n\n" + "".join(f"- {s}\n" for s in skipped)
    write_atomic(report, lambda handle: handle.write(text.encode()))
    return report


def _protocol_section(datasets: dict[str, Dataset]) -> str:
    """The report's table of the datasets measured on, with the paper's counts beside ours."""
    published = {name: dict(splits) for name, _, _, splits in PAPER_PROTOCOL}
    lines = [
        "",
        "## Protocol",
        "",
        "| dataset | split | runs | the paper |",
        "| --- | --- | --- | --- |",
    ]
    for name, dataset in datasets.items():
        counts = dataset.runs.split.value_counts()
        for split in sorted(counts.index):
            paper = published.get(name, {}).get(split, "—")
            lines.append(f"| {name} | {split} | {counts[split]} | {paper} |")
    return "\n".join(lines) + "\n"


def _cached_scores(
    path: Path,
    digest: str,
    model: MotionModel,
    dataset: Dataset,
    on_runs: Callable[[int], None],
) -> RobotScores:
    """The dataset's scores under the model, from ``path`` if it holds this model's scores of
    this dataset (a rerun with other runs, say ``tuning_runs``, must not reuse them)."""
    fields = [field.name for field in dataclasses.fields(RobotScores)]
    if path.exists():
        with np.load(path, allow_pickle=False) as stored:
            if (
                str(stored["model_digest"]) == digest
                and all(name in stored for name in fields)  # older caches lack swarm_size
                and "dataset_fingerprint" in stored
                and str(stored["dataset_fingerprint"]) == dataset.fingerprint
            ):
                return RobotScores(**{name: stored[name] for name in fields})
    scores = score_dataset(model, dataset, on_runs=on_runs)
    buffer = io.BytesIO()
    np.savez(
        buffer,
        model_digest=np.array(digest),
        dataset_fingerprint=np.array(dataset.fingerprint),
        **{n: getattr(scores, n) for n in fields},
    )
    write_atomic(path, lambda handle: handle.write(buffer.getvalue()))
    return scores
