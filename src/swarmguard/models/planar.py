"""Pieces shared by the models whose flow acts on the raw 2-D action in a square box."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
import zuko

from swarmguard.models.base import box_flow, box_spline, spline_shapes

__all__ = ["PlanarBox", "autoregressive_planar_flow", "from_planar_box", "to_planar_box"]


def to_planar_box(actions: torch.Tensor, bound: float) -> tuple[torch.Tensor, torch.Tensor]:
    """``u = a / bound`` of (..., 2) actions (metres), and its log-Jacobian ``−2 log bound``.

    Example:
        >>> points, log_jacobian = to_planar_box(torch.tensor([[0.65, -1.3]]), 1.3)
        >>> points.tolist(), round(float(log_jacobian[0]), 4)
        ([[0.5, -1.0]], -0.5247)
    """
    log_jacobian = torch.full_like(actions[..., 0], -2.0 * math.log(bound))
    return actions / bound, log_jacobian


def from_planar_box(points: torch.Tensor, bound: float) -> torch.Tensor:
    """``a = bound · u``: the actions (metres) of points of the box."""
    return points * bound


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
        """``u = a / bound``, log-Jacobian ``−2 log bound`` (:func:`to_planar_box`)."""
        return to_planar_box(actions, self.bound)

    def from_box(self, points: torch.Tensor) -> torch.Tensor:
        """``a = bound · u``."""
        return from_planar_box(points, self.bound)
