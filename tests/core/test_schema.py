"""trackaccel.schema: declared types checked by msgspec, every problem one line naming the key as
a dotted path and the value; tables checked key by key with every problem collected."""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec
import numpy as np
import pytest
from msgspec import Meta

from trackaccel.errors import ParameterError
from trackaccel.schema import (
    ALLOW_INF,
    FieldError,
    NonBlankText,
    Positive,
    Text,
    check_table,
    check_value,
)


@pytest.mark.parametrize(
    ("tp", "value", "key", "reason", "problem"),  # key: where the problem is, below "x"
    [
        (Positive, 0.0, "x", "range", "must be > 0, got 0.0"),
        (Annotated[int, Meta(ge=3, le=400)], 401, "x", "range", "must be <= 400, got 401"),
        (float, "1.5", "x", "type", "must be a number, got str '1.5'"),
        (int, True, "x", "type", "must be an integer, got bool True"),
        (float | None, "x", "x", "type", "must be a number or none, got str 'x'"),
        (Literal["up", "down"], "left", "x", "choice", "must be one of 'up', 'down', got 'left'"),
        (tuple[Positive, ...], (1.0, -1.0), "x[1]", "range", "must be > 0, got -1.0"),
        (tuple[float, float], [1.0], "x", "length", "needs 2 values, got 1"),
        (list[float], [1.0, float("inf")], "x[1]", "finite", "must be finite, got inf"),
        (Annotated[float, ALLOW_INF], float("nan"), "x", "finite", "must be finite, got nan"),
        (Text, "a\x00b", "x", "text", "contains a NUL character (\\u0000)"),
        (NonBlankText, " ", "x", "text", "must not be blank, got ' '"),
        (Annotated[str, Meta(pattern="^[a-z]+$")], "A1", "x", "text", "must match '^[a-z]+$', got 'A1'"),
        (dict[str, float], [1], "x", "type", "must be a table, got list [1]"),
    ],
)
def test_each_problem_names_key_and_value(tp, value, key, reason, problem):
    with pytest.raises(FieldError) as ei:
        check_value(tp, value, key="x")
    err = ei.value
    assert err.key == key and err.reason == reason and err.problem == problem
    assert str(err) == f"{err.key}: {problem}" and isinstance(err, ParameterError)


def test_conversions_are_the_declared_ones_only():
    assert check_value(float, 3) == 3.0 and type(check_value(float, 3)) is float
    assert check_value(tuple[float, ...], [1, 2]) == (1.0, 2.0)
    assert check_value(int, np.int64(7)) == 7 and type(check_value(int, np.int64(7))) is int
    assert check_value(Annotated[float, ALLOW_INF], float("-inf")) == float("-inf")
    assert check_value(NonBlankText | list[NonBlankText], "a") == "a"


class _Point(msgspec.Struct, forbid_unknown_fields=True):
    x: float
    y: float = 0.0


def test_struct_keys_unknown_and_missing_are_named():
    with pytest.raises(FieldError) as ei:
        check_value(_Point, {"x": 1.0, "z": 2.0}, key="p")
    assert ei.value.key == "p.z" and ei.value.reason == "unknown"
    with pytest.raises(FieldError) as ei:
        check_value(_Point, {"y": 1.0}, key="p")
    assert ei.value.key == "p.x" and ei.value.reason == "missing"
    with pytest.raises(FieldError) as ei:
        check_value(list[_Point], [{"x": 1.0}, {"x": "one"}], key="pts")
    assert ei.value.key == "pts[1].x" and ei.value.problem == "must be a number, got str 'one'"


def test_a_table_collects_every_problem():
    types = {"a": Positive, "b": Literal["x", "y"], "c": int}
    values, problems = check_table(types, {"a": 2, "b": "z", "d": 1}, prefix="sec", required=("c",))
    assert values == {"a": 2.0}
    assert [(p.key, p.reason) for p in problems] == [("sec.b", "choice"), ("sec.d", "unknown"), ("sec.c", "missing")]
    assert problems[1].allowed == ("a", "b", "c")
