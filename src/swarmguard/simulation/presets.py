"""Scenario presets: how random runs are drawn (SPEC §2), as in simulation or in the lab.

``sim`` draws the published simulations (3-20 robots, 3-25 m² per robot, 50 steps, 7.5 cm stop);
``hardware`` the lab runs (3-5 robots in the 4.5 m × 3.5 m arena, 0.6-3.6 m² per robot, 15
steps, 5 cm stop, Weibull reach 1.2 m, sneaky step 0.1 m), with robots exactly as the model;
``hera-lab`` the same scenes with the motion perturbations identified on the lab's development
runs (``swarmguard identify``, see :data:`HERA_LAB_IDENTIFICATION`) and ``hera-lab-cautious``
with those identified erring towards a noisier lab, to calibrate on; ``realistic`` is ``sim``
with guessed perturbations of real robots. Every bound can be changed, from Python or from a
TOML or YAML file that names a base preset and overrides some fields.
"""

from __future__ import annotations

import dataclasses
import json
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from swarmguard.behaviours import (
    AggressiveWeibull,
    Behaviour,
    Normal,
    Sneaky,
    Spoofing,
    Weibull,
    behaviour_from_name,
)
from swarmguard.checks import check_count, check_positive
from swarmguard.errors import ConfigurationError
from swarmguard.simulation.config import SimulationConfig
from swarmguard.simulation.realism import Realism
from swarmguard.simulation.scenario import Scenario, random_polygon

__all__ = [
    "HERA_LAB_CAUTIOUS_IDENTIFICATION",
    "HERA_LAB_HELD_OUT_RUNS",
    "HERA_LAB_IDENTIFICATION",
    "PRESETS",
    "ScenarioPreset",
    "load_preset",
    "override_preset",
    "preset_toml",
]

#: Spawn key of the polygon stream of a run's seed (the scenario uses the seed itself).
_POLYGON_STREAM = 2


@dataclass(frozen=True)
class ScenarioPreset:
    """How to draw random runs.

    Args:
        name: the preset's name (recorded with every run).
        robots: (low, high), robots per swarm, inclusive.
        vertices: (low, high), polygon vertices, inclusive.
        area_per_robot: (low, high), square metres.
        aspect_ratio: (low, high), the polygon's x/y extent ratio.
        arena: (x, y) metres the polygon must fit in, or None.
        max_steps: steps before a run stops at the latest.
        convergence_threshold: metres; the stop rule's per-axis action threshold.
        control_intervals_per_step: velocity commands per 3 s step.
        max_speed_per_axis: m/s.
        dynamics: "hera" or "kinematic".
        weibull_reach: metres; the Weibull antagonists' reach d.
        sneaky_step_size: metres per step of a sneaky antagonist.
        antagonist_reach: metres; how far from its start a sneaky or spoofing ROI may lie.
        realism: perturbations of the runs.

    Example:
        >>> preset = PRESETS["hardware"]
        >>> scenario = preset.sample(seed=3, antagonists=["sneaky"])
        >>> 3 <= scenario.n_robots <= 5, [b.name for b in scenario.behaviours].count("sneaky")
        (True, 1)
    """

    name: str = "custom"
    robots: tuple[int, int] = (3, 20)
    vertices: tuple[int, int] = (3, 8)
    area_per_robot: tuple[float, float] = (3.0, 25.0)
    aspect_ratio: tuple[float, float] = (0.2, 5.0)
    arena: tuple[float, float] | None = None
    max_steps: int = 50
    convergence_threshold: float = 0.075
    control_intervals_per_step: int = 15
    max_speed_per_axis: float = 0.4
    dynamics: str = "hera"
    weibull_reach: float = 4.0
    sneaky_step_size: float = 0.15
    antagonist_reach: float = 12.0
    realism: Realism = field(default_factory=Realism)

    def __post_init__(self) -> None:
        for name in ("robots", "vertices"):
            low, high = _pair(self, name)
            check_count(f"{name}[0]", low, minimum=3 if name == "vertices" else 1)
            object.__setattr__(self, name, (int(low), int(high)))
        for name in ("area_per_robot", "aspect_ratio"):
            low, high = _pair(self, name)
            check_positive(f"{name}[0]", low)
            object.__setattr__(self, name, (float(low), float(high)))
        if self.arena is not None:
            width, height = _pair(self, "arena", ordered=False)
            check_positive("arena[0]", width)
            check_positive("arena[1]", height)
            object.__setattr__(self, "arena", (float(width), float(height)))
        for name in (
            "convergence_threshold",
            "max_speed_per_axis",
            "weibull_reach",
            "sneaky_step_size",
            "antagonist_reach",
        ):
            check_positive(name, getattr(self, name))
        if not isinstance(self.realism, Realism):
            raise ConfigurationError(f"realism: expected a Realism, got {self.realism!r}")
        self.simulation_config()

    def simulation_config(self) -> SimulationConfig:
        """The loop settings of this preset's runs."""
        return SimulationConfig(
            control_intervals_per_step=self.control_intervals_per_step,
            max_speed_per_axis=self.max_speed_per_axis,
            convergence_threshold=self.convergence_threshold,
            max_steps=self.max_steps,
            dynamics=self.dynamics,  # type: ignore[arg-type]
            realism=self.realism,
        )

    def behaviour(self, name: str) -> Behaviour:
        """The behaviour called ``name`` with this preset's parameters.

        Example:
            >>> PRESETS["hardware"].behaviour("weibull").reach
            1.2
        """
        match name:
            case "weibull":
                return Weibull(reach=self.weibull_reach)
            case "aggressive_weibull":
                return AggressiveWeibull(reach=self.weibull_reach)
            case "sneaky":
                return Sneaky(step_size=self.sneaky_step_size, reach=self.antagonist_reach)
            case "spoofing":
                return Spoofing(reach=self.antagonist_reach)
            case _:
                return behaviour_from_name(name)

    def sample(self, seed: int, antagonists: Sequence[str] = (), per_run: int = 1) -> Scenario:
        """One random run drawn from ``seed``.

        Args:
            seed: the run's seed.
            antagonists: behaviour names to draw each antagonist's type from (uniformly); no
                antagonists if empty.
            per_run: antagonists per run (at random robots).

        Raises:
            ConfigurationError: an unknown behaviour, or more antagonists than the smallest
                swarm leaves room for.
        """
        kinds = [self.behaviour(name) for name in antagonists]
        count = per_run if kinds else 0
        if count >= self.robots[0] or count < 0:
            raise ConfigurationError(
                f"per_run: {count} antagonists need swarms of more than {count} robots; "
                f"this preset draws from {self.robots[0]}"
            )
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(_POLYGON_STREAM,)))
        n_robots = int(rng.integers(self.robots[0], self.robots[1] + 1))
        polygon = random_polygon(
            rng, n_robots, self.vertices, self.area_per_robot, self.aspect_ratio, self.arena
        )
        behaviours: list[Behaviour] = [Normal()] * n_robots
        for robot in rng.choice(n_robots, size=count, replace=False):
            behaviours[int(robot)] = kinds[int(rng.integers(len(kinds)))]
        return Scenario.sample(polygon, behaviours, seed=seed, realism=self.realism)

    def to_dict(self) -> dict:
        """Every field as plain JSON-able values (the realism as a nested dict)."""
        values = dataclasses.asdict(self)
        return json.loads(json.dumps(values))

    @classmethod
    def from_mapping(cls, settings: Mapping[str, object]) -> ScenarioPreset:
        """A preset from plain values: ``preset`` names the base (default ``sim``), every other
        key overrides one field; ``realism`` is a nested mapping.

        Raises:
            ConfigurationError: an unknown key (the message lists the known ones) or value.

        Example:
            >>> ScenarioPreset.from_mapping({"preset": "sim", "robots": [5, 5]}).robots
            (5, 5)
        """
        values = dict(settings)
        base = PRESETS[_known("preset", str(values.pop("preset", "sim")), PRESETS)]
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ConfigurationError(
                f"unknown preset setting(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}"
            )
        if "realism" in values:
            realism = values["realism"]
            if not isinstance(realism, Mapping):
                raise ConfigurationError("realism: expected a table of perturbations")
            known_realism = {f.name for f in dataclasses.fields(Realism)}
            unknown = sorted(set(realism) - known_realism)
            if unknown:
                raise ConfigurationError(
                    f"unknown realism setting(s) {', '.join(unknown)}; "
                    f"known: {', '.join(sorted(known_realism))}"
                )
            merged = {**dataclasses.asdict(base.realism), **realism}
            merged["weak_wheel_factor"] = tuple(merged["weak_wheel_factor"])
            values["realism"] = Realism(**merged)
        for name, value in values.items():
            if isinstance(value, list):
                values[name] = tuple(value)
        if "name" not in values:
            values["name"] = f"{base.name}+custom" if values else base.name
        try:
            return dataclasses.replace(base, **values)
        except TypeError as exc:
            raise ConfigurationError(f"preset settings: {exc}") from exc


def _pair(preset: ScenarioPreset, name: str, ordered: bool = True) -> tuple:
    value = getattr(preset, name)
    if not isinstance(value, tuple | list) or len(value) != 2:
        raise ConfigurationError(f"{name}: expected two numbers (low, high), got {value!r}")
    if ordered and not value[0] <= value[1]:
        raise ConfigurationError(f"{name}: expected low <= high, got {tuple(value)}")
    return tuple(value)


def _known(kind: str, name: str, choices: Mapping[str, object]) -> str:
    if name not in choices:
        raise ConfigurationError(f"{kind}: unknown {name!r}; choose one of: {', '.join(choices)}")
    return name


def override_preset(preset: ScenarioPreset, assignments: Sequence[str]) -> ScenarioPreset:
    """A preset with some fields changed by ``KEY=VALUE`` assignments (VALUE in TOML syntax;
    ``realism.KEY`` for a perturbation), as the command line's ``--set`` gives them.

    Raises:
        ConfigurationError: a malformed assignment, an unknown key or a bad value.

    Example:
        >>> changed = override_preset(PRESETS["sim"], ["robots=[5, 8]", "realism.gain_spread=0.1"])
        >>> changed.robots, changed.realism.gain_spread, changed.name
        ((5, 8), 0.1, 'sim+custom')
    """
    if not assignments:
        return preset
    settings: dict[str, object] = {}
    for assignment in assignments:
        key, separator, value = assignment.partition("=")
        if not separator or not key.strip():
            raise ConfigurationError(f"--set {assignment!r}: expected KEY=VALUE, e.g. max_steps=20")
        try:
            parsed = tomllib.loads(f"value = {value.strip()}")["value"]
        except tomllib.TOMLDecodeError:
            parsed = value.strip()
        *tables, name = key.strip().split(".")
        target = settings
        for table in tables:
            target = target.setdefault(table, {})  # type: ignore[assignment]
        target[name] = parsed  # type: ignore[index]
    current = preset.to_dict()
    realism = {**current.pop("realism"), **settings.pop("realism", {})}  # type: ignore[arg-type]
    merged = {**current, **settings, "realism": realism}
    if "name" not in settings:
        merged["name"] = f"{preset.name}+custom" if "+custom" not in preset.name else preset.name
    return ScenarioPreset.from_mapping({"preset": "sim", **merged})


def load_preset(name_or_path: str | Path) -> ScenarioPreset:
    """A preset by name (``sim``, ``hardware``, ``hera-lab``, ``hera-lab-cautious``,
    ``realistic``) or from a TOML/YAML file.

    Raises:
        ConfigurationError: an unknown name, a missing or unreadable file, bad settings.

    Example:
        >>> load_preset("sim").max_steps
        50
    """
    text = str(name_or_path)
    if text in PRESETS:
        return PRESETS[text]
    path = Path(text)
    if path.suffix.lower() not in (".toml", ".yaml", ".yml"):
        raise ConfigurationError(
            f"preset: unknown {text!r}; give one of {', '.join(PRESETS)} or a .toml/.yaml file"
        )
    try:
        raw = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigurationError(f"cannot read preset file {path}: {exc.strerror}") from exc
    try:
        settings = tomllib.loads(raw) if path.suffix.lower() == ".toml" else yaml.safe_load(raw)
    except (tomllib.TOMLDecodeError, yaml.YAMLError) as exc:
        raise ConfigurationError(f"preset file {path} is not valid: {exc}") from exc
    if not isinstance(settings, Mapping):
        raise ConfigurationError(f"preset file {path}: expected a table of settings")
    return ScenarioPreset.from_mapping(settings)


def preset_toml(preset: ScenarioPreset, base: str, comment: str = "") -> str:
    """``preset`` as the text of a TOML preset file over the named preset ``base``: only the
    fields that differ from it, ``comment`` as leading ``#`` lines; :func:`load_preset` reads it
    back as ``preset``.

    Raises:
        ConfigurationError: an unknown ``base``, or a field that is None where ``base``'s is not
            (TOML has no None).

    Example:
        >>> lab = override_preset(PRESETS["hardware"], ["name='lab'", "realism.slip_std=0.02"])
        >>> print(preset_toml(lab, "hardware"))
        preset = "hardware"
        name = "lab"
        <BLANKLINE>
        [realism]
        slip_std = 0.02
        <BLANKLINE>
    """
    values, defaults = preset.to_dict(), PRESETS[_known("preset", base, PRESETS)].to_dict()
    realism, base_realism = values.pop("realism"), defaults.pop("realism")
    for key, value in values.items():
        if value is None and defaults[key] is not None:
            raise ConfigurationError(
                f"{key}: TOML cannot say None; write this preset over a base that has no {key}"
            )
    lines = [f"# {line}".rstrip() for line in comment.splitlines()]
    lines.append(f"preset = {json.dumps(base)}")
    lines += [
        f"{key} = {json.dumps(value)}" for key, value in values.items() if value != defaults[key]
    ]
    changed = {key: value for key, value in realism.items() if value != base_realism[key]}
    if changed:
        lines += ["", "[realism]"] + [
            f"{key} = {json.dumps(value)}" for key, value in changed.items()
        ]
    return "\n".join(lines) + "\n"


#: How the ``hera-lab`` preset's perturbations were identified: on 36 of the 72 development
#: runs of ``../shared/lab-runs`` (imported with ``swarmguard import-reference``), the other 36
#: (:data:`HERA_LAB_HELD_OUT_RUNS`) held out; loss 0.1948. The held-out runs measure what is
#: built on this preset.
HERA_LAB_IDENTIFICATION = (
    "swarmguard identify --data LAB/hardware --out hera-lab.toml --base hardware "
    "--holdout 0.5 --trials 600 --replicates 4 --seed 0 --lighter-penalty 4"
)

#: How the ``hera-lab-cautious`` preset was identified: on the same 36 runs, erring 16 times
#: harder against a simulation lighter than the real runs (loss 0.1726). Thresholds set on its
#: simulated normal runs hold on the real ones (docs/lab.md); the ``hera-lab`` detector's were.
HERA_LAB_CAUTIOUS_IDENTIFICATION = (
    "swarmguard identify --data LAB/hardware --out hera-lab-cautious.toml --base hardware "
    "--holdout 0.5 --trials 600 --replicates 4 --seed 0 --lighter-penalty 16"
)

#: The development runs (published run ids) that the ``hera-lab`` identification held out.
HERA_LAB_HELD_OUT_RUNS = (
    3, 9, 12, 18, 21, 24, 27, 36, 39, 45, 51, 63, 69, 72, 75, 90, 93, 96,
    99, 100, 117, 120, 138, 141, 147, 150, 156, 159, 165, 168, 171, 183, 189, 192, 198, 201,
)  # fmt: skip

_HARDWARE_SCENES = {
    "robots": (3, 5),
    "vertices": (3, 6),
    "area_per_robot": (0.6, 3.6),
    "aspect_ratio": (0.7, 3.2),
    "arena": (4.5, 3.5),
    "max_steps": 15,
    "convergence_threshold": 0.05,
    "weibull_reach": 1.2,
    "sneaky_step_size": 0.1,
}

#: The named presets.
PRESETS: dict[str, ScenarioPreset] = {
    "sim": ScenarioPreset(name="sim"),
    "hardware": ScenarioPreset(name="hardware", **_HARDWARE_SCENES),  # type: ignore[arg-type]
    "hera-lab": ScenarioPreset(
        name="hera-lab",
        **_HARDWARE_SCENES,  # type: ignore[arg-type]
        realism=Realism(
            step_length_spread=0.01648416902581111,
            heading_error_std_deg=0.07188230155705531,
            motion_noise_std=0.0003877370618744466,
            first_step_noise_std=0.0011701808214508564,
            contact_noise_std=0.000153698756654225,
            contact_step_spread=0.07885333285349676,
            slip_probability=0.13876035757879268,
            slip_std=0.005117860287461143,
            robot_step_spread=0.053466905129866946,
            robot_heading_std_deg=3.4250245212880888,
            run_noise_spread=0.8737370133647351,
        ),
    ),
    "hera-lab-cautious": ScenarioPreset(
        name="hera-lab-cautious",
        **_HARDWARE_SCENES,  # type: ignore[arg-type]
        realism=Realism(
            step_length_spread=0.04358895896819079,
            heading_error_std_deg=3.3708312811647683,
            motion_noise_std=0.000144980362148697,
            first_step_noise_std=0.0001423593724663054,
            contact_noise_std=0.013448379835310246,
            contact_step_spread=0.0113564215800412,
            slip_probability=0.015206013664671844,
            slip_std=0.01070047565502181,
            robot_step_spread=0.010668097443563647,
            robot_heading_std_deg=0.9324805963610262,
            run_noise_spread=1.0926859390343107,
        ),
    ),
    "realistic": ScenarioPreset(
        name="realistic",
        realism=Realism(
            broadcast_noise_std=0.004,
            broadcast_loss_probability=0.02,
            broadcast_delay_max=0.1,
            speed_limit_spread=0.03,
            gain_spread=0.1,
            weak_wheel_probability=0.05,
            weak_wheel_factor=(0.8, 0.95),
        ),
    ),
}
