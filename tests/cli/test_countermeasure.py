"""`swarmguard experiment countermeasure` end to end on a tiny scale, and its measurements."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from swarmguard.cli import app
from swarmguard.experiments.countermeasure import ANTAGONIST_TYPES, countermeasure_outcomes
from swarmguard.pretrained import default_detector
from swarmguard.simulation import PRESETS

runner = CliRunner()


def test_experiment_countermeasure_end_to_end_at_a_tiny_scale(tmp_path: Path) -> None:
    args = ["experiment", "countermeasure", "--out", str(tmp_path), "--scale", "0.01"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    for kind in ANTAGONIST_TYPES:
        for name in ("success_without_countermeasure", "success_with_countermeasure"):
            assert f"{name}_{kind}: " in result.output
        assert f"coverage_cost_ratio_median_{kind}: " in result.output
    summary = json.loads((tmp_path / "countermeasure.json").read_text())
    assert summary["job"]["runs"] == 2 and set(summary["kinds"]) == {*ANTAGONIST_TYPES, "normal"}
    assert summary["kinds"]["brute_force"]["success_without"] == 1.0
    assert summary["kinds"]["normal"]["coverage_cost_ratio_median_without"] == 1.0
    report = (tmp_path / "countermeasure.md").read_text()
    for figure in ("success", "coverage", "delay"):
        assert (tmp_path / "figures" / f"{figure}.png").stat().st_size > 0
        assert f"figures/{figure}.png" in report
    again = runner.invoke(app, args)  # resumes: every kind is read back, the same figures
    assert again.exit_code == 0 and again.output == result.output
    other = runner.invoke(app, [*args[:-1], "0.02"])
    assert other.exit_code != 0 and "other settings" in other.output


def test_the_countermeasure_stops_a_brute_force_antagonist_at_no_coverage_cost() -> None:
    outcomes = countermeasure_outcomes(PRESETS["sim"], default_detector(), "brute_force", [3, 4])
    assert outcomes.success_without.all() and not outcomes.success_with.any()
    assert np.all(outcomes.cost_ratio_without > 1.0)  # it pushed the honest robots aside
    assert np.all(outcomes.delay_steps >= 1)
    clean = outcomes.false_exclusions == 0
    np.testing.assert_allclose(outcomes.cost_ratio_with[clean], 1.0, atol=0.05)
    assert np.all(outcomes.roi_distance_without < 0.1)  # it sat on its ROI
    assert np.all(outcomes.roi_distance_with > outcomes.roi_distance_without)
    assert outcomes.success_as_normal.dtype == bool and len(outcomes.success_as_normal) == 2
    normal = countermeasure_outcomes(PRESETS["sim"], default_detector(), "normal", [3])
    assert normal.cost_ratio_without.tolist() == [1.0] and normal.delay_steps.tolist() == [0]
    assert not normal.success_as_normal.any() and np.isnan(normal.roi_distance_with).all()


def test_experiment_countermeasure_flags_below_the_level_when_asked(tmp_path: Path) -> None:
    args = ["experiment", "countermeasure", "--out", str(tmp_path), "--scale", "0.005"]
    trusted = [*args, "--trust-weight", "0.5", "--trust-flag-below", "0.75"]
    result = runner.invoke(app, trusted)
    assert result.exit_code == 0, result.output
    job = json.loads((tmp_path / "job.json").read_text())
    assert job["trust"]["flag_below"] == 0.75
    assert "flagged only at or below 0.75 times" in (tmp_path / "countermeasure.md").read_text()


def test_experiment_countermeasure_weighs_the_cells_by_trust_when_asked(tmp_path: Path) -> None:
    args = ["experiment", "countermeasure", "--out", str(tmp_path), "--scale", "0.005"]
    trusted = [*args, "--trust-weight", "0.5", "--trust-below", "4", "--trust-fall", "0.2"]
    result = runner.invoke(app, trusted)
    assert result.exit_code == 0, result.output
    job = json.loads((tmp_path / "job.json").read_text())
    assert job["trust"] == {"weight": 0.5, "below": 4.0, "fall": 0.2}
    report = (tmp_path / "countermeasure.md").read_text()
    assert "cedes ground" in report and "by at most 0.2 a step" in report
    flags_only = runner.invoke(app, args)  # the same folder, other settings
    assert flags_only.exit_code != 0 and "other settings" in flags_only.output
    bad = runner.invoke(app, [*args, "--trust-weight", "1", "--trust-below", "1"])
    assert bad.exit_code != 0 and "--trust-below" in bad.output
    for fall in ("0", "1.5"):
        bad = runner.invoke(app, [*args, "--trust-weight", "1", "--trust-fall", fall])
        assert bad.exit_code != 0 and "--trust-fall" in bad.output
    bad = runner.invoke(app, [*args, "--trust-weight", "1", "--trust-flag-below", "0"])
    assert bad.exit_code != 0 and "--trust-flag-below" in bad.output
