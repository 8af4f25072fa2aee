"""The version-1 schemas and the validation of DatasetTables."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable

import numpy as np
import pyarrow as pa
import pytest

from swarmguard.data import (
    ROBOTS_SCHEMA,
    RUNS_SCHEMA,
    SCHEMA_VERSION,
    STEPS_SCHEMA,
    TABLE_SCHEMAS,
    DatasetTables,
    conform_table,
    example_tables,
)
from swarmguard.errors import DatasetError, InputError

F64, I64, I32, STR, BOOL = pa.float64(), pa.int64(), pa.int32(), pa.string(), pa.bool_()
LIST = pa.list_(pa.float64())

EXPECTED = {
    "runs": [
        ("run_id", I64), ("seed", I64), ("split", STR), ("preset", STR), ("n_robots", I32),
        ("n_steps", I32), ("converged", BOOL), ("n_vertices", I32), ("polygon_x", LIST),
        ("polygon_y", LIST), ("area_m2", F64), ("communication_interval_s", F64),
        ("control_intervals_per_step", I32), ("control_interval_s", F64),
        ("max_speed_mps", F64), ("convergence_threshold_m", F64), ("max_steps", I32),
        ("dynamics", STR), ("countermeasure", BOOL), ("parameters_json", STR),
    ],
    "robots": [
        ("run_id", I64), ("robot", I32), ("behaviour", STR), ("label", I32),
        ("is_antagonist", BOOL), ("roi_x", F64), ("roi_y", F64), ("success", BOOL),
        ("lagging_wheel", pa.int8()), ("speed_limit_mps", F64), ("gain_scale", F64),
        ("flagged_step", I32), ("behaviour_parameters_json", STR), ("hardware_id", I32),
    ],
    "steps": [
        ("run_id", I64), ("step", I32), ("robot", I32), ("time_s", F64), ("broadcast_x", F64),
        ("broadcast_y", F64), ("true_x", F64), ("true_y", F64), ("target_x", F64),
        ("target_y", F64), ("intermediate_x", pa.list_(F64)), ("intermediate_y", pa.list_(F64)),
    ],
}  # fmt: skip


def columns_of(tables: DatasetTables) -> dict[str, dict[str, list]]:
    """Plain Python columns of each table, to edit and rebuild."""
    return {name: getattr(tables, name).to_pydict() for name in ("runs", "robots", "steps")}


def rebuild(columns: dict[str, dict[str, list]]) -> DatasetTables:
    return DatasetTables.from_columns(columns["runs"], columns["robots"], columns["steps"])


@pytest.mark.parametrize("name", ["runs", "robots", "steps"])
def test_schema_has_exactly_the_version_1_columns(name: str) -> None:
    schema = TABLE_SCHEMAS[name]
    assert [(field.name, field.type) for field in schema] == EXPECTED[name]
    assert schema.metadata == {b"swarmguard_schema_version": b"2", b"table": name.encode()}
    for field in schema:
        assert not field.nullable
        assert set(field.metadata) == {b"unit", b"description"}
        assert field.metadata[b"description"], field.name
    assert SCHEMA_VERSION == 2
    assert {"runs": RUNS_SCHEMA, "robots": ROBOTS_SCHEMA, "steps": STEPS_SCHEMA}[name] is schema


def test_units_are_si() -> None:
    units = {f.name: f.metadata[b"unit"] for s in TABLE_SCHEMAS.values() for f in s}
    assert units["polygon_x"] == units["true_x"] == units["roi_y"] == b"m"
    assert units["time_s"] == units["control_interval_s"] == b"s"
    assert units["max_speed_mps"] == units["speed_limit_mps"] == b"m/s"
    assert units["area_m2"] == b"m2"
    assert units["run_id"] == units["label"] == b""


def test_from_columns_rebuilds_the_same_tables_with_exact_types(
    assert_tables_equal: Callable[[pa.Table, pa.Table], None],
) -> None:
    tables = example_tables(n_runs=3, n_robots=4, n_steps=2)
    again = rebuild(columns_of(tables))
    for name in ("runs", "robots", "steps"):
        assert_tables_equal(getattr(again, name), getattr(tables, name))
        assert getattr(again, name).schema.equals(TABLE_SCHEMAS[name], check_metadata=True)


def test_safe_casts_are_applied() -> None:
    columns = columns_of(example_tables(n_runs=2))
    columns["runs"]["n_robots"] = np.array([2, 2], dtype=np.int64)  # fits int32
    columns["runs"]["area_m2"] = np.array([100, 100], dtype=np.int16)  # int -> float64
    columns["robots"]["lagging_wheel"] = np.array([-1, 0, 3, -1], dtype=np.int64)
    tables = rebuild(columns)
    assert tables.runs.schema.field("n_robots").type == pa.int32()
    assert tables.runs.column("area_m2").to_pylist() == [100.0, 100.0]
    assert tables.robots.column("lagging_wheel").type == pa.int8()


def test_tables_of_pyarrow_are_cast_and_keep_metadata() -> None:
    tables = example_tables()
    wide = [(f.name, pa.int64() if f.type == pa.int32() else f.type) for f in ROBOTS_SCHEMA]
    loose = tables.robots.cast(pa.schema(wide))
    assert loose.schema.field("label").type == pa.int64()
    again = DatasetTables(tables.runs, loose, tables.steps)
    assert again.robots.schema.equals(ROBOTS_SCHEMA, check_metadata=True)


def test_missing_column_is_named() -> None:
    tables = example_tables()
    with pytest.raises(DatasetError, match=r"robots table: missing column 'success'"):
        DatasetTables(tables.runs, tables.robots.drop_columns("success"), tables.steps)
    columns = columns_of(tables)
    del columns["steps"]["true_y"]
    with pytest.raises(DatasetError, match=r"steps table: missing column 'true_y'"):
        rebuild(columns)


def test_extra_column_is_named() -> None:
    tables = example_tables()
    runs = tables.runs.append_column("colour", pa.array(["red"]))
    with pytest.raises(DatasetError, match=r"runs table: unexpected column 'colour'"):
        DatasetTables(runs, tables.robots, tables.steps)
    columns = columns_of(tables)
    columns["steps"]["speed"] = [0.0] * 4
    with pytest.raises(DatasetError, match=r"steps table: unexpected column 'speed'"):
        rebuild(columns)


def test_pandas_index_column_gets_a_hint() -> None:
    frame = example_tables().runs.to_pandas().set_index("seed", drop=False)
    frame.index = frame.index + 1  # a non-default index travels as a column
    with pytest.raises(
        DatasetError, match=r"unexpected column '__index_level_0__'.*preserve_index"
    ):
        conform_table("runs", pa.Table.from_pandas(frame))


def test_column_order_is_checked() -> None:
    steps = example_tables().steps
    shuffled = steps.select(["step", "run_id", *steps.column_names[2:]])
    with pytest.raises(DatasetError, match=r"steps table: columns out of order"):
        conform_table("steps", shuffled)


@pytest.mark.parametrize(
    ("table", "column", "values", "pattern"),
    [
        ("runs", "seed", ["7"], r"runs table, column 'seed': expected int64, got string"),
        ("runs", "converged", [1], r"runs table, column 'converged': expected bool, got int64"),
        ("robots", "label", [0.0, 1.0], r"column 'label': expected int32, got double"),
        ("robots", "behaviour", [1, 2], r"robots table, column 'behaviour': expected string"),
        ("runs", "polygon_x", [["a", "b", "c", "d"]], r"column 'polygon_x': cannot convert"),
    ],
)  # fmt: skip
def test_wrong_type_is_named(table: str, column: str, values: list, pattern: str) -> None:
    columns = columns_of(example_tables())
    columns[table][column] = values
    with pytest.raises(DatasetError, match=pattern):
        rebuild(columns)


@pytest.mark.parametrize(
    ("table", "column", "values"),
    [
        ("runs", "n_robots", np.array([2**40])),
        ("robots", "lagging_wheel", np.array([-1, 300])),
        ("steps", "step", np.array([0, 0, 2**31, 1])),
    ],
)
def test_unsafe_cast_is_refused(table: str, column: str, values: np.ndarray) -> None:
    columns = columns_of(example_tables())
    columns[table][column] = values
    with pytest.raises(DatasetError, match=rf"{table} table, column '{column}': values do not fit"):
        rebuild(columns)


def test_nulls_are_refused() -> None:
    columns = columns_of(example_tables())
    columns["robots"]["roi_x"] = [None, 1.0]
    with pytest.raises(DatasetError, match=r"column 'roi_x': 1 missing \(null\) values.*NaN"):
        rebuild(columns)
    columns = columns_of(example_tables())
    columns["runs"]["polygon_y"] = [[0.0, None, 1.0, 1.0]]
    with pytest.raises(DatasetError, match=r"column 'polygon_y': 1 missing"):
        rebuild(columns)


def test_nan_is_kept_as_a_value() -> None:
    columns = columns_of(example_tables())
    columns["robots"]["roi_x"] = np.array([np.nan, 2.5])
    tables = rebuild(columns)
    assert np.isnan(tables.robots.column("roi_x").to_numpy()[0])


def test_columns_of_different_lengths_are_refused() -> None:
    columns = columns_of(example_tables())
    columns["robots"]["label"] = [0, 0, 0]
    with pytest.raises(DatasetError, match=r"robots table: columns of different lengths"):
        rebuild(columns)


def test_orphan_run_id_is_named() -> None:
    columns = columns_of(example_tables(n_robots=2))
    columns["robots"]["run_id"] = [0, 9]
    with pytest.raises(DatasetError, match=r"robots table, column 'run_id': run_id 9 does not"):
        rebuild(columns)
    columns = columns_of(example_tables(n_robots=1, n_steps=1))
    columns["steps"]["run_id"] = [0, 4]
    with pytest.raises(DatasetError, match=r"steps table, column 'run_id': run_id 4 does not"):
        rebuild(columns)


def test_inconsistent_counts_are_named() -> None:
    tables = example_tables(n_runs=2, n_robots=3, n_steps=2)
    with pytest.raises(DatasetError, match=r"robots table: run_id 1 has 2 rows.*n_robots = 3"):
        DatasetTables(tables.runs, tables.robots.slice(0, 5), tables.steps)
    with pytest.raises(DatasetError, match=r"steps table: run_id 1 has 8 rows.*= 9"):
        DatasetTables(tables.runs, tables.robots, tables.steps.slice(0, 17))
    columns = columns_of(tables)
    columns["runs"]["n_steps"] = [2, 3]
    with pytest.raises(DatasetError, match=r"steps table: run_id 1 has 9 rows.*= 12"):
        rebuild(columns)


def test_repeated_or_out_of_range_indices_are_refused() -> None:
    columns = columns_of(example_tables(n_robots=3))
    columns["robots"]["robot"] = [0, 1, 1]
    with pytest.raises(DatasetError, match=r"robots table: a run holds the same robot twice"):
        rebuild(columns)
    columns = columns_of(example_tables(n_robots=3))
    columns["robots"]["robot"] = [0, 1, 3]
    with pytest.raises(DatasetError, match=r"robots table, column 'robot': 3 at row 2"):
        rebuild(columns)
    columns = columns_of(example_tables(n_robots=1, n_steps=2))
    columns["steps"]["step"] = [0, 1, 1]
    with pytest.raises(DatasetError, match=r"steps table: a run holds the same \(step, robot\)"):
        rebuild(columns)
    columns["steps"]["step"] = [0, 1, 3]
    with pytest.raises(DatasetError, match=r"steps table, column 'step': 3 at row 2"):
        rebuild(columns)


def test_runs_are_checked() -> None:
    columns = columns_of(example_tables(n_runs=2))
    columns["runs"]["run_id"] = [3, 3]
    with pytest.raises(DatasetError, match=r"column 'run_id': run_id 3 appears more than once"):
        rebuild(columns)
    columns = columns_of(example_tables())
    columns["runs"]["n_vertices"] = [5]
    with pytest.raises(DatasetError, match=r"column 'polygon_x': expected n_vertices values"):
        rebuild(columns)


def test_row_order_is_free() -> None:
    tables = example_tables(n_runs=2, n_robots=3, n_steps=2)
    order = np.random.default_rng(0).permutation(tables.steps.num_rows)
    shuffled = DatasetTables(tables.runs.take([1, 0]), tables.robots, tables.steps.take(order))
    assert shuffled.runs.column("run_id").to_pylist() == [1, 0]


def test_concat_stacks_and_revalidates() -> None:
    first, second = example_tables(n_runs=2), example_tables(n_robots=3, first_run_id=2)
    both = DatasetTables.concat([first, second])
    assert both.runs.column("run_id").to_pylist() == [0, 1, 2]
    assert both.steps.num_rows == first.steps.num_rows + second.steps.num_rows
    with pytest.raises(DatasetError, match=r"run_id 0 appears more than once"):
        DatasetTables.concat([first, first])
    with pytest.raises(InputError, match=r"parts: expected one or more DatasetTables"):
        DatasetTables.concat([])


def test_errors_are_input_errors() -> None:
    with pytest.raises(ValueError, match=r"name: expected one of runs, robots, steps"):
        conform_table("run", example_tables().runs)
    assert issubclass(DatasetError, InputError)
    with pytest.raises(DatasetError, match=r"expected a pyarrow.Table, got dict"):
        conform_table("runs", {"run_id": [0]})


def test_data_does_not_import_the_simulation() -> None:
    forbidden = tuple(
        f"swarmguard.{p}" for p in ("simulation", "behaviours", "dynamics", "geometry")
    )
    code = (
        "import sys, swarmguard.data; "
        f"bad = [m for m in sys.modules if m.startswith({forbidden})]; "
        "print(bad); sys.exit(bool(bad))"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
