"""The README's main job end to end: pipelines/thesis.toml from raw/ to every site's report.

Runs the shipped pipeline file as it is, with only its output folder moved to a temporary one
(and the serial executor, so the test does not start a process pool inside a test worker).
"""

import re

import pytest

from trackaccel.pipeline import run_pipeline

from .conftest import REPO


@pytest.mark.slow
def test_thesis_pipeline_produces_every_sites_report(tmp_path):
    text = (REPO / "pipelines" / "thesis.toml").read_text(encoding="utf-8")
    out = tmp_path / "reports"
    text, n_root = re.subn(r'(?m)^root = "\.\."', f'root = "{REPO.as_posix()}"', text)
    text, n_out = re.subn(r'(?m)^output = "reports"', f'output = "{out.as_posix()}"', text, count=1)
    assert n_root == 1 and n_out == 1, "pipelines/thesis.toml no longer has root/output lines to redirect"
    spec = tmp_path / "thesis.toml"
    spec.write_text(text, encoding="utf-8")

    res = run_pipeline(spec, executor="serial")
    bad = {st.id: (st.status, st.reason) for st in res.stages if st.status not in ("ran", "cached")}
    assert res.ok and not bad, bad
    # the outputs: a displacement plot and a results table, every site's HTML + PDF, an index
    assert (out / "results.parquet").is_file() and (out / "results.csv").is_file()
    assert list((out / "figures").glob("*_displacement.png"))
    index = (out / "index.html").read_text(encoding="utf-8")
    for site in (1, 2, 3, 4):
        html = out / f"site-{site}" / "index.html"
        pdf = out / f"site-{site}" / "report.pdf"
        assert html.is_file() and pdf.is_file() and pdf.read_bytes()[:5] == b"%PDF-"
        assert f"site-{site}/index.html" in index
        page = html.read_text(encoding="utf-8")
        assert page.count("data:image/png;base64,") >= 5  # tone, stats, fit ... figures embedded
    # sites with recordings show traced displacement windows of the default batch
    assert "0 plotted" not in (out / "site-1" / "index.html").read_text(encoding="utf-8")
    # a rerun is fully cached
    again = run_pipeline(spec, executor="serial")
    assert all(again.status(st.id) == "cached" for st in again.stages)
