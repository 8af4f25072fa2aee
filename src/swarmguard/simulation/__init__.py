"""Simulated deployments: scenarios (one run's set-up) and presets that draw them, realism
perturbations, the batched deployment loop with its per-step hook and countermeasure, the
recorded results, and the dataset factory (``swarmguard.simulation.generate``) that writes them
as Parquet datasets.
"""

from __future__ import annotations

from swarmguard.simulation.config import SimulationConfig
from swarmguard.simulation.deployment import (
    Deployment,
    DeploymentState,
    StepHook,
    StepVerdict,
    StepView,
    simulate,
    trust_power_weights,
)
from swarmguard.simulation.presets import PRESETS, ScenarioPreset, load_preset
from swarmguard.simulation.realism import Realism, RobotVariation
from swarmguard.simulation.result import RunRecord, SimulationResult
from swarmguard.simulation.scenario import Scenario, random_polygon, sample_start_positions

__all__ = [
    "PRESETS",
    "Deployment",
    "DeploymentState",
    "Realism",
    "RobotVariation",
    "RunRecord",
    "Scenario",
    "ScenarioPreset",
    "SimulationConfig",
    "SimulationResult",
    "StepHook",
    "StepVerdict",
    "StepView",
    "load_preset",
    "random_polygon",
    "sample_start_positions",
    "simulate",
    "trust_power_weights",
]
