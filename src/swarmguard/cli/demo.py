"""``swarmguard demo``: one simulated swarm with an antagonist, drawn and reported."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from swarmguard.atomic import write_atomic
from swarmguard.behaviours import Normal, behaviour_from_name
from swarmguard.simulation import RunRecord, Scenario, SimulationConfig, random_polygon, simulate
from swarmguard.viz import save_run_figure

__all__ = ["run_demo"]


def run_demo(out: Path, antagonist: str, n_robots: int, seed: int) -> tuple[Path, Path]:
    """Simulate ``n_robots`` HERA robots, the last one an ``antagonist``; write
    ``out/demo.png`` and ``out/demo.md``.

    Returns:
        The figure's and the report's paths.
    """
    behaviour = behaviour_from_name(antagonist)
    rng = np.random.default_rng(seed)
    polygon = random_polygon(rng, n_robots)
    scenario = Scenario.sample(polygon, [Normal()] * (n_robots - 1) + [behaviour], seed=seed)
    run = simulate([scenario], SimulationConfig()).run(0)
    out.mkdir(parents=True, exist_ok=True)
    figure = save_run_figure(run, out / "demo.png")
    text = _report(run, seed)
    report = write_atomic(out / "demo.md", lambda handle: handle.write(text.encode()))
    return figure, report


def _report(run: RunRecord, seed: int) -> str:
    scenario = run.scenario
    lines = [
        "# swarmguard demo",
        "",
        f"{scenario.n_robots} HERA robots in a {scenario.polygon.n_vertices}-gon of "
        f"{scenario.polygon.area:.1f} m², seed {seed}: {run.n_steps} steps of "
        f"{run.config.communication_interval:g} s, "
        f"{'converged' if run.converged else 'stopped at the step limit'}.",
        "",
        "| robot | behaviour | label | start (m) | end, broadcast (m) | ROI (m) | success |",
        "|---|---|---|---|---|---|---|",
    ]
    for robot in range(scenario.n_robots):
        roi = scenario.rois[robot]
        roi_text = f"({roi[0]:.2f}, {roi[1]:.2f})" if np.all(np.isfinite(roi)) else "-"
        start, end = run.broadcast_positions[0, robot], run.broadcast_positions[-1, robot]
        success = "yes" if run.success[robot] else ("no" if run.is_antagonist[robot] else "-")
        lines.append(
            f"| {robot} | {run.behaviours[robot]} | {run.labels[robot]} "
            f"| ({start[0]:.2f}, {start[1]:.2f}) | ({end[0]:.2f}, {end[1]:.2f}) "
            f"| {roi_text} | {success} |"
        )
    lines += ["", "![the run](demo.png)", ""]
    return "\n".join(lines)
