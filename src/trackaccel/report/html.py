"""HTML rendering of a report: one self-contained page (figures as base64 PNG, inline CSS).

Jinja2 with autoescape on for every template, so text from data files (catalog notes, flags,
file names) is shown as text, never interpreted as markup.
"""

from __future__ import annotations

from typing import Any

import jinja2

from trackaccel.report.document import Document


def environment() -> jinja2.Environment:
    """The report templates, autoescaped (``templates/*.j2`` are HTML)."""
    return jinja2.Environment(
        loader=jinja2.PackageLoader("trackaccel.report", "templates"),
        autoescape=True,  # every template: text from data files is always escaped
        undefined=jinja2.StrictUndefined,
        trim_blocks=False,
        lstrip_blocks=False,
    )


def render_site(doc: Document, *, footer: str, index_href: str | None = "../index.html") -> str:
    """The site page as HTML text."""
    return environment().get_template("site.html.j2").render(doc=doc, footer=footer, index_href=index_href)


def render_index(sites: list[dict[str, Any]], *, title: str, subtitle: str, footer: str) -> str:
    """The summary page linking every site (``sites``: dicts with site, href, pdf_href, dates, summary)."""
    return environment().get_template("index.html.j2").render(sites=sites, title=title, subtitle=subtitle,
                                                               footer=footer)
