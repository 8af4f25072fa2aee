"""Simulated deployments: scenarios (one run's set-up), the batched deployment loop with its
per-step hook and countermeasure, and the recorded results.
"""

from __future__ import annotations

from swarmguard.simulation.config import SimulationConfig
from swarmguard.simulation.deployment import StepHook, StepView, simulate
from swarmguard.simulation.result import RunRecord, SimulationResult
from swarmguard.simulation.scenario import Scenario, random_polygon, sample_start_positions

__all__ = [
    "RunRecord",
    "Scenario",
    "SimulationConfig",
    "SimulationResult",
    "StepHook",
    "StepView",
    "random_polygon",
    "sample_start_positions",
    "simulate",
]
