"""Our model: a permutation-invariant set encoder and a 2-D autoregressive spline flow.

The context rows of :func:`swarmguard.features.paper_context` (with a learned embedding of each
row's kind, which tells vertices from edge points) go through a per-row MLP, are pooled by a
masked mean and a masked max, and an MLP maps the pooled vector to the embedding (deep sets):
the embedding does not depend on the order of the rows or on padding. The flow models the raw
2-D action, scaled into the box by ``u = a / bound`` with ``bound = 1.3 m`` (a step moves at most
1.2 m per axis, so normal actions lie inside with a margin); its masked autoregressive spline
layers (zuko's ``MaskedAutoregressiveTransform`` with rational-quadratic splines on [−1, 1],
alternating order) model the dependence between ``a_x`` and ``a_y``. The density is in m⁻²: the
scaling adds ``−2 log bound``.

With ``neighbours=k`` the model's :attr:`encoder` gives it contexts of only the k nearest other
robots (and every polygon row), so its cost per robot stays the same however large the swarm
grows; a model trained on swarms of at most k + 1 robots reads them exactly as before.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import ClassVar

import torch
import zuko
from torch import nn

from swarmguard.errors import ConfigurationError
from swarmguard.features import (
    LLOYD_ENCODER,
    PAPER_ENCODER,
)
from swarmguard.models.base import (
    ModelInput,
    MotionModel,
    check_int,
    check_ints,
)
from swarmguard.models.planar import PlanarBox, autoregressive_planar_flow

__all__ = ["LloydModel", "SetModel", "forward_in_place", "masked_pool"]

#: Context rows (real and padding) per slice of :meth:`SetModel.embed`. A slice's hidden layers
#: (8,192 rows × 64 float32, 2 MB each) stay in the CPU's caches; a whole pass's would be tens
#: of megabytes, and allocating, masking and reading them back cost more than the arithmetic.
ROWS_PER_SLICE = 8192


def forward_in_place(mlp: nn.Sequential, features: torch.Tensor) -> torch.Tensor:
    """``mlp(features)``, each ReLU overwriting the output of the layer before it: the same
    numbers bit for bit, without a second tensor of every hidden layer (for a batch's context
    rows, tens of megabytes each, whose allocation cost more than the ReLU).

    Example:
        >>> mlp = zuko.nn.MLP(3, 2, hidden_features=(8,))
        >>> features = torch.randn(5, 3)
        >>> torch.equal(forward_in_place(mlp, features), mlp(features))
        True
    """
    for layer in mlp:
        features = features.relu_() if isinstance(layer, nn.ReLU) else layer(features)
    return features


def masked_pool(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean and max over each sample's real rows; zeros for a sample without rows.

    Args:
        values: (B, K, H) float, every sample's rows, padding included (finite).
        mask: (B, K) bool, True for real rows.

    Returns:
        (B, 2 H): the mean, then the max. The sums run over the padded layout, zeros at the
        padding, so they add in the same order whatever the padding. ``values`` is
        overwritten (its padding set to the lowest float).

    Example:
        >>> values = torch.tensor([[[1.0], [3.0]], [[7.0], [9.0]], [[5.0], [8.0]]])
        >>> masked_pool(values, torch.tensor([[True, True], [False, False], [True, False]]))
        tensor([[2., 3.],
                [0., 0.],
                [5., 5.]])
    """
    samples, width = values.shape[0], values.shape[2]
    real = mask.to(values.dtype)
    count = real.sum(dim=1, keepdim=True)
    mean = (values * real[..., None]).sum(dim=1) / count.clamp(min=1.0)
    lowest = torch.finfo(values.dtype).min
    if mask.shape[1]:
        largest = values.add_(((1.0 - real) * lowest)[..., None]).amax(dim=1)
    else:
        largest = values.new_full((samples, width), lowest)
    return torch.cat([mean, torch.where(count > 0, largest, 0.0)], dim=-1)


class SetModel(PlanarBox, MotionModel):
    """Deep-sets encoder of the paper context and a 2-D spline flow on a ±``bound`` m box.

    Args:
        kind_embedding: size of the learned embedding of a row's kind.
        row_hidden: hidden layer sizes of the per-row MLP; its output has the last size.
        embedding: size of the context embedding.
        transforms: autoregressive spline layers.
        bins: spline bins.
        hidden: hidden layer sizes of each layer's conditioner.
        bound: metres, half the side of the support box of the action.
        neighbours: read contexts of only this many nearest other robots (None: all); the
            model's :attr:`encoder` makes them.

    Raises:
        ConfigurationError: a value of the wrong type or out of range.

    Example:
        >>> from swarmguard.models import build_model, count_weights
        >>> count_weights(build_model("set"))
        52682
    """

    name: ClassVar[str] = "set"
    encoder = PAPER_ENCODER
    #: Row kinds the context holds (``swarmguard.features.KIND_*``: padding, robot, vertex,
    #: edge point).
    row_kinds: ClassVar[int] = 4

    def __init__(
        self,
        *,
        kind_embedding: int = 4,
        row_hidden: Sequence[int] = (64, 64),
        embedding: int = 32,
        transforms: int = 3,
        bins: int = 16,
        hidden: Sequence[int] = (64, 64),
        bound: float = 1.3,
        neighbours: int | None = None,
    ) -> None:
        if isinstance(bound, bool) or not isinstance(bound, int | float) or not bound > 0:
            raise ConfigurationError(f"bound: expected a positive number of metres, got {bound!r}")
        row_hidden, hidden = check_ints("row_hidden", row_hidden), check_ints("hidden", hidden)
        super().__init__(
            {
                "kind_embedding": check_int("kind_embedding", kind_embedding),
                "row_hidden": row_hidden,
                "embedding": check_int("embedding", embedding),
                "transforms": check_int("transforms", transforms),
                "bins": check_int("bins", bins, minimum=2),
                "hidden": hidden,
                "bound": float(bound),
                "neighbours": None if neighbours is None else check_int("neighbours", neighbours),
            }
        )
        self.bound = float(bound)
        self.encoder = type(self).encoder.reading(neighbours)
        self.kinds = nn.Embedding(self.row_kinds, kind_embedding)
        self.rows = zuko.nn.MLP(
            self.encoder.row_features[0] + kind_embedding,
            row_hidden[-1],
            hidden_features=row_hidden[:-1],
        )
        self.pooled = zuko.nn.MLP(2 * row_hidden[-1], embedding, hidden_features=row_hidden[-1:])
        self.flow = autoregressive_planar_flow(embedding, transforms, bins, hidden)

    def embed(self, inputs: ModelInput) -> torch.Tensor:
        """Per-row MLP → mean and max over each sample's rows → MLP: (B, embedding),
        order-invariant. The rows go through the per-row MLP in slices of samples of at most
        :data:`ROWS_PER_SLICE` rows, each slice cut to its widest sample (what padding is
        left is zeroed, and pooling ignores it): the same numbers as one pass, in less time."""
        samples_per_slice = max(1, ROWS_PER_SLICE // max(1, inputs.mask.shape[1]))
        pooled = [
            self._pool_rows(inputs[first:last])
            for first, last in _slices(len(inputs), samples_per_slice)
        ]
        return forward_in_place(self.pooled, torch.cat(pooled))

    def _pool_rows(self, inputs: ModelInput) -> torch.Tensor:
        """The per-row MLP of every row of ``inputs``, pooled: (B, 2 H)."""
        samples, width = inputs.mask.shape
        features = torch.cat(
            [
                torch.where(inputs.mask[..., None], inputs.rows, 0.0),
                self.kinds(inputs.kinds.clamp(0, self.row_kinds - 1)),
            ],
            dim=-1,
        )
        hidden = forward_in_place(self.rows, features.view(-1, features.shape[-1]))
        return masked_pool(hidden.view(samples, width, hidden.shape[-1]), inputs.mask)


def _slices(total: int, size: int) -> list[tuple[int, int]]:
    """(first, last) bounds of consecutive slices of ``size`` covering ``range(total)``; one
    empty slice when ``total`` is 0 (so an empty batch still pools to (0, 2 H))."""
    return [(first, min(first + size, total)) for first in range(0, total, size)] or [(0, 0)]


class LloydModel(SetModel):
    """The set model reading :func:`swarmguard.features.lloyd_context`: the paper context plus
    the robot's Lloyd target, the centroid of its Voronoi cell that a normal robot drives to.

    Told where a normal robot would go, the model only has to learn how it gets there (speed
    limit, wheel dynamics) and how much that varies, so an antagonist that drives anywhere else
    (a weighted centroid, an ROI) stands out by the distance between where it went and where
    its target was. Arguments as :class:`SetModel`.

    Example:
        >>> from swarmguard.models import build_model, count_weights
        >>> model = build_model("lloyd")
        >>> model.encoder.name, count_weights(model)
        ('lloyd', 52814)
    """

    name: ClassVar[str] = "lloyd"
    encoder = LLOYD_ENCODER
    row_kinds: ClassVar[int] = 5
