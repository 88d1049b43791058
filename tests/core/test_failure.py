"""One shape of item failure (issue 9): trackaccel.errors.Failure, read from and written to both
JSON key sets the outputs have always used."""

from __future__ import annotations

import pytest

from trackaccel.errors import Failure


def test_both_key_sets_round_trip():
    f = Failure("raw/R96.parquet", "raw/R96.parquet: not a parquet file")
    assert f.to_dict() == {"item": "raw/R96.parquet", "reason": "raw/R96.parquet: not a parquet file"}
    assert f.as_file_error() == {"file": "raw/R96.parquet", "error": "raw/R96.parquet: not a parquet file"}
    assert Failure.from_dict(f.to_dict()) == f
    assert Failure.from_dict(f.as_file_error()) == f
    assert Failure.from_dict(f) is f


def test_missing_keys_read_as_empty_and_the_object_is_frozen():
    assert Failure.from_dict({"reason": "no site could be fitted"}) == Failure("", "no site could be fitted")
    with pytest.raises(AttributeError):
        Failure("a", "b").item = "c"  # type: ignore[misc]
