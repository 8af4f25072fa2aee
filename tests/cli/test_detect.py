"""`swarmguard calibrate`, `evaluate` and `experiment`, end to end on tiny inputs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from swarmguard.cli import app
from swarmguard.data import read_dataset
from swarmguard.detection import load_detector
from swarmguard.models import build_model, save_model
from swarmguard.simulation import ScenarioPreset
from swarmguard.simulation.generate import DatasetJob, generate_dataset

runner = CliRunner()
SMALL = ScenarioPreset(name="small", robots=(3, 5), max_steps=6, dynamics="kinematic")


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("cli-detect")
    jobs = {
        "tuning": DatasetJob(25, SMALL, seed=1, shard_size=25),
        "test-spoofing": DatasetJob(4, SMALL, antagonists=("spoofing",), seed=2, shard_size=4),
        "test-brute_force": DatasetJob(4, SMALL, antagonists=("brute_force",), seed=3),
    }
    paths = {name: generate_dataset(root / name, job, workers=1) for name, job in jobs.items()}
    torch.manual_seed(0)
    model = build_model("set", row_hidden=[8], embedding=4, transforms=1, bins=4, hidden=[8])
    paths["model"] = save_model(root / "tiny.pt", model, {"note": "untrained"})
    return paths


def test_calibrate_writes_a_detector(inputs: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "mean.detector"
    args = ["calibrate", "--model", str(inputs["model"]), "--data", str(inputs["tuning"])]
    result = runner.invoke(app, [*args, "--out", str(out), "--fpr", "0.1"])
    assert result.exit_code == 0, result.output
    assert (
        f"detector: {out}" in result.output and "mean criterion, anytime, FPR 0.1" in result.output
    )
    detector = load_detector(out)
    assert detector.calibration.fpr == 0.1 and detector.model_metadata == {"note": "untrained"}
    assert detector.tuning["runs"] == 25
    bad = runner.invoke(app, [*args, "--out", str(out), "--criterion", "vote"])
    assert bad.exit_code == 2 and "naive, mean, binomial" in bad.output
    too_strict = runner.invoke(app, [*args, "--out", str(tmp_path / "x"), "--fpr", "0.001"])
    assert too_strict.exit_code == 2 and "give at least" in too_strict.output
    sure_out = tmp_path / "sure.detector"
    sure_args = ["--out", str(sure_out), "--fpr", "0.1", "--confidence", "0.9"]
    sure = runner.invoke(app, [*args, *sure_args])
    assert sure.exit_code == 0 and "FPR 0.1 (90% sure)" in sure.output, sure.output
    conservative = load_detector(sure_out).calibration
    assert conservative.confidence == 0.9
    assert conservative.threshold < detector.calibration.threshold  # a lower bar to be flagged
    unsure = runner.invoke(app, [*args, "--out", str(tmp_path / "y"), "--confidence", "1.5"])
    assert unsure.exit_code == 2 and "confidence" in unsure.output


def test_evaluate_writes_the_report_figures_and_scenarios(
    inputs: dict[str, Path], tmp_path: Path
) -> None:
    detector = tmp_path / "mean.detector"
    runner.invoke(
        app,
        ["calibrate", "--model", str(inputs["model"]), "--data", str(inputs["tuning"]),
         "--out", str(detector), "--fpr", "0.1"],
    )  # fmt: skip
    out = tmp_path / "report"
    data = ["--data", str(inputs["test-spoofing"]), "--data", str(inputs["test-brute_force"])]
    result = runner.invoke(app, ["evaluate", "--detector", str(detector), *data, "--out", str(out)])
    assert result.exit_code == 0, result.output
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics["detectors"]["mean"]["tpr"]) == {"spoofing", "brute_force"}
    assert "| detector | TPR" in (out / "report.md").read_text()
    for figure in ("rates.png", "per_step.png", "roc.png"):
        assert (out / figure).read_bytes()[:4] == b"\x89PNG"
    scenarios = sorted(p.name for p in (out / "scenarios").glob("*.png"))
    assert scenarios and all(n.startswith(("test-spoofing-run", "test-brute")) for n in scenarios)
    missing = runner.invoke(app, ["evaluate", "--detector", str(tmp_path / "none"), *data,
                                  "--out", str(out)])  # fmt: skip
    assert missing.exit_code == 2 and "is no file and not a shipped detector" in missing.output


def test_experiment_end_to_end_at_a_tiny_scale(tmp_path: Path) -> None:
    out = tmp_path / "experiment"
    args = ["experiment", "paper", "--out", str(out), "--scale", "0.005", "--models", "set"]
    args += ["--train-runs", "600"]
    result = runner.invoke(app, [*args, "--max-minutes", "0.02", "--workers", "1"])
    assert result.exit_code == 0, result.output
    report = (out / "report" / "report.md").read_text()
    assert "set mean 5%" in report and "Not measured" in report  # 1 % needs more tuning robots
    assert "- set mean 5% 90% sure: " in report  # so does being sure of 5 % with ~24 robots
    assert "| training | train | 3 | 350 |" in report  # 600 × 0.005 runs, beside the paper's
    assert "| test-spoofing | test | 5 | 1000 |" in report
    assert "| tuning | tuning | 2 | 100 |" in report  # 400 × 0.005: four times the paper's
    assert (out / "models" / "set.pt").exists() and list((out / "detectors").glob("*.detector"))
    assert json.loads((out / "report" / "timings.json").read_text())["train_minutes_set"] > 0
    assert "## Time\n\nThis invocation, with 1 worker process, in minutes of wall time: " in report
    assert " after training; " in report and "beside it" not in report  # one worker: in turn
    again = runner.invoke(app, [*args, "--max-minutes", "0.02", "--workers", "1"])
    rewritten = (out / "report" / "report.md").read_text()
    assert again.exit_code == 0 and rewritten.split("## Time")[0] == report.split("## Time")[0]
    unknown = runner.invoke(app, ["experiment", "ablation", "--out", str(out)])
    assert unknown.exit_code == 2 and "expected 'paper'" in unknown.output


def test_calibrate_and_evaluate_on_some_runs_only(inputs: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "part.detector"
    args = ["calibrate", "--model", str(inputs["model"]), "--data", str(inputs["tuning"])]
    result = runner.invoke(app, [*args, "--out", str(out), "--fpr", "0.2", "--runs", "0-11"])
    assert result.exit_code == 0, result.output
    assert load_detector(out).tuning["runs"] == 12
    recalibrate = ["calibrate", "--model", str(out), "--data", str(inputs["tuning"]), "--fpr=0.2"]
    again = runner.invoke(
        app, [*recalibrate, "--out", str(tmp_path / "re.detector"), "--fpr", "0.2"]
    )
    assert again.exit_code == 0, again.output  # a detector's model, recalibrated
    report = tmp_path / "report"
    evaluate = ["evaluate", "--detector", str(out), "--data", str(inputs["tuning"])]
    result = runner.invoke(app, [*evaluate, "--out", str(report), "--runs", "12-24"])
    assert result.exit_code == 0, result.output
    metrics = json.loads((report / "metrics.json").read_text())
    assert metrics["detectors"]["part"]["fpr"]["total"] < 60
    bad = runner.invoke(app, [*args, "--out", str(out), "--runs", "5-x"])
    assert bad.exit_code == 2 and "--runs" in bad.output


def test_calibrating_on_the_models_training_data_is_refused_unless_allowed(
    inputs: dict[str, Path], tmp_path: Path
) -> None:
    torch.manual_seed(0)
    model = build_model("set", row_hidden=[8], embedding=4, transforms=1, bins=4, hidden=[8])
    trained_on = {"training": {"data": read_dataset(inputs["tuning"]).fingerprint}}
    path = save_model(tmp_path / "trained-on-tuning.pt", model, trained_on)
    out = tmp_path / "d.detector"
    args = ["calibrate", "--model", str(path), "--data", str(inputs["tuning"]), "--out", str(out)]
    refused = runner.invoke(app, [*args, "--fpr", "0.1"])
    assert refused.exit_code == 2 and "trained on this data" in refused.output
    assert "--allow-training-data" in refused.output and not out.exists()
    allowed = runner.invoke(app, [*args, "--fpr", "0.1", "--allow-training-data"])
    assert allowed.exit_code == 0, allowed.output
    assert load_detector(out).tuning["fingerprint"] == trained_on["training"]["data"]


def test_calibrate_with_strata_says_each(inputs: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "banded.detector"
    args = ["calibrate", "--model", str(inputs["model"]), "--data", str(inputs["tuning"])]
    result = runner.invoke(
        app, [*args, "--fpr", "0.2", "--size-bands", "3,4", "--by-swarm-size", "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    assert "(the lowest of 3 strata)" in result.output and "1-3 robots:" in result.output
    assert "each robot is decided at the lowest threshold" in result.output
    assert load_detector(out).calibration.by_swarm_size
    refused = runner.invoke(app, [*args, "--size-bands", "4,3", "--out", str(out)])
    assert refused.exit_code != 0 and "--size-bands: expected ascending" in refused.output


def test_calibrate_and_evaluate_deciding_each_swarm_together(
    inputs: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "together.detector"
    args = ["calibrate", "--model", str(inputs["model"]), "--data", str(inputs["tuning"])]
    result = runner.invoke(app, [*args, "--out", str(out), "--fpr", "0.1", "--swarm-fdr", "0.2"])
    assert result.exit_code == 0, result.output
    assert "Benjamini-Hochberg at 0.2" in result.output
    assert load_detector(out).calibration.swarm_fdr == 0.2
    bad = runner.invoke(app, [*args, "--out", str(tmp_path / "x"), "--swarm-fdr", "1.5"])
    assert bad.exit_code == 2 and "swarm_fdr" in bad.output and not (tmp_path / "x").exists()
    per_robot = tmp_path / "per-robot.detector"
    runner.invoke(app, [*args, "--out", str(per_robot), "--fpr", "0.1"])
    data = ["--data", str(inputs["test-spoofing"])]
    reports = {}
    for name, extra in (("alone", []), ("together", ["--swarm-fdr", "0.2"])):
        report = tmp_path / name
        command = ["evaluate", "--detector", str(per_robot), *data, "--out", str(report), *extra]
        result = runner.invoke(app, command)
        assert result.exit_code == 0, result.output
        reports[name] = json.loads((report / "metrics.json").read_text())["detectors"]
        assert "FDR per swarm" in (report / "report.md").read_text()
    alone, together = reports["alone"]["per-robot"], reports["together"]["per-robot"]
    assert together["swarm_fdr"]["total"] == 4  # runs
    assert together["fpr"]["count"] <= alone["fpr"]["count"]
