"""The common interface of the motion models: inputs, log-density with its floor, save/load.

Every model is an ``nn.Module`` that embeds a robot's context (:class:`ModelInput`) into a vector
``c`` and holds a zuko flow whose ``flow(c)`` is a distribution on a box ``[−1, 1]^D``. A model
maps the 2-D action (metres) into that box (:meth:`MotionModel.to_box`, with its log-Jacobian),
so :meth:`MotionModel.log_prob` is always the log density of the **2-D action in m⁻²**: the
models' log-likelihoods are comparable (SPEC §6). Higher log-likelihood = more normal.

The flows' base is uniform on the box and their splines map the box onto itself (identity
outside), so an action outside the box (a spoofing jump) has density 0. Instead of −∞ such an
action gets :data:`LOG_DENSITY_FLOOR` and an out-of-support flag, with finite gradients.
"""

from __future__ import annotations

import inspect
import json
import math
import os
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import ClassVar

import torch
import zuko
from torch import nn

from swarmguard import __version__
from swarmguard.atomic import write_atomic
from swarmguard.errors import ConfigurationError, InputError, ModelFileError
from swarmguard.features import ContextBatch, ContextEncoder

__all__ = [
    "FILE_FORMAT",
    "LOG_DENSITY_FLOOR",
    "ModelInput",
    "MotionModel",
    "build_model",
    "count_weights",
    "load_model",
    "model_class",
    "save_model",
]

#: log m⁻²: the log density reported for an action outside a model's support (instead of −∞).
LOG_DENSITY_FLOOR = -50.0

#: The ``format`` field of a model file's header.
FILE_FORMAT = "swarmguard-model"

#: Version of the model file layout that :func:`save_model` writes: one file holding the JSON
#: header and the weights. :func:`load_model` also reads version 1 (weights, and the header in
#: a ``<path>.json`` sidecar beside them).
FILE_VERSION = 2

#: The file versions :func:`load_model` reads.
_READABLE_VERSIONS = (1, 2)

JSON = None | bool | int | float | str | list["JSON"] | dict[str, "JSON"]


@dataclass(frozen=True, eq=False)
class ModelInput:
    """A batch of contexts as torch tensors (see :class:`swarmguard.features.ContextBatch`).

    Attributes:
        rows: (B, K, F) float32; a sample's real rows come first, padding rows after them.
        mask: (B, K) bool, True for real rows.
        kinds: (B, K) int64, the ``KIND_*`` code of each row (0 for padding).
        extra: ``()``, or the baseline context's second set (vertices) as
            ``(rows (B, K_v, F_v) float32, mask (B, K_v) bool)``.

    Raises:
        InputError: shapes or dtypes that do not match, or padding before a real row.

    Example:
        >>> from swarmguard.features import PAPER_ENCODER
        >>> context = PAPER_ENCODER.encode([[[1.0, 1.0], [3.0, 1.0]]], [[True, True]],
        ...                                 [[[0, 0], [4, 0], [4, 4], [0, 4]]], [4])
        >>> inputs = ModelInput.from_context(context)
        >>> inputs.rows.shape, inputs.kinds.dtype, len(inputs[1:])
        (torch.Size([2, 9, 5]), torch.int64, 1)
    """

    rows: torch.Tensor
    mask: torch.Tensor
    kinds: torch.Tensor
    extra: tuple[torch.Tensor, ...] = ()

    def __post_init__(self) -> None:
        _check_set("rows", self.rows, self.mask)
        if self.kinds.shape != self.mask.shape or self.kinds.dtype != torch.int64:
            raise InputError(
                f"ModelInput.kinds: expected {tuple(self.mask.shape)} int64, got "
                f"{tuple(self.kinds.shape)} {self.kinds.dtype}"
            )
        if self.extra:
            if len(self.extra) != 2:
                raise InputError(f"ModelInput.extra: expected (rows, mask), got {len(self.extra)}")
            _check_set("extra rows", *self.extra)
            if self.extra[0].shape[0] != self.rows.shape[0]:
                raise InputError(
                    f"ModelInput.extra: {self.extra[0].shape[0]} samples, rows have "
                    f"{self.rows.shape[0]}"
                )

    @classmethod
    def from_context(cls, context: ContextBatch) -> ModelInput:
        """Tensors of a batch of contexts: its first set as the rows, a second set (the
        baseline's vertices) as ``extra``.

        Returns:
            The batch on the CPU.
        """
        first, *others = context.sets
        extra = tuple(
            tensor
            for part in others
            for tensor in (_tensor(part.rows, torch.float32), _tensor(part.mask, torch.bool))
        )
        return cls(
            _tensor(first.rows, torch.float32),
            _tensor(first.mask, torch.bool),
            _tensor(first.kinds, torch.int64),
            extra,
        )

    def __len__(self) -> int:
        """Number of samples B."""
        return int(self.rows.shape[0])

    def __getitem__(self, index: int | slice | torch.Tensor) -> ModelInput:
        """The samples at ``index`` (a slice, an index tensor or a bool mask) as a batch,
        without the padding columns that none of them needs."""
        if isinstance(index, int):
            index = slice(index, index + 1 if index != -1 else None)
        mask = self.mask[index]
        width = int(mask.sum(dim=1).max()) if len(mask) else 0
        extra: tuple[torch.Tensor, ...] = ()
        if self.extra:
            extra_mask = self.extra[1][index]
            extra_width = int(extra_mask.sum(dim=1).max()) if len(extra_mask) else 0
            extra = (self.extra[0][index][:, :extra_width], extra_mask[:, :extra_width])
        return ModelInput(
            self.rows[index][:, :width], mask[:, :width], self.kinds[index][:, :width], extra
        )

    @classmethod
    def concatenate(cls, batches: Sequence[ModelInput]) -> ModelInput:
        """One batch of the samples of ``batches``, in order, each set padded to the widest.

        Raises:
            InputError: no batch, or batches of different sets or row features.

        Example:
            >>> one = ModelInput(torch.zeros(2, 1, 3), torch.ones(2, 1, dtype=torch.bool),
            ...                  torch.ones(2, 1, dtype=torch.int64))
            >>> two = ModelInput(torch.zeros(1, 4, 3), torch.ones(1, 4, dtype=torch.bool),
            ...                  torch.ones(1, 4, dtype=torch.int64))
            >>> both = ModelInput.concatenate([one, two])
            >>> tuple(both.rows.shape), both.mask.sum().item()
            ((3, 4, 3), 6)
        """
        if not batches:
            raise InputError("batches: expected at least one ModelInput")
        layouts = {(b.rows.shape[2], tuple(t.shape[2:] for t in b.extra[::2])) for b in batches}
        if len(layouts) > 1:
            raise InputError(
                f"batches: expected the same row features and sets, got {sorted(layouts)}"
            )
        width = max(b.rows.shape[1] for b in batches)
        extra: tuple[torch.Tensor, ...] = ()
        if batches[0].extra:
            extra_width = max(b.extra[0].shape[1] for b in batches)
            extra = (
                torch.cat([_pad_rows(b.extra[0], extra_width) for b in batches]),
                torch.cat([_pad_rows(b.extra[1], extra_width) for b in batches]),
            )
        return cls(
            torch.cat([_pad_rows(b.rows, width) for b in batches]),
            torch.cat([_pad_rows(b.mask, width) for b in batches]),
            torch.cat([_pad_rows(b.kinds, width) for b in batches]),
            extra,
        )

    def lengths(self) -> torch.Tensor:
        """(B,) int64: each sample's number of real rows (of both sets, combined into one key
        for a model with two), the key that :func:`swarmguard.training.train` buckets by."""
        lengths = self.mask.sum(dim=1)
        if self.extra:
            lengths = lengths * (self.extra[1].shape[1] + 1) + self.extra[1].sum(dim=1)
        return lengths

    def to(self, device: torch.device | str) -> ModelInput:
        """The same batch on ``device``."""
        return ModelInput(
            self.rows.to(device),
            self.mask.to(device),
            self.kinds.to(device),
            tuple(t.to(device) for t in self.extra),
        )


def _pad_rows(tensor: torch.Tensor, width: int) -> torch.Tensor:
    """``tensor`` (B, K, ...) padded with zeros (False for a mask) to (B, width, ...)."""
    padding = torch.zeros(
        (tensor.shape[0], width - tensor.shape[1], *tensor.shape[2:]), dtype=tensor.dtype
    )
    return torch.cat([tensor, padding], dim=1)


def _tensor(array: object, dtype: torch.dtype) -> torch.Tensor:
    return torch.as_tensor(array).to(dtype)


def _check_set(name: str, rows: torch.Tensor, mask: torch.Tensor) -> None:
    if rows.ndim != 3 or rows.dtype != torch.float32:
        raise InputError(
            f"ModelInput.{name}: expected (B, K, F) float32, got {rows.dtype} {tuple(rows.shape)}"
        )
    if mask.shape != rows.shape[:2] or mask.dtype != torch.bool:
        raise InputError(
            f"ModelInput.{name}: expected mask {tuple(rows.shape[:2])} bool, got "
            f"{tuple(mask.shape)} {mask.dtype}"
        )
    prefix = torch.arange(mask.shape[1], device=mask.device) < mask.sum(dim=1, keepdim=True)
    if not torch.equal(prefix, mask):
        raise InputError(f"ModelInput.{name}: each sample's real rows must come before padding")


def spline_shapes(bins: int) -> list[tuple[int]]:
    """Parameter shapes of zuko's rational-quadratic spline with ``bins`` bins."""
    return [(bins,), (bins,), (bins - 1,)]


#: zuko's monotonic rational-quadratic spline on [−1, 1] (identity outside: linear tails).
box_spline = partial(zuko.transforms.MonotonicRQSTransform, bound=1.0)


def box_flow(transforms: Sequence[zuko.flows.LazyTransform], features: int) -> zuko.flows.Flow:
    """A zuko flow of ``transforms`` on a uniform base on ``[−1, 1]^features``."""
    base = zuko.flows.UnconditionalDistribution(
        zuko.distributions.BoxUniform,
        lower=-torch.ones(features),
        upper=torch.ones(features),
        buffer=True,
    )
    return zuko.flows.Flow(list(transforms), base)


def check_int(name: str, value: object, minimum: int = 1) -> int:
    """``value`` if it is an int >= ``minimum``, else a :class:`ConfigurationError`."""
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ConfigurationError(f"{name}: expected an integer >= {minimum}, got {value!r}")
    return value


def check_ints(name: str, value: object) -> list[int]:
    """``value`` as a list if it is a non-empty sequence of ints >= 1."""
    if isinstance(value, str | bytes) or not isinstance(value, Sequence) or not value:
        raise ConfigurationError(f"{name}: expected a non-empty list of integers, got {value!r}")
    return [check_int(f"{name}[{i}]", v) for i, v in enumerate(value)]


class MotionModel(nn.Module, ABC):
    """A conditional density of a robot's 2-D action given its context.

    Subclasses set :attr:`name` and :attr:`encoder`, build
    ``self.flow`` (a zuko flow on ``[−1, 1]^D``) and implement :meth:`embed`, :meth:`to_box` and
    :meth:`from_box`; the base class does validation, the floor and sampling.

    Attributes:
        name: the name :func:`build_model` knows the model by.
        encoder: the context encoding it reads (:class:`swarmguard.features.ContextEncoder`);
            samples for it are built with it. The class holds the default; a model may read
            fewer neighbours (``model.encoder.neighbours``).
        hyperparameters: what the model was built with (defaults filled in), JSON-able.
    """

    name: ClassVar[str]
    encoder: ContextEncoder
    #: Hyper-parameters added after files of this model were first written, with the value
    #: such a file was built with (a saved file names every hyper-parameter it knew of).
    added_hyperparameters: ClassVar[dict[str, JSON]] = {}
    flow: zuko.flows.Flow
    registry: ClassVar[dict[str, type[MotionModel]]] = {}

    def __init_subclass__(cls, **kwargs: object) -> None:
        super().__init_subclass__(**kwargs)
        if "name" in cls.__dict__:
            MotionModel.registry[cls.name] = cls

    def __init__(self, hyperparameters: Mapping[str, JSON]) -> None:
        super().__init__()
        self.hyperparameters = json.loads(json.dumps(dict(hyperparameters)))

    @abstractmethod
    def embed(self, inputs: ModelInput) -> torch.Tensor:
        """The context embedding ``c``: (B, E) float32."""

    @abstractmethod
    def to_box(self, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Actions (B, 2) metres → flow space (B, D) and ``log |det ∂u/∂a|`` (B,), log m⁻²."""

    @abstractmethod
    def from_box(self, points: torch.Tensor) -> torch.Tensor:
        """Points (..., D) of the flow space → actions (..., 2), metres."""

    def check_inputs(self, inputs: ModelInput, actions: torch.Tensor | None = None) -> None:
        """Raise :class:`InputError` unless ``inputs`` (and ``actions``) suit this model."""
        if not isinstance(inputs, ModelInput):
            raise InputError(f"inputs: expected a ModelInput, got {type(inputs).__name__}")
        widths = (inputs.rows.shape[2], *(inputs.extra[0].shape[2:] if inputs.extra else ()))
        wanted = self.encoder.row_features
        if widths != wanted:
            raise InputError(
                f"inputs: model {self.name!r} reads the {self.encoder.name!r} context (row "
                f"widths {wanted}), got row widths {widths}"
            )
        if actions is None:
            return
        if actions.shape != (len(inputs), 2) or not actions.is_floating_point():
            raise InputError(
                f"actions: expected ({len(inputs)}, 2) floats in metres, got "
                f"{tuple(actions.shape)} {actions.dtype}"
            )
        if not torch.isfinite(actions).all():
            raise InputError("actions: contains NaN or inf; give finite actions in metres")

    def log_prob(
        self, inputs: ModelInput, actions: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Log density of each action given its context, in log m⁻².

        Args:
            inputs: B contexts of the model's :attr:`encoder`.
            actions: (B, 2) float, metres: the raw 2-D actions.

        Returns:
            log_density: (B,) float32, log m⁻² (higher = more normal); an action outside the
            support, or one the model gives −∞/NaN, gets :data:`LOG_DENSITY_FLOOR`.
            out_of_support: (B,) bool, True where the floor was used.

        Raises:
            InputError: inputs of another context kind, actions of a wrong shape, NaN or inf.
        """
        log_box_density, log_jacobian, outside = self.box_log_density(inputs, actions)
        return floored(log_box_density + log_jacobian, outside)

    def box_log_density(
        self, inputs: ModelInput, actions: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The flow's log density of each action's box point ``u`` (:meth:`to_box`), before
        any floor: what :meth:`log_prob` and :meth:`log_score` are made of.

        Returns:
            log_box_density: (B,) float32, log density per unit volume of ``u``.
            log_jacobian: (B,) float32, ``log |det ∂u/∂a|``, log m⁻².
            outside: (B,) bool, ``u`` or its base point outside the box.

        Raises:
            InputError: as :meth:`log_prob`.
        """
        self.check_inputs(inputs, actions)
        if len(inputs) == 0:
            empty = actions.new_zeros(0)
            return empty, empty, torch.zeros(0, dtype=torch.bool, device=actions.device)
        points, log_jacobian, _, ladj, outside = self._to_base(inputs, actions)
        return ladj - points.shape[-1] * math.log(2.0), log_jacobian, outside

    def _to_base(
        self, inputs: ModelInput, actions: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Each action's box point u (B, D) with ``log |det ∂u/∂a|`` (B,), its base point z
        (B, D) with the flow's ``log |det ∂z/∂u|`` (B,), and whether u or z lies outside the
        box (B,) bool."""
        points, log_jacobian = self.to_box(actions.to(inputs.rows.dtype))
        z, ladj = self.flow(self.embed(inputs)).transform.call_and_ladj(points)
        outside = (z.abs() > 1.0).any(dim=-1) | (points.abs() > 1.0).any(dim=-1)
        return points, log_jacobian, z, ladj, outside

    def log_score(
        self, inputs: ModelInput, actions: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The log-likelihood detection thresholds: the density of each action in the space
        the model's flow lives in. This is :meth:`log_prob` (log m⁻²) unless a model encodes
        actions in another space (the paper model: the 3-D encoding, as the paper scores).
        Arguments, returns and errors as :meth:`log_prob`.
        """
        return self.log_prob(inputs, actions)

    @torch.no_grad()
    def latent_p_value(self, inputs: ModelInput, actions: torch.Tensor) -> torch.Tensor:
        """An exact p-value of each action under the model, read in its flow's base space.

        The flow maps an action to a base point z, uniform on the box ``[−1, 1]^D`` for actions
        the model expects; so r = max |zᵢ| has P(R >= r) = 1 − r^D, and that is the p-value,
        with no sampling: uniform on (0, 1) for normal actions if the model is right, small for
        actions in its tails, 0 outside its support. A histogram of them on normal robots says
        where the model is off (``python -m benchmarks.step_calibration``).

        Args, errors: as :meth:`log_prob`.

        Returns:
            (B,) float64 in [0, 1].
        """
        self.check_inputs(inputs, actions)
        if len(inputs) == 0:
            return actions.new_zeros(0, dtype=torch.float64)
        points, _, z, _, outside = self._to_base(inputs, actions)
        radius = z.abs().amax(dim=-1).double().clamp(max=1.0)
        return torch.where(outside, 0.0, 1.0 - radius ** points.shape[-1])

    def forward(
        self, inputs: ModelInput, actions: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Same as :meth:`log_prob`."""
        return self.log_prob(inputs, actions)

    @torch.no_grad()
    def sample(
        self, inputs: ModelInput, n: int, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """Draw ``n`` actions for each context.

        Args:
            inputs: B contexts of the model's :attr:`encoder`.
            n: samples per context (>= 1).
            generator: the source of randomness (on the model's device); None: torch's global.

        Returns:
            (n, B, 2) float32, metres, within the model's support.
        """
        self.check_inputs(inputs)
        check_int("n", n)
        if len(inputs) == 0:
            return inputs.rows.new_zeros(n, 0, 2)
        c = self.embed(inputs)
        features = self.flow.base.lower.shape[-1]
        u = torch.rand((n, len(inputs), features), generator=generator, device=c.device)
        z = torch.clamp(2.0 * u - 1.0, -1.0, 1.0)
        return self.from_box(self.flow(c).transform.inv(z))


def floored(log_density: torch.Tensor, outside: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """:data:`LOG_DENSITY_FLOOR` where an action lies outside the support or its density is
    −∞/NaN; returns the densities and where the floor was used.

    Example:
        >>> floored(torch.tensor([1.0, 2.0, math.nan]), torch.tensor([False, True, False]))
        (tensor([  1., -50., -50.]), tensor([False,  True,  True]))
    """
    outside = outside | ~torch.isfinite(log_density)
    return torch.where(outside, LOG_DENSITY_FLOOR, log_density), outside


def model_class(name: str) -> type[MotionModel]:
    """The model class :func:`build_model` knows by ``name``.

    Raises:
        ConfigurationError: an unknown name.

    Example:
        >>> model_class("lloyd").encoder.name
        'lloyd'
    """
    if name not in MotionModel.registry:
        known = ", ".join(sorted(MotionModel.registry))
        raise ConfigurationError(f"model: expected one of {known}, got {name!r}")
    return MotionModel.registry[name]


def build_model(name: str, **hyperparameters: JSON) -> MotionModel:
    """A new, untrained model by name.

    Args:
        name: ``"paper"``, ``"baseline"`` or ``"set"``.
        hyperparameters: the model's keyword arguments; omitted ones take their defaults.

    Returns:
        The model (float32, CPU).

    Raises:
        ConfigurationError: an unknown name or hyper-parameter, or a bad value.

    Example:
        >>> build_model("set", bins=8).hyperparameters["bins"]
        8
    """
    cls = model_class(name)
    allowed = set(inspect.signature(cls.__init__).parameters) - {"self"}
    unknown = sorted(set(hyperparameters) - allowed)
    if unknown:
        raise ConfigurationError(
            f"model {name!r}: unknown hyper-parameters {unknown}; expected some of "
            f"{sorted(allowed)}"
        )
    return cls(**hyperparameters)


def build_saved_model(name: str, hyperparameters: Mapping[str, JSON]) -> MotionModel:
    """The model a saved file describes: as :func:`build_model`, but a hyper-parameter the file
    does not name (it predates it) takes the value files were built with then, not today's
    default.

    Example:
        >>> build_saved_model("paper", {}).hyperparameters["activation"]
        'relu'
    """
    cls = MotionModel.registry.get(name)
    added = cls.added_hyperparameters if cls is not None else {}
    return build_model(name, **{**added, **dict(hyperparameters)})


def count_weights(model: nn.Module) -> int:
    """Number of trainable weights of ``model``.

    Example:
        >>> count_weights(torch.nn.Linear(3, 2))
        8
    """
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def _sidecar(path: Path) -> Path:
    """Where a version-1 model file kept its header."""
    return path.with_name(path.name + ".json")


def save_model(
    path: str | os.PathLike[str], model: MotionModel, metadata: Mapping[str, JSON]
) -> Path:
    """Write a model to one file, atomically: a JSON header (format, version, model name,
    hyper-parameters, metadata) and the weights (tensors only), so a crash leaves the old file
    or the new one, never a mismatched pair. A version-1 sidecar beside ``path`` is removed.

    Args:
        path: the model file.
        model: the model. metadata: JSON-able facts to keep with it (data, calibration, ...).

    Returns:
        The file's path.

    Raises:
        InputError: ``metadata`` is not JSON-able or ``model`` is not a :class:`MotionModel`.
    """
    if not isinstance(model, MotionModel):
        raise InputError(f"model: expected a MotionModel, got {type(model).__name__}")
    header = {
        "format": FILE_FORMAT,
        "file_version": FILE_VERSION,
        "model": model.name,
        "hyperparameters": model.hyperparameters,
        "swarmguard_version": __version__,
        "metadata": dict(metadata),
    }
    try:
        text = json.dumps(header, allow_nan=False)
    except (TypeError, ValueError) as error:
        raise InputError(f"metadata: expected JSON-able values: {error}") from None
    path = Path(path)
    weights = {key: value.detach().cpu() for key, value in model.state_dict().items()}
    write_atomic(path, lambda handle: torch.save({"header": text, "weights": weights}, handle))
    _sidecar(path).unlink(missing_ok=True)
    return path


def training_datasets(metadata: Mapping) -> set[str]:
    """The fingerprints of every dataset a model file's model learned from, read from its
    metadata's ``training`` (as :func:`swarmguard.training.train` writes it): its own training
    data's, and, for a model trained on from another (``init_from``), that one's too.

    Example:
        >>> sorted(training_datasets({"training": {"data": "ab", "datasets": ["cd", "ef"]}}))
        ['ab', 'cd', 'ef']
    """
    job = metadata.get("training", {}) if isinstance(metadata, Mapping) else {}
    data = job.get("data")
    return {*([data] if isinstance(data, str) else []), *job.get("datasets", [])}


def load_model(path: str | os.PathLike[str]) -> tuple[MotionModel, dict[str, JSON]]:
    """Read a model written by :func:`save_model`, executing nothing from the file.

    The file is read with ``torch.load(weights_only=True)`` and its header is JSON. Files of
    version 1 (weights, and the header in a ``<path>.json`` sidecar) load as well. Returns the
    model (CPU, eval mode) and the metadata it was saved with.

    Raises:
        ModelFileError: a missing, corrupt or unsafe file, a header of another format or file
            version, an unknown model name or hyper-parameters, or weights that do not fit.
    """
    path = Path(path)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # torch raises many kinds for a missing, bad or unsafe file
        raise ModelFileError(f"{path}: not a readable model file: {error}") from None
    source = path
    if isinstance(payload, dict) and isinstance(payload.get("header"), str):
        header_text, weights = payload["header"], payload.get("weights")
    else:
        source = _sidecar(path)
        try:
            header_text, weights = source.read_text(), payload
        except OSError as error:
            raise ModelFileError(
                f"{path}: holds weights only and its version-1 sidecar is unreadable: {error}"
            ) from None
    try:
        header = json.loads(header_text)
    except ValueError as error:
        raise ModelFileError(f"{source}: the model's header is not JSON: {error}") from None
    if not isinstance(header, dict) or header.get("format") != FILE_FORMAT:
        found = header.get("format") if isinstance(header, dict) else type(header).__name__
        raise ModelFileError(f"{source}: expected format {FILE_FORMAT!r}, got {found!r}")
    if header.get("file_version") not in _READABLE_VERSIONS:
        raise ModelFileError(
            f"{source}: model file version {header.get('file_version')!r} (written by "
            f"swarmguard {header.get('swarmguard_version')!r}); this swarmguard "
            f"{__version__} reads versions {', '.join(map(str, _READABLE_VERSIONS))}: retrain "
            "the model or use that release"
        )
    try:
        model = build_saved_model(str(header.get("model")), header.get("hyperparameters", {}))
    except (ConfigurationError, TypeError) as error:
        raise ModelFileError(f"{source}: {error}") from None
    try:
        model.load_state_dict(weights)
    except Exception as error:  # torch raises many kinds for weights that do not fit
        raise ModelFileError(f"{path}: cannot load the weights: {error}") from None
    return model.eval(), dict(header.get("metadata", {}))
