"""The versioned dataset format: Parquet tables of runs, robots and steps in a folder.

This package owns the stored format and nothing else; it knows no simulation. It defines the
schema of each table (:mod:`swarmguard.data.schema`, version :data:`SCHEMA_VERSION`), validates
tables against it (:class:`DatasetTables`), writes a dataset folder shard by shard with atomic
files and resumption (:class:`DatasetWriter`), and reads it back as pyarrow tables
(:func:`read_tables`), pandas frames or per-run numpy arrays (:func:`read_dataset`), and joins
its robots' ground truth to scores by (run, robot) (:func:`robot_truth`). The layout and every
column are described in ``docs/data-format.md``.
"""

from __future__ import annotations

from swarmguard.data.examples import example_tables
from swarmguard.data.reader import Dataset, RunArrays, read_dataset, read_tables
from swarmguard.data.schema import (
    ROBOTS_SCHEMA,
    RUNS_SCHEMA,
    SCHEMA_VERSION,
    STEPS_SCHEMA,
    TABLE_NAMES,
    TABLE_SCHEMAS,
    DatasetTables,
    conform_table,
)
from swarmguard.data.store import SORT_KEYS, DatasetWriter, JSONValue, load_manifest
from swarmguard.data.truth import RobotTruth, robot_truth

__all__ = [
    "ROBOTS_SCHEMA",
    "RUNS_SCHEMA",
    "SCHEMA_VERSION",
    "SORT_KEYS",
    "STEPS_SCHEMA",
    "TABLE_NAMES",
    "TABLE_SCHEMAS",
    "Dataset",
    "DatasetTables",
    "DatasetWriter",
    "JSONValue",
    "RobotTruth",
    "RunArrays",
    "conform_table",
    "example_tables",
    "load_manifest",
    "read_dataset",
    "read_tables",
    "robot_truth",
]
