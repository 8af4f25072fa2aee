"""A learned density of the one-step residual: what is left of a step once physics predicted it.

The flows of this package learn p(action | context) from one snapshot of the swarm, so they must
also guess what a snapshot does not show, such as the wheels' state a robot carries into its
next step. The one-step residual (:func:`swarmguard.identification.one_step_residuals`: the
recorded step minus our HERA simulator's prediction from the broadcasts, the wheels' state
carried on) removes that part exactly. :class:`ResidualModel` learns what is left, the lab's
noise: a mixture of axis-aligned Gaussians over the residual in the frame of the predicted step
(along it, across it), its weights, means and scales from an MLP of three features — log of the
predicted step plus 1 cm, log of the nearest neighbour's distance plus 5 cm, and whether it is
the robot's first step (from rest). It works in centimetres and reports densities in m⁻².

Example:
    >>> import numpy as np, torch
    >>> _ = torch.manual_seed(0)
    >>> model = ResidualModel()
    >>> features, target = residual_inputs(
    ...     np.array([[0.3, 0.0]]), np.array([[0.01, 0.0]]), np.array([0.8]), np.array([1]))
    >>> model.log_prob(features, target).shape
    torch.Size([1])
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from swarmguard.atomic import write_atomic
from swarmguard.errors import InputError, ModelFileError

__all__ = [
    "PREDICTION_SETTINGS",
    "RESIDUAL_FILE_FORMAT",
    "ResidualModel",
    "load_residual_model",
    "residual_from_frame",
    "residual_inputs",
    "save_residual_model",
]

#: Centimetres per metre: the model works in centimetres.
CM_PER_M = 100.0

#: Metres: a robot with no neighbour nearer counts as this far from one.
FAR_M = 3.0

#: The ``format`` field of a residual model file's header.
RESIDUAL_FILE_FORMAT = "swarmguard-residual-model"

#: The loop settings a model records of how its residuals' steps were predicted.
PREDICTION_SETTINGS = (
    "communication_interval",
    "control_interval",
    "control_intervals_per_step",
    "max_speed_per_axis",
    "dynamics",
)

#: The features the model reads, in order.
FEATURES = ("log_predicted_step", "log_nearest_neighbour", "first_step")


def _frame(predicted: NDArray[np.float64]) -> NDArray[np.float64]:
    """(K, 2) unit vectors along each predicted step (the x axis below a micrometre)."""
    length = np.hypot(predicted[:, 0], predicted[:, 1])
    framed = length > 1e-6
    return np.where(framed[:, None], predicted / np.where(framed, length, 1.0)[:, None], [1, 0])


def residual_inputs(
    predicted_action: NDArray[np.float64],
    residual: NDArray[np.float64],
    nearest_neighbour_m: NDArray[np.float64],
    step: NDArray[np.integer],
) -> tuple[torch.Tensor, torch.Tensor]:
    """The model's features and target for K robot-steps.

    Args:
        predicted_action: (K, 2) float64, metres: the step physics predicted.
        residual: (K, 2) float64, metres: the recorded step minus the predicted one.
        nearest_neighbour_m: (K,) float64, metres, to the nearest other robot (inf: none).
        step: (K,) int, the step of each action (0 = the first, from rest).

    Returns:
        (K, 3) float32 features (:data:`FEATURES`) and (K, 2) float32, the residual in
        centimetres along the predicted step and across it (to its left); a step predicted
        shorter than a micrometre is framed by the x axis.

    Raises:
        InputError: arrays of other shapes.
    """
    predicted = np.asarray(predicted_action, dtype=np.float64)
    residual = np.asarray(residual, dtype=np.float64)
    nearest = np.asarray(nearest_neighbour_m, dtype=np.float64)
    steps = np.asarray(step)
    count = predicted.shape[0] if predicted.ndim == 2 else -1
    if predicted.shape != (count, 2) or residual.shape != (count, 2):
        raise InputError(
            f"predicted_action, residual: expected (K, 2) each, got {predicted.shape} and "
            f"{residual.shape}"
        )
    if nearest.shape != (count,) or steps.shape != (count,):
        raise InputError(
            f"nearest_neighbour_m, step: expected ({count},) each, got {nearest.shape} and "
            f"{steps.shape}"
        )
    length = np.hypot(predicted[:, 0], predicted[:, 1])
    along = _frame(predicted)
    frame = np.stack(
        [
            (residual * along).sum(axis=1),
            along[:, 0] * residual[:, 1] - along[:, 1] * residual[:, 0],
        ],
        axis=1,
    )
    nearest = np.minimum(np.nan_to_num(nearest, nan=FAR_M, posinf=FAR_M), FAR_M)
    features = np.stack(
        [np.log(length + 0.01), np.log(nearest + 0.05), (steps == 0).astype(np.float64)], axis=1
    )
    return (
        torch.as_tensor(features, dtype=torch.float32),
        torch.as_tensor(CM_PER_M * frame, dtype=torch.float32),
    )


class ResidualModel(nn.Module):
    """p(residual | features): a mixture of axis-aligned Gaussians in the predicted step's frame.

    Args:
        components: Gaussians in the mixture.
        hidden: units of each of the MLP's two hidden layers.
        prediction: how the residual's step is predicted, the loop settings of the runs the
            model learned from (``communication_interval``, ``control_interval``,
            ``control_intervals_per_step``, ``max_speed_per_axis``, ``dynamics``: a
            :class:`swarmguard.simulation.SimulationConfig`'s names); None: those a dataset
            records, wherever it is scored.

    Raises:
        InputError: a count below 1, or prediction settings that are not a mapping of those
            names.
    """

    name: ClassVar[str] = "residual"

    def __init__(
        self,
        components: int = 8,
        hidden: int = 64,
        prediction: Mapping[str, float | int | str] | None = None,
    ) -> None:
        super().__init__()
        for name, value in (("components", components), ("hidden", hidden)):
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise InputError(f"{name}: expected an integer of at least 1, got {value!r}")
        if prediction is not None:
            unknown = (
                set(prediction) - set(PREDICTION_SETTINGS)
                if isinstance(prediction, Mapping)
                else {"(not a mapping)"}
            )
            if unknown:
                raise InputError(
                    f"prediction: unknown settings {sorted(unknown)}; expected some of "
                    f"{', '.join(PREDICTION_SETTINGS)}"
                )
            prediction = dict(prediction)
        self.hyperparameters = {
            "components": components,
            "hidden": hidden,
            "prediction": prediction,
        }
        self.register_buffer("feature_mean", torch.zeros(len(FEATURES)))
        self.register_buffer("feature_std", torch.ones(len(FEATURES)))
        self.net = nn.Sequential(
            nn.Linear(len(FEATURES), hidden),
            nn.ELU(),
            nn.Linear(hidden, hidden),
            nn.ELU(),
            nn.Linear(hidden, components * 5),
        )

    def standardise(self, features: torch.Tensor) -> None:
        """Take the features' mean and spread (e.g. of the training set) as the MLP's scale."""
        self.feature_mean.copy_(features.mean(dim=0))
        self.feature_std.copy_(features.std(dim=0).clamp(min=1e-6))

    def _mixture(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Each residual's mixture: log weights (K, C), centres (K, C, 2) and log scales
        (K, C, 2), in centimetres."""
        out = self.net((features - self.feature_mean) / self.feature_std)
        out = out.view(-1, self.hyperparameters["components"], 5)
        return torch.log_softmax(out[..., 0], dim=-1), out[..., 1:3], out[..., 3:5].clamp(-5, 5)

    def sample(
        self, features: torch.Tensor, n: int, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """(n, K, 2) float32 residuals drawn from the model, in centimetres in the predicted
        step's frame (:func:`residual_from_frame` puts them in the plane)."""
        log_weights, centre, log_scale = self._mixture(features)
        picked = torch.multinomial(
            log_weights.exp(), n, replacement=True, generator=generator
        ).T  # (n, K)
        rows = torch.arange(len(features))
        noise = torch.randn((n, len(features), 2), generator=generator)
        return centre[rows, picked] + log_scale[rows, picked].exp() * noise

    def log_prob(self, features: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """(K,) float32: log density of each residual in m⁻² (features and target as
        :func:`residual_inputs` gives them)."""
        log_weights, centre, log_scale = self._mixture(features)
        z = (target[:, None, :] - centre) / log_scale.exp()
        per_component = -0.5 * (z**2).sum(-1) - log_scale.sum(-1) - math.log(2 * math.pi)
        return torch.logsumexp(log_weights + per_component, dim=-1) + 2 * math.log(CM_PER_M)


def residual_from_frame(
    predicted_action: NDArray[np.float64], framed: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Residuals in metres from their frame (the inverse of :func:`residual_inputs`' target).

    Args:
        predicted_action: (K, 2) float64, metres. framed: (..., K, 2) float64, centimetres
            along the predicted step and across it.

    Returns:
        (..., K, 2) float64, metres, in the plane.

    Example:
        >>> predicted = np.array([[0.0, 0.5]])
        >>> _, target = residual_inputs(predicted, np.array([[0.01, 0.02]]), np.ones(1), [1])
        >>> residual_from_frame(predicted, target.double().numpy()).round(6).tolist()
        [[0.01, 0.02]]
    """
    along = _frame(np.asarray(predicted_action, dtype=np.float64))
    left = np.stack([-along[:, 1], along[:, 0]], axis=1)
    values = np.asarray(framed, dtype=np.float64) / CM_PER_M
    return values[..., :1] * along + values[..., 1:] * left


def save_residual_model(
    path: str | os.PathLike[str], model: ResidualModel, metadata: dict[str, Any]
) -> Path:
    """Write a residual model to one file, atomically: a JSON header and tensors-only weights.

    Raises:
        InputError: ``metadata`` is not JSON-able.
    """
    try:
        header = json.dumps(
            {
                "format": RESIDUAL_FILE_FORMAT,
                "hyperparameters": model.hyperparameters,
                "metadata": metadata,
            },
            allow_nan=False,
        )
    except (TypeError, ValueError) as error:
        raise InputError(f"metadata: expected JSON-able values: {error}") from None
    payload = {"header": header, "weights": model.state_dict()}
    return write_atomic(path, lambda handle: torch.save(payload, handle))


def load_residual_model(path: str | os.PathLike[str]) -> tuple[ResidualModel, dict[str, Any]]:
    """Read a file of :func:`save_residual_model` (eval mode), executing nothing from it.

    Raises:
        ModelFileError: a missing, corrupt or unsafe file, or one of another format.
    """
    path = Path(path)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
        header = json.loads(payload["header"])
    except Exception as error:  # torch raises many kinds for a missing, bad or unsafe file
        raise ModelFileError(f"{path}: not a readable residual model file: {error}") from None
    if not isinstance(header, dict) or header.get("format") != RESIDUAL_FILE_FORMAT:
        raise ModelFileError(f"{path}: not a residual model file (format {RESIDUAL_FILE_FORMAT})")
    try:
        model = ResidualModel(**header["hyperparameters"])
        model.load_state_dict(payload["weights"])
    except (InputError, TypeError, RuntimeError, KeyError) as error:
        raise ModelFileError(f"{path}: the residual model's weights do not fit: {error}") from None
    return model.eval(), dict(header.get("metadata", {}))
