"""Writing a dataset folder shard by shard: the manifest, atomic Parquet files and resuming.

A dataset is a folder with ``manifest.json`` and one Parquet file per table per shard::

    DIR/manifest.json
    DIR/runs/part-00000.parquet   DIR/robots/part-00000.parquet   DIR/steps/part-00000.parquet

Every file is written to a temporary name in its final folder, flushed to disk and renamed into
place (``os.replace``), and a shard counts only once the manifest (itself replaced atomically)
lists it: a crash leaves either no trace of a shard or all of it. One process writes a folder at
a time.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import TypeAlias

import pyarrow as pa
import pyarrow.parquet as pq

from swarmguard import __version__
from swarmguard.atomic import write_atomic
from swarmguard.data.schema import SCHEMA_VERSION, TABLE_NAMES, DatasetTables
from swarmguard.errors import DatasetError, InputError, KeywordFix

__all__ = ["FORMAT", "MANIFEST_NAME", "SORT_KEYS", "DatasetWriter", "JSONValue", "load_manifest"]

#: A value that JSON can hold.
JSONValue: TypeAlias = "str | int | float | bool | list[JSONValue] | dict[str, JSONValue] | None"

#: The ``format`` entry of every manifest.
FORMAT = "swarmguard-dataset"

#: Name of the manifest file inside a dataset folder.
MANIFEST_NAME = "manifest.json"

#: The row order of each table in the files and after reading.
SORT_KEYS: dict[str, tuple[str, ...]] = {
    "runs": ("run_id",),
    "robots": ("run_id", "robot"),
    "steps": ("run_id", "step", "robot"),
}

_PART = re.compile(r"part-\d{5,}\.parquet")
_PART_TEMPORARY = re.compile(r"\.part-\d{5,}\.parquet\.[0-9a-f]{32}\.tmp")
_MANIFEST_TEMPORARY = re.compile(re.escape(f".{MANIFEST_NAME}.") + r"[0-9a-f]{32}\.tmp")


def _part_name(index: int) -> str:
    return f"part-{index:05d}.parquet"


def _write_manifest(folder: Path, manifest: dict[str, JSONValue]) -> None:
    text = json.dumps(manifest, indent=2) + "\n"
    write_atomic(folder / MANIFEST_NAME, lambda handle: handle.write(text.encode()))


def _write_parquet(path: Path, table: pa.Table) -> None:
    # Same table, same bytes: pyarrow embeds no timestamp, only its own version.
    write_atomic(path, lambda handle: pq.write_table(table, handle, compression="zstd"))


def _load_json(folder: Path) -> dict[str, JSONValue]:
    """The manifest of ``folder`` as written, if it is a swarmguard manifest at all."""
    file = folder / MANIFEST_NAME
    if not file.is_file():
        raise DatasetError(f"not a swarmguard dataset: no {MANIFEST_NAME} in {folder}")
    try:
        manifest = json.loads(file.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise DatasetError(f"{file} is not valid JSON ({error}): regenerate the dataset") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise DatasetError(f'not a swarmguard dataset: {file} has no "format": "{FORMAT}" entry')
    return manifest


def _check_version(folder: Path, manifest: dict[str, JSONValue]) -> None:
    version = manifest.get("schema_version")
    if version != SCHEMA_VERSION:
        written_by = manifest.get("swarmguard_version", "?")
        raise DatasetError(
            f"{folder} was written with schema version {version}; this swarmguard reads version "
            f"{SCHEMA_VERSION}: regenerate it or use swarmguard {written_by}"
        )


def load_manifest(path: str | os.PathLike[str]) -> dict[str, JSONValue]:
    """Read and check the manifest of a dataset folder: format, schema version, structure.

    Args:
        path: the dataset folder.

    Returns:
        The manifest as a dict (see docs/data-format.md).

    Raises:
        DatasetError: no folder or no manifest, a manifest that is not swarmguard's, one written
            with another schema version, or one with missing entries.

    Example:
        >>> load_manifest("no/such/folder")
        Traceback (most recent call last):
        ...
        swarmguard.errors.DatasetError: not a swarmguard dataset: no manifest.json in no/such/folder
    """
    folder = Path(path)
    manifest = _load_json(folder)
    _check_version(folder, manifest)
    _check_structure(folder / MANIFEST_NAME, manifest)
    return manifest


def _check_structure(file: Path, manifest: dict[str, JSONValue]) -> None:
    problem = None
    if manifest.get("status") not in ("incomplete", "complete"):
        problem = "'status' is neither 'incomplete' nor 'complete'"
    elif not isinstance(manifest.get("job"), dict):
        problem = "'job' is not an object"
    elif not isinstance(manifest.get("shards"), dict):
        problem = "'shards' is not an object"
    else:
        for key, shard in manifest["shards"].items():
            files = shard.get("files") if isinstance(shard, dict) else None
            rows = shard.get("rows") if isinstance(shard, dict) else None
            if not (
                key.isdigit()
                and isinstance(files, dict)
                and isinstance(rows, dict)
                and all(isinstance(files.get(n), str) for n in TABLE_NAMES)
                and all(isinstance(rows.get(n), int) for n in TABLE_NAMES)
            ):
                problem = f"shard {key!r} lacks its files or row counts"
                break
    if problem:
        raise DatasetError(f"{file} is malformed ({problem}): regenerate the dataset")


def _normalise_job(job: Mapping[str, JSONValue]) -> dict[str, JSONValue]:
    if not isinstance(job, Mapping):
        raise InputError(f"job: expected a mapping of JSON values, got {type(job).__name__}")
    try:
        return json.loads(json.dumps(dict(job), allow_nan=False))
    except (TypeError, ValueError) as error:
        raise InputError(f"job: expected JSON values (no NaN/inf) only: {error}") from None


_ABSENT = object()


def _short(value: object) -> str:
    if value is _ABSENT:
        return "(absent)"
    text = json.dumps(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _differences(stored: Mapping[str, JSONValue], job: Mapping[str, JSONValue]) -> list[str]:
    """One ``key: old here, new now`` line per top-level key whose value differs."""
    return [
        f"{key}: {_short(stored.get(key, _ABSENT))} here, {_short(job.get(key, _ABSENT))} now"
        for key in sorted(set(stored) | set(job))
        if stored.get(key, _ABSENT) != job.get(key, _ABSENT)
    ]


class DatasetWriter:
    """Write a dataset folder shard by shard, resuming where a previous run of the same job stopped.

    Opening a folder: a missing or empty folder starts a new dataset; a folder whose manifest
    holds the same ``job`` resumes it (finished shards are kept, see :meth:`completed_shards`);
    a different job is refused unless ``overwrite``, which deletes only the files this class
    writes (the manifest and the ``part-*.parquet`` files of runs/, robots/ and steps/); a
    non-empty folder without a swarmguard manifest is always refused. Temporary files a crash
    left behind, and part files no manifest entry lists, are removed on opening.

    Args:
        path: the dataset folder; created if missing.
        job: everything that determines the dataset's content (the generating command's
            arguments, say), as JSON values; compared key by key when resuming.
        overwrite: replace a dataset of another job (or schema version) in ``path``.
        expected_shards: number of shards the job writes (shards ``0..n-1``), if known; it is
            recorded in the manifest, compared when resuming and checked by :meth:`finish`.

    Raises:
        InputError: ``job`` is not JSON or ``expected_shards`` is not a positive integer.
        DatasetError: ``path`` is a file, holds foreign files, or holds another dataset and
            ``overwrite`` is False.

    Example:
        >>> import tempfile
        >>> from swarmguard.data import example_tables, read_dataset
        >>> with tempfile.TemporaryDirectory() as folder:
        ...     writer = DatasetWriter(folder, {"command": "example"}, expected_shards=2)
        ...     writer.write_shard(0, example_tables(n_runs=2))
        ...     writer.write_shard(1, example_tables(first_run_id=2))
        ...     DatasetWriter(folder, {"command": "example"}, expected_shards=2).completed_shards()
        ...     dataset = read_dataset(writer.finish())
        {0, 1}
        >>> dataset.runs["run_id"].tolist()
        [0, 1, 2]
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        job: Mapping[str, JSONValue],
        *,
        overwrite: bool = False,
        expected_shards: int | None = None,
    ) -> None:
        if expected_shards is not None and (
            isinstance(expected_shards, bool)
            or not isinstance(expected_shards, int)
            or expected_shards < 1
        ):
            raise InputError(f"expected_shards: expected an integer >= 1, got {expected_shards!r}")
        self._path = Path(path)
        self._job = _normalise_job(job)
        self._expected = expected_shards
        self._manifest = self._open(overwrite)
        for name in TABLE_NAMES:
            (self._path / name).mkdir(exist_ok=True)
        self._run_ids = self._stored_run_ids()

    @property
    def path(self) -> Path:
        """The dataset folder."""
        return self._path

    def completed_shards(self) -> set[int]:
        """Indices of the shards the manifest lists as written."""
        return {int(key) for key in self._manifest["shards"]}

    def _open(self, overwrite: bool) -> dict[str, JSONValue]:
        folder = self._path
        if folder.exists() and not folder.is_dir():
            raise DatasetError(f"{folder} is a file, not a folder: choose a folder for the dataset")
        folder.mkdir(parents=True, exist_ok=True)
        for entry in folder.iterdir():
            if _MANIFEST_TEMPORARY.fullmatch(entry.name):
                entry.unlink()
        if not (folder / MANIFEST_NAME).exists():
            if any(folder.iterdir()):
                raise DatasetError(
                    f"{folder} is not empty and holds no swarmguard dataset ({MANIFEST_NAME}): "
                    "choose an empty or new folder (swarmguard never deletes others' files)"
                )
            return self._start()
        manifest = _load_json(folder)  # a foreign manifest.json is refused, overwrite or not
        try:
            _check_version(folder, manifest)
            _check_structure(folder / MANIFEST_NAME, manifest)
        except DatasetError:
            if overwrite:
                return self._start()
            raise
        differences = _differences(manifest["job"], self._job)
        stored_count = manifest.get("expected_shards")
        if self._expected is not None and stored_count != self._expected:
            differences.append(f"expected_shards: {stored_count} here, {self._expected} now")
        if differences:
            if not overwrite:
                raise DatasetError(
                    f"{folder} holds a different dataset ({'; '.join(differences)}): "
                    "choose another output folder",
                    fix=KeywordFix("overwrite", True, "to replace it"),
                )
            return self._start()
        if self._expected is None:
            self._expected = stored_count
        self._remove_parts(keep={int(key) for key in manifest["shards"]})
        return manifest

    def _remove_parts(self, keep: set[int]) -> None:
        """Delete temporary files and part files of shards not in ``keep``; never other files."""
        for name in TABLE_NAMES:
            table_folder = self._path / name
            if not table_folder.is_dir():
                continue
            for entry in table_folder.iterdir():
                orphan = _PART.fullmatch(entry.name) and int(entry.name[5:-8]) not in keep
                if orphan or _PART_TEMPORARY.fullmatch(entry.name):
                    entry.unlink()

    def _start(self) -> dict[str, JSONValue]:
        # The new manifest replaces the old one first: a crash then leaves a fresh dataset whose
        # old part files the next opening removes, never part files without a manifest.
        manifest: dict[str, JSONValue] = {
            "format": FORMAT,
            "schema_version": SCHEMA_VERSION,
            "swarmguard_version": __version__,
            "status": "incomplete",
            "expected_shards": self._expected,
            "job": self._job,
            "shards": {},
        }
        _write_manifest(self._path, manifest)
        self._remove_parts(keep=set())
        return manifest

    def _stored_run_ids(self) -> set[int]:
        run_ids: set[int] = set()
        for shard in self._manifest["shards"].values():
            file = self._path / shard["files"]["runs"]
            try:
                column = pq.read_table(file, columns=["run_id"]).column("run_id")
            except (pa.ArrowException, OSError) as error:
                raise DatasetError(
                    f"{file} cannot be read ({error}): the dataset is damaged; delete its folder",
                    fix=KeywordFix("overwrite", True, "to start it again"),
                ) from None
            run_ids.update(column.to_pylist())
        return run_ids

    def write_shard(self, index: int, tables: DatasetTables) -> None:
        """Write one shard's three tables atomically and record it in the manifest.

        Rows are stored sorted by :data:`SORT_KEYS`. The shard counts as written only once the
        manifest lists it; a crash before leaves files that the next opening removes.

        Args:
            index: shard number >= 0 (below ``expected_shards`` when given).
            tables: the shard's rows, at least one run; run ids new to the dataset.

        Raises:
            InputError: ``index`` or ``tables`` has the wrong type or range.
            DatasetError: the shard is already complete, holds no run, or repeats a run id of
                another shard.
        """
        if isinstance(index, bool) or not isinstance(index, int) or index < 0:
            raise InputError(f"index: expected an integer >= 0, got {index!r}")
        if self._expected is not None and index >= self._expected:
            raise InputError(f"index: expected < expected_shards = {self._expected}, got {index}")
        if not isinstance(tables, DatasetTables):
            raise InputError(f"tables: expected DatasetTables, got {type(tables).__name__}")
        if index in self.completed_shards():
            raise DatasetError(
                f"shard {index} of {self._path} is already complete: "
                "write only the shards missing from completed_shards()"
            )
        if tables.runs.num_rows == 0:
            raise DatasetError(f"shard {index}: the runs table is empty; a shard holds >= 1 run")
        run_ids = tables.runs.column("run_id").to_pylist()
        repeated = sorted(self._run_ids.intersection(run_ids))
        if repeated:
            raise DatasetError(
                f"shard {index}: run_id {repeated[0]} is already in another shard of "
                f"{self._path}; run ids are unique within a dataset"
            )
        files = {name: f"{name}/{_part_name(index)}" for name in TABLE_NAMES}
        for name in TABLE_NAMES:
            table = getattr(tables, name).sort_by([(key, "ascending") for key in SORT_KEYS[name]])
            _write_parquet(self._path / files[name], table)
        shard = {
            "files": files,
            "run_ids": [min(run_ids), max(run_ids)],
            "rows": {name: getattr(tables, name).num_rows for name in TABLE_NAMES},
        }
        shards = dict(sorted({**self._manifest["shards"], str(index): shard}.items(), key=_index))
        manifest = {**self._manifest, "status": "incomplete", "shards": shards}
        _write_manifest(self._path, manifest)
        self._manifest = manifest
        self._run_ids.update(run_ids)

    def finish(self, expected_shards: int | None = None) -> Path:
        """Check that every shard is written and mark the dataset complete.

        Part files no shard entry lists (left by a failed :meth:`write_shard`) are removed, so
        every ``part-*.parquet`` of a complete dataset belongs to it.

        Args:
            expected_shards: number of shards ``n``; shards ``0..n-1`` must all be written and
                no other. Defaults to the writer's ``expected_shards``; without either, the
                shards written so far make the dataset.

        Returns:
            The dataset folder, ready for :func:`~swarmguard.data.read_dataset`.

        Raises:
            InputError: ``expected_shards`` disagrees with the writer's.
            DatasetError: shards are missing or beyond ``expected_shards``.
        """
        if expected_shards is not None and self._expected not in (None, expected_shards):
            raise InputError(
                f"expected_shards: the writer was opened with {self._expected}, "
                f"got {expected_shards}"
            )
        count = expected_shards if expected_shards is not None else self._expected
        done = self.completed_shards()
        if count is not None:
            missing = sorted(set(range(count)) - done)
            if missing:
                raise DatasetError(
                    f"{self._path} is missing {len(missing)} of {count} shards "
                    f"(first: {missing[0]}): rerun the same command to resume"
                )
            beyond = sorted(i for i in done if i >= count)
            if beyond:
                raise DatasetError(
                    f"{self._path} holds shards beyond the expected {count} (first: {beyond[0]})"
                )
        self._remove_parts(keep=done)  # files of a failed write_shard in this session
        manifest = {
            **self._manifest,
            "status": "complete",
            "expected_shards": count if count is not None else len(done),
        }
        _write_manifest(self._path, manifest)
        self._manifest = manifest
        return self._path


def _index(item: tuple[str, JSONValue]) -> int:
    return int(item[0])
