"""The lab's set-up for a watcher: the deployment polygon, the robots' ids and their interval.

One file gives them: the lab's ``hw_config.yaml`` with the polygon added as ``vertices``, or a
TOML or JSON file::

    vertices = [[0.0, 0.0], [4.5, 0.0], [4.5, 3.5], [0.0, 3.5]]   # metres, each vertex once
    communication_ids = [1, 4, 5, 6, 7]                            # optional: the robots
    ts_communicate = 3                                             # optional: seconds a step

The keys are the lab's own (``communication_ids``, ``ts_communicate`` of ``hw_config.yaml``).
"""

from __future__ import annotations

import json
import os
import tomllib
from dataclasses import dataclass
from pathlib import Path

import yaml

from swarmguard.errors import GeometryError, InputError
from swarmguard.geometry import ConvexPolygon

__all__ = ["LabSetup", "load_lab_setup"]


@dataclass(frozen=True)
class LabSetup:
    """What a watcher needs to know of the lab.

    Attributes:
        polygon: the deployment area.
        robots: the robots' ids (``id_sender``), or None to accept any sender.
        interval_s: seconds between the robots' broadcasts.
    """

    polygon: ConvexPolygon
    robots: tuple[int, ...] | None = None
    interval_s: float = 3.0


def load_lab_setup(path: str | os.PathLike[str]) -> LabSetup:
    """Read an area file (see the module's docstring).

    Raises:
        InputError: a missing or unreadable file, another suffix, no ``vertices``, or a polygon
            that is not convex.

    Example:
        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as folder:
        ...     area = Path(folder) / "area.json"
        ...     _ = area.write_text('{"vertices": [[0, 0], [4, 0], [4, 3], [0, 3]]}')
        ...     load_lab_setup(area).polygon.area
        12.0
    """
    file = Path(path)
    readers = {".yaml": yaml.safe_load, ".yml": yaml.safe_load, ".json": json.loads}
    if file.suffix not in (*readers, ".toml"):
        raise InputError(f"{file}: expected a .yaml, .toml or .json area file")
    try:
        text = file.read_text()
        settings = tomllib.loads(text) if file.suffix == ".toml" else readers[file.suffix](text)
    except (OSError, ValueError, yaml.YAMLError) as error:
        raise InputError(f"{file}: not a readable area file: {error}") from None
    if isinstance(settings, list):
        settings = {"vertices": settings}
    if not isinstance(settings, dict) or "vertices" not in settings:
        raise InputError(
            f"{file}: no 'vertices'; add the deployment polygon as vertices: [[x, y], ...] "
            "(metres, each vertex once)"
        )
    try:
        polygon = ConvexPolygon(settings["vertices"])
    except (GeometryError, ValueError, TypeError) as error:
        raise InputError(f"{file}: vertices: {error}") from None
    robots = settings.get("communication_ids")
    interval = settings.get("ts_communicate", 3.0)
    if robots is not None and (
        not isinstance(robots, list) or not all(isinstance(r, int) for r in robots)
    ):
        raise InputError(f"{file}: communication_ids: expected a list of integers, got {robots}")
    if isinstance(interval, bool) or not isinstance(interval, int | float) or interval <= 0:
        raise InputError(f"{file}: ts_communicate: expected positive seconds, got {interval}")
    return LabSetup(polygon, None if robots is None else tuple(robots), float(interval))
