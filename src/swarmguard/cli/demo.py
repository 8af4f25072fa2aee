"""``swarmguard demo``: one simulated swarm with an antagonist, run without and with the
detector in the loop excluding what it flags, drawn, animated and reported."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from swarmguard.atomic import write_atomic
from swarmguard.behaviours import Normal, behaviour_from_name
from swarmguard.detection import Decisions, Detector, OnlineDetector, sample_actions, score_run
from swarmguard.geometry import coverage_cost
from swarmguard.pretrained import default_detector, load_named_detector
from swarmguard.simulation import (
    RunRecord,
    Scenario,
    SimulationConfig,
    StepView,
    random_polygon,
    simulate,
)
from swarmguard.viz import plot_run, save_figure
from swarmguard.viz.animation import save_run_animation

__all__ = ["run_demo"]

#: Actions drawn from the model per robot for the figure's arrows.
_SAMPLED_ACTIONS = 30


@dataclass(frozen=True)
class _Guarded:
    """The run with the detector in the loop and the countermeasure on."""

    run: RunRecord
    p_values: NDArray[np.float64]  # (N, T), after each action
    excluded: NDArray[np.bool_]  # (T + 1, N), left out of the tessellation at each boundary
    coverage_ratio: float  # honest robots' coverage cost / the honest robots alone
    coverage_ratio_without: float


def run_demo(
    out: Path, antagonist: str, n_robots: int, seed: int, detector_path: str | None = None
) -> tuple[Path, Path, Path]:
    """Simulate ``n_robots`` HERA robots, the last one an ``antagonist``, twice: without and
    with the detector (the shipped one unless ``detector_path``) in the loop excluding the
    robots it flags. Writes ``out/demo.png`` (both runs; flagged robots drawn as squares,
    arrows: actions the model expects at the last step), ``out/demo.gif`` (the run with the
    countermeasure, step by step) and ``out/demo.md``.

    Returns:
        The figure's, the report's and the animation's paths.
    """
    behaviour = behaviour_from_name(antagonist)
    detector = default_detector() if detector_path is None else load_named_detector(detector_path)
    rng = np.random.default_rng(seed)
    polygon = random_polygon(rng, n_robots)
    scenario = Scenario.sample(polygon, [Normal()] * (n_robots - 1) + [behaviour], seed=seed)
    config = SimulationConfig()
    run = simulate([scenario], config).run(0)
    vertices = scenario.polygon.vertices
    scores = score_run(detector.model, vertices, run.broadcast_positions)
    decisions = detector.decide(scores)
    guarded = _guarded_run(scenario, config, detector, run)
    sampled = sample_actions(
        detector.model, vertices, run.broadcast_positions[-2], _SAMPLED_ACTIONS, seed
    )
    out.mkdir(parents=True, exist_ok=True)
    figure = _save_figure(run, decisions, guarded, sampled, out / "demo.png")
    animation = save_run_animation(
        out / "demo.gif",
        vertices,
        guarded.run.broadcast_positions,
        guarded.run.behaviours,
        scenario.rois,
        true=guarded.run.true_positions,
        p_values=guarded.p_values,
        first_flag_step=guarded.run.flagged_step,
        excluded=guarded.excluded,
        flag_level=detector.calibration.flag_level(n_robots),
        title=f"{antagonist} among {n_robots} robots, the countermeasure on",
    )
    text = _report(run, seed, detector, decisions, scores.log_likelihood, guarded)
    report = write_atomic(out / "demo.md", lambda handle: handle.write(text.encode()))
    return figure, report, animation


def _guarded_run(
    scenario: Scenario, config: SimulationConfig, detector: Detector, plain: RunRecord
) -> _Guarded:
    """Simulate ``scenario`` with an online detector in the loop and the countermeasure on."""
    online = OnlineDetector(detector)
    p_values = []

    def hook(view: StepView) -> NDArray[np.bool_]:
        flags = online(view)
        p_values.append(online.latest[0].p_values)
        return flags

    run = simulate([scenario], replace(config, countermeasure=True), step_hook=hook).run(0)
    first = run.flagged_step
    boundary = np.arange(run.n_steps + 1)[:, None]
    excluded = (first >= 0) & (first < boundary)
    honest = ~run.is_antagonist
    alone = simulate([scenario.without(np.flatnonzero(~honest))], config).run(0)
    vertices = scenario.polygon.vertices

    def cost(positions: NDArray[np.float64], counted: NDArray[np.bool_]) -> float:
        return float(coverage_cost(positions[None], vertices, counted[None])[0])

    baseline = cost(alone.true_positions[-1], np.ones(honest.sum(), bool))
    return _Guarded(
        run=run,
        p_values=np.stack(p_values, axis=1),
        excluded=excluded,
        coverage_ratio=cost(run.true_positions[-1], honest & (first < 0)) / baseline,
        coverage_ratio_without=cost(plain.true_positions[-1], honest) / baseline,
    )


def _save_figure(
    run: RunRecord,
    decisions: Decisions,
    guarded: _Guarded,
    sampled: NDArray[np.float64],
    path: Path,
) -> Path:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 5.6))
    left, right = fig.subplots(1, 2)
    plot_run(run, left, flagged=decisions.ever, sampled_actions=sampled)
    left.set_title(f"without the countermeasure: {left.get_title()}", fontsize=9)
    plot_run(guarded.run, right, flagged=guarded.run.flagged_step >= 0)
    right.set_title(f"flagged robots excluded: {right.get_title()}", fontsize=9)
    return save_figure(fig, path)


def _report(
    run: RunRecord,
    seed: int,
    detector: Detector,
    decisions: Decisions,
    log_likelihood: np.ndarray,
    guarded: _Guarded,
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
    flag_level = calibration.flag_level(scenario.n_robots)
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
    lines += ["", *_countermeasure_lines(run, guarded), ""]
    lines += [
        "![both runs: flagged robots as squares, arrows: actions the model expects](demo.png)",
        "",
        "![the run with the countermeasure, step by step](demo.gif)",
        "",
    ]
    return "\n".join(lines)


def _countermeasure_lines(run: RunRecord, guarded: _Guarded) -> list[str]:
    """What the countermeasure did, as a paragraph and a line each for the two runs."""
    first = guarded.run.flagged_step
    antagonists = np.flatnonzero(run.is_antagonist)
    excluded = [f"robot {r} after step {first[r]}" for r in np.flatnonzero(first >= 0)]
    falsely = int(np.sum(first[~run.is_antagonist] >= 0))

    def outcome(success: bool) -> str:
        return "got its ROI" if success else "did not get its ROI"

    return [
        "## With the countermeasure",
        "",
        "The same scenario again, the detector deciding after every step while the swarm "
        "moves and the swarm leaving the robots it flags out of its tessellation from the "
        "next step on. Excluded: " + (", ".join(excluded) or "none") + f" ({falsely} normal).",
        "",
        "| | antagonist | honest robots' coverage cost / honest robots alone |",
        "|---|---|---|",
        f"| without the countermeasure | {outcome(bool(run.success[antagonists].any()))} "
        f"| {guarded.coverage_ratio_without:.3f} |",
        f"| with it | {outcome(bool(guarded.run.success[antagonists].any()))} "
        f"| {guarded.coverage_ratio:.3f} |",
    ]
