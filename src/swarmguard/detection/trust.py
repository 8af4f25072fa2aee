"""The trust defence: a swarm weighs its tessellation by how far the detector trusts each robot.

A :class:`Trust` holds the defence's settings: those of the
:class:`~swarmguard.detection.OnlineDetector` that sets each robot's trust (where trust starts
to fall, how fast, where a robot is flagged) and the ground a robot of no trust cedes in the
swarm's power-weighted cells (the simulator's ``SimulationConfig.trust_weight``), and the
second judge that may flag a robot between the lower bar and the level (``confirm``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmguard.checks import check_positive
from swarmguard.errors import ConfigurationError, KeywordFix

__all__ = ["Trust"]


@dataclass(frozen=True)
class Trust:
    """A countermeasure that weighs the swarm's tessellation by the detector's trust.

    Attributes:
        weight: the ground a robot of no trust cedes, in polygon areas per robot (the
            power weight ``SimulationConfig.trust_weight``).
        below: the p-value, as a multiple of the flag level, below which trust falls
            (``OnlineDetector``'s ``trust_from``).
        fall: the most a robot's trust may fall in one step (``OnlineDetector``'s
            ``trust_fall``; 1: no limit).
        flag_below: a robot is flagged only at or below this multiple, in (0, 1], of the
            level it would be flagged at (``OnlineDetector``'s ``flag_below``; 1: there); in
            between its trust falls to 0 (by at most ``fall`` a step) and it stays in the
            swarm, unless the second judge flags it.
        confirm: with ``flag_below`` < 1, the second judge, a shipped detector's name or a
            detector file (``OnlineDetector``'s ``confirm``): a robot in that band is flagged
            once it flags it too. None: none.
    """

    weight: float
    below: float
    fall: float = 1.0
    flag_below: float = 1.0
    confirm: str | None = None

    def __post_init__(self) -> None:
        check_positive("trust_weight", self.weight)
        if not (isinstance(self.below, int | float) and 1 < self.below < np.inf):
            raise ConfigurationError(
                f"trust_below: expected a multiple of the flag level > 1, got {self.below!r}"
            )
        if not (isinstance(self.fall, int | float) and 0 < self.fall <= 1):
            raise ConfigurationError(
                f"trust_fall: expected the most trust may fall in a step, in (0, 1], got "
                f"{self.fall!r}"
            )
        if not (isinstance(self.flag_below, int | float) and 0 < self.flag_below <= 1):
            raise ConfigurationError(
                f"trust_flag_below: expected a multiple of the flag level in (0, 1], got "
                f"{self.flag_below!r}"
            )
        if self.confirm is not None and (not isinstance(self.confirm, str) or not self.confirm):
            raise ConfigurationError(
                f"trust_confirm: expected a shipped detector's name or a detector file, got "
                f"{self.confirm!r}"
            )
        if self.confirm is not None and self.flag_below >= 1:
            raise ConfigurationError(
                "trust_confirm: a second judge decides only between a lower bar and the level, "
                "and this defence flags at the level",
                fix=KeywordFix("trust_flag_below", 0.75, "for the lab's lower bar"),
            )

    @staticmethod
    def detector_options(trust: Trust | None) -> dict[str, float | None]:
        """The :class:`~swarmguard.detection.OnlineDetector` settings of a trust weighting
        (None: flags only), but for the second judge, which the caller loads (``confirm``).

        Example:
            >>> Trust.detector_options(Trust(0.5, 8.0, 0.1))
            {'trust_from': 8.0, 'trust_fall': 0.1, 'flag_below': 1.0}
        """
        if trust is None:
            return {"trust_from": None, "trust_fall": 1.0, "flag_below": 1.0}
        return {"trust_from": trust.below, "trust_fall": trust.fall, "flag_below": trust.flag_below}

    @property
    def words(self) -> str:
        """What the swarm does, as a report's clause."""
        fall = "" if self.fall >= 1 else f", its trust falling by at most {self.fall:g} a step"
        flagged = (
            ""
            if self.flag_below >= 1
            else f"; it is flagged only at or below {self.flag_below:g} times that level"
        )
        confirmed = (
            ""
            if self.confirm is None
            else f", or at or below that level once `{self.confirm}` flags it too"
        )
        return (
            f"a robot whose p-value is below {self.below:g} times the level it is flagged at "
            f"cedes ground: its power weight in everyone's cells falls log-linearly to "
            f"-{self.weight:g} polygon areas per robot at that level{fall}{flagged}{confirmed}"
        )
