"""The LCM bus and its logs: the only part of swarmguard that needs the ``lcm`` extra.

``memq://`` is an in-process bus (tests, one-process demos); the lab's is UDP multicast,
``udpm://239.255.76.67:7667?ttl=0`` (SPEC §10; ``ttl=0`` keeps the traffic on this machine).
Logs are LCM's own event logs, as ``lcm-logger`` writes them; :class:`LogRecorder` writes one
through a temporary file, so an interrupted recording leaves no half-written log in its place.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

from swarmguard.checks import import_extra
from swarmguard.errors import ConfigurationError, InputError

__all__ = ["LAB_URL", "LogRecorder", "open_bus", "read_log", "require_lcm"]

#: The published lab's bus (SPEC §10).
LAB_URL = "udpm://239.255.76.67:7667?ttl=0"


def require_lcm() -> ModuleType:
    """The ``lcm`` module.

    Raises:
        ConfigurationError: it is not installed; the message says how to install it.
    """
    return import_extra("lcm", "lcm", "the LCM bus and its logs")


def open_bus(url: str) -> Any:
    """An ``lcm.LCM`` on ``url`` (``memq://``, ``udpm://...``, ``file://...``).

    Raises:
        ConfigurationError: LCM is not installed, or the URL cannot be opened.
    """
    lcm = require_lcm()
    try:
        return lcm.LCM(url)
    except (RuntimeError, OSError, ValueError) as error:
        raise ConfigurationError(f"url: cannot open the bus {url!r}: {error}") from None


def read_log(path: str | os.PathLike[str]) -> Iterator[tuple[str, bytes, float]]:
    """Every event of an LCM log: ``(channel, data, time in seconds)``, in the log's order.

    Raises:
        InputError: a missing file or one that is not an LCM log.
    """
    lcm = require_lcm()
    file = Path(path)
    if not file.is_file():
        raise InputError(f"{file}: no such LCM log")
    try:
        log = lcm.EventLog(str(file), "r")
    except (OSError, ValueError) as error:
        raise InputError(f"{file}: not an LCM log: {error}") from None
    try:
        for event in log:
            yield event.channel, bytes(event.data), event.timestamp / 1e6
    except (OSError, ValueError) as error:
        raise InputError(f"{file}: a corrupt LCM log: {error}") from None
    finally:
        log.close()


class LogRecorder:
    """Writes received messages to an LCM log at ``path``, which appears when it is closed.

    Example (with the ``lcm`` extra)::

        with LogRecorder("run.lcmlog") as log:
            log.write("/robot/euler", data, time_s)
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        lcm = require_lcm()
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        handle, temporary = tempfile.mkstemp(
            prefix=f".{self.path.name}.", suffix=".tmp", dir=self.path.parent
        )
        os.close(handle)
        self._temporary = Path(temporary)
        self._log = lcm.EventLog(temporary, "w", overwrite=True)

    def write(self, channel: str, data: bytes, time_s: float) -> None:
        """Add one message received at ``time_s`` (seconds since the epoch)."""
        self._log.write_event(int(time_s * 1e6), channel, data)

    def close(self) -> Path:
        """Finish the log and move it into place; returns its path."""
        self._log.close()
        os.replace(self._temporary, self.path)
        return self.path

    def abandon(self) -> None:
        """Drop the log (nothing is written at ``path``)."""
        self._log.close()
        self._temporary.unlink(missing_ok=True)

    def __enter__(self) -> LogRecorder:
        return self

    def __exit__(self, kind: object, error: object, trace: object) -> None:
        if kind is None or kind is KeyboardInterrupt:
            self.close()
        else:
            self.abandon()
