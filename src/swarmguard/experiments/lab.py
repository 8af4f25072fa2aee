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
has some normal runs of its own). The fold's nested choice weighs them beside detectors of other
lighter penalties and of the one-step residual, choosing on the own runs alone.
Every detector then decides on the fold's runs, which nothing was fitted to, and the decisions
of all folds are pooled into one report beside the published hardware numbers (SPEC §9), with
bootstrap intervals over runs and the residual figure of each fold's identification.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import os
import time
from collections.abc import Sequence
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
from swarmguard.models import MotionModel, ResidualModel, load_model, load_residual_model
from swarmguard.simulation import PRESETS, ScenarioPreset, load_preset
from swarmguard.simulation.generate import DatasetJob, generate_dataset, worker_pool
from swarmguard.simulation.presets import preset_toml
from swarmguard.training import (
    RECOMMENDED_TRAINING,
    TrainingConfig,
    train,
    train_residual_model,
    training_data_for,
)
from swarmguard.viz import save_report, save_residual_figure

__all__ = [
    "LAB_CAUTIOUS_LIGHTER_PENALTY",
    "LAB_DETECTORS",
    "LAB_LIGHTER_PENALTY",
    "LAB_TRAIN_RUNS",
    "LAB_TUNING_RUNS",
    "NESTED_CAUTIOUS_PENALTIES",
    "NESTED_DETECTOR",
    "NESTED_PENALTIES",
    "NESTED_REAL_THRESHOLD_DETECTOR",
    "PUBLISHED_HARDWARE",
    "NestedCandidate",
    "assign_folds",
    "choose_on_own_runs",
    "run_lab_experiment",
    "threshold_from_own_robots",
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

#: The same choice with its threshold always set on the real normal robots of the fold's own
#: runs, as the shipped ``hera-lab`` sets its own: see :func:`threshold_from_own_robots`.
NESTED_REAL_THRESHOLD_DETECTOR = "nested choice 5%, threshold from real robots"

#: The same choice made among the candidates whose threshold real normal robots set ("lab"
#: rows) alone: see :func:`choose_among_real_thresholds`.
NESTED_REAL_CHOICE_DETECTOR = "nested choice 5% among real-robot thresholds"

#: The lighter penalties the nested choice weighs, beside the recipe's: of the lab to train on,
#: and of the cautious lab to calibrate on (each pair with the cautious one at least as large).
NESTED_PENALTIES = (1.0, 4.0)
NESTED_CAUTIOUS_PENALTIES = (4.0, 16.0, 64.0)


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
    nested_penalties: Sequence[float] = NESTED_PENALTIES,
    nested_cautious_penalties: Sequence[float] = NESTED_CAUTIOUS_PENALTIES,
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
        trials: candidates per identification (one per lighter penalty and fold).
        epochs: training epochs (default: the ``lloyd`` model's recommended ones).
        lighter_penalty, cautious_lighter_penalty: of the identification of the lab to train on
            and of the cautious lab to calibrate on
            (:func:`~swarmguard.identification.identify`): the recipe whose detectors are the
            report's rows.
        nested_penalties, nested_cautious_penalties: the penalties whose labs the nested
            choice also weighs: a model trained on the lab of each of the first, calibrated on
            the cautious lab of each of the second at least as large
            (:func:`choose_on_own_runs`); each once as a ``lloyd`` flow and once as a residual
            model (:class:`~swarmguard.models.ResidualModel`), and a residual model of all the
            labs trained on, its references from every cautious lab.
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
        label: []
        for label in [
            *(row[0] for row in LAB_DETECTORS),
            NESTED_DETECTOR,
            NESTED_REAL_THRESHOLD_DETECTOR,
            NESTED_REAL_CHOICE_DETECTOR,
        ]
    }
    choices: list[str] = []
    comparisons: dict[str, list[dict[str, object]]] = {}
    skipped: list[str] = []
    n_workers = workers or os.cpu_count() or 1
    pairs = _nested_pairs(
        lighter_penalty, cautious_lighter_penalty, nested_penalties, nested_cautious_penalties
    )
    for fold in range(folds):
        folder = root / f"fold-{fold}"
        test_runs = np.array(sorted(r for r, k in fold_of.items() if k == fold), dtype=np.int64)
        own_runs = np.array(sorted(r for r, k in fold_of.items() if k != fold), dtype=np.int64)
        labs = _FoldLabs(
            lab, own_runs, folder, fold, trials, seed, lighter_penalty, cautious_lighter_penalty
        )
        for role, penalty in (("lab", lighter_penalty), ("cautious lab", cautious_lighter_penalty)):
            comparison = labs.preset(penalty, on_progress)[1]
            comparisons[f"fold {fold}, {role}: {len(test_runs)} runs not fitted"] = comparison
        with worker_pool(n_workers) as pool:
            train_data = {
                penalty: labs.simulated(penalty, "train", train_runs, pool, n_workers, on_progress)
                for penalty in dict.fromkeys(train for train, _ in pairs)
            }
            tuning = {
                penalty: labs.simulated(
                    penalty, "tuning", tuning_runs, pool, n_workers, on_progress
                )
                for penalty in dict.fromkeys(cautious for _, cautious in pairs)
            }
        models = {
            penalty: labs.trained(penalty, data, training, on_progress)
            for penalty, data in train_data.items()
        }
        residuals = {
            penalty: labs.residual((penalty,), [data], seed, on_progress)
            for penalty, data in train_data.items()
        }
        kinds = {"": models, "residual ": residuals}
        own_scores = {
            (kind, penalty): score_dataset(model, lab, runs=own_runs.tolist(), name="lab")
            for kind, table in kinds.items()
            for penalty, (model, _) in table.items()
        }
        candidates: dict[str, NestedCandidate] = {}
        fixed: dict[str, Detector] = {}
        for (train_penalty, cautious), kind in itertools.product(pairs, kinds):
            model, metadata = kinds[kind][train_penalty]
            scores = {
                "simulation": score_dataset(model, tuning[cautious]),
                "lab": own_scores[(kind, train_penalty)],
            }
            tuning_sets = {"simulation": tuning[cautious], "lab": lab}
            recipe = not kind and (train_penalty, cautious) == (
                lighter_penalty,
                cautious_lighter_penalty,
            )
            simulated_joint = None
            for row in LAB_DETECTORS:
                label, source, criterion, fpr, confidence = row
                lab_joint = (source, criterion) == ("lab", "joint")
                name = kind + _nested_label(label, source, criterion, train_penalty, cautious)
                if not recipe and (fpr != NESTED_FPR or name in candidates):
                    continue
                try:
                    detector = calibrate_detector(
                        model,
                        metadata,
                        tuning_sets[source],
                        scores=scores[source],
                        criterion=criterion,
                        fpr=fpr,
                        confidence=confidence,
                        references=simulated_joint if lab_joint else None,
                    )
                except InputError as error:
                    if recipe:
                        skipped.append(f"{label}, fold {fold}: {error}")
                    continue
                if label == "sim joint 5%":
                    simulated_joint = detector.calibration.criterion
                if recipe:
                    save_detector(
                        folder / "detectors" / f"{label.replace(' ', '-')}.detector", detector
                    )
                    fixed[label] = detector
                if fpr == NESTED_FPR and name not in candidates:
                    references = simulated_joint if criterion == "joint" else None
                    candidates[name] = NestedCandidate(
                        name, row, detector, own_scores[(kind, train_penalty)], references
                    )
        candidates |= _residual_ensemble_candidates(
            labs.residual(tuple(train_data), list(train_data.values()), seed, on_progress),
            [tuning[cautious] for cautious in dict.fromkeys(c for _, c in pairs)],
            lab,
            own_runs,
        )
        on_progress(f"score fold {fold}", 1, 1)
        weighed = list(candidates.values())
        chosen, reason = choose_on_own_runs(weighed, lab, own_runs, seed + fold)
        choices.append(f"fold {fold}: {chosen.label} ({reason})")
        nested = {NESTED_DETECTOR: chosen.detector}
        try:
            nested[NESTED_REAL_THRESHOLD_DETECTOR] = threshold_from_own_robots(chosen, lab)
        except InputError as error:
            skipped.append(f"{NESTED_REAL_THRESHOLD_DETECTOR}, fold {fold}: {error}")
        try:
            among_real, reason = choose_among_real_thresholds(weighed, lab, own_runs, seed + fold)
        except InputError as error:
            skipped.append(f"{NESTED_REAL_CHOICE_DETECTOR}, fold {fold}: {error}")
        else:
            line = f"fold {fold}, among real-robot thresholds: {among_real.label} ({reason})"
            choices.append(line)
            nested[NESTED_REAL_CHOICE_DETECTOR] = among_real.detector
        judged = judge({**fixed, **nested}, {"lab": lab}, runs=test_runs.tolist())
        for label, judgement in judged.items():
            outcomes[label].append(judgement.outcomes)
    target_fprs = {label: fpr for label, _, _, fpr, _ in LAB_DETECTORS} | {
        NESTED_DETECTOR: NESTED_FPR,
        NESTED_REAL_THRESHOLD_DETECTOR: NESTED_FPR,
        NESTED_REAL_CHOICE_DETECTOR: NESTED_FPR,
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
        pairs,
        choices,
    )
    write_atomic(report, lambda handle: handle.write(text.encode()))
    timing = json.dumps({"minutes_of_this_invocation": (time.monotonic() - started) / 60}, indent=2)
    write_atomic(report_folder / "timings.json", lambda handle: handle.write(timing.encode()))
    return report


@dataclasses.dataclass(frozen=True)
class NestedCandidate:
    """A 5 % detector the nested choice may pick.

    Attributes:
        label: its name in the report, with the lighter penalties of its labs.
        row: how it was calibrated, a row of :data:`LAB_DETECTORS`.
        detector: the calibrated detector.
        own_scores: its model's scores of the fold's own runs.
        references: the references a "lab" joint detector keeps when it is recalibrated (those
            of the same model's ``sim joint 5%``); None for other criteria.
    """

    label: str
    row: tuple[str, str, str, float, float | None]
    detector: Detector
    own_scores: RobotScores
    references: JointCriterion | None


def choose_on_own_runs(
    candidates: Sequence[NestedCandidate],
    lab: Dataset,
    own_runs: NDArray[np.int64],
    seed: int,
    *,
    fpr: float = NESTED_FPR,
) -> tuple[NestedCandidate, str]:
    """The candidate of a fold that does best on the fold's own runs, and why.

    Only the own runs (those the fold identified its labs on) decide. A detector calibrated on
    simulation is judged on them as it is. One calibrated on the real normal robots ("lab") is
    recalibrated on half of the own runs and judged on the other half, both ways (the halves
    dealt by variant with ``seed``). Best is the highest rate found of the rarest-found
    antagonist type among those whose false-positive rate stays within ``fpr``; ties go to the
    lower false-positive rate, then to the earlier candidate.

    Args:
        candidates: the fold's ``fpr`` detectors, in order of preference.
        lab: the real runs. own_runs: (R,) int64, the fold's own run ids. seed: of the halves.
        fpr: the rate the candidates were calibrated to.

    Returns:
        The chosen candidate and a line of its inner figures.

    Raises:
        InputError: no candidate.
    """
    if not candidates:
        raise InputError("candidates: the nested choice needs at least one calibrated detector")
    halves = [group[np.isin(group, own_runs)] for group in shuffled_runs_by_variant(lab, seed)]
    first_half = np.concatenate([group[::2] for group in halves])
    ranked = []
    for order, candidate in enumerate(candidates):
        _, source, _, _, confidence = candidate.row
        own_scores = candidate.own_scores
        kinds = robot_truth(lab, own_scores.run_id, own_scores.robot).behaviour
        if source == "simulation":
            flagged = candidate.detector.decide(own_scores).verdict
        else:
            in_first = np.isin(own_scores.run_id, first_half)
            flagged = np.zeros(len(own_scores), dtype=bool)
            for calibrate_on in (in_first, ~in_first):
                inner = _on_real_robots(
                    candidate, lab, own_scores.select(calibrate_on), fpr=fpr, confidence=confidence
                )
                flagged[~calibrate_on] = inner.decide(own_scores.select(~calibrate_on)).verdict
        false_positive = float(flagged[kinds == "normal"].mean())
        found = {
            kind: float(flagged[kinds == kind].mean()) for kind in sorted(set(kinds) - {"normal"})
        }
        rarest = min(found.values(), default=0.0)
        ranked.append(((false_positive <= fpr, rarest, -false_positive, -order), found))
    (_, _, negative_false_positive, negative_order), found = max(ranked)
    figures = ", ".join(f"{kind} {rate:.2f}" for kind, rate in found.items())
    reason = f"on its own runs: FPR {-negative_false_positive:.3f}; {figures}"
    return candidates[-negative_order], reason


def choose_among_real_thresholds(
    candidates: Sequence[NestedCandidate],
    lab: Dataset,
    own_runs: NDArray[np.int64],
    seed: int,
) -> tuple[NestedCandidate, str]:
    """:func:`choose_on_own_runs` among the candidates whose threshold the real normal robots
    of the fold's own runs set ("lab" rows) alone.

    The hypothesis it tests: a "sim" candidate's false-positive rate on the own runs is
    measured on the runs its labs were identified on, so a choice among many such candidates
    favours a simulated threshold that happens to sit loose on them, while a "lab" candidate's
    threshold is a quantile of real normal robots and its inner figures come from halves it was
    not calibrated on. Measured on fresh seeds, it did not flag fewer normal robots than the
    choice among all candidates (docs/lab.md, "A choice among real-robot thresholds").

    Raises:
        InputError: no "lab" candidate.

    Example, inside a fold of :func:`run_lab_experiment`::

        chosen, reason = choose_among_real_thresholds(candidates, lab, own_runs, seed=0)
    """
    on_real_robots = [candidate for candidate in candidates if candidate.row[1] == "lab"]
    if not on_real_robots:
        raise InputError(
            "candidates: none has its threshold from real robots (a 'lab' row of LAB_DETECTORS)"
        )
    return choose_on_own_runs(on_real_robots, lab, own_runs, seed)


def threshold_from_own_robots(candidate: NestedCandidate, lab: Dataset) -> Detector:
    """The candidate with its threshold set on the real normal robots of the fold's own runs.

    A candidate calibrated on simulation keeps its model, criterion and (joint) references,
    and the own runs' real normal robots set the threshold for the rate on average, as for the
    "lab" rows (a "90 % sure" candidate's confidence is not kept: a fold's hundred or so real
    robots would set it far below the rate); a "lab" candidate is returned as it is. The
    threshold of a cautious lab's simulated robots holds only as far as that lab's tail is the
    real one's, while one set on real normal robots holds wherever the judged runs are like
    the own runs.

    Args:
        candidate: the fold's chosen detector. lab: the real runs its own scores came from.

    Example, inside a fold of :func:`run_lab_experiment`::

        chosen, _ = choose_on_own_runs(candidates, lab, own_runs, seed=0)
        detector = threshold_from_own_robots(chosen, lab)
    """
    if candidate.row[1] == "lab":
        return candidate.detector
    return _on_real_robots(candidate, lab, candidate.own_scores, fpr=NESTED_FPR, confidence=None)


def _on_real_robots(
    candidate: NestedCandidate,
    lab: Dataset,
    scores: RobotScores,
    *,
    fpr: float,
    confidence: float | None,
) -> Detector:
    """The candidate's model and criterion (its joint references kept), the threshold set on
    the real normal robots of ``scores``, some of the candidate's own scores of ``lab``."""
    return calibrate_detector(
        candidate.detector.model,
        candidate.detector.model_metadata,
        lab,
        scores=scores,
        criterion=candidate.row[2],
        fpr=fpr,
        confidence=confidence,
        references=candidate.references,
    )


def _residual_ensemble_candidates(
    residual: tuple[ResidualModel, dict[str, object]],
    tuning: Sequence[Dataset],
    lab: Dataset,
    own_runs: NDArray[np.int64],
) -> dict[str, NestedCandidate]:
    """The nested choice's candidates of a residual model learned from every lab a fold
    trains on: its joint criterion's references from every cautious lab (each a stratum), the
    threshold from those simulated robots ("sim") or from the real normal robots of the fold's
    own runs ("lab"); no lighter penalty chosen."""
    model, metadata = residual
    simulated = calibrate_detector(
        model,
        metadata,
        list(tuning),
        scores=[score_dataset(model, dataset) for dataset in tuning],
        criterion="joint",
        fpr=NESTED_FPR,
    )
    own_scores = score_dataset(model, lab, runs=own_runs.tolist(), name="lab")
    on_lab = calibrate_detector(
        model,
        metadata,
        lab,
        scores=own_scores,
        criterion="joint",
        fpr=NESTED_FPR,
        references=simulated.calibration.criterion,
    )
    rows = {row[0]: row for row in LAB_DETECTORS}
    label = "residual ensemble {}, no penalty chosen"
    return {
        label.format(name): NestedCandidate(
            label.format(name), rows[name], detector, own_scores, references
        )
        for name, detector, references in (
            ("sim joint 5%", simulated, simulated.calibration.criterion),
            ("lab joint 5%", on_lab, simulated.calibration.criterion),
        )
    }


def _nested_pairs(
    lighter_penalty: float,
    cautious_lighter_penalty: float,
    train_penalties: Sequence[float],
    cautious_penalties: Sequence[float],
) -> list[tuple[float, float]]:
    """The (train, cautious) lighter penalties of every model and tuning lab the nested choice
    weighs: the recipe's pair first, then every pair whose cautious lab errs at least as far
    towards noise as the one trained on.

    Raises:
        InputError: a penalty that is not positive.
    """
    for name, values in (
        ("nested_penalties", train_penalties),
        ("nested_cautious_penalties", cautious_penalties),
    ):
        for value in values:
            if not value > 0:
                raise InputError(f"{name}: expected positive lighter penalties, got {value!r}")
    grid = [(t, c) for t in train_penalties for c in cautious_penalties if c >= t]
    return list(dict.fromkeys([(lighter_penalty, cautious_lighter_penalty), *grid]))


def _nested_label(
    label: str, source: str, criterion: str, train_penalty: float, cautious: float
) -> str:
    """A candidate's name: its row and the penalties it depends on (a "lab" row other than
    joint takes nothing from the cautious lab)."""
    if source == "lab" and criterion != "joint":
        return f"{label}, trained on penalty {train_penalty:g}"
    return f"{label}, trained on penalty {train_penalty:g}, cautious {cautious:g}"


class _FoldLabs:
    """One fold's labs, their simulated runs and models, each identified, simulated or trained
    once and kept under the fold's folder, so that a rerun reads them back."""

    def __init__(
        self,
        lab: Dataset,
        own_runs: NDArray[np.int64],
        folder: Path,
        fold: int,
        trials: int,
        seed: int,
        lighter_penalty: float,
        cautious_lighter_penalty: float,
    ) -> None:
        self.lab, self.own_runs, self.folder, self.fold = lab, own_runs, folder, fold
        self.trials, self.seed = trials, seed
        self.recipe = {lighter_penalty: "lab", cautious_lighter_penalty: "cautious-lab"}
        self.presets: dict[float, tuple[ScenarioPreset, list[dict[str, object]]]] = {}

    def _stem(self, penalty: float) -> str:
        return self.recipe.get(penalty, f"lab-penalty-{penalty:g}")

    def preset(
        self, penalty: float, on_progress: Progress
    ) -> tuple[ScenarioPreset, list[dict[str, object]]]:
        """The lab identified on the own runs with ``penalty``, and its residual comparison on
        the fold's runs."""
        if penalty not in self.presets:
            stem = self._stem(penalty)
            self.presets[penalty] = _identified(
                self.lab,
                self.own_runs,
                self.folder / stem,
                self.trials,
                self.seed + self.fold,
                penalty,
                on_progress,
                f"identify fold {self.fold} {stem.replace('-', ' ')}",
            )
        return self.presets[penalty]

    def simulated(
        self,
        penalty: float,
        use: str,
        runs: int,
        pool: object,
        workers: int,
        on_progress: Progress,
    ) -> Dataset:
        """``runs`` simulated normal runs of the lab identified with ``penalty``, to train on
        (``use`` "train") or to calibrate on ("tuning")."""
        preset = self.preset(penalty, on_progress)[0]
        offset = {"train": 1, "tuning": 2}[use]
        recipe = self.recipe.get(penalty) == {"train": "lab", "tuning": "cautious-lab"}[use]
        name = use if recipe else f"{use}-penalty-{penalty:g}"
        job = DatasetJob(runs=runs, preset=preset, seed=self.seed * 1000 + 10 * self.fold + offset)
        stage = f"simulate fold {self.fold} {name.replace('-', ' ')}"
        return read_dataset(
            generate_dataset(
                self.folder / "data" / name,
                job,
                workers=workers,
                pool=pool,
                progress=lambda n: on_progress(stage, n, runs),
            )
        )

    def residual(
        self,
        penalties: tuple[float, ...],
        data: Sequence[Dataset],
        seed: int,
        on_progress: Progress,
    ) -> tuple[ResidualModel, dict[str, object]]:
        """The residual model fitted to ``data``, the runs of the labs identified with
        ``penalties``; kept under the fold's folder, and fitted again only if the data
        changed."""
        stem = "+".join(f"{penalty:g}" for penalty in penalties)
        path = self.folder / f"residual-penalty-{stem}.pt"
        fingerprints = [dataset.fingerprint for dataset in data]
        if path.exists():
            model, metadata = load_residual_model(path)
            if metadata.get("training", {}).get("datasets") == fingerprints:
                return model, metadata
        stage = f"fit fold {self.fold} residual {stem}"
        on_progress(stage, 0, 1)
        train_residual_model([dataset.path for dataset in data], path, seed=seed)
        on_progress(stage, 1, 1)
        return load_residual_model(path)

    def trained(
        self, penalty: float, data: Dataset, training: TrainingConfig, on_progress: Progress
    ) -> tuple[MotionModel, dict[str, object]]:
        """The ``lloyd`` model trained on ``data``, the runs of the lab identified with
        ``penalty``."""
        recipe = self.recipe.get(penalty) == "lab"
        path = self.folder / ("lloyd.pt" if recipe else f"lloyd-penalty-{penalty:g}.pt")
        stage = f"train fold {self.fold}" + ("" if recipe else f" penalty {penalty:g}")
        result = train(
            training_data_for("lloyd", data, seed=training.seed),
            "lloyd",
            path,
            training,
            on_epoch=lambda record, best: on_progress(stage, 1, training.epochs),
        )
        return load_model(result.model_path)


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
    pairs: list[tuple[float, float]],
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
        "type at a false-positive rate within 5 %. It weighs the 5 % rows of models trained on "
        "the labs identified with each lighter penalty and calibrated on the cautious labs of "
        f"each (train, cautious) pair: {', '.join(f'({t:g}, {c:g})' for t, c in pairs)}, so "
        "that the penalties too are chosen inside the training folds; the same rows of residual "
        "models (the density of each robot's one-step residual from our HERA simulator's "
        "prediction) fitted to the same labs; and a residual model fitted to every lab trained "
        "on, its joint references from every cautious lab (`residual ensemble`). The fold's "
        "runs are then judged by the chosen detector. "
        f"`{NESTED_REAL_THRESHOLD_DETECTOR}`: the same choice, a `sim` one with its threshold "
        "set again on the real normal robots of the fold's own runs for 5 % on average (its model, "
        "criterion and references kept), as the shipped `hera-lab` sets its own. "
        f"`{NESTED_REAL_CHOICE_DETECTOR}`: the same choice among the `lab` candidates alone, "
        "whose thresholds the own runs' real normal robots set.",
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
