"""Pieces shared by the models whose flow acts on the raw 2-D action in a square box."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
import zuko

from swarmguard.models.base import box_flow, box_spline, spline_shapes

__all__ = ["PlanarBox", "autoregressive_planar_flow"]


def autoregressive_planar_flow(
    context: int, transforms: int, bins: int, hidden: Sequence[int]
) -> zuko.flows.LazyTransform:
    """Masked autoregressive spline layers on the 2-D box, alternating the order of x and y,
    each conditioned on a ``context``-sized embedding."""
    return box_flow(
        [
            zuko.flows.MaskedAutoregressiveTransform(
                2,
                context,
                order=torch.arange(2) if i % 2 == 0 else torch.arange(1, -1, -1),
                univariate=box_spline,
                shapes=spline_shapes(bins),
                hidden_features=hidden,
            )
            for i in range(transforms)
        ],
        2,
    )


class PlanarBox:
    """Maps 2-D actions (metres) into the box [−1, 1]² by ``u = a / bound``; mixed into models
    that define ``bound``."""

    bound: float

    def to_box(self, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``u = a / bound``, log-Jacobian ``−2 log bound``."""
        log_jacobian = torch.full_like(actions[..., 0], -2.0 * math.log(self.bound))
        return actions / self.bound, log_jacobian

    def from_box(self, points: torch.Tensor) -> torch.Tensor:
        """``a = bound · u``."""
        return points * self.bound
