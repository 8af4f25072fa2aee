"""The red team measured: what antagonists who know the detector still win.

Every attacker is measured as the countermeasure experiment measures the scripted ones
(:func:`~swarmguard.experiments.countermeasure.countermeasure_outcomes`): the same seeded
scenes without detection, with the judge (an :class:`~swarmguard.detection.OnlineDetector`)
in the loop and the countermeasure on, and with the antagonist's robot behaving normally —
its chance of owning its ROI, against which success counts. The attackers:

- the five scripted antagonists of the paper, in their own scenes;
- ``evasive_<criterion>_m<margin>``: an :class:`~swarmguard.behaviours.Evasive` antagonist
  that knows the judge itself (model, criterion, calibration, and the trust defence's lower
  bar and second judge: white-box), for each margin;
- ``evasive_mean_m<margin>``: one that knows the judge's model, but evades the mean criterion
  (calibrated on simulated normal runs of the scenes' preset) while the judge's criterion
  decides;
- ``evasive_greybox_m<margin>``: one that knows only another detector, trained on
  simulation of its own (grey-box);
- ``evasive_spoofer``: an :class:`~swarmguard.behaviours.EvasiveSpoofer`, which drives to its
  ROI while it claims the motion the judge finds least suspicious, in the scripted spoofer's
  scenes.

The other evasive attackers take the Weibull antagonist's scenes (its ROI within reach of its
start), so their chance level is the Weibull antagonist's.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarmguard.atomic import write_atomic
from swarmguard.behaviours import Evasive, EvasiveSpoofer
from swarmguard.data import read_dataset
from swarmguard.detection import Detector, calibrate_detector
from swarmguard.errors import ConfigurationError
from swarmguard.evaluation import paired_difference_interval
from swarmguard.experiments.countermeasure import (
    ANTAGONIST_TYPES,
    Attack,
    CountermeasureOutcomes,
    Trust,
    cached_outcomes,
    claim_folder,
    job_key,
    scene_seeds,
    trust_key,
)
from swarmguard.experiments.progress import Progress, no_progress
from swarmguard.pretrained import load_named_detector, second_judge
from swarmguard.redteam import DetectorGuard
from swarmguard.simulation import Scenario
from swarmguard.simulation.generate import DatasetJob, generate_dataset
from swarmguard.simulation.presets import ScenarioPreset, load_preset
from swarmguard.viz import save_redteam_frontier

__all__ = [
    "EVASIVE_SCENES",
    "REDTEAM_LATE_MARGINS",
    "REDTEAM_MARGINS",
    "REDTEAM_RUNS",
    "Attacker",
    "redteam_attackers",
    "redteam_lines",
    "run_redteam_experiment",
]

#: Runs per attacker before ``scale``.
REDTEAM_RUNS = 100

#: The white-box attackers' margins; the others take the first. The trust defence
#: (:data:`~swarmguard.experiments.countermeasure.TRUST_DEFENCE`) lets robots alone from 8
#: times the flag level up, so the last margin is the attacker it does not touch.
REDTEAM_MARGINS = (1.0, 1.5, 2.0, 4.0, 8.0)

#: The late spenders' margins once the swarm settled: each keeps the largest of
#: :data:`REDTEAM_MARGINS` (its trust whole) until every other robot stopped, then spends its
#: margin in the run's last steps, where a trust that falls at most 0.1 a step cannot take much
#: ground back in time.
REDTEAM_LATE_MARGINS = (1.5, 2.0)

#: The scripted antagonist whose scenes the evasive attackers take.
EVASIVE_SCENES = "weibull"

#: Simulated normal runs the mean-criterion attacker calibrates its criterion on, before
#: ``scale`` (at least 50).
_MEAN_CALIBRATION_RUNS = 200


@dataclass(frozen=True)
class Attacker:
    """One attacker of the experiment.

    Attributes:
        name: as the report and the printed lines name it.
        scenes: the antagonist type whose scenes it takes.
        knows: what it knows of the judge, in words.
        guard: the detector it evades (None: a scripted antagonist).
        margin: its margin (None: scripted, or a spoofer, which needs none).
        spoofs: an :class:`~swarmguard.behaviours.EvasiveSpoofer` rather than an
            :class:`~swarmguard.behaviours.Evasive` antagonist.
        flag_below: the multiple of its guard's flag level at which it is flagged (the
            judge's, for those that know it; see :class:`~swarmguard.redteam.DetectorGuard`).
        late_margin: a late spender's margin once the swarm settles (it keeps ``margin``
            until then; see :class:`~swarmguard.behaviours.Evasive`); None: not one.
        settled_m: metres per axis, the others' steps a late spender takes for settling.
        confirm: the judge's second judge, which flags a robot between ``flag_below`` times
            the level and the level (see :class:`~swarmguard.redteam.DetectorGuard`); None:
            none, or not known.
    """

    name: str
    scenes: str
    knows: str
    guard: Detector | None = None
    margin: float | None = None
    spoofs: bool = False
    flag_below: float = 1.0
    late_margin: float | None = None
    settled_m: float = 0.1
    confirm: Detector | None = None

    def attack(self, seed: int) -> Attack | None:
        """What replaces the scripted antagonist in each simulation (None: nothing)."""
        if self.guard is None:
            return None
        detector, margin = self.guard, float(self.margin or 1.0)

        def attack(scenes: Sequence[Scenario]) -> list[Scenario]:
            guard = DetectorGuard(
                detector,
                margin=margin,
                seed=seed,
                flag_below=self.flag_below,
                confirm=self.confirm,
            )
            evasive = (
                EvasiveSpoofer(guard)
                if self.spoofs
                else Evasive(guard, late_margin=self.late_margin, settled_m=self.settled_m)
            )
            return [
                scene.replace_behaviours(
                    {i: evasive for i, b in enumerate(scene.behaviours) if b.is_antagonist}
                )
                for scene in scenes
            ]

        return attack


def redteam_attackers(
    judge: Detector,
    *,
    margins: Sequence[float] = REDTEAM_MARGINS,
    mean_guard: Detector | None = None,
    grey_box: tuple[str, Detector] | None = None,
    flag_below: float = 1.0,
    late_margins: Sequence[float] = REDTEAM_LATE_MARGINS,
    settled_m: float = 0.1,
    confirm: Detector | None = None,
) -> list[Attacker]:
    """The experiment's attackers, in report order.

    Args:
        judge: the detector in the loop.
        margins: the white-box margins (the other evasive attackers take the first).
        mean_guard: the judge's model under the mean criterion (None: no such attacker).
        grey_box: the name and detector a grey-box attacker knows (None: none).
        flag_below: the multiple of the judge's flag level it flags at (``Trust.flag_below``),
            which the attackers that know the judge know too.
        late_margins: the late spenders' margins once the swarm settles (each keeps the
            largest white-box margin until then).
        settled_m: metres per axis, the others' steps the late spenders take for settling
            (about twice the scenes' convergence threshold).
        confirm: the judge's second judge (``Trust.confirm``), which the attackers that know
            the judge know too.

    Example:
        >>> from swarmguard.pretrained import default_detector
        >>> [a.name for a in redteam_attackers(default_detector(), margins=[1, 2])][-3:]
        ['evasive_late_joint_m1.5', 'evasive_late_joint_m2', 'evasive_spoofer']
    """
    if not margins:
        raise ConfigurationError("margins: give at least one margin")
    criterion = judge.calibration.criterion.name
    the_judge = "the judge" if confirm is None else "the judge and its second judge"
    attackers = [Attacker(kind, kind, "scripted") for kind in ANTAGONIST_TYPES]
    attackers += [
        Attacker(
            f"evasive_{criterion}_m{m:g}",
            EVASIVE_SCENES,
            the_judge,
            judge,
            float(m),
            flag_below=flag_below,
            confirm=confirm,
        )
        for m in margins
    ]
    patient = float(max(margins))
    attackers += [
        Attacker(
            f"evasive_late_{criterion}_m{m:g}",
            EVASIVE_SCENES,
            f"{the_judge}; margin {patient:g} until the swarm settles",
            judge,
            patient,
            flag_below=flag_below,
            late_margin=float(m),
            settled_m=settled_m,
            confirm=confirm,
        )
        for m in late_margins
    ]
    first = float(margins[0])
    if mean_guard is not None:
        knows = "the judge's model, the mean criterion"
        attackers.append(
            Attacker(f"evasive_mean_m{first:g}", EVASIVE_SCENES, knows, mean_guard, first)
        )
    if grey_box is not None:
        name, detector = grey_box
        attackers.append(
            Attacker(f"evasive_greybox_m{first:g}", EVASIVE_SCENES, f"`{name}`", detector, first)
        )
    attackers.append(
        Attacker(
            "evasive_spoofer",
            "spoofing",
            the_judge,
            judge,
            spoofs=True,
            flag_below=flag_below,
            confirm=confirm,
        )
    )
    return attackers


def _mean_guard(
    judge: Detector, preset: ScenarioPreset, folder: Path, runs: int, seed: int
) -> Detector:
    """The judge's model with the mean criterion, calibrated at the judge's rate on ``runs``
    simulated normal runs of ``preset`` (kept under ``folder``, so a rerun reads them back)."""
    job = DatasetJob(runs=runs, preset=preset, seed=seed)
    data = read_dataset(generate_dataset(folder, job, workers=1))
    return calibrate_detector(
        judge.model,
        judge.model_metadata,
        data,
        criterion="mean",
        fpr=judge.calibration.fpr,
        mode=judge.calibration.mode,
        allow_training_data=True,
    )


def run_redteam_experiment(
    out: str | Path,
    *,
    detector: str = "default",
    preset: str = "sim",
    scale: float = 1.0,
    seed: int = 0,
    margins: Sequence[float] = REDTEAM_MARGINS,
    grey_box: str | None = "paper-scenes",
    trust: Trust | None = None,
    on_progress: Progress = no_progress,
) -> Path:
    """Measure every attacker of :func:`redteam_attackers`, write ``out/redteam.md`` with a
    frontier figure and ``out/redteam.json``, and return the report's path. A rerun with the
    same settings resumes: attackers already measured are read back.

    Args:
        out: the experiment's folder.
        detector: the judge: a shipped detector's name or a detector file.
        preset: the scenes' preset (a name or a preset file).
        scale: multiplies :data:`REDTEAM_RUNS`.
        seed: of every scene and attacker.
        margins: the white-box attackers' margins.
        grey_box: the detector the grey-box attacker knows (a shipped name or a file; None:
            no grey-box attacker; the judge's own name is refused).
        trust: the swarm also weighs its tessellation by the judge's trust
            (:data:`~swarmguard.experiments.countermeasure.TRUST_DEFENCE`, say; None: flags
            only).
        on_progress: called as ``(stage, runs done, total)``.

    Raises:
        ConfigurationError: ``out`` holds an experiment of other settings, or the grey box is
            the judge.
        ModelFileError: a detector or second judge that is neither a shipped name nor a file.
    """
    folder = Path(out)
    judge = load_named_detector(detector)
    confirm = second_judge(trust)  # refused before the folder is claimed if it does not load
    scenes = load_preset(preset)
    runs = max(1, round(REDTEAM_RUNS * scale))
    if grey_box is not None and grey_box == detector:
        raise ConfigurationError(
            f"grey_box: {grey_box!r} is the judge itself; a grey-box attacker knows another "
            "detector (the white-box ones know the judge)"
        )
    key = (
        job_key(detector, judge, scenes, runs, seed)
        | {
            "margins": [float(m) for m in margins],
            "grey_box": grey_box,
        }
        | trust_key(trust)
    )
    claim_folder(folder, key, "a red-team experiment")
    attackers = redteam_attackers(
        judge,
        margins=margins,
        mean_guard=_mean_guard(
            judge,
            scenes,
            folder / "mean-calibration",
            max(50, round(_MEAN_CALIBRATION_RUNS * scale)),
            seed,
        ),
        grey_box=None if grey_box is None else (grey_box, load_named_detector(grey_box)),
        flag_below=1.0 if trust is None else trust.flag_below,
        settled_m=2 * scenes.simulation_config().convergence_threshold,
        confirm=confirm,
    )
    measured = {
        attacker.name: cached_outcomes(
            folder / "outcomes" / f"{attacker.name}.npz",
            scenes,
            judge,
            attacker.scenes,
            scene_seeds(seed, ANTAGONIST_TYPES.index(attacker.scenes), runs),
            attack=attacker.attack(seed),
            trust=trust,
            name=attacker.name,
            on_progress=on_progress,
        )
        for attacker in attackers
    }
    summaries = {
        name: outcomes.summary() | _gain(outcomes, seed) for name, outcomes in measured.items()
    }
    facts = {  # a late spender's margin is the one it spends
        a.name: {"scenes": a.scenes, "knows": a.knows, "margin": a.late_margin or a.margin}
        for a in attackers
    }
    text = json.dumps({"job": key, "attackers": facts, "summaries": summaries}, indent=1)
    write_atomic(folder / "redteam.json", lambda handle: handle.write(text.encode()))
    figure = save_redteam_frontier(summaries, facts, folder / "figures" / "frontier.png")
    report = _report(key, facts, summaries, figure.relative_to(folder))
    return write_atomic(folder / "redteam.md", lambda handle: handle.write(report.encode()))


def _gain(outcomes: CountermeasureOutcomes, seed: int) -> dict[str, float]:
    """The success with the countermeasure over chance, with its 95 % interval: scenes are
    drawn whole, so the luck an attacker shares with its robot behaving normally cancels."""
    value, low, high = paired_difference_interval(
        outcomes.success_with, outcomes.success_as_normal, np.random.default_rng(seed)
    )
    return {"gain": value, "gain_low": low, "gain_high": high}


def redteam_lines(facts: dict[str, dict], summaries: dict[str, dict]) -> list[str]:
    """The experiment's headline figures as ``NAME: VALUE`` lines: per attacker its success
    with the countermeasure and its detection rate, and the chance level of the evasive
    attackers' scenes (and, per scripted type, of its own)."""
    lines = []
    for name, figures in summaries.items():
        lines += [
            f"redteam_success_with_countermeasure_{name}: {figures['success_with']:.3f}",
            f"redteam_detected_{name}: {figures['detected']:.3f}",
        ]
    for name, figures in summaries.items():
        if facts[name]["knows"] == "scripted":
            lines.append(f"redteam_success_as_normal_{name}: {figures['success_as_normal']:.3f}")
    evasive = [n for n, f in facts.items() if f["knows"] != "scripted" and f["margin"]]
    if evasive:
        lines.append(f"redteam_success_as_normal: {summaries[evasive[0]]['success_as_normal']:.3f}")
    return lines


def _countermeasure_words(key: dict) -> str:
    flags = "flagged robots are left out of the tessellation from the next step"
    return flags if "trust" not in key else f"{flags}; and {Trust(**key['trust']).words}"


def _number(value: float | None, digits: int = 3) -> str:
    return "—" if value is None else f"{value:.{digits}f}"


def _report(key: dict, facts: dict[str, dict], summaries: dict[str, dict], figure: Path) -> str:
    header = (
        "| attacker | knows | scenes | runs | success without | success with | chance (as normal) "
        "| gain with (points, 95 % interval) | detected | delay (median steps) "
        "| ROI distance with (median m) "
        "| cost ratio with (median) | false exclusions per normal robot |\n"
        f"|{'---|' * 13}"
    )
    rows = []
    for name, f in summaries.items():
        rows.append(
            f"| {name} | {facts[name]['knows']} | {facts[name]['scenes']} | {f['runs']} | "
            f"{_number(f['success_without'])} | {_number(f['success_with'])} | "
            f"{_number(f['success_as_normal'])} | {100 * f['gain']:+.0f} "
            f"[{100 * f['gain_low']:+.0f}, {100 * f['gain_high']:+.0f}] | "
            f"{_number(f['detected'])} | "
            f"{_number(f['delay_steps_median'], 1)} | "
            f"{_number(f['roi_distance_median_with'], 2)} | "
            f"{_number(f['coverage_cost_ratio_median'], 4)} | "
            f"{_number(f['false_exclusion_rate'], 4)} |"
        )
    return f"""# The red team, measured

Judge `{key["detector"]}`, scenes of the `{key["preset"]["name"]}` preset, {key["runs"]} runs per
attacker, seed {key["seed"]}. Each scene was simulated without detection, with the judge in the
loop and the countermeasure on ({_countermeasure_words(key)}), and with the antagonist's
robot behaving normally: *chance* is how often it then owns its ROI at the end. *Gain* is the
success with the countermeasure minus chance, with a 95 % interval from drawing whole scenes
(the two are paired). Evasive attackers choose, every step, the candidate action (the model's
samples, steps towards the ROI and blends of the two) that ends nearest their ROI while the
detector they know would not flag them with their margin: their p-value stays at least the
margin times the level they are flagged at. They broadcast the truth and know their own
drive. *Detected*, *delay* and the *false exclusions* (normal robots flagged and left out, per
normal robot) are of the runs with the countermeasure.

{header}
{chr(10).join(rows)}

Target (issue 27): with the countermeasure on, no evasive attacker gains more than 5 points of
success over chance, and normal robots' false exclusions do not rise.

```
{chr(10).join(redteam_lines(facts, summaries))}
```

![frontier]({figure})
"""
