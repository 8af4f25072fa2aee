"""``swarmguard demo``: one simulated swarm with an antagonist, detected, drawn and reported."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from swarmguard.atomic import write_atomic
from swarmguard.behaviours import Normal, behaviour_from_name
from swarmguard.detection import Decisions, Detector, sample_actions, score_run
from swarmguard.pretrained import default_detector, load_named_detector
from swarmguard.simulation import RunRecord, Scenario, SimulationConfig, random_polygon, simulate
from swarmguard.viz import save_run_figure

__all__ = ["run_demo"]

#: Actions drawn from the model per robot for the figure's arrows.
_SAMPLED_ACTIONS = 30


def run_demo(
    out: Path, antagonist: str, n_robots: int, seed: int, detector_path: str | None = None
) -> tuple[Path, Path]:
    """Simulate ``n_robots`` HERA robots, the last one an ``antagonist``, run the detector
    (the shipped one unless ``detector_path``) on every step, and write ``out/demo.png``
    (flagged robots drawn as squares, arrows: actions the model expects at the last step)
    and ``out/demo.md``.

    Returns:
        The figure's and the report's paths.
    """
    behaviour = behaviour_from_name(antagonist)
    detector = default_detector() if detector_path is None else load_named_detector(detector_path)
    rng = np.random.default_rng(seed)
    polygon = random_polygon(rng, n_robots)
    scenario = Scenario.sample(polygon, [Normal()] * (n_robots - 1) + [behaviour], seed=seed)
    run = simulate([scenario], SimulationConfig()).run(0)
    vertices = scenario.polygon.vertices
    scores = score_run(detector.model, vertices, run.broadcast_positions)
    decisions = detector.decide(scores)
    sampled = sample_actions(
        detector.model, vertices, run.broadcast_positions[-2], _SAMPLED_ACTIONS, seed
    )
    out.mkdir(parents=True, exist_ok=True)
    figure = save_run_figure(run, out / "demo.png", flagged=decisions.ever, sampled_actions=sampled)
    text = _report(run, seed, detector, decisions, scores.log_likelihood)
    report = write_atomic(out / "demo.md", lambda handle: handle.write(text.encode()))
    return figure, report


def _report(
    run: RunRecord,
    seed: int,
    detector: Detector,
    decisions: Decisions,
    log_likelihood: np.ndarray,
) -> str:
    scenario, calibration = run.scenario, detector.calibration
    antagonists = np.flatnonzero(run.is_antagonist)
    caught = [robot for robot in antagonists if decisions.ever[robot]]
    false_alarms = int(decisions.ever[~run.is_antagonist].sum())
    normal = int((~run.is_antagonist).sum())
    verdict = (
        f"The antagonist (robot {', '.join(map(str, antagonists))}) was "
        + (
            f"flagged after step {decisions.first_flag_step[caught[0]]}"
            if caught
            else "not flagged"
        )
        + f"; normal robots flagged: {false_alarms} of {normal} (at this rate, at most "
        + f"{calibration.fpr * normal:.1f} on average)."
    )
    scores = calibration.tuning_scores
    flag_level = (1 + np.sum(scores < calibration.threshold)) / (scores.size + 1)
    sure = (
        ""
        if calibration.confidence is None
        else f", {calibration.confidence:.0%} sure that the rate holds"
    )
    lines = [
        "# swarmguard demo",
        "",
        f"{scenario.n_robots} HERA robots in a {scenario.polygon.n_vertices}-gon of "
        f"{scenario.polygon.area:.1f} m², seed {seed}: {run.n_steps} steps of "
        f"{run.config.communication_interval:g} s, "
        f"{'converged' if run.converged else 'stopped at the step limit'}.",
        "",
        f"Detector: the `{detector.model.name}` model with the {calibration.criterion.name} "
        f"criterion, calibrated on {detector.tuning['robots']} normal robots for a "
        f"false-positive rate of {calibration.fpr:.0%} ({calibration.mode}: the chance that a "
        f"normal robot is ever flagged during a run{sure}). Decided after every step; a robot "
        f"is flagged once its p-value falls to {flag_level:.2%}.",
        "",
        f"**{verdict}**",
        "",
        "| robot | behaviour | success | mean log p | lowest p-value | first flagged "
        "after step | flagged |",
        "|---|---|---|---|---|---|---|",
    ]
    for robot in range(scenario.n_robots):
        success = "yes" if run.success[robot] else ("no" if run.is_antagonist[robot] else "-")
        valid = np.isfinite(log_likelihood[robot])
        mean = f"{log_likelihood[robot, valid].mean():.2f}" if valid.any() else "-"
        p_values = decisions.p_values[robot]
        decided = np.isfinite(p_values)
        p_value = f"{p_values[decided].min():.3f}" if decided.any() else "-"
        first = decisions.first_flag_step[robot]
        lines.append(
            f"| {robot} | {run.behaviours[robot]} | {success} | {mean} | {p_value} "
            f"| {first if first >= 0 else '-'} | {'yes' if first >= 0 else 'no'} |"
        )
    lines += [
        "",
        "![the run: flagged robots as squares, arrows: actions the model expects](demo.png)",
        "",
    ]
    return "\n".join(lines)
