"""Shared test configuration: headless matplotlib, paths to the repository's data, and the
small pipeline the pipeline, batch, report and path tests run (one builder, :func:`small_pipeline`)."""

import json
import os
import shutil
import time
from collections.abc import Sequence
from pathlib import Path

import matplotlib
import numpy as np
import pytest

from trackaccel.synth.response import BogieSpec, bogie_response

matplotlib.use("Agg")

REPO = Path(__file__).resolve().parents[1]
# The field tables are copied into raw/catalog (see raw/catalog/PROVENANCE.md); tests use that copy.


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO


@pytest.fixture(scope="session")
def _gm_beam_60kmh():
    return bogie_response(BogieSpec("gm", 19.3), 60.0, 1, None, 32000.0, "beam")


@pytest.fixture
def two_gm_bogies(_gm_beam_60kmh) -> np.ndarray:
    """Sleeper acceleration [m/s^2] of two GM bogies (beam truth, site 1, 60 km/h) passing at
    0.7 s and 1.3 s of a 2.2 s record at 32 kHz: a rest of ~0.3 s between them. A fresh array
    for each test (tests add to it)."""
    fs = 32000.0
    r = _gm_beam_60kmh
    t = np.arange(int(2.2 * fs)) / fs
    acc = np.zeros(t.size)
    for tc in (0.7, 1.3):
        acc -= np.interp(t - tc, r.t, r.acc, left=0.0, right=0.0)
    return acc


# The stages of the small pipeline: the signal chain of the example records (4.7-4.9) and the
# batch of a recordings folder with what reads it (damping, statistics). No model fit: minutes.
_SIGNAL_STAGES = """
[[stages]]
stage = "ingest"
inputs = {inputs}

[[stages]]
stage = "calibrate"
plot = false

[[stages]]
stage = "process"
preset = "thesis"
plots = false
"""
_BATCH_STAGES = """
[[stages]]
stage = "batch"
recordings = "{recordings}"
preset = "thesis"
windows = ["B", "D"]

[[stages]]
stage = "damping"

[[stages]]
stage = "stats"
source = "measured"
plots = false
"""


def write_small_pipeline(path: Path, *, root: str, output: str, inputs: Sequence[str] | None = None,
                         recordings: str | None = None, name: str = "small") -> Path:
    """Write a small pipeline file: ingest/calibrate/process of ``inputs`` (when given) and
    batch/damping/stats of ``recordings`` (when given), windows B and D only, serial-friendly."""
    text = f'[pipeline]\nname = "{name}"\nroot = "{root}"\noutput = "{output}"\n'
    if inputs is not None:
        text += _SIGNAL_STAGES.format(inputs=json.dumps(list(inputs)))
    if recordings is not None:
        text += _BATCH_STAGES.format(recordings=recordings)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


def copy_project_data(folder: Path, *, records: Sequence[str] = (), recordings: Path | None = None,
                      catalog: bool = False) -> None:
    """Copy into ``folder/raw``: the named example records, a recordings folder, the catalog."""
    if records:
        (folder / "raw" / "records").mkdir(parents=True, exist_ok=True)
        for n in records:
            shutil.copy(REPO / "raw" / "records" / n, folder / "raw" / "records" / n)
    if recordings is not None:
        shutil.copytree(recordings, folder / "raw" / "recordings")
    if catalog:
        shutil.copytree(REPO / "raw" / "catalog", folder / "raw" / "catalog")


class SmallPipeline:
    """The shared builder (fixture ``small_pipeline``): ``.write(...)`` a pipeline file,
    ``.copy(...)`` the data a project needs (see :func:`write_small_pipeline`)."""

    write = staticmethod(write_small_pipeline)
    copy = staticmethod(copy_project_data)


@pytest.fixture(scope="session")
def small_pipeline() -> SmallPipeline:
    return SmallPipeline()


# CPU time per test (the machine is shared, so wall time alone misleads). Set TRACKACCEL_CPU_LOG
# to a file path and every test appends one JSON line: nodeid, wall and CPU seconds (this process
# plus the children it waited for: CLI subprocesses, mypy, import-linter), setup included.
_CPU_LOG = os.environ.get("TRACKACCEL_CPU_LOG")


def _cpu_now() -> float:
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    if not _CPU_LOG:
        yield
        return
    cpu0, wall0 = _cpu_now(), time.perf_counter()
    yield
    row = {"test": item.nodeid, "wall": time.perf_counter() - wall0, "cpu": _cpu_now() - cpu0}
    with open(_CPU_LOG, "a", encoding="utf-8") as fh:
        fh.write(json.dumps(row) + "\n")
