"""`swarmguard experiment redteam` end to end on a tiny scale."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from typer.testing import CliRunner

from swarmguard.cli import app
from swarmguard.experiments import ANTAGONIST_TYPES, TRUST_DEFENCE

runner = CliRunner()


def test_experiment_redteam_end_to_end_at_a_tiny_scale(tmp_path: Path) -> None:
    args = ["experiment", "redteam", "--out", str(tmp_path), "--scale", "0.01", "--margins", "1,4"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    late = ["evasive_late_joint_m1.5", "evasive_late_joint_m2"]
    white_box = ["evasive_joint_m1", "evasive_joint_m4", *late]
    evasive = [*white_box, "evasive_mean_m1", "evasive_greybox_m1"]
    spoofer = "evasive_spoofer"
    for name in [*ANTAGONIST_TYPES, *evasive, spoofer]:
        assert f"redteam_success_with_countermeasure_{name}: " in result.output
        assert f"redteam_detected_{name}: " in result.output
    assert "redteam_success_as_normal: " in result.output
    written = json.loads((tmp_path / "redteam.json").read_text())
    assert written["job"]["runs"] == 1 and list(written["summaries"])[-7:] == [*evasive, spoofer]
    assert written["attackers"][spoofer]["scenes"] == "spoofing"
    assert written["attackers"]["evasive_greybox_m1"]["knows"] == "`paper-scenes`"
    assert written["attackers"][late[0]]["knows"] == "the judge; margin 4 until the swarm settles"
    chances = {written["summaries"][n]["success_as_normal"] for n in [*evasive, "weibull"]}
    assert len(chances) == 1  # the evasive attackers take the Weibull antagonist's scenes
    for figures in written["summaries"].values():
        gain = figures["success_with"] - figures["success_as_normal"]
        assert figures["gain"] == gain and figures["gain_low"] <= gain <= figures["gain_high"]
    report = (tmp_path / "redteam.md").read_text()
    assert "| evasive_joint_m4 | the judge | weibull | 1 |" in report
    assert "trust" not in written["job"] and "cedes ground" not in report  # flags only
    assert (tmp_path / "figures" / "frontier.png").stat().st_size > 10_000
    again = runner.invoke(app, args)  # resumes: every attacker is read back
    assert again.exit_code == 0 and again.output == result.output
    other = runner.invoke(app, [*args[:-1], "2"])
    assert other.exit_code != 0 and "other settings" in other.output


def test_experiment_redteam_refuses_the_judge_as_its_grey_box(tmp_path: Path) -> None:
    args = ["experiment", "redteam", "--out", str(tmp_path), "--grey-box", "default"]
    result = runner.invoke(app, args)
    assert result.exit_code != 0 and "the judge itself" in result.output
    result = runner.invoke(app, ["experiment", "redteam", "--out", str(tmp_path), "--margins", "0"])
    assert result.exit_code != 0 and "--margins" in result.output


def test_experiment_redteam_faces_the_trust_defence_when_asked(tmp_path: Path) -> None:
    args = ["experiment", "redteam", "--out", str(tmp_path), "--scale", "0.01", "--margins", "2"]
    result = runner.invoke(app, [*args, "--grey-box", "none", "--trust-weight", "0.5"])
    assert result.exit_code == 0, result.output
    written = json.loads((tmp_path / "redteam.json").read_text())
    expected = dataclasses.asdict(TRUST_DEFENCE) | {"weight": 0.5}
    del expected["flag_below"]  # at 1, keyed as before the setting existed
    del expected["confirm"]  # none, keyed as before the second judge existed
    assert written["job"]["trust"] == expected
    assert "cedes ground" in (tmp_path / "redteam.md").read_text()


def test_experiment_redteam_faces_a_second_judge_the_white_box_attackers_know(
    tmp_path: Path,
) -> None:
    """``--trust-confirm``: the judge flags in the band once the second judge does, the job
    keys it, the report says it and the white-box attackers know it."""
    args = ["experiment", "redteam", "--out", str(tmp_path), "--scale", "0.01", "--margins", "2"]
    lab = ["--detector", "hera-lab", "--preset", "hera-lab", "--grey-box", "none"]
    trust = ["--trust-weight", "0.5", "--trust-flag-below", "0.75"]
    second = ["--trust-confirm", "hera-lab-residual"]
    result = runner.invoke(app, [*args, *lab, *trust, *second])
    assert result.exit_code == 0, result.output
    written = json.loads((tmp_path / "redteam.json").read_text())
    assert written["job"]["trust"]["confirm"] == "hera-lab-residual"
    knowing = "the judge and its second judge"
    assert written["attackers"]["evasive_joint_m2"]["knows"] == knowing
    assert written["attackers"]["evasive_spoofer"]["knows"] == knowing
    assert "once `hera-lab-residual` flags it too" in (tmp_path / "redteam.md").read_text()
    no_band = runner.invoke(app, [*args, *lab, "--trust-weight", "0.5", *second])
    assert no_band.exit_code != 0 and "--trust-flag-below" in no_band.output
    no_trust = runner.invoke(app, [*args, *lab, *second])
    assert no_trust.exit_code != 0 and "--trust-weight" in no_trust.output
    elsewhere = ["--out", str(tmp_path / "unknown")]
    unknown = runner.invoke(app, [*args, *lab, *trust, "--trust-confirm", "no-such", *elsewhere])
    assert unknown.exit_code != 0 and "--trust-confirm" in unknown.output
    assert not (tmp_path / "unknown").exists()  # refused before the folder was claimed
