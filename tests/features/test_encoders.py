"""Context encoders: each model holds one, and every encoding gives one type of batch."""

from __future__ import annotations

import numpy as np
import pytest

from swarmguard.errors import InputError
from swarmguard.features import ENCODERS, ContextBatch, encoder_named
from swarmguard.models import ModelInput, MotionModel, build_model

SQUARE = np.array([[[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]]])


@pytest.mark.parametrize("name", list(ENCODERS))
def test_an_encoder_gives_a_batch_of_its_row_widths(name: str) -> None:
    encoder = encoder_named(name)
    positions = np.array([[[1.0, 1.0], [3.0, 1.0], [2.0, 3.0]]])
    batch = encoder.encode(positions, np.ones((1, 3), bool), SQUARE, [4])
    assert isinstance(batch, ContextBatch) and len(batch) == 3
    assert tuple(part.rows.shape[2] for part in batch.sets) == encoder.row_features
    both = ContextBatch.concatenate([batch, batch])
    assert len(both) == 6 and len(both.sets) == len(batch.sets)


def test_batches_of_two_encodings_do_not_mix() -> None:
    scene = (np.array([[[1.0, 1.0], [3.0, 1.0]]]), np.ones((1, 2), bool), SQUARE, [4])
    paper, baseline = (encoder_named(n).encode(*scene) for n in ("paper", "baseline"))
    with pytest.raises(InputError, match="one encoding"):
        ContextBatch.concatenate([paper, baseline])
    with pytest.raises(InputError, match="context: expected one of"):
        encoder_named("lstm")


@pytest.mark.parametrize("name", sorted(MotionModel.registry))
def test_every_model_holds_an_encoder_that_fits_it(name: str) -> None:
    model = build_model(name)
    assert model.encoder == ENCODERS[model.encoder.name]
    positions = np.array([[[1.0, 1.0], [3.0, 1.0]]])
    inputs = ModelInput.from_context(model.encoder.encode(positions, [[True, True]], SQUARE, [4]))
    model.check_inputs(inputs)  # raises if the widths do not fit
