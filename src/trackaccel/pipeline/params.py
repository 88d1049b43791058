"""Parameter schemas for pipeline stages: a name, a type, a default, a one-line help text.

A stage declares its parameters as :class:`Param` objects; :func:`check_value` checks a value read
from a pipeline TOML file against one, so a wrong type is reported with the stage and key before
anything runs. The check is the one every configuration goes through (:mod:`trackaccel.schema`):
each kind, with its choices or bounds, is a msgspec type (:func:`declared_type`), converted strictly
(no string read as a number, NaN and infinities refused); this module only words the problem in
the pipeline file's terms (``'mean' is not one of 'sum'``, ``-1 is below the minimum 0``).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Annotated, Any, Literal

from msgspec import Meta

from trackaccel.schema import FieldError, NonBlankText, Text
from trackaccel.schema import check_value as check_value_as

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


@functools.cache
def _declared_type(kind: str, choices: tuple[Any, ...] | None, lo: float | None, hi: float | None) -> Any:
    """The msgspec type of a parameter kind, with its choices (a ``Literal``) or bounds (``Meta``)."""
    bounds = Meta(ge=lo, le=hi) if lo is not None or hi is not None else None

    def number(t: type) -> Any:
        return Annotated[t, bounds] if bounds is not None else t

    def word(t: Any) -> Any:
        return Literal[choices] if choices is not None else t

    return {
        "int": word(number(int)),
        "float": number(float),
        "bool": bool,
        "str": word(Text),
        "path": NonBlankText,
        "glob": NonBlankText | Annotated[list[NonBlankText], Meta(min_length=1)],
        "list[str]": list[word(Text)],  # type: ignore[misc]
        "list[float]": list[number(float)],  # type: ignore[misc]
        "list[int]": list[word(number(int))],  # type: ignore[misc]
        "table": dict[str, Any],
    }[kind]


def declared_type(p: Param) -> Any:
    """The msgspec type that :func:`check_value` checks a value of ``p`` against."""
    return _declared_type(p.kind, p.choices, p.min, p.max)


def check_value(p: Param, value: Any) -> tuple[Any, str | None]:
    """Check and normalise ``value`` for parameter ``p`` (msgspec, :mod:`trackaccel.schema`).

    Returns
    -------
    (value, problem)
        The normalised value (ints become floats for ``float``, a single glob becomes a list) and
        None, or the original value and a one-line description of what is wrong.
    """
    if value is None:
        return None, "has no value"
    try:
        out = check_value_as(declared_type(p), value)
    except FieldError as err:
        return value, _problem(p, value, err)
    if p.kind == "glob" and isinstance(out, str):
        out = [out]
    return out, None


def _problem(p: Param, value: Any, err: FieldError) -> str:
    """The problem in a pipeline file's words (the kind's description, the bound, the choices)."""
    bad = err.value
    if err.reason == "choice" and p.choices is not None:
        return f"{bad!r} is not one of {', '.join(map(repr, p.choices))}"
    if err.reason == "range" and isinstance(bad, (int, float)):
        if p.min is not None and bad < p.min:
            return f"{bad!r} is below the minimum {p.min:g}"
        if p.max is not None and bad > p.max:
            return f"{bad!r} is above the maximum {p.max:g}"
    if err.reason == "text" and isinstance(bad, str) and "\x00" in bad:
        return "contains a NUL character (\\u0000), which no file name can hold"
    return f"must be {KINDS[p.kind]}, got {type(value).__name__} {value!r}"
