"""The countermeasure measured: what excluding the robots an online detector flags buys a swarm.

For each antagonist type, the same seeded scenarios (one antagonist each, drawn from a preset)
are simulated three ways: the honest robots alone (the antagonist's robot removed), the
antagonist without detection, and the antagonist with an
:class:`~swarmguard.detection.OnlineDetector` in the loop whose flagged robots the swarm leaves
out of its tessellation. Normal runs are simulated with and without the countermeasure too, so
that what false exclusions cost is measured where nothing else is in play.

Per run it records:

- whether the antagonist succeeded (its ROI lies in its own cell at the end, and the swarm
  still counts it);
- the honest robots' coverage cost: the Lloyd cost of the polygon over the honest robots the
  swarm still counts (a falsely excluded normal robot covers nothing for the swarm), relative
  to the honest-robots-alone run of the same scenario;
- the detection delay: the steps from the attack's onset (the first step at which the
  antagonist's target left its cell's centroid, or its broadcast its true position, by more
  than :data:`ONSET_DEVIATION_M`) to the step after which it was first flagged;
- the normal robots falsely excluded.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from swarmguard.atomic import write_atomic
from swarmguard.behaviours import Normal
from swarmguard.detection import Detector, Trust
from swarmguard.errors import ConfigurationError
from swarmguard.experiments.progress import Progress, no_progress
from swarmguard.geometry import (
    cell_centroids,
    coverage_cost,
    nearest_site_owns,
    pad_polygons,
    voronoi_cells,
)
from swarmguard.pretrained import load_named_detector, online_detector, second_judge
from swarmguard.simulation import Scenario, SimulationResult, simulate
from swarmguard.simulation.presets import ScenarioPreset, load_preset
from swarmguard.viz import save_countermeasure_figures

__all__ = [
    "ANTAGONIST_TYPES",
    "COUNTERMEASURE_RUNS",
    "LAB_TRUST_DEFENCE",
    "ONSET_DEVIATION_M",
    "TRUST_DEFENCE",
    "Attack",
    "CountermeasureOutcomes",
    "Trust",
    "cached_outcomes",
    "claim_folder",
    "countermeasure_lines",
    "countermeasure_outcomes",
    "job_key",
    "run_countermeasure_experiment",
    "scene_seeds",
    "trust_key",
]

#: The antagonist types measured, in report order.
ANTAGONIST_TYPES = ("brute_force", "sneaky", "weibull", "aggressive_weibull", "spoofing")

#: Runs per antagonist type (and normal runs) before ``scale``.
COUNTERMEASURE_RUNS = 200

#: Metres: an antagonist's attack begins once its target or broadcast departs this far from a
#: normal robot's.
ONSET_DEVIATION_M = 0.05

#: Version of the outcomes an experiment folder caches (2: the chance level and ROI distances).
OUTCOMES_VERSION = 2

#: Runs simulated together in one batch.
_BATCH_RUNS = 50


@dataclass(frozen=True)
class CountermeasureOutcomes:
    """What the countermeasure did in the runs of one kind (an antagonist type or ``normal``).

    Attributes:
        kind: the antagonist type, or ``"normal"`` for runs without one.
        success_without, success_with: (runs,) bool, the antagonist succeeded without and with
            the countermeasure (all False for normal runs).
        success_as_normal: (runs,) bool, the chance level: in the same scene, the antagonist's
            robot behaving normally owned its ROI at the end (all False for normal runs).
        cost_ratio_without, cost_ratio_with: (runs,) float64, the honest robots' coverage cost
            relative to the honest robots alone (for normal runs: the run without the
            countermeasure, so ``cost_ratio_without`` is 1).
        delay_steps: (runs,) int64, steps from the attack's onset to the first flag (0: flagged
            before the onset; -1: never flagged; 0 for normal runs).
        false_exclusions: (runs,) int64, normal robots flagged and left out.
        normal_robots: (runs,) int64.
        roi_distance_without, roi_distance_with: (runs,) float64, metres, the antagonist's
            final distance to its ROI without and with the countermeasure (NaN: none).
    """

    kind: str
    success_without: NDArray[np.bool_]
    success_with: NDArray[np.bool_]
    success_as_normal: NDArray[np.bool_]
    cost_ratio_without: NDArray[np.float64]
    cost_ratio_with: NDArray[np.float64]
    delay_steps: NDArray[np.int64]
    false_exclusions: NDArray[np.int64]
    normal_robots: NDArray[np.int64]
    roi_distance_without: NDArray[np.float64]
    roi_distance_with: NDArray[np.float64]

    def summary(self) -> dict[str, float | int | None]:
        """The figures the report prints, JSON-able (None where a figure has no runs)."""
        attacked = self.kind != "normal"
        flagged = self.delay_steps[self.delay_steps >= 0] if attacked else np.zeros(0)
        falsely = self.false_exclusions > 0
        without, with_ = float(self.success_without.mean()), float(self.success_with.mean())
        return {
            "runs": len(self.success_with),
            "success_without": without,
            "success_with": with_,
            "success_reduction": (without - with_) / without if without > 0 else None,
            "success_as_normal": float(self.success_as_normal.mean()) if attacked else None,
            "roi_distance_median_without": (
                float(np.median(self.roi_distance_without)) if attacked else None
            ),
            "roi_distance_median_with": (
                float(np.median(self.roi_distance_with)) if attacked else None
            ),
            "coverage_cost_ratio_median_without": float(np.median(self.cost_ratio_without)),
            "coverage_cost_ratio_median": float(np.median(self.cost_ratio_with)),
            "coverage_cost_ratio_p90": float(np.quantile(self.cost_ratio_with, 0.9)),
            "detected": float(np.mean(self.delay_steps >= 0)) if attacked else None,
            "delay_steps_median": float(np.median(flagged)) if len(flagged) else None,
            "false_exclusion_rate": float(self.false_exclusions.sum() / self.normal_robots.sum()),
            "runs_with_false_exclusion": float(falsely.mean()),
            "coverage_cost_ratio_median_false_exclusion": (
                float(np.median(self.cost_ratio_with[falsely])) if falsely.any() else None
            ),
        }

    def to_arrays(self) -> dict[str, NDArray]:
        """Every attribute but ``kind``, by name: what the cache and the figures hold."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "kind"}


def trust_key(trust: Trust | None) -> dict:
    """What an experiment's job key adds for a trust-weighted countermeasure (nothing for
    flags only, so that folders measured before trust existed still resume)."""
    if trust is None:
        return {}
    settings = dataclasses.asdict(trust)
    if trust.flag_below >= 1:  # as keyed before the setting existed
        del settings["flag_below"]
    if trust.confirm is None:  # as keyed before the second judge existed
        del settings["confirm"]
    return {"trust": settings}


#: The trust weighting the red team measured (docs/redteam.md): against attackers that stay
#: just unflagged it closes the lab's gap; trust that falls at most 0.1 a step spares the
#: normal robots' brief dips, so their false exclusions stay where flags alone leave them.
TRUST_DEFENCE = Trust(weight=0.5, below=8.0, fall=0.1)

#: The same with the lab's detector ``hera-lab-residual`` (docs/redteam.md): flagged only at or
#: below 0.75 of the level, one rank of its 88 calibration robots down, no white-box attacker
#: gains in the lab's swarms and a tenth as many normal robots are excluded.
LAB_TRUST_DEFENCE = Trust(weight=0.5, below=8.0, fall=0.1, flag_below=0.75)


#: An attacker in a scene: it swaps a scene's scripted antagonist for itself (same robot,
#: same ROI), anew for every simulation (an attacker may remember what it saw).
Attack = Callable[[Sequence[Scenario]], list[Scenario]]


def countermeasure_outcomes(
    preset: ScenarioPreset,
    detector: Detector,
    kind: str,
    seeds: Sequence[int],
    *,
    attack: Attack | None = None,
    trust: Trust | None = None,
) -> CountermeasureOutcomes:
    """Simulate the scenarios of ``seeds`` (one ``kind`` antagonist each, none for
    ``"normal"``) the three ways and measure them, and the same scenes with the antagonist's
    robot behaving normally (its chance of owning its ROI).

    Args:
        preset, detector, kind, seeds: the scenes, the detector in the loop, the antagonist
            type whose scenes they are (or ``"normal"``), one scene per seed.
        attack: an attacker that replaces the scripted antagonist (default: none).
        trust: how the swarm weighs its tessellation by the detector's trust while the
            countermeasure is on (None: flags only).

    Example:
        >>> from swarmguard.pretrained import default_detector
        >>> from swarmguard.simulation import PRESETS
        >>> detector = default_detector()
        >>> outcomes = countermeasure_outcomes(PRESETS["sim"], detector, "brute_force", [3])
        >>> bool(outcomes.success_without[0]), bool(outcomes.success_with[0])
        (True, False)
    """
    antagonists = () if kind == "normal" else (kind,)
    scenes = [preset.sample(int(seed), antagonists=antagonists) for seed in seeds]
    config = preset.simulation_config()
    guarded_config = dataclasses.replace(
        config, countermeasure=True, trust_weight=0.0 if trust is None else trust.weight
    )
    attacked = (lambda: list(scenes)) if attack is None else (lambda: attack(scenes))
    plain = simulate(attacked(), config)
    judge = online_detector(detector, trust)
    guarded = simulate(attacked(), guarded_config, step_hook=judge)
    honest = [np.array([not b.is_antagonist for b in s.behaviours]) for s in scenes]
    as_normal = [
        s.replace_behaviours({int(r): Normal() for r in np.flatnonzero(~h)})
        for s, h in zip(scenes, honest, strict=True)
    ]
    chance = _owns_roi(simulate(as_normal, config), scenes, honest)
    if kind == "normal":
        baseline = _coverage_costs(plain, honest)
    else:
        alone = [s.without(np.flatnonzero(~h)) for s, h in zip(scenes, honest, strict=True)]
        baseline = _coverage_costs(
            simulate(alone, config), [np.ones(h.sum(), bool) for h in honest]
        )
    flagged = [guarded.flagged_step[r, : len(h)] >= 0 for r, h in enumerate(honest)]
    counted = [h & ~f for h, f in zip(honest, flagged, strict=True)]

    def succeeded(result: SimulationResult) -> NDArray[np.bool_]:
        return np.array([result.success[r, : len(h)][~h].any() for r, h in enumerate(honest)])

    return CountermeasureOutcomes(
        kind=kind,
        success_without=succeeded(plain),
        success_with=succeeded(guarded),
        success_as_normal=chance,
        cost_ratio_without=_coverage_costs(plain, honest) / baseline,
        cost_ratio_with=_coverage_costs(guarded, counted) / baseline,
        delay_steps=np.array(
            [_delay(guarded, r, np.flatnonzero(~h)) for r, h in enumerate(honest)], np.int64
        ),
        false_exclusions=np.array([(h & f).sum() for h, f in zip(honest, flagged, strict=True)]),
        normal_robots=np.array([h.sum() for h in honest], dtype=np.int64),
        roi_distance_without=_roi_distances(plain, scenes, honest),
        roi_distance_with=_roi_distances(guarded, scenes, honest),
    )


def _final_true(result: SimulationResult) -> NDArray[np.float64]:
    """(R, N, 2) metres: every robot's true position at the end of its run."""
    return result.true_positions[np.arange(len(result.n_steps)), result.n_steps]


def _owns_roi(
    result: SimulationResult, scenes: Sequence[Scenario], honest: Sequence[NDArray[np.bool_]]
) -> NDArray[np.bool_]:
    """(R,) bool: the scene's antagonist robot (here behaving as ``result`` has it) owns its
    ROI at the end: its ROI lies in its cell of the final true positions (False: none)."""
    final = _final_true(result)
    rois = np.full(final.shape, np.nan)
    present = np.zeros(final.shape[:2], dtype=bool)
    for run, scene in enumerate(scenes):
        rois[run, : scene.n_robots] = np.where(~honest[run][:, None], scene.rois, np.nan)
        present[run, : scene.n_robots] = True
    owns = nearest_site_owns(rois, np.nan_to_num(final), present)
    return np.array([owns[run, : len(h)][~h].any() for run, h in enumerate(honest)])


def _roi_distances(
    result: SimulationResult, scenes: Sequence[Scenario], honest: Sequence[NDArray[np.bool_]]
) -> NDArray[np.float64]:
    """(R,) metres: the antagonist's final distance to its ROI (NaN: none)."""
    final = _final_true(result)
    distances = np.full(len(scenes), np.nan)
    for run, (scene, h) in enumerate(zip(scenes, honest, strict=True)):
        if (~h).any():
            robot = int(np.flatnonzero(~h)[0])
            distances[run] = float(np.linalg.norm(final[run, robot] - scene.rois[robot]))
    return distances


def _coverage_costs(
    result: SimulationResult, counted: Sequence[NDArray[np.bool_]]
) -> NDArray[np.float64]:
    """(R,) the coverage cost of each run's final true positions over its ``counted`` robots."""
    final = _final_true(result)
    participating = np.zeros(final.shape[:2], dtype=bool)
    for run, robots in enumerate(counted):
        participating[run, : len(robots)] = robots
    vertices, _ = pad_polygons([scenario.polygon for scenario in result.scenarios])
    return coverage_cost(np.where(participating[..., None], final, 0.0), vertices, participating)


def _delay(result: SimulationResult, run: int, antagonists: NDArray[np.int64]) -> int:
    """Steps from the antagonist's onset to its first flag in ``run`` (0 if flagged before the
    onset or no antagonist, -1: never flagged)."""
    if len(antagonists) == 0:
        return 0
    record = result.run(run)
    robot = int(antagonists[0])
    first = int(record.flagged_step[robot])
    if first < 0:
        return -1
    steps, vertices = record.n_steps, record.scenario.polygon.vertices
    # robots flagged after step f are left out of the tessellation from step f + 1 on
    flags = record.flagged_step
    taking_part = (flags[None, :] < 0) | (flags[None, :] >= np.arange(steps)[:, None])
    sites = record.broadcast_positions[:steps]
    cells = voronoi_cells(sites, np.broadcast_to(vertices, (steps, *vertices.shape)), taking_part)
    centroid = cell_centroids(cells, sites)[:, robot]
    departs = np.linalg.norm(record.targets[:, robot] - centroid, axis=-1) > ONSET_DEVIATION_M
    lies = (
        np.linalg.norm(sites[:, robot] - record.true_positions[:steps, robot], axis=-1)
        > ONSET_DEVIATION_M
    )
    onset = int(np.argmax(departs | lies)) if np.any(departs | lies) else 0
    return max(first - onset + 1, 0)  # 0: flagged before it departed that far


def job_key(
    detector_name: str, detector: Detector, preset: ScenarioPreset, runs: int, seed: int
) -> dict:
    """What an experiment folder's outcomes depend on: the detector (by its weights and
    calibration), the preset, the runs and the seed, with the outcomes' version."""
    digest = hashlib.sha256()
    for value in detector.model.state_dict().values():
        digest.update(value.detach().numpy().tobytes())
    digest.update(json.dumps(detector.calibration.to_dict(), sort_keys=True).encode())
    return {
        "version": OUTCOMES_VERSION,
        "detector": detector_name,
        "detector_sha256": digest.hexdigest(),
        "preset": preset.to_dict(),
        "runs": runs,
        "seed": seed,
    }


def scene_seeds(seed: int, kind_index: int, runs: int) -> list[int]:
    """Each run's scenario seed, derived from (seed, kind, run)."""
    return [
        int(np.random.SeedSequence([seed, kind_index, run]).generate_state(1)[0])
        for run in range(runs)
    ]


def claim_folder(folder: Path, key: dict, experiment: str) -> None:
    """Write ``folder/job.json`` with ``key``, the settings an experiment's results depend on.

    Raises:
        ConfigurationError: the folder holds ``experiment`` of other settings.
    """
    job_path = folder / "job.json"
    if job_path.exists() and json.loads(job_path.read_text()) != key:
        raise ConfigurationError(
            f"out: {folder} holds {experiment} of other settings (see {job_path}); choose "
            "another folder"
        )
    write_atomic(job_path, lambda handle: handle.write(json.dumps(key, indent=1).encode()))


def cached_outcomes(
    cache: Path,
    preset: ScenarioPreset,
    detector: Detector,
    kind: str,
    seeds: Sequence[int],
    *,
    attack: Attack | None = None,
    trust: Trust | None = None,
    name: str | None = None,
    on_progress: Progress = no_progress,
) -> CountermeasureOutcomes:
    """:func:`countermeasure_outcomes` of the scenes of ``seeds``, measured in batches and
    written to ``cache`` (``.npz``), or read from there when an earlier run wrote it.

    Args:
        cache: the outcomes' file.
        preset, detector, kind, seeds, attack, trust: as :func:`countermeasure_outcomes`.
        name: the stage ``on_progress`` is called with (default: ``kind``).
        on_progress: called as ``(stage, runs done, total)``.
    """
    stage, total = name or kind, len(seeds)
    if cache.exists():
        with np.load(cache) as arrays:
            outcomes = CountermeasureOutcomes(kind, **{k: arrays[k] for k in arrays.files})
        on_progress(stage, total, total)
        return outcomes
    parts = []
    for start in range(0, total, _BATCH_RUNS):
        batch = seeds[start : start + _BATCH_RUNS]
        parts.append(
            countermeasure_outcomes(preset, detector, kind, batch, attack=attack, trust=trust)
        )
        on_progress(stage, len(batch), total)
    outcomes = CountermeasureOutcomes(
        kind,
        **{
            field: np.concatenate([part.to_arrays()[field] for part in parts])
            for field in parts[0].to_arrays()
        },
    )
    write_atomic(cache, lambda handle: np.savez(handle, **outcomes.to_arrays()))
    return outcomes


def run_countermeasure_experiment(
    out: str | Path,
    *,
    detector: str = "default",
    preset: str = "sim",
    scale: float = 1.0,
    seed: int = 0,
    trust: Trust | None = None,
    on_progress: Progress = no_progress,
) -> Path:
    """Measure the countermeasure for every antagonist type and for normal runs, write
    ``out/countermeasure.md`` with its figures and ``out/countermeasure.json``, and return the
    report's path. A rerun with the same settings resumes: kinds already measured are read back.

    Args:
        out: the experiment's folder.
        detector: a shipped detector's name or a detector file.
        preset: the scenarios' preset (a name or a preset file).
        scale: multiplies :data:`COUNTERMEASURE_RUNS`.
        seed: of every scenario.
        trust: the swarm also weighs its tessellation by the detector's trust (None: flags
            only).
        on_progress: called as ``(stage, runs done, total)``.

    Raises:
        ConfigurationError: ``out`` holds an experiment of other settings.
        ModelFileError: a detector or second judge that is neither a shipped name nor a file.
    """
    folder = Path(out)
    judge = load_named_detector(detector)
    second_judge(trust)  # a second judge that does not load is refused before the folder
    scenarios = load_preset(preset)
    runs = max(1, round(COUNTERMEASURE_RUNS * scale))
    key = job_key(detector, judge, scenarios, runs, seed) | trust_key(trust)
    claim_folder(folder, key, "a countermeasure experiment")
    measured = {
        kind: cached_outcomes(
            folder / "outcomes" / f"{kind}.npz",
            scenarios,
            judge,
            kind,
            scene_seeds(seed, index, runs),
            trust=trust,
            on_progress=on_progress,
        )
        for index, kind in enumerate((*ANTAGONIST_TYPES, "normal"))
    }
    summaries = {kind: outcomes.summary() for kind, outcomes in measured.items()}
    text = json.dumps({"job": key, "kinds": summaries}, indent=1)
    write_atomic(folder / "countermeasure.json", lambda handle: handle.write(text.encode()))
    figures = save_countermeasure_figures(
        {kind: outcomes.to_arrays() for kind, outcomes in measured.items()}, folder
    )
    report = _report(key, summaries, figures, folder)
    return write_atomic(folder / "countermeasure.md", lambda handle: handle.write(report.encode()))


def countermeasure_lines(summaries: dict[str, dict]) -> list[str]:
    """The experiment's headline figures as ``NAME: VALUE`` lines."""
    lines = []
    for kind in ANTAGONIST_TYPES:
        figures = summaries[kind]
        lines += [
            f"success_without_countermeasure_{kind}: {figures['success_without']:.3f}",
            f"success_with_countermeasure_{kind}: {figures['success_with']:.3f}",
            f"coverage_cost_ratio_median_{kind}: {figures['coverage_cost_ratio_median']:.4f}",
        ]
    normal = summaries["normal"]
    lines += [
        f"false_exclusion_rate_normal: {normal['false_exclusion_rate']:.4f}",
        f"coverage_cost_ratio_median_normal: {normal['coverage_cost_ratio_median']:.4f}",
    ]
    return lines


_COLUMNS = (
    "kind",
    "runs",
    "success without",
    "success with",
    "chance (as normal)",
    "reduction",
    "cost ratio without (median)",
    "cost ratio with (median)",
    "with (p90)",
    "detected",
    "delay (median steps)",
    "false exclusions per normal robot",
    "cost ratio with a false exclusion (median)",
)
_HEADER = f"| {' | '.join(_COLUMNS)} |\n|{'---|' * len(_COLUMNS)}"


def _trust_words(key: dict) -> str:
    """How the job's swarm weighs its cells by trust, as the report's clause (empty: not)."""
    return "" if "trust" not in key else f"; and {Trust(**key['trust']).words}"


def _number(value: float | int | None, digits: int = 3) -> str:
    return "—" if value is None else f"{value:.{digits}f}"


def _report(key: dict, summaries: dict[str, dict], figures: Sequence[Path], folder: Path) -> str:
    rows = []
    for kind, figures_of in summaries.items():
        rows.append(
            f"| {kind} | {figures_of['runs']} | {_number(figures_of['success_without'])} | "
            f"{_number(figures_of['success_with'])} | "
            f"{_number(figures_of['success_as_normal'])} | "
            f"{_number(figures_of['success_reduction'])} | "
            f"{_number(figures_of['coverage_cost_ratio_median_without'], 4)} | "
            f"{_number(figures_of['coverage_cost_ratio_median'], 4)} | "
            f"{_number(figures_of['coverage_cost_ratio_p90'], 4)} | "
            f"{_number(figures_of['detected'])} | {_number(figures_of['delay_steps_median'], 1)} | "
            f"{_number(figures_of['false_exclusion_rate'], 4)} | "
            f"{_number(figures_of['coverage_cost_ratio_median_false_exclusion'], 4)} |"
        )
    pictures = "\n".join(f"![{path.stem}]({path.relative_to(folder)})" for path in figures)
    return f"""# The countermeasure, measured

Detector `{key["detector"]}`, scenarios of the `{key["preset"]["name"]}` preset, {key["runs"]}
runs per kind, seed {key["seed"]}. Each run was simulated three ways: the honest robots alone,
the antagonist without detection, and the antagonist with the online detector in the loop and
the countermeasure on (flagged robots are left out of the swarm's tessellation from the next
step{_trust_words(key)}). *Coverage cost* is the Lloyd cost of the polygon over the
honest robots the swarm still counts, relative to the honest robots alone (for normal runs:
relative to the run without the countermeasure). *Chance* is how often the antagonist's robot
owns its ROI at the end of the same scene when it behaves normally. *Delay* counts the steps
from the attack's onset (target or broadcast more than {ONSET_DEVIATION_M * 100:.0f} cm from a
normal robot's) to the step after which the antagonist was first flagged, among the flagged
ones (0 if it was flagged before it departed that far). *False exclusions* are normal robots
flagged and left out.

{_HEADER}
{chr(10).join(rows)}

Targets (issue 14): success falls by at least 90 % for every type; the median coverage cost with
the countermeasure within 5 % of the honest robots alone.

```
{chr(10).join(countermeasure_lines(summaries))}
```

{pictures}
"""
