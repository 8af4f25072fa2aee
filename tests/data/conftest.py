"""Helpers shared by the data tests."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pyarrow as pa
import pytest

TablesCheck = Callable[[pa.Table, pa.Table], None]


def _assert_tables_equal(actual: pa.Table, expected: pa.Table) -> None:
    """Equal schemas (metadata included) and values, NaN equal to NaN."""
    assert actual.schema.equals(expected.schema, check_metadata=True)
    for name in expected.column_names:
        if pa.types.is_floating(expected.schema.field(name).type):
            np.testing.assert_array_equal(actual[name].to_numpy(), expected[name].to_numpy())
        else:
            assert actual[name].to_pylist() == expected[name].to_pylist(), name


@pytest.fixture(scope="session")
def assert_tables_equal() -> TablesCheck:
    """Assert that two Arrow tables are equal: schemas with metadata, values, NaN == NaN."""
    return _assert_tables_equal
