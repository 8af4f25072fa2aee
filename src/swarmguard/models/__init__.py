"""Motion models: embedding nets and zuko flows of a robot's action given its context.

Every model (:class:`MotionModel`) takes a batch of contexts (:class:`ModelInput`, built from
:mod:`swarmguard.features`) and gives the log density of the 2-D action in m⁻² (higher = more
normal), with a finite floor and a flag for actions outside its support; detection reads
:meth:`MotionModel.log_score`, the same except for the paper model (its 3-D density):

- ``"paper"`` (:class:`PaperModel`): the proposed model, a bidirectional LSTM and a 3-D spline
  flow on the action's 3-D encoding, its density turned into m⁻²;
- ``"set"`` (:class:`SetModel`): ours, a permutation-invariant set encoder and a 2-D
  autoregressive spline flow;
- ``"lloyd"`` (:class:`LloydModel`): ours, the set model told the robot's Lloyd target (the
  centroid a normal robot drives to);
- ``"baseline"`` (:class:`BaselineModel`): the earlier paper's two LSTMs and 2-D flow.

:class:`ResidualModel` is of another kind: the density of the one-step residual (a robot's step
minus the step physics predicted), not of the action given a snapshot
(:mod:`swarmguard.models.residual`).

:func:`build_model` makes one by name, :func:`save_model` / :func:`load_model` store it in one
file: a JSON header and tensors-only weights.

Example:
    >>> import torch
    >>> from swarmguard.features import PAPER_ENCODER
    >>> context = PAPER_ENCODER.encode([[[1.0, 1.0], [3.0, 1.0]]], [[True, True]],
    ...                                 [[[0, 0], [4, 0], [4, 4], [0, 4]]], [4])
    >>> model = build_model("set")
    >>> log_density, outside = model.log_prob(ModelInput.from_context(context),
    ...                                       torch.tensor([[0.1, 0.0], [5.0, 0.0]]))
    >>> outside.tolist(), log_density[1].item() == LOG_DENSITY_FLOOR
    ([False, True], True)
"""

from __future__ import annotations

from swarmguard.models.base import (
    FILE_FORMAT,
    LOG_DENSITY_FLOOR,
    ModelInput,
    MotionModel,
    build_model,
    build_saved_model,
    count_weights,
    load_model,
    model_class,
    save_model,
    training_datasets,
)
from swarmguard.models.baseline import BaselineModel
from swarmguard.models.paper import PaperModel
from swarmguard.models.residual import (
    ResidualModel,
    load_residual_model,
    residual_inputs,
    save_residual_model,
)
from swarmguard.models.set_model import LloydModel, SetModel

__all__ = [
    "FILE_FORMAT",
    "LOG_DENSITY_FLOOR",
    "BaselineModel",
    "LloydModel",
    "ModelInput",
    "MotionModel",
    "PaperModel",
    "ResidualModel",
    "SetModel",
    "build_model",
    "build_saved_model",
    "count_weights",
    "load_model",
    "load_residual_model",
    "model_class",
    "residual_inputs",
    "save_model",
    "save_residual_model",
    "training_datasets",
]
