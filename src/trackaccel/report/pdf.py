"""PDF rendering of a report with reportlab: a title page, then one page (or more) per section.

Each section starts a new page and has a bookmark (PDF outline entry). Landscape A4, so wide
tables fit; every text cell is a reportlab Paragraph with its text
XML-escaped (text from data files is never read as markup).
"""

from __future__ import annotations

import io
from typing import Any
from xml.sax.saxutils import escape

from trackaccel.report.document import Document, Section, Table


def _styles() -> dict[str, Any]:
    from reportlab.lib.styles import ParagraphStyle, getSampleStyleSheet

    ss = getSampleStyleSheet()
    return {
        "title": ss["Title"],
        "h1": ss["Heading1"],
        "h3": ParagraphStyle("h3", parent=ss["Heading3"], fontSize=10, spaceBefore=6, spaceAfter=3),
        "body": ParagraphStyle("body", parent=ss["BodyText"], fontSize=9, leading=11.5),
        "note": ParagraphStyle("note", parent=ss["BodyText"], fontSize=8.5, leading=11, backColor="#fff6e0",
                               borderPadding=3, spaceBefore=3, spaceAfter=3),
        "cell": ParagraphStyle("cell", parent=ss["BodyText"], fontSize=6.2, leading=7.4),
        "head": ParagraphStyle("head", parent=ss["BodyText"], fontSize=6.2, leading=7.4, fontName="Helvetica-Bold"),
        "small": ParagraphStyle("small", parent=ss["BodyText"], fontSize=7, leading=8.5, textColor="#5a6475"),
        "caption": ParagraphStyle("caption", parent=ss["BodyText"], fontSize=7.5, leading=9, textColor="#4a5466"),
    }


def _p(text: Any, style: Any) -> Any:
    from reportlab.platypus import Paragraph

    return Paragraph(escape(str(text)), style)


def _table(t: Table, st: dict[str, Any], width: float) -> list[Any]:
    from reportlab.lib import colors
    from reportlab.platypus import LongTable, TableStyle

    out: list[Any] = []
    if t.caption:
        out.append(_p(t.caption, st["h3"]))
    cells = t.cells()
    data = [[_p(c, st["head"]) for c in t.columns]] + [[_p(c, st["cell"]) for c in row] for row in cells]
    # column widths by content: the longest cell (or header word), between 4 and 40 characters
    need = []
    for j, head in enumerate(t.columns):
        longest_word = max((len(w) for w in str(head).split()), default=1)
        longest_cell = max((len(row[j]) for row in cells if j < len(row)), default=1)
        need.append(min(40.0, max(4.0, longest_word, min(longest_cell, 40))))
    total = sum(need) or 1.0
    tbl = LongTable(data, colWidths=[width * n / total for n in need], repeatRows=1)
    tbl.setStyle(TableStyle([
        ("GRID", (0, 0), (-1, -1), 0.25, colors.HexColor("#cfd6e1")),
        ("BACKGROUND", (0, 0), (-1, 0), colors.HexColor("#eef2f8")),
        ("VALIGN", (0, 0), (-1, -1), "TOP"),
        ("LEFTPADDING", (0, 0), (-1, -1), 2),
        ("RIGHTPADDING", (0, 0), (-1, -1), 2),
        ("TOPPADDING", (0, 0), (-1, -1), 1),
        ("BOTTOMPADDING", (0, 0), (-1, -1), 1),
    ]))
    out.append(tbl)
    if t.source:
        out.append(_p(f"Source: {t.source}", st["small"]))
    return out


def _bookmark(key: str, title: str) -> Any:
    """A zero-size flowable that puts a PDF bookmark (outline entry) where it is drawn."""
    from reportlab.platypus import Flowable

    class Bookmark(Flowable):
        def wrap(self, aw: float, ah: float) -> tuple[float, float]:
            return 0, 0

        def draw(self) -> None:
            self.canv.bookmarkPage(key)
            self.canv.addOutlineEntry(title, key, level=0)

    return Bookmark()


def _section(s: Section, st: dict[str, Any], width: float, height: float) -> list[Any]:
    from reportlab.platypus import Image as RLImage
    from reportlab.platypus import KeepTogether, Spacer

    flow: list[Any] = [_bookmark(s.key, s.title), _p(s.title, st["h1"])]
    flow += [_p(p, st["body"]) for p in s.paragraphs]
    flow += [_p(n, st["note"]) for n in s.notes]
    for t in s.tables:
        flow += _table(t, st, width)
        flow.append(Spacer(1, 4))
    for im in s.images:
        w = min(width, im.width_px * 0.75)
        h = w * im.height_px / im.width_px
        if h > 0.8 * height:
            h = 0.8 * height
            w = h * im.width_px / im.height_px
        flow.append(KeepTogether([RLImage(io.BytesIO(im.png), width=w, height=h), _p(im.caption, st["caption"]),
                                  Spacer(1, 6)]))
    return flow


def render_pdf(doc: Document, *, footer: str) -> tuple[bytes, int]:
    """The report as PDF: a title page, then each section from a new page.

    Returns
    -------
    (bytes, int)
        The PDF file and its number of pages.
    """
    from reportlab.lib.pagesizes import A4, landscape
    from reportlab.lib.units import mm
    from reportlab.platypus import PageBreak, SimpleDocTemplate

    st = _styles()
    buf = io.BytesIO()
    pagesize = landscape(A4)
    margin = 12 * mm
    pdf = SimpleDocTemplate(buf, pagesize=pagesize, leftMargin=margin, rightMargin=margin, topMargin=margin,
                            bottomMargin=14 * mm, title=doc.title, author="trackaccel", subject=doc.subtitle)
    width = pagesize[0] - 2 * margin
    height = pagesize[1] - margin - 14 * mm

    pages = [0]

    def on_page(canvas: Any, d: Any) -> None:
        pages[0] = max(pages[0], d.page)
        canvas.saveState()
        canvas.setFont("Helvetica", 7)
        canvas.setFillGray(0.35)
        canvas.drawString(margin, 7 * mm, f"{doc.title} - {footer}"[:220])
        canvas.drawRightString(pagesize[0] - margin, 7 * mm, f"page {d.page}")
        canvas.restoreState()

    flow: list[Any] = [_p(doc.title, st["title"]), _p(doc.subtitle, st["body"])]
    flow.append(_p("Contents: " + "; ".join(s.title for s in doc.sections), st["body"]))
    for s in doc.sections:
        flow.append(PageBreak())
        flow += _section(s, st, width, height)
    pdf.build(flow, onFirstPage=on_page, onLaterPages=on_page)
    return buf.getvalue(), pages[0]
