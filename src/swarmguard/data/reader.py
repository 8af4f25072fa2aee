"""Reading a dataset folder: checked Parquet shards as pyarrow tables, pandas frames or arrays.

Each table is read with one ``pyarrow.dataset`` scan over the files the manifest lists, after a
cheap check of every file's footer (schema and row count), so a few hundred shards read in
seconds. Rows come back sorted by :data:`~swarmguard.data.store.SORT_KEYS`.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterable
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.dataset as ds
import pyarrow.parquet as pq
from numpy.typing import NDArray

from swarmguard.data.schema import TABLE_NAMES, TABLE_SCHEMAS, DatasetTables, conform_table
from swarmguard.data.store import SORT_KEYS, JSONValue, load_manifest
from swarmguard.errors import DatasetError, InputError, KeywordFix

__all__ = ["Dataset", "RunArrays", "read_dataset", "read_tables"]


@dataclass(frozen=True, eq=False)
class RunArrays:
    """One run of a dataset as numpy arrays.

    Attributes:
        run_id: the run's id.
        polygon: (V, 2) float64, metres; the deployment area, counter-clockwise.
        broadcast: (T+1, N, 2) float64, metres; broadcast positions at t = 0..T.
        true: (T+1, N, 2) float64, metres; true positions at t = 0..T.
        targets: (T, N, 2) float64, metres; the target of each step t = 0..T-1.
        behaviours: (N,) str; each robot's behaviour name.
        labels: (N,) int32; each robot's class label (0: normal).
        rois: (N, 2) float64, metres; each robot's region of interest, NaN: none.
        success: (N,) bool; whether each robot's behaviour reached its goal.
        time_s: (T+1,) float64, seconds; time of each step boundary.
    """

    run_id: int
    polygon: NDArray[np.float64]
    broadcast: NDArray[np.float64]
    true: NDArray[np.float64]
    targets: NDArray[np.float64]
    behaviours: NDArray[np.str_]
    labels: NDArray[np.int32]
    rois: NDArray[np.float64]
    success: NDArray[np.bool_]
    time_s: NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Dataset:
    """A dataset read into pandas, one frame per table (None for a table not read).

    Column dtypes follow pyarrow's ``to_pandas``: integers and floats keep their width, booleans
    are ``bool``, text is pandas' string dtype (``str``; ``object`` under pandas 2), and the
    polygon lists are ``object`` columns of (V,) float64 arrays.

    Attributes:
        path: the dataset folder.
        manifest: its manifest (job, shards, versions).
        runs: one row per run, sorted by run_id.
        robots: one row per robot, sorted by (run_id, robot).
        steps: one row per robot per step boundary, sorted by (run_id, step, robot).
    """

    path: Path
    manifest: dict[str, JSONValue]
    runs: pd.DataFrame | None
    robots: pd.DataFrame | None
    steps: pd.DataFrame | None

    @property
    def fingerprint(self) -> str:
        """A short hash of the manifest's job and shards: which data this is, e.g. to record
        with a model trained or a detector calibrated on it.

        Example:
            >>> len(Dataset(Path("."), {"job": {}}, None, None, None).fingerprint)
            16
        """
        text = json.dumps(
            {"job": self.manifest.get("job"), "shards": self.manifest.get("shards")},
            sort_keys=True,
            default=str,
        )
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def arrays(self, run_id: int) -> RunArrays:
        """The arrays of one run, for users who prefer numpy to frames.

        Args:
            run_id: a run id of the dataset.

        Returns:
            The run's arrays; cheap to call for every run (rows are found by binary search).

        Raises:
            DatasetError: a table was not read, or ``run_id`` is not in the dataset.

        Example:
            >>> import tempfile
            >>> from swarmguard.data import DatasetWriter, example_tables
            >>> with tempfile.TemporaryDirectory() as folder:
            ...     writer = DatasetWriter(folder, {"command": "example"})
            ...     writer.write_shard(0, example_tables(n_robots=3, n_steps=4))
            ...     run = read_dataset(writer.finish()).arrays(0)
            >>> run.polygon.shape, run.true.shape, run.targets.shape, run.time_s.shape
            ((4, 2), (5, 3, 2), (4, 3, 2), (5,))
        """
        columns = self._columns
        runs, robots, steps = (
            slice(*np.searchsorted(columns[name + ".run_id"], [run_id, run_id + 1]))
            for name in TABLE_NAMES
        )
        if runs.stop - runs.start != 1:
            raise DatasetError(f"run_id {run_id} is not in the dataset {self.path}")
        N, T = int(columns["n_robots"][runs.start]), int(columns["n_steps"][runs.start])

        def pairs(name: str, rows: slice) -> NDArray[np.float64]:
            return np.stack([columns[name + "_x"][rows], columns[name + "_y"][rows]], axis=-1)

        return RunArrays(
            run_id=int(run_id),
            polygon=np.stack(
                [columns["polygon_x"][runs.start], columns["polygon_y"][runs.start]], axis=-1
            ).astype(np.float64),
            broadcast=pairs("broadcast", steps).reshape(T + 1, N, 2),
            true=pairs("true", steps).reshape(T + 1, N, 2),
            targets=pairs("target", steps).reshape(T + 1, N, 2)[:T],
            behaviours=columns["behaviour"][robots].astype(np.str_),
            labels=columns["label"][robots].copy(),  # copies: the frames' memory is read-only
            rois=pairs("roi", robots),
            success=columns["success"][robots].copy(),
            time_s=columns["time_s"][steps][::N].copy(),
        )

    @cached_property
    def _columns(self) -> dict[str, NDArray]:
        """The numpy columns :meth:`arrays` slices, converted once (frames are read-only)."""
        if self.runs is None or self.robots is None or self.steps is None:
            raise DatasetError(
                "Dataset.arrays needs the runs, robots and steps tables: read them all with "
                f"read_dataset({str(self.path)!r})"
            )
        wanted = {
            "runs": ("n_robots", "n_steps", "polygon_x", "polygon_y"),
            "robots": ("behaviour", "label", "roi_x", "roi_y", "success"),
            "steps": (
                "time_s",
                "broadcast_x",
                "broadcast_y",
                "true_x",
                "true_y",
                "target_x",
                "target_y",
            ),
        }
        columns = {}
        for name, frame in (("runs", self.runs), ("robots", self.robots), ("steps", self.steps)):
            columns[name + ".run_id"] = frame["run_id"].to_numpy()
            columns |= {column: frame[column].to_numpy() for column in wanted[name]}
        return columns


def _check_file(file: Path, name: str, rows: int) -> None:
    """Check one Parquet file's footer: readable, the table's columns and types, ``rows`` rows."""
    if not file.is_file():
        raise DatasetError(
            f"{file} is missing: the dataset is damaged; regenerate it (or the shard)"
        )
    try:
        with pq.ParquetFile(file) as parquet:
            schema, found = parquet.schema_arrow, parquet.metadata.num_rows
    except (pa.ArrowException, OSError) as error:
        raise DatasetError(
            f"{file} is not a readable Parquet file ({error}): it is truncated or corrupt; "
            "regenerate the dataset"
        ) from None
    expected = TABLE_SCHEMAS[name]
    for field in expected:
        index = schema.get_field_index(field.name)
        if index < 0 or schema.field(index).type != field.type:
            got = "is missing" if index < 0 else f"has type {schema.field(index).type}"
            raise DatasetError(
                f"{file}: column {field.name!r} {got}, expected {field.type}; "
                "the file does not belong to this dataset, regenerate it"
            )
    if schema.names != expected.names:
        raise DatasetError(f"{file}: columns {schema.names}, expected {expected.names}")
    if found != rows:
        raise DatasetError(f"{file} has {found} rows, the manifest says {rows}: regenerate it")


def _read_files(files: list[Path], name: str) -> pa.Table:
    schema = TABLE_SCHEMAS[name]
    try:
        return ds.dataset([str(file) for file in files], schema=schema, format="parquet").to_table()
    except (pa.ArrowException, OSError) as error:
        for file in files:  # find the damaged file, for the message
            try:
                pq.read_table(file)
            except (pa.ArrowException, OSError) as file_error:
                raise DatasetError(
                    f"{file} cannot be read ({file_error}): it is corrupt; regenerate the dataset"
                ) from None
        raise DatasetError(
            f"the {name} files of {files[0].parent.parent} cannot be read together ({error}): "
            "regenerate the dataset"
        ) from None


def _is_sorted(table: pa.Table, keys: tuple[str, ...]) -> bool:
    """Whether rows are in lexicographic order of ``keys`` (one vectorised pass)."""
    ordered = np.ones(max(table.num_rows - 1, 0), dtype=bool)  # row i <= row i+1 so far
    tied = np.ones_like(ordered)  # rows i and i+1 equal in the keys so far
    for key in keys:
        difference = np.diff(table.column(key).to_numpy())  # ints: run_id, step, robot
        ordered &= ~tied | (difference >= 0)
        tied &= difference == 0
    return bool(ordered.all())


def _check_names(tables: Iterable[str]) -> tuple[str, ...]:
    if isinstance(tables, str):
        raise InputError(f"tables: expected a sequence of table names such as ({tables!r},)")
    names = tuple(tables)
    unknown = [name for name in names if name not in TABLE_NAMES]
    if unknown or not names:
        raise InputError(
            f"tables: expected one or more of {', '.join(TABLE_NAMES)}, got {list(names)}"
        )
    return tuple(name for name in TABLE_NAMES if name in names)


def _read(
    path: str | os.PathLike[str], names: tuple[str, ...], allow_incomplete: bool
) -> tuple[dict[str, JSONValue], dict[str, pa.Table]]:
    folder = Path(path)
    manifest = load_manifest(folder)
    shards = sorted(manifest["shards"].items(), key=lambda item: int(item[0]))
    if manifest["status"] != "complete" and not allow_incomplete:
        expected = manifest.get("expected_shards")
        of = f"{len(shards)} of {expected} shards" if expected else f"{len(shards)} shards"
        raise DatasetError(
            f"{folder} is incomplete ({of}): rerun the command that wrote it to resume",
            fix=KeywordFix("allow_incomplete", True, "to read the finished shards"),
        )
    tables = {}
    for name in names:
        files = [folder / shard["files"][name] for _, shard in shards]
        for file, (_, shard) in zip(files, shards, strict=True):
            _check_file(file, name, shard["rows"][name])
        table = _read_files(files, name)
        if not _is_sorted(table, SORT_KEYS[name]):
            table = table.sort_by([(key, "ascending") for key in SORT_KEYS[name]])
        tables[name] = table
    return manifest, tables


def read_tables(path: str | os.PathLike[str], *, allow_incomplete: bool = False) -> DatasetTables:
    """Read a whole dataset as validated pyarrow tables (no pandas), rows sorted by key.

    Args:
        path: the dataset folder.
        allow_incomplete: read the finished shards of a dataset still being written.

    Returns:
        The three tables, checked against the schema and each other.

    Raises:
        DatasetError: not a dataset, another schema version, incomplete, or a shard file that
            is missing, corrupt or of another schema; the message names the file and the fix.

    Example:
        >>> read_tables("no/such/folder")
        Traceback (most recent call last):
        ...
        swarmguard.errors.DatasetError: not a swarmguard dataset: no manifest.json in no/such/folder
    """
    _, tables = _read(path, TABLE_NAMES, allow_incomplete)
    return DatasetTables(**tables)  # checks the tables against each other too


def read_dataset(
    path: str | os.PathLike[str],
    *,
    tables: Iterable[str] = TABLE_NAMES,
    allow_incomplete: bool = False,
) -> Dataset:
    """Read a dataset into pandas frames, one per table asked for.

    Args:
        path: the dataset folder.
        tables: the tables to read, among ``"runs"``, ``"robots"`` and ``"steps"``.
        allow_incomplete: read the finished shards of a dataset still being written.

    Returns:
        The dataset; the tables not asked for are None. With all three tables read, they are
        also checked against each other.

    Raises:
        InputError: ``tables`` names an unknown table.
        DatasetError: not a dataset, another schema version, incomplete, or a shard file that
            is missing, corrupt or of another schema; the message names the file and the fix.

    Example:
        >>> import tempfile
        >>> from swarmguard.data import DatasetWriter, example_tables
        >>> with tempfile.TemporaryDirectory() as folder:
        ...     writer = DatasetWriter(folder, {"command": "example"})
        ...     writer.write_shard(0, example_tables(n_runs=3))
        ...     dataset = read_dataset(writer.finish(), tables=["runs"])
        >>> dataset.runs[["run_id", "n_robots", "split"]].to_dict("list"), dataset.steps
        ({'run_id': [0, 1, 2], 'n_robots': [2, 2, 2], 'split': ['train', 'train', 'train']}, None)
    """
    names = _check_names(tables)
    manifest, read = _read(path, names, allow_incomplete)
    if len(read) == len(TABLE_NAMES):
        checked = DatasetTables(**read)
        read = {name: getattr(checked, name) for name in TABLE_NAMES}
    else:
        read = {name: conform_table(name, table) for name, table in read.items()}
    frames = {name: read[name].to_pandas() if name in read else None for name in TABLE_NAMES}
    return Dataset(path=Path(path), manifest=manifest, **frames)
