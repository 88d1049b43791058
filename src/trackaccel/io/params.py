"""Model parameter files: TOML in, :class:`~trackaccel.model.params.ModelParams` out, and back.

The model layer holds the typed dataclasses and the pure dict <-> object conversion
(:func:`~trackaccel.model.params.from_dict`, :func:`~trackaccel.model.params.to_dict`); reading
and writing the file happens here, at the edge. Errors name the file (and the field): the keys
are checked against the sections' declared types by :mod:`trackaccel.schema` (msgspec), e.g.
``p.toml: field 'track.kb': must be >= 0, got -5.0``.
"""

from __future__ import annotations

import os
import tomllib
from pathlib import Path
from typing import Any

import tomli_w

from trackaccel.errors import InputError
from trackaccel.fsutil import atomic_write_text
from trackaccel.io.defects import with_defect_file
from trackaccel.model.params import ModelParams, from_dict, to_dict


def read_params_document(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The parameter file's TOML tables as a plain dict, not yet validated as parameters.

    For callers that also need the ``[fit]`` or ``[meta]`` tables of a ``trackaccel fit --out``
    file; :func:`load_params` is this plus :func:`~trackaccel.model.params.from_dict`.

    Raises
    ------
    InputError
        Missing, empty, non-UTF-8 or invalid TOML file.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(p, "parameter file not found")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as err:
        raise InputError(p, f"not valid TOML: {err}") from None
    except UnicodeDecodeError:
        raise InputError(p, "not a UTF-8 text file") from None
    if not data:
        # an empty file would silently mean "all defaults": almost certainly not what was meant
        raise InputError(p, "parameter file is empty (no [track], [vehicle], [contact], [run] or [defect] table)")
    return data


def load_params(path: str | os.PathLike[str], *, base: ModelParams | None = None) -> ModelParams:
    """Read ModelParams from TOML (full or partial; missing keys come from ``base``/defaults).

    Sections ``[track] [vehicle] [contact] [run] [defect]``; ``[meta]``, ``[fit]`` and
    ``[provenance]`` are ignored (a ``trackaccel fit --out`` file may carry them).

    Raises
    ------
    InputError
        Missing, empty, non-UTF-8 or invalid TOML file, or a bad section/key/value (named).
    """
    # a [defect] name that is a profile CSV is read here, into the parameters
    return with_defect_file(from_dict(read_params_document(path), base=base, source=str(Path(path))))


def save_params(params: ModelParams, path: str | os.PathLike[str], *, extra: dict[str, Any] | None = None) -> Path:
    """Write ``params`` as TOML atomically (``extra`` adds e.g. a ``[meta]`` table)."""
    doc: dict[str, Any] = dict(to_dict(params))
    if extra:
        doc.update(extra)
    return atomic_write_text(path, tomli_w.dumps(doc))


__all__ = ["load_params", "read_params_document", "save_params"]
