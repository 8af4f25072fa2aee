"""`swarmguard animate` and the animation writer, on a tiny run."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from swarmguard.cli import app
from swarmguard.errors import InputError
from swarmguard.simulation import PRESETS
from swarmguard.simulation.generate import DatasetJob, generate_dataset
from swarmguard.viz.animation import save_run_animation

SQUARE = [[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]]


def test_a_gif_has_one_frame_per_boundary_and_nothing_half_written(tmp_path: Path) -> None:
    """Frames with a flagged, an excluded and a lying robot, a p-value of 0 in the strip."""
    broadcast = np.array(
        [[[1.0, 1.0], [3.0, 3.0]], [[1.5, 1.0], [3.0, 2.5]], [[2.0, 1.0], [3.0, 2.0]]]
    )
    path = save_run_animation(
        tmp_path / "run.gif", SQUARE, broadcast, ["normal", "spoofing"], [[np.nan] * 2, [0.5, 0.5]],
        true=np.add(broadcast, [[0.0, 0.0], [0.5, 0.0]]), p_values=[[0.5, 0.4], [0.02, 0.0]],
        first_flag_step=[-1, 0], excluded=[[False, False], [False, True], [False, True]],
        flag_level=0.05,
    )  # fmt: skip
    with Image.open(path) as image:
        assert image.n_frames == 3
    assert [p.name for p in tmp_path.iterdir()] == ["run.gif"]
    with pytest.raises(InputError, match=r"\.gif or \.mp4"):
        save_run_animation(tmp_path / "run.avi", SQUARE, broadcast, ["a", "b"], np.zeros((2, 2)))
    with pytest.raises(InputError, match="true: expected shape"):
        save_run_animation(
            tmp_path / "x.gif", SQUARE, broadcast, ["a", "b"], np.zeros((2, 2)), true=broadcast[0]
        )
    with pytest.raises(InputError, match="p_values"):
        save_run_animation(
            tmp_path / "x.gif", SQUARE, broadcast, ["a", "b"], np.zeros((2, 2)), p_values=[[0.1]]
        )


def test_animate_end_to_end_with_a_detectors_view(tmp_path: Path) -> None:
    job = DatasetJob(1, PRESETS["hardware"], antagonists=("sneaky",), seed=2)
    data = generate_dataset(tmp_path / "lab", job, workers=1)
    out = tmp_path / "anim" / "run0.gif"
    args = ["animate", str(data), "--run", "0", "--out", str(out), "--detector", "hera-lab"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert f"animation: {out}" in result.output and out.stat().st_size > 10_000
    bad = CliRunner().invoke(app, ["animate", str(data), "--run", "7", "--out", str(out)])
    assert bad.exit_code == 2
