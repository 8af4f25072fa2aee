"""Cross-table checks of the dataset tables: run ids, counts and the robot × step grid.

Vectorised over all rows (numpy ``bincount`` on per-run offsets), so validating the steps of a
few thousand runs takes a fraction of a second.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
from numpy.typing import NDArray

from swarmguard.errors import DatasetError

__all__ = ["check_consistency"]


def _numpy(table: pa.Table, column: str) -> NDArray[np.int64]:
    return table.column(column).to_numpy().astype(np.int64)


def _run_rows(table: str, run_ids: pa.ChunkedArray, runs: pa.Table) -> NDArray[np.int64]:
    """Row of ``runs`` for each run id of another table; an orphan run id raises."""
    rows = pc.index_in(run_ids, value_set=runs.column("run_id").combine_chunks())
    if rows.null_count:
        orphan = run_ids.filter(pc.is_null(rows))[0].as_py()
        raise DatasetError(
            f"{table} table, column 'run_id': run_id {orphan} does not appear in the runs table; "
            "add its row to runs or drop its rows"
        )
    return rows.to_numpy().astype(np.int64)


def _check_counts(
    table: str, rows: NDArray[np.int64], run_ids: NDArray[np.int64], expected: NDArray, rule: str
) -> None:
    found = np.bincount(rows, minlength=len(run_ids))
    if np.any(found != expected):
        i = int(np.flatnonzero(found != expected)[0])
        raise DatasetError(
            f"{table} table: run_id {run_ids[i]} has {found[i]} rows, "
            f"but its runs row says {rule} = {expected[i]}"
        )


def _check_range(table: str, column: str, values: NDArray, upper: NDArray) -> None:
    """Require ``0 <= values < upper`` row by row."""
    bad = (values < 0) | (values >= upper)
    if np.any(bad):
        row = int(np.flatnonzero(bad)[0])
        raise DatasetError(
            f"{table} table, column {column!r}: {values[row]} at row {row} is outside "
            f"0..{upper[row] - 1}, the range of its run"
        )


def _check_unique(
    table: str, what: str, rows: NDArray[np.int64], cell: NDArray, sizes: NDArray
) -> None:
    """Require each run's cells (0 <= cell < size) to appear at most once."""
    offsets = np.cumsum(sizes) - sizes
    if np.bincount(offsets[rows] + cell, minlength=int(sizes.sum())).max(initial=0) > 1:
        raise DatasetError(f"{table} table: a run holds the same {what} twice")


def check_consistency(runs: pa.Table, robots: pa.Table, steps: pa.Table) -> None:
    """Check three tables of the exact schemas against each other (see ``DatasetTables``).

    Raises:
        DatasetError: repeated run ids, counts out of range, polygon lists of the wrong length,
            orphan run ids, or robot/step rows that do not cover each run exactly once.
    """
    run_ids = _numpy(runs, "run_id")
    unique, counts = np.unique(run_ids, return_counts=True)
    if np.any(counts > 1):
        raise DatasetError(
            f"runs table, column 'run_id': run_id {unique[counts > 1][0]} appears more than "
            "once; run ids are unique within a dataset"
        )
    n_robots, n_steps, n_vertices = (
        _numpy(runs, column) for column in ("n_robots", "n_steps", "n_vertices")
    )
    for column, values, least in (("n_robots", n_robots, 1), ("n_steps", n_steps, 0)):
        if np.any(values < least):
            raise DatasetError(f"runs table, column {column!r}: expected values >= {least}")
    if np.any(n_vertices < 3):
        raise DatasetError("runs table, column 'n_vertices': expected values >= 3")
    for column in ("polygon_x", "polygon_y"):
        if np.any(pc.list_value_length(runs.column(column)).to_numpy() != n_vertices):
            raise DatasetError(f"runs table, column {column!r}: expected n_vertices values per run")

    rows = _run_rows("robots", robots.column("run_id"), runs)
    _check_counts("robots", rows, run_ids, n_robots, "n_robots")
    robot = _numpy(robots, "robot")
    _check_range("robots", "robot", robot, n_robots[rows])
    _check_unique("robots", "robot", rows, robot, n_robots)

    cells = n_robots * (n_steps + 1)
    rows = _run_rows("steps", steps.column("run_id"), runs)
    _check_counts("steps", rows, run_ids, cells, "n_robots * (n_steps + 1)")
    step, robot = _numpy(steps, "step"), _numpy(steps, "robot")
    _check_range("steps", "robot", robot, n_robots[rows])
    _check_range("steps", "step", step, n_steps[rows] + 1)
    _check_unique("steps", "(step, robot)", rows, step * n_robots[rows] + robot, cells)
