"""Parameter schemas for pipeline stages: a name, a type, a default, a one-line help text.

A stage declares its parameters as :class:`Param` objects; :func:`check_value` checks a value read
from a pipeline TOML file against one, so a wrong type is reported with the stage and key before
anything runs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

#: Parameter kinds and what a TOML value of that kind looks like.
KINDS = {
    "int": "an integer",
    "float": "a number",
    "bool": "true or false",
    "str": "a string",
    "path": "a path string (relative to the pipeline root)",
    "glob": "a glob pattern or a list of them (relative to the pipeline root)",
    "list[str]": "a list of strings",
    "list[float]": "a list of numbers",
    "list[int]": "a list of integers",
    "table": "a TOML table (key = value pairs)",
}


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


#: Default of a parameter that must be given in the pipeline file.
REQUIRED: Any = _Required()


@dataclass(frozen=True)
class Param:
    """One stage parameter.

    Attributes
    ----------
    kind : str
        One of :data:`KINDS`.
    default : object
        Value used when the pipeline file does not give the key; :data:`REQUIRED` if it must.
        ``None`` means "not set" (the library's own default or an automatic choice applies).
    help : str
        One line, with the unit in brackets where there is one.
    choices : tuple, optional
        The allowed values.
    min, max : float, optional
        Inclusive bounds for numbers (each element for lists).
    """

    kind: str
    default: Any = None
    help: str = ""
    choices: tuple[Any, ...] | None = None
    min: float | None = None
    max: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:  # pragma: no cover - programming error in a stage definition
            raise ValueError(f"unknown parameter kind {self.kind!r}")

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    def describe(self) -> str:
        d = "required" if self.required else f"default {self.default!r}"
        extra = f"; one of {', '.join(map(repr, self.choices))}" if self.choices else ""
        return f"{self.kind}, {d}{extra}: {self.help}"


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v: Any) -> bool:
    return (_is_int(v) or isinstance(v, float)) and math.isfinite(v)


def check_value(p: Param, value: Any) -> tuple[Any, str | None]:
    """Check and normalise ``value`` for parameter ``p``.

    Returns
    -------
    (value, problem)
        The normalised value (ints become floats for ``float``, a single glob becomes a list) and
        None, or the original value and a one-line description of what is wrong.
    """
    k = p.kind
    if value is None:
        return None, "has no value"
    ok = True
    if k == "int":
        ok = _is_int(value)
    elif k == "float":
        ok = _is_num(value)
        if ok:
            value = float(value)
    elif k == "bool":
        ok = isinstance(value, bool)
    elif k in ("str", "path"):
        ok = isinstance(value, str) and (k == "str" or value.strip() != "")
    elif k == "glob":
        if isinstance(value, str):
            value = [value]
        ok = isinstance(value, list) and bool(value) and all(isinstance(v, str) and v.strip() for v in value)
    elif k == "list[str]":
        ok = isinstance(value, list) and all(isinstance(v, str) for v in value)
    elif k == "list[float]":
        ok = isinstance(value, list) and all(_is_num(v) for v in value)
        if ok:
            value = [float(v) for v in value]
    elif k == "list[int]":
        ok = isinstance(value, list) and all(_is_int(v) for v in value)
    elif k == "table":
        ok = isinstance(value, dict)
    if not ok:
        return value, f"must be {KINDS[k]}, got {type(value).__name__} {value!r}"
    if k in ("path", "glob", "str", "list[str]") and any("\x00" in v for v in (value if isinstance(value, list) else [value])):
        return value, "contains a NUL character (\\u0000), which no file name can hold"
    if p.choices is not None:
        vals = value if isinstance(value, list) else [value]
        bad = [v for v in vals if v not in p.choices]
        if bad:
            return value, f"{bad[0]!r} is not one of {', '.join(map(repr, p.choices))}"
    if p.min is not None or p.max is not None:
        vals = value if isinstance(value, list) else [value]
        for v in vals:
            if not _is_num(v):
                continue
            if p.min is not None and v < p.min:
                return value, f"{v!r} is below the minimum {p.min:g}"
            if p.max is not None and v > p.max:
                return value, f"{v!r} is above the maximum {p.max:g}"
    return value, None
