"""The red team: antagonists that know the detector, and what they still win.

:class:`DetectorGuard` gives an :class:`~swarmguard.behaviours.Evasive` antagonist what an
attacker who has read the detector knows. The experiment that measures them is
:mod:`swarmguard.experiments.redteam`.
"""

from __future__ import annotations

from swarmguard.redteam.guard import DetectorGuard

__all__ = ["DetectorGuard"]
