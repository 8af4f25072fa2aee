"""The online detector: step by step, the same decisions as offline; faults counted, not fatal."""

from __future__ import annotations

import dataclasses
import itertools
import json
from pathlib import Path

import numpy as np
import pytest

from swarmguard.behaviours import Normal
from swarmguard.detection import Detector, OnlineDetector, calibrate, score_run
from swarmguard.detection import online as online_module
from swarmguard.detection.online import _Swarm
from swarmguard.errors import InputError
from swarmguard.geometry import ConvexPolygon
from swarmguard.pretrained import default_detector
from swarmguard.simulation import PRESETS, Scenario, SimulationConfig, simulate

SIM = PRESETS["sim"]


@pytest.fixture(scope="module")
def runs() -> list:
    """Six simulated runs with antagonists of two kinds, and the default detector's model."""
    scenarios = [SIM.sample(seed, ["spoofing", "weibull"]) for seed in range(6)]
    return list(simulate(scenarios, SIM.simulation_config()).runs())


def _tuning_log_likelihoods(detector: Detector) -> tuple[np.ndarray, list]:
    """(robots, T) log-likelihoods of 12 simulated normal runs under the detector's model (NaN
    past each run's end), and each run's scores."""
    tuning = simulate([SIM.sample(100 + s, []) for s in range(12)], SIM.simulation_config())
    scores = [
        score_run(detector.model, run.scenario.polygon.vertices, run.broadcast_positions)
        for run in tuning.runs()
    ]
    steps = max(s.log_likelihood.shape[1] for s in scores)
    values = np.concatenate(
        [np.pad(s.log_likelihood, ((0, 0), (0, steps - s.log_likelihood.shape[1])),
                constant_values=np.nan) for s in scores]
    )  # fmt: skip
    return values, scores


@pytest.fixture(
    scope="module",
    params=["mean", "naive", "binomial", "joint", "banded", "swarm-fdr", "swarm-fdr-final"],
)
def detector(request: pytest.FixtureRequest) -> Detector:
    """The default model with a criterion calibrated on 12 normal runs; "banded": the mean
    criterion in two swarm-size bands, each robot decided at its own band's threshold;
    "swarm-fdr": joint, the robots of a swarm decided together by Benjamini-Hochberg (anytime),
    "swarm-fdr-final" the same for mean, final."""
    shipped = default_detector()
    values, scores = _tuning_log_likelihoods(shipped)
    if request.param.startswith("swarm-fdr"):
        final = request.param.endswith("final")
        calibration = calibrate(
            "mean" if final else "joint", values, np.isfinite(values), fpr=0.1,
            mode="final" if final else "anytime",
        )  # fmt: skip
        calibration = dataclasses.replace(calibration, swarm_fdr=0.3)
        return dataclasses.replace(shipped, calibration=calibration)
    if request.param != "banded":
        calibration = calibrate(request.param, values, np.isfinite(values), fpr=0.1)
        return dataclasses.replace(shipped, calibration=calibration)
    sizes = np.concatenate([np.full(len(s), len(s)) for s in scores])
    bands = np.where(sizes <= 10, "small", "large")
    calibration = calibrate(
        "mean", values, np.isfinite(values), fpr=0.1, strata=bands, by_swarm_size=True,
        stratum_sizes={"small": (1, 10), "large": (11, None)},
    )  # fmt: skip
    assert calibration.strata[0].threshold != calibration.strata[1].threshold
    return dataclasses.replace(shipped, calibration=calibration)


def test_step_by_step_decisions_equal_offline_bit_for_bit(runs: list, detector: Detector) -> None:
    flags = 0
    for run_id, run in enumerate(runs):
        polygon = run.scenario.polygon.vertices
        offline = detector.decide(score_run(detector.model, polygon, run.broadcast_positions))
        online = OnlineDetector(detector)
        ids = np.arange(run.broadcast_positions.shape[1]) + 100  # ids, not indices
        for step, positions in enumerate(run.broadcast_positions):
            update = online.update(step, ids, positions, polygon, swarm=run_id)
            if step == 0:
                assert np.isnan(update.log_likelihood).all()
                continue
            action = step - 1
            np.testing.assert_array_equal(update.statistic, offline.statistic[:, action])
            np.testing.assert_array_equal(update.p_values, offline.p_values[:, action])
            np.testing.assert_array_equal(update.flagged, offline.standing[:, action])
        np.testing.assert_array_equal(update.first_flag_step, offline.first_flag_step)
        flags += int(offline.verdict.sum())
    assert flags > 0  # the decisions compared flag someone


def test_a_criterion_without_a_running_statistic_is_recomputed_to_the_same_decisions(
    runs: list, monkeypatch: pytest.MonkeyPatch
) -> None:
    detector = default_detector()
    run = runs[1]
    polygon, ids = run.scenario.polygon.vertices, np.arange(run.broadcast_positions.shape[1])
    running, recomputed = OnlineDetector(detector), OnlineDetector(detector)
    running.update(0, ids, run.broadcast_positions[0], polygon)
    monkeypatch.setattr(online_module, "running_statistic", lambda criterion, robots: None)
    recomputed.update(0, ids, run.broadcast_positions[0], polygon)
    for step, positions in enumerate(run.broadcast_positions[1:], start=1):
        keep = ids[(ids + step) % 5 != 0]  # robots missing now and then
        mine, theirs = (
            online.update(step, keep, positions[keep], polygon) for online in (running, recomputed)
        )
        np.testing.assert_array_equal(mine.statistic, theirs.statistic)
        np.testing.assert_array_equal(mine.flagged, theirs.flagged)
    assert np.isfinite(mine.statistic).any()
    assert recomputed._swarms[0].running is None and running._swarms[0].running is not None


def test_missing_late_and_repeated_robots_and_steps_are_handled(runs: list) -> None:
    online = OnlineDetector(default_detector())
    run = runs[0]
    polygon, positions = run.scenario.polygon.vertices, run.broadcast_positions
    ids = np.arange(positions.shape[1])
    online.update(0, ids[1:], positions[0, 1:], polygon)  # robot 0 joins late
    update = online.update(1, ids[:-1], positions[1, :-1], polygon)  # the last one is lost
    assert np.isnan(update.log_likelihood[0])  # robot 0: no action yet
    assert np.isfinite(update.log_likelihood[1:]).all()
    assert not online.update(1, ids, positions[1], polygon).accepted  # a repeat
    assert not online.update(0, ids, positions[0], polygon).accepted  # going back
    assert online.refused == 2
    after_gap = online.update(5, ids, positions[5], polygon)  # steps 2-4 never came
    assert np.isnan(after_gap.log_likelihood).all()  # no one-step action across a gap
    again = online.update(6, ids, positions[6], polygon)
    assert np.isfinite(again.log_likelihood).all()
    with pytest.raises(InputError, match="each robot once"):
        online.update(7, [1, 1], positions[7, :2], polygon)
    with pytest.raises(InputError, match="NaN or inf"):
        online.update(7, [1], [[np.nan, 0.0]], polygon)


def test_a_restarted_detector_goes_on_where_it_stopped(runs: list, tmp_path: Path) -> None:
    run = runs[1]
    polygon, positions = run.scenario.polygon.vertices, run.broadcast_positions
    ids = np.arange(positions.shape[1])
    whole, first = OnlineDetector(default_detector()), OnlineDetector(default_detector())
    for step in range(len(positions)):
        expected = whole.update(step, ids, positions[step], polygon)
        if step < 4:
            first.update(step, ids, positions[step], polygon)
    path = first.save(tmp_path / "online.json")
    resumed = OnlineDetector(default_detector())
    resumed.load(path)
    for step in range(4, len(positions)):
        update = resumed.update(step, ids, positions[step], polygon)
    np.testing.assert_array_equal(update.statistic, expected.statistic)
    np.testing.assert_array_equal(update.first_flag_step, expected.first_flag_step)
    path.write_text(json.dumps({"version": 99}))
    with pytest.raises(InputError, match="version"):
        resumed.load(path)


def test_as_a_step_hook_with_the_countermeasure_it_excludes_the_antagonist() -> None:
    detector = default_detector()
    scenarios = [SIM.sample(seed, ["brute_force"]) for seed in range(4)]
    config = dataclasses.replace(SIM.simulation_config(), countermeasure=True)
    online = OnlineDetector(detector)
    result = simulate(scenarios, config, step_hook=online)
    for run_id, run in enumerate(result.runs()):
        antagonist = int(np.flatnonzero(run.is_antagonist)[0])
        assert run.flagged_step[antagonist] >= 0 and not run.success[antagonist]
        offline = detector.decide(
            score_run(detector.model, run.scenario.polygon.vertices, run.broadcast_positions)
        ).first_flag_step
        # until the first exclusion the swarm is whole, and both views agree
        first = run.flagged_step[run.flagged_step >= 0].min()
        assert offline[offline >= 0].min() == first, run_id
        np.testing.assert_array_equal(run.flagged_step == first, offline == first)


def test_trust_falls_log_linearly_from_its_bar_to_the_flag_level() -> None:
    detector = default_detector()
    online = OnlineDetector(detector, trust_from=8.0)
    level = detector.calibration.flag_level(5)
    p_values = np.array([np.nan, 1.0, 8 * level, 4 * level, level, 0.0])
    flagged = np.array([False] * 5 + [True])
    swarm = _Swarm()
    rows = swarm.rows_of(np.arange(5))
    np.testing.assert_allclose(
        online._trust(swarm, rows, p_values[1:], flagged[1:]), [1, 1, 2 / 3, 0, 0], atol=1e-12
    )
    assert online._trust(swarm, rows[:1], p_values[:1], flagged[:1]).tolist() == [1]
    unweighted = OnlineDetector(detector)._trust(swarm, rows, p_values[1:], flagged[1:])
    assert unweighted.tolist() == [1] * 4 + [0]
    for bad in (1.0, 0.5, float("inf"), "8"):
        with pytest.raises(InputError, match="trust_from"):
            OnlineDetector(detector, trust_from=bad)  # type: ignore[arg-type]


def test_flagging_below_the_level_spares_robots_whose_trust_is_gone() -> None:
    """With ``flag_below``, a robot whose p-value is at the level but above the lower bar keeps
    no trust and no flag; below the bar it is flagged as before."""
    detector = default_detector()
    run = simulate([SIM.sample(5, ["sneaky"])], SIM.simulation_config()).run(0)
    ids = np.arange(run.broadcast_positions.shape[1])
    polygon = run.scenario.polygon.vertices
    at_level = OnlineDetector(detector, trust_from=8.0)
    below = OnlineDetector(detector, trust_from=8.0, flag_below=0.5)
    spared = 0
    for step, positions in enumerate(run.broadcast_positions):
        plain = at_level.update(step, ids, positions, polygon)
        lower = below.update(step, ids, positions, polygon)
        np.testing.assert_array_equal(lower.p_values, plain.p_values)
        assert not (lower.flagged & ~plain.flagged).any()
        between = plain.flagged & ~lower.flagged
        assert (lower.trust[between] == 0).all()
        spared += int(between.sum())
    assert spared > 0 and lower.flagged.any()
    with pytest.raises(InputError, match="flag_below"):
        OnlineDetector(detector, flag_below=0.5)  # without trust, no ground is taken
    with pytest.raises(InputError, match="flag_below"):
        OnlineDetector(detector, trust_from=8.0, flag_below=1.5)


def test_a_second_judge_flags_in_the_band_only_the_robots_it_flags_too() -> None:
    """With ``confirm``, a robot between the lower bar and the level is flagged once the second
    judge holds it flagged: never beyond the detector's own flags at the level, never fewer
    than the lower bar's; the detector itself as its own second judge gives back its flags at
    the level. A restart mid-run goes on with the second judge's memory."""
    detector = default_detector()
    run = simulate([SIM.sample(5, ["sneaky"])], SIM.simulation_config()).run(0)
    ids = np.arange(run.broadcast_positions.shape[1])
    polygon = run.scenario.polygon.vertices
    log_p, _ = _tuning_log_likelihoods(detector)
    second = dataclasses.replace(
        detector, calibration=calibrate("mean", log_p, np.isfinite(log_p), fpr=0.02)
    )
    at_level = OnlineDetector(detector, trust_from=8.0)
    lower = OnlineDetector(detector, trust_from=8.0, flag_below=0.5)
    confirmed = OnlineDetector(detector, trust_from=8.0, flag_below=0.5, confirm=second)
    itself = OnlineDetector(detector, trust_from=8.0, flag_below=0.5, confirm=detector)
    restarted = OnlineDetector(detector, trust_from=8.0, flag_below=0.5, confirm=second)
    in_band = spared = 0  # robot-steps flagged in the band, and spared there
    for step, positions in enumerate(run.broadcast_positions):
        plain = at_level.update(step, ids, positions, polygon)
        bar = lower.update(step, ids, positions, polygon)
        both = confirmed.update(step, ids, positions, polygon)
        assert confirmed.confirming is not None
        by_second = confirmed.confirming.latest[0].flagged
        np.testing.assert_array_equal(both.p_values, plain.p_values)
        assert not (both.flagged & ~plain.flagged).any() and not (bar.flagged & ~both.flagged).any()
        assert not (both.flagged & ~bar.flagged & ~by_second).any()
        in_band += int((both.flagged & ~bar.flagged).sum())
        spared += int((plain.flagged & ~both.flagged).sum())
        own = itself.update(step, ids, positions, polygon)
        np.testing.assert_array_equal(own.flagged, plain.flagged)
        if step == len(run.broadcast_positions) // 2:
            restarted.restore(json.loads(json.dumps(confirmed.state())))
        elif step > len(run.broadcast_positions) // 2:
            again = restarted.update(step, ids, positions, polygon)
            np.testing.assert_array_equal(again.flagged, both.flagged)
            np.testing.assert_array_equal(again.trust, both.trust)
    assert in_band > 0 and spared > 0
    with pytest.raises(InputError, match="second judge"):
        OnlineDetector(detector, trust_from=8.0, flag_below=0.5).restore(confirmed.state())
    with pytest.raises(InputError, match="second judge"):
        restarted.restore(lower.state())
    with pytest.raises(InputError, match="flag_below < 1"):
        OnlineDetector(detector, trust_from=8.0, confirm=second)


def test_trust_falls_at_most_trust_fall_a_step_and_recovers_at_once() -> None:
    detector = default_detector()
    online = OnlineDetector(detector, trust_from=8.0, trust_fall=0.25)
    level = detector.calibration.flag_level(3)
    swarm = _Swarm()
    ids = swarm.rows_of(np.arange(3))
    unflagged = np.zeros(3, dtype=bool)
    suspect = np.array([1.0001 * level, 1.0001 * level, 1.0])  # no trust, no trust, full
    falls = [online._trust(swarm, ids, suspect, unflagged) for _ in range(2)]
    np.testing.assert_allclose(falls, [[0.75, 0.75, 1.0], [0.5, 0.5, 1.0]], atol=1e-3)
    recovered = online._trust(swarm, ids, np.array([1.0001 * level, 1.0, 1.0]), unflagged)
    np.testing.assert_allclose(recovered, [0.25, 1.0, 1.0], atol=1e-3)
    assert online._trust(swarm, ids, suspect, np.array([True, False, False]))[0] == 0.0
    for bad in (0.0, 1.5, -0.1, "0.1"):
        with pytest.raises(InputError, match="trust_fall"):
            OnlineDetector(detector, trust_fall=bad)  # type: ignore[arg-type]


def test_as_a_step_hook_trust_falls_by_trust_fall_and_survives_a_restart() -> None:
    detector = default_detector()
    scenarios = [SIM.sample(seed, ["weibull"]) for seed in range(2)]
    config = dataclasses.replace(
        SIM.simulation_config(), countermeasure=True, trust_weight=0.5, max_steps=8
    )
    online = OnlineDetector(detector, trust_from=1e6, trust_fall=0.1)  # all trusted less
    trusts: list[dict[int, float]] = []

    def hook(view: object) -> object:
        verdict = online(view)  # type: ignore[arg-type]
        swarm = online._swarms[0]
        trusts.append(dict(zip(swarm.known.tolist(), swarm.trust.tolist(), strict=True)))
        return verdict

    simulate(scenarios[:1], config, step_hook=hook)
    drops = [  # among robots still unflagged (a flag takes all trust at once)
        before[r] - after[r]
        for before, after in itertools.pairwise(trusts)
        for r in after
        if r in before and after[r]
    ]
    assert max(drops) == pytest.approx(0.1)
    restored = OnlineDetector(detector, trust_from=1e6, trust_fall=0.1)
    restored.restore(json.loads(json.dumps(online.state())))
    before, after = online._swarms[0], restored._swarms[0]
    for name in ("known", "trust", "lengths", "first_flag", "worst", "last_step"):
        np.testing.assert_array_equal(getattr(after, name), getattr(before, name))
    every = np.arange(len(before.known))
    for mine, theirs in zip(after.records(every), before.records(every), strict=True):
        np.testing.assert_array_equal(mine, theirs)


def test_as_a_step_hook_with_trust_it_scores_in_the_weighted_cells_the_swarm_used() -> None:
    detector = default_detector()
    scenarios = [SIM.sample(seed, ["weibull"]) for seed in range(3)]
    config = dataclasses.replace(
        SIM.simulation_config(), countermeasure=True, trust_weight=1.0, max_steps=15
    )
    weights_seen: list[np.ndarray] = []
    online = OnlineDetector(detector, trust_from=1e6)  # nearly everyone is trusted less

    def hook(view: object) -> object:
        weights_seen.append(view.power_weights)  # type: ignore[attr-defined]
        return online(view)  # type: ignore[arg-type]

    result = simulate(scenarios, config, step_hook=hook)
    assert any((w < 0).any() for w in weights_seen)
    for run_id, run in enumerate(result.runs()):
        held, _, _ = online.robot_record(0, swarm=run_id)
        plain = score_run(detector.model, run.scenario.polygon.vertices, run.broadcast_positions)
        steps = len(held)
        # scored in the weighted cells, not in the Voronoi cells the swarm no longer used
        assert not np.allclose(held, plain.log_likelihood[0, :steps], atol=1e-3)
        assert np.isfinite(held).all()


def test_excluded_robots_are_in_no_context_and_score_no_action(runs: list) -> None:
    detector = default_detector()
    run = runs[2]
    polygon, positions = run.scenario.polygon.vertices, run.broadcast_positions
    ids = np.arange(positions.shape[1])
    online = OnlineDetector(detector, settle_steps=0)
    online.update(0, ids, positions[0], polygon)
    update = online.update(1, ids, positions[1], polygon, excluded_ids=[0])
    assert np.isnan(update.log_likelihood[0])
    without_zero = score_run(detector.model, polygon, positions[:2, 1:]).log_likelihood[:, 0]
    np.testing.assert_allclose(update.log_likelihood[1:], without_zero, rtol=1e-5)


def test_robots_whose_cell_an_exclusion_changed_settle_before_they_are_scored(
    runs: list, tmp_path: Path
) -> None:
    run = runs[2]
    polygon, positions = run.scenario.polygon.vertices, run.broadcast_positions
    ids = np.arange(positions.shape[1])
    online = OnlineDetector(default_detector(), settle_steps=2)
    for step in range(3):
        online.update(step, ids, positions[step], polygon)
    first = online.update(3, ids, positions[3], polygon, excluded_ids=[0])
    settling = np.isnan(first.log_likelihood[1:])
    assert settling.any() and not settling.all()  # the neighbours of robot 0, not everyone
    online.save(tmp_path / "online.json")
    restarted = OnlineDetector(default_detector(), settle_steps=2)
    restarted.load(tmp_path / "online.json")
    for detector in (online, restarted):
        second = detector.update(4, ids, positions[4], polygon, excluded_ids=[0])
        np.testing.assert_array_equal(np.isnan(second.log_likelihood[1:]), settling)
        third = detector.update(5, ids, positions[5], polygon, excluded_ids=[0])
        assert np.isfinite(third.log_likelihood[1:]).all()  # settled; no new exclusion
    with pytest.raises(InputError, match="settle_steps"):
        OnlineDetector(default_detector(), settle_steps=-1)


def test_a_lone_robot_and_a_square_work() -> None:
    square = [[0, 0], [4, 0], [4, 4], [0, 4]]
    result = simulate(
        [Scenario(ConvexPolygon(square), [[1.0, 1.0]], [Normal()])],
        SimulationConfig(dynamics="kinematic"),
    )
    online = OnlineDetector(default_detector())
    for step, positions in enumerate(result.run(0).broadcast_positions):
        update = online.update(step, [0], positions, square)
    assert update.accepted and update.log_likelihood.shape == (1,)
    silent = online.update(step + 1, [], np.zeros((0, 2)), square)  # every message lost
    assert silent.accepted and silent.flagged.shape == (0,)


def test_it_is_made_from_a_detector_file_too(tmp_path: Path) -> None:
    from swarmguard.detection import save_detector

    path = save_detector(tmp_path / "d.detector", default_detector())
    assert OnlineDetector(path).detector.calibration == default_detector().calibration


def test_a_clockwise_area_has_its_area_for_the_envelope() -> None:
    """The lab's area files go clockwise; the envelope reads 8 m² over 4 robots either way."""
    import warnings

    from swarmguard.pretrained import load_named_detector

    counter_clockwise = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 2.0], [0.0, 2.0]])
    positions = np.array([[1.0, 0.5], [3.0, 0.5], [1.0, 1.5], [3.0, 1.5]])
    said = []
    for polygon in (counter_clockwise, counter_clockwise[::-1]):
        online = OnlineDetector(load_named_detector("hera-lab"))
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            online.update(0, [1, 2, 3, 4], positions, polygon)
        said.append([str(w.message) for w in caught])
    assert said[0] == said[1] and not any("m² per robot (" in line for line in said[0])
