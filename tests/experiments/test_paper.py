"""The paper experiment's stages that a rerun reuses."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from swarmguard.data import Dataset, read_dataset
from swarmguard.detection import RobotScores
from swarmguard.experiments import paper
from swarmguard.models import build_model
from swarmguard.simulation import ScenarioPreset
from swarmguard.simulation.generate import DatasetJob, generate_dataset

SMALL = ScenarioPreset(name="small", robots=(3, 5), max_steps=4, dynamics="kinematic")


def test_cached_scores_belong_to_one_model_and_one_dataset(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    few, more = (
        read_dataset(generate_dataset(tmp_path / name, DatasetJob(runs, SMALL, seed=3), workers=1))
        for name, runs in (("few", 2), ("more", 5))
    )
    torch.manual_seed(0)
    model = build_model("set", row_hidden=[8], embedding=4, transforms=1, bins=4, hidden=[8])
    scored: list[str] = []

    score_dataset = paper.score_dataset

    def counted(model: torch.nn.Module, dataset: Dataset, on_runs: object) -> RobotScores:
        scored.append(dataset.fingerprint)
        return score_dataset(model, dataset, on_runs=on_runs)

    monkeypatch.setattr(paper, "score_dataset", counted)
    cache, ignore = tmp_path / "scores" / "tuning.npz", lambda runs: None
    first = paper._cached_scores(cache, "model-a", model.eval(), few, ignore)
    again = paper._cached_scores(cache, "model-a", model, few, ignore)
    assert scored == [few.fingerprint]  # the rerun read the file
    assert np.array_equal(first.log_likelihood, again.log_likelihood, equal_nan=True)
    grown = paper._cached_scores(cache, "model-a", model, more, ignore)  # more runs, same path
    assert scored == [few.fingerprint, more.fingerprint]
    assert set(grown.run_id) == set(more.runs.run_id) and set(first.run_id) == set(few.runs.run_id)
    paper._cached_scores(cache, "model-b", model, more, ignore)  # another model
    assert len(scored) == 3
    with np.load(cache) as stored:
        assert str(stored["model_digest"]) == "model-b"
        assert str(stored["dataset_fingerprint"]) == more.fingerprint


def test_models_train_side_by_side_and_each_is_scored_once_after_its_training(
    tmp_path: Path,
) -> None:
    events: list[tuple[str, int, int]] = []
    report = paper.run_paper_experiment(
        tmp_path,
        scale=0.005,
        train_runs=600,
        models=("set", "baseline"),
        workers=2,
        max_minutes=0.02,
        on_progress=lambda *event: events.append(event),
    )
    text = report.read_text()
    assert "## Time\n\nThis invocation, with 2 worker processes, in minutes of wall time: " in text
    assert "after the last training (the rest beside it); calibrate and evaluate" in text
    assert " of 50 epochs: its time limit)" in text.split("## Time")[1]  # 0.02 minutes cut `set`
    scored = sorted(p.name for p in (tmp_path / "data").iterdir() if p.name != "training")
    for model in ("set", "baseline"):
        stages = [stage for stage, _, _ in events]
        last_epoch = max(i for i, stage in enumerate(stages) if stage == f"train {model}")
        for name in scored:
            assert (tmp_path / "scores" / model / f"{name}.npz").exists()
            mine = [(i, n, total) for i, (s, n, total) in enumerate(events)
                    if s == f"score {model} {name}"]  # fmt: skip
            assert mine[0][0] > last_epoch  # scored once its training was over
            assert sum(n for _, n, _ in mine) == mine[0][2]  # every run once, no more
    timings = (tmp_path / "report" / "timings.json").read_text()
    for key in ("train_wall_minutes", "score_wall_minutes", "evaluate_minutes", "total_minutes"):
        assert f'"{key}"' in timings
