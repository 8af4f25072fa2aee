"""Calibration: the false-positive rate holds on null draws, p-values agree, files round-trip."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy import stats
from scipy.special import ndtr

from swarmguard.detection import (
    CRITERIA,
    DEFAULT_FPRS,
    BinomialCriterion,
    Calibration,
    MeanCriterion,
    NaiveCriterion,
    calibrate,
    calibrated_p_values,
    conformal_threshold,
    swarm_flags,
)
from swarmguard.errors import ConfigurationError, InputError

STEPS = 30


def null_runs(rng: np.random.Generator, robots: int) -> tuple[np.ndarray, np.ndarray]:
    """Normal robots: iid N(0, 1) log p over 30 steps."""
    return rng.normal(size=(robots, STEPS)), np.ones((robots, STEPS), bool)


@pytest.mark.parametrize("n", [199, 150])
def test_the_conformal_threshold_holds_its_rate_exactly(n: int) -> None:
    # P(S < h | h) = Φ(h) for a new N(0, 1) score; its mean over repetitions is k / (n + 1).
    fpr, repetitions = 0.05, 4000
    rng = np.random.default_rng(n)
    scores = rng.normal(size=(repetitions, n))
    h = np.array([conformal_threshold(row, fpr) for row in scores])
    k = math.floor(fpr * (n + 1))
    np.testing.assert_array_equal(h, np.sort(scores, axis=1)[:, k - 1])
    rate = ndtr(h)
    tolerance = 4 * rate.std() / math.sqrt(repetitions)
    assert fpr - 1 / (n + 1) - tolerance <= rate.mean() <= fpr + tolerance
    assert abs(rate.mean() - k / (n + 1)) <= tolerance
    # The same, counted on new draws.
    new = rng.normal(size=(repetitions, 50))
    flagged = (new < h[:, None]).mean()
    assert fpr - 1 / (n + 1) - 2 * tolerance <= flagged <= fpr + 2 * tolerance


@pytest.mark.parametrize(("n", "confidence"), [(199, 0.9), (1000, 0.9), (500, 0.5)])
def test_a_confident_threshold_exceeds_its_rate_as_often_as_its_rank_says(
    n: int, confidence: float
) -> None:
    # Given the tuning set, the realised rate P(S < h) of a new uniform score is h itself.
    fpr, repetitions = 0.05, 4000
    tuning_sets = np.random.default_rng(n).uniform(size=(repetitions, n))
    h = np.array([conformal_threshold(row, fpr, confidence) for row in tuning_sets])
    plain = np.array([conformal_threshold(row, fpr) for row in tuning_sets[:200]])
    assert (h[:200] <= plain).all()
    k = int(np.searchsorted(np.sort(tuning_sets[0]), h[0])) + 1  # the same rank in every set
    exceeded = float(stats.beta.sf(fpr, k, n + 1 - k))  # P(realised rate > fpr), exactly
    assert exceeded <= 1 - confidence
    tolerance = 4 * math.sqrt(exceeded * (1 - exceeded) / repetitions)
    assert abs((h > fpr).mean() - exceeded) <= tolerance


def test_the_confident_rank_is_the_largest_that_holds_with_that_probability() -> None:
    n, fpr, confidence = 1000, 0.05, 0.9
    values = np.arange(float(n))
    k = int(conformal_threshold(values, fpr, confidence)) + 1  # the threshold is values[k - 1]
    assert stats.beta.cdf(fpr, k, n + 1 - k) >= confidence > stats.beta.cdf(fpr, k + 1, n - k)
    assert conformal_threshold(values[:30], fpr, confidence) == -math.inf  # too few robots
    with pytest.raises(ConfigurationError, match="confidence: expected a probability"):
        conformal_threshold(values, fpr, confidence=1.0)


def realised_rates(
    criterion: str, mode: str, rng: np.random.Generator, **options: float
) -> tuple[float, float]:
    """Fractions of new normal robots ever flagged and flagged at the end, over repetitions."""
    ever, final = [], []
    for _ in range(100):
        calibration = calibrate(criterion, *null_runs(rng, 199), fpr=0.05, mode=mode, **options)
        new = null_runs(rng, 100)
        ever.append(calibration.ever_flagged(*new).mean())
        final.append(calibration.final_flags(*new).mean())
    return float(np.mean(ever)), float(np.mean(final))


# Over 100 calibrations on 199 robots and 100 new robots each, the standard error of a realised
# rate near 5 % is about 0.0027; the tolerance is four of those.
TOLERANCE = 0.011


@pytest.mark.parametrize("criterion", ["mean", "binomial"])
def test_anytime_mode_holds_the_rate_for_the_whole_run(criterion: str) -> None:
    ever, _ = realised_rates(criterion, "anytime", np.random.default_rng(1))
    assert 0.05 - 1 / 200 - TOLERANCE <= ever <= 0.05 + TOLERANCE


def test_final_mode_holds_the_rate_at_the_end_only() -> None:
    # The SPEC's 14 %: re-deciding after every step with the end-of-run threshold flags many more.
    ever, final = realised_rates("mean", "final", np.random.default_rng(2))
    assert 0.05 - 1 / 200 - TOLERANCE <= final <= 0.05 + TOLERANCE
    assert ever > 0.2


def test_the_uncalibrated_binomial_test_exceeds_the_rate() -> None:
    ever, _ = realised_rates("binomial", "anytime", np.random.default_rng(3), binomial_level=0.05)
    assert ever > 0.05 + TOLERANCE


def test_naive_thresholds_are_the_same_in_both_modes() -> None:
    runs = null_runs(np.random.default_rng(4), 40)
    anytime = calibrate("naive", *runs, mode="anytime")
    final = calibrate("naive", *runs, mode="final")
    assert anytime.threshold == final.threshold == conformal_threshold(runs[0].min(axis=1), 0.05)
    assert anytime.criterion == NaiveCriterion(action_threshold=anytime.threshold)


def test_binomial_counts_actions_below_the_conformal_quantile_of_all_actions() -> None:
    log_p, valid = null_runs(np.random.default_rng(5), 120)
    valid[:20, 25:] = False
    calibration = calibrate("binomial", log_p, valid, fpr=0.01)
    expected = BinomialCriterion(conformal_threshold(log_p[valid], 0.01), action_rate=0.01)
    assert calibration.criterion == expected


@given(
    st.lists(st.integers(-3, 3), min_size=1, max_size=30),
    st.floats(0.001, 0.999),
    st.floats(0.001, 0.999),
)
def test_the_conformal_threshold_is_the_largest_that_holds_the_rate(
    values: list[int], fpr: float, other: float
) -> None:
    scores = np.array(values, dtype=float)  # few distinct values: many ties
    n, h = len(scores), conformal_threshold(scores, fpr)
    assert h == -math.inf or h in scores
    assert h <= conformal_threshold(scores, max(fpr, other))
    # Of the tuning scores themselves, fewer than fpr (n + 1) are flagged; a threshold any
    # higher would flag at least k = floor(fpr (n + 1)).
    assert np.sum(scores < h) < fpr * (n + 1)
    assert np.sum(scores <= h) + 1 > fpr * (n + 1) - 1e-9


@given(
    st.lists(st.integers(-3, 3), min_size=1, max_size=30),
    st.lists(st.integers(-4, 4), min_size=1, max_size=10),
    st.floats(0.001, 0.999),
)
def test_p_values_flag_exactly_where_the_threshold_does(
    tuning: list[int], new: list[int], fpr: float
) -> None:
    statistic = np.array(new, dtype=float)
    p = calibrated_p_values(statistic, np.array(tuning, dtype=float))
    assert np.all((p > 0) & (p <= 1))
    np.testing.assert_array_equal(p <= fpr, statistic < conformal_threshold(tuning, fpr))


@pytest.mark.parametrize("criterion", list(CRITERIA))
@pytest.mark.parametrize("mode", ["anytime", "final"])
def test_calibration_p_values_agree_with_its_flags(criterion: str, mode: str) -> None:
    rng = np.random.default_rng(6)
    for fpr in DEFAULT_FPRS:
        tuning = 240 if criterion == "joint" else 120  # joint: half set its references
        calibration = calibrate(criterion, *null_runs(rng, tuning), fpr=fpr, mode=mode)
        log_p, valid = null_runs(rng, 50)
        log_p[:10] -= 1.0
        valid[25:, 10:] = False
        p, flags = calibration.p_values(log_p, valid), calibration.flags(log_p, valid)
        np.testing.assert_array_equal(np.isnan(p), np.isnan(calibration.statistic(log_p, valid)))
        np.testing.assert_array_equal(p <= fpr, flags)


def test_p_values_keep_nan_and_shape() -> None:
    p = calibrated_p_values([[math.nan, 0.0], [5.0, -5.0]], [0.0, 1.0, 1.0])
    np.testing.assert_array_equal(p, [[math.nan, 0.5], [1.0, 0.25]])


def test_robot_decisions_read_the_step_flags() -> None:
    tuning = np.repeat([[0.0], [1.0]], 10, axis=0) * np.ones((20, 3))
    calibration = calibrate("mean", tuning, np.ones((20, 3), bool), mode="final")
    assert calibration.threshold == 0.0 and calibration.min_actions == 3
    log_p = [[-3.0, 0.0, 0.0, 9.0], [1.0, 1.0, 1.0, 1.0], [-1.0, -1.0, -1.0, 9.0], [-9.0] * 4]
    valid = [[True] * 4, [True] * 4, [True, True, True, False], [True, True, False, False]]
    np.testing.assert_array_equal(
        calibration.flags(log_p, valid),
        [[False, False, True, False], [False] * 4, [False, False, True, False], [False] * 4],
    )
    assert calibration.first_flag_step(log_p, valid).tolist() == [2, -1, 2, -1]
    assert calibration.first_flag_step(log_p, valid).dtype == np.int64
    assert calibration.final_flags(log_p, valid).tolist() == [False, False, True, False]
    assert calibration.ever_flagged(log_p, valid).tolist() == [True, False, True, False]


def test_robots_too_short_to_decide_on_give_no_score() -> None:
    log_p, valid = null_runs(np.random.default_rng(7), 30)
    valid[:5, 2:] = False  # two actions: the mean criterion never decides on these
    calibration = calibrate("mean", log_p, valid)
    assert calibration.n_tuning_robots == 30 and calibration.tuning_scores.size == 25
    assert not calibration.tuning_scores.flags.writeable


@pytest.mark.parametrize(
    ("criterion", "options"),
    [
        ("naive", {}),
        ("mean", {"min_actions": 5}),
        ("binomial", {}),
        ("binomial", {"binomial_level": 0.01}),
        ("mean", {"confidence": 0.8}),
        ("mean", {"swarm_fdr": 0.2}),
    ],
)
@pytest.mark.parametrize("mode", ["anytime", "final"])
def test_round_trip_through_json(criterion: str, options: dict, mode: str) -> None:
    rng = np.random.default_rng(8)
    swarm_fdr = options.pop("swarm_fdr", None)
    calibration = calibrate(criterion, *null_runs(rng, 60), mode=mode, **options)
    calibration = dataclasses.replace(calibration, swarm_fdr=swarm_fdr)
    loaded = Calibration.from_dict(json.loads(json.dumps(calibration.to_dict())))
    assert loaded.swarm_fdr == swarm_fdr
    assert loaded == calibration
    assert loaded.criterion == calibration.criterion and loaded.mode == mode
    new = null_runs(rng, 20)
    np.testing.assert_array_equal(loaded.p_values(*new), calibration.p_values(*new))


def stored() -> dict:
    runs = null_runs(np.random.default_rng(9), 30)
    return calibrate("naive", *runs).to_dict()


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"criterion": {"name": "median"}}, r"criterion\.name: expected one of naive, mean"),
        ({"criterion": {"name": "mean", "window": 3}}, r"criterion: unknown key\(s\) \['window'\]"),
        ({"extra": 1}, r"calibration: unknown key\(s\) \['extra'\]"),
        ({"mode": "sometimes"}, "mode: expected one of anytime, final"),
        ({"fpr": 0.0}, "fpr: expected a probability in"),
        ({"threshold": 1.5}, "threshold: expected the conformal threshold"),
        ({"threshold": None}, "threshold: expected a finite number"),
        ({"tuning_scores": [2.0, 1.0]}, "tuning_scores: expected at least one score, ascending"),
        ({"tuning_scores": []}, "tuning_scores: expected at least one score"),
        ({"n_tuning_robots": 3}, "n_tuning_robots: expected an integer >= 30"),
        ({"binomial_level": 0.05}, "binomial_level: only the binomial criterion"),
        ({"confidence": 0.9}, "threshold: expected the conformal threshold"),
        ({"confidence": 2.0}, "confidence: expected a probability"),
        ({"swarm_fdr": 1.0}, "swarm_fdr: expected a probability"),
    ],
)
def test_from_dict_refuses_bad_files(change: dict, message: str) -> None:
    with pytest.raises(ConfigurationError, match=message):
        Calibration.from_dict({**stored(), **change})


def test_from_dict_reads_files_written_before_confidence_existed() -> None:
    values = stored()
    del values["confidence"], values["swarm_fdr"]
    loaded = Calibration.from_dict(values)
    assert loaded.confidence is None and loaded.swarm_fdr is None


def _benjamini_hochberg(p: list[float], fdr: float) -> set[int]:
    """The textbook step-up procedure, one list of p-values at a time."""
    order = sorted(range(len(p)), key=lambda i: p[i])
    passing = [k for k in range(1, len(p) + 1) if p[order[k - 1]] <= k * fdr / len(p)]
    return set(order[: max(passing, default=0)])


@given(
    p=st.lists(
        st.lists(st.floats(0, 1) | st.just(float("nan")), min_size=3, max_size=3),
        min_size=1, max_size=12,
    ),
    swarms=st.lists(st.integers(0, 2), min_size=12, max_size=12),
    tested=st.lists(st.lists(st.booleans(), min_size=3, max_size=3), min_size=12, max_size=12),
    fdr=st.floats(0.01, 0.99),
)  # fmt: skip
@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_swarm_flags_are_benjamini_hochberg_per_swarm_and_step(
    p: list, swarms: list, tested: list, fdr: float
) -> None:
    robots = len(p)
    flags = swarm_flags(p, tested[:robots], swarms[:robots], fdr)
    for step in range(3):
        for swarm in set(swarms[:robots]):
            members = [i for i in range(robots) if swarms[i] == swarm and tested[i][step]]
            values = [1.0 if math.isnan(p[i][step]) else p[i][step] for i in members]
            expected = {members[k] for k in _benjamini_hochberg(values, fdr)}
            got = {i for i in range(robots) if flags[i, step] and swarms[i] == swarm}
            assert got == expected


def test_from_dict_refuses_missing_keys_and_inconsistent_criteria() -> None:
    values = stored()
    del values["fpr"]
    with pytest.raises(ConfigurationError, match=r"missing key\(s\) \['fpr'\]"):
        Calibration.from_dict(values)
    values = stored()
    values["criterion"]["action_threshold"] += 1.0
    with pytest.raises(ConfigurationError, match=r"criterion\.action_threshold"):
        Calibration.from_dict(values)
    with pytest.raises(ConfigurationError, match="criterion: expected one of NaiveCriterion"):
        Calibration(MeanCriterion, "final", 0.05, 0.0, np.zeros(30), 30)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("arguments", "error", "message"),
    [
        ({"fpr": 0.0}, ConfigurationError, "fpr: expected a probability in"),
        ({"fpr": 1.0}, ConfigurationError, "fpr: expected a probability in"),
        ({"fpr": math.nan}, ConfigurationError, "fpr: expected a probability in"),
        ({"fpr": True}, ConfigurationError, "fpr: expected a probability in"),
        ({"criterion_name": "median"}, ConfigurationError, "criterion_name: expected one of naive"),
        ({"mode": "always"}, ConfigurationError, "mode: expected one of anytime, final"),
        ({"binomial_level": 0.05}, ConfigurationError, "binomial_level: only the binomial"),
        ({"min_actions": 0}, ConfigurationError, "min_actions"),
        ({"min_actions": STEPS + 1}, InputError, "no tuning robot has the 31 action"),
        ({"fpr": 0.01}, InputError, "30 tuning robots decided on cannot hold fpr=0.01"),
        ({"fpr": 0.1, "confidence": 0.99}, InputError, "cannot hold fpr=0.1 with confidence"),
        ({"confidence": 0.0}, ConfigurationError, "confidence: expected a probability"),
    ],
)
def test_calibrate_refuses_bad_arguments(arguments: dict, error: type, message: str) -> None:
    log_p, valid = null_runs(np.random.default_rng(10), 30)
    call = {"criterion_name": "mean", "log_likelihood": log_p, "valid": valid, **arguments}
    with pytest.raises(error, match=message):
        calibrate(**call)


def test_calibrate_refuses_bad_tuning_arrays() -> None:
    log_p, valid = null_runs(np.random.default_rng(11), 30)
    log_p[3, 4] = math.nan
    with pytest.raises(InputError, match="log_likelihood: NaN or inf at robot 3, step 4"):
        calibrate("mean", log_p, valid)
    valid[3, 4] = False
    with pytest.raises(InputError, match="valid: robot 3 has an action at step 5 after padding"):
        calibrate("mean", log_p, valid)
    valid[3, 4:] = False  # now a valid prefix: the NaN is padding
    assert calibrate("mean", log_p, valid).n_tuning_robots == 30


def test_the_joint_criterion_holds_its_rate_on_new_normal_robots() -> None:
    rates = []
    for seed in range(30):
        rng = np.random.default_rng(100 + seed)
        calibration = calibrate("joint", rng.normal(size=(600, 8)), np.ones((600, 8), bool))
        test = rng.normal(size=(2000, 8))
        rates.append(calibration.ever_flagged(test, np.ones_like(test, bool)).mean())
    assert 0.035 < np.mean(rates) <= 0.05 + 2 * np.std(rates) / np.sqrt(len(rates))


def test_the_joint_criterion_catches_a_jump_and_a_bias_that_one_part_misses() -> None:
    rng = np.random.default_rng(3)
    tuning = rng.normal(size=(2000, 10))
    joint = calibrate("joint", tuning, np.ones_like(tuning, bool))
    mean = calibrate("mean", tuning, np.ones_like(tuning, bool))
    naive = calibrate("naive", tuning, np.ones_like(tuning, bool))
    jump = rng.normal(size=(200, 10))
    jump[:, 5] = -12.0  # one far-off step
    bias = rng.normal(size=(200, 10)) - 1.2  # every step a little off
    valid = np.ones((200, 10), bool)
    assert joint.ever_flagged(jump, valid).mean() > 0.99
    assert joint.ever_flagged(bias, valid).mean() > 0.6
    assert mean.ever_flagged(jump, valid).mean() < joint.ever_flagged(jump, valid).mean()
    assert naive.ever_flagged(bias, valid).mean() < joint.ever_flagged(bias, valid).mean()


def test_the_joint_criterion_needs_enough_tuning_robots() -> None:
    with pytest.raises(InputError, match="at least 4 tuning robots"):
        calibrate("joint", np.zeros((3, 5)), np.ones((3, 5), bool))


def test_only_the_joint_criterion_takes_a_window() -> None:
    with pytest.raises(ConfigurationError, match="window"):
        calibrate("mean", np.zeros((30, 4)), np.ones((30, 4), bool), window=3)


def shifted_strata(
    rng: np.random.Generator, robots: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Two kinds of normal robot: 'easy' ones as null_runs, 'hard' ones 0.5 lower per action."""
    log_p, valid = null_runs(rng, 2 * robots)
    log_p[robots:] -= 0.5
    return log_p, valid, np.array(["easy"] * robots + ["hard"] * robots)


def test_strata_hold_the_rate_in_each_stratum_where_a_pooled_threshold_does_not() -> None:
    rng = np.random.default_rng(11)
    pooled_hard, stratified_hard, stratified_easy = [], [], []
    for _ in range(60):
        log_p, valid, labels = shifted_strata(rng, 200)
        pooled = calibrate("mean", log_p, valid)
        stratified = calibrate("mean", log_p, valid, strata=labels)
        new_log_p, new_valid, _ = shifted_strata(rng, 100)
        easy, hard = (new_log_p[:100], new_valid[:100]), (new_log_p[100:], new_valid[100:])
        pooled_hard.append(pooled.ever_flagged(*hard).mean())
        stratified_hard.append(stratified.ever_flagged(*hard).mean())
        stratified_easy.append(stratified.ever_flagged(*easy).mean())
    assert np.mean(pooled_hard) > 0.05 + TOLERANCE  # the mixture's rate breaks in the hard half
    assert np.mean(stratified_hard) <= 0.05 + TOLERANCE
    assert np.mean(stratified_easy) <= 0.05


def test_a_stratified_calibration_keeps_the_binding_stratum_and_round_trips() -> None:
    log_p, valid, labels = shifted_strata(np.random.default_rng(12), 60)
    calibration = calibrate("mean", log_p, valid, strata=labels, confidence=0.8)
    hard = calibrate("mean", log_p[60:], valid[60:], confidence=0.8)
    assert [s.name for s in calibration.strata] == ["easy", "hard"]
    assert calibration.threshold == hard.threshold == min(s.threshold for s in calibration.strata)
    np.testing.assert_array_equal(calibration.tuning_scores, hard.tuning_scores)
    assert calibration.n_tuning_robots == 120
    loaded = Calibration.from_dict(json.loads(json.dumps(calibration.to_dict())))
    assert loaded == calibration
    assert [s.to_dict() for s in loaded.strata] == [s.to_dict() for s in calibration.strata]


def test_the_joint_criterion_takes_references_from_each_stratum() -> None:
    log_p, valid, labels = shifted_strata(np.random.default_rng(13), 60)
    calibration = calibrate("joint", log_p, valid, strata=labels)
    # half of each stratum sets the references, the other half its threshold
    assert [(s.name, s.robots) for s in calibration.strata] == [("easy", 30), ("hard", 30)]
    assert len(calibration.criterion.mean_reference) == 60


def one_stratum(**change: object) -> dict:
    values = stored()
    return {"name": "a", "threshold": values["threshold"], "swarm_sizes": None,
            "tuning_scores": values["tuning_scores"], **change}  # fmt: skip


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            {"strata": [one_stratum(threshold=9.0)]},
            "stratum 'a': threshold: expected the conformal",
        ),
        ({"strata": [one_stratum(tuning_scores=[1.0] * 30, threshold=1.0)]}, "the lowest stratum"),
        ({"strata": [{"name": "a", "threshold": 0.0}]}, r"stratum: unknown key\(s\) \[\], missing"),
        ({"strata": "a"}, "strata: expected a list"),
        ({"strata": [one_stratum(name="")]}, "stratum.name: expected"),
        ({"strata": [one_stratum(swarm_sizes=[5])]}, r"swarm_sizes: expected \[fewest, most\]"),
        ({"strata": [one_stratum(swarm_sizes=[5, 3])]}, "swarm_sizes: expected an integer >= 5"),
        ({"by_swarm_size": True}, "by_swarm_size: needs strata that say the swarm sizes"),
    ],
)
def test_from_dict_refuses_bad_strata(change: dict, message: str) -> None:
    with pytest.raises(ConfigurationError, match=message):
        Calibration.from_dict({**stored(), **change})


def test_from_dict_reads_files_written_before_strata_existed() -> None:
    values = stored()
    del values["strata"]
    assert Calibration.from_dict(values).strata == ()


def test_calibrate_refuses_bad_strata() -> None:
    log_p, valid = null_runs(np.random.default_rng(14), 40)
    with pytest.raises(
        InputError, match=r"strata: expected one label per tuning robot, shape \(40,\)"
    ):
        calibrate("mean", log_p, valid, strata=["a"] * 39)
    with pytest.raises(InputError, match="strata: a label is empty"):
        calibrate("mean", log_p, valid, strata=[""] * 40)
    with pytest.raises(InputError, match="10 tuning robots of stratum 'small' decided on cannot"):
        calibrate("mean", log_p, valid, strata=["big"] * 30 + ["small"] * 10)
    with pytest.raises(ConfigurationError, match="strata: the uncalibrated binomial test"):
        calibrate("binomial", log_p, valid, strata=["a"] * 40, binomial_level=0.05)
