"""Version 2 of the dataset tables: runs, robots and steps, as pyarrow schemas.

Every field carries its unit (``b"unit"``: ``"m"``, ``"m2"``, ``"s"``, ``"m/s"`` or ``""`` for
identifiers, counts, flags, text and pure numbers) and a one-line meaning (``b"description"``) in
its field metadata; every schema carries ``b"swarmguard_schema_version"`` and ``b"table"``.
Columns are never nullable: "no value" is NaN for floats, -1 for indices and ``""`` for text.
Any change of columns bumps :data:`SCHEMA_VERSION`.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import pyarrow as pa
import pyarrow.compute as pc
from numpy.typing import ArrayLike

from swarmguard.data._consistency import check_consistency
from swarmguard.errors import DatasetError, InputError

__all__ = [
    "ROBOTS_SCHEMA",
    "RUNS_SCHEMA",
    "SCHEMA_VERSION",
    "STEPS_SCHEMA",
    "TABLE_NAMES",
    "TABLE_SCHEMAS",
    "DatasetTables",
    "conform_table",
]

#: Version of the table layout; readers refuse any other version.
SCHEMA_VERSION = 2

#: The tables of a dataset, in the order they are written and read.
TABLE_NAMES = ("runs", "robots", "steps")

_FLOAT_LIST = pa.list_(pa.float64())


def _field(name: str, kind: pa.DataType, unit: str, description: str) -> pa.Field:
    metadata = {b"unit": unit.encode(), b"description": description.encode()}
    return pa.field(name, kind, nullable=False, metadata=metadata)


def _schema(table: str, fields: list[pa.Field]) -> pa.Schema:
    metadata = {
        b"swarmguard_schema_version": str(SCHEMA_VERSION).encode(),
        b"table": table.encode(),
    }
    return pa.schema(fields, metadata=metadata)


RUNS_SCHEMA = _schema(
    "runs",
    [
        _field("run_id", pa.int64(), "", "Identifier of the run, unique within the dataset"),
        _field("seed", pa.int64(), "", "Seed of the random generator that produced the run"),
        _field(
            "split", pa.string(), "", "Split of the run (train, validation, tuning, test) or ''"
        ),
        _field("preset", pa.string(), "", "Name of the scenario preset the run was sampled from"),
        _field("n_robots", pa.int32(), "", "Number of robots N"),
        _field("n_steps", pa.int32(), "", "Number of steps T simulated (T + 1 step boundaries)"),
        _field("converged", pa.bool_(), "", "Whether the swarm converged within max_steps"),
        _field("n_vertices", pa.int32(), "", "Number of vertices V of the deployment polygon"),
        _field("polygon_x", _FLOAT_LIST, "m", "x of the polygon's vertices, counter-clockwise"),
        _field("polygon_y", _FLOAT_LIST, "m", "y of the polygon's vertices, counter-clockwise"),
        _field("area_m2", pa.float64(), "m2", "Area of the deployment polygon"),
        _field("communication_interval_s", pa.float64(), "s", "Duration of one step"),
        _field("control_intervals_per_step", pa.int32(), "", "Control intervals in one step"),
        _field("control_interval_s", pa.float64(), "s", "Duration of one control interval"),
        _field("max_speed_mps", pa.float64(), "m/s", "Largest speed of a robot"),
        _field("convergence_threshold_m", pa.float64(), "m", "Distance under which robots settle"),
        _field("max_steps", pa.int32(), "", "Largest number of steps the run was allowed"),
        _field("dynamics", pa.string(), "", "Name of the robots' motion model"),
        _field("countermeasure", pa.bool_(), "", "Whether flagged robots were ignored by the rest"),
        _field("parameters_json", pa.string(), "", "Every setting of the run, as a JSON object"),
    ],
)

ROBOTS_SCHEMA = _schema(
    "robots",
    [
        _field("run_id", pa.int64(), "", "Run the robot belongs to (runs.run_id)"),
        _field("robot", pa.int32(), "", "Index of the robot within its run, 0..N-1"),
        _field("behaviour", pa.string(), "", "Name of the robot's behaviour"),
        _field("label", pa.int32(), "", "Class label of the behaviour (0: normal)"),
        _field("is_antagonist", pa.bool_(), "", "Whether the robot is an antagonist"),
        _field("roi_x", pa.float64(), "m", "x of the robot's region of interest, NaN: none"),
        _field("roi_y", pa.float64(), "m", "y of the robot's region of interest, NaN: none"),
        _field("success", pa.bool_(), "", "Whether the robot's behaviour reached its goal"),
        _field("lagging_wheel", pa.int8(), "", "Index of the robot's lagging wheel, -1: none"),
        _field("speed_limit_mps", pa.float64(), "m/s", "Speed limit of the robot"),
        _field("gain_scale", pa.float64(), "", "Factor on the robot's control gain (1: nominal)"),
        _field("flagged_step", pa.int32(), "", "Step at which the robot was flagged, -1: never"),
        _field("behaviour_parameters_json", pa.string(), "", "Behaviour's settings, as JSON"),
        _field("hardware_id", pa.int32(), "", "The real robot's messaging id, -1: simulated"),
    ],
)

STEPS_SCHEMA = _schema(
    "steps",
    [
        _field("run_id", pa.int64(), "", "Run the row belongs to (runs.run_id)"),
        _field("step", pa.int32(), "", "Step boundary t, 0..T"),
        _field("robot", pa.int32(), "", "Index of the robot within its run, 0..N-1"),
        _field("time_s", pa.float64(), "s", "Time of the step boundary since the run started"),
        _field("broadcast_x", pa.float64(), "m", "x the robot broadcast at t"),
        _field("broadcast_y", pa.float64(), "m", "y the robot broadcast at t"),
        _field("true_x", pa.float64(), "m", "True x of the robot at t"),
        _field("true_y", pa.float64(), "m", "True y of the robot at t"),
        _field(
            "target_x", pa.float64(), "m", "x of the target of the step starting at t, NaN at T"
        ),
        _field(
            "target_y", pa.float64(), "m", "y of the target of the step starting at t, NaN at T"
        ),
        _field(
            "intermediate_x",
            _FLOAT_LIST,
            "m",
            "True x measured during the step starting at t (empty: not recorded)",
        ),
        _field(
            "intermediate_y",
            _FLOAT_LIST,
            "m",
            "True y measured during the step starting at t (empty: not recorded)",
        ),
    ],
)

#: The schema of each table, by table name.
TABLE_SCHEMAS: dict[str, pa.Schema] = {
    "runs": RUNS_SCHEMA,
    "robots": ROBOTS_SCHEMA,
    "steps": STEPS_SCHEMA,
}


def _convertible(source: pa.DataType, target: pa.DataType) -> bool:
    """Whether ``source`` values may be cast to ``target`` (a safe cast still checks each value)."""
    if pa.types.is_null(source):
        return True
    if pa.types.is_dictionary(source):
        return _convertible(source.value_type, target)
    if pa.types.is_integer(target):
        return pa.types.is_integer(source)
    if pa.types.is_floating(target):
        return pa.types.is_integer(source) or pa.types.is_floating(source)
    if pa.types.is_boolean(target):
        return pa.types.is_boolean(source)
    if pa.types.is_string(target):
        return pa.types.is_string(source) or pa.types.is_large_string(source)
    lists = (pa.types.is_list, pa.types.is_large_list, pa.types.is_fixed_size_list)
    return any(is_list(source) for is_list in lists) and _convertible(
        source.value_type, target.value_type
    )


def _conform_column(table: str, field: pa.Field, column: pa.ChunkedArray) -> pa.ChunkedArray:
    where = f"{table} table, column {field.name!r}"
    if column.type != field.type:
        if not _convertible(column.type, field.type):
            raise DatasetError(f"{where}: expected {field.type}, got {column.type}")
        try:
            column = column.cast(field.type, safe=True)
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError) as error:
            raise DatasetError(
                f"{where}: values do not fit {field.type} ({error}); store them as {field.type}"
            ) from None
    missing = column.null_count
    if pa.types.is_list(field.type):
        missing += pc.list_flatten(column).null_count
    if missing:
        raise DatasetError(
            f"{where}: {missing} missing (null) values; columns are never null, "
            "write NaN for no number, -1 for no index and '' for no text"
        )
    return column


def _check_names(name: str, names: list[str]) -> None:
    """Require exactly the schema's column names, in any order."""
    expected = TABLE_SCHEMAS[name].names
    missing = [column for column in expected if column not in names]
    if missing:
        more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
        raise DatasetError(
            f"{name} table: missing column {missing[0]!r}{more}; "
            "the columns of each table are listed in docs/data-format.md"
        )
    extra = [column for column in names if column not in expected]
    if extra:
        hint = (
            " (pyarrow's Table.from_pandas keeps the index unless preserve_index is False)"
            if extra[0].startswith("__index_level_")
            else ""
        )
        raise DatasetError(
            f"{name} table: unexpected column {extra[0]!r}; drop it{hint} "
            f"(version {SCHEMA_VERSION} has exactly the columns in docs/data-format.md)"
        )


def conform_table(name: str, table: pa.Table) -> pa.Table:
    """Check a table's columns against its schema and cast them safely to the exact types.

    Args:
        name: ``"runs"``, ``"robots"`` or ``"steps"``.
        table: the columns of :data:`TABLE_SCHEMAS` ``[name]``, in that order; any type that
            converts without loss (``int64`` values that fit ``int32``, say).

    Returns:
        The table with the exact schema, field metadata included.

    Raises:
        InputError: ``name`` is not a table name.
        DatasetError: a column is missing, extra, out of order, of the wrong kind, holds values
            that do not fit its type, or holds nulls; the message names the table and column.

    Example:
        >>> conform_table("runs", pa.table({"run_id": [1, 2]}))
        Traceback (most recent call last):
        ...
        swarmguard.errors.DatasetError: runs table: missing column 'seed' (and 18 more); ...
    """
    if name not in TABLE_SCHEMAS:
        raise InputError(f"name: expected one of {', '.join(TABLE_NAMES)}, got {name!r}")
    if not isinstance(table, pa.Table):
        raise DatasetError(f"{name} table: expected a pyarrow.Table, got {type(table).__name__}")
    schema = TABLE_SCHEMAS[name]
    names, expected = table.column_names, schema.names
    _check_names(name, names)
    if names != expected:
        raise DatasetError(
            f"{name} table: columns out of order or repeated ({names}); "
            f"select them in schema order: table.select(TABLE_SCHEMAS[{name!r}].names)"
        )
    columns = [_conform_column(name, field, table.column(i)) for i, field in enumerate(schema)]
    return pa.Table.from_arrays(columns, schema=schema)


@dataclass(frozen=True, eq=False)
class DatasetTables:
    """The three tables of a dataset (or of one shard), validated against version 1.

    On creation each table is checked and cast to its exact schema (:func:`conform_table`), and
    the tables are checked against each other: run ids are unique in ``runs``; every ``run_id``
    of ``robots`` and ``steps`` appears in ``runs``; each run has ``n_robots`` robot rows
    (robots 0..N-1) and ``n_robots × (n_steps + 1)`` step rows (every robot at t = 0..T); the
    polygon lists hold ``n_vertices`` coordinates. Row order is free. Compare two instances
    table by table (``pyarrow.Table.equals``; NaN is not equal to NaN there).

    Attributes:
        runs: (R rows) one row per run, :data:`RUNS_SCHEMA`.
        robots: (R·N rows) one row per robot of a run, :data:`ROBOTS_SCHEMA`.
        steps: (R·(T+1)·N rows) one row per robot per step boundary, :data:`STEPS_SCHEMA`.

    Raises:
        DatasetError: a table does not match its schema or the tables disagree; the message
            names the table and column.

    Example:
        >>> from swarmguard.data import example_tables
        >>> tables = example_tables(n_runs=2, n_robots=3, n_steps=4)
        >>> tables.runs.num_rows, tables.robots.num_rows, tables.steps.num_rows
        (2, 6, 30)
        >>> DatasetTables(tables.runs, tables.robots, tables.steps.slice(1))
        Traceback (most recent call last):
        ...
        swarmguard.errors.DatasetError: steps table: run_id 0 has 14 rows, but its runs row says ...
    """

    runs: pa.Table
    robots: pa.Table
    steps: pa.Table

    def __post_init__(self) -> None:
        for name in TABLE_NAMES:
            object.__setattr__(self, name, conform_table(name, getattr(self, name)))
        check_consistency(self.runs, self.robots, self.steps)

    @classmethod
    def from_columns(
        cls,
        runs: Mapping[str, ArrayLike],
        robots: Mapping[str, ArrayLike],
        steps: Mapping[str, ArrayLike],
    ) -> DatasetTables:
        """Build the tables from plain columns: numpy arrays or Python lists, by column name.

        Args:
            runs: every column of :data:`RUNS_SCHEMA`, each of length R; ``polygon_x`` and
                ``polygon_y`` as R 1-D arrays (V_r,) float64, metres.
            robots: every column of :data:`ROBOTS_SCHEMA`, each of length R·N.
            steps: every column of :data:`STEPS_SCHEMA`, each of length R·(T+1)·N.

        Returns:
            The validated tables.

        Raises:
            DatasetError: a column is missing, unknown, not convertible or the wrong length, or
                the tables disagree (see :class:`DatasetTables`).

        Example:
            >>> from swarmguard.data import example_tables
            >>> columns = {n: example_tables().runs[n].to_pylist() for n in RUNS_SCHEMA.names}
            >>> columns["n_robots"] = [3]
            >>> DatasetTables.from_columns(columns, {}, {})
            Traceback (most recent call last):
            ...
            swarmguard.errors.DatasetError: robots table: missing column 'run_id' (and 13 more); ...
        """
        return cls(
            runs=_table_from_columns("runs", runs),
            robots=_table_from_columns("robots", robots),
            steps=_table_from_columns("steps", steps),
        )

    @classmethod
    def concat(cls, parts: Iterable[DatasetTables]) -> DatasetTables:
        """Stack the rows of several tables (shards, say) into one, validated again.

        Args:
            parts: at least one :class:`DatasetTables`; run ids must not repeat across parts.

        Returns:
            The concatenated tables, rows in the order of ``parts``.

        Raises:
            InputError: ``parts`` is empty or holds something else than DatasetTables.
            DatasetError: a run id appears in more than one part.

        Example:
            >>> from swarmguard.data import example_tables
            >>> both = DatasetTables.concat([example_tables(), example_tables(first_run_id=5)])
            >>> both.runs["run_id"].to_pylist()
            [0, 5]
        """
        parts = list(parts)
        if not parts or not all(isinstance(part, DatasetTables) for part in parts):
            raise InputError("parts: expected one or more DatasetTables")
        tables = {
            name: pa.concat_tables([getattr(part, name) for part in parts]) for name in TABLE_NAMES
        }
        return cls(**tables)


def _table_from_columns(name: str, columns: Mapping[str, ArrayLike]) -> pa.Table:
    if not isinstance(columns, Mapping):
        raise DatasetError(f"{name} table: expected a mapping of column name to values")
    schema = TABLE_SCHEMAS[name]
    _check_names(name, list(columns))
    arrays = []
    for field in schema:
        kind = field.type if pa.types.is_list(field.type) else None
        try:
            arrays.append(pa.array(columns[field.name], type=kind, from_pandas=False))
        except (pa.ArrowInvalid, pa.ArrowTypeError, TypeError, ValueError) as error:
            raise DatasetError(
                f"{name} table, column {field.name!r}: cannot convert to {field.type} ({error})"
            ) from None
    lengths = {field.name: len(array) for field, array in zip(schema, arrays, strict=True)}
    if len(set(lengths.values())) > 1:
        raise DatasetError(f"{name} table: columns of different lengths {lengths}")
    return pa.Table.from_arrays(arrays, names=schema.names)
