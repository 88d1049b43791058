"""One exception family for trackaccel.

Every message is a single line that names the input (file, and line or field where known) and
what is wrong, so the command line can print it as it is and exit non-zero without a traceback.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass


class TrackaccelError(Exception):
    """Base of every error trackaccel raises on purpose. ``str(err)`` is one line."""

    exit_code = 2


class InputError(TrackaccelError):
    """A file or table that cannot be read or fails validation.

    Parameters
    ----------
    source : str or os.PathLike
        The file (or table name) at fault.
    problem : str
        What is wrong, in words a user can act on.
    line : int, optional
        1-based line (or row) number.
    field : str, optional
        Column, key or field name.
    """

    def __init__(
        self,
        source: str | os.PathLike[str],
        problem: str,
        *,
        line: int | None = None,
        field: str | None = None,
    ) -> None:
        self.source = os.fspath(source)
        self.problem = problem
        self.line = line
        self.field = field
        where = self.source
        if line is not None:
            where += f":{line}"
        if field is not None:
            where += f": field '{field}'"
        super().__init__(f"{where}: {problem}".replace("\n", " "))

    def __reduce__(self):
        # Picklable (process pools and Dask send errors between processes): rebuild from the
        # constructor's arguments, not from ``args`` (which holds only the formatted message).
        return (_rebuild_input_error, (type(self), self.source, self.problem, self.line, self.field))


def _rebuild_input_error(cls, source, problem, line, field):
    return cls(source, problem, line=line, field=field)


class ParameterError(TrackaccelError, ValueError):
    """An argument or parameter value out of its allowed range or set."""


class QualityError(TrackaccelError):
    """A record that was read but fails a quality check (tone missing, clipped, no free vibration)."""


class ModelError(TrackaccelError):
    """The simulation could not be set up or did not converge."""


@dataclass(frozen=True)
class Failure:
    """One item (a file, a run, a site) that could not be processed while the rest went on.

    The one shape of an item failure inside trackaccel: the batch, the pipeline's stages and the
    runner all carry these. Their JSON outputs keep the keys each one has always written:
    ``{"item", "reason"}`` for pipeline stages (:meth:`to_dict`), ``{"file", "error"}`` for the
    batch (:meth:`as_file_error`); :meth:`from_dict` reads either.

    Attributes
    ----------
    item : str
        What failed (a path, ``"site 3"``, a record name).
    reason : str
        One line saying why (usually ``str(err)`` of a :class:`TrackaccelError`).
    """

    item: str
    reason: str

    def to_dict(self) -> dict[str, str]:
        """``{"item", "reason"}`` (the pipeline's stage records and run summary)."""
        return {"item": self.item, "reason": self.reason}

    def as_file_error(self) -> dict[str, str]:
        """``{"file", "error"}`` (the batch's result and manifest)."""
        return {"file": self.item, "error": self.reason}

    @classmethod
    def from_dict(cls, d: Mapping[str, object] | Failure) -> Failure:
        """From either key set (``item``/``reason`` or ``file``/``error``), or a Failure as it is."""
        if isinstance(d, Failure):
            return d
        item = d.get("item", d.get("file", ""))
        reason = d.get("reason", d.get("error", ""))
        return cls(item="" if item is None else str(item), reason="" if reason is None else str(reason))
