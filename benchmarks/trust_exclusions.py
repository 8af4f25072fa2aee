"""Why normal robots are flagged more under the trust defence:
``python -m benchmarks.trust_exclusions [--scenes N] [--seed S] [--detector D] [--preset P]
[--set KEY=VALUE]``.

Simulates the same ``--scenes`` normal scenes of ``--preset`` (default ``hera-lab``; ``--set``
changes it as ``swarmguard simulate``'s does) twice with the detector in the loop and the
countermeasure on: flags only, and with the trust defence
(:data:`~swarmguard.experiments.TRUST_DEFENCE`). Prints:

- the normal robots flagged each way, and the robots flagged only one way (the scenes are the
  same, so a rise shows as robots flagged only with trust);
- the lowest p-value, as a multiple of the flag level, that the robots flagged only with trust
  had with flags only (how near the threshold they already were);
- the change of each action's log-likelihood from flags only to trust (the same robot's action
  at the same step, where both runs scored one), for the actions of robots whose own power
  weight was below 0 during the step, of robots with another robot of their swarm below 0, and
  of the rest.

Issue 27 asks that false exclusions do not rise with the defence; this measures by how much
they do, and where.
"""

from __future__ import annotations

import argparse
import dataclasses
import warnings

import numpy as np

from swarmguard.detection import Detector, OnlineDetector, OutsideEnvelopeWarning
from swarmguard.experiments import TRUST_DEFENCE
from swarmguard.experiments.countermeasure import Trust
from swarmguard.pretrained import load_named_detector
from swarmguard.simulation import simulate
from swarmguard.simulation.presets import ScenarioPreset, load_preset, override_preset

#: Scenes simulated together.
_BATCH = 50


class _Watching(OnlineDetector):
    """An online detector that keeps each robot's lowest p-value, by (scene, robot), and the
    log-likelihood of each scored action with the robot's own power weight and the lowest of its
    swarm during that step, by (scene, robot, step of the action)."""

    def __init__(self, detector: Detector, trust: Trust | None, scene_offset: int) -> None:
        super().__init__(
            detector,
            trust_from=None if trust is None else trust.below,
            trust_fall=1.0 if trust is None else trust.fall,
        )
        self.scene_offset = scene_offset
        self.lowest_p: dict[tuple[int, int], float] = {}
        self.actions: dict[tuple[int, int, int], tuple[float, float, float]] = {}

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
        return decided


def watch(
    detector: Detector, preset: ScenarioPreset, seeds: list[int], trust: Trust | None
) -> tuple[dict, dict, dict]:
    """Flagged and lowest p-value by (scene, robot), and each scored action's log-likelihood
    with the power weights of its step (:class:`_Watching`), of the scenes of ``seeds`` with the
    detector in the loop."""
    flagged, lowest, actions = {}, {}, {}
    for start in range(0, len(seeds), _BATCH):
        scenes = [preset.sample(seed, antagonists=()) for seed in seeds[start : start + _BATCH]]
        config = dataclasses.replace(
            preset.simulation_config(),
            countermeasure=True,
            trust_weight=0.0 if trust is None else trust.weight,
        )
        judge = _Watching(detector, trust, start)
        result = simulate(scenes, config, step_hook=judge)
        for k, scene in enumerate(scenes):
            for robot in range(len(scene.behaviours)):
                flagged[(start + k, robot)] = bool(result.flagged_step[k, robot] >= 0)
        lowest |= judge.lowest_p
        actions |= judge.actions
    return flagged, lowest, actions


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--detector", default="hera-lab", help="a shipped detector or a file")
    parser.add_argument("--preset", default="hera-lab", help="a preset name or file")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    arguments = parser.parse_args()
    detector = load_named_detector(arguments.detector)
    preset = override_preset(load_preset(arguments.preset), arguments.set)
    seeds = [arguments.seed * 100_000 + i for i in range(arguments.scenes)]
    level = detector.calibration.flag_level()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OutsideEnvelopeWarning)
        flags, flags_lowest, flags_actions = watch(detector, preset, seeds, None)
        trust, _, trust_actions = watch(detector, preset, seeds, TRUST_DEFENCE)
    robots = sorted(flags)
    only_flags = [r for r in robots if flags[r] and not trust[r]]
    only_trust = [r for r in robots if trust[r] and not flags[r]]
    print(f"trust_exclusions_normal_robots: {len(robots)} robots")
    print(f"trust_exclusions_flagged_flags_only: {sum(flags.values())} robots")
    print(f"trust_exclusions_flagged_with_trust: {sum(trust.values())} robots")
    print(f"trust_exclusions_flagged_only_with_flags: {len(only_flags)} robots")
    print(f"trust_exclusions_flagged_only_with_trust: {len(only_trust)} robots")
    near = [flags_lowest.get(robot, np.inf) / level for robot in only_trust]
    if near:
        print(f"trust_exclusions_only_with_trust_lowest_p_median: {np.median(near):.2f} x level")
        print(f"trust_exclusions_only_with_trust_lowest_p_max: {np.max(near):.2f} x level")
    changes: dict[str, list[float]] = {"own_weight": [], "other_weight": [], "unweighted": []}
    for key, (log_likelihood, own, lowest) in trust_actions.items():
        if key in flags_actions:
            group = "own_weight" if own < 0 else "other_weight" if lowest < 0 else "unweighted"
            changes[group].append(log_likelihood - flags_actions[key][0])
    for group, values in changes.items():
        change = np.asarray(values)
        print(f"trust_exclusions_actions_{group}: {len(change)} actions")
        if len(change):
            print(f"trust_exclusions_log_likelihood_change_mean_{group}: {change.mean():.3f} nats")
            print(
                f"trust_exclusions_share_below_minus_2_nats_{group}: {np.mean(change < -2):.4f} "
                "fraction"
            )
            print(
                f"trust_exclusions_share_above_plus_2_nats_{group}: {np.mean(change > 2):.4f} "
                "fraction"
            )


if __name__ == "__main__":
    main()
