"""Identification: one-step residuals of real and simulated runs, and the perturbation fit."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from swarmguard.data import read_dataset
from swarmguard.errors import ConfigurationError, InputError
from swarmguard.identification import (
    identify,
    one_step_residuals,
    residual_quantiles,
    simulate_residuals,
    split_runs,
)
from swarmguard.simulation import PRESETS, Realism
from swarmguard.simulation.generate import DatasetJob, generate_dataset


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory, lab_runs: Path):
    from swarmguard.data.importers.reference import import_reference

    out = tmp_path_factory.mktemp("lab")
    report = import_reference(lab_runs, out)
    return read_dataset(report.datasets["hardware"])


def _simulated(tmp_path: Path, realism: Realism, runs: int = 12, seed: int = 0):
    preset = dataclasses.replace(PRESETS["hardware"], realism=realism)
    job = DatasetJob(runs=runs, preset=preset, seed=seed)
    return read_dataset(generate_dataset(tmp_path / f"sim-{seed}", job, workers=1))


def test_our_own_runs_are_predicted_exactly(tmp_path: Path) -> None:
    residuals = one_step_residuals(_simulated(tmp_path, Realism()))
    assert len(residuals) > 100
    assert residuals.error_m.max() < 1e-9
    assert set(residuals.step.tolist()) >= {0, 1, 2}


def test_motion_noise_shows_in_the_residuals_at_its_size(tmp_path: Path) -> None:
    residuals = one_step_residuals(_simulated(tmp_path, Realism(motion_noise_std=0.004), 30))
    # the residual of a step is the noise of that step (the next starts from where it landed)
    np.testing.assert_allclose(residuals.residual.std(axis=0), 0.004, rtol=0.15)


def test_lab_residuals_match_the_published_measurement(lab) -> None:
    """SPEC §11 on all 206 runs: median 2 mm, p90 2.6 cm, first step median 1.3 cm, direction
    error 1.3° on long steps; these 72 runs lie close."""
    residuals = one_step_residuals(lab)
    error = residuals.error_m
    assert 1500 < len(residuals) < 2000
    assert 0.001 < np.median(error) < 0.005
    assert 0.015 < np.quantile(error, 0.9) < 0.04
    assert 0.008 < np.median(error[residuals.step == 0]) < 0.02
    full = residuals.variant == "hardware-full"
    assert np.median(error[full]) > 3 * np.median(error[~full])
    table = residual_quantiles(residuals, (0.9,), report=True)
    assert table["neighbour < 0.6 m"][1][0] > 3 * table["neighbour > 1 m"][1][0]


def test_split_runs_holds_out_each_variant_and_is_seeded(lab) -> None:
    fit, held = split_runs(lab, 0.5, seed=0)
    assert len(np.intersect1d(fit, held)) == 0 and len(fit) + len(held) == 72
    again, _ = split_runs(lab, 0.5, seed=0)
    np.testing.assert_array_equal(fit, again)
    with pytest.raises(InputError, match="holdout"):
        split_runs(lab, 1.0, seed=0)


def test_simulated_copies_start_where_the_real_runs_did(lab) -> None:
    runs = lab.runs.run_id.to_numpy()[:3]
    residuals = simulate_residuals(lab, runs, PRESETS["hardware"], Realism(), replicates=2)
    assert residuals.error_m.max() < 1e-9
    assert len(np.unique(residuals.run_id)) == 6


def test_identify_recovers_a_known_noise(tmp_path: Path) -> None:
    """Runs simulated with a known perturbation stand in for real ones; the fit finds it."""
    truth = Realism(step_length_spread=0.05, motion_noise_std=0.003)
    stand_in = _simulated(tmp_path, truth, runs=24, seed=3)
    fixed = {
        "heading_error_std_deg": 0.05,
        "first_step_noise_std": 1e-4,
        "contact_noise_std": 1e-4,
        "contact_step_spread": 1e-3,
        "slip_probability": 1e-3,
        "slip_std": 0.005,
        "robot_step_spread": 1e-3,
        "robot_heading_std_deg": 0.05,
        "run_noise_spread": 0.0,
    }
    result = identify(
        stand_in, PRESETS["hardware"], holdout=0.25, trials=40, replicates=2, fixed=fixed
    )
    assert 0.5 < result.realism.step_length_spread / 0.05 < 2.0
    assert 0.33 < result.realism.motion_noise_std / 0.003 < 3.0
    rows = {row["stratum"]: row for row in result.comparison()}
    real, identified = rows["all"]["real"], rows["all"]["identified"]
    assert 0.6 < identified[0] / real[0] < 1.6
    assert rows["all"]["base"][1] < 1e-9


def test_identify_refuses_unknown_fixed_perturbations(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="unknown perturbation"):
        identify(_simulated(tmp_path, Realism(), 4), PRESETS["hardware"], fixed={"wobble": 1.0})


def test_identify_refuses_a_penalty_that_is_not_positive(tmp_path: Path) -> None:
    with pytest.raises(ConfigurationError, match="lighter_penalty"):
        identify(_simulated(tmp_path, Realism(), 4), PRESETS["hardware"], lighter_penalty=0.0)


def test_residuals_of_antagonists_on_request(lab) -> None:
    everyone = one_step_residuals(lab, behaviours=None)
    normal = one_step_residuals(lab)
    assert set(normal.behaviour.tolist()) == {"normal"}
    assert {"normal", "weibull", "aggressive_weibull", "sneaky", "spoofing"} <= set(
        everyone.behaviour.tolist()
    )
    # the normal robots' rows are the same, whoever else is reported
    kept = everyone.select(everyone.behaviour == "normal")
    np.testing.assert_array_equal(kept.residual, normal.residual)
    weibull = one_step_residuals(lab, behaviours=["weibull"])
    assert set(weibull.behaviour.tolist()) == {"weibull"}
    # a biased antagonist errs more, for its step, than a normal robot does
    assert np.median(weibull.relative_error) > 3 * np.median(normal.relative_error)


def test_an_unknown_behaviour_is_refused(lab) -> None:
    with pytest.raises(InputError, match="behaviours: unknown"):
        one_step_residuals(lab, behaviours=["weibul"])
