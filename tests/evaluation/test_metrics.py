"""Rates, per-step rates and AUROC against hand-computed cases; intervals resample runs."""

from __future__ import annotations

import json

import numpy as np
import pytest

from swarmguard.errors import InputError
from swarmguard.evaluation import (
    RobotOutcomes,
    RocCurve,
    auroc,
    paired_difference_interval,
    rate_with_interval,
    summarise,
)
from swarmguard.evaluation._bootstrap import _resample_weights, auroc_bootstrap

NAN = float("nan")


def hand_outcomes(**changes: object) -> RobotOutcomes:
    """3 runs, 6 robots, 3 steps, decided at the end of the run (mode "final").

    run 0 (dataset a): normal flagged (steps 1, 2, end); brute force flagged (always), failed
    run 1 (dataset a): normal flagged at step 0 only; brute force never flagged, succeeded,
                       acts in steps 0-1 only
    run 2 (dataset b): normal never flagged; sneaky flagged at step 0 and the end, succeeded,
                       acts in step 0 only, undecidable statistic
    """
    fields = {
        "run_id": np.array([0, 0, 1, 1, 2, 2]),
        "behaviour": ["normal", "brute_force", "normal", "brute_force", "normal", "sneaky"],
        "antagonist_succeeded": np.array([False, False, False, True, False, True]),
        "verdict": np.array([True, True, False, False, False, True]),
        "flagged_at_end": np.array([True, True, False, False, False, True]),
        "flagged_per_step": np.array(
            [[0, 1, 1], [1, 1, 1], [1, 0, 0], [0, 0, 0], [0, 0, 0], [1, 0, 0]], dtype=bool
        ),
        "valid": np.array(
            [[1, 1, 1], [1, 1, 1], [1, 1, 1], [1, 1, 0], [1, 1, 1], [1, 0, 0]], dtype=bool
        ),
        "run_statistic": np.array([-1.0, -3.0, 0.0, 0.0, 2.0, NAN]),
        "dataset": ["a", "a", "a", "a", "b", "b"],
        "mode": "final",
    }
    fields.update(changes)
    return RobotOutcomes(**fields)


def random_outcomes(runs: int, seed: int) -> RobotOutcomes:
    """``runs`` runs of 4 robots (one brute force), 5 steps, about 10 % false positives."""
    rng = np.random.default_rng(seed)
    robots = 4 * runs
    behaviour = np.tile(["brute_force", "normal", "normal", "normal"], runs)
    statistic = rng.normal(size=robots) - 2.0 * (behaviour == "brute_force")
    per_step = (statistic[:, None] + rng.normal(scale=0.5, size=(robots, 5))) < -1.3
    return RobotOutcomes(
        run_id=np.repeat(np.arange(runs), 4),
        behaviour=behaviour,
        antagonist_succeeded=rng.random(robots) < 0.5,
        verdict=statistic < -1.3,
        flagged_at_end=statistic < -1.3,
        flagged_per_step=per_step,
        valid=np.ones((robots, 5), dtype=bool),
        run_statistic=statistic,
        dataset=np.where(np.arange(robots) < 2 * runs, "first", "second"),
        mode="final",
    )


def test_verdict_rates_by_hand() -> None:
    metrics = summarise(hand_outcomes(), resamples=200)
    assert metrics.mode == "final"
    assert (metrics.tpr["brute_force"].count, metrics.tpr["brute_force"].total) == (1, 2)
    assert metrics.tpr["brute_force"].value == 0.5
    assert metrics.tpr["sneaky"].value == 1.0
    assert metrics.tpr_successful["brute_force"].value == 0.0  # the successful one was missed
    assert metrics.tpr_successful["sneaky"].value == 1.0
    assert metrics.fpr.value == pytest.approx(1 / 3)
    assert metrics.ppv.value == pytest.approx(2 / 3)  # flagged: normal, brute force, sneaky
    assert metrics.fpr_by_dataset["a"].value == 0.5
    assert metrics.fpr_by_dataset["b"].value == 0.0
    assert metrics.ppv_by_dataset["a"].value == 0.5
    assert metrics.ppv_by_dataset["b"].value == 1.0
    assert list(metrics.tpr) == ["brute_force", "sneaky"]
    # a final detector's verdict is its end-of-run decision: not measured twice
    assert metrics.fpr_at_end is None and metrics.tpr_at_end == {}
    assert metrics.fpr_at_end_by_dataset == {} and metrics.to_dict()["mode"] == "final"


def test_anytime_verdicts_count_any_step_and_keep_the_end_of_run_apart() -> None:
    ever = np.array([True, True, True, False, False, True])  # flagged after some step
    metrics = summarise(hand_outcomes(verdict=ever, mode="anytime"), resamples=200)
    assert metrics.mode == "anytime"
    assert metrics.fpr.value == pytest.approx(2 / 3)  # the normal robot of run 1 counts now
    assert metrics.fpr_at_end is not None and metrics.fpr_at_end.value == pytest.approx(1 / 3)
    assert metrics.fpr_by_dataset["a"].value == 1.0
    assert metrics.fpr_at_end_by_dataset["a"].value == 0.5
    assert metrics.tpr_at_end["brute_force"].value == 0.5
    assert metrics.to_dict()["fpr_at_end"]["value"] == pytest.approx(1 / 3)


def test_per_step_rates_count_only_robots_that_act() -> None:
    metrics = summarise(hand_outcomes(), resamples=200)
    np.testing.assert_allclose(metrics.fpr_per_step.value, [1 / 3, 1 / 3, 1 / 3])
    brute_force = metrics.tpr_per_step["brute_force"]
    np.testing.assert_array_equal(brute_force.total, [2, 2, 1])
    np.testing.assert_allclose(brute_force.value, [0.5, 0.5, 1.0])
    sneaky = metrics.tpr_per_step["sneaky"]
    np.testing.assert_array_equal(sneaky.total, [1, 0, 0])
    assert sneaky.value[0] == 1.0 and np.isnan(sneaky.value[1:]).all()
    assert np.isnan(sneaky.low[1:]).all()


def test_auroc_by_hand_with_ties_and_undecidable() -> None:
    metrics = summarise(hand_outcomes(), resamples=200)
    # brute force (-3, 0) against normal (-1, 0, 2): wins 1 + 1 + 1 + 0 + ½ + 1 of 6 pairs
    roc = metrics.roc["brute_force"]
    assert roc.auroc == 0.75
    assert (roc.positives, roc.negatives) == (2, 3)
    np.testing.assert_allclose(roc.fpr, [0, 0, 1 / 3, 2 / 3, 1])
    np.testing.assert_allclose(roc.tpr, [0, 0.5, 0.5, 1, 1])
    area = np.sum(np.diff(roc.fpr) * (roc.tpr[1:] + roc.tpr[:-1]) / 2)
    assert area == pytest.approx(roc.auroc)
    assert metrics.roc["sneaky"].auroc == 0.0  # NaN ranks as least anomalous


def test_perfect_separation_gives_auroc_one() -> None:
    statistic = np.array([1.0, -9.0, 2.0, -8.0, 3.0, -7.0])  # antagonists lowest
    roc = summarise(hand_outcomes(run_statistic=statistic), resamples=200).roc["brute_force"]
    assert (roc.auroc, roc.low, roc.high) == (1.0, 1.0, 1.0)


def test_auroc_matches_all_pairs_and_the_roc_area() -> None:
    rng = np.random.default_rng(5)
    positive, negative = rng.integers(0, 6, size=40), rng.integers(2, 9, size=70)
    pairs = (positive[:, None] < negative[None]) + 0.5 * (positive[:, None] == negative[None])
    runs_positive, runs_negative = np.arange(40) % 25, rng.integers(0, 25, size=70)
    auroc, low, high = auroc_bootstrap(
        positive.astype(float),
        runs_positive,
        negative.astype(float),
        runs_negative,
        np.random.default_rng(0),
        50,
        0.9,
    )
    assert auroc == pytest.approx(pairs.mean())
    # each resample weighs every pair by the draws of both robots' runs
    weights = next(_resample_weights(np.random.default_rng(0), 25, 50, 25))
    pair_weights = weights[:, runs_positive, None] * weights[:, None, runs_negative]
    resampled = (pair_weights * pairs).sum(axis=(1, 2)) / pair_weights.sum(axis=(1, 2))
    assert (low, high) == pytest.approx(tuple(np.quantile(resampled, [0.05, 0.95])))


def test_point_auroc_is_the_all_pairs_chance_and_the_bootstrap_estimate() -> None:
    rng = np.random.default_rng(6)
    positive = rng.integers(0, 6, size=30).astype(float)
    negative = rng.integers(2, 9, size=50).astype(float)
    positive[:3] = np.nan  # undecidable: least anomalous, tied with +inf
    negative[:2] = np.inf
    ranked_positive, ranked_negative = np.nan_to_num(positive, nan=np.inf), negative
    pairs = (ranked_positive[:, None] < ranked_negative[None]) + 0.5 * (
        ranked_positive[:, None] == ranked_negative[None]
    )
    assert auroc(positive, negative) == pytest.approx(pairs.mean())
    estimate, _, _ = auroc_bootstrap(
        ranked_positive,
        np.arange(30) % 7,
        ranked_negative,
        np.arange(50) % 7,
        np.random.default_rng(0),
        10,
        0.9,
    )
    assert auroc(positive, negative) == pytest.approx(estimate)
    assert auroc(np.array([-9]), np.array([1, 2])) == 1.0


@pytest.mark.parametrize(
    ("anomalous", "normal", "message"),
    [
        (np.array([]), np.array([1.0]), "anomalous: the AUROC needs at least one robot"),
        (np.array([1.0]), np.array([]), "normal: the AUROC needs at least one robot"),
        (np.array(["a"]), np.array([1.0]), "anomalous: expected a 1-D array of numbers"),
        (np.array([1.0]), np.ones((2, 2)), "normal: expected a 1-D array of numbers"),
    ],
)
def test_point_auroc_names_the_bad_array(
    anomalous: np.ndarray, normal: np.ndarray, message: str
) -> None:
    with pytest.raises(InputError, match=message):
        auroc(anomalous, normal)


def test_interval_contains_estimate_and_shrinks_with_runs() -> None:
    widths = []
    for runs in (20, 500):
        rng = np.random.default_rng(runs)
        successes = rng.random(2 * runs) < 0.3
        rate = rate_with_interval(
            successes, np.ones(2 * runs, bool), np.repeat(np.arange(runs), 2), rng, 1000
        )
        assert rate.low <= rate.value <= rate.high
        widths.append(rate.high - rate.low)
    assert widths[1] < widths[0] / 3


def test_interval_of_independent_robots_matches_the_binomial() -> None:
    rng = np.random.default_rng(1)
    successes = rng.random(400) < 0.25
    rate = rate_with_interval(successes, np.ones(400, bool), np.arange(400), rng)
    standard_error = np.sqrt(rate.value * (1 - rate.value) / 400)
    assert rate.high - rate.low == pytest.approx(2 * 1.96 * standard_error, rel=0.1)


def test_resampling_moves_a_run_as_one_cluster() -> None:
    # run 0: 50 robots, all successes; runs 1-9: one failing robot each
    successes = np.r_[np.ones(50, bool), np.zeros(9, bool)]
    trials = np.ones(59, bool)
    by_run = rate_with_interval(
        successes, trials, np.r_[np.zeros(50, int), np.arange(1, 10)], np.random.default_rng(0)
    )
    by_robot = rate_with_interval(successes, trials, np.arange(59), np.random.default_rng(0))
    assert by_run.value == by_robot.value == pytest.approx(50 / 59)
    # run 0 is missing from about 0.9^10 = 35 % of resamples: the rate then drops to 0
    assert by_run.low == 0.0
    assert by_robot.low > 0.7


def test_counts_are_accepted_as_successes_and_trials() -> None:
    rate = rate_with_interval(
        np.array([2, 0, 1]), np.array([3, 1, 1]), np.arange(3), np.random.default_rng(0), 100
    )
    assert (rate.value, rate.count, rate.total) == (0.6, 3, 5)


def test_seeded_metrics_are_reproducible() -> None:
    outcomes = random_outcomes(30, seed=2)
    first = summarise(outcomes, seed=3, resamples=300).to_dict()
    assert summarise(outcomes, seed=3, resamples=300).to_dict() == first
    assert summarise(outcomes, seed=4, resamples=300).to_dict() != first


def test_realised_fpr_against_target_and_json() -> None:
    outcomes = random_outcomes(60, seed=7)
    metrics = summarise(outcomes, target_fpr=0.5, resamples=300)
    assert metrics.fpr.value < 0.2 and metrics.target_in_interval is False
    close = summarise(outcomes, target_fpr=metrics.fpr.value, resamples=300)
    assert close.target_in_interval is True
    assert summarise(outcomes, resamples=300).target_in_interval is None
    text = json.dumps(metrics.to_dict(), allow_nan=False)
    assert json.loads(text)["fpr"]["total"] == 180


def test_runs_are_told_apart_by_dataset() -> None:
    # run_id 0 in datasets a and b are two runs: two clusters, not one
    outcomes = hand_outcomes(dataset=["a", "a", "b", "b", "c", "c"], run_id=np.zeros(6, int))
    fpr = summarise(outcomes, resamples=200).fpr
    assert fpr.low < fpr.high  # one cluster would give the same rate in every resample


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"verdict": np.array([True, False])}, "verdict"),
        ({"valid": np.ones((6, 2), dtype=bool)}, "flagged_per_step"),
        ({"verdict": np.ones(6, dtype=int)}, "verdict"),
        ({"flagged_at_end": np.ones(5, dtype=bool)}, "flagged_at_end"),
        ({"mode": "sometimes"}, "mode"),
        ({"behaviour": ["normal"] * 5 + ["teleport"]}, "behaviour"),
        ({"dataset": ["a"] * 5 + [""]}, "dataset"),
        ({"run_statistic": np.array(["x"] * 6)}, "run_statistic"),
        ({"flagged_per_step": np.ones((6, 3), dtype=bool)}, "flagged_per_step"),
    ],
)
def test_bad_outcomes_name_the_field(changes: dict[str, object], field: str) -> None:
    with pytest.raises(InputError, match=field):
        hand_outcomes(**changes)


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        ({"successes": np.array([True, True]), "trials": np.array([True, False])}, "at most"),
        ({"successes": np.array([True])}, "successes"),
        ({"trials": np.array([1.0, 1.0])}, "trials"),
        ({"level": 1.5}, "level"),
        ({"resamples": 0}, "resamples"),
        ({"rng": 0}, "rng"),
    ],
)
def test_bad_rate_arguments(arguments: dict[str, object], message: str) -> None:
    call = {
        "successes": np.array([True, False]),
        "trials": np.array([True, True]),
        "run_id": np.array([0, 1]),
        "rng": np.random.default_rng(0),
    }
    with pytest.raises(InputError, match=message):
        rate_with_interval(**(call | arguments))


def test_bad_summary_arguments() -> None:
    with pytest.raises(InputError, match="target_fpr"):
        summarise(hand_outcomes(), target_fpr=1.5)
    with pytest.raises(InputError, match="level"):
        summarise(hand_outcomes(), level=0.0)


def test_long_roc_curves_are_thinned_in_json_with_both_ends() -> None:
    from swarmguard.evaluation.metrics import ROC_POINTS_KEPT

    fpr = np.linspace(0.0, 1.0, 5000)
    curve = RocCurve(fpr, np.sqrt(fpr), 0.6, 0.5, 0.7, 10, 20)
    stored = curve.to_dict()
    assert len(stored["fpr"]) == ROC_POINTS_KEPT
    assert stored["fpr"][0] == 0.0 and stored["fpr"][-1] == 1.0 and stored["tpr"][-1] == 1.0
    short = RocCurve(fpr[:10], fpr[:10], 0.5, 0.4, 0.6, 1, 1).to_dict()
    assert short["fpr"] == fpr[:10].tolist()


def test_paired_difference_interval_cancels_what_the_pairs_share() -> None:
    rng = np.random.default_rng(3)
    shared = rng.random(400) < 0.5  # the luck both ways of a scene share
    first = shared | (rng.random(400) < 0.1)
    value, low, high = paired_difference_interval(first, shared, np.random.default_rng(0))
    assert value == pytest.approx(first.mean() - shared.mean())
    assert low < value < high and high - low < 0.08  # unpaired, the interval would be ~0.14 wide
    same = paired_difference_interval(shared, shared, np.random.default_rng(0))
    assert same == (0.0, 0.0, 0.0)


def test_paired_difference_interval_refuses_bad_pairs() -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(InputError, match="one value each"):
        paired_difference_interval(np.ones(3), np.ones(4), rng)
    with pytest.raises(InputError, match="NaN"):
        paired_difference_interval(np.array([1.0, np.nan]), np.ones(2), rng)
    with pytest.raises(InputError, match="first"):
        paired_difference_interval(np.array(["a"]), np.ones(1), rng)
