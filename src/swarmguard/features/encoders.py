"""Context encoders as objects: what a model reads, and the one type of batch they produce.

A model holds its :class:`ContextEncoder` (``model.encoder``); whoever builds samples for it
(training, scoring) asks the encoder, never a name. Every encoder returns a
:class:`ContextBatch`: one set of rows (the paper's and the Lloyd encoding) or two (the
baseline's robots and vertices), so callers never tell encodings apart.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike

from swarmguard.errors import InputError
from swarmguard.features.context import (
    ContextSet,
    baseline_context,
    concatenate_contexts,
    lloyd_context,
    paper_context,
)

__all__ = [
    "BASELINE_ENCODER",
    "ENCODERS",
    "LLOYD_ENCODER",
    "PAPER_ENCODER",
    "ContextBatch",
    "ContextEncoder",
    "encoder_named",
]


@dataclass(frozen=True, eq=False)
class ContextBatch:
    """B contexts of one encoding, as one or more sets of rows (each a :class:`ContextSet`).

    Attributes:
        sets: the sets, each of B samples; ``sets[0]`` holds the rows a model embeds first (the
            robots for the baseline, everything for the others).

    Raises:
        InputError: no set, or sets of different sample counts.
    """

    sets: tuple[ContextSet, ...]

    def __post_init__(self) -> None:
        if not self.sets or len({len(part) for part in self.sets}) != 1:
            raise InputError("ContextBatch.sets: expected one or more sets of one sample count")

    def __len__(self) -> int:
        """Number of samples B."""
        return len(self.sets[0])

    @staticmethod
    def concatenate(batches: Sequence[ContextBatch]) -> ContextBatch:
        """The samples of several batches of one encoding, each set padded to its longest K.

        Raises:
            InputError: no batch, or batches of different numbers of sets.
        """
        if not batches or len({len(batch.sets) for batch in batches}) != 1:
            raise InputError("batches: expected one or more batches of one encoding")
        return ContextBatch(
            tuple(
                concatenate_contexts([batch.sets[index] for batch in batches])
                for index in range(len(batches[0].sets))
            )
        )


@dataclass(frozen=True)
class ContextEncoder:
    """One context encoding of a scene for every chosen robot.

    Attributes:
        name: what files and messages call it (``"paper"``, ``"lloyd"``, ``"baseline"``).
        row_features: F of each set's rows, e.g. ``(5,)`` for the paper's.
        neighbours: how many nearest other robots a context holds (None: all of them).
        reads_cells: whether the context holds anything of the robots' cells (then it reads
            the swarm's power weights, see :meth:`encode`).
    """

    name: str
    row_features: tuple[int, ...]
    _encode: Callable[..., ContextSet | tuple[ContextSet, ...]] = field(repr=False, compare=False)
    neighbours: int | None = None
    reads_cells: bool = False

    @property
    def label(self) -> str:
        """The name, and how many neighbours where not all: ``"lloyd, 19 nearest robots"``."""
        return (
            self.name
            if self.neighbours is None
            else f"{self.name}, {self.neighbours} nearest robots"
        )

    def reading(self, neighbours: int | None) -> ContextEncoder:
        """This encoding with contexts of only the ``neighbours`` nearest other robots.

        Example:
            >>> LLOYD_ENCODER.reading(19).neighbours, LLOYD_ENCODER.reading(19) == LLOYD_ENCODER
            (19, False)
        """
        return replace(self, neighbours=neighbours)

    def encode(
        self,
        positions: ArrayLike,
        present: ArrayLike,
        polygon_vertices: ArrayLike,
        polygon_counts: ArrayLike,
        *,
        rng: np.random.Generator | None = None,
        include: ArrayLike | None = None,
        weights: ArrayLike | None = None,
    ) -> ContextBatch:
        """Encode S scenes: positions (S, N, 2) metres, present (S, N) bool, polygons (S, V, 2)
        metres with their vertex counts (S,); ``include`` (S, N) bool picks the robots that get
        a context (default: every present one), ``rng`` shuffles each context's rows;
        ``weights`` (S, N) square metres are the power weights of the swarm's cells where it
        cedes ground to trust (None: Voronoi cells; an encoding that reads no cells ignores
        them).

        Example:
            >>> batch = PAPER_ENCODER.encode([[[1.0, 1.0], [3.0, 1.0]]], [[True, True]],
            ...                              [[[0, 0], [4, 0], [4, 4], [0, 4]]], [4])
            >>> len(batch), len(batch.sets), batch.sets[0].rows.shape[2]
            (2, 1, 5)
        """
        encoded = self._encode(
            positions,
            present,
            polygon_vertices,
            polygon_counts,
            rng=rng,
            include=include,
            neighbours=self.neighbours,
            **({"weights": weights} if self.reads_cells and weights is not None else {}),
        )
        return ContextBatch(encoded if isinstance(encoded, tuple) else (encoded,))


#: The paper's context: one row per other robot, vertex and closest edge point (F = 5).
PAPER_ENCODER = ContextEncoder("paper", (5,), paper_context)
#: Ours: the paper's rows and the robot's Lloyd target (F = 7).
LLOYD_ENCODER = ContextEncoder("lloyd", (7,), lloyd_context, reads_cells=True)
#: The earlier paper's two sets, robots and vertices (F = 2 each).
BASELINE_ENCODER = ContextEncoder("baseline", (2, 2), baseline_context)

#: Every encoder by name.
ENCODERS: dict[str, ContextEncoder] = {
    encoder.name: encoder for encoder in (PAPER_ENCODER, LLOYD_ENCODER, BASELINE_ENCODER)
}


def encoder_named(name: str) -> ContextEncoder:
    """The encoder called ``name``.

    Raises:
        InputError: an unknown name.

    Example:
        >>> encoder_named("lloyd").row_features
        (7,)
    """
    if name not in ENCODERS:
        raise InputError(f"context: expected one of {', '.join(ENCODERS)}, got {name!r}")
    return ENCODERS[name]
