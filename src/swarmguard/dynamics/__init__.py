"""Robot dynamics: how a robot's position follows its velocity commands.

This package owns the robot models behind one protocol, :class:`DynamicsModel`: the HERA
mecanum robot with its PI wheel controllers (:mod:`~swarmguard.dynamics.hera`, SPEC §3), a
kinematic model whose position follows the command exactly
(:mod:`~swarmguard.dynamics.kinematic`), and the per-axis speed limit applied to commands
before either model sees them (:mod:`~swarmguard.dynamics.limits`). Every state is a small
dataclass of arrays with a leading batch shape S, e.g. (R, N) for R runs of N robots.
"""

from __future__ import annotations

from typing import Protocol, TypeVar, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarmguard.dynamics.hera import HeraModel, HeraParameters, HeraState
from swarmguard.dynamics.kinematic import KinematicModel, KinematicState
from swarmguard.dynamics.limits import limit_speed

__all__ = [
    "DynamicsModel",
    "HeraModel",
    "HeraParameters",
    "HeraState",
    "KinematicModel",
    "KinematicState",
    "limit_speed",
]

StateT = TypeVar("StateT")


@runtime_checkable
class DynamicsModel(Protocol[StateT]):
    """What the simulation needs of a robot model; states carry a leading batch shape S.

    Example:
        >>> isinstance(HeraModel(), DynamicsModel), isinstance(KinematicModel(), DynamicsModel)
        (True, True)
    """

    def initial_state(self, positions: ArrayLike) -> StateT:
        """Robots at rest at ``positions``: (S..., 2) float64, metres."""
        ...

    def advance(
        self,
        state: StateT,
        velocity_commands: NDArray[np.float64],
        duration: float,
        lagging_wheel: NDArray[np.int64] | None = None,
        gain_scale: NDArray[np.float64] | None = None,
        wheel_lag_factor: NDArray[np.float64] | None = None,
    ) -> StateT:
        """A new state after holding ``velocity_commands`` ((S..., 2) float64, metres per second,
        world frame, already speed-limited) for ``duration`` seconds; ``lagging_wheel`` ((S...)
        int, -1 for none), ``wheel_lag_factor`` and ``gain_scale`` ((S...) float64) describe
        wheel faults and controller gains where the model has them."""
        ...

    def positions(self, state: StateT) -> NDArray[np.float64]:
        """(S..., 2) float64, metres: the robots' positions."""
        ...
