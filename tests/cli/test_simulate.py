"""`swarmguard simulate` end to end on tiny inputs, in process."""

from __future__ import annotations

from pathlib import Path

from typer.testing import CliRunner

from swarmguard.cli import app
from swarmguard.data import read_dataset

runner = CliRunner()


def test_simulate_writes_a_readable_dataset(tmp_path: Path) -> None:
    out = tmp_path / "sneaky"
    result = runner.invoke(
        app,
        [
            "simulate",
            "--runs",
            "3",
            "--antagonists",
            "sneaky",
            "--preset",
            "hardware",
            "--seed",
            "1",
            "--out",
            str(out),
            "--workers",
            "1",
        ],
    )
    assert result.exit_code == 0, result.output
    assert f"dataset: {out}" in result.output
    dataset = read_dataset(out)
    assert len(dataset.runs) == 3
    assert (dataset.runs.preset == "hardware").all()
    assert (
        dataset.robots.groupby("run_id").behaviour.apply(lambda b: (b == "sneaky").sum()) == 1
    ).all()
    assert dataset.runs.max_steps.eq(15).all()


def test_simulate_normal_runs_have_no_antagonist(tmp_path: Path) -> None:
    out = tmp_path / "normal"
    result = runner.invoke(
        app,
        ["simulate", "--runs", "2", "--out", str(out), "--workers", "1", "--preset", "hardware"],
    )
    assert result.exit_code == 0, result.output
    assert not read_dataset(out).robots.is_antagonist.any()


def test_simulate_paper_writes_every_dataset(tmp_path: Path) -> None:
    result = runner.invoke(
        app,
        [
            "simulate",
            "--paper",
            "--scale",
            "0.002",
            "--out",
            str(tmp_path),
            "--preset",
            "hardware",
            "--workers",
            "1",
            "--train-runs",
            "1500",
            "--tuning-runs",
            "1000",
        ],
    )
    assert result.exit_code == 0, result.output
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted(
        [
            "training",
            "tuning",
            "test-brute_force",
            "test-sneaky",
            "test-weibull",
            "test-aggressive_weibull",
            "test-spoofing",
        ]
    )
    training = read_dataset(tmp_path / "training")
    assert training.runs.split.tolist() == ["train"] * 3 + ["validation"]  # 1500 × 0.002
    assert read_dataset(tmp_path / "tuning").runs.split.tolist() == ["tuning"] * 2  # 1000 × 0.002


def test_simulate_reports_bad_arguments(tmp_path: Path) -> None:
    both = runner.invoke(app, ["simulate", "--runs", "2", "--paper", "--out", str(tmp_path)])
    assert both.exit_code == 2 and "either --runs" in both.output
    unknown = runner.invoke(
        app, ["simulate", "--runs", "2", "--antagonists", "teleport", "--out", str(tmp_path / "x")]
    )
    assert unknown.exit_code == 2 and "--antagonists: unknown 'teleport'" in unknown.output
    preset = runner.invoke(
        app, ["simulate", "--runs", "2", "--preset", "moon", "--out", str(tmp_path / "y")]
    )
    assert preset.exit_code == 2 and "--preset: unknown 'moon'" in preset.output


def test_simulate_set_overrides_preset_fields(tmp_path: Path) -> None:
    out = tmp_path / "custom"
    result = runner.invoke(
        app,
        [
            "simulate",
            "--runs",
            "2",
            "--out",
            str(out),
            "--workers",
            "1",
            "--preset",
            "hardware",
            "--set",
            "robots=[4, 4]",
            "--set",
            "max_steps=3",
            "--set",
            "realism.gain_spread=0.2",
        ],
    )
    assert result.exit_code == 0, result.output
    dataset = read_dataset(out)
    assert dataset.runs.n_robots.tolist() == [4, 4]
    assert dataset.runs.max_steps.tolist() == [3, 3]
    assert (dataset.robots.gain_scale != 1.0).all()
    assert (dataset.runs.preset == "hardware+custom").all()
    bad = runner.invoke(
        app, ["simulate", "--runs", "2", "--out", str(tmp_path / "b"), "--set", "robotz=3"]
    )
    assert bad.exit_code == 2 and "unknown preset setting" in bad.output
