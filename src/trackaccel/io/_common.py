"""Pieces shared by the readers: file checks, the reader boundary, the time column.

Numeric text tables are parsed in bounded memory by :mod:`trackaccel.io._text`.

Every problem becomes one :class:`~trackaccel.errors.InputError` naming the file (and the line
where there is one): :func:`reader_boundary` wraps every reader so that an OSError, a MemoryError, a
RecursionError or any unexpected exception raised while reading is turned into one, naming the
file *given* (not the path a file's header may store).
"""

from __future__ import annotations

import functools
import inspect
import math
import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import numpy as np

from trackaccel.errors import InputError, ParameterError, TrackaccelError
from trackaccel.fsutil import os_error_words
from trackaccel.heap import release_freed_heap
from trackaccel.record import ChannelMeta, Record, Step

F = TypeVar("F", bound=Callable)

#: Sample rate used when a record has no time column and none is given [Hz] (thesis 4.7).
DEFAULT_FS = 32000.0

#: Allowed deviation of a time column from a uniform grid, as a fraction of the sample interval,
#: on top of the printed resolution of the column (see :func:`fs_from_time`).
TIME_REL_TOL = 0.01

#: Largest relative difference between a given ``fs`` and the rate implied by a time column.
FS_AGREE_REL_TOL = 1e-3

COMMENT_PREFIXES = ("#", "%")
_SPLIT = re.compile(r"[,;\s]+")
#: A run number at the start of a file name: R97Z.txt, r97.mat, R85_tone.txt -> 97, 97, 85.
RUN_IN_NAME = re.compile(r"^[Rr](\d+)(?!\d)")


def _size_text(path: str | os.PathLike[str]) -> str:
    try:
        return f"{os.path.getsize(path) / 1e6:.0f} MB"
    except OSError:
        return "size unknown"


def _first_line(err: BaseException) -> str:
    text = str(err).strip().splitlines()
    return f"{type(err).__name__}: {text[0][:200]}" if text else type(err).__name__


def check_run_in_name(path: str | os.PathLike[str], rec: Record) -> Record:
    """``rec`` if the run number in the file name (``R97...``) agrees with its header's run.

    Raises
    ------
    InputError
        The name says one run and the header another (a renamed file would otherwise be processed
        as the wrong run: wrong site, speed and windows).
    """
    m = RUN_IN_NAME.match(Path(path).name)
    if m and rec.meta.run is not None and int(m.group(1)) != rec.meta.run:
        raise InputError(
            path,
            f"the file name says run {int(m.group(1))} but the record's header says run {rec.meta.run} "
            f"(renamed file? rename it R{rec.meta.run}... or fix the header)",
            field="run",
        )
    return rec


def reader_boundary(reader: F) -> F:
    """Wrap a reader ``reader(path, ...)``: every failure is one InputError naming ``path``.

    - an InputError naming another path (the ``source`` a header stores) names ``path`` instead;
    - the project's other errors (a bad ``fs`` argument) pass unchanged;
    - OSError (permission, a folder, /proc ...), MemoryError, RecursionError (deeply nested
      metadata) and any other exception become an InputError with the cause in words;
    - a Record read successfully is checked against the run number in the file name.
    """

    signature = inspect.signature(reader)

    @functools.wraps(reader)
    def wrapper(path, *args, **kwargs):
        signature.bind(path, *args, **kwargs)  # a wrong call is the caller's TypeError, not the file's
        given = os.fspath(path) if isinstance(path, (str, os.PathLike)) else str(path)
        try:
            rec = reader(path, *args, **kwargs)
        except InputError as err:
            if err.source == given:
                raise
            raise type(err)(given, err.problem, line=err.line, field=err.field) from None
        except TrackaccelError:
            raise
        except MemoryError:
            raise InputError(given, f"not enough memory to read this file ({_size_text(given)})") from None
        except RecursionError:
            raise InputError(given, "metadata nested too deeply to read") from None
        except OSError as err:
            raise InputError(given, f"cannot read: {os_error_words(err)}") from None
        except Exception as err:  # a reader bug or a library's surprise: still one line naming the file
            raise InputError(given, f"unreadable file (unexpected {_first_line(err)})") from None
        if isinstance(rec, Record):
            check_run_in_name(given, rec)
        release_freed_heap()  # a text record's parsing pieces (10 minutes: 100-250 MB resident otherwise)
        return rec

    return wrapper  # type: ignore[return-value]


def check_file(path: str | os.PathLike[str]) -> Path:
    """The path as a :class:`Path` if it is an existing, non-empty regular file."""
    p = Path(path)
    if not p.exists():
        raise InputError(p, "file not found")
    if p.is_dir():
        raise InputError(p, "is a directory, not a record file")
    if p.stat().st_size == 0:
        raise InputError(p, "file is empty")
    return p


def check_fs(fs: float | None, source: str | os.PathLike[str]) -> float | None:
    """Validate a user-given sample rate (None passes through)."""
    if fs is None:
        return None
    try:
        f = float(fs)
    except (TypeError, ValueError):
        raise ParameterError(f"{os.fspath(source)}: sample rate {fs!r} is not a number") from None
    if not math.isfinite(f) or f <= 0:
        raise ParameterError(f"{os.fspath(source)}: sample rate must be positive, got {fs!r}")
    return f


def is_data_line(line: str) -> bool:
    """A line of a text table that holds data: neither blank nor a comment (:data:`COMMENT_PREFIXES`)."""
    return bool(line.strip()) and not line.lstrip().startswith(COMMENT_PREFIXES)


def _is_float(tok: str) -> bool:
    try:
        float(tok)
    except ValueError:
        return False
    return True


def split_fields(line: str) -> list[str]:
    """Fields of one table line: separated by commas, semicolons and/or whitespace."""
    s = line.strip()
    return [t for t in _SPLIT.split(s) if t] if s else []


#: Samples per block of the time-column checks: their temporaries stay ~8 MB whatever the record.
_BLOCK = 1 << 20


def _spans(n: int):
    """``(start, stop)`` of consecutive blocks of :data:`_BLOCK` over ``range(n)``."""
    return ((a, min(n, a + _BLOCK)) for a in range(0, n, _BLOCK))


def time_resolution(t: np.ndarray) -> float:
    """Printed resolution of a time column [s]: 10**-d for the fewest decimals d that fit it.

    A column printed with 5 decimals has resolution 1e-5 s; exact binary times give ~1e-12.
    Computed in blocks, so a long column costs no full-length temporaries.
    """
    scale = float(np.max(np.abs(t))) if t.size else 0.0
    eps = np.finfo(np.float64).eps
    for d in range(0, 16):
        q = 10.0**-d
        tol = 1e-6 + 16 * eps * scale / q
        if tol > 0.05:  # float64 cannot resolve finer printing: treat as exact
            return q
        ok = True
        for a, b in _spans(t.size):
            k = t[a:b] / q
            if not np.all(np.abs(k - np.round(k)) <= tol):
                ok = False
                break
        if ok:
            return q
    return 0.0


def fs_from_time(
    t: np.ndarray,
    source: str | os.PathLike[str],
    *,
    rel_tol: float = TIME_REL_TOL,
    line_of=None,
) -> tuple[float, float]:
    """Sample rate and start time from a time column, which must be uniform.

    The step is the least-squares slope of the column against the sample index (a whole-number
    rate is preferred when the column fits it). A column printed with few decimals jitters by
    its printing resolution ``q`` (found with :func:`time_resolution`); every time must lie
    within ``q / 2 + rel_tol * dt`` of the fitted grid.

    Parameters
    ----------
    t : ndarray [s]
        Time column.
    source : str
        File, for messages.
    rel_tol : float
        Allowed extra deviation as a fraction of the sample interval (default 1 %).
    line_of : callable, optional
        Maps a row index to a 1-based file line for the message.

    Returns
    -------
    fs : float [Hz]
    t0 : float [s]

    Raises
    ------
    InputError
        Fewer than two samples, time not increasing, or a non-uniform column; names the line.
    """
    line_of = line_of or (lambda r: r + 1)
    n = t.size
    if n < 2:
        raise InputError(source, "need at least two samples to derive the sample rate from the time column")
    # every check runs in blocks: a 10-minute record (19 M samples) costs no full-length temporaries
    for a, b in _spans(n - 1):
        step = t[a + 1 : b + 1] - t[a:b]
        bad = np.flatnonzero(step <= 0)
        if bad.size:
            r = a + int(bad[0]) + 1
            kind = "decreases" if step[bad[0]] < 0 else "repeats"
            raise InputError(
                source,
                f"time {kind} ({t[r - 1]:.9g} s then {t[r]:.9g} s); the time column must increase",
                line=line_of(r),
                field="time",
            )
    q = time_resolution(t)
    # least-squares line through the column: rounding jitter averages out of the slope
    im = (n - 1) / 2.0
    tm = float(np.mean(t))
    num = 0.0
    for a, b in _spans(n):
        num += float(np.dot(np.arange(a, b, dtype=np.float64) - im, t[a:b] - tm))
    den = (n**3 - n) / 12.0  # sum of (i - im)**2 over i = 0 .. n-1, exactly
    dt = num / den
    if q >= dt:
        raise InputError(
            source,
            f"time column resolution {q:g} s is not finer than the sample interval {dt:.6g} s",
            field="time",
        )
    tol = 0.5 * q + rel_tol * dt
    # prefer a whole-number rate when the column is consistent with it
    fs_round = float(round(1.0 / dt))
    cands = [1.0 / fs_round] if fs_round > 0 else []
    cands.append(dt)
    for step in cands:
        t0 = tm - step * im
        worst = max(float(np.max(np.abs(t[a:b] - (t0 + step * np.arange(a, b, dtype=np.float64)))))
                    for a, b in _spans(n))
        if worst <= tol:
            if q > 0:
                t0 = round(t0 / q) * q
            if abs(t0 - t[0]) <= tol:
                t0 = float(t[0]) if abs(t0 - t[0]) <= 1e-12 * max(1.0, abs(t[0])) else t0
            return 1.0 / step, float(t0)
    # the error path may use full-length arrays
    d = np.diff(t)
    i = np.arange(n, dtype=np.float64)
    dev = np.abs(t - (t0 + step * i))
    # name the first irregular step (a gap or a jump) if there is one, else the worst sample
    step_med = float(np.median(d))
    odd = np.flatnonzero(np.abs(d - step_med) > q + 2 * rel_tol * step_med)
    if odd.size:
        r = int(odd[0]) + 1
        raise InputError(
            source,
            f"non-uniform time column: step {d[r - 1]:.6g} s from {t[r - 1]:.9g} s to {t[r]:.9g} s, "
            f"usual step {step_med:.6g} s (tolerance: print resolution {q:g} s + {2 * rel_tol:g} x step)",
            line=line_of(r),
            field="time",
        )
    r = int(np.argmax(dev))
    raise InputError(
        source,
        f"non-uniform time column: {t[r]:.9g} s is {dev[r]:.3g} s off the uniform grid of step "
        f"{dt:.6g} s (tolerance {tol:.3g} s = half the print resolution {q:g} s + {rel_tol:g} x step)",
        line=line_of(r),
        field="time",
    )


def resolve_fs(
    t: np.ndarray | None,
    fs: float | None,
    source: str | os.PathLike[str],
    *,
    rel_tol: float = TIME_REL_TOL,
    line_of=None,
) -> tuple[float, float]:
    """Sample rate [Hz] and t0 [s] from a time column and/or a given ``fs``.

    With both, they must agree within :data:`FS_AGREE_REL_TOL`. With neither, :data:`DEFAULT_FS`.
    """
    fs = check_fs(fs, source)
    if t is None:
        return (fs if fs is not None else DEFAULT_FS), 0.0
    fs_t, t0 = fs_from_time(t, source, rel_tol=rel_tol, line_of=line_of)
    if fs is not None and abs(fs_t - fs) > FS_AGREE_REL_TOL * fs:
        raise InputError(
            source, f"time column implies {fs_t:.6g} Hz but a sample rate of {fs:g} Hz was given", field="time"
        )
    if fs is not None:
        return fs, t0
    return fs_t, t0


def make_record(
    path: Path,
    samples: np.ndarray,
    fs: float,
    units: str,
    meta: ChannelMeta | None = None,
    *,
    t0: float = 0.0,
    history: tuple[Step, ...] = (),
) -> Record:
    """The Record a text or MAT reader returns, with its metadata naming the file.

    Parameters
    ----------
    path : Path
        The file read (the metadata's ``source`` when it has none; named in errors).
    samples : ndarray [units]
    fs : float [Hz]
    units : str
    meta : ChannelMeta, optional
        Metadata; default one whose ``source`` is ``path``.
    t0 : float [s]
    history : tuple of Step

    Raises
    ------
    InputError
        The samples do not make a valid Record (e.g. too few, clipped): the Record's reason,
        naming the file.
    """
    m = meta if meta is not None else ChannelMeta(source=str(path))
    if not m.source:
        m = m.replace(source=str(path))
    try:
        return Record(samples=samples, fs=fs, units=units, meta=m, history=history, t0=t0)
    except InputError as exc:  # names m.source, which may be the path a header stored
        raise InputError(path, exc.problem, line=exc.line, field=exc.field) from None
    except ParameterError as exc:
        raise InputError(path, strip_source(str(exc), m.source)) from None


def strip_source(message: str, source: str) -> str:
    """``message`` without a leading ``source: `` (the Record names its ``meta.source``)."""
    prefix = f"{source}: "
    return message[len(prefix):] if source and message.startswith(prefix) else message


def sniff_head(path: str | os.PathLike[str], nbytes: int = 2048) -> bytes:
    """The first bytes of a file (empty on any OS error)."""
    try:
        with open(path, "rb") as fh:
            return fh.read(nbytes)
    except OSError:
        return b""


def numeric_row(line: str) -> bool:
    toks = split_fields(line)
    return bool(toks) and all(_is_float(t) for t in toks)


__all__ = [
    "DEFAULT_FS",
    "TIME_REL_TOL",
    "check_file",
    "fs_from_time",
    "reader_boundary",
    "resolve_fs",
    "time_resolution",
]
