"""Detector input: context and action encodings, and (context, action) samples of runs.

This package owns what a detector sees (SPEC §5 and §6), as numpy arrays for the caller to turn
into tensors:

- :mod:`~swarmguard.features.context`: a robot's context at one step as a variable-size set of
  rows with a padding mask (:class:`ContextSet`): the paper's encoding (:func:`paper_context`),
  the earlier paper's two sets (:func:`baseline_context`), ours with the robot's Lloyd target
  (:func:`lloyd_context`) and the raw relative positions they are built from
  (:func:`relative_context`);
- :mod:`~swarmguard.features.encoders`: those encodings as objects a model holds
  (:class:`ContextEncoder`: :data:`PAPER_ENCODER`, :data:`LLOYD_ENCODER`,
  :data:`BASELINE_ENCODER`), each giving one type of batch (:class:`ContextBatch`);
- :mod:`~swarmguard.features.actions`: the 3-D action encoding and its inverse, the raw 2-D
  action, and the log-Jacobians that put both models' densities in m⁻²;
- :mod:`~swarmguard.features.samples`: one sample per robot per step from a run's arrays or a
  whole dataset (:class:`Samples`).

It knows the stored data format (:mod:`swarmguard.data`) and the polygon conventions of
:mod:`swarmguard.geometry`, nothing of the simulation.
"""

from __future__ import annotations

from swarmguard.features.actions import (
    A_MAX,
    MIN_ACTION_NORM,
    decode_actions_3d,
    encode_actions_2d,
    encode_actions_3d,
    log_jacobian_2d,
    log_jacobian_3d,
)
from swarmguard.features.context import (
    DISTANCE_COLUMN,
    KIND_EDGE_POINT,
    KIND_PADDING,
    KIND_ROBOT,
    KIND_TARGET,
    KIND_VERTEX,
    MAX_DISTANCE_M,
    MIN_DISTANCE_M,
    ContextSet,
    baseline_context,
    concatenate_contexts,
    distance_scale,
    lloyd_context,
    lloyd_targets,
    nearest_others,
    paper_context,
    relative_context,
)
from swarmguard.features.encoders import (
    BASELINE_ENCODER,
    ENCODERS,
    LLOYD_ENCODER,
    PAPER_ENCODER,
    ContextBatch,
    ContextEncoder,
    encoder_named,
)
from swarmguard.features.samples import (
    HELD_BROADCAST_STEPS,
    SETTLE_STEPS,
    SETTLE_TARGET_SHIFT_M,
    Samples,
    displaced_by_exclusion,
    held_broadcasts,
    samples_from_arrays,
    samples_from_dataset,
)

__all__ = [
    "A_MAX",
    "BASELINE_ENCODER",
    "DISTANCE_COLUMN",
    "ENCODERS",
    "HELD_BROADCAST_STEPS",
    "KIND_EDGE_POINT",
    "KIND_PADDING",
    "KIND_ROBOT",
    "KIND_TARGET",
    "KIND_VERTEX",
    "LLOYD_ENCODER",
    "MAX_DISTANCE_M",
    "MIN_ACTION_NORM",
    "MIN_DISTANCE_M",
    "PAPER_ENCODER",
    "SETTLE_STEPS",
    "SETTLE_TARGET_SHIFT_M",
    "ContextBatch",
    "ContextEncoder",
    "ContextSet",
    "Samples",
    "baseline_context",
    "concatenate_contexts",
    "decode_actions_3d",
    "displaced_by_exclusion",
    "distance_scale",
    "encode_actions_2d",
    "encode_actions_3d",
    "encoder_named",
    "held_broadcasts",
    "lloyd_context",
    "lloyd_targets",
    "log_jacobian_2d",
    "log_jacobian_3d",
    "nearest_others",
    "paper_context",
    "relative_context",
    "samples_from_arrays",
    "samples_from_dataset",
]
