"""Calibration: thresholds from held-out normal runs that hold a false-positive rate, and p-values.

A criterion (:mod:`swarmguard.detection.criteria`) gives every robot a running statistic, lower =
more anomalous. :func:`calibrate` reduces each normal tuning robot to one score and takes the
split-conformal threshold of those scores (:func:`conformal_threshold`), so a new normal robot,
exchangeable with the tuning robots, is flagged with probability at most ``fpr``, exactly in
finite samples and whatever the scores' distribution. What "flagged" means is the ``mode``:

- ``"anytime"`` (default): flagged at some step of its run. A robot's score is its worst
  (lowest) statistic over the steps where it is decided on: re-deciding after every step
  holds the rate for the whole run;
- ``"final"``: flagged by the decision after its last action. A robot's score is its statistic
  then (for the mean criterion, the mean over the whole run, as in SPEC §8). Re-deciding after
  every step with this threshold flags more normal robots at some step (SPEC §9: 14 % at 5 %).

Robots whose run is too short to be decided on (fewer than ``min_actions`` actions) give no score
and are never flagged. The :class:`Calibration` keeps its tuning scores, so it can also turn any
statistic into a conformal p-value (:func:`calibrated_p_values`): p <= fpr exactly where it flags.

The bound above holds on average over tuning sets; the rate one calibration realises is itself a
random draw around it (standard deviation about 0.3 points at 5 % from 4,000 robots). With
``confidence`` the threshold is the conservative one instead: the realised rate exceeds ``fpr``
with probability at most ``1 − confidence`` over tuning sets (:func:`conformal_threshold`).

The bound is for robots like the tuning robots, and a rate that holds on average over a mixture
of swarms (small and large ones, short and long runs) can be broken in each kind alone. With
``strata`` every kind of tuning robot sets its own conformal threshold and the detector takes
the lowest (:class:`Stratum`): a flag at the lowest is a flag at each, so the rate holds for a
new robot of *every* stratum, not only on average. In anytime mode a threshold calibrated on
runs of T steps holds for every shorter run too (a robot flagged within t <= T steps is flagged
within T), so a stratum of long runs covers every horizon up to theirs.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats

from swarmguard.checks import check_count, check_probability
from swarmguard.detection.criteria import (
    CRITERIA,
    BinomialCriterion,
    Criterion,
    JointCriterion,
    NaiveCriterion,
    check_log_likelihood,
)
from swarmguard.errors import ConfigurationError, InputError

__all__ = [
    "DEFAULT_FPRS",
    "MODES",
    "Calibration",
    "Stratum",
    "SwarmFdrWarning",
    "at_last_action",
    "calibrate",
    "calibrated_p_values",
    "conformal_threshold",
    "first_flag_steps",
    "robot_scores",
    "swarm_flags",
]

#: The false-positive rates the paper calibrates for (SPEC §8).
DEFAULT_FPRS = (0.05, 0.01)

#: Which decisions the false-positive rate holds for: every step of a run, or the last one.
MODES = ("anytime", "final")

_FIELDS = (
    "criterion",
    "mode",
    "fpr",
    "threshold",
    "tuning_scores",
    "n_tuning_robots",
    "binomial_level",
    "confidence",
    "strata",
    "by_swarm_size",
    "swarm_fdr",
)

#: Keys a calibration file may lack (written before they existed), with the value they mean.
_OPTIONAL_FIELDS: dict[str, object] = {
    "confidence": None,
    "strata": [],
    "by_swarm_size": False,
    "swarm_fdr": None,
}


def _is_number(value: object) -> bool:
    return not isinstance(value, bool) and isinstance(value, int | float | np.integer | np.floating)


def _check_choice(name: str, value: object, choices: tuple[str, ...] | list[str]) -> str:
    if not isinstance(value, str) or value not in choices:
        raise ConfigurationError(f"{name}: expected one of {', '.join(choices)}, got {value!r}")
    return value


def _check_scores(
    name: str, scores: ArrayLike, error: type[InputError] = InputError
) -> NDArray[np.float64]:
    try:
        values = np.asarray(scores, dtype=np.float64)
    except (TypeError, ValueError) as reason:
        raise error(f"{name}: expected numbers of shape (n,): {reason}") from None
    if values.ndim != 1:
        raise error(f"{name}: expected shape (n,), got {values.shape}")
    if not np.all(np.isfinite(values)):
        raise error(f"{name}: contains NaN or inf; give one finite score per tuning robot")
    return values


def _rank(n: int, fpr: float, confidence: float | None = None) -> int:
    """The largest k <= n with k / (n + 1) <= fpr, evaluated in float64 as the p-values are;
    with ``confidence``, the largest such k whose realised rate, Beta(k, n + 1 − k), is at most
    ``fpr`` with probability >= ``confidence``."""
    k = min(math.floor(fpr * (n + 1)), n)
    while k < n and (k + 1) / (n + 1) <= fpr:
        k += 1
    while k > 0 and k / (n + 1) > fpr:
        k -= 1
    if confidence is None or k == 0:
        return k
    ranks = np.arange(1, k + 1)
    held = ranks[stats.beta.cdf(fpr, ranks, n + 1 - ranks) >= confidence]
    return int(held.max()) if held.size else 0


def conformal_threshold(scores: ArrayLike, fpr: float, confidence: float | None = None) -> float:
    """The split-conformal threshold h: P(S < h) <= fpr for a new score S exchangeable with these.

    h is the k-th smallest score, k = floor(fpr (n + 1)) (as float64 evaluates k / (n + 1) <= fpr,
    so that it agrees with :func:`calibrated_p_values`); ties are fine, the flag is strict.
    Proof: S < h means fewer than k of the n scores are <= S, so S is among the k smallest of
    the n + 1 exchangeable scores (ties broken at random), which has probability k/(n+1) <= fpr.
    For continuous scores P(S < h) = k/(n+1) > fpr − 1/(n+1): the bound is tight.

    That probability is an average over tuning sets. Given the tuning set, the realised rate
    F(h) of continuous scores is the k-th smallest of n uniforms, Beta(k, n + 1 − k); with
    ``confidence`` k is the largest rank with P(F(h) <= fpr) >= ``confidence``, so that the rate
    this one threshold realises exceeds ``fpr`` with probability at most ``1 − confidence``
    (robots independent; robots of one run are not quite, so count on it loosely).

    Args:
        scores: (n,) float64, one score per normal tuning robot (lower = more anomalous).
        fpr: target false-positive rate in (0, 1).
        confidence: None (the rate holds on average), or a probability in (0, 1).

    Returns:
        h, one of the scores; −inf (never flag) when k = 0, i.e. the tuning set is too small
        for the rate: fewer than ceil(1/fpr) − 1 scores (more with ``confidence``).

    Raises:
        InputError: ``scores`` not 1-D or not finite.
        ConfigurationError: ``fpr`` or ``confidence`` not in (0, 1).

    Example:
        >>> conformal_threshold([3.0, 1.0, 2.0, 2.0, 5.0, 4.0, 0.0, 6.0, 7.0], fpr=0.2)
        1.0
        >>> conformal_threshold([3.0, 1.0], fpr=0.2)
        -inf
        >>> conformal_threshold(np.arange(1000.0), fpr=0.05), conformal_threshold(
        ...     np.arange(1000.0), fpr=0.05, confidence=0.9)
        (49.0, 40.0)
    """
    values = np.sort(_check_scores("scores", scores))
    fpr = check_probability("fpr", fpr)
    if confidence is not None:
        confidence = check_probability("confidence", confidence)
    k = _rank(values.size, fpr, confidence)
    return float(values[k - 1]) if k > 0 else -math.inf


def calibrated_p_values(statistic: ArrayLike, tuning_scores: ArrayLike) -> NDArray[np.float64]:
    """Conformal p-values p = (1 + #{tuning scores <= s}) / (n + 1) of each statistic s.

    For a new normal robot, exchangeable with the n tuning robots, P(p <= α) <= α for every α;
    p <= fpr exactly where s < :func:`conformal_threshold` (tuning_scores, fpr).

    Args:
        statistic: any shape, float64, on the scale of the tuning scores; NaN = no decision.
        tuning_scores: (n,) float64, one score per normal tuning robot.

    Returns:
        The shape of ``statistic``, float64 probabilities in [1/(n+1), 1]; NaN where it is NaN.

    Raises:
        InputError: ``tuning_scores`` not 1-D or not finite, ``statistic`` not numeric.

    Example:
        >>> calibrated_p_values([[0.5, 2.0, float("nan")]], [1.0, 2.0, 3.0]).tolist()
        [[0.25, 0.75, nan]]
    """
    reference = np.sort(_check_scores("tuning_scores", tuning_scores))
    try:
        values = np.asarray(statistic, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise InputError(f"statistic: expected numbers: {error}") from None
    at_or_below = np.searchsorted(reference, values, side="right")
    p = (1.0 + at_or_below) / (reference.size + 1.0)
    return np.where(np.isnan(values), np.nan, p)


def at_last_action(values: NDArray, valid: NDArray[np.bool_], fill: object) -> NDArray:
    """(N,): each robot's value at its last valid step; ``fill`` for a robot without actions."""
    last = valid.sum(axis=1) - 1
    result = np.full(values.shape[0], fill, dtype=values.dtype)
    has = last >= 0
    result[has] = values[np.flatnonzero(has), last[has]]
    return result


def first_flag_steps(flags: NDArray[np.bool_]) -> NDArray[np.int64]:
    """(N,) int64: the first step of each row of (N, T) ``flags`` that is True; −1 if none."""
    return np.where(flags.any(axis=1), flags.argmax(axis=1), -1).astype(np.int64)


class SwarmFdrWarning(UserWarning):
    """Decisions by Benjamini–Hochberg (``swarm_fdr``) on swarms too large for them to flag a
    lone robot at the calibration's finest p-value, 1 / (tuning robots + 1)."""


def swarm_flags(
    p_values: ArrayLike, hypotheses: ArrayLike, swarms: ArrayLike, fdr: float
) -> NDArray[np.bool_]:
    """Benjamini–Hochberg across the robots of each swarm, at every step at once.

    At step t the robots of a swarm that are tested then (``hypotheses``) are m hypotheses;
    with their p-values sorted, p₍₁₎ <= ... <= p₍ₘ₎, the k smallest are rejected for the
    largest k with p₍ₖ₎ <= k·fdr/m. For independent or positively dependent p-values (conformal
    ones of one calibration are), the expected share of true hypotheses among the rejected is
    at most fdr·m₀/m.

    Args:
        p_values: (robots, steps) float64; NaN counts as 1 (a robot not yet decided on).
        hypotheses: (robots, steps) bool, the robot is tested at that step.
        swarms: (robots,) a key per robot naming its swarm.
        fdr: the level, in (0, 1).

    Returns:
        (robots, steps) bool, rejected (flagged).

    Example:
        >>> p = [[0.001], [0.02], [0.06], [0.5]]
        >>> swarm_flags(p, np.ones((4, 1), bool), [0, 0, 0, 0], 0.1)[:, 0].tolist()
        [True, True, True, False]
        >>> swarm_flags(p, np.ones((4, 1), bool), [0, 0, 1, 1], 0.1)[:, 0].tolist()
        [True, True, False, False]
    """
    fdr = check_probability("fdr", fdr)
    p = np.asarray(p_values, dtype=np.float64)
    tested = np.asarray(hypotheses, dtype=bool)
    keys = np.asarray(swarms)
    if p.ndim != 2 or tested.shape != p.shape or keys.shape != p.shape[:1]:
        raise InputError(
            f"p_values {p.shape}, hypotheses {tested.shape} and swarms {keys.shape}: expected "
            "(robots, steps), the same, and (robots,)"
        )
    p = np.where(tested, np.nan_to_num(p, nan=1.0), np.inf)
    flags = np.zeros(p.shape, dtype=bool)
    _, swarm_of, robots = np.unique(keys, return_inverse=True, return_counts=True)
    by_swarm = np.argsort(swarm_of.reshape(-1), kind="stable")
    for rows in np.split(by_swarm, np.cumsum(robots)[:-1]):
        ranked = np.sort(p[rows], axis=0)
        tests = tested[rows].sum(axis=0)
        rank = np.arange(1, len(rows) + 1)[:, None]
        passing = ranked <= rank * fdr / np.maximum(tests, 1)
        deepest = np.where(passing.any(axis=0), len(rows) - np.argmax(passing[::-1], axis=0), 0)
        cutoff = np.where(
            deepest > 0, ranked[np.maximum(deepest - 1, 0), np.arange(p.shape[1])], -np.inf
        )
        flags[rows] = p[rows] <= cutoff
    return flags


def robot_scores(
    statistic: NDArray[np.float64], valid: NDArray[np.bool_], mode: str
) -> NDArray[np.float64]:
    """(N,) float64: each robot's score in ``mode``, NaN for a robot never decided on."""
    if mode == "final":
        return at_last_action(statistic, valid, np.nan)
    worst = np.min(np.where(np.isnan(statistic), np.inf, statistic), axis=1, initial=np.inf)
    return np.where(worst == np.inf, np.nan, worst)


@dataclass(frozen=True, eq=False)
class Stratum:
    """One kind of tuning robot (a swarm-size band of one tuning dataset, say), the scores of
    its robots and the threshold they alone set.

    Attributes:
        name: what the robots are, e.g. ``"tune_long/1-20 robots"``.
        threshold: the conformal threshold of ``tuning_scores``; finite.
        tuning_scores: (n,) float64, ascending, one score per robot of the stratum decided on.
        swarm_sizes: None, or (fewest, most) robots of the swarms the stratum stands for (most
            None: no upper bound), e.g. its band; thresholds by swarm size read it.
    """

    name: str
    threshold: float
    tuning_scores: NDArray[np.float64]
    swarm_sizes: tuple[int, int | None] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ConfigurationError(
                f"stratum.name: expected a non-empty string, got {self.name!r}"
            )
        scores = _check_scores(
            f"stratum {self.name!r}: tuning_scores", self.tuning_scores, ConfigurationError
        ).copy()
        if scores.size == 0 or np.any(np.diff(scores) < 0):
            raise ConfigurationError(
                f"stratum {self.name!r}: tuning_scores: expected at least one score, ascending"
            )
        scores.flags.writeable = False
        object.__setattr__(self, "tuning_scores", scores)
        if not (_is_number(self.threshold) and math.isfinite(self.threshold)):
            raise ConfigurationError(
                f"stratum {self.name!r}: threshold: expected a finite number, got "
                f"{self.threshold!r}"
            )
        object.__setattr__(self, "threshold", float(self.threshold))
        if self.swarm_sizes is not None:
            low, high = self.swarm_sizes
            check_count(f"stratum {self.name!r}: swarm_sizes", low)
            if high is not None:
                check_count(f"stratum {self.name!r}: swarm_sizes", high, minimum=int(low))
            object.__setattr__(self, "swarm_sizes", (int(low), None if high is None else int(high)))

    @property
    def robots(self) -> int:
        """Robots of the stratum decided on."""
        return int(self.tuning_scores.size)

    def covers(self, swarm_sizes: NDArray[np.int64]) -> NDArray[np.bool_]:
        """(N,) bool: which of these swarm sizes the stratum stands for (all, without
        ``swarm_sizes``; none of size −1, unknown)."""
        if self.swarm_sizes is None:
            return np.ones(swarm_sizes.shape, dtype=bool)
        low, high = self.swarm_sizes
        return (swarm_sizes >= low) & (True if high is None else swarm_sizes <= high)

    def to_dict(self) -> dict[str, object]:
        """The stratum as plain JSON values."""
        return {
            "name": self.name,
            "threshold": self.threshold,
            "tuning_scores": self.tuning_scores.tolist(),
            "swarm_sizes": None if self.swarm_sizes is None else list(self.swarm_sizes),
        }

    @classmethod
    def from_dict(cls, values: Mapping[str, object]) -> Stratum:
        """The stratum :meth:`to_dict` gave, validated.

        Raises:
            ConfigurationError: a missing or unknown key, or a bad value.
        """
        if not isinstance(values, Mapping):
            raise ConfigurationError(f"strata: expected mappings, got {type(values)}")
        _check_keys("stratum", values, ("name", "threshold", "tuning_scores", "swarm_sizes"))
        sizes = values["swarm_sizes"]
        if sizes is not None and (not isinstance(sizes, list | tuple) or len(sizes) != 2):
            raise ConfigurationError(
                f"stratum {values['name']!r}: swarm_sizes: expected [fewest, most] or null, "
                f"got {sizes!r}"
            )
        return cls(
            name=values["name"],  # type: ignore[arg-type]
            threshold=values["threshold"],  # type: ignore[arg-type]
            tuning_scores=values["tuning_scores"],  # type: ignore[arg-type]
            swarm_sizes=None if sizes is None else tuple(sizes),  # type: ignore[arg-type]
        )


@dataclass(frozen=True, eq=False)
class Calibration:
    """A criterion with its threshold for a false-positive rate, and the scores it came from.

    Made by :func:`calibrate`; stored with :meth:`to_dict`. Equal calibrations have equal
    :meth:`to_dict`. Every method takes per-action log-likelihoods of new robots as the criteria
    do (``log_likelihood: (N, T) float64``, ``valid: (N, T) bool``).

    Attributes:
        criterion: one of :data:`~swarmguard.detection.CRITERIA`, every parameter fixed (the
            naive criterion's ``action_threshold`` is ``threshold``).
        mode: ``"anytime"`` or ``"final"`` (see the module documentation).
        fpr: the false-positive rate in (0, 1) it was calibrated for.
        threshold: a robot is flagged after step t when its statistic is below it; finite.
        tuning_scores: (n,) float64, ascending, one score per tuning robot decided on.
        n_tuning_robots: tuning robots given, those too short to decide on included (>= n).
        binomial_level: None, or the level of the uncalibrated textbook binomial test that set
            ``threshold`` (then ``threshold`` is the next float above it: p-value <= level).
        confidence: None, or the probability that the rate realised stays at most ``fpr``
            (:func:`conformal_threshold`); then robots are flagged below a smaller p-value.
        strata: empty (one kind of tuning robot), or each stratum's own threshold; then
            ``threshold`` is the lowest of them and ``tuning_scores`` are the scores of the
            stratum that set it (see the module documentation).
        by_swarm_size: False: every robot is decided at ``threshold``. True: a robot whose
            swarm size is given is decided at the lowest threshold of the strata that stand for
            its size (:meth:`thresholds`), and its p-value ranks among their scores; a robot of
            unknown size, or of a size no stratum stands for, at ``threshold``.
        swarm_fdr: None: each robot is decided alone, as above, so each normal robot is flagged
            with probability at most ``fpr``. A level q in (0, 1): the robots of one swarm are
            decided together, by Benjamini–Hochberg at level q on their p-values (in anytime
            mode each robot's lowest so far), so that flagged normal robots make up at most a
            share q of a swarm's flags on average (:func:`swarm_flags`); ``threshold`` then
            decides nothing.

    Raises:
        ConfigurationError: a value out of range, or a threshold that does not follow from the
            tuning scores (the conformal threshold, or the binomial level) or from the strata.
    """

    criterion: Criterion
    mode: str
    fpr: float
    threshold: float
    tuning_scores: NDArray[np.float64]
    n_tuning_robots: int
    binomial_level: float | None = None
    confidence: float | None = None
    strata: tuple[Stratum, ...] = ()
    by_swarm_size: bool = False
    swarm_fdr: float | None = None

    def __post_init__(self) -> None:
        if type(self.criterion) not in CRITERIA.values():
            raise ConfigurationError(
                f"criterion: expected one of {', '.join(c.__name__ for c in CRITERIA.values())}, "
                f"got {type(self.criterion).__name__}"
            )
        _check_choice("mode", self.mode, MODES)
        object.__setattr__(self, "fpr", check_probability("fpr", self.fpr))
        scores = _check_scores("tuning_scores", self.tuning_scores, ConfigurationError).copy()
        if scores.size == 0 or np.any(np.diff(scores) < 0):
            raise ConfigurationError("tuning_scores: expected at least one score, ascending")
        scores.flags.writeable = False
        object.__setattr__(self, "tuning_scores", scores)
        check_count("n_tuning_robots", self.n_tuning_robots, minimum=scores.size)
        if not (_is_number(self.threshold) and math.isfinite(self.threshold)):
            raise ConfigurationError(f"threshold: expected a finite number, got {self.threshold!r}")
        object.__setattr__(self, "threshold", float(self.threshold))
        if self.confidence is not None:
            object.__setattr__(self, "confidence", check_probability("confidence", self.confidence))
        if self.swarm_fdr is not None:
            object.__setattr__(self, "swarm_fdr", check_probability("swarm_fdr", self.swarm_fdr))
        if self.binomial_level is None:
            expected = conformal_threshold(scores, self.fpr, self.confidence)
            source = (
                f"the conformal threshold of the tuning scores at fpr={self.fpr}, "
                f"confidence={self.confidence}"
            )
        else:
            if self.confidence is not None:
                raise ConfigurationError(
                    "confidence: the uncalibrated binomial test (binomial_level) has none"
                )
            if not isinstance(self.criterion, BinomialCriterion):
                raise ConfigurationError("binomial_level: only the binomial criterion has one")
            level = check_probability("binomial_level", self.binomial_level)
            object.__setattr__(self, "binomial_level", level)
            expected = float(np.nextafter(level, np.inf))
            source = f"the next float above binomial_level={level}"
        if self.threshold != expected:
            raise ConfigurationError(
                f"threshold: expected {source}, {expected!r}, got {self.threshold!r}"
            )
        self._check_strata()
        criterion = self.criterion
        if isinstance(criterion, NaiveCriterion) and criterion.action_threshold != self.threshold:
            raise ConfigurationError(
                "criterion.action_threshold: the naive criterion flags an action below the "
                f"threshold, so expected {self.threshold!r}, got {criterion.action_threshold!r}"
            )

    def _check_strata(self) -> None:
        strata = tuple(self.strata)
        object.__setattr__(self, "strata", strata)
        if not isinstance(self.by_swarm_size, bool):
            raise ConfigurationError(f"by_swarm_size: expected a bool, got {self.by_swarm_size!r}")
        if self.by_swarm_size and not any(s.swarm_sizes is not None for s in strata):
            raise ConfigurationError(
                "by_swarm_size: needs strata that say the swarm sizes they stand for"
            )
        if not strata:
            return
        if not all(isinstance(stratum, Stratum) for stratum in strata):
            raise ConfigurationError("strata: expected Stratum values")
        if self.binomial_level is not None:
            raise ConfigurationError("strata: the uncalibrated binomial test has one threshold")
        names = [stratum.name for stratum in strata]
        if len(set(names)) != len(names):
            raise ConfigurationError(f"strata: names must differ, got {names}")
        for stratum in strata:
            expected = conformal_threshold(stratum.tuning_scores, self.fpr, self.confidence)
            if stratum.threshold != expected:
                raise ConfigurationError(
                    f"stratum {stratum.name!r}: threshold: expected the conformal threshold of "
                    f"its scores, {expected!r}, got {stratum.threshold!r}"
                )
        binding = min(strata, key=lambda stratum: stratum.threshold)
        if binding.threshold != self.threshold or not np.array_equal(
            binding.tuning_scores, self.tuning_scores
        ):
            raise ConfigurationError(
                f"threshold: expected the lowest stratum threshold, {binding.threshold!r} (of "
                f"{binding.name!r}), with its tuning scores; got {self.threshold!r}"
            )
        if sum(stratum.robots for stratum in strata) > self.n_tuning_robots:
            raise ConfigurationError(
                f"n_tuning_robots: expected at least the strata's "
                f"{sum(s.robots for s in strata)} robots, got {self.n_tuning_robots}"
            )

    def _reference_strata(self, swarm_sizes: ArrayLike | None, robots: int) -> NDArray[np.int64]:
        """(robots,) int64: the index in ``strata`` of the stratum each robot is decided by;
        −1: by ``threshold`` and ``tuning_scores``."""
        chosen = np.full(robots, -1, dtype=np.int64)
        if not self.by_swarm_size or swarm_sizes is None:
            return chosen
        sizes = np.asarray(swarm_sizes, dtype=np.int64)
        if sizes.shape != (robots,):
            raise InputError(
                f"swarm_sizes: expected one swarm size per robot, shape ({robots},), got "
                f"{sizes.shape}"
            )
        lowest = np.full(robots, np.inf)
        for index, stratum in enumerate(self.strata):
            lower = stratum.covers(sizes) & (stratum.threshold < lowest)
            chosen[lower], lowest[lower] = index, stratum.threshold
        return chosen

    def thresholds(self, swarm_sizes: ArrayLike | None, robots: int) -> NDArray[np.float64]:
        """(robots,) float64: the threshold each robot is decided at, given its swarm's size
        (``swarm_sizes``: (robots,) int, −1 unknown; None: all unknown): ``threshold``, or
        with ``by_swarm_size`` the lowest of the strata standing for its size.

        Example:
            >>> rng = np.random.default_rng(0)
            >>> log_p = np.concatenate([rng.normal(size=(40, 3)), rng.normal(size=(40, 3)) + 2])
            >>> calibration = calibrate("mean", log_p, np.ones((80, 3), bool), fpr=0.1,
            ...     strata=["small"] * 40 + ["large"] * 40,
            ...     stratum_sizes={"small": (3, 20), "large": (21, None)}, by_swarm_size=True)
            >>> calibration.thresholds([5, 100, -1], 3).round(2).tolist()
            [-0.62, 1.22, -0.62]
        """
        chosen = self._reference_strata(swarm_sizes, robots)
        thresholds = np.full(robots, self.threshold)
        for index in np.unique(chosen[chosen >= 0]):
            thresholds[chosen == index] = self.strata[index].threshold
        return thresholds

    def p_values_of(
        self, statistic: NDArray[np.float64], swarm_sizes: ArrayLike | None
    ) -> NDArray[np.float64]:
        """(N, T) float64: conformal p-values of a statistic the criterion gave, each robot's
        among the scores of the stratum that decides it (see :meth:`thresholds`)."""
        chosen = self._reference_strata(swarm_sizes, statistic.shape[0])
        p = calibrated_p_values(statistic, self.tuning_scores)
        for index in np.unique(chosen[chosen >= 0]):
            rows = chosen == index
            p[rows] = calibrated_p_values(statistic[rows], self.strata[index].tuning_scores)
        return p

    def flag_level(self, swarm_size: int | None = None) -> float:
        """The conformal p-value at or below which a robot of a swarm of ``swarm_size`` robots
        (None: unknown) is flagged: the largest p-value a statistic below its threshold gets.

        Example:
            >>> rng = np.random.default_rng(0)
            >>> calibration = calibrate("mean", rng.normal(size=(99, 3)), np.ones((99, 3), bool),
            ...     fpr=0.1)
            >>> calibration.flag_level()
            0.1
        """
        sizes = None if swarm_size is None else [swarm_size]
        threshold = self.thresholds(sizes, 1)
        below = np.nextafter(threshold, -np.inf)[:, None]
        return float(self.p_values_of(below, sizes)[0, 0])

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Calibration):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    @property
    def min_actions(self) -> int:
        """Actions a robot needs before it is decided on (the criterion's)."""
        return self.criterion.min_actions

    def statistic(self, log_likelihood: ArrayLike, valid: ArrayLike) -> NDArray[np.float64]:
        """(N, T) float64: the criterion's running statistic; NaN where not decided on."""
        return self.criterion.statistic(log_likelihood, valid)

    def flags(
        self, log_likelihood: ArrayLike, valid: ArrayLike, swarm_sizes: ArrayLike | None = None
    ) -> NDArray[np.bool_]:
        """(N, T) bool: the decision after each step, statistic < threshold (each robot's, from
        ``swarm_sizes``: see :meth:`thresholds`); False if undecided.

        Raises:
            ConfigurationError: a calibration with ``swarm_fdr`` (it decides whole swarms).

        Example:
            >>> calibration = calibrate("mean", [[-1.0] * 3, [0.0] * 3] * 10, [[True] * 3] * 20,
            ...                         mode="final")
            >>> calibration.flags([[-1.5, -2.0, 0.0, 0.0]], [[True] * 4]).tolist()
            [[False, False, True, False]]
        """
        if self.swarm_fdr is not None:
            raise ConfigurationError(
                f"swarm_fdr={self.swarm_fdr}: this calibration decides the robots of a swarm "
                "together, so robot by robot it cannot: use swarmguard.detection.decide with "
                "RobotScores, which say each robot's swarm"
            )
        statistic = self.statistic(log_likelihood, valid)
        return statistic < self.thresholds(swarm_sizes, statistic.shape[0])[:, None]

    def p_values(
        self, log_likelihood: ArrayLike, valid: ArrayLike, swarm_sizes: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """(N, T) float64: conformal p-values of the statistic (among the scores of the stratum
        that decides each robot, with ``by_swarm_size``); <= fpr exactly where flagged (unless
        ``binomial_level`` or ``confidence`` set the threshold: then flags need a smaller
        p-value); NaN where not decided on."""
        return self.p_values_of(self.statistic(log_likelihood, valid), swarm_sizes)

    def first_flag_step(
        self, log_likelihood: ArrayLike, valid: ArrayLike, swarm_sizes: ArrayLike | None = None
    ) -> NDArray[np.int64]:
        """(N,) int64: the first step after which each robot is flagged; −1 if never."""
        return first_flag_steps(self.flags(log_likelihood, valid, swarm_sizes))

    def final_flags(
        self, log_likelihood: ArrayLike, valid: ArrayLike, swarm_sizes: ArrayLike | None = None
    ) -> NDArray[np.bool_]:
        """(N,) bool: the decision after each robot's last action (what ``"final"`` holds)."""
        flags = self.flags(log_likelihood, valid, swarm_sizes)
        return at_last_action(flags, np.asarray(valid), False)

    def ever_flagged(
        self, log_likelihood: ArrayLike, valid: ArrayLike, swarm_sizes: ArrayLike | None = None
    ) -> NDArray[np.bool_]:
        """(N,) bool: flagged after some step of the run (what ``"anytime"`` holds)."""
        return self.flags(log_likelihood, valid, swarm_sizes).any(axis=1)

    def to_dict(self) -> dict:
        """Every field as plain JSON values; the criterion as its name and parameters.

        Example:
            >>> calibration = calibrate("mean", [[0.0, 1.0, 2.0]] * 19, [[True] * 3] * 19)
            >>> Calibration.from_dict(calibration.to_dict()) == calibration
            True
        """
        return {
            "criterion": {
                "name": self.criterion.name,
                **dataclasses.asdict(self.criterion),  # type: ignore[call-overload]
            },
            "mode": self.mode,
            "fpr": self.fpr,
            "threshold": self.threshold,
            "tuning_scores": self.tuning_scores.tolist(),
            "n_tuning_robots": int(self.n_tuning_robots),
            "binomial_level": self.binomial_level,
            "confidence": self.confidence,
            "strata": [stratum.to_dict() for stratum in self.strata],
            "by_swarm_size": self.by_swarm_size,
            "swarm_fdr": self.swarm_fdr,
        }

    @classmethod
    def from_dict(cls, values: Mapping[str, object]) -> Calibration:
        """The calibration :meth:`to_dict` gave, validated.

        Raises:
            ConfigurationError: a missing or unknown key, an unknown criterion (the message lists
                the known ones) or parameter, a value out of range or inconsistent.
        """
        if not isinstance(values, Mapping):
            raise ConfigurationError(f"calibration: expected a mapping, got {type(values)}")
        values = {**_OPTIONAL_FIELDS, **values}
        _check_keys("calibration", values, _FIELDS)
        settings = values["criterion"]
        if not isinstance(settings, Mapping) or "name" not in settings:
            raise ConfigurationError("criterion: expected a mapping with a name and parameters")
        kind = CRITERIA[_check_choice("criterion.name", settings["name"], list(CRITERIA))]
        parameters = {key: value for key, value in settings.items() if key != "name"}
        _check_keys("criterion", parameters, tuple(f.name for f in dataclasses.fields(kind)))
        strata = values["strata"]
        if not isinstance(strata, list | tuple):
            raise ConfigurationError(f"strata: expected a list, got {type(strata)}")
        return cls(
            criterion=kind(**parameters),
            mode=values["mode"],  # type: ignore[arg-type]
            fpr=values["fpr"],  # type: ignore[arg-type]
            threshold=values["threshold"],  # type: ignore[arg-type]
            tuning_scores=values["tuning_scores"],  # type: ignore[arg-type]
            n_tuning_robots=values["n_tuning_robots"],  # type: ignore[arg-type]
            binomial_level=values["binomial_level"],  # type: ignore[arg-type]
            confidence=values["confidence"],  # type: ignore[arg-type]
            strata=tuple(Stratum.from_dict(stratum) for stratum in strata),
            by_swarm_size=values["by_swarm_size"],  # type: ignore[arg-type]
            swarm_fdr=values["swarm_fdr"],  # type: ignore[arg-type]
        )


def _check_keys(name: str, values: Mapping[str, object], known: tuple[str, ...]) -> None:
    unknown = sorted(set(values) - set(known))
    missing = [key for key in known if key not in values]
    if unknown or missing:
        raise ConfigurationError(
            f"{name}: unknown key(s) {unknown}, missing key(s) {missing}; "
            f"expected exactly: {', '.join(known)}"
        )


def _too_small(what: str, count: int, fpr: float, confidence: float | None = None) -> InputError:
    if confidence is not None:
        return InputError(
            f"log_likelihood: {count} {what} cannot hold fpr={fpr} with confidence={confidence} "
            "(no threshold does); give more tuning runs, a larger fpr or a lower confidence"
        )
    return InputError(
        f"log_likelihood: {count} {what} cannot hold fpr={fpr} (no threshold flags with "
        f"probability <= fpr); give at least {math.ceil(1 / fpr) - 1}, or a larger fpr"
    )


def _joint_references(
    values: NDArray[np.float64],
    mask: NDArray[np.bool_],
    mode: str,
    options: dict,
    labels: NDArray[np.str_],
) -> tuple[JointCriterion, NDArray[np.float64], NDArray[np.bool_], NDArray[np.str_]]:
    """The joint criterion with references from the first half of each stratum's tuning robots
    (in the order given), and the other halves, with their labels, to set its threshold on."""
    if values.shape[0] < 4:
        raise InputError(
            f"log_likelihood: the joint criterion needs at least 4 tuning robots (half set its "
            f"references, half its threshold), got {values.shape[0]}"
        )
    in_reference = np.zeros(values.shape[0], dtype=bool)
    for label in dict.fromkeys(labels.tolist()):
        rows = np.flatnonzero(labels == label)
        in_reference[rows[: rows.size // 2]] = True
    references = {}
    reference_values, reference_mask = values[in_reference], mask[in_reference]
    for key, statistic in JointCriterion(**options).parts(reference_values, reference_mask).items():
        scores = robot_scores(statistic, reference_mask, mode)
        references[key] = scores[~np.isnan(scores)]
        if references[key].size == 0:
            raise InputError(
                "log_likelihood: no reference robot of the joint criterion has enough actions; "
                "give longer runs or a smaller min_actions"
            )
    rest = ~in_reference
    return JointCriterion(**references, **options), values[rest], mask[rest], labels[rest]


def _check_strata_labels(strata: ArrayLike | None, robots: int) -> NDArray[np.str_]:
    """(robots,) str: each tuning robot's stratum; all one (empty name) without strata."""
    if strata is None:
        return np.full(robots, "", dtype=object).astype(str)
    labels = np.asarray(strata)
    if labels.shape != (robots,):
        raise InputError(
            f"strata: expected one label per tuning robot, shape ({robots},), got {labels.shape}"
        )
    labels = labels.astype(str)
    if (labels == "").any():
        raise InputError("strata: a label is empty; name every stratum")
    return labels


def _stratified_threshold(
    scores: NDArray[np.float64],
    labels: NDArray[np.str_],
    fpr: float,
    confidence: float | None,
    stratum_sizes: Mapping[str, tuple[int, int | None]],
) -> tuple[float, NDArray[np.float64], tuple[Stratum, ...]]:
    """The lowest of the strata's conformal thresholds, the scores of the stratum that set it
    and every stratum (none for a single unnamed one)."""
    strata = []
    for label in dict.fromkeys(labels.tolist()):
        stratum_scores = np.sort(scores[labels == label])
        threshold = conformal_threshold(stratum_scores, fpr, confidence)
        if math.isinf(threshold):
            what = (
                f"tuning robots of stratum {label!r} decided on"
                if label
                else "tuning robots decided on"
            )
            raise _too_small(what, stratum_scores.size, fpr, confidence)
        if not label:
            return threshold, stratum_scores, ()
        strata.append(Stratum(label, threshold, stratum_scores, stratum_sizes.get(label)))
    binding = min(strata, key=lambda stratum: stratum.threshold)
    return binding.threshold, np.asarray(binding.tuning_scores), tuple(strata)


def calibrate(
    criterion_name: str,
    log_likelihood: ArrayLike,
    valid: ArrayLike,
    fpr: float = 0.05,
    mode: str = "anytime",
    min_actions: int | None = None,
    binomial_level: float | None = None,
    confidence: float | None = None,
    window: int | None = None,
    references: JointCriterion | None = None,
    strata: ArrayLike | None = None,
    stratum_sizes: Mapping[str, tuple[int, int | None]] | None = None,
    by_swarm_size: bool = False,
) -> Calibration:
    """Calibrate a criterion on normal tuning robots (held out from training) for ``fpr``.

    Each tuning robot gives one score (its worst statistic in ``"anytime"`` mode, its last in
    ``"final"``), and the threshold is their :func:`conformal_threshold`. Per criterion:

    - naive: the running minimum's worst value is its last, so both modes give the same
      threshold, the conformal quantile of the robots' minimum log p (not of all single
      actions as in the reference, which holds the rate per action, not per robot);
    - mean: the running mean of log p;
    - joint: the running minimum and the running mean at once (:class:`~swarmguard.detection.
      JointCriterion`): the first half of the tuning robots (in the order given, i.e. by run)
      sets each part's reference scores, the second half the conformal threshold on the
      smaller p-value, so the bound is exact for the second half;
    - binomial: two levels. An action is improbable below the conformal ``fpr``-quantile of all
      valid tuning log p, and ``action_rate = fpr``; the threshold on the test's p-value is then
      calibrated like the others, which holds ``fpr`` (the uncalibrated test does not: SPEC §9,
      11 % at 5 %). Both levels use the same robots: the action quantile from thousands of
      actions adds a small error to the exact bound. With ``binomial_level`` the textbook test
      is used instead: flag when the p-value is <= ``binomial_level``, uncalibrated.

    Args:
        criterion_name: ``"naive"``, ``"mean"``, ``"binomial"`` or ``"joint"``.
        log_likelihood: (N, T) float64, log-likelihood of each tuning robot's actions.
        valid: (N, T) bool, True where robot n has an action at step t (a prefix of each row).
        fpr: target false-positive rate per robot, in (0, 1).
        mode: ``"anytime"`` or ``"final"``.
        min_actions: actions before a robot is decided on; None = the criterion's default
            (naive 1, mean 3, binomial 1, joint 3 for its mean part).
        binomial_level: binomial criterion only: the textbook test's level in (0, 1).
        confidence: None: the rate holds on average over tuning sets; a probability in (0, 1):
            the rate this calibration realises exceeds ``fpr`` with at most ``1 − confidence``
            (a lower threshold; :func:`conformal_threshold`).
        window: joint criterion only: actions of its recent mean (None: its default, 3; 0: no
            recent mean).
        references: joint criterion only: a calibrated joint criterion whose references to keep
            (e.g. from many simulated runs), so that every tuning robot sets the threshold
            (e.g. a lab's few real ones); its options are kept too.
        strata: None, or (N,) str, each tuning robot's stratum (e.g. its swarm-size band): each
            stratum sets its own threshold and the lowest is kept, so that the rate holds in
            every stratum (:class:`Stratum`); the joint criterion's references come from the
            first half of each stratum's robots.
        stratum_sizes: the swarm sizes (fewest, most; most None: unbounded) each stratum, by
            label, stands for (e.g. its band).
        by_swarm_size: decide each robot at the lowest threshold of the strata standing for
            its swarm's size, not at the lowest of all (:meth:`Calibration.thresholds`).

    Returns:
        The calibration; robots too short to decide on count in ``n_tuning_robots`` only.

    Raises:
        ConfigurationError: an unknown criterion or mode (the message lists the known ones),
            ``fpr``, ``binomial_level`` or ``confidence`` not in (0, 1), ``binomial_level`` for
            another criterion or with ``confidence``.
        InputError: bad arrays (see :func:`~swarmguard.detection.check_log_likelihood`), no
            tuning robot decided on, or too few for ``fpr`` (fewer than ceil(1/fpr) − 1; per
            stratum with ``strata``), or labels not one per robot.

    Example:
        >>> robots = np.linspace(-1.0, 1.0, 19)[:, None] * np.ones((19, 3))  # 19 constant runs
        >>> calibration = calibrate("mean", robots, np.ones((19, 3), bool), fpr=0.05)
        >>> calibration.threshold, calibration.n_tuning_robots
        (-1.0, 19)
        >>> new = [[-2.0, -2.0, -2.0], [0.5, 0.5, 0.5]]
        >>> calibration.ever_flagged(new, [[True] * 3] * 2).tolist()
        [True, False]
        >>> calibration.p_values(new, [[True] * 3] * 2)[:, -1].tolist()
        [0.05, 0.75]
        >>> # the same robots as two strata: each sets its own threshold, the lowest is kept
        >>> halves = ["low"] * 10 + ["high"] * 9
        >>> stratified = calibrate("mean", robots, np.ones((19, 3), bool), fpr=0.1, strata=halves)
        >>> [(s.name, s.robots, round(s.threshold, 3)) for s in stratified.strata]
        [('low', 10, -1.0), ('high', 9, 0.111)]
        >>> stratified.threshold, stratified.tuning_scores.size
        (-1.0, 10)
    """
    name = _check_choice("criterion_name", criterion_name, list(CRITERIA))
    _check_choice("mode", mode, MODES)
    fpr = check_probability("fpr", fpr)
    if binomial_level is not None:
        if name != "binomial":
            raise ConfigurationError(
                f"binomial_level: only the binomial criterion has one, got criterion {name!r}"
            )
        binomial_level = check_probability("binomial_level", binomial_level)
        if confidence is not None:
            raise ConfigurationError(
                "confidence: the uncalibrated binomial test (binomial_level) has none"
            )
    if confidence is not None:
        confidence = check_probability("confidence", confidence)
    values, mask = check_log_likelihood(log_likelihood, valid)
    labels = _check_strata_labels(strata, values.shape[0])
    options: dict[str, int] = {} if min_actions is None else {"min_actions": min_actions}
    if references is not None and (name != "joint" or not isinstance(references, JointCriterion)):
        raise ConfigurationError(
            f"references: only a joint criterion's, for the joint criterion; got {references!r} "
            f"for criterion {name!r}"
        )
    if window is not None:
        if name != "joint":
            raise ConfigurationError(
                f"window: only the joint criterion has one, got criterion {name!r}"
            )
        options["window"] = window
    if name == "binomial":
        action_threshold = conformal_threshold(values[mask], fpr)
        if math.isinf(action_threshold):
            raise _too_small("tuning actions", int(mask.sum()), fpr)
        criterion: Criterion = BinomialCriterion(action_threshold, fpr, **options)
    elif name == "joint" and references is not None:
        if options:
            raise ConfigurationError(
                "references: the joint criterion's options come with its references; give "
                "neither min_actions nor window"
            )
        criterion = references
    elif name == "joint":
        criterion, values, mask, labels = _joint_references(values, mask, mode, options, labels)
    else:
        criterion = CRITERIA[name](**options)  # type: ignore[call-arg]
    scores = robot_scores(criterion.statistic(values, mask), mask, mode)
    decided = ~np.isnan(scores)
    scores, labels = scores[decided], labels[decided]
    if scores.size == 0:
        raise InputError(
            f"log_likelihood: no tuning robot has the {criterion.min_actions} action(s) needed "
            "for a decision; give longer runs or a smaller min_actions"
        )
    stratum_thresholds: tuple[Stratum, ...] = ()
    if binomial_level is not None:
        if strata is not None:
            raise ConfigurationError("strata: the uncalibrated binomial test has one threshold")
        threshold = float(np.nextafter(binomial_level, np.inf))
        scores = np.sort(scores)
    else:
        threshold, scores, stratum_thresholds = _stratified_threshold(
            scores, labels, fpr, confidence, stratum_sizes or {}
        )
    if name == "naive":
        criterion = NaiveCriterion(threshold, **options)
    return Calibration(
        criterion=criterion,
        mode=mode,
        fpr=fpr,
        threshold=threshold,
        tuning_scores=scores,
        n_tuning_robots=values.shape[0],
        binomial_level=binomial_level,
        confidence=confidence,
        strata=stratum_thresholds,
        by_swarm_size=by_swarm_size,
    )
