"""Dataset folders: round trips, the manifest, resuming, refusals, determinism and atomicity."""

from __future__ import annotations

import json
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import swarmguard
from swarmguard.data import (
    SCHEMA_VERSION,
    DatasetTables,
    DatasetWriter,
    example_tables,
    load_manifest,
    read_dataset,
    read_tables,
)
from swarmguard.data import store as store_module
from swarmguard.errors import DatasetError, InputError

JOB = {"command": "generate", "n_runs": 4, "seed": 1, "presets": ["small"]}


def write(folder: Path, shards: list[DatasetTables], job: dict = JOB) -> Path:
    writer = DatasetWriter(folder, job, expected_shards=len(shards))
    for index, tables in enumerate(shards):
        writer.write_shard(index, tables)
    return writer.finish()


def parts_in(folder: Path) -> list[str]:
    """Every file in the table folders, temporary ones included."""
    return sorted(str(p) for t in ("runs", "robots", "steps") for p in (folder / t).iterdir())


def part(folder: Path, table: str, index: int = 0) -> Path:
    return folder / table / f"part-{index:05d}.parquet"


# --- round trip --------------------------------------------------------------------------------


@dataclass
class Run:
    """One made-up run as the arrays a user reads back with Dataset.arrays."""

    run_id: int
    split: str
    preset: str
    polygon: np.ndarray  # (V, 2)
    broadcast: np.ndarray  # (T+1, N, 2)
    true: np.ndarray  # (T+1, N, 2)
    targets: np.ndarray  # (T, N, 2)
    behaviours: list[str]
    labels: np.ndarray  # (N,)
    rois: np.ndarray  # (N, 2), NaN rows: none
    success: np.ndarray  # (N,)
    time_s: np.ndarray  # (T+1,)


@st.composite
def made_up_runs(draw: st.DrawFn) -> list[Run]:
    n_runs = draw(st.integers(1, 4))
    run_ids = draw(st.lists(st.integers(0, 2**40), min_size=n_runs, max_size=n_runs, unique=True))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    runs = []
    for run_id in run_ids:
        N, T, V = draw(st.integers(1, 6)), draw(st.integers(0, 5)), draw(st.integers(3, 6))
        no_roi = np.array(draw(st.lists(st.booleans(), min_size=N, max_size=N)))
        rois = rng.normal(size=(N, 2))
        rois[no_roi] = np.nan
        names = st.sampled_from(["normal", "sneaky", "brute_force", "spoofing", "faulty"])
        runs.append(
            Run(
                run_id=run_id,
                split=draw(st.sampled_from(["train", "validation", "tuning", "test", ""])),
                preset=draw(st.text(max_size=6)),
                polygon=rng.normal(size=(V, 2)),
                broadcast=rng.normal(size=(T + 1, N, 2)),
                true=rng.normal(size=(T + 1, N, 2)),
                targets=rng.normal(size=(T, N, 2)),
                behaviours=draw(st.lists(names, min_size=N, max_size=N)),
                labels=rng.integers(0, 5, size=N).astype(np.int32),
                rois=rois,
                success=rng.random(N) < 0.5,
                time_s=np.cumsum(rng.random(T + 1)),
            )
        )
    return runs


def tables_of(runs: list[Run], rng: np.random.Generator) -> DatasetTables:
    """The tables of ``runs``, robot and step rows shuffled (row order is free)."""
    run_rows, robot_rows, step_rows = [], [], []
    for run in runs:
        (T1, N, _), V = run.true.shape, len(run.polygon)
        run_rows.append(
            {
                "run_id": run.run_id, "seed": run.run_id // 3, "split": run.split,
                "preset": run.preset, "n_robots": N, "n_steps": T1 - 1, "converged": bool(N % 2),
                "n_vertices": V, "polygon_x": run.polygon[:, 0], "polygon_y": run.polygon[:, 1],
                "area_m2": 12.5, "communication_interval_s": 1.0, "control_intervals_per_step": 5,
                "control_interval_s": 0.2, "max_speed_mps": 0.3, "convergence_threshold_m": 0.05,
                "max_steps": 10, "dynamics": "hera", "countermeasure": False,
                "parameters_json": json.dumps({"preset": run.preset}),
            }
        )  # fmt: skip
        for robot in range(N):
            robot_rows.append(
                {
                    "run_id": run.run_id, "robot": robot, "behaviour": run.behaviours[robot],
                    "label": run.labels[robot], "is_antagonist": bool(run.labels[robot]),
                    "roi_x": run.rois[robot, 0], "roi_y": run.rois[robot, 1],
                    "success": run.success[robot], "lagging_wheel": robot % 5 - 1,
                    "speed_limit_mps": 0.3, "gain_scale": 1.0, "flagged_step": -1,
                    "behaviour_parameters_json": "{}", "hardware_id": -1,
                }
            )  # fmt: skip
        targets = np.concatenate([run.targets, np.full((1, N, 2), np.nan)])
        for t in range(T1):
            for robot in range(N):
                step_rows.append(
                    {
                        "run_id": run.run_id, "step": t, "robot": robot, "time_s": run.time_s[t],
                        "broadcast_x": run.broadcast[t, robot, 0],
                        "broadcast_y": run.broadcast[t, robot, 1],
                        "true_x": run.true[t, robot, 0], "true_y": run.true[t, robot, 1],
                        "target_x": targets[t, robot, 0], "target_y": targets[t, robot, 1],
                        "intermediate_x": [], "intermediate_y": [],
                    }
                )  # fmt: skip

    def columns(rows: list[dict], shuffle: bool) -> dict[str, list]:
        order = rng.permutation(len(rows)) if shuffle else range(len(rows))
        return {key: [rows[i][key] for i in order] for key in rows[0]}

    return DatasetTables.from_columns(
        columns(run_rows, False), columns(robot_rows, True), columns(step_rows, True)
    )


@settings(max_examples=20, deadline=None)
@given(runs=made_up_runs(), seed=st.integers(0, 2**16), n_shards=st.integers(1, 4))
def test_round_trip(
    runs: list[Run],
    seed: int,
    n_shards: int,
    assert_tables_equal: Callable[[pa.Table, pa.Table], None],
) -> None:
    rng = np.random.default_rng(seed)
    groups = [g for g in np.array_split(np.arange(len(runs)), n_shards) if len(g)]
    shards = [tables_of([runs[i] for i in group], rng) for group in groups]
    with tempfile.TemporaryDirectory() as folder:
        write(Path(folder), shards[::-1])  # shard 0 holds the last runs: reading sorts
        dataset = read_dataset(folder)
        tables = read_tables(folder)
    whole = DatasetTables.concat(shards)
    for name, keys in store_module.SORT_KEYS.items():
        expected = getattr(whole, name).sort_by([(key, "ascending") for key in keys])
        assert_tables_equal(getattr(tables, name), expected)
        frame = getattr(dataset, name)
        assert list(frame.columns) == expected.column_names
        assert frame.index.equals(pd.RangeIndex(len(expected)))
        for column in expected.column_names:
            values = frame[column]
            kind = expected.schema.field(column).type
            if pa.types.is_string(kind):
                assert pd.api.types.is_string_dtype(values.dtype), column
                assert values.tolist() == expected[column].to_pylist()
            elif pa.types.is_list(kind):
                assert values.dtype == object
                for got, want in zip(values, expected[column].to_pylist(), strict=True):
                    np.testing.assert_array_equal(got, want)
            else:
                assert values.dtype == kind.to_pandas_dtype(), column
                np.testing.assert_array_equal(values.to_numpy(), expected[column].to_numpy())

    for run in runs:
        got = dataset.arrays(run.run_id)
        assert got.run_id == run.run_id
        for name in ("polygon", "broadcast", "true", "targets", "rois", "time_s"):
            np.testing.assert_array_equal(getattr(got, name), getattr(run, name), err_msg=name)
            assert getattr(got, name).dtype == np.float64
        assert got.behaviours.tolist() == run.behaviours
        np.testing.assert_array_equal(got.labels, run.labels)
        np.testing.assert_array_equal(got.success, run.success)
        assert got.labels.dtype == np.int32 and got.success.dtype == bool


def test_manifest_lists_shards(tmp_path: Path) -> None:
    write(tmp_path, [example_tables(n_runs=2, n_robots=3), example_tables(first_run_id=7)])
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest == load_manifest(tmp_path)
    assert manifest["format"] == "swarmguard-dataset"
    assert manifest["schema_version"] == SCHEMA_VERSION
    assert manifest["swarmguard_version"] == swarmguard.__version__
    assert manifest["status"] == "complete"
    assert manifest["job"] == JOB
    assert manifest["shards"]["1"] == {
        "files": {t: f"{t}/part-00001.parquet" for t in ("runs", "robots", "steps")},
        "run_ids": [7, 7],
        "rows": {"runs": 1, "robots": 2, "steps": 4},
    }
    assert manifest["shards"]["0"]["run_ids"] == [0, 1]
    assert sorted(p.name for p in (tmp_path / "steps").iterdir()) == [
        "part-00000.parquet",
        "part-00001.parquet",
    ]


def test_parquet_files_carry_the_schema(tmp_path: Path) -> None:
    write(tmp_path, [example_tables()])
    for table in ("runs", "robots", "steps"):
        file = pq.ParquetFile(part(tmp_path, table))
        assert file.metadata.row_group(0).column(0).compression == "ZSTD"
        assert (
            file.schema_arrow.metadata[b"swarmguard_schema_version"] == str(SCHEMA_VERSION).encode()
        )
        assert file.schema_arrow.field("run_id").metadata[b"description"]


def test_selected_tables_and_arrays_errors(tmp_path: Path) -> None:
    write(tmp_path, [example_tables(n_runs=2)])
    dataset = read_dataset(tmp_path, tables=("runs",))
    assert dataset.robots is None and dataset.steps is None
    assert dataset.runs["run_id"].tolist() == [0, 1]
    with pytest.raises(DatasetError, match=r"arrays needs the runs, robots and steps tables"):
        dataset.arrays(0)
    with pytest.raises(DatasetError, match=r"run_id 5 is not in the dataset"):
        read_dataset(tmp_path).arrays(5)
    with pytest.raises(InputError, match=r"tables: expected a sequence of table names"):
        read_dataset(tmp_path, tables="runs")
    with pytest.raises(InputError, match=r"tables: expected one or more of runs, robots, steps"):
        read_dataset(tmp_path, tables=("runs", "robot"))


# --- the manifest: new, resume, refuse, overwrite -----------------------------------------------


def test_resume_keeps_finished_shards(tmp_path: Path) -> None:
    writer = DatasetWriter(tmp_path, JOB, expected_shards=3)
    writer.write_shard(0, example_tables())
    writer.write_shard(2, example_tables(first_run_id=2))
    written = part(tmp_path, "runs", 2).read_bytes()

    again = DatasetWriter(tmp_path, dict(reversed(JOB.items())))  # key order does not matter
    assert again.completed_shards() == {0, 2}
    assert part(tmp_path, "runs", 2).read_bytes() == written
    with pytest.raises(DatasetError, match=r"missing 1 of 3 shards \(first: 1\): rerun the same"):
        again.finish()
    again.write_shard(1, example_tables(first_run_id=1))
    read = read_tables(again.finish())
    assert read.runs.column("run_id").to_pylist() == [0, 1, 2]


def test_a_different_job_is_refused_with_the_keys(tmp_path: Path) -> None:
    write(tmp_path, [example_tables()])
    other = {**JOB, "seed": 2, "extra": True}
    del other["presets"]
    with pytest.raises(DatasetError) as caught:
        DatasetWriter(tmp_path, other)
    message = str(caught.value)
    assert f"{tmp_path} holds a different dataset (" in message
    assert "extra: (absent) here, true now" in message
    assert "presets: " in message and "seed: 1 here, 2 now" in message
    assert "n_runs" not in message and "command" not in message
    assert message.endswith("choose another output folder, or pass overwrite=True to replace it")
    with pytest.raises(DatasetError, match=r"expected_shards: 1 here, 5 now"):
        DatasetWriter(tmp_path, JOB, expected_shards=5)


def test_overwrite_clears_only_our_files(tmp_path: Path) -> None:
    write(tmp_path, [example_tables(), example_tables(first_run_id=1)])
    (tmp_path / "notes.txt").write_text("mine")
    (tmp_path / "runs" / "keep.csv").write_text("mine too")
    writer = DatasetWriter(tmp_path, {**JOB, "seed": 2}, overwrite=True)
    assert writer.completed_shards() == set()
    assert (tmp_path / "notes.txt").read_text() == "mine"
    assert (tmp_path / "runs" / "keep.csv").read_text() == "mine too"
    assert not list((tmp_path / "runs").glob("*.parquet"))
    assert parts_in(tmp_path) == [str(tmp_path / "runs" / "keep.csv")]
    assert load_manifest(tmp_path)["job"]["seed"] == 2
    with pytest.raises(DatasetError, match=r"is incomplete \(0 shards\)"):
        read_dataset(tmp_path)


def test_a_foreign_folder_is_refused(tmp_path: Path) -> None:
    (tmp_path / "thesis.tex").write_text("mine")
    for overwrite in (False, True):
        with pytest.raises(DatasetError, match=r"is not empty and holds no swarmguard dataset"):
            DatasetWriter(tmp_path, JOB, overwrite=overwrite)
    (tmp_path / "manifest.json").write_text('{"name": "web app"}')
    with pytest.raises(DatasetError, match=r"has no \"format\": \"swarmguard-dataset\" entry"):
        DatasetWriter(tmp_path, JOB, overwrite=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["manifest.json", "thesis.tex"]
    file = tmp_path / "file"
    file.write_text("")
    with pytest.raises(DatasetError, match=r"is a file, not a folder"):
        DatasetWriter(file, JOB)


def test_a_missing_folder_is_created(tmp_path: Path) -> None:
    writer = DatasetWriter(tmp_path / "a" / "b", JOB)
    assert load_manifest(writer.path)["status"] == "incomplete"
    assert {p.name for p in writer.path.iterdir()} == {"manifest.json", "runs", "robots", "steps"}


def test_stray_temporary_and_orphan_files_are_removed(tmp_path: Path) -> None:
    writer = DatasetWriter(tmp_path, JOB)
    writer.write_shard(0, example_tables())
    strays = [
        tmp_path / f".manifest.json.{'a' * 32}.tmp",
        tmp_path / "runs" / f".part-00001.parquet.{'0' * 32}.tmp",
        tmp_path / "steps" / "part-00004.parquet",  # written, but never listed
    ]
    for stray in strays:
        stray.write_bytes(b"half")
    DatasetWriter(tmp_path, JOB)
    assert not any(stray.exists() for stray in strays)
    assert part(tmp_path, "steps").exists()


def test_only_temporary_files_count_as_empty(tmp_path: Path) -> None:
    (tmp_path / f".manifest.json.{'b' * 32}.tmp").write_text("{")
    assert DatasetWriter(tmp_path, JOB).completed_shards() == set()


def test_writing_a_shard_twice_is_refused(tmp_path: Path) -> None:
    writer = DatasetWriter(tmp_path, JOB)
    writer.write_shard(0, example_tables())
    with pytest.raises(DatasetError, match=r"shard 0 of .* is already complete"):
        writer.write_shard(0, example_tables(first_run_id=1))
    with pytest.raises(DatasetError, match=r"shard 0 of .* is already complete"):
        DatasetWriter(tmp_path, JOB).write_shard(0, example_tables(first_run_id=1))
    with pytest.raises(DatasetError, match=r"shard 1: run_id 0 is already in another shard"):
        writer.write_shard(1, example_tables())


def test_bad_arguments_are_refused(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"job: expected JSON values"):
        DatasetWriter(tmp_path, {"rate": float("nan")})
    with pytest.raises(InputError, match=r"job: expected JSON values"):
        DatasetWriter(tmp_path, {"path": tmp_path})
    with pytest.raises(InputError, match=r"expected_shards: expected an integer >= 1"):
        DatasetWriter(tmp_path, JOB, expected_shards=0)
    writer = DatasetWriter(tmp_path, JOB, expected_shards=2)
    with pytest.raises(InputError, match=r"index: expected an integer >= 0, got True"):
        writer.write_shard(True, example_tables())
    with pytest.raises(InputError, match=r"index: expected < expected_shards = 2, got 2"):
        writer.write_shard(2, example_tables())
    with pytest.raises(InputError, match=r"tables: expected DatasetTables, got Table"):
        writer.write_shard(0, example_tables().runs)
    with pytest.raises(InputError, match=r"the writer was opened with 2, got 3"):
        writer.finish(3)


def test_finish_checks_the_shards(tmp_path: Path) -> None:
    writer = DatasetWriter(tmp_path, JOB)
    writer.write_shard(0, example_tables())
    writer.write_shard(3, example_tables(first_run_id=3))
    with pytest.raises(DatasetError, match=r"missing 2 of 4 shards \(first: 1\)"):
        writer.finish(4)
    with pytest.raises(DatasetError, match=r"holds shards beyond the expected 1 \(first: 3\)"):
        writer.finish(1)
    writer.finish()  # no count: the shards written make the dataset
    assert load_manifest(tmp_path)["expected_shards"] == 2
    assert len(read_dataset(tmp_path).runs) == 2


# --- reading: refusals ---------------------------------------------------------------------------


def test_not_a_dataset(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match=r"not a swarmguard dataset: no manifest.json in "):
        read_dataset(tmp_path / "nowhere")
    with pytest.raises(DatasetError, match=r"not a swarmguard dataset: no manifest.json in "):
        read_tables(tmp_path)


def test_incomplete_dataset_is_refused_unless_allowed(tmp_path: Path) -> None:
    writer = DatasetWriter(tmp_path, JOB, expected_shards=3)
    writer.write_shard(1, example_tables(first_run_id=4))
    message = f"{tmp_path} is incomplete (1 of 3 shards): rerun the command that wrote it to resume"
    with pytest.raises(DatasetError, match=r"is incomplete") as caught:
        read_dataset(tmp_path)
    assert str(caught.value).startswith(message)
    dataset = read_dataset(tmp_path, allow_incomplete=True)
    assert dataset.runs["run_id"].tolist() == [4]
    assert dataset.manifest["status"] == "incomplete"


def test_another_schema_version_is_refused(tmp_path: Path) -> None:
    write(tmp_path, [example_tables()])
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    manifest |= {"schema_version": 99, "swarmguard_version": "9.9.9"}
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    expected = (
        f"{tmp_path} was written with schema version 99; this swarmguard reads version "
        f"{SCHEMA_VERSION}: "
        "regenerate it or use swarmguard 9.9.9"
    )
    for read in (read_dataset, read_tables):
        with pytest.raises(DatasetError) as caught:
            read(tmp_path)
        assert str(caught.value) == expected
    with pytest.raises(DatasetError, match=r"schema version 99"):
        DatasetWriter(tmp_path, JOB)
    assert DatasetWriter(tmp_path, JOB, overwrite=True).completed_shards() == set()
    assert load_manifest(tmp_path)["schema_version"] == SCHEMA_VERSION


def test_a_malformed_manifest_is_refused(tmp_path: Path) -> None:
    write(tmp_path, [example_tables()])
    (tmp_path / "manifest.json").write_text("{not json")
    with pytest.raises(DatasetError, match=r"manifest.json is not valid JSON"):
        read_dataset(tmp_path)
    manifest = {
        "format": "swarmguard-dataset",
        "schema_version": SCHEMA_VERSION,
        "status": "complete",
    }
    (tmp_path / "manifest.json").write_text(json.dumps({**manifest, "job": {}, "shards": {"0": 1}}))
    with pytest.raises(DatasetError, match=r"malformed \(shard '0' lacks its files"):
        read_dataset(tmp_path)


def test_a_truncated_parquet_file_is_named(tmp_path: Path) -> None:
    write(tmp_path, [example_tables(), example_tables(first_run_id=1)])
    file = part(tmp_path, "steps", 1)
    file.write_bytes(file.read_bytes()[: file.stat().st_size // 2])
    with pytest.raises(DatasetError, match=r"steps/part-00001.parquet is not a readable Parquet"):
        read_dataset(tmp_path)
    assert len(read_dataset(tmp_path, tables=("runs", "robots")).runs) == 2


def test_a_missing_shard_file_is_named(tmp_path: Path) -> None:
    write(tmp_path, [example_tables()])
    part(tmp_path, "robots").unlink()
    with pytest.raises(DatasetError, match=r"robots/part-00000.parquet is missing"):
        read_tables(tmp_path)


def test_a_file_of_another_schema_is_named(tmp_path: Path) -> None:
    write(tmp_path, [example_tables()])
    runs = pq.read_table(part(tmp_path, "runs"))
    index = runs.schema.get_field_index("seed")
    pq.write_table(
        runs.set_column(index, "seed", runs["seed"].cast(pa.string())), part(tmp_path, "runs")
    )
    with pytest.raises(
        DatasetError, match=r"runs/part-00000.parquet: column 'seed' has type string"
    ):
        read_dataset(tmp_path)


def test_a_file_with_other_rows_is_named(tmp_path: Path) -> None:
    write(tmp_path, [example_tables(n_robots=3)])
    robots = pq.read_table(part(tmp_path, "robots"))
    pq.write_table(robots.slice(0, 2), part(tmp_path, "robots"))
    with pytest.raises(DatasetError, match=r"robots/part-00000.parquet has 2 rows, the manifest"):
        read_dataset(tmp_path)


# --- determinism and atomicity -------------------------------------------------------------------


def test_same_tables_give_the_same_bytes(tmp_path: Path) -> None:
    tables = example_tables(n_runs=3, n_robots=4, n_steps=3)
    order = np.random.default_rng(1).permutation(tables.steps.num_rows)
    shuffled = DatasetTables(tables.runs.take([2, 0, 1]), tables.robots, tables.steps.take(order))
    write(tmp_path / "a", [tables])
    write(tmp_path / "b", [tables])
    write(tmp_path / "c", [shuffled])  # rows are stored sorted
    for table in ("runs", "robots", "steps"):
        first = part(tmp_path / "a", table).read_bytes()
        assert part(tmp_path / "b", table).read_bytes() == first
        assert part(tmp_path / "c", table).read_bytes() == first
    assert (tmp_path / "a" / "manifest.json").read_bytes() == (
        tmp_path / "b" / "manifest.json"
    ).read_bytes()


class CrashError(Exception):
    """Stands for the process dying."""


def test_crash_before_the_manifest_update_leaves_no_shard(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    writer = DatasetWriter(tmp_path, JOB, expected_shards=2)
    writer.write_shard(0, example_tables())

    def crash(folder: Path, manifest: dict) -> None:
        raise CrashError

    monkeypatch.setattr(store_module, "_write_manifest", crash)
    with pytest.raises(CrashError):
        writer.write_shard(1, example_tables(first_run_id=1))
    monkeypatch.undo()
    assert part(tmp_path, "steps", 1).exists()  # the files are there, the manifest knows nothing
    assert load_manifest(tmp_path)["shards"].keys() == {"0"}

    resumed = DatasetWriter(tmp_path, JOB, expected_shards=2)
    assert resumed.completed_shards() == {0}
    assert not part(tmp_path, "steps", 1).exists()
    resumed.write_shard(1, example_tables(n_robots=3, first_run_id=1))
    read = read_tables(resumed.finish())
    assert read.robots.num_rows == 2 + 3


def test_crash_between_parquet_files_leaves_no_shard(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    writer = DatasetWriter(tmp_path, JOB)
    original = store_module._write_parquet
    written: list[Path] = []

    def crash_on_second(path: Path, table: pa.Table) -> None:
        if written:
            raise CrashError
        written.append(path)
        original(path, table)

    monkeypatch.setattr(store_module, "_write_parquet", crash_on_second)
    with pytest.raises(CrashError):
        writer.write_shard(0, example_tables())
    monkeypatch.undo()
    assert written == [part(tmp_path, "runs")]
    resumed = DatasetWriter(tmp_path, JOB)
    assert resumed.completed_shards() == set()
    assert not parts_in(tmp_path)
    resumed.write_shard(0, example_tables())
    assert len(read_dataset(resumed.finish()).steps) == 4


def test_a_failed_write_leaves_no_temporary_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    writer = DatasetWriter(tmp_path, JOB)

    def failing_replace(source: str, target: str) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(store_module.os, "replace", failing_replace)
    with pytest.raises(OSError, match="disk full"):
        writer.write_shard(0, example_tables())
    monkeypatch.undo()
    assert not parts_in(tmp_path)
    assert [p.name for p in tmp_path.iterdir() if p.is_file()] == ["manifest.json"]


def test_the_same_writer_recovers_from_a_failed_shard(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    writer = DatasetWriter(tmp_path, JOB)
    writer.write_shard(0, example_tables())

    def crash(folder: Path, manifest: dict) -> None:
        raise CrashError

    monkeypatch.setattr(store_module, "_write_manifest", crash)
    with pytest.raises(CrashError):
        writer.write_shard(1, example_tables(first_run_id=1))
    monkeypatch.undo()
    assert writer.completed_shards() == {0}
    writer.finish()  # the unlisted files of shard 1 go: every part file belongs to the dataset
    assert [p.name for p in (tmp_path / "runs").glob("*.parquet")] == ["part-00000.parquet"]
    assert read_tables(tmp_path).runs.num_rows == 1
