"""The lab experiment: identify the lab on some real runs, learn from its simulation, measure on
the others.

Real runs (a clone of the published data, or ``../shared/lab-runs``) are imported and cut into
folds by run, each variant spread over the folds. For every fold the runs of the other folds are
the lab's "own" runs: the simulator's perturbations are identified on them
(:func:`swarmguard.identification.identify`) twice: once to train on (a ``lloyd`` model learns
from its simulated normal runs) and once erring towards a noisier lab, the *cautious* lab, whose
simulated normal runs calibrate the criteria (simulation only: a threshold set where the tail is
at least as heavy as the real one holds on it, while the model stays as sharp as the fitted lab
allows). The same criteria are also calibrated on the own runs' real normal robots (a lab that
has some normal runs of its own).
Every detector then decides on the fold's runs, which nothing was fitted to, and the decisions
of all folds are pooled into one report beside the published hardware numbers (SPEC §9), with
bootstrap intervals over runs and the residual figure of each fold's identification.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from swarmguard.atomic import write_atomic
from swarmguard.data import Dataset, read_dataset, robot_truth
from swarmguard.data.importers.reference import import_reference
from swarmguard.detection import (
    Detector,
    JointCriterion,
    RobotScores,
    calibrate_detector,
    save_detector,
    score_dataset,
)
from swarmguard.errors import DatasetError, InputError
from swarmguard.evaluation import (
    Metrics,
    RobotOutcomes,
    concatenate_outcomes,
    judge,
    summarise,
)
from swarmguard.experiments.progress import Progress, no_progress
from swarmguard.identification import identify, shuffled_runs_by_variant
from swarmguard.models import load_model
from swarmguard.simulation import PRESETS, ScenarioPreset, load_preset
from swarmguard.simulation.generate import DatasetJob, generate_dataset, worker_pool
from swarmguard.simulation.presets import preset_toml
from swarmguard.training import RECOMMENDED_TRAINING, train, training_data_for
from swarmguard.viz import save_report, save_residual_figure

__all__ = [
    "LAB_CAUTIOUS_LIGHTER_PENALTY",
    "LAB_DETECTORS",
    "LAB_LIGHTER_PENALTY",
    "LAB_TRAIN_RUNS",
    "LAB_TUNING_RUNS",
    "NESTED_DETECTOR",
    "PUBLISHED_HARDWARE",
    "assign_folds",
    "choose_on_own_runs",
    "run_lab_experiment",
]

#: The published detector on all 206 hardware runs (SPEC §9): FPR and TPR per type.
PUBLISHED_HARDWARE = {
    "tpr": {"sneaky": 0.85, "weibull": 0.81, "aggressive_weibull": 0.86, "spoofing": 0.31},
    "fpr": 0.122,
}

#: Simulated normal runs of the identified lab to train on, and of the cautious lab to calibrate on.
LAB_TRAIN_RUNS = 2000
LAB_TUNING_RUNS = 1000

#: The identifications' ``lighter_penalty``: of the lab to train on, and of the cautious lab to
#: calibrate on (docs/lab.md, section 4, has the cross-validation that chose them).
LAB_LIGHTER_PENALTY = 4.0
LAB_CAUTIOUS_LIGHTER_PENALTY = 16.0

#: (label, calibrated on "simulation" or "lab", criterion, fpr, confidence) of every detector.
#: The joint criterion's references always come from simulation (half of the tuning robots
#: set them; a fold's hundred or so real normal robots are too few for both halves): calibrated
#: on "lab", it keeps the references of "sim joint 5%" and the real robots set the threshold.
LAB_DETECTORS: tuple[tuple[str, str, str, float, float | None], ...] = (
    ("sim joint 5%", "simulation", "joint", 0.05, None),
    ("sim joint 5% 90% sure", "simulation", "joint", 0.05, 0.9),
    ("sim mean 5%", "simulation", "mean", 0.05, None),
    ("sim naive 5%", "simulation", "naive", 0.05, None),
    ("sim joint 1%", "simulation", "joint", 0.01, None),
    ("lab joint 5%", "lab", "joint", 0.05, None),
    ("lab joint 1%", "lab", "joint", 0.01, None),
    ("lab mean 5%", "lab", "mean", 0.05, None),
    ("lab naive 5%", "lab", "naive", 0.05, None),
    ("lab mean 1%", "lab", "mean", 0.01, None),
)

#: The detector each fold chooses among the 5 % ones of :data:`LAB_DETECTORS` on its own runs
#: alone (nested): see :func:`choose_on_own_runs`.
NESTED_DETECTOR = "nested choice 5%"
NESTED_FPR = 0.05


def assign_folds(dataset: Dataset, folds: int, seed: int) -> dict[int, int]:
    """Each run's fold, 0..folds-1: every variant's runs shuffled (seeded) and dealt in turn.

    Raises:
        InputError: fewer than two folds, or fewer runs than folds.
    """
    n_runs = len(dataset.runs)
    if folds < 2 or folds > n_runs:
        raise InputError(f"folds: expected 2 to {n_runs} (the runs), got {folds}")
    fold_of: dict[int, int] = {}
    start = 0
    for runs in shuffled_runs_by_variant(dataset, seed):
        for k, run in enumerate(runs):
            fold_of[int(run)] = (start + k) % folds
        start += len(runs)
    return fold_of


def _lab_dataset(reference: Path, root: Path, on_progress: Progress) -> Dataset:
    """The real runs: ``reference`` itself if it is a dataset, else its import's hardware runs."""
    try:
        return read_dataset(reference)
    except DatasetError:
        pass
    report = import_reference(
        reference,
        root / "data" / "imported",
        progress=lambda n: on_progress("import", n, 0),
    )
    if "hardware" not in report.datasets:
        raise InputError(f"reference: {reference} holds no hardware runs (hardware_experiments)")
    return read_dataset(report.datasets["hardware"])


def run_lab_experiment(
    out: str | Path,
    reference: str | Path,
    *,
    folds: int = 3,
    seed: int = 0,
    train_runs: int = LAB_TRAIN_RUNS,
    tuning_runs: int = LAB_TUNING_RUNS,
    trials: int = 300,
    epochs: int | None = None,
    lighter_penalty: float = LAB_LIGHTER_PENALTY,
    cautious_lighter_penalty: float = LAB_CAUTIOUS_LIGHTER_PENALTY,
    workers: int | None = None,
    on_progress: Progress = no_progress,
) -> Path:
    """Cross-validate identification, training and calibration over the lab's real runs.

    Every stage writes its result under ``out`` and a rerun resumes (an identified fold is not
    identified again, datasets and training resume).

    Args:
        out: the experiment's folder.
        reference: a clone of the published data, ``../shared/lab-runs``, or an imported
            dataset of real runs.
        folds: folds of the cross-validation by run.
        seed: of the folds, the identification, the simulations and the training.
        train_runs, tuning_runs: simulated normal runs per fold, of the identified lab to train
            on and of the cautious lab to calibrate on.
        trials: candidates per identification (two per fold).
        epochs: training epochs (default: the ``lloyd`` model's recommended ones).
        lighter_penalty, cautious_lighter_penalty: of the identification of the lab to train on
            and of the cautious lab to calibrate on
            (:func:`~swarmguard.identification.identify`).
        workers: simulation processes (default: all cores).
        on_progress: called as stages advance.

    Returns:
        The report's path (``out/report/report.md``).
    """
    root = Path(out)
    started = time.monotonic()
    lab = _lab_dataset(Path(reference), root, on_progress)
    fold_of = assign_folds(lab, folds, seed)
    training = dataclasses.replace(RECOMMENDED_TRAINING["lloyd"], seed=seed)
    if epochs is not None:
        training = dataclasses.replace(training, epochs=epochs, patience=epochs)
    outcomes: dict[str, list[RobotOutcomes]] = {
        label: [] for label in [*(row[0] for row in LAB_DETECTORS), NESTED_DETECTOR]
    }
    choices: list[str] = []
    comparisons: dict[str, list[dict[str, object]]] = {}
    skipped: list[str] = []
    n_workers = workers or os.cpu_count() or 1
    for fold in range(folds):
        folder = root / f"fold-{fold}"
        test_runs = np.array(sorted(r for r, k in fold_of.items() if k == fold), dtype=np.int64)
        own_runs = np.array(sorted(r for r, k in fold_of.items() if k != fold), dtype=np.int64)
        presets = {}
        for name, lab_name, penalty in (
            ("train", "lab", lighter_penalty),
            ("tuning", "cautious lab", cautious_lighter_penalty),
        ):
            presets[name], comparison = _identified(
                lab,
                own_runs,
                folder / lab_name.replace(" ", "-"),
                trials,
                seed + fold,
                penalty,
                on_progress,
                f"identify fold {fold} {lab_name}",
            )
            comparisons[f"fold {fold}, {lab_name}: {len(test_runs)} runs not fitted"] = comparison
        data = {}
        with worker_pool(n_workers) as pool:
            for name, runs, offset in (("train", train_runs, 1), ("tuning", tuning_runs, 2)):
                job = DatasetJob(
                    runs=runs, preset=presets[name], seed=seed * 1000 + 10 * fold + offset
                )
                stage = f"simulate fold {fold} {name}"
                data[name] = read_dataset(
                    generate_dataset(
                        folder / "data" / name,
                        job,
                        workers=n_workers,
                        pool=pool,
                        progress=lambda n, stage=stage, total=runs: on_progress(stage, n, total),
                    )
                )
        stage = f"train fold {fold}"
        result = train(
            training_data_for("lloyd", data["train"], seed=training.seed),
            "lloyd",
            folder / "lloyd.pt",
            training,
            on_epoch=lambda record, best, stage=stage: on_progress(stage, 1, training.epochs),
        )
        model, metadata = load_model(result.model_path)
        tuning = {"simulation": data["tuning"], "lab": lab}
        scores = {
            "simulation": score_dataset(model, data["tuning"]),
            "lab": score_dataset(model, lab, runs=own_runs.tolist(), name="lab"),
        }
        on_progress(f"score fold {fold}", 1, 1)
        simulated_joint = None
        detectors = {}
        for label, source, criterion, fpr, confidence in LAB_DETECTORS:
            references = simulated_joint if (source, criterion) == ("lab", "joint") else None
            try:
                detector = calibrate_detector(
                    model,
                    metadata,
                    tuning[source],
                    scores=scores[source],
                    criterion=criterion,
                    fpr=fpr,
                    confidence=confidence,
                    references=references,
                )
            except InputError as error:
                skipped.append(f"{label}, fold {fold}: {error}")
                continue
            if label == "sim joint 5%":
                simulated_joint = detector.calibration.criterion
            save_detector(folder / "detectors" / f"{label.replace(' ', '-')}.detector", detector)
            detectors[label] = detector
        judged = judge(detectors, {"lab": lab}, runs=test_runs.tolist())
        for label, judgement in judged.items():
            outcomes[label].append(judgement.outcomes)
        chosen, reason = choose_on_own_runs(
            detectors, lab, scores["lab"], own_runs, seed + fold, references=simulated_joint
        )
        choices.append(f"fold {fold}: {chosen} ({reason})")
        outcomes[NESTED_DETECTOR].append(judged[chosen].outcomes)
    target_fprs = {label: fpr for label, _, _, fpr, _ in LAB_DETECTORS} | {
        NESTED_DETECTOR: NESTED_FPR
    }
    metrics: dict[str, Metrics] = {}
    for label, parts in outcomes.items():
        if len(parts) == folds:
            metrics[label] = summarise(
                concatenate_outcomes(parts), target_fpr=target_fprs[label], seed=seed
            )
    report_folder = root / "report"
    save_report(
        metrics,
        report_folder,
        title=f"swarmguard on real robots: {folds}-fold cross-validation over {len(fold_of)} runs",
        published=PUBLISHED_HARDWARE,
    )
    save_residual_figure(
        comparisons,
        report_folder / "residuals.png",
        title="one-step residuals of the runs each fold did not fit: real, identified, model",
    )
    report = report_folder / "report.md"
    text = report.read_text() + _method_section(
        lab,
        folds,
        fold_of,
        comparisons,
        skipped,
        lighter_penalty,
        cautious_lighter_penalty,
        choices,
    )
    write_atomic(report, lambda handle: handle.write(text.encode()))
    timing = json.dumps({"minutes_of_this_invocation": (time.monotonic() - started) / 60}, indent=2)
    write_atomic(report_folder / "timings.json", lambda handle: handle.write(timing.encode()))
    return report


def choose_on_own_runs(
    detectors: dict[str, Detector],
    lab: Dataset,
    own_scores: RobotScores,
    own_runs: NDArray[np.int64],
    seed: int,
    *,
    references: JointCriterion | None,
    fpr: float = NESTED_FPR,
) -> tuple[str, str]:
    """The ``fpr`` detector of a fold that does best on the fold's own runs, and why.

    Only the own runs (those the fold identified its lab on) decide. A detector calibrated on
    simulation is judged on them as it is. One calibrated on the real normal robots ("lab") is
    recalibrated on half of the own runs and judged on the other half, both ways (the halves
    dealt by variant with ``seed``). Best is the highest rate found of the rarest-found
    antagonist type among those whose false-positive rate stays within ``fpr``; ties go to the
    lower false-positive rate, then to the earlier of :data:`LAB_DETECTORS`.

    Args:
        detectors: the fold's calibrated detectors by label (those of :data:`LAB_DETECTORS`).
        lab: the real runs. own_scores: the fold's model's scores of ``own_runs``.
        own_runs: (R,) int64, the fold's own run ids. seed: of the halves.
        references: the references a "lab" joint detector keeps (those of ``sim joint 5%``).
        fpr: the rate of the detectors to choose among.

    Returns:
        The chosen label and a line of its inner figures.

    Raises:
        InputError: none of ``detectors`` is one of :data:`LAB_DETECTORS` at ``fpr``.
    """
    kinds = robot_truth(lab, own_scores.run_id, own_scores.robot).behaviour
    halves = [group[np.isin(group, own_runs)] for group in shuffled_runs_by_variant(lab, seed)]
    first_half = np.concatenate([group[::2] for group in halves])
    in_first = np.isin(own_scores.run_id, first_half)
    candidates = [row for row in LAB_DETECTORS if row[3] == fpr and row[0] in detectors]
    if not candidates:
        raise InputError(f"detectors: none of the {fpr:g} detectors of LAB_DETECTORS among them")
    ranked = []
    for order, (label, source, criterion, _, confidence) in enumerate(candidates):
        if source == "simulation":
            flagged = detectors[label].decide(own_scores).verdict
        else:
            flagged = np.zeros(len(own_scores), dtype=bool)
            for calibrate_on in (in_first, ~in_first):
                inner = calibrate_detector(
                    detectors[label].model,
                    detectors[label].model_metadata,
                    lab,
                    scores=own_scores.select(calibrate_on),
                    criterion=criterion,
                    fpr=fpr,
                    confidence=confidence,
                    references=references if criterion == "joint" else None,
                )
                flagged[~calibrate_on] = inner.decide(own_scores.select(~calibrate_on)).verdict
        false_positive = float(flagged[kinds == "normal"].mean())
        found = {
            kind: float(flagged[kinds == kind].mean()) for kind in sorted(set(kinds) - {"normal"})
        }
        rarest = min(found.values(), default=0.0)
        ranked.append(((false_positive <= fpr, rarest, -false_positive, -order), label, found))
    (_, _, negative_false_positive, _), chosen, found = max(ranked)
    figures = ", ".join(f"{kind} {rate:.2f}" for kind, rate in found.items())
    return chosen, f"on its own runs: FPR {-negative_false_positive:.3f}; {figures}"


def _identified(
    lab: Dataset,
    own_runs: np.ndarray,
    stem: Path,
    trials: int,
    seed: int,
    lighter_penalty: float,
    on_progress: Progress,
    stage: str,
) -> tuple[ScenarioPreset, list[dict[str, object]]]:
    """The fold's identified preset and its residual comparison on the fold's other runs, kept in
    ``stem.toml`` and ``stem.json``, and read from there when an earlier run of the experiment
    identified them with the same settings."""
    settings = {
        "runs": own_runs.tolist(),
        "trials": trials,
        "seed": seed,
        "lighter_penalty": lighter_penalty,
        "data": lab.fingerprint,
    }
    preset_path, facts_path = stem.with_suffix(".toml"), stem.with_suffix(".json")
    if preset_path.exists() and facts_path.exists():
        facts = json.loads(facts_path.read_text())
        if facts.get("settings") == settings:
            on_progress(stage, trials, trials)
            return load_preset(preset_path), facts["comparison"]
    found = identify(
        lab,
        PRESETS["hardware"],
        fit_runs=own_runs,
        trials=trials,
        seed=seed,
        lighter_penalty=lighter_penalty,
        on_trial=lambda n, best: on_progress(stage, 1, trials),
    )
    preset = dataclasses.replace(
        PRESETS["hardware"], name=f"{stem.name}-{stem.parent.name}", realism=found.realism
    )
    text = preset_toml(
        preset,
        "hardware",
        f"identified on runs {own_runs.tolist()}, lighter_penalty {lighter_penalty:g}",
    )
    write_atomic(preset_path, lambda handle: handle.write(text.encode()))
    facts = json.dumps({"settings": settings, "loss": found.loss, "comparison": found.comparison()})
    write_atomic(facts_path, lambda handle: handle.write(facts.encode()))
    return load_preset(preset_path), found.comparison()


def _method_section(
    lab: Dataset,
    folds: int,
    fold_of: dict[int, int],
    comparisons: dict[str, list[dict[str, object]]],
    skipped: list[str],
    lighter_penalty: float,
    cautious_lighter_penalty: float,
    choices: list[str],
) -> str:
    """How the numbers above were made, the residual tables, and what could not be measured."""
    normal = lab.robots[lab.robots.behaviour == "normal"]
    per_fold = [
        int(np.isin(normal.run_id, [r for r, k in fold_of.items() if k == fold]).sum())
        for fold in range(folds)
    ]
    lines = [
        "",
        "## How these numbers were made",
        "",
        f"{len(fold_of)} real runs, {len(normal)} normal robots, cut by run into {folds} folds "
        f"(normal robots per fold: {', '.join(map(str, per_fold))}). For each fold, the other "
        "folds' runs identified the lab's perturbations and gave the `lab` detectors their "
        "real normal robots (the `lab joint` detectors keep the `sim joint 5%` references and set "
        "only the threshold on them); the `sim` detectors learned from simulation only: the "
        f"model was trained on simulated runs of the lab identified with lighter penalty "
        f"{lighter_penalty:g}, the criteria calibrated on simulated runs of the cautious lab, "
        f"identified on the same runs with lighter penalty {cautious_lighter_penalty:g}. Every "
        "rate above pools the folds' decisions on runs that neither identification nor "
        "calibration saw. Published: the published "
        "detector on all 206 hardware runs, decided at the end of each run (SPEC §9); ours "
        "decide anytime.",
        "",
        f"`{NESTED_DETECTOR}`: each fold's choice among its 5 % detectors, made on its own runs "
        "alone (`sim` detectors judged on them as they are; `lab` ones calibrated on one half "
        "of them and judged on the other, both ways): the most of the rarest-found antagonist "
        "type at a false-positive rate within 5 %. The fold's runs are then judged by the "
        "chosen detector, calibrated as the others are.",
        "",
        *(f"- {choice}" for choice in choices),
        "",
        "![residuals](residuals.png)",
        "",
    ]
    for name, rows in comparisons.items():
        lines += [
            f"### Residuals, {name} (cm: median / p90 / p99)",
            "",
            "| robot-steps | n | real | identified | model alone |",
            "| --- | --- | --- | --- | --- |",
        ]
        for row in rows:
            cells = [
                " / ".join(f"{100 * value:.2f}" for value in row[key])  # type: ignore[attr-defined]
                for key in ("real", "identified", "base")
            ]
            lines.append(f"| {row['stratum']} | {row['robot_steps']} | {' | '.join(cells)} |")
        lines.append("")
    if skipped:
        lines += ["## Not measured", "", *(f"- {reason}" for reason in skipped), ""]
    return "\n".join(lines)
