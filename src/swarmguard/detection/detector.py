"""A calibrated detector: a motion model, a criterion with its thresholds, and one file for both.

A detector file is one ``torch.save`` archive of tensors and strings only, read back with
``torch.load(weights_only=True)`` (nothing in it can run code): the model's weights, and a JSON
header with the model's name and hyper-parameters, its training metadata, the calibration
(criterion, mode, target false-positive rate, threshold, the tuning scores for p-values) and the
fingerprint of the tuning dataset.
"""

from __future__ import annotations

import functools
import json
import os
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from numpy.typing import NDArray

from swarmguard import __version__
from swarmguard.atomic import write_atomic
from swarmguard.data import Dataset, robot_truth
from swarmguard.detection.calibration import (
    Calibration,
    SwarmFdrWarning,
    at_last_action,
    calibrate,
    first_flag_steps,
    robot_scores,
    swarm_flags,
)
from swarmguard.detection.criteria import JointCriterion
from swarmguard.detection.envelope import Envelope
from swarmguard.detection.scores import RobotScores, concatenate_scores, score_dataset
from swarmguard.errors import ConfigurationError, InputError, KeywordFix, ModelFileError
from swarmguard.models import MotionModel, ResidualModel, build_saved_model, training_datasets

__all__ = [
    "DETECTOR_FORMAT",
    "DETECTOR_VERSION",
    "Decisions",
    "Detector",
    "calibrate_detector",
    "check_size_bands",
    "decide",
    "load_detector",
    "save_detector",
]

#: The ``format`` field of a detector file's header.
DETECTOR_FORMAT = "swarmguard-detector"

#: Version of the detector file layout; :func:`load_detector` reads only this one.
DETECTOR_VERSION = 1


@dataclass(frozen=True, eq=False)
class Decisions:
    """What a detector says of each robot, after each step and at the end of its run.

    Attributes:
        statistic: (robots, steps) float64, the criterion's running statistic (lower = more
            anomalous); NaN where undecided.
        p_values: (robots, steps) float64, calibrated p-values of the statistic; NaN where
            undecided.
        flags: (robots, steps) bool, flagged by the decision after that step.
        standing: (robots, steps) bool, what the detector holds after that step: for
            ``"anytime"`` flagged after that step or an earlier one (a flag stands), for
            ``"final"`` the same as ``flags``.
        first_flag_step: (robots,) int64, the first flagged step, -1 if never.
        final: (robots,) bool, flagged by the decision after the robot's last action.
        final_statistic: (robots,) float64, the statistic after the last action (NaN if never
            decided).
        run_statistic: (robots,) float64, the statistic the calibration's mode decides a run
            by, what a run-level ROC ranks: the worst (lowest) over the run for ``"anytime"``,
            ``final_statistic`` for ``"final"``; NaN if never decided.
        verdict: (robots,) bool, the detector's verdict on the run: flagged at some step for
            ``"anytime"`` (a flag stands: the swarm excludes the robot), ``final`` for
            ``"final"``.
        mode: the calibration's decision mode, ``"anytime"`` or ``"final"``.
    """

    statistic: NDArray[np.float64]
    p_values: NDArray[np.float64]
    flags: NDArray[np.bool_]
    standing: NDArray[np.bool_]
    first_flag_step: NDArray[np.int64]
    final: NDArray[np.bool_]
    final_statistic: NDArray[np.float64]
    run_statistic: NDArray[np.float64]
    verdict: NDArray[np.bool_]
    mode: str

    @property
    def ever(self) -> NDArray[np.bool_]:
        """(robots,) bool: flagged after some step."""
        return self.first_flag_step >= 0


@dataclass(frozen=True, eq=False)
class Detector:
    """A model of normal motion and a calibrated criterion.

    Attributes:
        model: the motion model (eval mode), or a residual model (its scores are of the robots'
            one-step residuals: :func:`~swarmguard.detection.score_residuals`).
        calibration: criterion, mode, target rate, threshold and tuning scores.
        model_metadata: the model's training facts (data fingerprint, epoch, validation figure,
            and the training runs' ``envelope``).
        tuning: facts of the tuning data (``fingerprint``, ``runs``, ``robots``, and the tuning
            runs' ``envelope``).
    """

    model: MotionModel | ResidualModel
    calibration: Calibration
    model_metadata: dict
    tuning: dict

    @functools.cached_property
    def envelopes(self) -> dict[str, Envelope]:
        """What the model was trained on (``"training"``) and the threshold calibrated on
        (``"tuning"``), where the files record it (older ones do not).

        Example:
            >>> from swarmguard.pretrained import default_detector
            >>> default_detector().envelopes["tuning"].robots
            (3, 968)
        """
        recorded = {
            "training": self.model_metadata.get("envelope"),
            "tuning": self.tuning.get("envelope"),
        }
        return {name: Envelope.from_dict(facts) for name, facts in recorded.items() if facts}

    def outside_envelope(
        self, *, n_robots: int, n_steps: int | None = None, area_m2: float | None = None
    ) -> dict[str, str]:
        """How a swarm leaves the runs the threshold was calibrated on, where the rate is
        promised: by way (``"robots"``, ``"steps"``, ``"area"``), a line such as
        ``calibrated on 3-20 robots, ...: 100 robots (3-20)``; empty inside, or where the file
        records no envelope. (The training envelope is a record: the conformal rate holds on
        runs like the tuning runs whatever the model was trained on.)"""
        envelope = self.envelopes.get("tuning")
        if envelope is None:
            return {}
        return {
            way: f"calibrated on {envelope.describe()}: {phrase}"
            for way, phrase in envelope.departures(
                n_robots=n_robots, n_steps=n_steps, area_m2=area_m2
            ).items()
        }

    def runs_outside_envelope(self, runs: pd.DataFrame) -> str | None:
        """For a runs table: how many runs leave the tuning envelope and how the first does,
        naming the envelope; None where all lie inside (or no envelope is recorded)."""
        envelope = self.envelopes.get("tuning")
        said = None if envelope is None else envelope.runs_outside(runs)
        return None if said is None else f"calibrated on {envelope.describe()}: {said}"

    def score(self, dataset: Dataset, *, name: str | None = None) -> RobotScores:
        """Log-likelihoods of every robot's actions in ``dataset`` (see :func:`score_dataset`)."""
        return score_dataset(self.model, dataset, name=name)

    def decide(self, scores: RobotScores) -> Decisions:
        """Every decision of the calibrated criterion on ``scores``."""
        return decide(self.calibration, scores)

    def controlling_swarm_fdr(self, fdr: float | None) -> Detector:
        """The same detector deciding the robots of each swarm together, by Benjamini–Hochberg
        at level ``fdr`` on their p-values, so that false flags make up at most a share ``fdr``
        of a swarm's flags on average; None: each robot alone at the calibrated rate (see
        :class:`Calibration`'s ``swarm_fdr``).

        Raises:
            ConfigurationError: ``fdr`` outside (0, 1).

        Example:
            >>> from swarmguard.pretrained import default_detector
            >>> default_detector().controlling_swarm_fdr(0.1).calibration.swarm_fdr
            0.1
        """
        return replace(self, calibration=replace(self.calibration, swarm_fdr=fdr))

    def reading(self, neighbours: int | None) -> Detector:
        """The same detector (weights, calibration) reading contexts of only the
        ``neighbours`` nearest other robots, so its cost per robot stays bounded in a large
        swarm; on swarms of at most ``neighbours + 1`` robots it scores exactly as before.

        Raises:
            ConfigurationError: a model that reads every robot by design (``paper``,
                ``baseline``), or a bad count.

        Example:
            >>> from swarmguard.pretrained import default_detector
            >>> default_detector().reading(8).model.encoder.neighbours
            8
        """
        if isinstance(self.model, ResidualModel):
            raise ConfigurationError(
                "neighbours: a residual detector predicts each robot from its own cell; it "
                "has no context of neighbours to bound"
            )
        if "neighbours" not in self.model.hyperparameters:
            raise ConfigurationError(
                f"neighbours: model {self.model.name!r} reads every robot; the set and lloyd "
                "models can read only the nearest ones"
            )
        settings = {**self.model.hyperparameters, "neighbours": neighbours}
        model = build_saved_model(self.model.name, settings)
        model.load_state_dict(self.model.state_dict())
        return replace(self, model=model.eval())


def decide(calibration: Calibration, scores: RobotScores) -> Decisions:
    """Every decision of ``calibration`` on ``scores``: per step, first flag, at the end.

    Example:
        >>> from swarmguard.detection import calibrate
        >>> rng = np.random.default_rng(0)
        >>> calibration = calibrate("mean", rng.normal(size=(99, 5)), np.ones((99, 5), bool))
        >>> valid = np.ones((2, 5), bool)
        >>> scores = RobotScores(np.array(["d", "d"]), np.arange(2), np.arange(2, dtype=np.int32),
        ...     np.array([[0.0] * 5, [-9.0] * 5]), ~valid, valid)
        >>> decide(calibration, scores).final.tolist()
        [False, True]
    """
    # a robot whose broadcasts did not all arrive has gaps: decide on its actions in order, as
    # the online detector does, then put every step's decision back in its column
    order = np.argsort(~scores.valid, axis=1, kind="stable")
    valid = np.take_along_axis(scores.valid, order, axis=1)
    statistic = calibration.statistic(np.take_along_axis(scores.log_likelihood, order, 1), valid)
    p_values = calibration.p_values_of(statistic, scores.swarm_size)
    if calibration.swarm_fdr is None:
        flags = statistic < calibration.thresholds(scores.swarm_size, len(scores))[:, None]
    else:
        flags = _swarm_decisions(calibration, scores, p_values, order, valid)
    final = at_last_action(flags, valid, False)
    if calibration.mode == "anytime":
        verdict = flags.any(axis=1)
        standing = np.logical_or.accumulate(flags, axis=1) & valid
    else:
        verdict, standing = final, flags
    first = first_flag_steps(flags)
    rows = np.flatnonzero(first >= 0)

    def in_columns(values: NDArray) -> NDArray:
        placed = np.empty_like(values)
        np.put_along_axis(placed, order, values, axis=1)
        return placed

    first[rows] = order[rows, first[rows]]
    return Decisions(
        statistic=in_columns(statistic),
        p_values=in_columns(p_values),
        flags=in_columns(flags),
        standing=in_columns(standing),
        first_flag_step=first,
        final=final,
        final_statistic=at_last_action(statistic, valid, np.nan),
        run_statistic=robot_scores(statistic, valid, calibration.mode),
        verdict=verdict,
        mode=calibration.mode,
    )


def _swarm_decisions(
    calibration: Calibration,
    scores: RobotScores,
    p_values: NDArray[np.float64],
    order: NDArray[np.int64],
    valid: NDArray[np.bool_],
) -> NDArray[np.bool_]:
    """Benjamini–Hochberg across each run's robots at each step (``swarm_fdr``), on the
    robots' p-values in action order (``order`` sorts each row's actions first): in anytime
    mode each robot's lowest so far. Warns where a swarm is too large for a lone robot in it to
    be flagged at the calibration's finest p-value."""
    tested = p_values
    if calibration.mode == "anytime":
        tested = np.fmin.accumulate(np.nan_to_num(p_values, nan=1.0), axis=1)
    swarms = np.char.add(np.char.add(scores.dataset.astype(str), "/"), scores.run_id.astype(str))
    _, swarm_of, robots = np.unique(swarms, return_inverse=True, return_counts=True)
    placed = np.empty_like(tested)
    np.put_along_axis(placed, order, tested, axis=1)
    rejected = swarm_flags(placed, scores.valid, swarm_of, calibration.swarm_fdr)
    finest = calibration.p_values_of(np.full((len(scores), 1), -np.inf), scores.swarm_size)[:, 0]
    powerless = finest > calibration.swarm_fdr / robots[swarm_of]
    if powerless.any():
        count = len(np.unique(swarm_of[powerless]))
        warnings.warn(
            f"swarm_fdr={calibration.swarm_fdr}: in {count} swarms (of up to "
            f"{robots[swarm_of][powerless].max()} robots) a lone improbable robot cannot be "
            "flagged: Benjamini-Hochberg flags one robot of m at p <= swarm_fdr / m, and the "
            f"calibration's smallest p-value there is {finest[powerless].max():.3g}; calibrate "
            "on more tuning robots (at least robots / swarm_fdr)",
            SwarmFdrWarning,
            stacklevel=3,
        )
    return np.take_along_axis(rejected, order, axis=1) & valid


def calibrate_detector(
    model: MotionModel | ResidualModel,
    model_metadata: dict,
    tuning: Dataset | Sequence[Dataset],
    *,
    scores: RobotScores | Sequence[RobotScores] | None = None,
    criterion: str = "mean",
    fpr: float = 0.05,
    mode: str = "anytime",
    min_actions: int | None = None,
    confidence: float | None = None,
    references: JointCriterion | None = None,
    allow_training_data: bool = False,
    size_bands: Sequence[int] = (),
    by_swarm_size: bool = False,
) -> Detector:
    """Calibrate ``criterion`` on the normal robots of one or more tuning datasets.

    With several datasets, or ``size_bands``, the tuning robots fall into strata — one per
    dataset (named by its folder) and swarm-size band — and each stratum sets its own
    threshold; the detector keeps the lowest, so that the rate holds for the robots of every
    stratum (see :func:`~swarmguard.detection.calibrate`).

    Args:
        model: a trained model. model_metadata: its training facts (from :func:`load_model`).
        tuning: held-out runs, or several datasets of them (any antagonists in them are left
            out: the dataset says which robots are normal).
        scores: the model's scores of ``tuning``'s robots (one per dataset), or of some of its
            runs, if already computed (default: score every run).
        criterion: ``"naive"``, ``"binomial"``, ``"mean"`` or ``"joint"``.
        fpr: the false-positive rate to hold. mode: ``"anytime"`` or ``"final"``.
        min_actions: actions before a robot is decided on (None: the criterion's default).
        confidence: None (the rate holds on average over tuning sets), or the probability that
            the rate this detector realises stays at most ``fpr`` (see :func:`calibrate`).
        references: joint criterion only: keep these references (see :func:`calibrate`).
        allow_training_data: calibrate even on the data the model was trained on (its
            ``model_metadata["training"]["data"]`` fingerprint); the rate will not hold on new
            runs, as the model has learned these robots.
        size_bands: ascending swarm sizes that end a band, e.g. ``(20, 100)``: bands of 1-20,
            21-100 and more than 100 robots; empty: one band.
        by_swarm_size: decide a robot at the lowest threshold of the strata of its swarm's
            band (each band holds the rate at its own threshold), not at the lowest of all;
            needs ``size_bands``.

    Raises:
        InputError: the tuning data is the model's training data, scores of robots it does not
            hold, no normal robot in it, datasets of one folder name, bad bands, or a bad
            criterion, rate or mode.
    """
    datasets = [tuning] if isinstance(tuning, Dataset) else list(tuning)
    if not datasets:
        raise InputError("tuning: expected at least one tuning dataset")
    if isinstance(scores, RobotScores):
        scores = [scores]
    if scores is not None and len(scores) != len(datasets):
        raise InputError(
            f"scores: expected one per tuning dataset ({len(datasets)}), got {len(scores)}"
        )
    names = [dataset.path.name for dataset in datasets]
    if len(set(names)) != len(names):
        raise InputError(
            f"tuning: dataset folder names must differ (they name the strata), got {names}"
        )
    bands = check_size_bands(size_bands)
    if by_swarm_size and not bands.size:
        raise InputError("by_swarm_size: decides by the swarm-size bands; give size_bands too")
    stratum_sizes: dict[str, tuple[int, int | None]] = {}
    trained_on = training_datasets(model_metadata)
    normal_parts, labels, facts_by_dataset, tuned_runs = [], [], [], []
    for index, dataset in enumerate(datasets):
        fingerprint = dataset.fingerprint
        if fingerprint in trained_on and not allow_training_data:
            raise InputError(
                f"tuning: the model was trained on this data ({dataset.path}, fingerprint "
                f"{fingerprint}), so a threshold set on it is too lenient for new runs: "
                "calibrate on held-out runs (simulated with another seed, say)",
                fix=KeywordFix("allow_training_data", True, "to allow it all the same"),
            )
        dataset_scores = score_dataset(model, dataset) if scores is None else scores[index]
        normal = dataset_scores.select(
            robot_truth(dataset, dataset_scores.run_id, dataset_scores.robot).normal
        )
        if len(normal) == 0:
            continue
        runs = np.unique(normal.run_id)
        robots_in_swarm = dataset.runs.set_index("run_id")["n_robots"].loc[normal.run_id]
        band = np.searchsorted(bands, robots_in_swarm.to_numpy(), side="left")
        prefix = names[index] if len(datasets) > 1 else ""
        band_labels = {
            "/".join(part for part in (prefix, name) if part): sizes
            for name, sizes in _bands(bands)
        } or {prefix: None}
        label_of_band = list(band_labels)
        labels += [label_of_band[b] for b in band.tolist()]
        stratum_sizes |= {label: sizes for label, sizes in band_labels.items() if sizes}
        normal_parts.append(normal)
        facts_by_dataset.append(
            {
                "name": names[index],
                "fingerprint": fingerprint,
                "runs": len(runs),
                "robots": len(normal),
            }
        )
        tuned_runs.append(dataset.runs[dataset.runs.run_id.isin(runs)])
    if not normal_parts:
        raise InputError("tuning: the tuning data has no normal robot to calibrate on")
    normal = concatenate_scores(normal_parts)
    calibration = calibrate(
        criterion,
        normal.log_likelihood,
        normal.valid,
        fpr=fpr,
        mode=mode,
        min_actions=min_actions,
        confidence=confidence,
        references=references,
        strata=labels if any(labels) else None,
        stratum_sizes=stratum_sizes,
        by_swarm_size=by_swarm_size,
    )
    facts: dict = {
        "fingerprint": ",".join(part["fingerprint"] for part in facts_by_dataset),
        "runs": sum(part["runs"] for part in facts_by_dataset),
        "robots": len(normal),
        "envelope": Envelope.of_runs(pd.concat(tuned_runs, ignore_index=True)).to_dict(),
    }
    if len(datasets) > 1:
        facts["datasets"] = facts_by_dataset
    return Detector(model.eval(), calibration, dict(model_metadata), facts)


def check_size_bands(size_bands: Sequence[int]) -> NDArray[np.int64]:
    """The swarm sizes that end each band (``size_bands`` of :func:`calibrate_detector`), as
    int64.

    Raises:
        InputError: not whole numbers, not ascending or below 1.

    Example:
        >>> check_size_bands([20, 100]).tolist()
        [20, 100]
    """
    bands = np.asarray(list(size_bands), dtype=np.float64)
    if bands.ndim != 1 or not np.all(np.isfinite(bands)) or np.any(bands != np.round(bands)):
        raise InputError(f"size_bands: expected whole swarm sizes, got {list(size_bands)}")
    if np.any(bands < 1) or np.any(np.diff(bands) <= 0):
        raise InputError(f"size_bands: expected ascending sizes >= 1, got {list(size_bands)}")
    return bands.astype(np.int64)


def _bands(bands: NDArray[np.int64]) -> list[tuple[str, tuple[int, int | None]]]:
    """Each band's name and (fewest, most) robots, most None for the last (unbounded):
    ``1-20 robots`` (1, 20), ``21-100 robots`` (21, 100), ``>100 robots`` (101, None) for
    bands (20, 100); none for no bands."""
    if not bands.size:
        return []
    lows = [1, *(bands + 1).tolist()]
    closed = [
        (f"{low}-{high} robots", (low, high))
        for low, high in zip(lows[:-1], bands.tolist(), strict=True)
    ]
    return [*closed, (f">{bands[-1]} robots", (lows[-1], None))]


def save_detector(path: str | os.PathLike[str], detector: Detector) -> Path:
    """Write ``detector`` to one file, atomically; returns its path."""
    header = {
        "format": DETECTOR_FORMAT,
        "file_version": DETECTOR_VERSION,
        "swarmguard_version": __version__,
        "model": detector.model.name,
        "hyperparameters": detector.model.hyperparameters,
        "model_metadata": detector.model_metadata,
        "calibration": detector.calibration.to_dict(),
        "tuning": detector.tuning,
    }
    try:
        text = json.dumps(header, allow_nan=False)
    except (TypeError, ValueError) as error:
        raise InputError(f"detector: its facts must be JSON-able: {error}") from None
    weights = {key: value.detach().cpu() for key, value in detector.model.state_dict().items()}
    payload = {"header": text, "weights": weights}
    return write_atomic(Path(path), lambda handle: torch.save(payload, handle))


def load_detector(path: str | os.PathLike[str]) -> Detector:
    """Read a detector file written by :func:`save_detector`, executing nothing from it.

    Raises:
        ModelFileError: a missing, corrupt or unsafe file, another format or file version, or
            weights that do not fit the model the header names.
    """
    path = Path(path)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
        header = json.loads(payload["header"])
        weights = payload["weights"]
    except Exception as error:  # torch and json raise many kinds for a bad or unsafe file
        raise ModelFileError(f"{path}: not a readable detector file: {error}") from None
    if not isinstance(header, dict) or header.get("format") != DETECTOR_FORMAT:
        raise ModelFileError(f"{path}: expected a file of format {DETECTOR_FORMAT!r}")
    if header.get("file_version") != DETECTOR_VERSION:
        raise ModelFileError(
            f"{path}: detector file version {header.get('file_version')!r} (written by "
            f"swarmguard {header.get('swarmguard_version')!r}); this swarmguard {__version__} "
            f"reads version {DETECTOR_VERSION}: recalibrate or use that release"
        )
    try:
        model = (
            ResidualModel(**header["hyperparameters"])
            if header["model"] == ResidualModel.name
            else build_saved_model(str(header["model"]), header["hyperparameters"])
        )
        model.load_state_dict(weights)
        calibration = Calibration.from_dict(header["calibration"])
    except (ConfigurationError, InputError, KeyError, TypeError, RuntimeError) as error:
        raise ModelFileError(f"{path}: {error}") from None
    return Detector(
        model.eval(), calibration, dict(header.get("model_metadata", {})), header["tuning"]
    )
