"""Deployment steps assembled from a stream of broadcasts, with every fault counted.

Robots broadcast once per communication interval (3 s in the lab), each with its own rising
sequence number. A :class:`StepAssembler` gathers one broadcast per robot into a boundary and
closes it as soon as it can tell the boundary is complete:

- every robot expected has reported (at first those configured, then those of the boundary
  before: a robot that falls silent is missed once, then no longer waited for);
- or a robot reports again (its next broadcast opens the next boundary);
- or half an interval has passed since the boundary opened (:meth:`StepAssembler.tick`).

A boundary's index counts the intervals since the first one, so a boundary lost whole leaves a
gap (the online detector then scores no action across it). A message whose sequence number is
not above its sender's last is a duplicate (equal) or reordered (lower) and is dropped; a
sender outside the configured robots is unknown and dropped. A robot that reports within half an
interval of a boundary that closed without it (it joins late, or its message was slow) is late:
its broadcast is dropped and the next boundary waits for it. Each robot expected at a boundary
that did not report is counted missing.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field

from swarmguard.bridge.messages import Broadcast

__all__ = ["Boundary", "StepAssembler"]


@dataclass(frozen=True)
class Boundary:
    """One step boundary's broadcasts.

    Attributes:
        step: the boundary's index (0: the first).
        opened_s: the time its first broadcast arrived, seconds (the caller's clock).
        broadcasts: the robots' broadcasts by sender, in arrival order.
    """

    step: int
    opened_s: float
    broadcasts: dict[int, Broadcast]


@dataclass
class StepAssembler:
    """Gathers broadcasts into step boundaries (see the module's docstring).

    Args:
        interval_s: the robots' communication interval, seconds.
        robots: the senders expected (others are unknown), or None to take every sender.

    Example:
        >>> assembler = StepAssembler(robots=[1, 2])
        >>> assembler.offer(Broadcast(1, 5, 0.0, 0.0), 0.0)
        []
        >>> [b.step for b in assembler.offer(Broadcast(2, 9, 1.0, 0.0), 0.1)]
        [0]
    """

    interval_s: float = 3.0
    robots: Iterable[int] | None = None
    faults: Counter[str] = field(default_factory=Counter)

    def __post_init__(self) -> None:
        self.robots = None if self.robots is None else frozenset(int(r) for r in self.robots)
        self._last_sequence: dict[int, int] = {}
        self._open: dict[int, Broadcast] = {}
        self._opened_s = 0.0
        self._first_s: float | None = None
        self._last_step = -1
        self._expected: frozenset[int] = self.robots or frozenset()
        self._closed: Boundary | None = None

    def offer(self, broadcast: Broadcast, time_s: float) -> list[Boundary]:
        """Take one broadcast received at ``time_s``; returns the boundaries it closed."""
        sender = broadcast.sender
        if self.robots is not None and sender not in self.robots:
            self.faults["unknown_senders"] += 1
            return []
        last = self._last_sequence.get(sender)
        if last is not None and broadcast.sequence <= last:
            self.faults["duplicates" if broadcast.sequence == last else "reordered"] += 1
            return []
        self._last_sequence[sender] = broadcast.sequence
        closed = self.tick(time_s)
        just_closed = self._closed
        if (
            not self._open
            and just_closed is not None
            and sender not in just_closed.broadcasts
            and time_s - just_closed.opened_s < 0.5 * self.interval_s
        ):
            self.faults["late"] += 1
            self._expected |= {sender}
            return closed
        if sender in self._open:
            closed += self._close()
        if not self._open:
            self._opened_s = time_s
        self._open[sender] = broadcast
        if self._expected and self._expected <= set(self._open):
            closed += self._close()
        return closed

    def tick(self, time_s: float) -> list[Boundary]:
        """Close the open boundary if half an interval has passed since it opened."""
        if self._open and time_s - self._opened_s >= 0.5 * self.interval_s:
            return self._close()
        return []

    def finish(self) -> list[Boundary]:
        """Close the open boundary, whatever its state (the stream ended)."""
        return self._close() if self._open else []

    def _close(self) -> list[Boundary]:
        if self._first_s is None:
            self._first_s = self._opened_s
        intervals = round((self._opened_s - self._first_s) / self.interval_s)
        step = max(self._last_step + 1, intervals)
        boundary = Boundary(step, self._opened_s, dict(self._open))
        self.faults["missing"] += len(self._expected - set(self._open))
        self._expected = frozenset(self._open)
        self._last_step, self._closed, self._open = step, boundary, {}
        return [boundary]
