"""Dependencies point one way: the packages' imports (type-only and deferred ones included)
form no circle, and the layers the brief names stay below what uses them."""

from __future__ import annotations

import ast
import graphlib
from collections import defaultdict
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "swarmguard"

#: package -> packages it must never import, not even under TYPE_CHECKING.
BELOW = {
    "viz": {"experiments", "training", "cli"},
    "simulation": {"models", "detection", "training", "features", "evaluation"},
    "models": {"data", "simulation", "detection", "training"},
    "geometry": {"simulation", "dynamics", "behaviours", "data"},
    "behaviours": {"models", "detection", "redteam", "simulation", "training"},
    "redteam": {"experiments", "cli", "training"},
}


def imports(source: str) -> set[str]:
    """The swarmguard packages a module's source imports, wherever the import stands."""
    found = set()
    for node in ast.walk(ast.parse(source)):
        names = (
            [node.module or ""]
            if isinstance(node, ast.ImportFrom) and node.level == 0
            else [alias.name for alias in node.names]
            if isinstance(node, ast.Import)
            else []
        )
        found.update(name.split(".")[1] for name in names if name.startswith("swarmguard."))
    return found


def package_graph() -> dict[str, set[str]]:
    """Each top-level package or module of swarmguard -> the others it imports."""
    graph: dict[str, set[str]] = defaultdict(set)
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE).parts
        package = parts[0] if len(parts) > 1 else path.stem
        graph[package] |= imports(path.read_text()) - {package}
    return graph


def test_imports_are_found_wherever_they_stand() -> None:
    source = (
        "from typing import TYPE_CHECKING\n"
        "import swarmguard.data.store\n"
        "if TYPE_CHECKING:\n    from swarmguard.training.ablation import AblationResult\n"
        "def later():\n    from swarmguard.experiments import lab\n"
        "from . import sibling\n"
    )
    assert imports(source) == {"data", "training", "experiments"}


def test_the_packages_import_each_other_without_a_circle() -> None:
    try:
        graphlib.TopologicalSorter(package_graph()).prepare()
    except graphlib.CycleError as error:
        pytest.fail(f"the packages import in a circle: {' -> '.join(error.args[1])}")


@pytest.mark.parametrize("package", sorted(BELOW))
def test_a_lower_layer_imports_nothing_above_it(package: str) -> None:
    assert not package_graph()[package] & BELOW[package]
