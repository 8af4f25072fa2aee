"""The residual figure: real against identified residuals per stratum."""

from __future__ import annotations

from pathlib import Path

from swarmguard.viz import save_residual_figure


def test_residual_figure_is_a_png(tmp_path: Path) -> None:
    rows = [
        {"stratum": name, "robot_steps": 10, "real": [0.01, 0.05, 0.2],
         "identified": [0.012, 0.04, 0.25], "base": [0.0, 0.0, 0.0]}
        for name in ("all", "first step", "later steps")
    ]  # fmt: skip
    path = save_residual_figure({"fold 0": rows, "fold 1": rows}, tmp_path / "r.png", title="t")
    assert path.read_bytes()[:4] == b"\x89PNG" and path.stat().st_size > 10_000
