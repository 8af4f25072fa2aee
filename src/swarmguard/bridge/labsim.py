"""A simulated lab on the bus: simulated robots broadcast as the lab's do, and obey the flags.

:class:`LabSimulation` advances one seeded scenario step by step
(:class:`~swarmguard.simulation.Deployment`) and publishes every robot's broadcast of every step
boundary as an ``itmessage.vector_t`` on the broadcast channel, each robot with its own rising
sequence number, in real time (one boundary every communication interval divided by ``speed``)
or, with ``speed=0``, as fast as the watcher decides. After each boundary it waits for the
watcher's ``flags_t`` of that boundary; with the countermeasure, the robots it flags are left out
of the swarm's tessellation from the next step on. The loop is closed over the bus, as in the
lab.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarmguard.bridge.lcmtypes import flags_t
from swarmguard.bridge.messages import DEFAULT_LAYOUT, Broadcast, BroadcastLayout
from swarmguard.bridge.watch import FLAGS_CHANNEL
from swarmguard.errors import InputError
from swarmguard.simulation import Deployment, RunRecord, Scenario, SimulationConfig

__all__ = ["LabSimulation"]


class LabSimulation:
    """One simulated run, broadcast on a bus (see the module's docstring).

    Args:
        scenario: the run's set-up. config: how it is simulated (``countermeasure`` is set
            from the argument below).
        robot_ids: each robot's id on the bus (default 1, 2, ...).
        layout: the broadcasts' channel and layout. flags_channel: where the flags come from.
        countermeasure: exclude the robots the flags name.
        speed: 1 for real time, 2 for twice as fast, 0 for as fast as the watcher decides.
        flags_timeout_s: how long to wait for a boundary's flags before going on without.

    Attributes:
        flags_heard: every boundary's ``flags_t`` that arrived, by the robots' sequence number
            (all of a boundary's broadcasts share it), so a watcher that started late or
            counts steps its own way still answers the right boundary.
    """

    def __init__(
        self,
        scenario: Scenario,
        config: SimulationConfig,
        *,
        robot_ids: Sequence[int] | None = None,
        layout: BroadcastLayout = DEFAULT_LAYOUT,
        flags_channel: str = FLAGS_CHANNEL,
        countermeasure: bool = False,
        speed: float = 1.0,
        flags_timeout_s: float = 2.0,
    ) -> None:
        ids = list(range(1, scenario.n_robots + 1)) if robot_ids is None else list(robot_ids)
        if len(ids) != scenario.n_robots or len(set(ids)) != len(ids):
            raise InputError(f"robot_ids: expected {scenario.n_robots} distinct ids, got {ids}")
        if speed < 0 or flags_timeout_s < 0:
            raise InputError("speed and flags_timeout_s: expected numbers >= 0")
        self.scenario, self.robot_ids = scenario, np.array(ids, dtype=np.int64)
        self.config = dataclasses.replace(config, countermeasure=countermeasure)
        self.layout, self.flags_channel = layout, flags_channel
        self.speed, self.flags_timeout_s = speed, flags_timeout_s
        self.flags_heard: dict[int, flags_t] = {}

    def run(self, bus: Any) -> RunRecord:
        """Simulate the run on ``bus`` (an ``lcm.LCM``) and return it."""
        subscription = bus.subscribe(self.flags_channel, self._hear)
        try:
            deployment = Deployment([self.scenario], self.config)
            sequence = 0
            while deployment.running:
                view = deployment.step()
                if view.step == 0:
                    self._broadcast(bus, view.broadcast_positions[0], sequence)
                self._pause()
                sequence += 1
                self._broadcast(bus, view.broadcast_positions[0] + view.actions[0], sequence)
                flags = self._await(bus, sequence)
                if flags is not None:
                    deployment.flag(view, flags[None])
            return deployment.result().run(0)
        finally:
            bus.unsubscribe(subscription)

    def _broadcast(self, bus: Any, positions: NDArray[np.float64], sequence: int) -> None:
        for robot, (x, y) in zip(self.robot_ids.tolist(), positions.tolist(), strict=True):
            message = Broadcast(robot, sequence, x, y)
            bus.publish(self.layout.channel, message.encode(self.layout))

    def _pause(self) -> None:
        if self.speed > 0:
            time.sleep(self.config.communication_interval / self.speed)

    def _hear(self, channel: str, data: bytes) -> None:
        try:
            message = flags_t.decode(data)
        except Exception:  # struct.error, ValueError: not our flags; ignored
            return
        for sequence in set(message.sequences):
            self.flags_heard[int(sequence)] = message

    def _await(self, bus: Any, sequence: int) -> NDArray[np.bool_] | None:
        """The robots flagged at the boundary of ``sequence`` (by robot index), or None if no
        flags came in time."""
        deadline = time.monotonic() + self.flags_timeout_s
        while sequence not in self.flags_heard:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            bus.handle_timeout(max(1, int(1000 * min(left, 0.05))))
        message = self.flags_heard[sequence]
        flagged = {r for r, f in zip(message.robot_ids, message.flagged, strict=True) if f}
        return np.isin(self.robot_ids, list(flagged))
