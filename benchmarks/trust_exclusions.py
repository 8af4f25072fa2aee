"""Why normal robots are flagged more under the trust defence:
``python -m benchmarks.trust_exclusions [--scenes N] [--seed S] [--detector D] [--preset P]
[--set KEY=VALUE] [--flag-below F] [--confirm D]``.

Simulates the same ``--scenes`` normal scenes of ``--preset`` (default ``hera-lab``; ``--set``
changes it as ``swarmguard simulate``'s does) twice with the detector in the loop and the
countermeasure on: flags only, and with the trust defence
(:data:`~swarmguard.experiments.TRUST_DEFENCE`; ``--flag-below`` flags only at or below that
multiple of the flag level, see ``Trust.flag_below``; ``--confirm`` adds a second judge there,
``Trust.confirm``). Prints:

- the normal robots flagged each way, and the robots flagged only one way (the scenes are the
  same, so a rise shows as robots flagged only with trust), and the change in points of the
  normal robots with its 95 % interval (scenes drawn whole);
- the lowest p-value, as a multiple of the flag level, that the robots flagged only with trust
  had with flags only (how near the threshold they already were);
- the change of each action's log-likelihood from flags only to trust (the same robot's action
  at the same step, where both runs scored one), for the actions of robots whose own power
  weight was below 0 during the step, of robots with another robot of their swarm below 0, and
  of the rest.

``--residual-data DIR`` (simulated normal runs of the preset, e.g. ``swarmguard simulate
--preset hera-lab --runs 4000 --seed 1``) also fits the residual model
(:func:`swarmguard.training.fit_residual_model`) to their one-step residuals and prints the same
changes (``trust_exclusions_residual_...``) for its log density of each action, predicted with
each step's power weights and exclusions (:class:`swarmguard.identification.
OneStepPredictor`): a score that knows the weighted cells and the wheels' state, where the
flow sees one snapshot. It compares the actions the flow scored in both runs.

Issue 27 asks that false exclusions do not rise with the defence; this measures by how much
they do, and where.
"""

from __future__ import annotations

import argparse
import dataclasses
import warnings
from collections.abc import Collection, Mapping
from pathlib import Path

import numpy as np
import torch

from swarmguard.data import read_dataset
from swarmguard.detection import (
    Detector,
    OnlineDetector,
    OutsideEnvelopeWarning,
    Trust,
    predicted_step_inputs,
)
from swarmguard.evaluation import paired_difference_interval
from swarmguard.experiments import TRUST_DEFENCE
from swarmguard.identification import OneStepPredictor, one_step_residuals
from swarmguard.models import ResidualModel
from swarmguard.pretrained import load_named_detector, second_judge
from swarmguard.simulation import SimulationConfig, simulate
from swarmguard.simulation.presets import ScenarioPreset, load_preset, override_preset
from swarmguard.training import fit_residual_model

#: Scenes simulated together.
_BATCH = 50

#: (scene, robot, step of the action) -> (log density, the robot's own power weight, the lowest
#: of its swarm) during that step.
Actions = dict[tuple[int, int, int], tuple[float, float, float]]


class _Watching(OnlineDetector):
    """An online detector that keeps each robot's lowest p-value, by (scene, robot), and the
    log-likelihood of each scored action with the robot's own power weight and the lowest of its
    swarm during that step, by (scene, robot, step of the action); with ``residual``, also the
    residual model's log density of each action of a robot in the tessellation."""

    def __init__(
        self,
        detector: Detector,
        trust: Trust | None,
        scene_offset: int,
        residual: tuple[ResidualModel, SimulationConfig] | None = None,
    ) -> None:
        super().__init__(detector, **Trust.detector_options(trust), confirm=second_judge(trust))
        self.scene_offset = scene_offset
        self.lowest_p: dict[tuple[int, int], float] = {}
        self.actions: Actions = {}
        self.residual = residual
        self.residual_actions: Actions = {}
        self._predictors: dict[int, tuple[OneStepPredictor, np.ndarray]] = {}

    def update(self, step, robot_ids, positions, polygon, *, swarm=0, **options):  # type: ignore[override]
        decided = super().update(step, robot_ids, positions, polygon, swarm=swarm, **options)
        scene = self.scene_offset + swarm
        weights = options.get("robot_weights") or {}
        lowest = min(weights.values(), default=0.0)
        for robot, log_likelihood, p_value in zip(
            decided.robot_ids.tolist(),
            decided.log_likelihood.tolist(),
            decided.p_values.tolist(),
            strict=True,
        ):
            if p_value == p_value:
                key = (scene, robot)
                self.lowest_p[key] = min(self.lowest_p.get(key, np.inf), p_value)
            if log_likelihood == log_likelihood:
                own = weights.get(robot, 0.0)
                self.actions[(scene, robot, step - 1)] = (log_likelihood, own, lowest)
        if self.residual is not None:
            self._score_residuals(
                scene,
                swarm,
                step,
                np.asarray(robot_ids),
                np.asarray(positions, dtype=np.float64),
                np.asarray(polygon, dtype=np.float64),
                np.asarray(options.get("excluded_ids", ()), dtype=np.int64),
                weights,
            )
        return decided

    def _score_residuals(
        self,
        scene: int,
        swarm: int,
        step: int,
        ids: np.ndarray,
        here: np.ndarray,
        polygon: np.ndarray,
        excluded: np.ndarray,
        weights: Mapping[int, float],
    ) -> None:
        """The residual model's log density of each action that ends at boundary ``step``,
        predicted from the last boundary with this step's power weights and exclusions (every
        robot of these normal scenes broadcasts at every boundary)."""
        model, config = self.residual
        if swarm not in self._predictors:
            self._predictors[swarm] = (OneStepPredictor(config, here[None]), here)
            return
        predictor, before = self._predictors[swarm]
        taking_part = ~np.isin(ids, excluded)
        features, target, _ = predicted_step_inputs(
            predictor,
            before,
            here,
            polygon,
            step - 1,
            participating=taking_part,
            weights=np.array([weights.get(int(robot), 0.0) for robot in ids]),
        )
        rows = np.flatnonzero(taking_part)
        with torch.no_grad():
            density = model.log_prob(features[rows], target[rows]).double().numpy()
        lowest = min(weights.values(), default=0.0)
        for row, value in zip(rows.tolist(), density.tolist(), strict=True):
            robot = int(ids[row])
            self.residual_actions[(scene, robot, step - 1)] = (
                value,
                weights.get(robot, 0.0),
                lowest,
            )
        self._predictors[swarm] = (predictor, here)


def watch(
    detector: Detector,
    preset: ScenarioPreset,
    seeds: list[int],
    trust: Trust | None,
    residual: ResidualModel | None = None,
) -> tuple[dict, dict, Actions, Actions]:
    """Flagged and lowest p-value by (scene, robot), and each scored action's log density (the
    flow's, and the residual model's if given) with the power weights of its step
    (:class:`_Watching`), of the scenes of ``seeds`` with the detector in the loop."""
    flagged, lowest, actions, residual_actions = {}, {}, {}, {}
    for start in range(0, len(seeds), _BATCH):
        scenes = [preset.sample(seed, antagonists=()) for seed in seeds[start : start + _BATCH]]
        config = dataclasses.replace(
            preset.simulation_config(),
            countermeasure=True,
            trust_weight=0.0 if trust is None else trust.weight,
        )
        judge = _Watching(detector, trust, start, None if residual is None else (residual, config))
        result = simulate(scenes, config, step_hook=judge)
        for k, scene in enumerate(scenes):
            for robot in range(len(scene.behaviours)):
                flagged[(start + k, robot)] = bool(result.flagged_step[k, robot] >= 0)
        lowest |= judge.lowest_p
        actions |= judge.actions
        residual_actions |= judge.residual_actions
    return flagged, lowest, actions, residual_actions


def print_changes(
    prefix: str, flags_actions: Actions, trust_actions: Actions, compared: Collection
) -> None:
    """Each group's change of log density from flags only to trust, over the actions of
    ``compared`` that both runs scored."""
    changes: dict[str, list[float]] = {"own_weight": [], "other_weight": [], "unweighted": []}
    for key, (log_likelihood, own, lowest) in trust_actions.items():
        if key in flags_actions and key in compared:
            group = "own_weight" if own < 0 else "other_weight" if lowest < 0 else "unweighted"
            changes[group].append(log_likelihood - flags_actions[key][0])
    for group, values in changes.items():
        change = np.asarray(values)
        print(f"trust_exclusions_{prefix}actions_{group}: {len(change)} actions")
        if len(change):
            print(
                f"trust_exclusions_{prefix}log_likelihood_change_mean_{group}: "
                f"{change.mean():.3f} nats"
            )
            print(
                f"trust_exclusions_{prefix}share_below_minus_2_nats_{group}: "
                f"{np.mean(change < -2):.4f} fraction"
            )
            print(
                f"trust_exclusions_{prefix}share_above_plus_2_nats_{group}: "
                f"{np.mean(change > 2):.4f} fraction"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--detector", default="hera-lab", help="a shipped detector or a file")
    parser.add_argument("--preset", default="hera-lab", help="a preset name or file")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument(
        "--flag-below",
        type=float,
        default=TRUST_DEFENCE.flag_below,
        help="with trust, flag only at or below this multiple of the flag level",
    )
    parser.add_argument(
        "--confirm",
        default=None,
        metavar="D",
        help="with --flag-below < 1, the second judge in the band (a shipped detector or a file)",
    )
    parser.add_argument(
        "--residual-data",
        type=Path,
        default=None,
        metavar="DIR",
        help="simulated normal runs of the preset to fit the residual model on",
    )
    arguments = parser.parse_args()
    detector = load_named_detector(arguments.detector)
    preset = override_preset(load_preset(arguments.preset), arguments.set)
    seeds = [arguments.seed * 100_000 + i for i in range(arguments.scenes)]
    level = detector.calibration.flag_level()
    residual = None
    if arguments.residual_data is not None:
        fit = fit_residual_model(one_step_residuals(read_dataset(arguments.residual_data)))
        print(f"trust_exclusions_residual_validation_loglik: {fit.validation_loglik:.3f} per m^2")
        residual = fit.model
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OutsideEnvelopeWarning)
        flags, flags_lowest, flags_actions, flags_residual = watch(
            detector, preset, seeds, None, residual
        )
        defence = dataclasses.replace(
            TRUST_DEFENCE, flag_below=arguments.flag_below, confirm=arguments.confirm
        )
        trust, _, trust_actions, trust_residual = watch(detector, preset, seeds, defence, residual)
    robots = sorted(flags)
    only_flags = [r for r in robots if flags[r] and not trust[r]]
    only_trust = [r for r in robots if trust[r] and not flags[r]]
    print(f"trust_exclusions_normal_robots: {len(robots)} robots")
    print(f"trust_exclusions_flagged_flags_only: {sum(flags.values())} robots")
    print(f"trust_exclusions_flagged_with_trust: {sum(trust.values())} robots")
    print(f"trust_exclusions_flagged_only_with_flags: {len(only_flags)} robots")
    print(f"trust_exclusions_flagged_only_with_trust: {len(only_trust)} robots")
    scenes = np.array([scene for scene, _ in robots])
    per_scene = [np.bincount(scenes, [d[r] for r in robots], len(seeds)) for d in (trust, flags)]
    robots_per_scene = len(robots) / len(seeds)
    change, low, high = paired_difference_interval(
        *(100 * counts / robots_per_scene for counts in per_scene), np.random.default_rng(0)
    )
    print(f"trust_exclusions_change: {change:+.2f} points")
    print(f"trust_exclusions_change_low: {low:+.2f} points")
    print(f"trust_exclusions_change_high: {high:+.2f} points")
    near = [flags_lowest.get(robot, np.inf) / level for robot in only_trust]
    if near:
        print(f"trust_exclusions_only_with_trust_lowest_p_median: {np.median(near):.2f} x level")
        print(f"trust_exclusions_only_with_trust_lowest_p_max: {np.max(near):.2f} x level")
    print_changes("", flags_actions, trust_actions, trust_actions.keys())
    if residual is not None:
        both_scored = flags_actions.keys() & trust_actions.keys()
        print_changes("residual_", flags_residual, trust_residual, both_scored)


if __name__ == "__main__":
    main()
