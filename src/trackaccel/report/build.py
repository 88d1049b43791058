"""Build the per-site calibration reports and the summary page.

:func:`build_site_report` takes simple typed inputs (see :mod:`trackaccel.report.inputs`) and
writes ``<out_dir>/site-N/index.html`` (one self-contained page), ``<out_dir>/site-N/report.pdf``
(the same sections, a page or more each) and ``<out_dir>/site-N/summary.json``; then it rewrites
``<out_dir>/index.html`` linking every site report found in ``out_dir``. All writes are atomic.

References
----------
Thesis chapter 4 (field tests) and chapter 6 (settlement).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import polars as pl

from trackaccel.errors import ParameterError
from trackaccel.fsutil import atomic_write_bytes, atomic_write_text
from trackaccel.provenance import current_project_root
from trackaccel.report.document import Document, Section, display_path
from trackaccel.report.inputs import DampingEstimate, RunResult, SiteStats, ToneCalibration, as_dict

log = logging.getLogger("trackaccel")

#: Catalog tables a site report reads (their files are listed in the provenance).
CATALOG_TABLES = ("test_days", "runs", "consists", "calibration", "peak_displacements", "damping_peaks")

#: Section keys, in page order.
SECTION_KEYS = ("site", "calibration", "runs", "measured", "damping", "stats", "fit", "settlement", "provenance")


@dataclass(frozen=True)
class SiteReport:
    """What :func:`build_site_report` wrote.

    Attributes
    ----------
    site : int
    html : Path
        ``site-N/index.html``.
    pdf : Path
        ``site-N/report.pdf``.
    index : Path
        The summary page ``index.html`` of ``out_dir``.
    sections : tuple of str
        Section keys, in order (the PDF has a title page, then each section from a new page).
    pdf_pages : int
    figures : int
        Figures embedded (the same in the HTML and the PDF).
    provenance : dict
    """

    site: int
    html: Path
    pdf: Path
    index: Path
    sections: tuple[str, ...]
    pdf_pages: int
    figures: int
    provenance: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "site": self.site,
            "html": str(self.html),
            "pdf": str(self.pdf),
            "index": str(self.index),
            "sections": list(self.sections),
            "pdf_pages": self.pdf_pages,
            "figures": self.figures,
            "provenance": self.provenance,
        }


def _input_file(src: Any) -> str:
    """``src`` (a file as a report section shows it) as a file to record in the provenance, or ""
    when it is not one. A shown path is relative to the project root while a pipeline stage runs
    (``display_path``), so it is looked up there as well as from the working folder."""
    if not src:
        return ""
    p = Path(str(src))
    if p.is_file():
        return str(p)
    root = current_project_root()
    if root is not None and not p.is_absolute() and (root / p).is_file():
        return str(root / p)
    return ""


def _footer(version: str) -> str:
    return (f"trackaccel {version} - after the 1994 thesis 'Rail Surface Geometry Defects and Track Settlement'. "
            "Synthetic recordings, where used, are labelled as such in their source files.")


def build_site_report(
    site: int,
    *,
    catalog: Any,
    calibrations: Sequence[ToneCalibration] = (),
    runs: Sequence[RunResult] = (),
    damping: Sequence[DampingEstimate] = (),
    stats: SiteStats | None = None,
    fit: Any = None,
    settlement: Any = None,
    out_dir: str | os.PathLike[str] = "reports",
    extra_inputs: Sequence[str | os.PathLike[str]] = (),
    params: dict[str, Any] | None = None,
    fit_source: str = "",
    settlement_source: str = "",
    skipped: Sequence[str] = (),
    missing: dict[str, str] | None = None,
    stage_files: Any = None,
) -> SiteReport:
    """Write the calibration report of one site (HTML and PDF) and refresh the summary page.

    Parameters
    ----------
    site : int
        1-4.
    catalog : trackaccel.catalog.Catalog
        The field-test catalog (site, test days, tape, channels, positions, Table 4.2, result tables).
    calibrations : sequence of ToneCalibration
        Factor per channel and test day (from tone records, or Table 4.2's rows:
        :func:`trackaccel.report.sections.thesis_calibrations`).
    runs : sequence of RunResult
        Processed windows with their peaks (and displacement traces to plot).
    damping : sequence of DampingEstimate
    stats : SiteStats, optional
        Site statistics (a later stage; omitted when None).
    fit : dict or FitResult, optional
        Fitted ballast stiffness (``FitResult.to_dict()`` keys).
    settlement : dict or SettlementResult, optional
        Energy and settlement (``SettlementResult.to_dict()`` keys).
    out_dir : path
        Output folder (default ``reports``); the site's files go to ``out_dir/site-N/``.
    extra_inputs : sequence of path
        More input files to list (with SHA-256) in the provenance.
    params : dict, optional
        Parameters to record in the provenance.
    fit_source, settlement_source : str
        Where ``fit`` and ``settlement`` came from (shown under their tables).
    skipped : sequence of str
        One-line problems of inputs that were skipped (shown in the report, never dropped silently).
    missing : dict, optional
        Section key -> the stage output it lacks (:func:`~trackaccel.report.gather.gather_site_inputs`);
        the section says so (``stats``, ``fit`` and ``settlement`` then appear with that note alone).
    stage_files : StageFiles, optional
        Where the stage outputs were read from (named in the provenance).

    Returns
    -------
    SiteReport

    Raises
    ------
    ParameterError
        A site outside 1-4, or a site with no runs in the catalog.
    """
    from trackaccel import __version__
    from trackaccel.provenance import provenance
    from trackaccel.report import sections as sec
    from trackaccel.report.html import render_site
    from trackaccel.report.pdf import render_pdf

    if site not in (1, 2, 3, 4):
        raise ParameterError(f"site must be 1, 2, 3 or 4, got {site!r}")
    tests = sec.tests_for_site(catalog, site)
    if not tests:
        raise ParameterError(f"site {site} has no runs in the catalog ({catalog.file('runs')})")
    out = Path(out_dir)
    site_dir = out / f"site-{site}"

    missing = dict(missing or {})
    runs_part = sec.runs_section(site, catalog, runs)
    if skipped:
        runs_part = dataclasses.replace(runs_part, notes=runs_part.notes + tuple(f"Skipped: {s}" for s in skipped))
    parts: list[Section] = [
        sec.site_section(site, catalog),
        sec.calibration_section(site, catalog, calibrations),
        runs_part,
        sec.measured_section(site, catalog),
        sec.damping_section(damping),
    ]
    if stats is not None:
        parts.append(sec.stats_section(site, stats))
    elif "stats" in missing:
        parts.append(Section("stats", "Site statistics"))
    fit_d = as_dict(fit)
    if fit_d is not None:
        parts.append(sec.fit_section(fit_d, fit_source))
    elif "fit" in missing:
        parts.append(Section("fit", "Fitted ballast stiffness"))
    st_d = as_dict(settlement)
    if st_d is not None:
        parts.append(sec.settlement_section(st_d, settlement_source))
    elif "settlement" in missing:
        parts.append(Section("settlement", "Energy and settlement"))
    parts = [dataclasses.replace(p, notes=(f"Missing output: {missing[p.key]}", *p.notes)) if p.key in missing else p
             for p in parts]

    inputs: list[str | os.PathLike[str]] = [str(catalog.file(t)) for t in CATALOG_TABLES]
    for group in (calibrations, runs, damping):
        for item in group:
            for src in (getattr(item, "source", ""), getattr(item, "figure", "")):
                if (f := _input_file(src)) and f not in inputs:
                    inputs.append(f)
    for extra in (stats.source if stats is not None else "", fit_source, settlement_source, *map(str, extra_inputs)):
        if (f := _input_file(extra)) and f not in inputs:
            inputs.append(f)
    origin = stage_files.origin if stage_files is not None and hasattr(stage_files, "origin") else ""
    if origin:
        params = {"stage outputs from": origin, **(params or {})}
    prov = provenance(inputs, {"site": site, "out_dir": display_path(out), **(params or {})},
                      [{"name": "report", "params": {"site": site, "sections": [p.key for p in parts]}}])
    parts.append(sec.provenance_section(prov))

    days = catalog.test_days.filter(pl.col("test").is_in(tests)).sort("test")
    dates = ", ".join(f"test {d['test']} {d['date']} (tape {d['tape']})" for d in days.iter_rows(named=True))
    doc = Document(
        title=f"trackaccel calibration report: site {site}",
        subtitle=f"{dates}. Built by trackaccel {__version__}.",
        sections=tuple(parts),
        meta={"site": site},
    )
    footer = _footer(__version__)
    html = render_site(doc, footer=footer)
    pdf_bytes, pages = render_pdf(doc, footer=footer)
    html_path = atomic_write_text(site_dir / "index.html", html)
    pdf_path = atomic_write_bytes(site_dir / "report.pdf", pdf_bytes)
    n_runs = catalog.runs.filter(pl.col("site") == site).height
    summary = {
        "site": site,
        "dates": dates,
        "summary": (f"{n_runs} runs logged; {len(calibrations)} calibration(s), {len(runs)} processed window(s), "
                    f"{len(damping)} damping estimate(s)"
                    + ("; site statistics" if stats is not None else "")
                    + ("; fitted stiffness" if fit_d is not None else "")
                    + ("; settlement" if st_d is not None else "")),
        "sections": [p.key for p in parts],
        "pdf_pages": pages,
        "trackaccel_version": __version__,
    }
    summary_path = atomic_write_text(site_dir / "summary.json", json.dumps(summary, indent=2))
    index = write_index(out)
    for p in (html_path, pdf_path, summary_path, index):
        _readable(p)
    log.info("site %d report: %s (%d PDF pages, %d figures)", site, html_path, pages, len(doc.images))
    return SiteReport(site=site, html=html_path, pdf=pdf_path, index=index, sections=tuple(p.key for p in parts),
                      pdf_pages=pages, figures=len(doc.images), provenance=prov)


def _readable(path: Path) -> None:
    """Give a report file the usual permissions (rw-r--r-- under the umask): the atomic writer's
    temporary files are private (0600), but a report is meant to be shared or served."""
    umask = os.umask(0)
    os.umask(umask)
    try:
        os.chmod(path, 0o666 & ~umask)
    except OSError:  # pragma: no cover - e.g. a file system without permissions
        pass


def write_index(out_dir: str | os.PathLike[str]) -> Path:
    """Write ``out_dir/index.html`` linking every ``site-N/index.html`` found in ``out_dir``."""
    from trackaccel import __version__
    from trackaccel.report.html import render_index

    out = Path(out_dir)
    sites: list[dict[str, Any]] = []
    for d in sorted(out.glob("site-*")):
        if not (d / "index.html").is_file():
            continue
        try:
            info = json.loads((d / "summary.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            info = {}
        try:
            n = int(d.name.split("-", 1)[1])
        except ValueError:
            continue
        sites.append({
            "site": n,
            "href": f"{d.name}/index.html",
            "pdf_href": f"{d.name}/report.pdf",
            "dates": str(info.get("dates", "")),
            "summary": str(info.get("summary", "")),
        })
    sites.sort(key=lambda s: s["site"])
    html = render_index(sites, title="trackaccel: site calibration reports",
                        subtitle="One report per test site: calibration, runs, damping and the later stages.",
                        footer=_footer(__version__))
    return atomic_write_text(out / "index.html", html)
