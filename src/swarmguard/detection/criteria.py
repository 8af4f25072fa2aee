"""Detection criteria: the running statistic that each decision of SPEC §8 compares to a threshold.

Every criterion reads the same input, a robot's per-action log-likelihoods (higher = more normal):

- ``log_likelihood: (N, T) float64``: log p of robot n's action at step t, a model's
  :meth:`~swarmguard.models.MotionModel.log_score` (finite: the models floor it);
- ``valid: (N, T) bool``: True where robot n has an action at step t. A robot's actions are
  contiguous from step 0 (runs differ in length; padding follows, its values are ignored).

and gives ``(N, T) float64``, the statistic that the decision made after step t uses (actions
0..t only, so it can run online), NaN where no decision is made yet (the step is padding, or the
robot has fewer than ``min_actions`` actions so far). Lower is more anomalous for every criterion:
a robot is flagged at step t when its statistic is below the criterion's threshold
(:mod:`swarmguard.detection.calibration` sets it).

An online detector need not recompute a statistic over a robot's whole record each step: every
criterion here also keeps a :class:`RunningStatistic`, a few numbers per robot (its count, its
minimum, its sum in order, ...) that one more action advances to the statistic after it, the same
to the bit as :meth:`~Criterion.statistic` (the sums add in the order ``np.cumsum`` does).

Example:
    >>> log_p = [[1.0, -2.0, 0.5, 0.0], [0.2, 0.4, 0.0, 0.0]]
    >>> valid = [[True, True, True, True], [True, True, False, False]]
    >>> NaiveCriterion().statistic(log_p, valid).tolist()
    [[1.0, -2.0, -2.0, -2.0], [0.2, 0.2, nan, nan]]
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import bdtrc

from swarmguard.checks import check_count
from swarmguard.errors import ConfigurationError, InputError

__all__ = [
    "CRITERIA",
    "BinomialCriterion",
    "Criterion",
    "JointCriterion",
    "MeanCriterion",
    "NaiveCriterion",
    "RunningStatistic",
    "check_log_likelihood",
    "running_statistic",
]


def check_log_likelihood(
    log_likelihood: ArrayLike, valid: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Validate per-action log-likelihoods and their mask, as every criterion reads them.

    Args:
        log_likelihood: (N, T) float64, log-likelihood of each action (a model's
            ``log_score``); padding may hold anything (NaN included).
        valid: (N, T) bool, True where robot n has an action at step t; each row's True entries
            come first.

    Returns:
        The two arrays as float64 and bool.

    Raises:
        InputError: not 2-D, shapes differ, ``valid`` not boolean or not a prefix in some row,
            NaN or inf at a valid entry.

    Example:
        >>> check_log_likelihood([[0.5, 9.9]], [[True, False]])[1].tolist()
        [[True, False]]
        >>> check_log_likelihood([[0.5, 9.9]], [[False, True]])
        Traceback (most recent call last):
        ...
        swarmguard.errors.InputError: valid: robot 0 has an action at step 1 after padding; \
each robot's actions must be contiguous from step 0 (padding only at the end)
    """
    try:
        values = np.asarray(log_likelihood, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise InputError(f"log_likelihood: expected numbers of shape (N, T): {error}") from None
    mask = np.asarray(valid)
    if values.ndim != 2:
        raise InputError(f"log_likelihood: expected shape (N, T), got {values.shape}")
    if mask.dtype != np.bool_:
        raise InputError(f"valid: expected booleans (N, T), got dtype {mask.dtype}")
    if mask.shape != values.shape:
        raise InputError(
            f"valid: expected the shape of log_likelihood {values.shape}, got {mask.shape}"
        )
    after_padding = mask[:, 1:] & ~mask[:, :-1]
    if after_padding.any():
        robot, step = np.argwhere(after_padding)[0]
        raise InputError(
            f"valid: robot {robot} has an action at step {step + 1} after padding; each robot's "
            "actions must be contiguous from step 0 (padding only at the end)"
        )
    bad = mask & ~np.isfinite(values)
    if bad.any():
        robot, step = np.argwhere(bad)[0]
        raise InputError(
            f"log_likelihood: NaN or inf at robot {robot}, step {step}, a valid action; "
            "floor log densities to a finite value (the models do) or mark the step invalid"
        )
    return values, mask


@runtime_checkable
class Criterion(Protocol):
    """A rule turning per-action log-likelihoods into a running statistic; lower = more anomalous.

    ``name`` identifies the rule (a key of :data:`CRITERIA`); ``min_actions`` is the number of
    actions a robot needs before it is first decided on.
    """

    @property
    def name(self) -> str:
        """The criterion's key in :data:`CRITERIA`."""
        ...

    @property
    def min_actions(self) -> int:
        """Actions a robot needs before the statistic is defined."""
        ...

    def statistic(self, log_likelihood: ArrayLike, valid: ArrayLike) -> NDArray[np.float64]:
        """(N, T) float64: the statistic after each step; NaN where not decidable."""
        ...


def _counts(valid: NDArray[np.bool_]) -> NDArray[np.int64]:
    """(N, T) int64: actions so far, step t included."""
    return np.cumsum(valid, axis=1, dtype=np.int64)


def _decidable(valid: NDArray[np.bool_], counts: NDArray[np.int64], min_actions: int) -> NDArray:
    return valid & (counts >= min_actions)


def _check_threshold(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ConfigurationError(f"{name}: expected a finite log density, got {value!r}")
    if not math.isfinite(value):
        raise ConfigurationError(f"{name}: expected a finite log density, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class NaiveCriterion:
    """Flag a robot once any of its actions has log p below the threshold (SPEC §8, naive).

    The statistic is the running minimum of log p, so "some action so far below h" is
    "statistic < h". The statistic does not use ``action_threshold``: it records the h that
    calibration chose (the same as :attr:`Calibration.threshold
    <swarmguard.detection.Calibration.threshold>`), None before.

    Args:
        action_threshold: log-likelihood, or None while uncalibrated.
        min_actions: actions before the first decision.

    Raises:
        ConfigurationError: a non-finite threshold or ``min_actions`` < 1.

    Example:
        >>> NaiveCriterion().statistic([[0.0, -1.0, 2.0]], [[True, True, True]]).tolist()
        [[0.0, -1.0, -1.0]]
    """

    name: ClassVar[str] = "naive"
    action_threshold: float | None = None
    min_actions: int = 1

    def __post_init__(self) -> None:
        if self.action_threshold is not None:
            threshold = _check_threshold("action_threshold", self.action_threshold)
            object.__setattr__(self, "action_threshold", threshold)
        check_count("min_actions", self.min_actions)

    def statistic(self, log_likelihood: ArrayLike, valid: ArrayLike) -> NDArray[np.float64]:
        """Running minimum of log p.

        Args:
            log_likelihood: (N, T) float64, log-likelihood. valid: (N, T) bool.

        Returns:
            (N, T) float64, log-likelihood; NaN at padding and before ``min_actions``.
        """
        values, mask = check_log_likelihood(log_likelihood, valid)
        running = np.minimum.accumulate(np.where(mask, values, np.inf), axis=1)
        return np.where(_decidable(mask, _counts(mask), self.min_actions), running, np.nan)


@dataclass(frozen=True)
class MeanCriterion:
    """Flag a robot whose mean log p so far is below the threshold (SPEC §8, mean).

    Args:
        min_actions: actions before the first decision (the reference waits for 3).

    Raises:
        ConfigurationError: ``min_actions`` < 1.

    Example:
        >>> MeanCriterion().statistic([[3.0, 0.0, 0.0, -3.0]], [[True] * 4]).tolist()
        [[nan, nan, 1.0, 0.0]]
    """

    name: ClassVar[str] = "mean"
    min_actions: int = 3

    def __post_init__(self) -> None:
        check_count("min_actions", self.min_actions)

    def statistic(self, log_likelihood: ArrayLike, valid: ArrayLike) -> NDArray[np.float64]:
        """Running mean of log p.

        Args:
            log_likelihood: (N, T) float64, log-likelihood. valid: (N, T) bool.

        Returns:
            (N, T) float64, mean log-likelihood; NaN at padding and before ``min_actions``.
        """
        values, mask = check_log_likelihood(log_likelihood, valid)
        counts = _counts(mask)
        mean = np.cumsum(np.where(mask, values, 0.0), axis=1) / np.maximum(counts, 1)
        return np.where(_decidable(mask, counts, self.min_actions), mean, np.nan)


@dataclass(frozen=True)
class BinomialCriterion:
    """Flag a robot with too many improbable actions: a one-sided binomial test (SPEC §8).

    Among the n actions so far, k have log p < ``action_threshold``; under normal motion each
    does so with probability ``action_rate``. The statistic is the test's p-value, the upper
    tail P(K >= k) for K ~ Binomial(n, action_rate), a plain probability in [0, 1] (it rounds
    to 0 for counts beyond ~1e-308, which still flags). The reference uses the point
    probability P(K = k) instead, which is small for every k once n is large.

    Args:
        action_threshold: log-likelihood below which an action counts as improbable.
        action_rate: probability in (0, 1) of an improbable action under normal motion.
        min_actions: actions before the first decision.

    Raises:
        ConfigurationError: a non-finite threshold, a rate outside (0, 1), ``min_actions`` < 1.

    Example:
        >>> criterion = BinomialCriterion(action_threshold=0.0, action_rate=0.1)
        >>> criterion.statistic([[-1.0, 2.0, -1.0]], [[True, True, True]]).round(3).tolist()
        [[0.1, 0.19, 0.028]]
    """

    name: ClassVar[str] = "binomial"
    action_threshold: float
    action_rate: float
    min_actions: int = 1

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "action_threshold", _check_threshold("action_threshold", self.action_threshold)
        )
        rate = self.action_rate
        if (
            isinstance(rate, bool)
            or not isinstance(rate, int | float | np.integer | np.floating)
            or not 0 < rate < 1
        ):
            raise ConfigurationError(f"action_rate: expected a probability in (0, 1), got {rate!r}")
        object.__setattr__(self, "action_rate", float(rate))
        check_count("min_actions", self.min_actions)

    def statistic(self, log_likelihood: ArrayLike, valid: ArrayLike) -> NDArray[np.float64]:
        """Upper-tail binomial p-value of the count of improbable actions so far.

        Args:
            log_likelihood: (N, T) float64, log-likelihood. valid: (N, T) bool.

        Returns:
            (N, T) float64, probability in [0, 1]; NaN at padding and before ``min_actions``.
        """
        values, mask = check_log_likelihood(log_likelihood, valid)
        counts = _counts(mask)
        improbable = np.cumsum(mask & (values < self.action_threshold), axis=1, dtype=np.int64)
        decidable = _decidable(mask, counts, self.min_actions)
        statistic = np.full(values.shape, np.nan)
        # P(K >= k) = P(K > k - 1); bdtrc(-1, n, p) = 1.
        statistic[decidable] = bdtrc(improbable[decidable] - 1, counts[decidable], self.action_rate)
        return statistic


def _reference(name: str, values: object) -> tuple[float, ...]:
    """A sorted tuple of finite reference scores."""
    try:
        scores = np.sort(np.asarray(values, dtype=np.float64).reshape(-1))
    except (TypeError, ValueError) as error:
        raise ConfigurationError(f"{name}: expected numbers: {error}") from None
    if not np.all(np.isfinite(scores)):
        raise ConfigurationError(f"{name}: contains NaN or inf")
    return tuple(scores.tolist())


@dataclass(frozen=True)
class JointCriterion:
    """Flag a robot whose worst action, its mean so far OR its recent mean is improbable.

    A single far-off step (a spoofer's jump), a steady small bias (a Weibull antagonist) and a
    bias that starts late (a sneaky creep, once the swarm has settled) are told apart by
    different statistics: the running minimum of log p, its running mean, and its mean over the
    last ``window`` actions. Each is turned into a p-value against reference scores — one per
    reference normal robot, its worst value of that statistic over its run; beyond every
    reference, the smallest p-value times the likelihood ratio to the most extreme one, so that
    the most anomalous robots are still ranked — and the statistic is the smallest of the
    p-values, so any kind of anomaly counts, on one scale. The first
    ``skip_actions`` actions of a robot are left out of all (a real robot's first step, from
    rest, is its roughest: SPEC §11). :func:`~swarmguard.detection.calibrate` takes the
    references from one half of the tuning robots and the threshold from the other half, so the
    threshold is an exact split-conformal one for the statistic the references fix.

    Args:
        minimum_reference: reference robots' worst running minimum of log p (empty: uncalibrated).
        mean_reference: reference robots' worst running mean of log p (empty: uncalibrated).
        window_reference: reference robots' worst mean over ``window`` actions (empty: none, or
            uncalibrated).
        skip_actions: first actions of each robot left out.
        min_actions: actions (after the skipped ones) before the mean takes part; the minimum
            takes part from the first, the recent mean from ``window`` actions.
        window: actions of the recent mean; 0: no recent mean.

    Raises:
        ConfigurationError: non-finite references, ``skip_actions`` < 0, ``min_actions`` < 1,
            ``window`` < 0.

    Example:
        >>> criterion = JointCriterion([-5.0, -1.0, 0.0, 1.0], [0.0, 1.0, 2.0, 3.0], skip_actions=0,
        ...                            min_actions=2, window=0)
        >>> criterion.statistic([[2.0, 2.0, -3.0]], [[True] * 3]).tolist()
        [[1.0, 0.8, 0.4]]
        >>> # beyond every reference: the likelihood ratio to the most extreme one, e^(-9 + 5) / 5
        >>> round(float(criterion.statistic([[2.0, 2.0, -9.0]], [[True] * 3])[0, 2]), 5)
        0.00366
    """

    name: ClassVar[str] = "joint"
    minimum_reference: tuple[float, ...] = ()
    mean_reference: tuple[float, ...] = ()
    window_reference: tuple[float, ...] = ()
    skip_actions: int = 1
    min_actions: int = 3
    window: int = 3

    def __post_init__(self) -> None:
        for name in ("minimum_reference", "mean_reference", "window_reference"):
            object.__setattr__(self, name, _reference(name, getattr(self, name)))
        check_count("skip_actions", self.skip_actions, minimum=0)
        check_count("min_actions", self.min_actions)
        check_count("window", self.window, minimum=0)

    def parts(self, log_likelihood: ArrayLike, valid: ArrayLike) -> dict[str, NDArray[np.float64]]:
        """Each part's (N, T) running statistic, the skipped actions left out, by the name of its
        reference (``minimum_reference``, ``mean_reference``, and ``window_reference`` if
        ``window``); NaN where a part is not decided on."""
        values, mask = check_log_likelihood(log_likelihood, valid)
        skip = self.skip_actions
        names = ["minimum_reference", "mean_reference"] + (
            ["window_reference"] if self.window else []
        )
        parts = {name: np.full(values.shape, np.nan) for name in names}
        if values.shape[1] > skip:
            kept, kept_mask = values[:, skip:], mask[:, skip:]
            parts["minimum_reference"][:, skip:] = NaiveCriterion().statistic(kept, kept_mask)
            parts["mean_reference"][:, skip:] = MeanCriterion(self.min_actions).statistic(
                kept, kept_mask
            )
            if self.window:
                parts["window_reference"][:, skip:] = _recent_mean(kept, kept_mask, self.window)
        return parts

    def statistic(self, log_likelihood: ArrayLike, valid: ArrayLike) -> NDArray[np.float64]:
        """The smallest p-value of the parts.

        Args:
            log_likelihood: (N, T) float64, log-likelihood. valid: (N, T) bool.

        Returns:
            (N, T) float64, probability in (0, 1]; NaN at padding and the skipped actions.

        Raises:
            ConfigurationError: the criterion has no references yet (calibrate it).
        """
        return self.smallest_p_value(self.parts(log_likelihood, valid))

    def smallest_p_value(self, parts: dict[str, NDArray[np.float64]]) -> NDArray[np.float64]:
        """The statistic from its parts' values (as :meth:`parts` gives them, any shape): the
        smallest of their p-values against the references; NaN where every part is NaN.

        Raises:
            ConfigurationError: the criterion has no references yet (calibrate it).
        """
        if not all(getattr(self, name) for name in parts):
            raise ConfigurationError(
                "joint criterion: no reference scores; calibrate it (swarmguard calibrate "
                "--criterion joint) before deciding"
            )
        return np.fmin.reduce(
            [_reference_p_values(part, getattr(self, name)) for name, part in parts.items()]
        )


def _recent_mean(
    values: NDArray[np.float64], mask: NDArray[np.bool_], window: int
) -> NDArray[np.float64]:
    """(N, T) mean of the last ``window`` valid actions; NaN before ``window`` actions."""
    sums = np.cumsum(np.where(mask, values, 0.0), axis=1)
    earlier = np.zeros_like(sums)
    earlier[:, window:] = sums[:, :-window]
    mean = (sums - earlier) / window
    return np.where(mask & (_counts(mask) >= window), mean, np.nan)


def _reference_p_values(statistic: NDArray[np.float64], reference: tuple[float, ...]) -> NDArray:
    """(1 + #{reference <= s}) / (n + 1) of each statistic s (a log-likelihood); below every
    reference, 1 / (n + 1) · exp(s − min(reference)), so that robots beyond all references are
    still ranked (a likelihood ratio to the most extreme reference); NaN where s is NaN."""
    scores = np.asarray(reference)
    p = (1.0 + np.searchsorted(scores, statistic, side="right")) / (scores.size + 1.0)
    beyond = np.exp(np.minimum(statistic - scores[0], 0.0)) / (scores.size + 1.0)
    p = np.where(statistic < scores[0], beyond, p)
    return np.where(np.isnan(statistic), np.nan, p)


#: Every criterion by its name.
CRITERIA: dict[
    str,
    type[NaiveCriterion] | type[MeanCriterion] | type[BinomialCriterion] | type[JointCriterion],
] = {
    "naive": NaiveCriterion,
    "mean": MeanCriterion,
    "binomial": BinomialCriterion,
    "joint": JointCriterion,
}


@dataclass
class RunningStatistic:
    """A criterion's statistic kept up to date one action at a time, for R robots.

    ``memory`` is (R, W) float64 (counts are exact as floats), in the layout of the criterion's
    :func:`running_statistic`; :meth:`advance` reads and updates the rows it is given.

    Example:
        >>> running = running_statistic(MeanCriterion(min_actions=2), robots=2)
        >>> [running.advance(np.arange(2), np.array(step)).tolist() for step in ([1.0, 4.0],
        ...  [3.0, 0.0])]
        [[nan, nan], [2.0, 2.0]]
    """

    criterion: NaiveCriterion | MeanCriterion | BinomialCriterion | JointCriterion
    memory: NDArray[np.float64]

    def advance(self, rows: NDArray[np.int64], log_likelihood: NDArray[np.float64]) -> NDArray:
        """Add one action to each of ``rows`` (distinct): (R',) log-likelihoods → (R',) the
        statistic after it (NaN while undecided), as :meth:`~Criterion.statistic` gives at that
        action."""
        memory = self.memory[rows]
        statistic = _ADVANCE[type(self.criterion)](self.criterion, memory, log_likelihood)
        self.memory[rows] = memory
        return statistic

    def grow(self, kept: NDArray[np.int64], robots: int) -> None:
        """Make room for ``robots`` rows, the present ones moving to rows ``kept``, the new ones
        fresh (no action yet)."""
        grown = np.tile(_fresh_memory(self.criterion), (robots, 1))
        grown[kept] = self.memory
        self.memory = grown


def running_statistic(criterion: Criterion, robots: int) -> RunningStatistic | None:
    """A :class:`RunningStatistic` of ``criterion`` for ``robots`` robots with no action yet;
    None for a criterion of another kind (a caller then recomputes :meth:`~Criterion.statistic`
    over each record).

    Example:
        >>> running_statistic(NaiveCriterion(), robots=3).memory.shape
        (3, 2)
    """
    if type(criterion) not in _ADVANCE:
        return None
    return RunningStatistic(criterion, np.tile(_fresh_memory(criterion), (robots, 1)))  # type: ignore[arg-type]


def _fresh_memory(criterion: Criterion) -> NDArray[np.float64]:
    """(W,) a robot's memory before its first action: counts and sums 0, its minimum +inf."""
    if isinstance(criterion, NaiveCriterion):
        return np.array([0.0, np.inf])  # actions, minimum
    if isinstance(criterion, JointCriterion):  # actions, kept, minimum, sum, last sums (ring)
        return np.concatenate([[0.0, 0.0, np.inf, 0.0], np.zeros(criterion.window)])
    return np.zeros(2)  # mean: actions, sum; binomial: actions, improbable ones


def _advance_naive(
    criterion: NaiveCriterion, memory: NDArray[np.float64], values: NDArray[np.float64]
) -> NDArray[np.float64]:
    memory[:, 0] += 1
    memory[:, 1] = np.minimum(memory[:, 1], values)
    return np.where(memory[:, 0] >= criterion.min_actions, memory[:, 1], np.nan)


def _advance_mean(
    criterion: MeanCriterion, memory: NDArray[np.float64], values: NDArray[np.float64]
) -> NDArray[np.float64]:
    memory[:, 0] += 1
    memory[:, 1] += values
    return np.where(memory[:, 0] >= criterion.min_actions, memory[:, 1] / memory[:, 0], np.nan)


def _advance_binomial(
    criterion: BinomialCriterion, memory: NDArray[np.float64], values: NDArray[np.float64]
) -> NDArray[np.float64]:
    memory[:, 0] += 1
    memory[:, 1] += values < criterion.action_threshold
    counts, improbable = memory[:, 0].astype(np.int64), memory[:, 1].astype(np.int64)
    decidable = counts >= criterion.min_actions
    statistic = np.full(len(values), np.nan)
    statistic[decidable] = bdtrc(
        improbable[decidable] - 1, counts[decidable], criterion.action_rate
    )
    return statistic


def _advance_joint(
    criterion: JointCriterion, memory: NDArray[np.float64], values: NDArray[np.float64]
) -> NDArray[np.float64]:
    memory[:, 0] += 1
    kept = memory[:, 0] > criterion.skip_actions
    memory[kept, 1] += 1
    memory[kept, 2] = np.minimum(memory[kept, 2], values[kept])
    memory[kept, 3] += values[kept]
    count = memory[:, 1]
    parts = {
        "minimum_reference": np.where(kept, memory[:, 2], np.nan),
        "mean_reference": np.where(
            kept & (count >= criterion.min_actions), memory[:, 3] / np.maximum(count, 1), np.nan
        ),
    }
    if criterion.window:
        slot = 4 + (count.astype(np.int64) % criterion.window)
        rows = np.flatnonzero(kept)
        earlier = memory[rows, slot[rows]]  # the sum `window` kept actions ago (0 before)
        memory[rows, slot[rows]] = memory[rows, 3]
        recent = np.full(len(values), np.nan)
        recent[rows] = (memory[rows, 3] - earlier) / criterion.window
        parts["window_reference"] = np.where(count >= criterion.window, recent, np.nan)
    return criterion.smallest_p_value(parts)


#: How each kind of criterion advances its memory by one action.
_ADVANCE = {
    NaiveCriterion: _advance_naive,
    MeanCriterion: _advance_mean,
    BinomialCriterion: _advance_binomial,
    JointCriterion: _advance_joint,
}
