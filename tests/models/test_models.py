"""Contract tests of every motion model: densities, invariances, support, sampling, files."""

from __future__ import annotations

import json
import math
import os
import pickle
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from swarmguard.errors import ConfigurationError, InputError, ModelFileError
from swarmguard.features import (
    A_MAX,
    PAPER_ENCODER,
    ContextEncoder,
    encode_actions_3d,
    log_jacobian_3d,
)
from swarmguard.models import (
    FILE_FORMAT,
    LOG_DENSITY_FLOOR,
    ModelInput,
    MotionModel,
    build_model,
    count_weights,
    load_model,
    save_model,
)

#: Tiny versions of each model, and each model's support: the box half-side or the disc radius.
TINY = {
    "paper": {"lstm_hidden": 4, "lstm_layers": 2, "embedding": 5, "bins": 6, "hidden": [7]},
    "set": {"row_hidden": [8, 8], "embedding": 6, "transforms": 2, "bins": 6, "hidden": [8]},
    "lloyd": {"row_hidden": [8, 8], "embedding": 6, "transforms": 2, "bins": 6, "hidden": [8]},
    "baseline": {"robot_hidden": 4, "vertex_hidden": 3, "lstm_layers": 2, "bins": 6, "hidden": [5]},
}
NAMES = sorted(TINY)


def tiny(name: str) -> MotionModel:
    torch.manual_seed(0)
    return build_model(name, **TINY[name])


def inputs_for(model: MotionModel, scenes: int = 1) -> ModelInput:
    """Contexts of a 3-robot swarm in a 4 m square (3 samples per scene)."""
    rng = np.random.default_rng(1)
    positions = rng.uniform(0.5, 3.5, size=(scenes, 3, 2))
    present = np.ones((scenes, 3), dtype=bool)
    polygon = np.broadcast_to([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]], (scenes, 4, 2))
    batch = model.encoder.encode(positions, present, polygon, np.full(scenes, 4))
    return ModelInput.from_context(batch)


def repeat(inputs: ModelInput, n: int) -> ModelInput:
    return inputs[torch.zeros(n, dtype=torch.long)]


def embed_once(model: MotionModel) -> MotionModel:
    """Make ``model`` embed only the first context of a batch (for batches of one repeated
    context: the integrals over grids), which keeps the tests fast."""
    embed = model.embed
    model.embed = lambda inputs: embed(inputs[:1]).expand(len(inputs), -1)
    return model


def plane_integral(model: MotionModel, inputs: ModelInput, half: float, points: int) -> float:
    """∫ p(a | c) da over [−half, half]² with the midpoint rule, c the first context."""
    edges = torch.linspace(-half, half, points + 1)
    centres = (edges[1:] + edges[:-1]) / 2
    grid = torch.cartesian_prod(centres, centres)
    with torch.no_grad():
        log_density, outside = model.log_prob(repeat(inputs, len(grid)), grid)
    density = torch.where(outside, 0.0, log_density.double().exp())
    return float(density.sum() * (2 * half / points) ** 2)


@pytest.mark.parametrize("name", NAMES)
def test_log_prob_shapes_dtypes_and_flags(name: str) -> None:
    model = tiny(name)
    inputs = inputs_for(model)
    actions = torch.tensor([[0.1, 0.2], [-0.3, 0.05], [0.0, 0.0]])
    log_density, outside = model.log_prob(inputs, actions)
    assert log_density.shape == (3,) and log_density.dtype == torch.float32
    assert outside.dtype == torch.bool and not outside.any()
    assert torch.isfinite(log_density).all()
    assert torch.equal(model(inputs, actions)[0], log_density)


@pytest.mark.parametrize(("name", "half"), [("set", 1.3), ("lloyd", 1.3), ("baseline", 1.3)])
def test_2d_density_integrates_to_one(name: str, half: float) -> None:
    model = embed_once(tiny(name))
    assert plane_integral(model, inputs_for(model), half, 120) == pytest.approx(1.0, rel=0.05)


def test_paper_3d_density_integrates_to_one_over_the_box() -> None:
    model = embed_once(tiny("paper"))
    inputs = inputs_for(model)
    centres = (torch.arange(32) + 0.5) / 32
    grid = torch.cartesian_prod(2 * centres - 1, 2 * centres - 1, centres)
    with torch.no_grad():
        density = model.log_prob_encoded(repeat(inputs, len(grid)), grid).double().exp()
    assert float(density.sum()) * (2 / 32) ** 2 / 32 == pytest.approx(1.0, rel=0.05)


def test_paper_2d_density_is_the_3d_density_on_the_cylinder() -> None:
    """The plane integral of p(a) equals the surface integral of p_e over the encoded cylinder.

    That surface integral is not 1 (the 3-D density is normalised over the box, not on the
    surface), so the check is of the Jacobian bookkeeping of the change of variables.
    """
    model = embed_once(tiny("paper"))
    inputs = inputs_for(model)
    angles = (torch.arange(180) + 0.5) * (2 * math.pi / 180)
    heights = (torch.arange(60) + 0.5) / 60
    theta, height = torch.cartesian_prod(angles, heights).T
    surface = torch.stack([torch.cos(theta), torch.sin(theta), height], dim=-1)
    with torch.no_grad():
        density = model.log_prob_encoded(repeat(inputs, len(surface)), surface).double().exp()
    on_cylinder = float(density.sum()) * (2 * math.pi / 180) / 60
    on_plane = plane_integral(model, inputs, A_MAX + 0.01, 200)
    assert on_plane == pytest.approx(on_cylinder, rel=0.03)
    assert on_cylinder == pytest.approx(math.pi / 2, rel=0.5)  # π/2 for a uniform 3-D density


def test_paper_log_prob_is_the_3d_density_plus_the_features_jacobian() -> None:
    model = tiny("paper")
    inputs = inputs_for(model)
    actions = np.array([[0.3, 0.4], [-1.0, 0.2], [0.0, -0.01]])
    encoded = torch.tensor(encode_actions_3d(actions), dtype=torch.float32)
    expected = model.log_prob_encoded(inputs, encoded) + torch.tensor(log_jacobian_3d(actions))
    log_density, _ = model.log_prob(inputs, torch.tensor(actions, dtype=torch.float32))
    torch.testing.assert_close(log_density, expected.float(), rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize(
    ("name", "options"),
    [("set", {}), ("lloyd", {}), ("paper", {"row_order": "nearest_first"})],
)
@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_order_invariant_models_are_permutation_invariant(
    name: str, options: dict, seed: int
) -> None:
    torch.manual_seed(0)
    model = build_model(name, **{**TINY[name], **options})
    inputs = inputs_for(model)
    order = torch.stack(
        [
            torch.randperm(inputs.rows.shape[1], generator=torch.Generator().manual_seed(seed + i))
            for i in range(len(inputs))
        ]
    )  # paper contexts of a 3-robot swarm have no padding: every row is real
    assert inputs.mask.all()
    shuffled = ModelInput(
        inputs.rows.gather(1, order[..., None].expand_as(inputs.rows)),
        inputs.mask,
        inputs.kinds.gather(1, order),
    )
    actions = torch.tensor([[0.1, 0.2], [-0.3, 0.05], [0.5, -0.5]])
    torch.testing.assert_close(
        model.log_prob(shuffled, actions)[0], model.log_prob(inputs, actions)[0], atol=1e-5, rtol=0
    )


@pytest.mark.parametrize("name", ["paper", "baseline"])
def test_lstm_models_are_deterministic(name: str) -> None:
    model = tiny(name)
    actions = torch.tensor([[0.1, 0.2], [-0.3, 0.05], [0.5, -0.5]])
    first = model.log_prob(inputs_for(model), actions)[0]
    assert torch.equal(first, model.log_prob(inputs_for(model), actions)[0])


def pad(rows: torch.Tensor, mask: torch.Tensor, extra: int) -> tuple[torch.Tensor, torch.Tensor]:
    B, _, F = rows.shape
    return (
        torch.cat([rows, torch.zeros(B, extra, F)], dim=1),
        torch.cat([mask, torch.zeros(B, extra, dtype=torch.bool)], dim=1),
    )


@pytest.mark.parametrize("name", NAMES)
def test_padding_rows_change_nothing(name: str) -> None:
    model = tiny(name)
    inputs = inputs_for(model)
    rows, mask = pad(inputs.rows, inputs.mask, 4)
    kinds = torch.cat([inputs.kinds, torch.zeros(len(inputs), 4, dtype=torch.long)], dim=1)
    padded = ModelInput(rows, mask, kinds, pad(*inputs.extra, 3) if inputs.extra else ())
    actions = torch.tensor([[0.1, 0.2], [-0.3, 0.05], [0.5, -0.5]])
    torch.testing.assert_close(
        model.log_prob(padded, actions)[0], model.log_prob(inputs, actions)[0], atol=1e-5, rtol=0
    )


def swarms_of_sizes(model: MotionModel, sizes: list[int]) -> ModelInput:
    """One context of each swarm size in a 4 m square, in one batch: rows of several widths."""
    rng = np.random.default_rng(3)
    polygon = np.array([[[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]]])
    batches = []
    for robots in sizes:
        positions = rng.uniform(0.5, 3.5, size=(1, robots, 2))
        context = model.encoder.encode(positions, np.ones((1, robots), bool), polygon, [4])
        batches.append(ModelInput.from_context(context)[:1])
    return ModelInput.concatenate(batches)


@pytest.mark.parametrize("name", ["set", "lloyd"])
def test_what_padding_rows_hold_changes_nothing(name: str) -> None:
    model = tiny(name)
    inputs = swarms_of_sizes(model, [2, 6, 3])
    garbage = torch.tensor([math.nan, math.inf, 1e30, -7.0, 3.0, 0.5, 2.0])[: inputs.rows.shape[2]]
    rows = torch.where(inputs.mask[..., None], inputs.rows, garbage)
    kinds = torch.where(inputs.mask, inputs.kinds, 2)
    with torch.no_grad():
        filled = model.embed(ModelInput(rows, inputs.mask, kinds))
        assert torch.isfinite(filled).all()
        torch.testing.assert_close(filled, model.embed(inputs), atol=1e-6, rtol=0)


@pytest.mark.parametrize("name", ["set", "lloyd"])
def test_embedding_in_slices_equals_one_pass(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    from swarmguard.models import set_model

    model = tiny(name)
    inputs = swarms_of_sizes(model, [2, 8, 5, 3, 7, 2, 4, 6, 8, 3, 5, 2])
    with torch.no_grad():
        monkeypatch.setattr(set_model, "ROWS_PER_SLICE", 10**9)
        whole = model.embed(inputs)
        monkeypatch.setattr(set_model, "ROWS_PER_SLICE", 3 * inputs.mask.shape[1])
        sliced = model.embed(inputs)
        alone = torch.cat([model.embed(inputs[i : i + 1]) for i in range(len(inputs))])
    assert sliced.shape == (len(inputs), model.hyperparameters["embedding"])
    torch.testing.assert_close(sliced, whole, atol=1e-6, rtol=0)
    torch.testing.assert_close(alone, whole, atol=1e-6, rtol=0)


@pytest.mark.parametrize("name", NAMES)
def test_out_of_support_gets_the_floor_and_finite_gradients(name: str) -> None:
    model = tiny(name)
    inputs = repeat(inputs_for(model), 4)
    beyond = {"paper": A_MAX + 0.01, "set": 1.31, "lloyd": 1.31, "baseline": 1.21}[name]
    actions = torch.tensor([[5.0, 0.0], [0.1, 0.2], [0.0, beyond], [-0.3, 0.0]])
    log_density, outside = model.log_prob(inputs, actions)
    assert outside.tolist() == [True, False, True, False]
    assert log_density[outside].eq(LOG_DENSITY_FLOOR).all()
    (-log_density.mean()).backward()
    grads = [p.grad for p in model.parameters() if p.grad is not None]
    assert grads and all(torch.isfinite(g).all() for g in grads)
    assert any(g.abs().sum() > 0 for g in grads)


@pytest.mark.parametrize("name", NAMES)
def test_nan_densities_get_the_floor(name: str) -> None:
    model = tiny(name)
    with torch.no_grad():
        next(model.flow.parameters()).fill_(math.nan)
    log_density, outside = model.log_prob(inputs_for(model), torch.tensor([[0.1, 0.0]] * 3))
    assert outside.all() and log_density.eq(LOG_DENSITY_FLOOR).all()


@pytest.mark.parametrize("name", NAMES)
def test_samples_are_in_metres_within_the_support_and_reproducible(name: str) -> None:
    model = tiny(name)
    inputs = inputs_for(model)
    draw = lambda seed: model.sample(inputs, 50, torch.Generator().manual_seed(seed))  # noqa: E731
    samples = draw(0)
    assert samples.shape == (50, 3, 2) and samples.dtype == torch.float32
    assert torch.equal(samples, draw(0)) and not torch.equal(samples, draw(1))
    if name == "paper":
        assert samples.norm(dim=-1).max() <= A_MAX + 1e-5
    else:
        assert samples.abs().max() <= {"set": 1.3, "lloyd": 1.3, "baseline": 1.2}[name] + 1e-5
    _, outside = model.log_prob(repeat(inputs, 50)[:0], samples[:0, 0])  # empty batch works
    assert outside.shape == (0,)
    flat = samples.transpose(0, 1).reshape(-1, 2)
    _, outside = model.log_prob(inputs[torch.arange(3).repeat_interleave(50)], flat)
    assert not outside.any()


@pytest.mark.parametrize("name", ["set", "lloyd", "baseline"])
def test_latent_p_values_of_the_models_own_samples_are_uniform(name: str) -> None:
    model = tiny(name)
    inputs = inputs_for(model)
    samples = model.sample(inputs, 1000, torch.Generator().manual_seed(2))
    flat = samples.transpose(0, 1).reshape(-1, 2)
    p = model.latent_p_value(inputs[torch.arange(3).repeat_interleave(1000)], flat).numpy()
    assert p.dtype == np.float64 and ((p >= 0) & (p <= 1)).all()
    assert stats.kstest(p, "uniform").pvalue > 0.01
    beyond = torch.tensor([[5.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    assert model.latent_p_value(inputs, beyond)[0] == 0.0
    assert model.latent_p_value(inputs[:0], beyond[:0]).shape == (0,)


def header_of(path: Path) -> dict:
    return json.loads(torch.load(path, weights_only=True)["header"])


def rewrite_header(path: Path, header: dict | str) -> None:
    payload = torch.load(path, weights_only=True)
    text = header if isinstance(header, str) else json.dumps(header)
    torch.save({**payload, "header": text}, path)


@pytest.mark.parametrize("name", NAMES)
def test_save_load_round_trip(name: str, tmp_path: Path) -> None:
    model = tiny(name)
    path = save_model(tmp_path / "model.pt", model, {"epochs": 3, "note": "tiny"})
    header = header_of(path)
    assert header["format"] == FILE_FORMAT and header["model"] == name
    assert header["hyperparameters"] == model.hyperparameters and header["file_version"] == 2
    loaded, metadata = load_model(path)
    assert metadata == {"epochs": 3, "note": "tiny"} and type(loaded) is type(model)
    inputs, actions = inputs_for(model), torch.tensor([[0.1, 0.2], [-0.3, 0.05], [0.0, 0.0]])
    assert torch.equal(loaded.log_prob(inputs, actions)[0], model.log_prob(inputs, actions)[0])
    assert os.listdir(tmp_path) == ["model.pt"]  # one file, no temporary ones


def test_a_two_file_model_of_version_1_still_loads(tmp_path: Path) -> None:
    """Before one-file models, weights lay in the file and the header in ``<file>.json``."""
    model = tiny("set")
    path = tmp_path / "old.pt"
    torch.save(model.state_dict(), path)
    header = {**header_of(save_model(tmp_path / "new.pt", model, {"n": 1})), "file_version": 1}
    sidecar = tmp_path / "old.pt.json"
    sidecar.write_text(json.dumps(header))
    loaded, metadata = load_model(path)
    inputs, actions = inputs_for(model), torch.tensor([[0.1, 0.2], [-0.3, 0.05], [0.0, 0.0]])
    assert metadata == {"n": 1}
    assert torch.equal(loaded.log_prob(inputs, actions)[0], model.log_prob(inputs, actions)[0])
    sidecar.unlink()
    with pytest.raises(ModelFileError, match="version-1 sidecar"):
        load_model(path)
    sidecar.write_text(json.dumps(header))
    save_model(path, loaded, metadata)  # rewritten in today's layout: the sidecar goes
    assert not sidecar.exists() and load_model(path)[1] == {"n": 1}


def test_a_file_from_before_an_option_existed_loads_as_it_was_trained(tmp_path: Path) -> None:
    """Paper files written before ``activation`` and ``row_order`` existed hold a ReLU model
    that read its rows as given: they must not load with today's defaults (ELU, nearest first)."""
    published = {"activation": "relu", "row_order": "given"}
    torch.manual_seed(0)
    model = build_model("paper", **{**TINY["paper"], **published})
    path = save_model(tmp_path / "model.pt", model, {})
    written = header_of(path)
    for key in published:
        del written["hyperparameters"][key]
    rewrite_header(path, written)
    loaded, _ = load_model(path)
    assert {key: loaded.hyperparameters[key] for key in published} == published
    inputs, actions = inputs_for(model), torch.tensor([[0.1, 0.2], [-0.3, 0.05], [0.0, 0.0]])
    assert torch.equal(loaded.log_prob(inputs, actions)[0], model.log_prob(inputs, actions)[0])
    assert build_model("paper").hyperparameters["activation"] == "elu"


def test_bad_model_files_are_refused(tmp_path: Path) -> None:
    path = save_model(tmp_path / "model.pt", tiny("set"), {})
    good = header_of(path)
    with pytest.raises(ModelFileError, match="not a readable model file"):
        load_model(tmp_path / "missing.pt")
    for change, message in (
        ({"format": "other"}, "format"),
        ({"model": "nope"}, "nope"),
        ({"file_version": 3, "swarmguard_version": "9.0"}, "version 3 .written by swarmguard"),
    ):
        rewrite_header(path, {**good, **change})
        with pytest.raises(ModelFileError, match=message):
            load_model(path)
    rewrite_header(path, "{not json")
    with pytest.raises(ModelFileError, match="not JSON"):
        load_model(path)
    rewrite_header(path, {**good, "hyperparameters": {"bins": 5}})
    with pytest.raises(ModelFileError, match="weights"):  # weights of another shape
        load_model(path)
    rewrite_header(path, good)
    assert load_model(path)[1] == {}
    path.write_bytes(b"corrupt")
    with pytest.raises(ModelFileError, match="not a readable model file"):
        load_model(path)


class _Exploit:
    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[object, tuple[str]]:
        return os.mkdir, (str(self.marker),)


@pytest.mark.filterwarnings("ignore:Detected pickle protocol")
def test_loading_never_runs_code_from_the_weights_file(tmp_path: Path) -> None:
    path = save_model(tmp_path / "model.pt", tiny("set"), {})
    marker = tmp_path / "pwned"
    torch.save({"x": _Exploit(marker)}, path)
    with pytest.raises(ModelFileError):
        load_model(path)
    path.write_bytes(pickle.dumps(_Exploit(marker)))
    with pytest.raises(ModelFileError):
        load_model(path)
    assert not marker.exists()


def test_metadata_must_be_json(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="metadata"):
        save_model(tmp_path / "model.pt", tiny("set"), {"bad": object()})


def test_build_model_refuses_unknown_names_parameters_and_values() -> None:
    with pytest.raises(ConfigurationError, match="expected one of baseline, lloyd, paper, set"):
        build_model("transformer")
    with pytest.raises(ConfigurationError, match="unknown hyper-parameters"):
        build_model("paper", bin=3)
    for bad in (
        {"bins": 1},
        {"hidden": []},
        {"embedding": 2.5},
        {"factorised": 1},
        {"activation": "gelu"},
        {"row_order": "random"},
    ):
        with pytest.raises(ConfigurationError):
            build_model("paper", **bad)
    with pytest.raises(ConfigurationError, match="bound"):
        build_model("set", bound=0.0)


def test_weight_counts() -> None:
    """Paper: rational-quadratic splines (3 K − 1 parameters per dimension, the paper's cubic
    splines 2 K + 2) give 29,289 weights, 13 % above the published 25,887."""
    counts = {name: count_weights(build_model(name)) for name in NAMES}
    assert counts == {"paper": 29289, "set": 52682, "lloyd": 52814, "baseline": 16652}
    assert counts["paper"] == pytest.approx(25887, rel=0.15)
    lstm = build_model("paper").lstm
    assert count_weights(lstm) + count_weights(build_model("paper").project) == 16371


def test_paper_factorised_false_builds_an_autoregressive_flow() -> None:
    model = build_model("paper", factorised=False, **TINY["paper"])
    log_density, outside = model.log_prob(inputs_for(model), torch.tensor([[0.1, 0.2]] * 3))
    assert torch.isfinite(log_density).all() and not outside.any()


def test_inputs_are_validated() -> None:
    paper, baseline = tiny("paper"), tiny("baseline")
    inputs = inputs_for(paper)
    with pytest.raises(InputError, match="'baseline' context"):
        baseline.log_prob(inputs, torch.zeros(3, 2))
    with pytest.raises(InputError, match="actions"):
        paper.log_prob(inputs, torch.zeros(2, 2))
    with pytest.raises(InputError, match="NaN"):
        paper.log_prob(inputs, torch.full((3, 2), math.nan))
    mask = inputs.mask.clone()
    mask[:, 0] = False
    with pytest.raises(InputError, match="before padding"):
        ModelInput(inputs.rows, mask, inputs.kinds)
    with pytest.raises(InputError, match="int64"):
        ModelInput(inputs.rows, inputs.mask, inputs.kinds.int())


def test_model_input_from_contexts_and_slicing() -> None:
    baseline = inputs_for(tiny("baseline"), scenes=2)
    assert len(baseline) == 6 and len(baseline.extra) == 2
    assert baseline.rows.shape == (6, 2, 2) and baseline.extra[0].shape == (6, 4, 2)
    part = baseline[2:4]
    assert len(part) == 2 and torch.equal(part.extra[0], baseline.extra[0][2:4])
    assert torch.equal(baseline[-1].rows, baseline.rows[-1:])


def test_lstm_summary_by_length_groups_equals_packed_sequences() -> None:
    from torch.nn.utils.rnn import pack_padded_sequence

    from swarmguard.models.paper import lstm_summary

    torch.manual_seed(3)
    lstm = torch.nn.LSTM(5, 4, 2, batch_first=True, bidirectional=True)
    rows = torch.randn(9, 6, 5)
    lengths = torch.tensor([6, 1, 3, 3, 0, 6, 2, 5, 1])
    mask = torch.arange(6) < lengths[:, None]
    grouped = lstm_summary(lstm, rows, mask)
    real = lengths > 0
    packed = pack_padded_sequence(rows[real], lengths[real], batch_first=True, enforce_sorted=False)
    _, (hidden, _) = lstm(packed)
    torch.testing.assert_close(grouped[real], torch.cat([hidden[-2], hidden[-1]], dim=-1))
    assert torch.equal(grouped[~real], torch.zeros(1, 8))


def test_slicing_drops_padding_columns_no_sample_needs() -> None:
    rows = torch.randn(3, 5, 5)
    mask = torch.arange(5) < torch.tensor([[2], [4], [1]])
    kinds = mask.to(torch.int64)
    inputs = ModelInput(rows, mask, kinds)
    part = inputs[torch.tensor([0, 2])]
    assert part.rows.shape == (2, 2, 5) and torch.equal(part.rows, rows[[0, 2], :2])
    assert inputs.lengths().tolist() == [2, 4, 1]


def test_set_model_with_neighbours_ignores_robots_beyond_the_nearest() -> None:
    torch.manual_seed(0)
    model = build_model("set", neighbours=2, row_hidden=[8], embedding=4, bins=4, hidden=[8])
    assert model.encoder == PAPER_ENCODER.reading(2) and model.hyperparameters["neighbours"] == 2
    assert type(model).encoder == PAPER_ENCODER
    square = [[[0, 0], [40, 0], [40, 40], [0, 40]]]
    near = [[5.0, 5.0], [6.0, 5.0], [5.0, 6.5]]
    far = [[35.0, 35.0], [30.0, 36.0]]

    def first_robot(encoder: ContextEncoder, positions: list) -> ModelInput:
        context = encoder.encode([positions], [[True] * len(positions)], square, [4])
        return ModelInput.from_context(context)[0]

    with torch.no_grad():
        torch.testing.assert_close(
            model.embed(first_robot(model.encoder, near)),
            model.embed(first_robot(model.encoder, near + far)),
        )
        everyone = build_model("set", row_hidden=[8], embedding=4, bins=4, hidden=[8])
        assert not torch.allclose(
            everyone.embed(first_robot(everyone.encoder, near)),
            everyone.embed(first_robot(everyone.encoder, near + far)),
        )
    with pytest.raises(ConfigurationError, match="neighbours"):
        build_model("set", neighbours=0)


def test_the_paper_model_on_the_2d_action_is_a_density_in_the_plane() -> None:
    torch.manual_seed(0)
    model = build_model("paper", action_encoding="2d", lstm_hidden=4, embedding=3, bins=6)
    square = [[[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]]]
    context = PAPER_ENCODER.encode([[[1.0, 1.0], [3.0, 1.0]]], [[True, True]], square, [4])
    one = ModelInput.from_context(context)[0:1]
    grid = torch.linspace(-1.29, 1.29, 81)
    points = torch.stack(torch.meshgrid(grid, grid, indexing="ij"), dim=-1).reshape(-1, 2)
    inputs = ModelInput(*(t.expand(len(points), *t.shape[1:]) for t in (one.rows, one.mask,
                                                                         one.kinds)))  # fmt: skip
    with torch.no_grad():
        log_density, _ = model.log_prob(inputs, points)
        torch.testing.assert_close(model.log_score(inputs, points)[0], log_density)
    assert float(log_density.exp().sum() * (grid[1] - grid[0]) ** 2) == pytest.approx(1, abs=0.02)
    with pytest.raises(ConfigurationError, match="action_encoding"):
        build_model("paper", action_encoding="polar")
    with pytest.raises(InputError, match="2-D action"):
        model.log_prob_encoded(one, torch.zeros(1, 3))
