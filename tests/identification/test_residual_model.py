"""The residual model: its inputs, its density, its fit to simulated residuals, its file, and
the scores it gives a dataset's robots."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmguard.data import DatasetWriter, example_tables, read_dataset
from swarmguard.detection import calibrate, score_dataset, score_residuals
from swarmguard.errors import ConfigurationError, InputError, ModelFileError
from swarmguard.identification import Residuals, one_step_residuals
from swarmguard.models import (
    ResidualModel,
    build_model,
    load_residual_model,
    residual_inputs,
    save_model,
    save_residual_model,
)
from swarmguard.simulation import load_preset
from swarmguard.simulation.generate import DatasetJob, generate_dataset
from swarmguard.training import fit_residual_model


@pytest.fixture(scope="module")
def lab_like(tmp_path_factory: pytest.TempPathFactory):
    """Runs of the identified lab's preset (its perturbations make residuals), with antagonists."""
    folder = tmp_path_factory.mktemp("hera-lab")
    job = DatasetJob(runs=24, preset=load_preset("hera-lab"), antagonists=("weibull",), seed=5)
    return read_dataset(generate_dataset(folder, job, workers=1))


@settings(max_examples=50, deadline=None)
@given(
    angle=st.floats(-math.pi, math.pi),
    length=st.floats(0.01, 1.0),
    residual=st.tuples(st.floats(-0.2, 0.2), st.floats(-0.2, 0.2)),
)
def test_the_residual_is_framed_by_the_predicted_step(
    angle: float, length: float, residual: tuple[float, float]
) -> None:
    """Turning the predicted step and the residual together changes nothing the model reads."""
    predicted = np.array([[length, 0.0]])
    turn = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    plain = residual_inputs(predicted, np.array([residual]), np.array([0.7]), np.array([2]))
    turned = residual_inputs(
        predicted @ turn.T, np.array([residual]) @ turn.T, np.array([0.7]), np.array([2])
    )
    for a, b in zip(plain, turned, strict=True):
        assert torch.allclose(a, b, atol=1e-4)
    assert plain[1][0, 0] == pytest.approx(100 * residual[0], abs=1e-3)  # along, in cm
    assert plain[1][0, 1] == pytest.approx(100 * residual[1], abs=1e-3)  # across, to the left


def test_inputs_of_wrong_shapes_are_refused() -> None:
    with pytest.raises(InputError, match="predicted_action"):
        residual_inputs(np.zeros((3, 3)), np.zeros((3, 2)), np.zeros(3), np.zeros(3))
    with pytest.raises(InputError, match="nearest_neighbour_m"):
        residual_inputs(np.zeros((3, 2)), np.zeros((3, 2)), np.zeros(2), np.zeros(3))
    with pytest.raises(InputError, match="components"):
        ResidualModel(components=0)


def test_the_density_integrates_to_one_per_square_metre() -> None:
    torch.manual_seed(3)
    model = ResidualModel(components=3, hidden=8).eval()
    step_cm = 0.05
    grid = torch.arange(-40.0, 40.0, step_cm)
    x, y = torch.meshgrid(grid, grid, indexing="ij")
    target = torch.stack([x.flatten(), y.flatten()], dim=1)
    features = torch.tensor([[math.log(0.31), math.log(0.85), 0.0]]).expand(len(target), 3)
    with torch.no_grad():
        density = model.log_prob(features, target).double().exp()
    assert float(density.sum() * (step_cm / 100) ** 2) == pytest.approx(1.0, abs=1e-3)


def _gaussian_residuals(spread_per_metre: float, runs: int, seed: int) -> Residuals:
    """Residuals whose spread grows with the predicted step: 1 cm plus ``spread_per_metre``."""
    rng = np.random.default_rng(seed)
    count = runs * 40
    angle = rng.uniform(-math.pi, math.pi, count)
    length = rng.uniform(0.0, 0.6, count)
    predicted = length[:, None] * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    spread = 0.01 + spread_per_metre * length
    residual = spread[:, None] * rng.standard_normal((count, 2))
    return Residuals(
        run_id=np.repeat(np.arange(runs), 40),
        robot=np.zeros(count, dtype=np.int32),
        step=np.tile(np.arange(40, dtype=np.int32), runs),
        behaviour=np.full(count, "normal"),
        variant=np.full(count, ""),
        nearest_neighbour_m=np.full(count, 2.0),
        predicted_action=predicted,
        real_action=predicted + residual,
    )


def test_the_fit_learns_a_known_density_reproducibly() -> None:
    residuals = _gaussian_residuals(0.1, runs=150, seed=0)
    fit = fit_residual_model(residuals, epochs=30, seed=1)
    again = fit_residual_model(residuals, epochs=30, seed=1)
    test = _gaussian_residuals(0.1, runs=50, seed=1)
    spread = 0.01 + 0.1 * np.hypot(*test.predicted_action.T)
    true = -np.log(2 * math.pi * spread**2) - 0.5 * (test.residual**2).sum(axis=1) / spread**2
    inputs = residual_inputs(
        test.predicted_action, test.residual, test.nearest_neighbour_m, test.step
    )
    with torch.no_grad():
        learned = fit.model.log_prob(*inputs).double().numpy()
        repeated = again.model.log_prob(*inputs).double().numpy()
    np.testing.assert_array_equal(learned, repeated)
    assert learned.mean() == pytest.approx(true.mean(), abs=0.1)  # cross-entropy ≈ entropy
    assert fit.train_robot_steps + fit.validation_robot_steps == len(residuals)
    assert 1 <= fit.best_epoch <= fit.epochs == 30
    with pytest.raises(InputError, match="two are needed"):
        fit_residual_model(residuals.select(residuals.run_id == 0))
    with pytest.raises(ConfigurationError, match="validation_fraction"):
        fit_residual_model(residuals, validation_fraction=1.5)


def test_nan_residuals_are_refused_for_training() -> None:
    residuals = _gaussian_residuals(0.1, runs=4, seed=0)
    broken = residuals.real_action.copy()
    broken[3] = np.nan
    with pytest.raises(InputError, match="NaN"):
        fit_residual_model(dataclasses.replace(residuals, real_action=broken))


def test_a_saved_model_loads_as_it_was(tmp_path: Path) -> None:
    torch.manual_seed(0)
    model = ResidualModel(components=2, hidden=4)
    path = save_residual_model(tmp_path / "residual.pt", model, {"lab": "hera-lab"})
    loaded, metadata = load_residual_model(path)
    inputs = residual_inputs(np.ones((5, 2)), np.zeros((5, 2)), np.ones(5), np.arange(5))
    with torch.no_grad():
        assert torch.equal(model.log_prob(*inputs), loaded.log_prob(*inputs))
    assert metadata == {"lab": "hera-lab"} and loaded.hyperparameters == model.hyperparameters
    save_model(tmp_path / "flow.pt", build_model("lloyd"), {})
    for wrong in (tmp_path / "flow.pt", tmp_path / "missing.pt"):
        with pytest.raises(ModelFileError):
            load_residual_model(wrong)


def test_scores_are_laid_out_as_the_flows_and_calibrate(lab_like) -> None:
    fit = fit_residual_model(one_step_residuals(lab_like), epochs=5, seed=0)
    scores = score_residuals(fit.model, lab_like)
    flow = score_dataset(build_model("lloyd"), lab_like, threads=1)
    np.testing.assert_array_equal(scores.run_id, flow.run_id)
    np.testing.assert_array_equal(scores.robot, flow.robot)
    np.testing.assert_array_equal(scores.valid, flow.valid)
    np.testing.assert_array_equal(scores.swarm_size, flow.swarm_size)
    assert np.isfinite(scores.log_likelihood[scores.valid]).all()
    calibration = calibrate("joint", scores.log_likelihood, scores.valid, fpr=0.2)
    assert calibration.ever_flagged(scores.log_likelihood, scores.valid).shape == (len(scores),)
    part = score_residuals(fit.model, lab_like, runs=[3, 1], name="part")
    assert sorted(set(part.run_id.tolist())) == [1, 3] and set(part.dataset) == {"part"}
    with pytest.raises(InputError, match="not runs"):
        score_residuals(fit.model, lab_like, runs=[999])


def test_scores_refuse_runs_with_the_countermeasure(tmp_path: Path) -> None:
    tables = example_tables(n_runs=2, n_robots=3, n_steps=3)
    runs = tables.runs.set_column(
        tables.runs.schema.get_field_index("countermeasure"),
        "countermeasure",
        pa.array([False, True]),
    )
    writer = DatasetWriter(tmp_path / "guarded", {"command": "test"})
    writer.write_shard(0, dataclasses.replace(tables, runs=runs))
    guarded = read_dataset(writer.finish())
    with pytest.raises(InputError, match=r"\[1\] were recorded with the countermeasure"):
        score_residuals(ResidualModel(), guarded)
    assert len(score_residuals(ResidualModel(), guarded, runs=[0])) == 3
