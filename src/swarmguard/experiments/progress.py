"""How an experiment reports its progress: one callback type shared by every experiment."""

from __future__ import annotations

from collections.abc import Callable

__all__ = ["Progress", "no_progress"]

#: ``on_progress(stage, advance, total)``: a stage (e.g. "simulate training") advanced.
Progress = Callable[[str, int, int], None]


def no_progress(stage: str, advance: int, total: int) -> None:
    """The default progress callback: say nothing."""
