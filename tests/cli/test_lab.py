"""`swarmguard identify`, `detectors` and `experiment lab`, end to end on tiny inputs."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from swarmguard.cli import app
from swarmguard.pretrained import load_named_detector
from swarmguard.simulation import PRESETS, Realism, load_preset
from swarmguard.simulation.generate import DatasetJob, generate_dataset

runner = CliRunner()


@pytest.fixture(scope="module")
def stand_in_lab(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Simulated runs with a known perturbation, standing in for real ones."""
    preset = dataclasses.replace(
        PRESETS["hardware"], realism=Realism(step_length_spread=0.05, motion_noise_std=0.002)
    )
    root = tmp_path_factory.mktemp("stand-in")
    return generate_dataset(root / "lab", DatasetJob(8, preset, seed=4), workers=1)


def test_identify_writes_a_preset_that_simulate_takes(stand_in_lab: Path, tmp_path: Path) -> None:
    out = tmp_path / "lab.toml"
    args = ["identify", "--data", str(stand_in_lab), "--out", str(out), "--trials", "4"]
    result = runner.invoke(app, [*args, "--replicates", "1"])
    assert result.exit_code == 0, result.output
    assert "held-out runs" in result.output and "first step" in result.output
    preset = load_preset(out)
    assert preset.name == "lab" and preset.robots == (3, 5)
    assert preset.realism.perturbs_motion
    assert out.read_text().startswith("# Identified by swarmguard: swarmguard identify --data")
    simulated = runner.invoke(
        app, ["simulate", "--runs", "2", "--preset", str(out), "--out", str(tmp_path / "d")]
    )
    assert simulated.exit_code == 0, simulated.output


def test_identify_reports_bad_arguments(stand_in_lab: Path, tmp_path: Path) -> None:
    result = runner.invoke(
        app, ["identify", "--data", str(stand_in_lab), "--out", str(tmp_path / "lab.json")]
    )
    assert result.exit_code == 2 and ".toml" in result.output
    result = runner.invoke(
        app, ["identify", "--data", str(tmp_path / "none"), "--out", str(tmp_path / "lab.toml")]
    )
    assert result.exit_code == 2 and not (tmp_path / "lab.toml").exists()


def test_detectors_lists_the_shipped_detectors() -> None:
    result = runner.invoke(app, ["detectors"])
    assert result.exit_code == 0, result.output
    assert "default" in result.output and "hera-lab" in result.output


def test_a_shipped_detector_is_named_and_an_unknown_one_refused(tmp_path: Path) -> None:
    result = runner.invoke(
        app, ["demo", "--out", str(tmp_path), "--detector", "hera-lab", "--robots", "4"]
    )
    assert result.exit_code == 0, result.output
    result = runner.invoke(app, ["demo", "--out", str(tmp_path), "--detector", "no-such"])
    assert result.exit_code == 2 and "swarmguard detectors" in result.output


def test_experiment_lab_end_to_end_at_a_tiny_scale(lab_runs: Path, tmp_path: Path) -> None:
    out = tmp_path / "lab"
    args = ["experiment", "lab", "--reference", str(lab_runs), "--out", str(out), "--folds", "2"]
    tiny = ["--train-runs", "30", "--tuning-runs", "60", "--trials", "2", "--epochs", "1"]
    result = runner.invoke(app, [*args, *tiny, "--workers", "1"])
    assert result.exit_code == 0, result.output
    report = (out / "report" / "report.md").read_text()
    assert "2-fold cross-validation over 72 runs" in report and "Residuals, fold 1" in report
    metrics = json.loads((out / "report" / "metrics.json").read_text())
    assert {"sim joint 5%", "lab mean 5%"} <= set(metrics["detectors"])
    normal = metrics["detectors"]["sim joint 5%"]["fpr"]["total"]
    assert normal == 179  # every normal robot decided on once, by a fold that did not fit it
    for nested in (
        "nested choice 5%",
        "nested choice 5%, threshold from real robots",
        "nested choice 5% among real-robot thresholds",
    ):
        assert metrics["detectors"][nested]["fpr"]["total"] == 179
    five_percent = ("sim joint 5%", "sim joint 5% 90% sure", "sim mean 5%", "sim naive 5%",
                    "lab joint 5%", "lab mean 5%", "lab naive 5%")  # fmt: skip
    penalties = {f"trained on penalty {t}" + c for t in (1, 4) for c in ("", ", cautious 4",
                 ", cautious 16", ", cautious 64")}  # fmt: skip
    ensemble = {f"residual ensemble {row}, no penalty chosen" for row in five_percent[::4]}
    for fold in (0, 1):  # each fold's choice, made on its own runs, is named with its figures
        chosen = report.split(f"- fold {fold}: ")[1].split(" (on its own runs: FPR ")[0]
        row, _, labs = chosen.removeprefix("residual ").partition(", ")
        assert chosen in ensemble or (row in five_percent and labs in penalties), chosen
        among_real = report.split(f"- fold {fold}, among real-robot thresholds: ")[1]
        row = among_real.removeprefix("residual ")
        assert row.startswith(("lab ", "ensemble lab ")), among_real  # thresholds of real robots
    assert "(4, 16), (1, 4), (1, 16), (1, 64), (4, 4), (4, 64)" in report
    penalty_64 = (out / "fold-1" / "lab-penalty-64.toml").read_text()
    assert "lighter_penalty 64" in penalty_64.splitlines()[0]
    assert (out / "fold-1" / "lloyd-penalty-1.pt").exists()
    for stem in ("1", "4", "4+1"):  # the residual models the nested choice also weighs
        assert (out / "fold-1" / f"residual-penalty-{stem}.pt").exists()
    assert (out / "report" / "residuals.png").stat().st_size > 10_000
    assert "Residuals, fold 1, cautious lab" in report
    cautious = (out / "fold-1" / "cautious-lab.toml").read_text()
    assert "lighter_penalty 16" in cautious.splitlines()[0]
    tuning = json.loads((out / "fold-1" / "data" / "tuning" / "manifest.json").read_text())
    assert tuning["job"]["preset"]["name"] == "cautious-lab-fold-1"  # calibrated on it
    training = json.loads((out / "fold-1" / "data" / "train" / "manifest.json").read_text())
    assert training["job"]["preset"]["name"] == "lab-fold-1"
    again = runner.invoke(app, [*args, *tiny, "--workers", "1"])
    assert again.exit_code == 0 and "identify fold 0" in again.output
    result = runner.invoke(app, ["experiment", "lab", "--out", str(out)])
    assert result.exit_code == 2 and "--reference" in result.output


def test_recalibrating_a_joint_detector_keeps_its_references(
    stand_in_lab: Path, tmp_path: Path
) -> None:
    out = tmp_path / "mine.detector"
    args = ["calibrate", "--model", "hera-lab", "--data", str(stand_in_lab), "--criterion", "joint"]
    result = runner.invoke(app, [*args, "--fpr", "0.1", "--out", str(out)])
    assert result.exit_code == 0, result.output
    mine, shipped = load_named_detector(out), load_named_detector("hera-lab")
    assert mine.calibration.criterion == shipped.calibration.criterion
    normal = mine.tuning["robots"]
    assert mine.calibration.n_tuning_robots == normal  # every robot set the threshold
    assert mine.calibration.threshold != shipped.calibration.threshold


def test_identify_records_a_lighter_penalty(stand_in_lab: Path, tmp_path: Path) -> None:
    out = tmp_path / "heavy.toml"
    args = ["identify", "--data", str(stand_in_lab), "--out", str(out), "--trials", "2"]
    result = runner.invoke(app, [*args, "--replicates", "1", "--lighter-penalty", "4"])
    assert result.exit_code == 0, result.output
    assert "--lighter-penalty 4" in out.read_text().splitlines()[0]
