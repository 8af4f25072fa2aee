"""The lab bridge: swarmguard beside a real swarm on its LCM bus.

It owns the lab's messages (:mod:`~swarmguard.bridge.lcmtypes`: the robots' ``vector_t``
broadcasts, our ``flags_t`` decisions and, with the trust defence, ``trust_t`` trust and power
weights; :class:`BroadcastLayout` says where a broadcast holds
the position), the assembly of broadcasts into step boundaries with every fault counted
(:class:`StepAssembler`), the watcher that runs an online detector on them and publishes its
decisions (:class:`Watcher`), the simulated lab that closes the loop over the bus
(:class:`LabSimulation`), and LCM logs recorded and replayed. Only the bus and the logs need the
``lcm`` extra (``pip install -e ".[lcm]"``); everything else runs without it.
"""

from __future__ import annotations

from swarmguard.bridge.area import LabSetup, load_lab_setup
from swarmguard.bridge.messages import (
    DEFAULT_LAYOUT,
    Broadcast,
    BroadcastLayout,
    MalformedMessageError,
)
from swarmguard.bridge.steps import Boundary, StepAssembler
from swarmguard.bridge.watch import (
    FLAGS_CHANNEL,
    OBEYED_EVIDENCE_NATS,
    TRUST_CHANNEL,
    ObeyedFlagsWarning,
    RobotStatus,
    UnmeasuredDefenceWarning,
    Watcher,
)

__all__ = [
    "DEFAULT_LAYOUT",
    "FLAGS_CHANNEL",
    "OBEYED_EVIDENCE_NATS",
    "TRUST_CHANNEL",
    "Boundary",
    "Broadcast",
    "BroadcastLayout",
    "LabSetup",
    "MalformedMessageError",
    "ObeyedFlagsWarning",
    "RobotStatus",
    "StepAssembler",
    "UnmeasuredDefenceWarning",
    "Watcher",
    "load_lab_setup",
]
