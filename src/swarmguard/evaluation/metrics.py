"""The rates the paper reports, computed from a detector's per-robot decisions.

A detector's decisions on test runs arrive as :class:`RobotOutcomes` (N robots pooled over every
run and test dataset, T steps); :func:`summarise` turns them into :class:`Metrics`: sensitivity
(TPR) per behaviour, the false-positive rate (FPR) of normal robots, precision (PPV), the same
per step, ROC curves and AUROC, each with a percentile bootstrap interval that resamples whole
runs (:func:`rate_with_interval`).

Conventions, fixed here once:

- positives are the robots whose behaviour is not ``"normal"`` (antagonists and faults); FPR
  counts normal robots only; PPV is flagged positives over all flagged robots;
- TPR, FPR and PPV count the detector's verdict on each robot, which its decision mode defines:
  ``"anytime"``, flagged after some step (a flag stands); ``"final"``, flagged by the decision
  after the robot's last action. For anytime detectors the decision after the last action is
  measured as well, under its own name (``tpr_at_end``, ``fpr_at_end``);
- a run is the pair (dataset, run_id): its robots are resampled together, as one cluster;
- the run statistic is lower = more anomalous (a mean log-likelihood, say); NaN means
  undecidable and ranks as least anomalous, tied with +inf.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from swarmguard.behaviours import BEHAVIOURS
from swarmguard.behaviours.normal import Normal
from swarmguard.checks import check_count
from swarmguard.detection import MODES
from swarmguard.errors import InputError
from swarmguard.evaluation._bootstrap import auroc_bootstrap, ratio_bootstrap

__all__ = [
    "Metrics",
    "Rate",
    "RateSeries",
    "RobotOutcomes",
    "RocCurve",
    "auroc",
    "rate_with_interval",
    "summarise",
]

NORMAL = Normal.name


def _json_float(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def _json_floats(values: NDArray[np.float64]) -> list[float | None]:
    return [_json_float(value) for value in values.tolist()]


@dataclass(frozen=True)
class Rate:
    """A proportion ``count / total`` with a bootstrap interval [low, high]; NaN if total is 0."""

    value: float
    low: float
    high: float
    count: int
    total: int

    def to_dict(self) -> dict[str, float | int | None]:
        """JSON-able fields; NaN becomes None."""
        return {
            "value": _json_float(self.value),
            "low": _json_float(self.low),
            "high": _json_float(self.high),
            "count": self.count,
            "total": self.total,
        }


@dataclass(frozen=True, eq=False)
class RateSeries:
    """One proportion per step, each with its bootstrap interval.

    Attributes:
        value, low, high: (T,) float64; NaN where total is 0.
        count, total: (T,) int64.
    """

    value: NDArray[np.float64]
    low: NDArray[np.float64]
    high: NDArray[np.float64]
    count: NDArray[np.int64]
    total: NDArray[np.int64]

    def to_dict(self) -> dict[str, list[float | None] | list[int]]:
        """JSON-able lists; NaN becomes None."""
        return {
            "value": _json_floats(self.value),
            "low": _json_floats(self.low),
            "high": _json_floats(self.high),
            "count": self.count.tolist(),
            "total": self.total.tolist(),
        }


#: Points of a ROC curve kept in ``metrics.json``.
ROC_POINTS_KEPT = 1001


@dataclass(frozen=True, eq=False)
class RocCurve:
    """ROC of one behaviour against normal robots, and its AUROC with a bootstrap interval.

    Attributes:
        fpr, tpr: (K + 1,) float64 from (0, 0) to (1, 1), one point per distinct statistic K,
            flagging every robot whose statistic is at most that value.
        auroc: P(positive more anomalous than normal) + ½ P(tie), the Mann–Whitney statistic.
        low, high: its bootstrap interval.
        positives, negatives: how many robots of the behaviour and normal robots it compares.
    """

    fpr: NDArray[np.float64]
    tpr: NDArray[np.float64]
    auroc: float
    low: float
    high: float
    positives: int
    negatives: int

    def to_dict(self) -> dict[str, list[float | None] | float | int | None]:
        """JSON-able fields; NaN becomes None. A curve of more than :data:`ROC_POINTS_KEPT`
        points keeps that many, evenly spaced along it with both ends (the AUROC is the full
        curve's)."""
        keep = np.unique(np.linspace(0, len(self.fpr) - 1, ROC_POINTS_KEPT).round().astype(int))
        if len(self.fpr) <= ROC_POINTS_KEPT:
            keep = np.arange(len(self.fpr))
        return {
            "fpr": _json_floats(self.fpr[keep]),
            "tpr": _json_floats(self.tpr[keep]),
            "auroc": _json_float(self.auroc),
            "low": _json_float(self.low),
            "high": _json_float(self.high),
            "positives": self.positives,
            "negatives": self.negatives,
        }


def _array(name: str, value: object, kinds: str, expected: str, ndim: int) -> NDArray:
    array = np.asarray(value)
    if array.dtype.kind not in kinds or array.ndim != ndim:
        raise InputError(
            f"{name}: expected a {ndim}-D array of {expected}, got {array.ndim}-D {array.dtype}"
        )
    return array


def _strings(name: str, value: object) -> NDArray[np.str_]:
    array = np.asarray(value, dtype=object)
    if array.ndim != 1 or not all(isinstance(item, str) and item for item in array):
        raise InputError(f"{name}: expected a 1-D sequence of non-empty strings")
    return array.astype(str)


@dataclass(frozen=True, eq=False)
class RobotOutcomes:
    """What a detector decided about each of N robots, pooled over runs and test datasets.

    Attributes:
        run_id: (N,) int64, the robot's run within its dataset.
        behaviour: (N,) str, behaviour names of :data:`swarmguard.behaviours.BEHAVIOURS`
            (a list is accepted). The caller decides how to name a sneaky robot that never
            turned sneaky (the published labels call it normal).
        antagonist_succeeded: (N,) bool, the antagonist reached its goal (read for antagonists
            only).
        verdict: (N,) bool, the detector's verdict on the robot's run, as ``mode`` defines it.
        flagged_at_end: (N,) bool, flagged by the decision after the robot's last action.
        flagged_per_step: (N, T) bool, the decision after each step; False where not valid.
        valid: (N, T) bool, the robot acted at that step.
        run_statistic: (N,) float64, the criterion's statistic over the run, lower = more
            anomalous; NaN = undecidable.
        dataset: (N,) str, the test dataset the robot came from.
        mode: ``"anytime"`` (the verdict: flagged after some step) or ``"final"`` (the verdict:
            ``flagged_at_end``).

    Raises:
        InputError: a field of the wrong type, dimension or length, an unknown behaviour or
            mode, or a robot flagged at a step where it is not valid.
    """

    run_id: NDArray[np.int64]
    behaviour: NDArray[np.str_] | Sequence[str]
    antagonist_succeeded: NDArray[np.bool_]
    verdict: NDArray[np.bool_]
    flagged_at_end: NDArray[np.bool_]
    flagged_per_step: NDArray[np.bool_]
    valid: NDArray[np.bool_]
    run_statistic: NDArray[np.float64]
    dataset: NDArray[np.str_] | Sequence[str]
    mode: str

    def __post_init__(self) -> None:
        run_id = _array("run_id", self.run_id, "iu", "integers", 1).astype(np.int64)
        robots = len(run_id)
        if robots == 0:
            raise InputError("run_id: expected at least one robot, got none")
        fields = {
            "run_id": run_id,
            "behaviour": _strings("behaviour", self.behaviour),
            "antagonist_succeeded": _array(
                "antagonist_succeeded", self.antagonist_succeeded, "b", "bool", 1
            ),
            "verdict": _array("verdict", self.verdict, "b", "bool", 1),
            "flagged_at_end": _array("flagged_at_end", self.flagged_at_end, "b", "bool", 1),
            "flagged_per_step": _array("flagged_per_step", self.flagged_per_step, "b", "bool", 2),
            "valid": _array("valid", self.valid, "b", "bool", 2),
            "run_statistic": _array(
                "run_statistic", self.run_statistic, "fiu", "real numbers", 1
            ).astype(np.float64),
            "dataset": _strings("dataset", self.dataset),
        }
        steps = fields["valid"].shape[1]
        for name, array in fields.items():
            expected = (robots, steps) if array.ndim == 2 else (robots,)
            if array.shape != expected:
                raise InputError(
                    f"{name}: expected shape {expected} (N robots as in run_id, T steps as in "
                    f"valid), got {array.shape}"
                )
        if steps == 0:
            raise InputError("valid: expected at least one step, got none")
        unknown = sorted(set(fields["behaviour"]) - set(BEHAVIOURS))
        if unknown:
            raise InputError(
                f"behaviour: unknown names {unknown}; choose from: {', '.join(BEHAVIOURS)}"
            )
        if self.mode not in MODES:
            raise InputError(f"mode: expected one of {', '.join(MODES)}, got {self.mode!r}")
        stray = np.argwhere(fields["flagged_per_step"] & ~fields["valid"])
        if len(stray):
            robot, step = stray[0]
            raise InputError(
                f"flagged_per_step: robot {robot} is flagged at step {step}, where valid is False"
            )
        for name, array in fields.items():
            object.__setattr__(self, name, array)


@dataclass(frozen=True, eq=False)
class Metrics:
    """Every rate :func:`summarise` measures; intervals at ``level`` from ``resamples`` draws.

    Attributes:
        mode: the decision mode of the verdicts counted (see :class:`RobotOutcomes`).
        tpr: per behaviour other than normal: robots whose verdict is flagged, among its robots.
        tpr_successful: per antagonist behaviour: the same among the antagonists that succeeded.
        fpr: normal robots whose verdict is flagged.
        ppv: flagged positives among all flagged robots.
        swarm_fdr: the false discovery rate per swarm: over runs, the mean share of normal
            robots among a run's flagged robots (0 in a run with none flagged), what
            Benjamini–Hochberg across a swarm bounds; ``count`` false flags of ``total`` runs.
        tpr_at_end, fpr_at_end: anytime detectors only (empty and None for ``"final"``, whose
            verdict it is): the same for the decision after each robot's last action.
        fpr_by_dataset, ppv_by_dataset, fpr_at_end_by_dataset: per test dataset.
        tpr_per_step: per behaviour other than normal: at step t, flagged after step t among its
            robots valid at step t.
        fpr_per_step: the same for normal robots.
        roc: per behaviour other than normal, against all normal robots (only where both exist).
        target_fpr: the FPR the detector was calibrated for, or None.
        level, resamples, seed: how the intervals were drawn.
    """

    mode: str
    tpr: Mapping[str, Rate]
    tpr_successful: Mapping[str, Rate]
    fpr: Rate
    ppv: Rate
    swarm_fdr: Rate
    tpr_at_end: Mapping[str, Rate]
    fpr_at_end: Rate | None
    fpr_by_dataset: Mapping[str, Rate]
    ppv_by_dataset: Mapping[str, Rate]
    fpr_at_end_by_dataset: Mapping[str, Rate]
    tpr_per_step: Mapping[str, RateSeries]
    fpr_per_step: RateSeries
    roc: Mapping[str, RocCurve]
    target_fpr: float | None
    level: float
    resamples: int
    seed: int

    @property
    def target_in_interval(self) -> bool | None:
        """Whether ``target_fpr`` lies in the interval of the final FPR; None without a target
        or without normal robots."""
        if self.target_fpr is None or self.fpr.total == 0:
            return None
        return bool(self.fpr.low <= self.target_fpr <= self.fpr.high)

    def to_dict(self) -> dict[str, object]:
        """Every number, as JSON-able dicts and lists (NaN becomes None)."""

        def rates(mapping: Mapping[str, Rate | RateSeries | RocCurve]) -> dict[str, object]:
            return {key: value.to_dict() for key, value in mapping.items()}

        return {
            "mode": self.mode,
            "tpr": rates(self.tpr),
            "tpr_successful": rates(self.tpr_successful),
            "fpr": self.fpr.to_dict(),
            "ppv": self.ppv.to_dict(),
            "swarm_fdr": self.swarm_fdr.to_dict(),
            "tpr_at_end": rates(self.tpr_at_end),
            "fpr_at_end": None if self.fpr_at_end is None else self.fpr_at_end.to_dict(),
            "fpr_by_dataset": rates(self.fpr_by_dataset),
            "ppv_by_dataset": rates(self.ppv_by_dataset),
            "fpr_at_end_by_dataset": rates(self.fpr_at_end_by_dataset),
            "tpr_per_step": rates(self.tpr_per_step),
            "fpr_per_step": self.fpr_per_step.to_dict(),
            "roc": rates(self.roc),
            "target_fpr": self.target_fpr,
            "target_in_interval": self.target_in_interval,
            "level": self.level,
            "resamples": self.resamples,
            "seed": self.seed,
        }


def _check_level(level: float) -> None:
    if not (isinstance(level, float | int) and 0 < level < 1):
        raise InputError(f"level: expected a value in (0, 1), got {level!r}")


def _check_generator(rng: object) -> None:
    if not isinstance(rng, np.random.Generator):
        raise InputError(f"rng: expected a numpy.random.Generator, got {type(rng).__name__}")


def rate_with_interval(
    successes: NDArray[np.bool_] | NDArray[np.int64],
    trials: NDArray[np.bool_] | NDArray[np.int64],
    run_id: NDArray[np.int64],
    rng: np.random.Generator,
    resamples: int = 2000,
    level: float = 0.95,
) -> Rate:
    """The ratio sum(successes) / sum(trials) with a run-level (cluster) percentile bootstrap
    interval: draw the runs that hold any trial with replacement, recompute the ratio of sums.

    Args:
        successes: (M,) bool or int64 counts, each at most its ``trials``.
        trials: (M,) bool or int64 counts, what goes into the denominator.
        run_id: (M,) int64, the run of each item; items of one run are drawn together.
        rng: the source of the resamples.
        resamples: number of bootstrap resamples B.
        level: coverage of the interval.

    Returns:
        The rate; value, low and high are NaN when there are no trials.

    Raises:
        InputError: arrays of other types or lengths, negative counts, successes > trials, a
            level outside (0, 1) or a count of resamples below 1.

    Example:
        >>> rate = rate_with_interval(
        ...     np.array([True, False, True, True]), np.ones(4, bool), np.array([0, 0, 1, 2]),
        ...     np.random.default_rng(0), resamples=500)
        >>> rate.value, rate.count, rate.total, rate.low <= rate.value <= rate.high
        (0.75, 3, 4, True)
    """
    columns = {}
    for name, value in (("successes", successes), ("trials", trials)):
        array = _array(name, value, "biu", "bool or integer counts", 1).astype(np.int64)
        if (array < 0).any():
            raise InputError(f"{name}: expected non-negative counts, got {array.min()}")
        columns[name] = array
    cluster = _array("run_id", run_id, "iu", "integers", 1).astype(np.int64)
    for name, array in columns.items():
        if array.shape != cluster.shape:
            raise InputError(f"{name}: expected shape {cluster.shape} as run_id, got {array.shape}")
    if (columns["successes"] > columns["trials"]).any():
        raise InputError("successes: expected each at most its trials")
    check_count("resamples", resamples)
    _check_level(level)
    _check_generator(rng)
    return _rate(columns["successes"], columns["trials"], cluster, rng, resamples, level)


def paired_difference_interval(
    first: NDArray[np.bool_] | NDArray[np.float64],
    second: NDArray[np.bool_] | NDArray[np.float64],
    rng: np.random.Generator,
    resamples: int = 2000,
    level: float = 0.95,
) -> tuple[float, float, float]:
    """The mean of ``first − second`` over paired items (the same scene two ways, say) with a
    percentile bootstrap interval that draws whole pairs, so what the pairs share cancels.

    Args:
        first, second: (M,) bool or float64, one value of each pair each (M >= 1).
        rng: the source of the resamples.
        resamples: number of bootstrap resamples B.
        level: coverage of the interval.

    Returns:
        The mean difference, and the interval's low and high.

    Raises:
        InputError: arrays that are not 1-D numbers of one length, empty or not finite, a
            level outside (0, 1) or a count of resamples below 1.

    Example:
        >>> value, low, high = paired_difference_interval(
        ...     np.array([True, True, False, True]), np.array([False, True, False, False]),
        ...     np.random.default_rng(0), resamples=500)
        >>> value, bool(low <= value <= high)
        (0.5, True)
    """
    arrays = [
        _array(name, value, "bfiu", "numbers", 1).astype(np.float64)
        for name, value in (("first", first), ("second", second))
    ]
    if arrays[0].shape != arrays[1].shape or len(arrays[0]) == 0:
        raise InputError(
            f"first, second: expected one value each of M >= 1 pairs, got {arrays[0].shape} "
            f"and {arrays[1].shape}"
        )
    if not all(np.isfinite(array).all() for array in arrays):
        raise InputError("first, second: NaN or inf; leave the pair out instead")
    check_count("resamples", resamples)
    _check_level(level)
    _check_generator(rng)
    differences = (arrays[0] - arrays[1])[:, None]
    value, low, high, *_ = ratio_bootstrap(
        differences, np.ones_like(differences), np.arange(len(differences)), rng, resamples, level
    )
    return float(value[0]), float(low[0]), float(high[0])


def auroc(anomalous: NDArray[np.float64], normal: NDArray[np.float64]) -> float:
    """The AUROC of a statistic that is lower for the more anomalous: the chance that an
    anomalous robot's value lies below a normal robot's, ties counting half, NaN ranked as
    least anomalous (tied with +inf). :func:`summarise` gives it per behaviour with an interval.

    Args:
        anomalous: (P,) float64, the positives' statistic (antagonists, say).
        normal: (Q,) float64, the negatives' statistic.

    Raises:
        InputError: an empty or non-numeric array, or one that is not 1-D.

    Example:
        >>> auroc(np.array([-3.0, 0.0]), np.array([-1.0, 0.0, 2.0]))
        0.75
    """
    positive = _array("anomalous", anomalous, "fiu", "numbers", 1).astype(np.float64)
    negative = _array("normal", normal, "fiu", "numbers", 1).astype(np.float64)
    for name, array in (("anomalous", positive), ("normal", negative)):
        if array.size == 0:
            raise InputError(f"{name}: the AUROC needs at least one robot")
    positive, negative = (np.where(np.isnan(a), np.inf, a) for a in (positive, negative))
    ordered = np.sort(positive)
    below = np.searchsorted(ordered, negative, side="left")
    up_to = np.searchsorted(ordered, negative, side="right")
    return float((below + up_to).sum() / (2 * positive.size * negative.size))


def _rate(
    successes: NDArray,
    trials: NDArray,
    cluster: NDArray[np.int64],
    rng: np.random.Generator,
    resamples: int,
    level: float,
) -> Rate:
    value, low, high, count, total = ratio_bootstrap(
        successes.astype(np.float64)[:, None],
        trials.astype(np.float64)[:, None],
        cluster,
        rng,
        resamples,
        level,
    )
    return Rate(float(value[0]), float(low[0]), float(high[0]), int(count[0]), int(total[0]))


def _swarm_fdr(
    false_flags: NDArray[np.bool_],
    flagged: NDArray[np.bool_],
    cluster: NDArray[np.int64],
    rng: np.random.Generator,
    resamples: int,
    level: float,
) -> Rate:
    """The mean over runs (``cluster``: ids 0..K-1, :func:`_run_clusters`) of false flags /
    flags (0 without flags), as a ratio whose run sums are that share and 1, so the run
    bootstrap applies."""
    robots_in_run = np.bincount(cluster)
    flags_in_run = np.bincount(cluster, weights=flagged)[cluster]
    share = np.where(flagged, false_flags / np.maximum(flags_in_run, 1), 0.0)
    value, low, high, _, _ = ratio_bootstrap(
        share[:, None], (1.0 / robots_in_run[cluster])[:, None], cluster, rng, resamples, level
    )
    return Rate(
        float(value[0]), float(low[0]), float(high[0]), int(false_flags.sum()), len(robots_in_run)
    )


def _series(
    successes: NDArray[np.bool_],
    trials: NDArray[np.bool_],
    cluster: NDArray[np.int64],
    rng: np.random.Generator,
    resamples: int,
    level: float,
) -> RateSeries:
    value, low, high, count, total = ratio_bootstrap(
        successes.astype(np.float64), trials.astype(np.float64), cluster, rng, resamples, level
    )
    return RateSeries(value, low, high, count.astype(np.int64), total.astype(np.int64))


def _roc(
    statistic: NDArray[np.float64],
    positive: NDArray[np.bool_],
    negative: NDArray[np.bool_],
    cluster: NDArray[np.int64],
    rng: np.random.Generator,
    resamples: int,
    level: float,
) -> RocCurve:
    """ROC and AUROC of the (N,) positive against the negative robots, NaN ranked as +inf."""
    members = positive | negative
    value = np.where(np.isnan(statistic), np.inf, statistic)[members]
    _, run = np.unique(cluster[members], return_inverse=True)
    is_positive = positive[members]
    value_positive, value_negative = value[is_positive], value[~is_positive]
    run = run.reshape(-1)
    auroc, low, high = auroc_bootstrap(
        value_positive, run[is_positive], value_negative, run[~is_positive], rng, resamples, level
    )
    thresholds = np.unique(value)
    tpr = np.searchsorted(np.sort(value_positive), thresholds, side="right")
    fpr = np.searchsorted(np.sort(value_negative), thresholds, side="right")
    return RocCurve(
        np.concatenate([[0.0], fpr / len(value_negative)]),
        np.concatenate([[0.0], tpr / len(value_positive)]),
        auroc,
        low,
        high,
        len(value_positive),
        len(value_negative),
    )


def _run_clusters(outcomes: RobotOutcomes) -> NDArray[np.int64]:
    """(N,) int64: one id per (dataset, run_id) pair."""
    _, dataset_code = np.unique(outcomes.dataset, return_inverse=True)
    pairs = np.stack([dataset_code.reshape(-1), outcomes.run_id])
    _, cluster = np.unique(pairs, axis=1, return_inverse=True)
    return cluster.reshape(-1).astype(np.int64)


def summarise(
    outcomes: RobotOutcomes,
    *,
    target_fpr: float | None = None,
    seed: int = 0,
    resamples: int = 2000,
    level: float = 0.95,
) -> Metrics:
    """Measure a detector's outcomes the way the paper does (see :class:`Metrics`).

    Every interval is a run-level percentile bootstrap (:func:`rate_with_interval`); all draw
    in turn from one generator seeded with ``seed``, so equal arguments give equal metrics.
    Behaviours without robots are left out.

    Args:
        outcomes: the decisions about every robot.
        target_fpr: the FPR the detector was calibrated for, in (0, 1), or None.
        seed: seeds the bootstrap.
        resamples: bootstrap resamples B per interval.
        level: coverage of every interval.

    Returns:
        The metrics.

    Raises:
        InputError: a target outside (0, 1), a level outside (0, 1), or fewer than 1 resample.

    Example:
        >>> outcomes = RobotOutcomes(
        ...     run_id=np.array([0, 0, 1, 1]), behaviour=["normal", "sneaky"] * 2,
        ...     antagonist_succeeded=np.array([False, True, False, False]),
        ...     verdict=np.array([False, True, True, False]),
        ...     flagged_at_end=np.array([False, True, True, False]),
        ...     flagged_per_step=np.array([[0, 0], [0, 1], [1, 1], [0, 0]], dtype=bool),
        ...     valid=np.ones((4, 2), dtype=bool),
        ...     run_statistic=np.array([-1.0, -5.0, -3.0, -2.0]), dataset=["test"] * 4,
        ...     mode="anytime")
        >>> metrics = summarise(outcomes, target_fpr=0.05, resamples=200)
        >>> metrics.tpr["sneaky"].value, metrics.fpr.value, metrics.roc["sneaky"].auroc
        (0.5, 0.5, 0.75)
        >>> metrics.fpr_per_step.value.tolist(), metrics.tpr_per_step["sneaky"].value.tolist()
        ([0.5, 0.5], [0.0, 0.5])
    """
    if target_fpr is not None and not (isinstance(target_fpr, float | int) and 0 < target_fpr < 1):
        raise InputError(f"target_fpr: expected None or a value in (0, 1), got {target_fpr!r}")
    check_count("resamples", resamples)
    check_count("seed", seed, minimum=0)
    _check_level(level)
    rng = np.random.default_rng(seed)
    cluster = _run_clusters(outcomes)
    behaviour, flagged = outcomes.behaviour, outcomes.verdict
    at_end = outcomes.flagged_at_end
    anytime = outcomes.mode == "anytime"
    normal = behaviour == NORMAL
    succeeded = outcomes.antagonist_succeeded

    def rate(successes: NDArray[np.bool_], trials: NDArray[np.bool_]) -> Rate:
        return _rate(successes, trials, cluster, rng, resamples, level)

    def series(members: NDArray[np.bool_]) -> RateSeries:
        valid = outcomes.valid & members[:, None]
        return _series(outcomes.flagged_per_step & valid, valid, cluster, rng, resamples, level)

    names = set(behaviour.tolist()) - {NORMAL}
    present = {name: behaviour == name for name in BEHAVIOURS if name in names}
    antagonists = {name: of for name, of in present.items() if BEHAVIOURS[name].is_antagonist}
    datasets = {name: outcomes.dataset == name for name in np.unique(outcomes.dataset).tolist()}
    return Metrics(
        mode=outcomes.mode,
        tpr={name: rate(flagged & of, of) for name, of in present.items()},
        tpr_successful={
            name: rate(flagged & of & succeeded, of & succeeded) for name, of in antagonists.items()
        },
        fpr=rate(flagged & normal, normal),
        ppv=rate(flagged & ~normal, flagged),
        swarm_fdr=_swarm_fdr(flagged & normal, flagged, cluster, rng, resamples, level),
        tpr_at_end={name: rate(at_end & of, of) for name, of in present.items()} if anytime else {},
        fpr_at_end=rate(at_end & normal, normal) if anytime else None,
        fpr_by_dataset={
            name: rate(flagged & normal & of, normal & of) for name, of in datasets.items()
        },
        ppv_by_dataset={
            name: rate(flagged & ~normal & of, flagged & of) for name, of in datasets.items()
        },
        fpr_at_end_by_dataset={
            name: rate(at_end & normal & of, normal & of) for name, of in datasets.items()
        }
        if anytime
        else {},
        tpr_per_step={name: series(of) for name, of in present.items()},
        fpr_per_step=series(normal),
        roc={
            name: _roc(outcomes.run_statistic, of, normal, cluster, rng, resamples, level)
            for name, of in present.items()
            if normal.any()
        },
        target_fpr=None if target_fpr is None else float(target_fpr),
        level=float(level),
        resamples=int(resamples),
        seed=int(seed),
    )
