"""A pipeline's site reports name files relative to the project, whatever the working folder
(issue 11, item 6: "outputs record paths relative to the project, so clones agree byte for byte").

Before: run from outside the project, every "Source:" line of the site reports, the runs table's
source column and the provenance list held the project's absolute path (63 times in site 1's page
of `pipelines/thesis.toml`), and the batch stage drew no tone figure (it opened the calibration's
project-relative tone path from the working folder, and read the receipts beside the
calibrations as calibrations).
"""

from __future__ import annotations

import logging
import shutil
from pathlib import Path

import numpy as np
import pytest

from trackaccel.io import read, write_parquet
from trackaccel.pipeline import run_pipeline
from trackaccel.provenance import project_root
from trackaccel.record import ChannelMeta, Record
from trackaccel.report.document import display_path

from ..conftest import REPO

PIPE = """
[pipeline]
name = "report-paths"
root = "."
output = "out"

[[stages]]
stage = "batch"
recordings = "raw/recordings"
preset = "thesis"
windows = ["B"]

[[stages]]
stage = "report"
sites = [2]
records = "raw/records"
stats = false
"""


def _project(folder: Path) -> Path:
    """A small copy of a project: the catalog, run 97's day tone and one synthetic run-97 recording."""
    shutil.copytree(REPO / "raw" / "catalog", folder / "raw" / "catalog")
    rec = folder / "raw" / "recordings"
    rec.mkdir(parents=True)
    (folder / "raw" / "records").mkdir()
    shutil.copy(REPO / "raw" / "records" / "R85_tone.txt", rec)
    z = read(REPO / "raw" / "records" / "R97Z.txt")
    x = np.full(80000, float(np.median(z.samples)))
    x[38000:38000 + z.n] = z.samples  # the example bogie pass inside window B of run 97
    x += 2e-4 * np.random.default_rng(3).standard_normal(x.size)
    write_parquet(Record(x, 32000.0, "V", ChannelMeta(run=97, site=2)), rec / "R97.parquet")
    p = folder / "report-paths.toml"
    p.write_text(PIPE, encoding="utf-8")
    return p


def _files_holding(out: Path, needle: str) -> list[str]:
    b = needle.encode()
    return sorted(f.relative_to(out).as_posix() for f in out.rglob("*") if f.is_file() and b in f.read_bytes())


def test_display_path_is_relative_to_the_project_root_while_a_stage_runs(tmp_path, monkeypatch):
    root = tmp_path / "project"
    (root / "raw").mkdir(parents=True)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    f = root / "raw" / "runs.csv"
    # outside a pipeline: a path not below the working folder is shown as given
    assert display_path(f) == str(f)
    with project_root(root):
        assert display_path(f) == "raw/runs.csv"
        outside = tmp_path / "other" / "x.csv"
        assert display_path(outside) == str(outside)  # outside the project: as given
    assert display_path(f) == str(f)  # the root is reset after the stage


@pytest.mark.slow
def test_a_pipelines_site_report_names_no_absolute_path(tmp_path, monkeypatch, caplog):
    project = tmp_path / "project"
    spec = _project(project)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)  # the working folder is outside the project
    with caplog.at_level(logging.WARNING, logger="trackaccel"):
        res = run_pipeline(spec, executor="serial")
    assert res.ok, [(s.id, s.status, s.message) for s in res.stages]
    assert not [r.message for r in caplog.records if "no tone figure" in r.message]
    out = project / "out"
    # the tone figure of the day calibration is drawn (and no figure for a receipt)
    figures = sorted(p.name for p in (out / "batch" / "_calibrations").glob("*.png"))
    assert figures == ["test=2.png"], figures
    html = out / "site-2" / "index.html"
    assert html.is_file()
    assert _files_holding(out, str(project.resolve())) == []
    assert _files_holding(out, str(REPO)) == []
    text = html.read_text(encoding="utf-8")
    assert "Source: raw/catalog/test_days.csv" in text
    assert "batch/site=2/run=97/part.parquet" in text
