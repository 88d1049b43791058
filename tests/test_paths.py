"""Outputs of a pipeline hold no absolute path of the machine (issue 11, item 6): the records a
project ingests record their source relative to the project root, so two copies of a project
agree; a file given from outside the project keeps the path it was given."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pyarrow.parquet as pq

from trackaccel.pipeline import run_pipeline

REPO = Path(__file__).resolve().parents[1]
RECORDS = ("R85_tone.txt", "R97Z.txt", "R115B.mat")

def _project(small_pipeline, folder: Path, inputs: list[str]) -> Path:
    """The example records copied into a project and the shared small pipeline's signal stages."""
    small_pipeline.copy(folder, records=RECORDS)
    return small_pipeline.write(folder / "paths.toml", name="paths", root=".", output="out", inputs=inputs)


def _files_holding(out: Path, needle: str) -> list[str]:
    """Output files whose bytes contain ``needle`` (UTF-8), relative to ``out``."""
    b = needle.encode()
    return sorted(f.relative_to(out).as_posix() for f in out.rglob("*") if f.is_file() and b in f.read_bytes())


def _source(parquet: Path) -> str:
    return json.loads(pq.read_schema(parquet).metadata[b"trackaccel"])["meta"]["source"]


def test_a_pipeline_writes_no_absolute_path_of_its_project(tmp_path, small_pipeline):
    project = tmp_path / "project"
    p = _project(small_pipeline, project, ["raw/records/*.txt", "raw/records/*.mat"])
    r = run_pipeline(p, executor="serial")
    assert r.ok, [(s.id, s.status, s.message) for s in r.stages]
    out = project / "out"
    files = [f for f in out.rglob("*") if f.is_file()]
    assert len(files) >= 6  # the store, the displacements, the tables, the manifests
    # neither the project's folder nor the checkout's is written anywhere (bytes, every file)
    assert _files_holding(out, str(project.resolve())) == []
    assert _files_holding(out, str(REPO)) == []
    # the .mat reader names the file it was given; the store records it relative to the root
    assert _source(out / "store" / "R115B.parquet") == "raw/records/R115B.mat"
    assert _source(out / "displacement" / "R115B.parquet") == "raw/records/R115B.mat"


def test_a_record_from_outside_the_project_keeps_the_path_given(tmp_path, small_pipeline):
    # the .mat record lies outside the project: there is no relative name to give it, so its
    # absolute path is recorded (and is the only one in the outputs)
    project = tmp_path / "project"
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    mat = outside / "R115B.mat"
    shutil.copy(REPO / "raw" / "records" / "R115B.mat", mat)
    p = _project(small_pipeline, project, ["raw/records/*.txt", mat.as_posix()])
    r = run_pipeline(p, executor="serial")
    assert r.ok, [(s.id, s.status, s.message) for s in r.stages]
    out = project / "out"
    assert _files_holding(out, str(project.resolve())) == []
    assert _source(out / "store" / "R115B.parquet") == mat.as_posix()
    assert "store/R115B.parquet" in _files_holding(out, str(outside))
