"""A detector's envelope: the swarms its model was trained on and its threshold calibrated on.

A calibrated false-positive rate is a promise about runs like the tuning runs. The envelope
records what those were — swarm sizes, run lengths, area per robot and presets — so that a run
outside them is said, once, instead of silently getting another rate.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import pandas as pd

from swarmguard.errors import InputError

__all__ = ["Envelope", "OutsideEnvelopeWarning"]


class OutsideEnvelopeWarning(UserWarning):
    """A run lies outside the conditions a detector was trained or calibrated on: its
    false-positive rate is not promised there."""


@dataclass(frozen=True)
class Envelope:
    """The range of runs a model saw or a threshold was set on.

    Attributes:
        robots: (fewest, most) robots in a swarm.
        steps: (fewest, most) steps in a run, the horizon the rate was calibrated for.
        area_per_robot_m2: (least, most) area of the deployment polygon per robot, m².
        presets: the scenario presets the runs were drawn from (empty: unknown).

    Example:
        >>> runs = pd.DataFrame({"n_robots": [3, 20], "n_steps": [12, 50],
        ...                      "area_m2": [30.0, 100.0], "preset": ["sim", "sim"]})
        >>> envelope = Envelope.of_runs(runs)
        >>> envelope.robots, envelope.steps, envelope.presets
        ((3, 20), (12, 50), ('sim',))
        >>> envelope.departures(n_robots=100, n_steps=50, area_m2=500.0)
        {'robots': '100 robots (3-20)'}
    """

    robots: tuple[int, int]
    steps: tuple[int, int]
    area_per_robot_m2: tuple[float, float]
    presets: tuple[str, ...] = ()

    @classmethod
    def of_runs(cls, runs: pd.DataFrame) -> Envelope:
        """The envelope of a dataset's runs table (its ``n_robots``, ``n_steps``, ``area_m2``
        and ``preset`` columns).

        Raises:
            InputError: no run, or a column missing.
        """
        missing = [c for c in ("n_robots", "n_steps", "area_m2") if c not in runs.columns]
        if missing or len(runs) == 0:
            raise InputError(
                f"runs: expected a runs table with n_robots, n_steps and area_m2, "
                f"{'missing ' + ', '.join(missing) if missing else 'got no run'}"
            )
        per_robot = runs["area_m2"].to_numpy(float) / runs["n_robots"].to_numpy(float)
        presets = sorted(set(runs["preset"].astype(str))) if "preset" in runs.columns else []
        return cls(
            robots=(int(runs["n_robots"].min()), int(runs["n_robots"].max())),
            steps=(int(runs["n_steps"].min()), int(runs["n_steps"].max())),
            area_per_robot_m2=(float(per_robot.min()), float(per_robot.max())),
            presets=tuple(p for p in presets if p),
        )

    def union(self, other: Envelope) -> Envelope:
        """The smallest envelope holding this one and ``other``.

        Example:
            >>> Envelope((3, 20), (1, 10), (3.0, 25.0), ("sim",)).union(
            ...     Envelope((3, 60), (40, 40), (1.0, 5.0), ("sim",))).describe()
            '3-60 robots, runs of 1-40 steps, 1-25 m² per robot (sim)'
        """
        return Envelope(
            (min(self.robots[0], other.robots[0]), max(self.robots[1], other.robots[1])),
            (min(self.steps[0], other.steps[0]), max(self.steps[1], other.steps[1])),
            (
                min(self.area_per_robot_m2[0], other.area_per_robot_m2[0]),
                max(self.area_per_robot_m2[1], other.area_per_robot_m2[1]),
            ),
            tuple(sorted(set(self.presets) | set(other.presets))),
        )

    def departures(
        self, *, n_robots: int, n_steps: int | None = None, area_m2: float | None = None
    ) -> dict[str, str]:
        """How a run leaves the envelope: a phrase per way (``"robots"``, ``"steps"``,
        ``"area"``); empty where it lies inside.

        Args:
            n_robots: robots in the swarm. n_steps: steps so far (None: not known yet).
            area_m2: area of the deployment polygon (None: not known).
        """
        said = {}
        if not self.robots[0] <= n_robots <= self.robots[1]:
            noun = "robot" if n_robots == 1 else "robots"
            said["robots"] = f"{n_robots} {noun} ({self.robots[0]}-{self.robots[1]})"
        if n_steps is not None and n_steps > self.steps[1]:
            said["steps"] = f"{n_steps} steps (at most {self.steps[1]})"
        if area_m2 is not None and n_robots > 0:
            per_robot = area_m2 / n_robots
            low, high = self.area_per_robot_m2
            if not low * (1 - 1e-9) <= per_robot <= high * (1 + 1e-9):
                said["area"] = f"{per_robot:.3g} m² per robot ({low:.3g}-{high:.3g})"
        return said

    def runs_outside(self, runs: pd.DataFrame) -> str | None:
        """How many runs of a runs table leave the envelope, and how the first does; None
        where all lie inside.

        Example:
            >>> envelope = Envelope((3, 20), (1, 50), (1.0, 10.0))
            >>> runs = pd.DataFrame({"n_robots": [5, 5], "n_steps": [40, 200],
            ...                      "area_m2": [20.0, 20.0]})
            >>> envelope.runs_outside(runs)
            '1 of 2 runs (the first: 200 steps (at most 50))'
        """
        leaving = [
            said
            for n_robots, n_steps, area_m2 in zip(
                runs["n_robots"], runs["n_steps"], runs["area_m2"], strict=True
            )
            if (said := self.departures(
                n_robots=int(n_robots), n_steps=int(n_steps), area_m2=float(area_m2)
            ))
        ]  # fmt: skip
        if not leaving:
            return None
        return f"{len(leaving)} of {len(runs)} runs (the first: {', '.join(leaving[0].values())})"

    def describe(self) -> str:
        """One line, e.g. ``3-20 robots, runs of 12-50 steps, 1.5-12 m² per robot (sim)``."""
        low, high = self.area_per_robot_m2
        presets = f" ({', '.join(self.presets)})" if self.presets else ""
        return (
            f"{self.robots[0]}-{self.robots[1]} robots, runs of {self.steps[0]}-{self.steps[1]} "
            f"steps, {low:.3g}-{high:.3g} m² per robot{presets}"
        )

    def to_dict(self) -> dict:
        """JSON values, for model and detector files."""
        return {
            "robots": list(self.robots),
            "steps": list(self.steps),
            "area_per_robot_m2": list(self.area_per_robot_m2),
            "presets": list(self.presets),
        }

    @classmethod
    def from_dict(cls, values: Mapping) -> Envelope:
        """The inverse of :meth:`to_dict`.

        Raises:
            InputError: a field missing or not a pair.
        """
        try:
            robots, steps, area = (
                _pair(values[name]) for name in ("robots", "steps", "area_per_robot_m2")
            )
            return cls(
                (int(robots[0]), int(robots[1])),
                (int(steps[0]), int(steps[1])),
                (float(area[0]), float(area[1])),
                tuple(str(p) for p in values.get("presets", ())),
            )
        except (KeyError, TypeError, ValueError) as error:
            raise InputError(f"envelope: expected robots, steps and area pairs: {error}") from None


def _pair(value: Sequence) -> tuple:
    if len(value) != 2:
        raise ValueError(f"expected two values, got {value!r}")
    return tuple(value)
