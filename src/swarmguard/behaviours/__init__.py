"""Robot behaviours: the normal Lloyd robot, the antagonists (brute force, Weibull, aggressive
Weibull, spoofing, sneaky; the evasive one, which knows a detector through a guard) and faults
(lagging wheel, stopped), behind one interface.

Look a behaviour up by its name with :func:`behaviour_from_name` (all but the evasive one,
which needs its guard).
"""

from __future__ import annotations

from swarmguard.behaviours.base import Behaviour, Broadcast, BroadcastContext, PlanContext
from swarmguard.behaviours.brute_force import BruteForce
from swarmguard.behaviours.evasive import (
    ActionGuard,
    Evasive,
    EvasiveSpoofer,
    EvasiveSpooferState,
    EvasiveState,
)
from swarmguard.behaviours.faults import LaggingWheel, Stopped
from swarmguard.behaviours.normal import Normal
from swarmguard.behaviours.sneaky import Sneaky, SneakyState
from swarmguard.behaviours.spoofing import Spoofing, SpoofingState
from swarmguard.behaviours.weibull import AggressiveWeibull, Weibull
from swarmguard.errors import ConfigurationError

__all__ = [
    "BEHAVIOURS",
    "ActionGuard",
    "AggressiveWeibull",
    "Behaviour",
    "Broadcast",
    "BroadcastContext",
    "BruteForce",
    "Evasive",
    "EvasiveSpoofer",
    "EvasiveSpooferState",
    "EvasiveState",
    "LaggingWheel",
    "Normal",
    "PlanContext",
    "Sneaky",
    "SneakyState",
    "Spoofing",
    "SpoofingState",
    "Stopped",
    "Weibull",
    "behaviour_from_name",
]

#: Every behaviour class by its name.
BEHAVIOURS: dict[str, type[Behaviour]] = {
    cls.name: cls
    for cls in (
        Normal,
        BruteForce,
        Weibull,
        AggressiveWeibull,
        Spoofing,
        Sneaky,
        LaggingWheel,
        Stopped,
    )
}


def behaviour_from_name(name: str, **parameters: float) -> Behaviour:
    """The behaviour called ``name``, with optional parameters.

    Raises:
        ConfigurationError: unknown name or parameter.

    Example:
        >>> behaviour_from_name("sneaky", step_size=0.1)
        Sneaky(step_size=0.1, reach=12.0, min_targets=3)
        >>> behaviour_from_name("teleport")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        swarmguard.errors.ConfigurationError: behaviour: unknown 'teleport'; choose one of: ...
    """
    try:
        cls = BEHAVIOURS[name]
    except KeyError:
        raise ConfigurationError(
            f"behaviour: unknown {name!r}; choose one of: {', '.join(BEHAVIOURS)}"
        ) from None
    try:
        return cls(**parameters)
    except TypeError as exc:
        raise ConfigurationError(f"behaviour {name!r}: {exc}") from exc
