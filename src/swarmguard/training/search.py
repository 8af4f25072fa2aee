"""The model search: an Optuna study over a model's hyper-parameters and its training settings.

Each trial draws a model's sizes (encoder, flow transforms and bins) and its learning rate, batch
size and epochs from the model's :data:`SEARCH_SPACES`, trains it on the normal runs of a
training dataset and returns its best 2-D validation log-likelihood (m⁻²). The epoch curve
feeds a pruner (median or Hyperband), which stops trials that fall behind. The study lives in a
journal file in its folder (or any Optuna storage URL: a database on a cluster), so a rerun
resumes it and several workers, in processes here or on other machines, share it. The best
trial's settings are written as a training config that ``swarmguard train --config`` takes.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import os
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from swarmguard.atomic import write_atomic
from swarmguard.data import read_dataset, robot_truth
from swarmguard.detection.scores import score_dataset
from swarmguard.errors import ConfigurationError, InputError
from swarmguard.evaluation import auroc
from swarmguard.models import load_model
from swarmguard.models.base import JSON, model_class
from swarmguard.scaleout import BACKENDS, RayExecutor
from swarmguard.training.data import TrainingData, training_data_for
from swarmguard.training.loop import RECOMMENDED_TRAINING, TrainingConfig, train
from swarmguard.viz.search import save_search_figures

__all__ = [
    "OBJECTIVES",
    "PRUNERS",
    "SEARCH_SPACES",
    "SearchResult",
    "TrainingPlan",
    "default_parameters",
    "detection_auroc",
    "load_training_plan",
    "load_training_plan_text",
    "run_search",
    "training_plan_toml",
]

#: The study's name inside its storage.
STUDY_NAME = "swarmguard-search"

#: Pruners by name.
PRUNERS = ("median", "hyperband", "none")


@dataclass(frozen=True)
class TrainingPlan:
    """A model and how to train it: what ``swarmguard train --config`` reads.

    Attributes:
        model: the model's name. hyperparameters: its keyword arguments. training: the
        training settings.
    """

    model: str
    hyperparameters: dict[str, JSON]
    training: TrainingConfig


Space = Callable[[Any, int], tuple[dict[str, JSON], dict[str, JSON]]]


def _widths(trial: Any, name: str, choices: tuple[int, ...], depths: tuple[int, ...]) -> list[int]:
    width = trial.suggest_categorical(f"{name}_width", choices)
    return [width] * trial.suggest_categorical(f"{name}_depth", depths)


def _training(trial: Any, max_epochs: int) -> dict[str, JSON]:
    return {
        "learning_rate": trial.suggest_float("learning_rate", 1e-4, 2e-2, log=True),
        "batch_size": trial.suggest_categorical("batch_size", (256, 512, 1024, 2048)),
        "epochs": trial.suggest_int("epochs", max(1, max_epochs // 4), max_epochs),
    }


def _set_space(trial: Any, max_epochs: int) -> tuple[dict[str, JSON], dict[str, JSON]]:
    model = {
        "row_hidden": _widths(trial, "row_hidden", (32, 64, 128), (1, 2, 3)),
        "embedding": trial.suggest_categorical("embedding", (16, 32, 64)),
        "transforms": trial.suggest_int("transforms", 1, 5),
        "bins": trial.suggest_categorical("bins", (8, 12, 16, 24, 32)),
        "hidden": _widths(trial, "hidden", (32, 64, 128), (1, 2, 3)),
    }
    return model, _training(trial, max_epochs)


def _paper_space(trial: Any, max_epochs: int) -> tuple[dict[str, JSON], dict[str, JSON]]:
    model = {
        "lstm_hidden": trial.suggest_int("lstm_hidden", 8, 48, step=4),
        "lstm_layers": trial.suggest_int("lstm_layers", 1, 3),
        "embedding": trial.suggest_int("embedding", 8, 40),
        "transforms": trial.suggest_int("transforms", 1, 5),
        "bins": trial.suggest_int("bins", 6, 32),
        "hidden": _widths(trial, "hidden", (16, 20, 32, 64), (1, 2)),
    }
    return model, _training(trial, max_epochs)


def _baseline_space(trial: Any, max_epochs: int) -> tuple[dict[str, JSON], dict[str, JSON]]:
    model = {
        "robot_hidden": trial.suggest_int("robot_hidden", 8, 48, step=4),
        "vertex_hidden": trial.suggest_int("vertex_hidden", 4, 24, step=2),
        "lstm_layers": trial.suggest_int("lstm_layers", 1, 3),
        "transforms": trial.suggest_int("transforms", 1, 5),
        "bins": trial.suggest_int("bins", 6, 24),
        "hidden": _widths(trial, "hidden", (15, 32, 64), (1, 2)),
    }
    return model, _training(trial, max_epochs)


#: Per model: draws (hyper-parameters, training settings) for a trial, given the most epochs.
SEARCH_SPACES: dict[str, Space] = {
    "set": _set_space,
    "lloyd": _set_space,
    "paper": _paper_space,
    "baseline": _baseline_space,
}


@dataclass(frozen=True)
class SearchResult:
    """What a study found.

    Attributes:
        best: the best trial's plan. best_value: its validation log-likelihood (m⁻²).
        trials: trials finished (complete or pruned). pruned: of them pruned.
        config: the written training config. report: the written report.
    """

    best: TrainingPlan
    best_value: float
    trials: int
    pruned: int
    config: Path
    report: Path


def _optuna() -> Any:
    try:
        import optuna
    except ImportError:  # pragma: no cover - optuna is a dependency
        raise ConfigurationError("search needs optuna: pip install optuna") from None
    return optuna


def _storage(study: Path, url: str | None) -> Any:
    optuna = _optuna()
    if url is not None:
        return url
    study.mkdir(parents=True, exist_ok=True)
    backend = optuna.storages.journal.JournalFileBackend(str(study / "journal.log"))
    return optuna.storages.JournalStorage(backend)


def _pruner(name: str) -> Any:
    optuna = _optuna()
    if name not in PRUNERS:
        raise ConfigurationError(f"pruner: expected one of {', '.join(PRUNERS)}, got {name!r}")
    if name == "median":
        return optuna.pruners.MedianPruner(n_startup_trials=3, n_warmup_steps=2)
    if name == "hyperband":
        return optuna.pruners.HyperbandPruner(min_resource=2)
    return optuna.pruners.NopPruner()


@dataclass(frozen=True)
class _Job:
    """One worker's share of the study (picklable, for worker processes)."""

    data: str
    model: str
    study: str
    storage: str | None
    trials: int
    seed: int
    pruner: str
    max_epochs: int
    max_minutes: float | None
    objective: str = "loglik"
    validation: str | None = None
    worker: int = 0  # each worker samples with its own seed; trials train with seed + number


def _open_study(job: _Job) -> Any:
    optuna = _optuna()
    return optuna.create_study(
        study_name=STUDY_NAME,
        storage=_storage(Path(job.study), job.storage),
        direction="maximize",
        sampler=optuna.samplers.TPESampler(seed=job.seed + 7919 * job.worker, n_startup_trials=5),
        pruner=_pruner(job.pruner),
        load_if_exists=True,
    )


def default_parameters(model: str, max_epochs: int) -> dict[str, JSON]:
    """The model's defaults and recommended training as the parameters of its search space,
    the study's first trial (the search then starts from the known settings; a study can only
    end at or above them). Its epochs are the recommended ones, within the space's range.

    Example:
        >>> params = default_parameters("paper", 40)
        >>> params["lstm_layers"], params["hidden_width"], params["learning_rate"], params["epochs"]
        (3, 20, 0.009, 40)
    """
    optuna = _optuna()
    defaults = model_class(model)().hyperparameters
    recommended = RECOMMENDED_TRAINING[model]
    params: dict[str, JSON] = {
        "learning_rate": recommended.learning_rate,
        "batch_size": recommended.batch_size,
        "epochs": min(max(recommended.epochs, max(1, max_epochs // 4)), max_epochs),
    }
    for name, value in defaults.items():
        if isinstance(value, list):
            if len(set(value)) != 1:
                raise ConfigurationError(
                    f"{model}: default {name} {value} has layers of different widths, which "
                    "the search space (one width, a depth) cannot hold"
                )
            params[f"{name}_width"], params[f"{name}_depth"] = value[0], len(value)
        else:
            params[name] = value
    trial = optuna.trial.FixedTrial(params)
    SEARCH_SPACES[model](trial, max_epochs)
    return trial.params


def _plan(trial: Any, job: _Job) -> TrainingPlan:
    hyperparameters, training = SEARCH_SPACES[job.model](trial, job.max_epochs)
    config = TrainingConfig(
        epochs=int(training["epochs"]),
        batch_size=int(training["batch_size"]),
        learning_rate=float(training["learning_rate"]),
        seed=job.seed + trial.number,
        patience=int(training["epochs"]),
        max_minutes=job.max_minutes,
    )
    return TrainingPlan(job.model, hyperparameters, config)


def _work(job: _Job, share: int | None = None, samples: TrainingData | None = None) -> None:
    """Run trials (at most ``share`` of them) until the study holds ``job.trials`` finished."""
    optuna = _optuna()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = _open_study(job)
    data = samples
    folder = Path(job.study) / "trials"

    def objective(trial: Any) -> float:
        nonlocal data
        plan = _plan(trial, job)
        if data is None:
            data = training_data_for(job.model, job.data, seed=job.seed)

        def on_epoch(record: Any, best: float) -> None:
            trial.report(record.validation_loglik, record.epoch)
            if trial.should_prune():
                raise optuna.TrialPruned()

        result = train(
            data,
            plan.model,
            folder / f"trial-{trial.number}.pt",
            plan.training,
            plan.hyperparameters,
            on_epoch=on_epoch,
        )
        trial.set_user_attr("plan", training_plan_toml(plan))
        trial.set_user_attr("validation_loglik", float(result.best_validation_loglik))
        if job.objective == "auroc":
            return detection_auroc(result.model_path, job.validation)
        return float(result.best_validation_loglik)

    finished = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
    remaining = job.trials - len(study.get_trials(states=finished))
    if share is not None:
        remaining = min(remaining, share)
    if remaining > 0:
        study.optimize(
            objective,
            n_trials=remaining,
            callbacks=[optuna.study.MaxTrialsCallback(job.trials, states=finished)],
            gc_after_trial=True,
        )


#: What a trial is judged by.
OBJECTIVES = ("loglik", "auroc")
#: The refusal of the auroc objective without a validation dataset (checked early and on use).
AUROC_NEEDS_VALIDATION = (
    "validation: the auroc objective needs a dataset of simulated runs with antagonists"
)


def detection_auroc(model_path: str | os.PathLike[str], validation: str | None) -> float:
    """The AUROC of a model's mean log-likelihood per robot against the antagonists of a
    validation dataset with antagonists (the chance that an antagonist's mean is lower than a
    normal robot's; ties count half).

    Raises:
        InputError: no validation dataset, or one without both normal robots and antagonists.
    """
    if validation is None:
        raise InputError(AUROC_NEEDS_VALIDATION)
    model, _ = load_model(model_path)
    dataset = read_dataset(validation)
    scores = score_dataset(model, dataset)
    truth = robot_truth(dataset, scores.run_id, scores.robot)
    counts = scores.valid.sum(axis=1)
    total = np.where(scores.valid, scores.log_likelihood, 0.0).sum(axis=1)
    mean = np.where(counts > 0, total / np.maximum(counts, 1), np.nan)
    scored = np.isfinite(mean)
    antagonist, normal = mean[scored & truth.is_antagonist], mean[scored & truth.normal]
    if len(antagonist) == 0 or len(normal) == 0:
        raise InputError(f"{validation}: the AUROC needs normal robots and antagonists")
    return auroc(antagonist, normal)


def run_search(
    data: str | os.PathLike[str],
    model: str,
    study: str | os.PathLike[str],
    trials: int,
    *,
    seed: int = 0,
    pruner: str = "median",
    workers: int = 1,
    storage: str | None = None,
    max_epochs: int = 60,
    max_minutes: float | None = None,
    backend: str = "local",
    address: str | None = None,
    objective: str = "loglik",
    validation: str | os.PathLike[str] | None = None,
) -> SearchResult:
    """Run (or resume) a study of ``trials`` trials and write its best config and report.

    Args:
        data: a training dataset folder (its normal runs, split as ``swarmguard train`` does).
        model: the model searched (a key of :data:`SEARCH_SPACES`).
        study: the study's folder (journal, trial models, config, report).
        trials: finished trials the study should hold (a rerun adds only the missing ones).
        seed: of the sampler and of each trial's training (seed + trial number).
        pruner: ``"median"``, ``"hyperband"`` or ``"none"``.
        workers: processes running trials at once (each loads the data once).
        storage: an Optuna storage URL (``sqlite:///...``, ``postgresql://...``) instead of
            the journal file; other machines can join the same study with it.
        max_epochs: the most epochs a trial may draw.
        max_minutes: each trial's training time limit.
        backend: ``"local"`` (worker processes here) or ``"ray"`` (workers as Ray tasks, on
            the cluster at ``address``; give a ``storage`` URL all its machines reach).
        objective: ``"loglik"``, the best validation log-likelihood, or ``"auroc"``, the
            trained model's :func:`detection_auroc` on ``validation`` (pruning still follows
            the epochs' validation log-likelihood).

    Raises:
        ConfigurationError: an unknown model or pruner, or a bad count.
    """
    if model not in SEARCH_SPACES:
        raise ConfigurationError(
            f"model: expected one of {', '.join(SEARCH_SPACES)}, got {model!r}"
        )
    model_class(model)
    _pruner(pruner)
    if objective not in OBJECTIVES:
        raise ConfigurationError(f"objective: expected loglik or auroc, got {objective!r}")
    if objective == "auroc" and validation is None:
        raise ConfigurationError(AUROC_NEEDS_VALIDATION)
    if backend not in BACKENDS:
        raise ConfigurationError(f"backend: expected one of {', '.join(BACKENDS)}, got {backend!r}")
    for name, value in (("trials", trials), ("workers", workers), ("max_epochs", max_epochs)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ConfigurationError(f"{name}: expected an integer >= 1, got {value!r}")
    folder = Path(study)
    job = _Job(
        str(data),
        model,
        str(folder),
        storage,
        trials,
        seed,
        pruner,
        max_epochs,
        max_minutes,
        objective,
        None if validation is None else str(validation),
    )
    opened = _open_study(job)
    if not opened.get_trials():
        opened.enqueue_trial(default_parameters(model, max_epochs))
    if backend == "local" and workers == 1:
        _work(job)
        return _write_outputs(job)
    optuna = _optuna()
    finished = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
    left = max(0, trials - len(opened.get_trials(states=finished)))
    shares = [left // workers + (k < left % workers) for k in range(workers)]
    if backend == "ray":
        with RayExecutor(address) as pool:
            futures = [
                pool.submit(_work, dataclasses.replace(job, worker=k), share)
                for k, share in enumerate(shares)
                if share > 0
            ]
            for future in futures:
                future.result()
    elif backend == "local":
        context = multiprocessing.get_context("spawn")
        processes = [
            context.Process(target=_work, args=(dataclasses.replace(job, worker=k), shares[k]))
            for k in range(workers)
            if shares[k] > 0
        ]
        for process in processes:
            process.start()
        for process in processes:
            process.join()
        if any(process.exitcode for process in processes):
            raise ConfigurationError("search: a worker failed; rerun the same command to resume")
    return _write_outputs(job)


def _write_outputs(job: _Job) -> SearchResult:
    optuna = _optuna()
    study = _open_study(job)
    complete = study.get_trials(states=(optuna.trial.TrialState.COMPLETE,))
    pruned = study.get_trials(states=(optuna.trial.TrialState.PRUNED,))
    if not complete:
        raise InputError(f"{job.study}: no trial completed; run more trials or prune less")
    best = study.best_trial
    folder = Path(job.study)
    config = write_atomic(
        folder / "best.toml", lambda handle: handle.write(best.user_attrs["plan"].encode())
    )
    figures = save_search_figures(study, folder / "figures")
    plan = load_training_plan(config)
    rows = [
        f"| {t.number} | {t.state.name.lower()} | "
        + (f"{t.value:.3f}" if t.value is not None else "-")
        + f" | {len(t.intermediate_values)} |"
        for t in study.get_trials()
    ]
    judged = "validation log-likelihood" if job.objective == "loglik" else "AUROC"
    text = "\n".join(
        [
            f"# Model search: `{job.model}`",
            "",
            f"{len(complete) + len(pruned)} trials finished ({len(pruned)} pruned by the "
            f"{job.pruner} pruner), on `{job.data}`, seed {job.seed}. The objective is "
            + (
                "the best 2-D validation log-likelihood of the trial's training (m⁻²)."
                if job.objective == "loglik"
                else f"the AUROC of the mean log-likelihood against the antagonists of "
                f"`{job.validation}`; pruning follows the validation log-likelihood."
            ),
            "",
            f"Best: trial {best.number}, **{best.value:.3f}**. Its settings (`best.toml`, for "
            "`swarmguard train --config`):",
            "",
            "```toml",
            best.user_attrs["plan"].rstrip(),
            "```",
            "",
            *(f"![{path.stem}](figures/{path.name})" for path in figures),
            "",
            f"| trial | state | {judged} | epochs reported |",
            "|---|---|---|---|",
            *rows,
            "",
        ]
    )
    report = write_atomic(folder / "report.md", lambda handle: handle.write(text.encode()))
    return SearchResult(
        plan, float(best.value), len(complete) + len(pruned), len(pruned), config, report
    )


def training_plan_toml(plan: TrainingPlan) -> str:
    """A plan as the TOML ``swarmguard train --config`` reads.

    Example:
        >>> plan = TrainingPlan("set", {"bins": 8}, TrainingConfig(epochs=3))
        >>> load_training_plan_text(training_plan_toml(plan)).hyperparameters
        {'bins': 8}
    """

    def value(item: JSON) -> str:
        if isinstance(item, bool):
            return "true" if item else "false"
        if isinstance(item, str):
            return f'"{item}"'
        if isinstance(item, list):
            return "[" + ", ".join(value(v) for v in item) + "]"
        return repr(item)

    training = {k: v for k, v in dataclasses.asdict(plan.training).items() if v is not None}
    lines = [f'model = "{plan.model}"', "", "[hyperparameters]"]
    lines += [f"{key} = {value(item)}" for key, item in plan.hyperparameters.items()]
    lines += ["", "[training]"]
    lines += [f"{key} = {value(item)}" for key, item in training.items()]
    return "\n".join(lines) + "\n"


def load_training_plan_text(text: str, source: str = "<config>") -> TrainingPlan:
    """Read a training config's TOML text (see :func:`load_training_plan`)."""
    try:
        settings = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise InputError(f"{source}: not TOML: {error}") from None
    if not isinstance(settings.get("model"), str):
        raise InputError(f'{source}: expected model = "name" at the top')
    hyperparameters = settings.get("hyperparameters", {})
    training = settings.get("training", {})
    if not isinstance(hyperparameters, Mapping) or not isinstance(training, Mapping):
        raise InputError(f"{source}: [hyperparameters] and [training] must be tables")
    known = {f.name for f in dataclasses.fields(TrainingConfig)}
    unknown = sorted(set(training) - known)
    if unknown:
        raise InputError(f"{source}: [training] does not know {unknown}; known: {sorted(known)}")
    model_class(settings["model"])
    return TrainingPlan(settings["model"], dict(hyperparameters), TrainingConfig(**training))


def load_training_plan(path: str | os.PathLike[str]) -> TrainingPlan:
    """Read a training config file (``best.toml`` of a search, or one of your own).

    Raises:
        InputError: a missing or unreadable file, or unknown settings.
    """
    file = Path(path)
    try:
        text = file.read_text()
    except OSError as error:
        raise InputError(f"{file}: cannot read the training config: {error}") from None
    return load_training_plan_text(text, str(file))
