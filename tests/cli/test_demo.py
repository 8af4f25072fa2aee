"""`swarmguard demo` and the root command, end to end and in process."""

from __future__ import annotations

from pathlib import Path

from typer.testing import CliRunner

from swarmguard import __version__
from swarmguard.cli import app

runner = CliRunner()


def test_demo_detects_with_the_shipped_detector_and_writes_a_figure_and_a_report(
    tmp_path: Path,
) -> None:
    out = tmp_path / "demo"
    result = runner.invoke(
        app,
        ["demo", "--out", str(out), "--robots", "5", "--seed", "1", "--antagonist", "brute_force"],
    )
    assert result.exit_code == 0, result.output
    assert f"figure: {out / 'demo.png'}" in result.output
    assert f"animation: {out / 'demo.gif'}" in result.output
    assert (out / "demo.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "demo.gif").read_bytes()[:6] == b"GIF89a"
    report = (out / "demo.md").read_text()
    assert "| 4 | brute_force |" in report
    assert report.count("| normal | - |") == 4
    assert "The antagonist (robot 4) was flagged after step" in report
    assert "calibrated on" in report and "false-positive rate of 5%" in report
    assert "## With the countermeasure" in report and "Excluded: robot 4 after step" in report
    assert "| with it | did not get its ROI |" in report
    assert not list(out.glob(".*"))  # no temporary file left


def test_demo_is_reproducible_from_its_seed(tmp_path: Path) -> None:
    for name in ("a", "b"):
        runner.invoke(app, ["demo", "--out", str(tmp_path / name), "--robots", "4"])
    assert (tmp_path / "a/demo.md").read_text() == (tmp_path / "b/demo.md").read_text()


def test_demo_rejects_an_unknown_antagonist(tmp_path: Path) -> None:
    result = runner.invoke(app, ["demo", "--out", str(tmp_path), "--antagonist", "teleport"])
    assert result.exit_code == 2
    assert "--antagonist: unknown 'teleport'" in result.output


def test_version() -> None:
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0
    assert __version__ in result.output
