"""A simulated lab on the bus: simulated robots broadcast as the lab's do, and obey the flags.

:class:`LabSimulation` advances one seeded scenario step by step
(:class:`~swarmguard.simulation.Deployment`) and publishes every robot's broadcast of every step
boundary as an ``itmessage.vector_t`` on the broadcast channel, each robot with its own rising
sequence number, in real time (one boundary every communication interval divided by ``speed``)
or, with ``speed=0``, as fast as the watcher decides. After each boundary it waits for the
watcher's ``flags_t`` of that boundary; with the countermeasure, the robots it flags are left out
of the swarm's tessellation from the next step on, and with a ``trust_weight`` (the trust defence)
it also waits for the boundary's ``trust_t`` and the robots weigh their cells by the trust it
gives them. The loop is closed over the bus, as in the lab.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarmguard.bridge.lcmtypes import flags_t, trust_t
from swarmguard.bridge.messages import DEFAULT_LAYOUT, Broadcast, BroadcastLayout
from swarmguard.bridge.watch import FLAGS_CHANNEL, TRUST_CHANNEL
from swarmguard.errors import InputError, KeywordFix
from swarmguard.simulation import Deployment, RunRecord, Scenario, SimulationConfig, StepVerdict

__all__ = ["LabSimulation"]


class LabSimulation:
    """One simulated run, broadcast on a bus (see the module's docstring).

    Args:
        scenario: the run's set-up. config: how it is simulated (``countermeasure`` is set
            from the argument below).
        robot_ids: each robot's id on the bus (default 1, 2, ...).
        layout: the broadcasts' channel and layout. flags_channel: where the flags come from.
        countermeasure: exclude the robots the flags name.
        trust_weight: with the countermeasure, the ground a robot of no trust cedes
            (``SimulationConfig.trust_weight``; 0: flags only): the robots then weigh their
            cells by the trust that comes on ``trust_channel``.
        speed: 1 for real time, 2 for twice as fast, 0 for as fast as the watcher decides.
        flags_timeout_s: how long to wait for a boundary's flags before going on without.

    Attributes:
        flags_heard: every boundary's ``flags_t`` that arrived, by the robots' sequence number
            (all of a boundary's broadcasts share it), so a watcher that started late or
            counts steps its own way still answers the right boundary.
        trust_heard: every boundary's ``trust_t`` that arrived, the same way.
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
        trust_weight: float = 0.0,
        trust_channel: str = TRUST_CHANNEL,
        speed: float = 1.0,
        flags_timeout_s: float = 2.0,
    ) -> None:
        ids = list(range(1, scenario.n_robots + 1)) if robot_ids is None else list(robot_ids)
        if len(ids) != scenario.n_robots or len(set(ids)) != len(ids):
            raise InputError(f"robot_ids: expected {scenario.n_robots} distinct ids, got {ids}")
        if speed < 0 or flags_timeout_s < 0:
            raise InputError("speed and flags_timeout_s: expected numbers >= 0")
        if trust_weight and not countermeasure:
            raise InputError(
                "trust_weight: the robots weigh their cells by trust only while they obey the "
                "flags",
                fix=KeywordFix("countermeasure", True, "to have them obey"),
            )
        self.scenario, self.robot_ids = scenario, np.array(ids, dtype=np.int64)
        self.config = dataclasses.replace(
            config, countermeasure=countermeasure, trust_weight=trust_weight
        )
        self.layout, self.flags_channel, self.trust_channel = layout, flags_channel, trust_channel
        self.speed, self.flags_timeout_s = speed, flags_timeout_s
        self.flags_heard: dict[int, flags_t] = {}
        self.trust_heard: dict[int, trust_t] = {}

    def run(self, bus: Any) -> RunRecord:
        """Simulate the run on ``bus`` (an ``lcm.LCM``) and return it."""
        subscriptions = [
            bus.subscribe(self.flags_channel, self._listener(flags_t, self.flags_heard))
        ]
        if self.config.trust_weight > 0:
            hear = self._listener(trust_t, self.trust_heard)
            subscriptions.append(bus.subscribe(self.trust_channel, hear))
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
                flags = self._flags(bus, sequence)
                trust = None if self.config.trust_weight == 0 else self._trust(bus, sequence)
                if flags is not None:
                    deployment.flag(
                        view,
                        flags[None] if trust is None else StepVerdict(flags[None], trust[None]),
                    )
            return deployment.result().run(0)
        finally:
            for subscription in subscriptions:
                bus.unsubscribe(subscription)

    def _broadcast(self, bus: Any, positions: NDArray[np.float64], sequence: int) -> None:
        for robot, (x, y) in zip(self.robot_ids.tolist(), positions.tolist(), strict=True):
            message = Broadcast(robot, sequence, x, y)
            bus.publish(self.layout.channel, message.encode(self.layout))

    def _pause(self) -> None:
        if self.speed > 0:
            time.sleep(self.config.communication_interval / self.speed)

    @staticmethod
    def _listener(kind: Any, heard: dict[int, Any]) -> Callable[[str, bytes], None]:
        """A subscriber that keeps each decoded ``kind`` message in ``heard`` by the sequence
        numbers it answers, and ignores what does not decode as one."""

        def hear(channel: str, data: bytes) -> None:
            try:
                message = kind.decode(data)
            except Exception:  # struct.error, ValueError: not this kind; ignored
                return
            for sequence in set(message.sequences):
                heard[int(sequence)] = message

        return hear

    def _await(self, bus: Any, sequence: int, heard: dict[int, Any]) -> Any:
        """The message in ``heard`` of the boundary of ``sequence``, or None if none came in
        time."""
        deadline = time.monotonic() + self.flags_timeout_s
        while sequence not in heard:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            bus.handle_timeout(max(1, int(1000 * min(left, 0.05))))
        return heard[sequence]

    def _flags(self, bus: Any, sequence: int) -> NDArray[np.bool_] | None:
        """The robots flagged at the boundary of ``sequence`` (by robot index), or None if no
        flags came in time."""
        message = self._await(bus, sequence, self.flags_heard)
        if message is None:
            return None
        flagged = {r for r, f in zip(message.robot_ids, message.flagged, strict=True) if f}
        return np.isin(self.robot_ids, list(flagged))

    def _trust(self, bus: Any, sequence: int) -> NDArray[np.float64] | None:
        """Each robot's trust at the boundary of ``sequence`` (by robot index; 1 for a robot
        the message leaves out), or None if none came in time."""
        message = self._await(bus, sequence, self.trust_heard)
        if message is None:
            return None
        given = dict(zip(message.robot_ids, message.trust, strict=True))
        return np.array([given.get(robot, 1.0) for robot in self.robot_ids.tolist()])
