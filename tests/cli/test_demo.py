"""`swarmguard demo` and the root command, end to end and in process."""

from __future__ import annotations

from pathlib import Path

from typer.testing import CliRunner

from swarmguard import __version__
from swarmguard.cli import app
from swarmguard.experiments.countermeasure import countermeasure_outcomes
from swarmguard.experiments.demo_story import load_demo_story
from swarmguard.pretrained import default_detector_path, load_named_detector
from swarmguard.simulation import PRESETS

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
    row = next(line for line in report.splitlines() if "| brute_force |" in line)
    robot = int(row.split("|")[1])
    assert report.count("| normal | - |") == 4
    assert f"The antagonist (robot {robot}) was flagged after step" in report
    assert "calibrated on" in report and "false-positive rate of 5%" in report
    assert "## With the countermeasure" in report and f"Excluded: robot {robot} after" in report
    assert "| with it | did not get its ROI |" in report
    assert "This scene (scenario seed 1) was not chosen from them" in report
    assert not list(out.glob(".*"))  # no temporary file left


def test_the_default_demo_shows_an_antagonist_that_wins_without_and_loses_with(
    tmp_path: Path,
) -> None:
    story = load_demo_story()
    assert story is not None and story.holds_for(default_detector_path())
    told = story.kinds["spoofing"]
    out = tmp_path / "demo"
    result = runner.invoke(app, ["demo", "--out", str(out)])
    assert result.exit_code == 0, result.output
    report = (out / "demo.md").read_text()
    assert "| without the countermeasure | won its ROI |" in report
    assert "| with it | did not get its ROI |" in report
    assert "| spoofing | won its ROI |" in report
    assert f"This is scene {told.story_scenes[0]} of them" in report
    assert f"it won without and lost with in {told.story:.0%}" in report


def test_the_shipped_story_is_what_the_countermeasure_experiment_measures() -> None:
    """Two of the spoofing scenes measured again: the demo's, and the first that did not tell
    the story."""
    story = load_demo_story()
    assert story is not None
    told = story.kinds["spoofing"]
    assert len(told.story_scenes) == round(told.story * story.runs)
    other = next(scene for scene in range(story.runs) if scene not in told.story_scenes)
    scenes = [told.story_scenes[0], other]
    outcomes = countermeasure_outcomes(
        PRESETS[story.preset],
        load_named_detector(story.detector),
        "spoofing",
        [story.scene_seed("spoofing", scene) for scene in scenes],
    )
    assert (outcomes.success_without & ~outcomes.success_with).tolist() == [True, False]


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
