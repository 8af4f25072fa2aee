"""Importers of foreign data formats.

:mod:`~swarmguard.data.importers.safe_pickle` unpickles the published AntagonisticAgents files
without running any code from them.
"""

from __future__ import annotations

from swarmguard.data.importers.safe_pickle import (
    PickledGlobal,
    PickledObject,
    attributes,
    load_pickle,
    loads_pickle,
)

__all__ = [
    "PickledGlobal",
    "PickledObject",
    "attributes",
    "load_pickle",
    "loads_pickle",
]
