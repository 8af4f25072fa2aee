"""swarmguard: find antagonists in robot swarms that deploy with Lloyd's algorithm.

The package is organised by concern: :mod:`swarmguard.geometry` (polygons, Voronoi cells),
:mod:`swarmguard.dynamics` (the HERA mecanum robot and a kinematic model),
:mod:`swarmguard.behaviours` (normal Lloyd robots, antagonists and faults) and
:mod:`swarmguard.simulation` (the batched deployment loop). Importing it has no side effects.
"""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["__version__"]
