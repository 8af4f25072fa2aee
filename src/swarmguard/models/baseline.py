"""The earlier paper's model (SPEC §6): two LSTMs and a masked autoregressive spline flow.

It reads the two sets of :func:`swarmguard.features.baseline_context`: the other robots and the
polygon's vertices, each ``d / extent``. A unidirectional LSTM per set (robots: hidden 20,
vertices: hidden 10, 3 layers each) reads the rows in order; the last layer's final states are
concatenated into the context (30). A masked autoregressive flow of 4 rational-quadratic spline
layers (10 bins, conditioner hidden 15, alternating order) maps ``u = a / 1.2 m`` to a uniform
base on [−1, 1]², so the support is the ±1.2 m box and the density is in m⁻²
(``−2 log 1.2`` for the scaling). zuko's splines are rational-quadratic; the default model has
16,652 weights where the published one has 19,212 (the LSTMs, 10,960 weights, match; the
published flow's conditioners are not fully specified).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import ClassVar

import torch
from torch import nn

from swarmguard.errors import ConfigurationError
from swarmguard.features import BASELINE_ENCODER, ContextEncoder
from swarmguard.models.base import (
    ModelInput,
    MotionModel,
    check_int,
    check_ints,
)
from swarmguard.models.paper import lstm_summary
from swarmguard.models.planar import PlanarBox, autoregressive_planar_flow

__all__ = ["BaselineModel"]


class BaselineModel(PlanarBox, MotionModel):
    """The baseline of SPEC §6 on the two-set baseline context, published sizes as defaults.

    Args:
        robot_hidden: hidden size of the robots' LSTM.
        vertex_hidden: hidden size of the vertices' LSTM.
        lstm_layers: layers of each LSTM.
        transforms: autoregressive spline layers.
        bins: spline bins.
        hidden: hidden layer sizes of each layer's conditioner.
        bound: metres, half the side of the support box of the action.

    Raises:
        ConfigurationError: a value of the wrong type or out of range.

    Example:
        >>> from swarmguard.models import build_model, count_weights
        >>> model = build_model("baseline")
        >>> count_weights(model), model.encoder.name
        (16652, 'baseline')
    """

    name: ClassVar[str] = "baseline"
    encoder: ClassVar[ContextEncoder] = BASELINE_ENCODER

    def __init__(
        self,
        *,
        robot_hidden: int = 20,
        vertex_hidden: int = 10,
        lstm_layers: int = 3,
        transforms: int = 4,
        bins: int = 10,
        hidden: Sequence[int] = (15,),
        bound: float = 1.2,
    ) -> None:
        if isinstance(bound, bool) or not isinstance(bound, int | float) or not bound > 0:
            raise ConfigurationError(f"bound: expected a positive number of metres, got {bound!r}")
        hidden = check_ints("hidden", hidden)
        super().__init__(
            {
                "robot_hidden": check_int("robot_hidden", robot_hidden),
                "vertex_hidden": check_int("vertex_hidden", vertex_hidden),
                "lstm_layers": check_int("lstm_layers", lstm_layers),
                "transforms": check_int("transforms", transforms),
                "bins": check_int("bins", bins, minimum=2),
                "hidden": hidden,
                "bound": float(bound),
            }
        )
        self.bound = float(bound)
        self.robots = nn.LSTM(
            self.encoder.row_features[0], robot_hidden, lstm_layers, batch_first=True
        )
        self.vertices = nn.LSTM(
            self.encoder.row_features[0], vertex_hidden, lstm_layers, batch_first=True
        )
        self.flow = autoregressive_planar_flow(
            robot_hidden + vertex_hidden, transforms, bins, hidden
        )

    def embed(self, inputs: ModelInput) -> torch.Tensor:
        """Final states of both LSTMs, concatenated: (B, robot_hidden + vertex_hidden)."""
        robots = lstm_summary(self.robots, inputs.rows, inputs.mask)
        return torch.cat([robots, lstm_summary(self.vertices, *inputs.extra)], dim=-1)
