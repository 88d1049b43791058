"""The report's document model: sections of paragraphs, tables and figures.

One list of :class:`Section` is rendered twice, to HTML (:mod:`trackaccel.report.html`) and to PDF
(:mod:`trackaccel.report.pdf`), so both carry the same content. Everything here is plain data:
text is stored unescaped and escaped by the renderer (Jinja2 autoescape for HTML, reportlab's
XML escaping for PDF).
"""

from __future__ import annotations

import base64
import io
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from matplotlib.figure import Figure

from trackaccel.provenance import current_project_root, recorded


@dataclass(frozen=True)
class Image:
    """A figure as PNG bytes.

    Attributes
    ----------
    png : bytes
        The PNG file.
    caption : str
        What the figure shows (units included).
    width_px, height_px : int
        Pixel size of the PNG.
    """

    png: bytes
    caption: str
    width_px: int
    height_px: int

    @property
    def data_uri(self) -> str:
        """``data:image/png;base64,...`` for embedding in a self-contained HTML page."""
        return "data:image/png;base64," + base64.b64encode(self.png).decode("ascii")


def figure_image(fig: Figure, caption: str, *, dpi: int = 100) -> Image:
    """Render a matplotlib Figure (Agg) to an :class:`Image` and release it."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    w, h = fig.get_size_inches()
    png = buf.getvalue()
    # actual pixel size from the PNG header (IHDR: bytes 16-24)
    width = int.from_bytes(png[16:20], "big") if png[:8] == b"\x89PNG\r\n\x1a\n" else int(w * dpi)
    height = int.from_bytes(png[20:24], "big") if png[:8] == b"\x89PNG\r\n\x1a\n" else int(h * dpi)
    fig.clear()
    return Image(png=png, caption=caption, width_px=width, height_px=height)


def png_image(path: str | os.PathLike[str], caption: str) -> Image | None:
    """An :class:`Image` from a PNG file another stage wrote, or None if it is not a PNG."""
    try:
        png = Path(path).read_bytes()
    except OSError:
        return None
    if png[:8] != b"\x89PNG\r\n\x1a\n" or len(png) < 24:
        return None
    return Image(png=png, caption=caption, width_px=int.from_bytes(png[16:20], "big"),
                 height_px=int.from_bytes(png[20:24], "big"))


@dataclass(frozen=True)
class Table:
    """A table whose column headers carry the units, e.g. ``"factor [m/s^2 per V]"``.

    Attributes
    ----------
    columns : tuple of str
    rows : tuple of tuple
        Cells are str, int, float or None (shown as a dash); floats are formatted by
        :func:`fmt` with ``digits`` significant digits (trailing zeros dropped) unless a cell is
        already a string.
    caption : str
    source : str
        Provenance of the numbers: input file(s) and parameters, in words.
    digits : int
    """

    columns: tuple[str, ...]
    rows: tuple[tuple[Any, ...], ...]
    caption: str = ""
    source: str = ""
    digits: int = 5

    def cells(self) -> list[list[str]]:
        """Every cell as display text."""
        return [[fmt(v, self.digits) for v in row] for row in self.rows]

    def styled_cells(self) -> list[list[tuple[str, str]]]:
        """Every cell as (display text, CSS class): ``num`` (right-aligned), ``nw`` (short text, kept
        on one line) or ``""``."""
        out = []
        for row in self.rows:
            cells = []
            for v in row:
                text = fmt(v, self.digits)
                if isinstance(v, (int, float)) and not isinstance(v, bool):
                    cls = "num"
                else:
                    cls = "nw" if len(text) <= 12 else ""
                cells.append((text, cls))
            out.append(cells)
        return out


@dataclass(frozen=True)
class Section:
    """One report section (one PDF page or more).

    Attributes
    ----------
    key : str
        Anchor id (``site``, ``calibration``, ``runs``, ``damping``, ``stats``, ``fit``,
        ``settlement``, ``provenance``).
    title : str
    paragraphs : tuple of str
    tables : tuple of Table
    images : tuple of Image
    notes : tuple of str
        Warnings or quality remarks, shown highlighted.
    """

    key: str
    title: str
    paragraphs: tuple[str, ...] = ()
    tables: tuple[Table, ...] = ()
    images: tuple[Image, ...] = ()
    notes: tuple[str, ...] = ()


@dataclass(frozen=True)
class Document:
    """A whole site report."""

    title: str
    subtitle: str
    sections: tuple[Section, ...]
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def images(self) -> list[Image]:
        return [im for s in self.sections for im in s.images]


def display_path(path: Any) -> str:
    """A path as a report shows it: relative to the project root while a pipeline stage runs
    (:func:`trackaccel.provenance.project_root`, set by the runner), so two copies of a project
    give the same report whatever the working folder; otherwise relative to the working
    directory when it lies below it; else as given."""
    p = os.fspath(path)
    if p and current_project_root() is not None:
        return recorded(p)
    try:
        rel = os.path.relpath(p)
    except ValueError:
        return p
    return p if rel.startswith("..") else rel


def fmt(v: Any, digits: int = 4) -> str:
    """Display text of a cell: None/NaN as an en dash, floats to ``digits`` significant digits."""
    if v is None:
        return "\u2013"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            return "\u2013"
        if v == 0:
            return "0"
        mag = math.floor(math.log10(abs(v)))
        if mag >= 7 or mag < -4:
            return f"{v:.{digits}g}"
        if mag >= digits - 1:  # a large number: keep its integer digits, no decimals
            return f"{v:.0f}"
        # `digits` significant digits, trailing zeros dropped (116.0 -> 116, 5.800 -> 5.8)
        text = f"{v:.{max(0, digits - 1 - mag)}f}"
        return text.rstrip("0").rstrip(".") if "." in text else text
    return str(v)
