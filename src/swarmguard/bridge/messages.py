"""The robots' broadcasts as LCM messages: where in a ``vector_t`` the position lies, decoding
with every fault named, and encoding (what the simulated lab sends)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from swarmguard.bridge.lcmtypes import vector_t
from swarmguard.errors import InputError

__all__ = ["DEFAULT_LAYOUT", "Broadcast", "BroadcastLayout", "MalformedMessageError"]


class MalformedMessageError(InputError):
    """A message that is not a broadcast of the configured layout; counted, never fatal."""


@dataclass(frozen=True)
class BroadcastLayout:
    """Where a broadcast ``vector_t`` holds what the detector needs (SPEC §10).

    Attributes:
        channel: the channel robots broadcast on.
        length: the number of values a broadcast holds.
        x_index, y_index: the values holding the position, metres.
    """

    channel: str = "/robot/euler"
    length: int = 6
    x_index: int = 0
    y_index: int = 1

    def __post_init__(self) -> None:
        if (
            self.length < 1
            or not (0 <= self.x_index < self.length)
            or not (0 <= self.y_index < self.length)
        ):
            raise InputError(
                f"layout: x_index {self.x_index} and y_index {self.y_index} must lie in a "
                f"message of length {self.length}"
            )


#: The published lab's: ``/robot/euler``, 6 values, x and y first.
DEFAULT_LAYOUT = BroadcastLayout()


@dataclass(frozen=True)
class Broadcast:
    """One robot's broadcast: who sent it, its sequence number and its position (metres)."""

    sender: int
    sequence: int
    x: float
    y: float

    @classmethod
    def decode(cls, data: bytes, layout: BroadcastLayout = DEFAULT_LAYOUT) -> Broadcast:
        """Read a ``vector_t``.

        Raises:
            MalformedMessageError: not a ``vector_t``, another length, or a position that is NaN or
                infinite.

        Example:
            >>> Broadcast.decode(Broadcast(4, 17, 1.5, 2.0).encode()).x
            1.5
        """
        try:
            message = vector_t.decode(data)
        except Exception as error:  # struct.error, ValueError: truncated or another type
            raise MalformedMessageError(f"not an itmessage.vector_t ({error})") from None
        if message.length != layout.length or len(message.value) != layout.length:
            raise MalformedMessageError(
                f"robot {message.id_sender}: {message.length} values, expected {layout.length}"
            )
        x, y = float(message.value[layout.x_index]), float(message.value[layout.y_index])
        if not (math.isfinite(x) and math.isfinite(y)):
            raise MalformedMessageError(
                f"robot {message.id_sender}: position ({x}, {y}) is not finite"
            )
        return cls(int(message.id_sender), int(message.seq_number), x, y)

    def encode(self, layout: BroadcastLayout = DEFAULT_LAYOUT) -> bytes:
        """This broadcast as a ``vector_t`` of ``layout`` (other values 0)."""
        message = vector_t()
        message.seq_number = self.sequence
        message.length = layout.length
        values = [0.0] * layout.length
        values[layout.x_index], values[layout.y_index] = self.x, self.y
        message.value = values
        message.id_sender = self.sender
        return message.encode()
