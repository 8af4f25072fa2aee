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
