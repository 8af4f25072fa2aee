"""Samples of runs: one per robot per step, the same from arrays and from a stored dataset."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from swarmguard.data import (
    Dataset,
    DatasetTables,
    DatasetWriter,
    example_tables,
    read_dataset,
    robot_truth,
)
from swarmguard.errors import DatasetError, InputError
from swarmguard.features import (
    BASELINE_ENCODER,
    KIND_ROBOT,
    ContextBatch,
    ContextSet,
    Samples,
    baseline_context,
    encoder_named,
    paper_context,
    samples_from_arrays,
    samples_from_dataset,
)

SQUARE = np.array([[0.0, 0.0], [6.0, 0.0], [6.0, 6.0], [0.0, 6.0]])


def with_behaviour(tables: DatasetTables, robot: int, behaviour: str) -> DatasetTables:
    """The tables with ``robot`` of every run given another behaviour name."""
    robots = tables.robots
    names = np.where(robots["robot"].to_numpy() == robot, behaviour, "normal").tolist()
    index = robots.schema.get_field_index("behaviour")
    robots = robots.set_column(index, robots.schema.field(index), pa.array(names))
    return DatasetTables(runs=tables.runs, robots=robots, steps=tables.steps)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Dataset:
    """Two shards of different N and T; robot 1 of the second shard is a 'spoofing' robot."""
    folder = tmp_path_factory.mktemp("features") / "dataset"
    writer = DatasetWriter(folder, {"command": "test"}, expected_shards=2)
    writer.write_shard(0, example_tables(n_runs=2, n_robots=3, n_steps=4))
    second = example_tables(n_runs=2, n_robots=5, n_steps=2, first_run_id=2)
    writer.write_shard(1, with_behaviour(second, 1, "spoofing"))
    return read_dataset(writer.finish())


def sets(samples: Samples) -> tuple[ContextSet, ...]:
    """The samples' context sets: one for "paper", (robots, vertices) for "baseline"."""
    return samples.context.sets


def paper(samples: Samples) -> ContextSet:
    (context,) = sets(samples)
    return context


def trimmed(context: ContextSet, K: int) -> ContextSet:
    """The first K rows of each sample; the rest must be padding."""
    assert not context.mask[:, K:].any() and not context.rows[:, K:].any()
    return ContextSet(context.rows[:, :K], context.mask[:, :K], context.kinds[:, :K])


def assert_contexts_equal(actual: ContextSet, expected: ContextSet) -> None:
    actual = trimmed(actual, expected.rows.shape[1])
    np.testing.assert_array_equal(actual.rows, expected.rows)
    np.testing.assert_array_equal(actual.mask, expected.mask)
    np.testing.assert_array_equal(actual.kinds, expected.kinds)


def per_run(dataset: Dataset, run_id: int, context: str = "paper") -> Samples:
    run = dataset.arrays(run_id)
    return samples_from_arrays(run.polygon, run.broadcast, run_id, encoder=encoder_named(context))


def select(samples: Samples, rows: np.ndarray) -> Samples:
    context = paper(samples)
    return Samples(
        context=ContextBatch(
            (ContextSet(context.rows[rows], context.mask[rows], context.kinds[rows]),)
        ),
        actions=samples.actions[rows],
        run_ids=samples.run_ids[rows],
        steps=samples.steps[rows],
        robots=samples.robots[rows],
    )


def assert_samples_equal(actual: Samples, expected: Samples) -> None:
    assert len(actual) == len(expected)
    assert_contexts_equal(paper(actual), paper(expected))
    np.testing.assert_array_equal(actual.actions, expected.actions)
    for name in ("run_ids", "steps", "robots"):
        np.testing.assert_array_equal(getattr(actual, name), getattr(expected, name), name)
        assert getattr(actual, name).dtype == getattr(expected, name).dtype, name


# --- one run ------------------------------------------------------------------------------------


def test_one_sample_per_robot_and_step_with_the_broadcast_difference() -> None:
    rng = np.random.default_rng(0)
    T, N = 5, 4
    broadcast = rng.uniform(0.5, 5.5, size=(T + 1, N, 2))
    samples = samples_from_arrays(SQUARE, broadcast, run_id=7)
    assert len(samples) == T * N
    np.testing.assert_array_equal(samples.actions, (broadcast[1:] - broadcast[:-1]).reshape(-1, 2))
    assert samples.run_ids.dtype == np.int64 and set(samples.run_ids.tolist()) == {7}
    assert samples.steps.dtype == samples.robots.dtype == np.int32
    assert samples.steps.tolist() == np.repeat(np.arange(T), N).tolist()
    assert samples.robots.tolist() == np.tile(np.arange(N), T).tolist()
    present = np.ones((T, N), dtype=bool)
    polygons = np.broadcast_to(SQUARE, (T, 4, 2))
    assert_contexts_equal(paper(samples), paper_context(broadcast[:T], present, polygons, [4] * T))
    robots, vertices = samples_from_arrays(SQUARE, broadcast, encoder=BASELINE_ENCODER).context.sets
    expected = baseline_context(broadcast[:T], present, polygons, [4] * T)
    assert_contexts_equal(robots, expected[0])
    assert_contexts_equal(vertices, expected[1])


def test_a_run_without_steps_has_no_samples() -> None:
    samples = samples_from_arrays(SQUARE, [[[1.0, 1.0], [2.0, 2.0]]])
    assert len(samples) == 0 and samples.actions.shape == (0, 2)
    assert paper(samples).rows.shape[0] == 0


def test_shuffled_contexts_are_reproducible() -> None:
    broadcast = np.random.default_rng(1).uniform(0.5, 5.5, size=(3, 4, 2))
    first, second = (
        samples_from_arrays(SQUARE, broadcast, rng=np.random.default_rng(3)) for _ in range(2)
    )
    np.testing.assert_array_equal(paper(first).rows, paper(second).rows)


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        ({"broadcast": np.zeros((3, 2))}, r"broadcast: expected shape \(T\+1, N, 2\)"),
        ({"broadcast": np.full((2, 2, 2), np.nan)}, "robot 0 at step 0 is NaN"),
        ({"polygon": SQUARE[:, 0]}, r"polygon: expected shape \(V >= 3, 2\)"),
    ],
)
def test_bad_runs_are_refused(arguments: dict, message: str) -> None:
    with pytest.raises(InputError, match="context: expected one of paper, lloyd, baseline"):
        encoder_named("lstm")
    defaults = {"polygon": SQUARE, "broadcast": np.ones((2, 2, 2))}
    with pytest.raises(InputError, match=message):
        samples_from_arrays(**(defaults | arguments))


# --- a dataset ----------------------------------------------------------------------------------


@pytest.mark.parametrize("context", ["paper", "baseline", "lloyd"])
def test_a_dataset_gives_the_samples_of_its_runs_one_by_one(dataset: Dataset, context: str) -> None:
    together = samples_from_dataset(dataset, encoder=encoder_named(context))
    runs = [per_run(dataset, run_id, context) for run_id in range(4)]
    assert len(together) == sum(len(run) for run in runs) == 2 * 4 * 3 + 2 * 2 * 5
    offset = 0
    for run in runs:
        rows = slice(offset, offset + len(run))
        offset += len(run)
        for name in ("actions", "run_ids", "steps", "robots"):
            np.testing.assert_array_equal(getattr(together, name)[rows], getattr(run, name))
        for joint, alone in zip(sets(together), sets(run), strict=True):
            sliced = ContextSet(joint.rows[rows], joint.mask[rows], joint.kinds[rows])
            assert_contexts_equal(sliced, alone)


def test_runs_and_behaviours_select_samples(dataset: Dataset) -> None:
    chosen = samples_from_dataset(dataset, runs=[3, 0])
    everything = samples_from_dataset(dataset)
    rows = np.isin(everything.run_ids, [0, 3])
    assert_samples_equal(chosen, select(everything, rows))
    normal = samples_from_dataset(dataset, behaviours=("normal",))
    truth = robot_truth(dataset, everything.run_ids, everything.robots)
    assert_samples_equal(normal, select(everything, truth.normal))
    assert "spoofing" in truth.behaviour.tolist()
    # the spoofing robot is still in everyone's context: same number of rows
    assert paper(normal).rows.shape == (len(normal), *paper(everything).rows.shape[1:])


def test_a_shuffled_dataset_keeps_every_sample_and_its_padding(dataset: Dataset) -> None:
    plain = samples_from_dataset(dataset)
    shuffled = samples_from_dataset(dataset, rng=np.random.default_rng(0))
    np.testing.assert_array_equal(shuffled.actions, plain.actions)
    np.testing.assert_array_equal(paper(shuffled).mask, paper(plain).mask)
    for a, b in zip(paper(shuffled).rows, paper(plain).rows, strict=True):
        np.testing.assert_array_equal(np.unique(a, axis=0), np.unique(b, axis=0))


def test_no_run_selected_gives_no_sample(dataset: Dataset) -> None:
    samples = samples_from_dataset(dataset, runs=[])
    assert len(samples) == 0 and paper(samples).rows.shape[0] == 0


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        ({"runs": [0, 9]}, r"run ids \[9\] are not in the dataset"),
        ({"runs": ["0"]}, "runs: expected a sequence of run ids"),
        ({"behaviours": "normal"}, "behaviours: expected a sequence of names"),
        ({"behaviours": ["Normal"]}, "appear in no run"),
    ],
)
def test_bad_selections_are_refused(dataset: Dataset, arguments: dict, message: str) -> None:
    with pytest.raises(InputError, match=message):
        samples_from_dataset(dataset, **arguments)


def test_a_dataset_needs_all_its_tables(dataset: Dataset) -> None:
    runs_only = read_dataset(dataset.path, tables=["runs"])
    with pytest.raises(DatasetError, match="needs the runs, robots and steps"):
        samples_from_dataset(runs_only)


def _with_broadcast_x(tmp_path: Path, row: int, value: float) -> Dataset:
    tables = example_tables(n_runs=1, n_robots=3, n_steps=3)
    steps = tables.steps
    index = steps.schema.get_field_index("broadcast_x")
    values = steps["broadcast_x"].to_numpy().copy()
    values[row] = value
    steps = steps.set_column(index, steps.schema.field(index), pa.array(values))
    writer = DatasetWriter(tmp_path / str(value), {"command": "test", "value": str(value)})
    writer.write_shard(0, DatasetTables(runs=tables.runs, robots=tables.robots, steps=steps))
    return read_dataset(writer.finish())


def test_a_broadcast_that_did_not_arrive_leaves_its_actions_out_and_inf_is_refused(
    tmp_path: Path,
) -> None:
    full = samples_from_dataset(_with_broadcast_x(tmp_path, 0, 0.5))
    lost = samples_from_dataset(_with_broadcast_x(tmp_path, 4, np.nan))  # step 1, robot 1
    assert len(full) == 9 and len(lost) == 7  # robot 1 has no action 0 -> 1 nor 1 -> 2
    pairs = set(zip(lost.steps.tolist(), lost.robots.tolist(), strict=True))
    assert (0, 1) not in pairs and (1, 1) not in pairs and (2, 1) in pairs
    at_one = lost.steps == 1  # the others still see robot 1, where it broadcast at step 0
    robot_rows = lost.context.sets[0].kinds[at_one] == KIND_ROBOT
    assert robot_rows.sum(axis=1).tolist() == [2, 2]
    full_at_one = full.context.sets[0].rows[full.steps == 1][[0, 2]]
    assert not np.array_equal(lost.context.sets[0].rows[at_one], full_at_one)
    assert np.isfinite(lost.actions).all()
    with pytest.raises(InputError, match="run_id 0, step 1, robot 1 is infinite"):
        samples_from_dataset(_with_broadcast_x(tmp_path, 4, np.inf))
