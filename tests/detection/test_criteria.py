"""Criteria: hand-computed statistics, the loop definition, causality and input errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.stats import binom

from swarmguard.detection import (
    CRITERIA,
    BinomialCriterion,
    Criterion,
    JointCriterion,
    MeanCriterion,
    NaiveCriterion,
    calibrate,
    running_statistic,
)
from swarmguard.errors import ConfigurationError, InputError

NAN = math.nan

# Two robots, four steps; the second has two actions, then padding (whose values are ignored).
LOG_P = np.array([[1.0, -2.0, 0.5, -3.0], [0.2, 0.4, NAN, 99.0]])
VALID = np.array([[True, True, True, True], [True, True, False, False]])


def test_naive_is_the_running_minimum() -> None:
    expected = [[1.0, -2.0, -2.0, -3.0], [0.2, 0.2, NAN, NAN]]
    np.testing.assert_array_equal(NaiveCriterion().statistic(LOG_P, VALID), expected)
    later = NaiveCriterion(min_actions=2).statistic(LOG_P, VALID)
    np.testing.assert_array_equal(later, [[NAN, -2.0, -2.0, -3.0], [NAN, 0.2, NAN, NAN]])


def test_mean_waits_for_three_actions() -> None:
    expected = [[NAN, NAN, -0.5 / 3, -3.5 / 4], [NAN, NAN, NAN, NAN]]
    np.testing.assert_allclose(MeanCriterion().statistic(LOG_P, VALID), expected, rtol=1e-15)
    first = MeanCriterion(min_actions=1).statistic(LOG_P, VALID)
    np.testing.assert_allclose(first, [[1.0, -0.5, -0.5 / 3, -3.5 / 4], [0.2, 0.3, NAN, NAN]])


def test_binomial_is_the_upper_tail_not_the_point_probability() -> None:
    criterion = BinomialCriterion(action_threshold=0.0, action_rate=0.1)
    statistic = criterion.statistic(LOG_P, VALID)
    # robot 0: improbable (log p < 0) at steps 1 and 3: (n, k) = (1, 0), (2, 1), (3, 1), (4, 2).
    # P(K >= 0) = 1; P(K >= 1; n) = 1 − 0.9^n; P(K >= 2; 4) = 1 − 0.9^4 − 4·0.1·0.9^3 = 0.0523.
    expected = [[1.0, 0.19, 0.271, 0.0523], [1.0, 1.0, NAN, NAN]]
    np.testing.assert_allclose(statistic, expected, rtol=1e-12)
    # n = 3, k = 2, p = 0.1: P(K >= 2) = 3·0.01·0.9 + 0.001 = 0.028; the reference's pmf: 0.027.
    three = criterion.statistic([[-1.0, 1.0, -1.0]], [[True, True, True]])[0, 2]
    assert math.isclose(three, 0.028, rel_tol=1e-12)
    assert math.isclose(binom.pmf(2, 3, 0.1), 0.027, rel_tol=1e-12)


def test_the_tail_does_not_flag_a_robot_with_the_expected_count() -> None:
    # 2000 actions, exactly the expected 5 % improbable: the pmf is small (the reference would
    # flag at 5 %), the tail is about one half.
    n, k = 2000, 100
    log_p = np.where(np.arange(n) < k, -1.0, 1.0)[None, :]
    criterion = BinomialCriterion(action_threshold=0.0, action_rate=0.05)
    tail = criterion.statistic(log_p, np.ones((1, n), bool))[0, -1]
    assert binom.pmf(k, n, 0.05) < 0.05 < 0.4 < tail < 0.6
    assert math.isclose(tail, binom.sf(k - 1, n, 0.05), rel_tol=1e-10)


def reference_statistic(criterion: Criterion, log_p: np.ndarray, lengths: list[int]) -> np.ndarray:
    """The definition, one robot and one step at a time."""
    result = np.full(log_p.shape, NAN)
    for robot, length in enumerate(lengths):
        for step in range(criterion.min_actions - 1, length):
            seen = log_p[robot, : step + 1]
            if isinstance(criterion, NaiveCriterion):
                result[robot, step] = seen.min()
            elif isinstance(criterion, MeanCriterion):
                result[robot, step] = seen.mean()
            else:
                k = int(np.sum(seen < criterion.action_threshold))
                result[robot, step] = binom.sf(k - 1, step + 1, criterion.action_rate)
    return result


criteria = st.one_of(
    st.builds(NaiveCriterion, min_actions=st.integers(1, 4)),
    st.builds(MeanCriterion, min_actions=st.integers(1, 4)),
    st.builds(
        BinomialCriterion,
        action_threshold=st.floats(-1.0, 1.0),
        action_rate=st.floats(0.01, 0.5),
        min_actions=st.integers(1, 4),
    ),
)


@given(
    criteria,
    st.lists(st.integers(0, 7), min_size=1, max_size=5),
    st.integers(0, 2**32 - 1),
)
def test_vectorised_statistics_match_the_definition(
    criterion: Criterion, lengths: list[int], seed: int
) -> None:
    rng = np.random.default_rng(seed)
    steps = max(lengths)
    valid = np.arange(steps)[None, :] < np.array(lengths)[:, None]
    log_p = rng.normal(size=valid.shape).round(1)  # ties included
    expected = reference_statistic(criterion, log_p, lengths)
    np.testing.assert_allclose(criterion.statistic(log_p, valid), expected, rtol=1e-12)
    # Padding is ignored, and the decision after step t reads steps 0..t only.
    padded = np.where(valid, log_p, NAN)
    np.testing.assert_allclose(criterion.statistic(padded, valid), expected, rtol=1e-12)
    for step in range(steps + 1):
        prefix = criterion.statistic(log_p[:, :step], valid[:, :step])
        np.testing.assert_allclose(prefix, expected[:, :step], rtol=1e-12)


joint_criteria = st.builds(
    JointCriterion,
    minimum_reference=st.lists(st.floats(-3.0, 1.0), min_size=1, max_size=6),
    mean_reference=st.lists(st.floats(-2.0, 1.0), min_size=1, max_size=6),
    window_reference=st.lists(st.floats(-2.0, 1.0), min_size=1, max_size=6),
    skip_actions=st.integers(0, 2),
    min_actions=st.integers(1, 4),
    window=st.integers(0, 4),
)


@given(
    st.one_of(criteria, joint_criteria),
    st.lists(st.integers(0, 11), min_size=1, max_size=5),
    st.integers(0, 2**32 - 1),
)
def test_the_running_statistic_equals_the_statistic_bit_for_bit(
    criterion: Criterion, lengths: list[int], seed: int
) -> None:
    rng = np.random.default_rng(seed)
    steps = max(lengths)
    valid = np.arange(steps)[None, :] < np.array(lengths)[:, None]
    log_p = np.where(rng.random(valid.shape) < 0.2, -4.0, rng.normal(size=valid.shape))
    expected = criterion.statistic(log_p, valid)
    running = running_statistic(criterion, len(lengths))
    assert running is not None
    for step in range(steps):
        rows = np.flatnonzero(valid[:, step])
        advanced = running.advance(rows, log_p[rows, step])
        np.testing.assert_array_equal(advanced, expected[rows, step])


def test_the_running_statistic_grows_and_knows_only_its_criteria() -> None:
    running = running_statistic(MeanCriterion(min_actions=1), robots=1)
    assert running is not None
    running.advance(np.array([0]), np.array([2.0]))
    running.grow(np.array([1]), robots=2)  # a new robot before the first one
    assert running.advance(np.array([0, 1]), np.array([4.0, 0.0])).tolist() == [4.0, 1.0]

    class Custom:
        name, min_actions = "custom", 1

        def statistic(self, log_likelihood: object, valid: object) -> np.ndarray:
            return np.zeros((1, 1))

    assert running_statistic(Custom(), robots=2) is None


def test_every_criterion_follows_the_protocol() -> None:
    made = [
        NaiveCriterion(),
        MeanCriterion(),
        BinomialCriterion(0.0, 0.05),
        JointCriterion([0.0], [0.0]),
    ]
    assert [criterion.name for criterion in made] == list(CRITERIA)
    assert all(isinstance(criterion, Criterion) for criterion in made)


@pytest.mark.parametrize(
    ("log_p", "valid", "message"),
    [
        ([[0.0, NAN]], [[True, True]], "log_likelihood: NaN or inf at robot 0, step 1"),
        ([[0.0, -math.inf]], [[True, True]], "log_likelihood: NaN or inf"),
        ([[0.0, 1.0]], [[False, True]], "valid: robot 0 has an action at step 1 after padding"),
        ([[0.0, 1.0]], [[True, True, True]], "valid: expected the shape of log_likelihood"),
        ([[0.0, 1.0]], [[1, 1]], "valid: expected booleans"),
        ([0.0, 1.0], [True, True], r"log_likelihood: expected shape \(N, T\)"),
    ],
)
def test_bad_input_is_refused_with_the_argument_named(
    log_p: list, valid: list, message: str
) -> None:
    for criterion in (NaiveCriterion(), MeanCriterion(), BinomialCriterion(0.0, 0.05)):
        with pytest.raises(InputError, match=message):
            criterion.statistic(log_p, valid)


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: NaiveCriterion(action_threshold=NAN), "action_threshold"),
        (lambda: MeanCriterion(min_actions=0), "min_actions"),
        (lambda: BinomialCriterion(0.0, action_rate=1.0), "action_rate"),
        (lambda: BinomialCriterion(math.inf, action_rate=0.1), "action_threshold"),
        (lambda: JointCriterion([NAN], [0.0]), "minimum_reference"),
        (lambda: JointCriterion([0.0], [0.0], skip_actions=-1), "skip_actions"),
    ],
)
def test_bad_parameters_are_refused(make: object, message: str) -> None:
    with pytest.raises(ConfigurationError, match=message):
        make()  # type: ignore[operator]


def test_joint_statistic_is_the_smallest_p_value_of_its_parts() -> None:
    rng = np.random.default_rng(2)
    references = [rng.normal(size=50) - 2, rng.normal(size=50), rng.normal(size=50) - 1]
    criterion = JointCriterion(*references, skip_actions=1, window=2)
    log_p = rng.normal(size=(20, 6))
    valid = np.ones((20, 6), bool)
    valid[10:, 4:] = False
    parts = criterion.parts(log_p, valid)
    np.testing.assert_array_equal(
        parts["minimum_reference"][:, 1:], NaiveCriterion().statistic(log_p[:, 1:], valid[:, 1:])
    )
    recent = parts["window_reference"]
    np.testing.assert_allclose(recent[:10, 3], log_p[:10, 2:4].mean(axis=1))
    assert np.isnan(recent[:, :2]).all() and np.isnan(recent[10:, 4:]).all()
    assert np.isnan(parts["minimum_reference"][:, 0]).all()
    assert np.isnan(parts["mean_reference"][:, :3]).all()
    expected = []
    for name, reference in zip(parts, references, strict=True):
        ordered = np.sort(reference)
        p = (1 + np.searchsorted(ordered, parts[name], side="right")) / 51
        beyond = np.exp(np.minimum(parts[name] - ordered[0], 0.0)) / 51
        p = np.where(parts[name] < ordered[0], beyond, p)
        expected.append(np.where(np.isnan(parts[name]), np.nan, p))
    np.testing.assert_array_equal(criterion.statistic(log_p, valid), np.fmin.reduce(expected))


def test_the_recent_mean_sees_a_late_bias_the_running_mean_dilutes() -> None:
    rng = np.random.default_rng(4)
    tuning = rng.normal(size=(4000, 12))
    late = rng.normal(size=(300, 12))
    late[:, 8:] -= 2.0  # normal for 8 steps, then steadily off
    valid = np.ones((300, 12), bool)
    rates = {}
    for window in (0, 3):
        calibration = calibrate("joint", tuning, np.ones_like(tuning, bool), window=window)
        rates[window] = calibration.ever_flagged(late, valid).mean()
    assert rates[3] > rates[0] + 0.1


def test_joint_statistic_leaves_the_first_actions_out() -> None:
    criterion = JointCriterion([-1.0, 0.0], [-1.0, 0.0], skip_actions=1, min_actions=1, window=0)
    statistic = criterion.statistic([[-50.0, 1.0, 1.0]], [[True] * 3])
    assert np.isnan(statistic[0, 0]) and statistic[0, 2] == 1.0


def test_an_uncalibrated_joint_criterion_says_so() -> None:
    with pytest.raises(ConfigurationError, match="calibrate"):
        JointCriterion().statistic([[0.0]], [[True]])


def test_joint_p_values_still_rank_robots_beyond_every_reference() -> None:
    criterion = JointCriterion([-2.0, 0.0], [-2.0, 0.0], [-2.0, 0.0], skip_actions=0)
    far, farther = criterion.statistic([[-10.0] * 4, [-20.0] * 4], [[True] * 4] * 2)[:, -1]
    assert 0 < farther < far < 1 / 3
