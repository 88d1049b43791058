"""Configuration checked one way: declared types with their ranges, converted by msgspec.

Every configuration trackaccel reads (a pipeline file's ``[pipeline]`` table and stage keys, a
model parameter file's ``[track]``/``[vehicle]``/... tables, the model's parameter objects built in
Python) declares each key's type once, with its range in the type (``Annotated[float,
Meta(gt=0)]``, a ``Literal`` of the allowed words, a tuple's length). This module checks a value
against such a type with :func:`msgspec.convert` (strict: no string is read as a number, no
``true`` as 1) and turns msgspec's message into one line that names the key as a dotted path and
says what is wrong with the value itself::

    track.kb: must be >= 0, got -5.0
    track.kb_ends[3]: must be finite, got inf
    track.sleeper_inertia: must be one of 'treig4', 'trckv033', 'slender-rod', got 'meriam'

The error is a :class:`FieldError` (a :class:`~trackaccel.errors.ParameterError`) carrying the
key, the problem, a short ``reason`` word and the offending value, so that a file reader can name
the file and a pipeline can phrase the problem in its own terms. Relations between keys (an end
after a start, fractions that sum to one) are checked by the objects that own them.

Floats must be finite unless the type carries :data:`ALLOW_INF` (``Annotated[float, ALLOW_INF]``,
then ``inf`` and ``-inf`` pass); NaN is never accepted. NumPy scalars are read as the Python
numbers they hold, arrays as lists.

msgspec and the ``typing_extensions`` it imports cost about 25 ms of import on the busy 2-core
machine (docs/architecture.md, with the measurement); the types and the converted schemas of the dataclasses are built on first
use and cached.
"""

from __future__ import annotations

import functools
import math
import re
import typing
from collections.abc import Iterable, Mapping
from dataclasses import fields as dataclass_fields
from types import UnionType
from typing import Annotated, Any, Literal, Union

import msgspec
from msgspec import Meta

from trackaccel.errors import ParameterError


class _AllowInf:
    """Marker for ``Annotated``: this float may be ``inf`` or ``-inf`` (never NaN)."""

    def __repr__(self) -> str:
        return "ALLOW_INF"


#: Put in ``Annotated[float, ALLOW_INF]`` to accept an infinite value (a flat wheel's tyre radius).
ALLOW_INF = _AllowInf()

#: A number > 0.
Positive = Annotated[float, Meta(gt=0)]
#: A number >= 0.
NonNegative = Annotated[float, Meta(ge=0)]
#: A string without a NUL character (no file name can hold one).
Text = Annotated[str, Meta(pattern=r"^[^\x00]*$")]
#: A string with something other than blanks in it and without a NUL character.
NonBlankText = Annotated[str, Meta(pattern=r"^[^\x00]*[^\x00\s][^\x00]*$")]


class FieldError(ParameterError):
    """A value that fails its declared type or range. ``str(err)`` is ``"key: problem"``.

    Attributes
    ----------
    key : str
        Dotted path of the key (``track.kb``, ``track.kb_ends[3]``); may be empty.
    problem : str
        What is wrong, one line, with the value.
    reason : str
        ``type``, ``range``, ``choice``, ``finite``, ``length``, ``text`` (a NUL character or a blank
        string), ``unknown`` (a key not declared), ``missing`` (a required key) or ``value``.
    value : object
        The offending value (``None`` for a missing key).
    allowed : tuple
        The allowed words for ``choice``, the known keys for ``unknown``.
    """

    def __init__(self, key: str, problem: str, *, reason: str = "value", value: Any = None,
                 allowed: tuple[Any, ...] = ()) -> None:
        self.key = key
        self.problem = problem
        self.reason = reason
        self.value = value
        self.allowed = tuple(allowed)
        super().__init__(f"{key}: {problem}" if key else problem)

    def __reduce__(self):  # picklable across process pools: rebuild from the fields
        return (_rebuild, (self.key, self.problem, self.reason, self.value, self.allowed))


def _rebuild(key: str, problem: str, reason: str, value: Any, allowed: tuple[Any, ...]) -> FieldError:
    return FieldError(key, problem, reason=reason, value=value, allowed=allowed)


# -- type introspection ------------------------------------------------------------------------
def _strip(tp: Any) -> tuple[Any, tuple[Any, ...]]:
    """``(type without Annotated, the Annotated metadata)``."""
    meta: tuple[Any, ...] = ()
    while typing.get_origin(tp) is Annotated:
        meta += tp.__metadata__
        tp = tp.__origin__
    return tp, meta


def _arms(tp: Any) -> list[Any]:
    """The arms of a union (``X | None`` -> ``[X, None]``), or ``[tp]``."""
    tp, _ = _strip(tp)
    origin = typing.get_origin(tp)
    if origin is Union or origin is UnionType:
        return list(typing.get_args(tp))
    return [tp]


def _allows_inf(tp: Any) -> bool:
    return ALLOW_INF in _strip(tp)[1] or any(ALLOW_INF in _strip(arm)[1] for arm in _arms(tp))


def _choices(tp: Any) -> tuple[Any, ...]:
    """The words of a ``Literal`` type (or of a union's Literal arm), else ``()``."""
    for arm in _arms(tp):
        arm, _ = _strip(arm)
        if typing.get_origin(arm) is Literal:
            return typing.get_args(arm)
    return ()


def _type_at(tp: Any, steps: list[str | int]) -> Any:
    """The declared type at a path below ``tp`` (a type, or a mapping of key -> type)."""
    for step in steps:
        if isinstance(tp, Mapping):
            tp = tp.get(step)
            continue
        nxt = None
        for arm in _arms(tp):
            arm, _ = _strip(arm)
            origin, args = typing.get_origin(arm), typing.get_args(arm)
            if isinstance(step, int) and origin in (list, tuple):
                if origin is tuple and args and args[-1] is not Ellipsis:
                    nxt = args[step] if step < len(args) else None
                else:
                    nxt = args[0] if args else None
                break
        tp = nxt
        if tp is None:
            return None
    return tp


# -- values ------------------------------------------------------------------------------------
_SCALARS = (float, int, str, bool, type(None))


def _plain(value: Any) -> Any:
    """NumPy scalars as Python numbers and NumPy arrays as lists, recursively through lists and
    tuples (numpy is not imported here: its objects are told by their module)."""
    if type(value) in _SCALARS:
        return value
    if isinstance(value, (list, tuple)):
        return type(value)(_plain(v) for v in value)
    if type(value).__module__ == "numpy" and hasattr(value, "tolist"):
        return value.tolist()  # a scalar's Python number, an array's nested lists
    return value


def _nonfinite(value: Any, path: str = "", *, allow_inf: bool = False) -> tuple[str, float] | None:
    """``(path, value)`` of the first NaN or infinite float (in lists and tuples too), or None."""
    if isinstance(value, float):
        if math.isnan(value) or (math.isinf(value) and not allow_inf):
            return path, value
    elif isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            found = _nonfinite(v, f"{path}[{i}]", allow_inf=allow_inf)
            if found:
                return found
    return None


def _value_at(value: Any, steps: list[str | int]) -> Any:
    for step in steps:
        try:
            value = value[step]
        except (KeyError, IndexError, TypeError):
            return None
    return value


_STEP = re.compile(r"\.([A-Za-z_][A-Za-z0-9_]*)|\[(\d+)\]")


def _steps(path: str) -> list[str | int]:
    return [m.group(1) if m.group(1) is not None else int(m.group(2)) for m in _STEP.finditer(path)]


def _join(key: str, steps: Iterable[str | int]) -> str:
    out = key
    for s in steps:
        out += f"[{s}]" if isinstance(s, int) else (f".{s}" if out else s)
    return out


#: msgspec's type names in words.
_WORDS = {"float": "a number", "int": "an integer", "str": "a string", "bool": "true or false",
          "array": "a list", "object": "a table", "null": "none"}
_AT = re.compile(r" - at `\$(.*)`$")
_RANGE = re.compile(r"^Expected `[^`]*` (>=|>|<=|<) (\S+)$")
_LENGTH = re.compile(r"^Expected `[^`]*` of length (>= |<= )?(\d+)")
_TYPE = re.compile(r"^Expected `([^`]*)`, got `([^`]*)`")
_PATTERN = re.compile(r"^Expected `str` matching regex (.*)$")
_FIELD = re.compile(r"^Object (contains unknown|missing required) field `([^`]*)`")


def _error(err: msgspec.ValidationError, tp: Any, value: Any, key: str) -> FieldError:
    """msgspec's message as a :class:`FieldError` naming the key and the value."""
    text = str(err)
    m = _AT.search(text)
    steps = _steps(m.group(1)) if m else []
    if m:
        text = text[:m.start()]
    full, sub, subtp = _join(key, steps), _value_at(value, steps), _type_at(tp, steps)
    if f := _FIELD.match(text):
        name = f.group(2)
        if f.group(1) == "missing required":
            return FieldError(_join(full, [name]), "missing required key", reason="missing")
        return FieldError(_join(full, [name]), "unknown key", reason="unknown", value=_value_at(sub, [name]))
    words = _choices(subtp)
    if words and (text.startswith("Invalid enum value") or _TYPE.match(text)):
        return FieldError(full, f"must be one of {', '.join(map(repr, words))}, got {sub!r}",
                          reason="choice", value=sub, allowed=words)
    if r := _RANGE.match(text):
        return FieldError(full, f"must be {r.group(1)} {float(r.group(2)):g}, got {sub!r}", reason="range", value=sub)
    if n := _LENGTH.match(text):
        how = {"": "", ">= ": "at least ", "<= ": "at most "}[n.group(1) or ""]
        count = n.group(2)
        got = len(sub) if isinstance(sub, (list, tuple, str)) else sub
        return FieldError(full, f"needs {how}{count} value{'s' if count != '1' else ''}, got {got}",
                          reason="length", value=sub)
    if p := _PATTERN.match(text):
        if isinstance(sub, str) and "\x00" in sub:
            return FieldError(full, "contains a NUL character (\\u0000)", reason="text", value=sub)
        if isinstance(sub, str) and not sub.strip():
            return FieldError(full, f"must not be blank, got {sub!r}", reason="text", value=sub)
        return FieldError(full, f"must match {p.group(1)}, got {sub!r}", reason="text", value=sub)
    if t := _TYPE.match(text):
        want = " or ".join(_WORDS.get(w, w) for w in t.group(1).split(" | "))
        return FieldError(full, f"must be {want}, got {type(sub).__name__} {sub!r}", reason="type", value=sub)
    return FieldError(full, text[:1].lower() + text[1:], reason="value", value=sub)  # pragma: no cover


# -- checking ----------------------------------------------------------------------------------
def check_value(tp: Any, value: Any, *, key: str = "") -> Any:
    """``value`` converted to the declared type ``tp``, or a :class:`FieldError` naming ``key``.

    Ints become floats where a float is declared and lists become tuples where a tuple is; nothing
    else is coerced (strict msgspec).
    """
    value = _plain(value)
    if bad := _nonfinite(value, allow_inf=_allows_inf(tp)):
        path, v = bad
        raise FieldError(key + path, f"must be finite, got {v!r}", reason="finite", value=v)
    try:
        return msgspec.convert(value, tp, strict=True)
    except msgspec.ValidationError as err:
        raise _error(err, tp, value, key) from None


def check_table(types: Mapping[str, Any], data: Mapping[str, Any], *, prefix: str = "",
                required: Iterable[str] = ()) -> tuple[dict[str, Any], list[FieldError]]:
    """Check every key of a table against its declared type; collect every problem.

    Parameters
    ----------
    types : mapping of key -> type
        The declared keys.
    data : mapping
        The table as read (a TOML table).
    prefix : str
        Dotted path of the table (``"track"``); keys are named ``prefix.key``.
    required : iterable of str
        Keys that must be present.

    Returns
    -------
    (values, problems)
        The converted values of the good keys, and one :class:`FieldError` per unknown key
        (``reason="unknown"``), bad value, or missing required key (``reason="missing"``).
    """
    values: dict[str, Any] = {}
    problems: list[FieldError] = []
    for k, v in data.items():
        key = _join(prefix, [k])
        if k not in types:
            problems.append(FieldError(key, f"unknown key; known: {', '.join(types)}", reason="unknown",
                                       value=v, allowed=tuple(types)))
            continue
        try:
            values[k] = check_value(types[k], v, key=key)
        except FieldError as err:
            problems.append(err)
    for k in required:
        if k not in data:
            problems.append(FieldError(_join(prefix, [k]), "missing required key", reason="missing"))
    return values, problems


@functools.cache
def field_types(cls: type) -> dict[str, Any]:
    """A dataclass's declared field types (``Annotated`` kept), in field order."""
    hints = typing.get_type_hints(cls, include_extras=True)
    return {f.name: hints[f.name] for f in dataclass_fields(cls)}


@functools.cache
def _struct(cls: type) -> tuple[type[msgspec.Struct], frozenset[str]]:
    types = field_types(cls)
    struct = msgspec.defstruct(f"{cls.__name__}Schema", list(types.items()), forbid_unknown_fields=True)
    return struct, frozenset(k for k, t in types.items() if _allows_inf(t))


def check_fields(obj: Any, owner: str) -> None:
    """Check a frozen dataclass's fields against their declared types, in place.

    The converted values (floats for ints, tuples for lists) are written back. Used from
    ``__post_init__``: one msgspec conversion of all the fields (a few microseconds).

    Raises
    ------
    FieldError
        The first field that fails, named ``owner.field``.
    """
    cls: type = type(obj)
    types = field_types(cls)
    struct, inf_ok = _struct(cls)
    data = {k: _plain(getattr(obj, k)) for k in types}
    for k, v in data.items():
        if bad := _nonfinite(v, allow_inf=k in inf_ok):
            path, x = bad
            raise FieldError(f"{owner}.{k}{path}", f"must be finite, got {x!r}", reason="finite", value=x)
    try:
        checked = msgspec.convert(data, struct, strict=True)
    except msgspec.ValidationError as err:
        raise _error(err, types, data, owner) from None
    for k in data:
        new = getattr(checked, k)
        if new is not getattr(obj, k):  # an int read as a float, a list as a tuple, a NumPy scalar
            object.__setattr__(obj, k, new)


__all__ = ["ALLOW_INF", "FieldError", "NonBlankText", "NonNegative", "Positive", "Text", "check_fields",
           "check_table", "check_value", "field_types"]
