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
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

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
from swarmguard.training import RECOMMENDED_TRAINING, train, training_data_for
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
    timings: dict[str, float] = {}
    started = time.monotonic()
    datasets = _simulate(root / "data", jobs, workers, on_progress)
    timings["simulate_minutes"] = (time.monotonic() - started) / 60
    model_paths = {}
    for name in models:
        config = dataclasses.replace(RECOMMENDED_TRAINING[name], seed=seed)
        if max_minutes is not None:
            config = dataclasses.replace(config, max_minutes=max_minutes)
        stage = f"train {name}"
        result = train(
            training_data_for(name, datasets["training"], seed=config.seed),
            name,
            root / "models" / f"{name}.pt",
            config,
            on_epoch=lambda record, best, stage=stage, total=config.epochs: on_progress(
                stage, 1, total
            ),
        )
        model_paths[name] = result.model_path
        timings[f"train_minutes_{name}"] = sum(r.seconds for r in result.history) / 60
        timings[f"best_epoch_{name}"] = result.best_epoch
        timings[f"val_loglik_2d_{name}"] = result.best_validation_loglik
    started = time.monotonic()
    report = _evaluate(root, datasets, model_paths, seed, on_progress)
    timings["evaluate_minutes"] = (time.monotonic() - started) / 60
    text = json.dumps(timings, indent=2)
    write_atomic(root / "report" / "timings.json", lambda handle: handle.write(text.encode()))
    return report


def _simulate(
    folder: Path, jobs: dict[str, DatasetJob], workers: int | None, on_progress: Progress
) -> dict[str, Dataset]:
    n_workers = workers or os.cpu_count() or 1
    with worker_pool(n_workers) as pool:
        for name, job in jobs.items():
            generate_dataset(
                folder / name,
                job,
                workers=n_workers,
                pool=pool,
                progress=lambda n, name=name, total=job.runs: on_progress(
                    f"simulate {name}", n, total
                ),
            )
    return {name: read_dataset(folder / name) for name in jobs}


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
        digest = hashlib.sha256(path.read_bytes()).hexdigest()[:16]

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
                on_runs(len(dataset.runs))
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
