"""`swarmguard ablation`: networks per arm, Brunner-Munzel p-values, box plots, resumed."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from scipy.stats import brunnermunzel
from typer.testing import CliRunner

from swarmguard.cli import app
from swarmguard.errors import ConfigurationError
from swarmguard.training.ablation import ABLATIONS, run_ablation

runner = CliRunner()


@pytest.fixture(scope="module")
def dataset(small_training_data: Path) -> Path:
    return small_training_data


def test_an_ablation_trains_each_arm_and_tests_them(dataset: Path, tmp_path: Path) -> None:
    args = ["ablation", "--data", str(dataset), "--out", str(tmp_path), "--networks", "3"]
    result = runner.invoke(app, [*args, "--ablations", "lloyd-target,bidirectional",
                                 "--epochs", "1", "--batch-size", "128"])  # fmt: skip
    assert result.exit_code == 0, result.output
    assert "lloyd-target: p = " in result.output and "bidirectional: p = " in result.output
    facts = json.loads((tmp_path / "ablation.json").read_text())
    first = facts[0]
    assert first["ablation"] == "lloyd-target" and [len(f) for f in first["figures"]] == [3, 3]
    expected = brunnermunzel(*first["figures"]).pvalue
    assert first["p_value"] == pytest.approx(expected)
    assert len(set(first["figures"][0])) == 3  # each network its own seed
    assert (tmp_path / "figures" / "ablation.png").stat().st_size > 0
    assert "| lloyd-target |" in (tmp_path / "ablation.md").read_text()
    networks = sorted((tmp_path / "networks").rglob("network-*.pt"))
    assert len(networks) == 12
    written = [path.stat().st_mtime_ns for path in networks]
    again = runner.invoke(app, [*args, "--ablations", "lloyd-target,bidirectional",
                                "--epochs", "1", "--batch-size", "128"])  # fmt: skip
    lines = [line for line in result.output.splitlines() if "p = " in line]
    assert [line for line in again.output.splitlines() if "p = " in line] == lines
    assert [path.stat().st_mtime_ns for path in networks] == written  # read back, not retrained


def test_every_ablation_has_two_arms_and_bad_requests_are_named(tmp_path: Path) -> None:
    assert {"lloyd-target", "typed-lstm", "bidirectional", "row-order"} <= set(ABLATIONS)
    with pytest.raises(ConfigurationError, match="unknown"):
        run_ablation(tmp_path, tmp_path, ablations=["dropout"])
    with pytest.raises(ConfigurationError, match="networks"):
        run_ablation(tmp_path, tmp_path, networks=0)
