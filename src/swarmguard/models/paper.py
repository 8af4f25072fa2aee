"""The paper's proposed model (SPEC §6): a bidirectional LSTM and a 3-D spline flow.

The context rows of :func:`swarmguard.features.paper_context` are read as a sequence by a
bidirectional LSTM (3 layers, hidden 16); the last layer's final forward and backward states go
through Linear → ELU (published: ReLU) to an embedding of 19. The action is encoded in 3-D as
:func:`swarmguard.features.encode_actions_3d` does, ``e = (a_x/‖a‖, a_y/‖a‖, ‖a‖/A_MAX)``, and
moved into the base box by ``u = (e_x, e_y, 2 e_z − 1)``. A flow of 3 spline layers (21 bins,
identity = linear tails outside the box, conditioner MLP with one hidden layer of 20 and a tanh on
its output) maps ``u`` to a uniform base on ``[−1, 1]³``.

Deviations and facts to know:

- Two defaults differ from the published model, because they let it learn in the minutes of CPU
  training it gets here (the published one trained for 647 epochs): the LSTM reads the rows
  nearest entity first (``row_order="nearest_first"``; published: shuffled rows, read as they
  come), and the embedding ends in an ELU (``activation="elu"``; published: ReLU, with which
  12 of the 19 units of our trained models were dead, zero for every context). Both published
  choices remain: ``build_model("paper", activation="relu", row_order="given")``. Model files
  written before these options existed load as they were trained (ReLU, rows as given).

- The paper uses piecewise-cubic splines; zuko has rational-quadratic ones, used here. With
  3 K − 1 parameters per dimension instead of the cubic spline's 2 K + 2, the default model has
  29,289 weights instead of the published 25,887 (the embedding, 16,371 weights, matches).
- By default (``factorised=True``), as published, every layer transforms each of the three
  dimensions from the context alone (zuko's ``ElementWiseTransform``), so the density factorises
  over ``e_x``, ``e_y``, ``e_z``. ``factorised=False`` uses masked autoregressive layers instead.
- :meth:`PaperModel.log_prob` is the 2-D action's density in m⁻²: the 3-D density of ``e``
  (:meth:`PaperModel.log_prob_encoded`, what the paper reports) plus
  :func:`swarmguard.features.log_jacobian_3d`. The 3-D density integrates to 1 over the box, but
  the encoded actions lie on a cylinder, and the 3-D density restricted to it is not normalised:
  the 2-D density integrates to ``∫ p_e`` over the cylinder (π/2 for a uniform ``p_e``), not 1.
- Detection reads :meth:`PaperModel.log_score`, the 3-D density, as the paper does: the 2-D
  density's Jacobian ``1/‖a‖`` makes tiny actions look probable in any context (with it, a
  brute-force robot that has stopped at its ROI looks more normal than a normal robot).
- :meth:`~swarmguard.models.base.MotionModel.sample` draws from the 3-D flow and decodes with
  the direction normalised (:func:`swarmguard.features.decode_actions_3d`), so samples do not
  follow the (unnormalised) 2-D density exactly.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import ClassVar

import torch
import zuko
from torch import nn

from swarmguard.errors import ConfigurationError, InputError
from swarmguard.features import (
    A_MAX,
    DISTANCE_COLUMN,
    MIN_ACTION_NORM,
    PAPER_ENCODER,
    ContextEncoder,
)
from swarmguard.models.base import (
    ModelInput,
    MotionModel,
    box_flow,
    box_spline,
    check_int,
    check_ints,
    floored,
    spline_shapes,
)
from swarmguard.models.planar import from_planar_box, to_planar_box

__all__ = ["PaperModel", "lstm_summary"]

#: How the LSTM may read the rows.
_ROW_ORDERS = ("given", "nearest_first")

#: How the flow sees an action: the paper's 3-D encoding, or the raw 2-D action (the ablation).
_ACTION_ENCODINGS = ("3d", "2d")

#: Metres: half the side of the 2-D encoding's box (a step moves at most 1.2 m per axis).
_PLANAR_BOUND = 1.3

#: Activations the embedding may end with.
_ACTIVATIONS: dict[str, type[nn.Module]] = {"relu": nn.ReLU, "elu": nn.ELU}


def lstm_summary(lstm: nn.LSTM, rows: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """The last layer's final hidden states of an LSTM over each sample's real rows.

    Samples are grouped by their number of real rows and each group runs unpadded, which is
    what packing does but several times faster on the CPU (a training batch drawn from one
    length bucket is a single group); a sample without rows gets zeros.

    Args:
        lstm: a ``batch_first`` LSTM.
        rows: (B, K, F) float32. mask: (B, K) bool, real rows first.

    Returns:
        (B, H) or, bidirectional, (B, 2 H): the forward state, then the backward state.

    Example:
        >>> lstm = nn.LSTM(2, 3, batch_first=True, bidirectional=True)
        >>> rows, mask = torch.ones(4, 5, 2), torch.arange(5) < torch.tensor([[5], [2], [2], [0]])
        >>> summary = lstm_summary(lstm, rows, mask)
        >>> summary.shape, bool(torch.allclose(summary[1], summary[2]))
        (torch.Size([4, 6]), True)
        >>> float(summary[3].detach().abs().sum())
        0.0
    """
    lengths = mask.sum(dim=1)
    summary = rows.new_zeros(rows.shape[0], lstm.hidden_size * (2 if lstm.bidirectional else 1))
    for length in torch.unique(lengths).tolist():
        if length == 0:
            continue
        group = torch.nonzero(lengths == length).flatten()
        _, (hidden, _) = lstm(rows[group, :length])
        last = hidden[-2:] if lstm.bidirectional else hidden[-1:]
        summary = summary.index_copy(0, group, torch.cat(tuple(last), dim=-1))
    return summary


class PaperModel(MotionModel):
    """The proposed model of SPEC §6, published hyper-parameters as defaults.

    Args:
        lstm_hidden: hidden size of each LSTM direction.
        lstm_layers: LSTM layers.
        embedding: size of the context embedding.
        transforms: spline layers of the flow.
        bins: spline bins.
        hidden: hidden layer sizes of each layer's conditioner MLP.
        factorised: True: element-wise splines from the context alone (published); False:
            masked autoregressive splines (the dimensions depend on each other).
        tanh_output: put a tanh on the conditioners' outputs (published).
        activation: the embedding's activation: ``"elu"`` or ``"relu"`` (published).
        row_order: ``"nearest_first"``: the LSTM reads the rows sorted by distance, the
            nearest entity first; ``"given"``: as they come (published: shuffled).
        bidirectional: read the rows both ways (published) or forwards only (the ablation).
        action_encoding: ``"3d"``: the flow models the paper's 3-D encoding (published);
            ``"2d"``: the raw action in the box ±1.3 m (the paper's ablation), scored by its
            2-D density.

    Raises:
        ConfigurationError: a value of the wrong type or out of range.

    Example:
        >>> from swarmguard.models import build_model, count_weights
        >>> model = build_model("paper")
        >>> count_weights(model), model.encoder.name
        (29289, 'paper')
    """

    name: ClassVar[str] = "paper"
    encoder: ClassVar[ContextEncoder] = PAPER_ENCODER
    added_hyperparameters: ClassVar[dict[str, str | bool]] = {
        "activation": "relu",
        "row_order": "given",
        "bidirectional": True,
        "action_encoding": "3d",
    }

    def __init__(
        self,
        *,
        lstm_hidden: int = 16,
        lstm_layers: int = 3,
        embedding: int = 19,
        transforms: int = 3,
        bins: int = 21,
        hidden: Sequence[int] = (20,),
        factorised: bool = True,
        tanh_output: bool = True,
        activation: str = "elu",
        row_order: str = "nearest_first",
        bidirectional: bool = True,
        action_encoding: str = "3d",
    ) -> None:
        for flag, value in (
            ("factorised", factorised),
            ("tanh_output", tanh_output),
            ("bidirectional", bidirectional),
        ):
            if not isinstance(value, bool):
                raise ConfigurationError(f"{flag}: expected True or False, got {value!r}")
        if activation not in _ACTIVATIONS:
            raise ConfigurationError(
                f"activation: expected one of {', '.join(_ACTIVATIONS)}, got {activation!r}"
            )
        if action_encoding not in _ACTION_ENCODINGS:
            raise ConfigurationError(
                f"action_encoding: expected one of {', '.join(_ACTION_ENCODINGS)}, "
                f"got {action_encoding!r}"
            )
        if row_order not in _ROW_ORDERS:
            raise ConfigurationError(
                f"row_order: expected one of {', '.join(_ROW_ORDERS)}, got {row_order!r}"
            )
        hidden = check_ints("hidden", hidden)
        super().__init__(
            {
                "lstm_hidden": check_int("lstm_hidden", lstm_hidden),
                "lstm_layers": check_int("lstm_layers", lstm_layers),
                "embedding": check_int("embedding", embedding),
                "transforms": check_int("transforms", transforms),
                "bins": check_int("bins", bins, minimum=2),
                "hidden": hidden,
                "factorised": factorised,
                "tanh_output": tanh_output,
                "activation": activation,
                "row_order": row_order,
                "bidirectional": bidirectional,
                "action_encoding": action_encoding,
            }
        )
        dimensions = 3 if action_encoding == "3d" else 2
        self.lstm = nn.LSTM(
            self.encoder.row_features[0],
            lstm_hidden,
            lstm_layers,
            batch_first=True,
            bidirectional=bidirectional,
        )
        directions = 2 if bidirectional else 1
        self.project = nn.Sequential(
            nn.Linear(directions * lstm_hidden, embedding), _ACTIVATIONS[activation]()
        )
        layers = []
        for i in range(transforms):
            options = {
                "univariate": box_spline,
                "shapes": spline_shapes(bins),
                "hidden_features": hidden,
            }
            if factorised:
                layer = zuko.flows.ElementWiseTransform(dimensions, embedding, **options)
            else:
                order = torch.arange(dimensions)
                order = order if i % 2 == 0 else order.flip(0)
                layer = zuko.flows.MaskedAutoregressiveTransform(
                    dimensions, embedding, order=order, **options
                )
            if tanh_output:
                layer.hyper.append(nn.Tanh())
            layers.append(layer)
        self.flow = box_flow(layers, dimensions)

    def embed(self, inputs: ModelInput) -> torch.Tensor:
        """(Bidirectional) LSTM over the rows → Linear → activation: (B, embedding) float32."""
        rows = inputs.rows
        if self.hyperparameters["row_order"] == "nearest_first":
            distance = torch.where(inputs.mask, rows[..., DISTANCE_COLUMN], torch.inf)
            order = distance.argsort(dim=1, stable=True)
            rows = rows.gather(1, order[..., None].expand(-1, -1, rows.shape[2]))
        return self.project(lstm_summary(self.lstm, rows, inputs.mask))

    def to_box(self, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``u = (a_x/‖a‖, a_y/‖a‖, 2 ‖a‖/A_MAX − 1)`` and the log-Jacobian onto the 2-D action.

        ``log 2`` (from ``2 e_z − 1``) plus ``−log A_MAX − log max(‖a‖, MIN_ACTION_NORM)``
        (:func:`swarmguard.features.log_jacobian_3d`). The zero action encodes to (0, 0, −1).
        With ``action_encoding="2d"``: ``u = a / 1.3 m``, log-Jacobian ``−2 log 1.3``.
        """
        if self.hyperparameters["action_encoding"] == "2d":
            return to_planar_box(actions, _PLANAR_BOUND)
        norm = torch.hypot(actions[..., 0], actions[..., 1])
        direction = actions / torch.where(norm > 0, norm, 1.0)[..., None]
        points = torch.cat([direction, (2.0 * norm / A_MAX - 1.0)[..., None]], dim=-1)
        log_jacobian = math.log(2.0 / A_MAX) - torch.log(norm.clamp(min=MIN_ACTION_NORM))
        return points, log_jacobian

    def from_box(self, points: torch.Tensor) -> torch.Tensor:
        """Decode ``u`` as :func:`swarmguard.features.decode_actions_3d` decodes ``e`` (2-D:
        ``a = 1.3 m · u``)."""
        if self.hyperparameters["action_encoding"] == "2d":
            return from_planar_box(points, _PLANAR_BOUND)
        norm = torch.hypot(points[..., 0], points[..., 1])
        direction = points[..., :2] / torch.where(norm > 0, norm, 1.0)[..., None]
        length = A_MAX * ((points[..., 2:3] + 1.0) / 2.0).clamp(min=0.0)
        return direction * length

    def log_score(
        self, inputs: ModelInput, actions: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The 3-D density of the encoded actions (:meth:`log_prob_encoded`), as the paper
        thresholds it, floored as :meth:`log_prob` floors.

        The 2-D density adds ``−log ‖a‖`` (the encoding's Jacobian), which makes every tiny
        action very probable whatever the context: a robot that has stopped where a normal
        robot would not stop looks more normal, not less.

        Example:
            >>> from swarmguard.features import PAPER_ENCODER
            >>> from swarmguard.models import build_model
            >>> _ = torch.manual_seed(0)
            >>> model = build_model("paper", lstm_hidden=2, embedding=3, bins=4, hidden=[4])
            >>> inputs = ModelInput.from_context(PAPER_ENCODER.encode(
            ...     [[[1.0, 1.0], [3.0, 1.0]]], [[True, True]], [[[0, 0], [4, 0], [4, 4]]], [3]))
            >>> actions = torch.tensor([[0.001, 0.0], [0.5, 0.5]])
            >>> with torch.no_grad():
            ...     gap = model.log_prob(inputs, actions)[0] - model.log_score(inputs, actions)[0]
            >>> [round(value, 3) for value in gap.tolist()]  # log(2 / (A_MAX ‖a‖)) − log 2
            [6.379, -0.182]
        """
        if self.hyperparameters["action_encoding"] == "2d":
            return self.log_prob(inputs, actions)  # the flow's own space is the action's
        log_box_density, _, outside = self.box_log_density(inputs, actions)
        return floored(log_box_density + math.log(2.0), outside)  # p_e = 2 p_u (e_z ↦ u_z)

    def log_prob_encoded(self, inputs: ModelInput, encoded: torch.Tensor) -> torch.Tensor:
        """Log density of 3-D encoded actions (the space of the paper's published numbers).

        Args:
            inputs: B paper contexts.
            encoded: (B, 3) float, ``(e_x, e_y, e_z)`` as :func:`~swarmguard.features.
                encode_actions_3d` gives, or any point of the box ``[−1, 1]² × [0, 1]``.

        Returns:
            (B,) float32: log density per unit volume of ``e``; −∞ outside the box.

        Raises:
            InputError: inputs of another context kind, ``encoded`` of a wrong shape, or a
                model of the 2-D encoding.
        """
        if self.hyperparameters["action_encoding"] == "2d":
            raise InputError("log_prob_encoded: this model's flow models the 2-D action")
        self.check_inputs(inputs)
        if encoded.shape != (len(inputs), 3) or not encoded.is_floating_point():
            raise InputError(
                f"encoded: expected ({len(inputs)}, 3) floats, got {tuple(encoded.shape)}"
            )
        points = torch.cat([encoded[:, :2], 2.0 * encoded[:, 2:] - 1.0], dim=-1)
        points = points.to(inputs.rows.dtype)
        z, ladj = self.flow(self.embed(inputs)).transform.call_and_ladj(points)
        inside = (z.abs() <= 1.0).all(dim=-1) & (points.abs() <= 1.0).all(dim=-1)
        # p_e = 2 p_u (from e_z = (u_z + 1) / 2) and p_u = exp(ladj) / 2³ (the uniform base)
        return torch.where(inside, ladj - 2.0 * math.log(2.0), -math.inf)
