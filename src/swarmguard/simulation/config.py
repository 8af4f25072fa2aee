"""Settings of the deployment loop (SPEC §2): timing, speed limit, stop rule, dynamics."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from swarmguard.checks import check_count, check_positive
from swarmguard.dynamics import HeraModel, HeraParameters, KinematicModel
from swarmguard.errors import ConfigurationError
from swarmguard.simulation.realism import Realism

__all__ = ["SimulationConfig"]


@dataclass(frozen=True)
class SimulationConfig:
    """How a batch of runs is simulated; the same for every run of the batch.

    Args:
        communication_interval: seconds between broadcasts (one deployment step).
        control_intervals_per_step: velocity updates per step (15; the old training data: 14).
        control_interval: seconds a velocity command is held.
        max_speed_per_axis: m/s; a command is scaled so that neither axis exceeds it.
        convergence_threshold: metres; the run stops once every robot's last broadcast action is
            below this in both axes (7.5 cm; the old training data and hardware: 5 cm).
        max_steps: the run stops after this many steps at the latest.
        dynamics: "hera" (the mecanum robot of SPEC §3) or "kinematic" (the position follows
            the limited command exactly).
        hera: parameters of the HERA model.
        countermeasure: if True, robots flagged by the step hook are left out of everyone
            else's tessellation from the next step on.
        trust_weight: with the countermeasure, the ground a robot the step hook distrusts
            cedes to its neighbours: its power weight in everyone's tessellation of the next
            step is ``−trust_weight × (1 − trust) × A / N`` square metres (A the polygon's
            area, N the robots taking part; ``trust`` in [0, 1] from the hook's
            :class:`~swarmguard.simulation.StepVerdict`, 1 where it gives none). 0: flags only.
        realism: broadcast perturbations (noise, delay, loss) applied during the run; the
            per-robot differences of the same :class:`Realism` are drawn by ``Scenario.sample``.

    Example:
        >>> SimulationConfig().step_duration
        3.0
        >>> SimulationConfig(max_steps=0)
        Traceback (most recent call last):
        ...
        swarmguard.errors.ConfigurationError: max_steps: expected an integer >= 1, got 0
    """

    communication_interval: float = 3.0
    control_intervals_per_step: int = 15
    control_interval: float = 0.2
    max_speed_per_axis: float = 0.4
    convergence_threshold: float = 0.075
    max_steps: int = 50
    dynamics: Literal["hera", "kinematic"] = "hera"
    hera: HeraParameters = field(default_factory=HeraParameters)
    countermeasure: bool = False
    trust_weight: float = 0.0
    realism: Realism = field(default_factory=Realism)

    def __post_init__(self) -> None:
        for name in (
            "communication_interval",
            "control_interval",
            "max_speed_per_axis",
            "convergence_threshold",
        ):
            check_positive(name, getattr(self, name))
        if not (isinstance(self.trust_weight, int | float) and 0 <= self.trust_weight < np.inf):
            raise ConfigurationError(
                f"trust_weight: expected a finite number >= 0 (0: flags only), got "
                f"{self.trust_weight!r}"
            )
        check_count("control_intervals_per_step", self.control_intervals_per_step)
        check_count("max_steps", self.max_steps)
        if self.dynamics not in ("hera", "kinematic"):
            raise ConfigurationError(
                f"dynamics: expected 'hera' or 'kinematic', got {self.dynamics!r}"
            )
        if self.control_intervals_per_step * self.control_interval > (
            self.communication_interval + 1e-9
        ):
            raise ConfigurationError(
                f"control_intervals_per_step * control_interval = "
                f"{self.control_intervals_per_step * self.control_interval:g} s exceeds the "
                f"communication_interval of {self.communication_interval:g} s"
            )

    @property
    def step_duration(self) -> float:
        """Seconds of driving per step: control intervals × their length."""
        return self.control_intervals_per_step * self.control_interval

    def dynamics_model(self) -> HeraModel | KinematicModel:
        """The robot model this configuration asks for."""
        return HeraModel(self.hera) if self.dynamics == "hera" else KinematicModel()
