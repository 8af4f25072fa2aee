"""``swarmguard demo``: one simulated swarm with an antagonist, run without and with the
detector in the loop excluding what it flags, drawn, animated and reported."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from swarmguard.atomic import write_atomic
from swarmguard.behaviours import behaviour_from_name
from swarmguard.detection import Decisions, Detector, OnlineDetector, sample_actions, score_run
from swarmguard.experiments.demo_story import DemoStory, load_demo_story
from swarmguard.geometry import coverage_cost
from swarmguard.pretrained import default_detector, default_detector_path, load_named_detector
from swarmguard.simulation import (
    RunRecord,
    Scenario,
    SimulationConfig,
    StepView,
    load_preset,
    simulate,
)
from swarmguard.simulation.presets import override_preset
from swarmguard.viz import plot_run, save_figure
from swarmguard.viz.animation import save_run_animation

__all__ = ["run_demo"]

#: The preset the demo's scenes come from: the countermeasure experiment's.
DEMO_PRESET = "sim"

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
    out: Path,
    antagonist: str,
    n_robots: int | None = None,
    seed: int | None = None,
    detector_path: str | None = None,
) -> tuple[Path, Path, Path]:
    """Simulate a swarm of the ``sim`` preset (``n_robots`` robots, or as many as it draws)
    with one ``antagonist`` twice: without and with the detector (the shipped one unless
    ``detector_path``) in the loop excluding the robots it flags. The scene is the one of
    scenario seed ``seed``; without a seed, the first scene of the countermeasure experiment
    in which that antagonist won its ROI without the countermeasure and lost it with it (see
    :mod:`swarmguard.experiments.demo_story`). Writes ``out/demo.png`` (both runs; flagged
    robots drawn as squares, arrows: actions the model expects at the last step),
    ``out/demo.gif`` (the run with the countermeasure, step by step) and ``out/demo.md``.

    Returns:
        The figure's, the report's and the animation's paths.
    """
    behaviour_from_name(antagonist)  # an unknown name fails here, before any work
    detector = default_detector() if detector_path is None else load_named_detector(detector_path)
    preset = load_preset(DEMO_PRESET)
    if n_robots is not None:
        preset = override_preset(preset, [f"robots=[{n_robots}, {n_robots}]"])
    choice = _choose_scene(antagonist, n_robots, seed)
    scenario = preset.sample(choice.scenario_seed, antagonists=(antagonist,))
    config = preset.simulation_config()
    run = simulate([scenario], config).run(0)
    vertices = scenario.polygon.vertices
    scores = score_run(detector.model, vertices, run.broadcast_positions)
    decisions = detector.decide(scores)
    guarded = _guarded_run(scenario, config, detector, run)
    sampled = sample_actions(
        detector.model,
        vertices,
        run.broadcast_positions[-2],
        _SAMPLED_ACTIONS,
        choice.scenario_seed,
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
        flag_level=detector.calibration.flag_level(scenario.n_robots),
        title=f"{antagonist} among {scenario.n_robots} robots, the countermeasure on",
    )
    story = _story_lines(choice, antagonist, detector_path)
    text = _report(run, choice, detector, decisions, scores.log_likelihood, guarded, story)
    report = write_atomic(out / "demo.md", lambda handle: handle.write(text.encode()))
    return figure, report, animation


@dataclass(frozen=True)
class _SceneChoice:
    """The demo's scene, and why it was chosen.

    Attributes:
        scenario_seed: the preset's scenario seed. scene: its index among the countermeasure
            experiment's scenes of the antagonist type (None: not one of them).
        story: what the experiment measured for the type (None: not measured).
    """

    scenario_seed: int
    scene: int | None
    story: DemoStory | None


def _choose_scene(antagonist: str, n_robots: int | None, seed: int | None) -> _SceneChoice:
    """The scene of ``seed``, or the first of the experiment's that tells the story."""
    story = load_demo_story()
    measured = story is not None and antagonist in story.kinds
    if seed is not None:
        return _SceneChoice(seed, None, story if measured else None)
    if not measured or story is None or n_robots is not None:
        return _SceneChoice(0, None, story if measured else None)
    scenes = story.kinds[antagonist].story_scenes
    scene = scenes[0] if scenes else 0
    return _SceneChoice(story.scene_seed(antagonist, scene), scene, story)


def _story_lines(choice: _SceneChoice, antagonist: str, detector_path: str | None) -> list[str]:
    """How often the countermeasure experiment saw this demo's story, and whether this scene
    is one of those: the sentences of one paragraph."""
    story = choice.story
    if story is None:
        return [f"The countermeasure experiment did not measure `{antagonist}` antagonists."]
    told = story.kinds[antagonist]
    holds = detector_path is None and story.holds_for(default_detector_path())
    lines = [
        f"How often this happens: in `swarmguard experiment countermeasure --detector "
        f"{story.detector}` (the `{story.preset}` preset, seed {story.seed}, {story.runs} "
        f"scenes per type), a {antagonist.replace('_', ' ')} antagonist won its ROI in "
        f"{told.won_without:.0%} of its scenes without the countermeasure and in "
        f"{told.won_with:.0%} with it: it won without and lost with in {told.story:.0%} "
        f"({len(told.story_scenes)} of {story.runs})."
    ]
    if choice.scene is not None:
        lines.append(
            f"This is scene {choice.scene} of them (scenario seed {choice.scenario_seed}), the "
            "first in which it won without the countermeasure and lost with it."
        )
    else:
        lines.append(
            f"This scene (scenario seed {choice.scenario_seed}) was not chosen from them; "
            "without --seed and --robots the demo shows the first that tells that story."
        )
    if not holds:
        lines.append(
            "Those figures were measured with the shipped `default` detector, not this one."
        )
    return lines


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
    choice: _SceneChoice,
    detector: Detector,
    decisions: Decisions,
    log_likelihood: np.ndarray,
    guarded: _Guarded,
    story: list[str],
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
        f"{scenario.polygon.area:.1f} m² (the `{DEMO_PRESET}` preset, scenario seed "
        f"{choice.scenario_seed}): {run.n_steps} steps of "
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
        "| robot | behaviour | its ROI | mean log p | lowest p-value | first flagged "
        "after step | flagged |",
        "|---|---|---|---|---|---|---|",
    ]
    for robot in range(scenario.n_robots):
        success = _outcome(run.success[robot]) if run.is_antagonist[robot] else "-"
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
    lines += ["", *_countermeasure_lines(run, guarded), "", " ".join(story), ""]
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

    return [
        "## With the countermeasure",
        "",
        "The same scenario again, the detector deciding after every step while the swarm "
        "moves and the swarm leaving the robots it flags out of its tessellation from the "
        "next step on. Excluded: " + (", ".join(excluded) or "none") + f" ({falsely} normal).",
        "",
        "| | antagonist | honest robots' coverage cost / honest robots alone |",
        "|---|---|---|",
        f"| without the countermeasure | {_outcome(bool(run.success[antagonists].any()))} "
        f"| {guarded.coverage_ratio_without:.3f} |",
        f"| with it | {_outcome(bool(guarded.run.success[antagonists].any()))} "
        f"| {guarded.coverage_ratio:.3f} |",
    ]


def _outcome(success: bool) -> str:
    return "won its ROI" if success else "did not get its ROI"
