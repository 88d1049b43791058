"""Numeric text tables read in bounded memory: the file is streamed in blocks of whole lines.

A 10-minute record at 32 kHz is ~19 million lines (~390 MB of text). Holding it as Python strings
(one ``str`` per line, then one per field) costs ~15x the file; here each block of
:data:`BLOCK_BYTES` is tokenised with numpy on its bytes and its fields are parsed by Arrow's
string-to-float cast, so the transient memory is a few times the block and the result is the
float64 columns (16 bytes per two-column line, ~0.8x the text) plus a compact map from row to
file line.

A block that is not plain (a comment or any byte outside digits, signs, ``.eE``, the letters of
``nan``/``inf``/``infinity``, separators and newlines), or whose lines do not all have the expected
field count, or that Arrow cannot parse, is parsed by the exact line-by-line path (Python
``float``), which also words every error (``file:line: ...``). The fast path accepts exactly what
the exact path accepts: Arrow's cast and Python's ``float`` agree on every token made of the plain
bytes (tests/io/test_io_text.py checks them against each other).

Lines end at ``\\n``, ``\\r\\n``, a lone ``\\r`` and the other ASCII line breaks of
:meth:`str.splitlines` (``\\v``, ``\\f``, ``\\x1c``-``\\x1e``); a UTF-8 byte-order mark at the start
of the file is dropped.
"""

from __future__ import annotations

import bisect
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from trackaccel.errors import InputError
from trackaccel.io._common import _is_float, is_data_line, split_fields

#: Bytes per block (whole lines): the transient memory of a parse is a small multiple of this
#: (4 MB until 2026-12-24: 21 MB more at the peak of a 60 s record's parse, no faster).
BLOCK_BYTES = 1 << 20
#: Bytes of the start of a file checked for NUL (binary content).
BINARY_SNIFF = 4096

_BOM = b"\xef\xbb\xbf"
_BREAKS = bytes.maketrans(b"\r\x0b\x0c\x1c\x1d\x1e", b"\n\n\n\n\n\n")
#: separators of the fields of one line (commas, semicolons, blanks)
_SEP = np.zeros(256, dtype=bool)
_SEP[list(b" \t,;\n")] = True
#: bytes of a "plain" numeric block, for the fast path
_PLAIN = np.zeros(256, dtype=bool)
_PLAIN[list(b"0123456789.+-eE \t,;\nnaNAifIFtyTY")] = True


def _normalise(raw: bytes) -> bytes:
    return raw.replace(b"\r\n", b"\n").translate(_BREAKS)


def iter_blocks(path: Path, block_bytes: int = BLOCK_BYTES) -> Iterator[bytes]:
    """The file as blocks of whole normalised lines; every block but maybe the last ends in ``\\n``.

    Line breaks are normalised to ``\\n`` (a ``\\r\\n`` split across two reads is kept whole) and a
    leading UTF-8 byte-order mark is dropped.
    """
    with open(path, "rb") as fh:
        carry = b""
        first = True
        while True:
            raw = fh.read(block_bytes)
            if first:
                first = False
                if raw.startswith(_BOM):
                    raw = raw[len(_BOM):]
            if not raw:
                if carry:
                    yield _normalise(carry)
                return
            data = carry + raw
            if data.endswith(b"\r"):  # maybe the first half of \r\n: decide with the next read
                data, carry = data[:-1], b"\r"
            else:
                carry = b""
            data = _normalise(data)
            cut = data.rfind(b"\n") + 1
            if cut == 0:  # no line end yet: keep reading (a very long line)
                carry = data + carry
                continue
            carry = data[cut:] + carry
            yield data[:cut]


def decode_line(raw: bytes) -> str:
    """A line's text: UTF-8, or Latin-1 when it is not valid UTF-8."""
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        return raw.decode("latin-1")


class TextLines:
    """The lines of a text file, read lazily from the start (for headers); ``get(i)`` or None.

    Raises
    ------
    InputError
        NUL bytes in the first :data:`BINARY_SNIFF` bytes (binary content).
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        with open(path, "rb") as fh:
            if b"\x00" in fh.read(BINARY_SNIFF):
                raise InputError(path, "binary content where a text table was expected")
        self._blocks = iter_blocks(path, 64 << 10)
        self._lines: list[str] = []
        self._done = False

    def get(self, i: int) -> str | None:
        """Line ``i`` (0-based) without its line break, or None past the end of the file."""
        while i >= len(self._lines) and not self._done:
            blk = next(self._blocks, None)
            if blk is None:
                self._done = True
                break
            parts = blk.split(b"\n")
            if blk.endswith(b"\n"):
                parts.pop()
            self._lines.extend(decode_line(p) for p in parts)
        return self._lines[i] if i < len(self._lines) else None

    def next_data(self, i: int) -> int:
        """The index of the first line at or after ``i`` that holds data (:func:`is_data_line`);
        past the end of the file (``get`` gives None there) when none does."""
        while (ln := self.get(i)) is not None and not is_data_line(ln):
            i += 1
        return i


class LineMap:
    """Row index -> 1-based file line, stored as runs of consecutive lines (tiny for a plain file)."""

    def __init__(self) -> None:
        self._row0: list[int] = []  # first row of each run
        self._lines: list[np.ndarray | int] = []  # first 0-based line of the run, or every line
        self.n = 0

    def add(self, idx: np.ndarray) -> None:
        """Append rows lying on the 0-based file lines ``idx`` (increasing)."""
        if idx.size == 0:
            return
        self._row0.append(self.n)
        if int(idx[-1]) - int(idx[0]) + 1 == idx.size:
            self._lines.append(int(idx[0]))
        else:
            self._lines.append(idx.astype(np.int64))
        self.n += int(idx.size)

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, r: int) -> int:
        r = int(r)
        if r < 0:
            r += self.n
        if not 0 <= r < self.n:
            raise IndexError(r)
        k = bisect.bisect_right(self._row0, r) - 1
        base = self._lines[k]
        off = r - self._row0[k]
        return (int(base[off]) if isinstance(base, np.ndarray) else base + off) + 1

    def tolist(self) -> list[int]:
        return [self[r] for r in range(self.n)]


def _fast_block(buf: np.ndarray, ncols: int) -> tuple[np.ndarray, np.ndarray] | None:
    """(values (k, ncols), 0-based line index in the block of each row), or None to go exact."""
    if not _PLAIN[buf].all():
        return None
    nlpos = np.flatnonzero(buf == 10)
    nlines = nlpos.size + (0 if buf.size and buf[-1] == 10 else 1)
    tok = ~_SEP[buf]
    edge = np.diff(tok.view(np.int8), prepend=np.int8(0), append=np.int8(0))
    starts = np.flatnonzero(edge == 1)
    ends = np.flatnonzero(edge == -1)
    tline = np.searchsorted(nlpos, starts)
    counts = np.bincount(tline, minlength=nlines)
    seps = np.flatnonzero((buf == 44) | (buf == 59))
    if seps.size and (np.bincount(np.searchsorted(nlpos, seps), minlength=nlines)[counts == 0] > 0).any():
        return None  # a line of bare separators: the exact path words its error
    data = counts > 0
    if (counts[data] != ncols).any():
        return None
    if starts.size == 0:
        return np.empty((0, ncols)), np.empty(0, dtype=np.int64)
    lengths = ends - starts
    if lengths.max() > 64:
        return None
    offsets = np.zeros(starts.size + 1, dtype=np.int32)
    np.cumsum(lengths, out=offsets[1:])
    chars = buf[tok]
    arr = pa.Array.from_buffers(pa.string(), starts.size, [None, pa.py_buffer(offsets), pa.py_buffer(chars)])
    try:
        got = pc.cast(arr, pa.float64())
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
        return None
    if got.null_count:  # (no token is null; kept for safety: the exact path decides)
        return None
    # the values read straight from the Arrow buffer: ``to_numpy`` imports pandas (~41 MB resident)
    vals = np.frombuffer(got.buffers()[1], dtype=np.float64, count=len(got), offset=8 * got.offset)
    return vals.reshape(-1, ncols), np.flatnonzero(data)


def _exact_block(path: Path, blk: bytes, line0: int, ncols: int, final: bool) -> tuple[np.ndarray, np.ndarray]:
    """The line-by-line parse of one block (Python ``float``), raising the worded error."""
    lines = [decode_line(b) for b in blk.split(b"\n")]
    if blk.endswith(b"\n"):
        lines.pop()
    body = [i for i, ln in enumerate(lines) if is_data_line(ln)]
    rows = []
    for k, i in enumerate(body):
        toks = split_fields(lines[i])
        for j, t in enumerate(toks):
            if not _is_float(t):
                raise InputError(path, f"non-numeric value {t[:40]!r} in column {j + 1}", line=line0 + i + 1)
        if len(toks) != ncols:
            trunc = " (truncated line?)" if final and k == len(body) - 1 else ""
            raise InputError(path, f"expected {ncols} fields, found {len(toks)}{trunc}", line=line0 + i + 1)
        rows.append([float(t) for t in toks])
    vals = np.array(rows, dtype=np.float64).reshape(-1, ncols)
    return vals, np.asarray(body, dtype=np.int64)


def parse_columns(
    path: Path,
    first: int,
    ncols: int,
    *,
    keep: list[int] | None = None,
    block_bytes: int = BLOCK_BYTES,
) -> tuple[list[np.ndarray], LineMap]:
    """Parse the file's lines from ``first`` (0-based) on as a numeric table, in bounded memory.

    Comment lines (``#``, ``%``) and blank lines are skipped; every other line must hold ``ncols``
    numbers.

    Parameters
    ----------
    path : Path
    first : int
        0-based line of the first data line (the lines before it are not looked at).
    ncols : int
        Fields of every data line.
    keep : list of int, optional
        The columns to return (default all); the others are checked but not kept.
    block_bytes : int
        Bytes read at a time.

    Returns
    -------
    columns : list of ndarray
        The kept columns, each contiguous float64.
    rows : LineMap
        1-based file line of every row (``rows[r]``).

    Raises
    ------
    InputError
        No data rows, a non-numeric field, a row with the wrong number of fields (a truncated last
        line says so), NaN or infinite values; the message names the 1-based line. A structural
        error anywhere is reported before a NaN (as a whole-file parse would).
    """
    keep = list(range(ncols)) if keep is None else list(keep)
    # the kept columns are filled in place: each is allocated once for the rows the file's size
    # suggests, grown (``realloc``: a large array is remapped, not copied) when that was too few
    # and shrunk to the rows found at the end; no pieces, no concatenation (a 60 s record: 46 MB
    # less at the peak of its parse)
    cols: list[np.ndarray] = []
    filled = 0
    rows = LineMap()
    nonfinite: tuple[int, int, float] | None = None
    line0 = 0  # 0-based file line of the block's first line
    blocks = iter_blocks(path, block_bytes)
    blk = next(blocks, None)
    while blk is not None:
        nxt = next(blocks, None)
        nl = blk.count(b"\n") + (0 if blk.endswith(b"\n") else 1)
        if line0 + nl <= first:  # a block of header lines
            line0 += nl
            blk = nxt
            continue
        start = 0
        if line0 < first:  # cut the header lines off this block
            buf = np.frombuffer(blk, dtype=np.uint8)
            start = int(np.flatnonzero(buf == 10)[first - line0 - 1]) + 1
            blk = blk[start:]
            line0 = first
            nl = blk.count(b"\n") + (0 if blk.endswith(b"\n") else 1)
        got = _fast_block(np.frombuffer(blk, dtype=np.uint8), ncols) if blk else None
        if got is None:
            got = _exact_block(path, blk, line0, ncols, final=nxt is None)
        vals, idx = got
        if vals.size:
            if nonfinite is None:
                bad = ~np.isfinite(vals)
                if bad.any():
                    r, c = np.argwhere(bad)[0]
                    nonfinite = (line0 + int(idx[r]) + 1, int(c), float(vals[r, c]))
            k_rows = vals.shape[0]
            if not cols:  # rows expected: the file's size over this block's bytes per data row
                cap = int(1.02 * _file_size(path) * k_rows / max(1, len(blk))) + 1024
                cols = [np.empty(max(cap, k_rows)) for _ in keep]
            elif filled + k_rows > cols[0].size:
                cap = max(filled + k_rows, int(1.25 * cols[0].size))
                for col in cols:
                    col.resize(cap, refcheck=False)  # no view of it exists (written by slices only)
            for col, c in zip(cols, keep, strict=True):
                col[filled : filled + k_rows] = vals[:, c]
            filled += k_rows
            rows.add(idx + line0)
        line0 += nl
        blk = nxt
    if not rows.n:
        raise InputError(path, "no data rows")
    if nonfinite is not None:
        line, c, v = nonfinite
        raise InputError(path, f"value {v} (NaN or infinite) in column {c + 1}", line=line)
    for col in cols:
        col.resize(filled, refcheck=False)  # shrunk in place
    return cols, rows


def _file_size(path: Path) -> int:
    try:
        return path.stat().st_size
    except OSError:  # (read a moment ago: the estimate only sizes the first allocation)
        return 0
