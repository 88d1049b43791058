"""Per-site calibration reports: content, self-containment, a real headless browser, the PDF."""

from __future__ import annotations

import base64
import io
import json
import os
import re
import shutil
import subprocess
from dataclasses import replace
from pathlib import Path

import polars as pl
import pytest
from click.testing import CliRunner

from trackaccel.cli import main
from trackaccel.report import (
    build_site_report,
    gather_site_inputs,
    thesis_calibrations,
    write_index,
)
from trackaccel.synth.recording import read_truth

from .conftest import REPO

CATALOG = REPO / "raw" / "catalog"
RECORDS = REPO / "raw" / "records"
CHROMIUM = next((p for p in ("/usr/bin/chromium", "/usr/bin/chromium-browser", shutil.which("chromium") or "")
                 if p and Path(p).exists()), None)
IMG_SRC = re.compile(r'<img\s[^>]*src="([^"]+)"')


def _small_pipeline(root: Path, small_pipeline) -> Path:
    """A small pipeline of the thesis's stages (no model fit: too slow for a unit test) over the
    example records and one synthetic recording; returns its output folder."""
    import numpy as np

    from trackaccel.io import read, write_parquet
    from trackaccel.pipeline import run_pipeline
    from trackaccel.record import ChannelMeta, Record

    rec_dir = root / "recordings"
    rec_dir.mkdir(parents=True)
    shutil.copy(RECORDS / "R85_tone.txt", rec_dir)
    z = read(RECORDS / "R97Z.txt")
    x = np.full(80000, float(np.median(z.samples)))
    x[38000:38000 + z.n] = z.samples  # the example bogie pass inside window B (38-55 ksamples) of run 97
    x += 2e-4 * np.random.default_rng(3).standard_normal(x.size)
    write_parquet(Record(x, 32000.0, "V", ChannelMeta(run=97, site=2)), rec_dir / "R97.parquet")
    out = root / "out"
    spec = small_pipeline.write(root / "small.toml", root=REPO.as_posix(), output=out.as_posix(),
                                 inputs=["raw/records/R85_tone.txt", "raw/records/R97Z.txt"],
                                 recordings=rec_dir.as_posix())
    res = run_pipeline(spec, executor="serial")
    assert res.ok, [(s.id, s.reason) for s in res.stages]
    # a fit as `trackaccel fit --json` writes it (a file the user names: the fit stage runs the
    # model, minutes, so this test names one)
    fit = {"site": 2, "kb_n_per_m": 37.25e6, "kb_ci95_n_per_m": [30.0e6, 45.0e6], "thesis_kb_n_per_m": 38.0e6,
           "model_runs": 9, "vehicles": [], "parameters": {"speed_kmh": 110.0}}
    (out / "fit").mkdir()
    (out / "fit" / "site2.json").write_text(json.dumps(fit), encoding="utf-8")
    return out


@pytest.fixture(scope="module")
def run_out(tmp_path_factory, small_pipeline):
    return _small_pipeline(tmp_path_factory.mktemp("run"), small_pipeline)


@pytest.fixture(scope="module")
def site2(run_out, tmp_path_factory):
    out = tmp_path_factory.mktemp("reports")
    kw = gather_site_inputs(2, catalog=CATALOG, records=RECORDS, outputs=run_out, fit=run_out / "fit" / "site2.json")
    rep = build_site_report(2, out_dir=out, **kw)
    return rep, kw, out


@pytest.mark.slow  # end to end (fast set: make test under 90 s; CI runs it)
def test_files_and_index(site2):
    rep, _, out = site2
    assert rep.html == out / "site-2" / "index.html" and rep.html.is_file()
    assert rep.pdf == out / "site-2" / "report.pdf" and rep.pdf.read_bytes()[:5] == b"%PDF-"
    index = (out / "index.html").read_text(encoding="utf-8")
    assert 'href="site-2/index.html"' in index and 'href="site-2/report.pdf"' in index
    # nothing half-written: no temporary files left behind
    assert not list(out.rglob("*.part"))


@pytest.mark.slow  # end to end (fast set: make test under 90 s; CI runs it)
def test_html_is_self_contained(site2):
    from PIL import Image as PILImage

    rep, _, _ = site2
    html = rep.html.read_text(encoding="utf-8")
    # no network: no external scripts, stylesheets, fonts or images
    assert "<script" not in html.lower()
    assert "<link" not in html.lower()
    assert not re.search(r'(src|href)="(https?:)?//', html)
    srcs = IMG_SRC.findall(html)
    assert len(srcs) == rep.figures >= 5  # tone, displacement, stats figures at least
    for s in srcs:
        assert s.startswith("data:image/png;base64,")
        im = PILImage.open(io.BytesIO(base64.b64decode(s.split(",", 1)[1])))
        im.verify()  # a complete, decodable PNG
        assert im.size[0] > 100 and im.size[1] > 100


@pytest.mark.slow  # end to end (fast set: make test under 90 s; CI runs it)
def test_report_content_and_units(site2, run_out):
    rep, kw, _ = site2
    html = rep.html.read_text(encoding="utf-8")
    for needle in ("Site 2 and test days", "1990-11-13", "1990-11-29", "PG4", "PG6", "S2 Sleeper",
                   "factor [m/s^2 per V]", "gain [-]", "peak [mm]", "speed [km/h]", "Damping", "Site statistics",
                   "Provenance", "SHA-256", "trackaccel 0", "R85_tone.json", "R97Z.txt", "results.parquet",
                   "part.parquet", "site_statistics.parquet", "pipeline.json"):
        assert needle in html, needle
    assert rep.sections == ("site", "calibration", "runs", "measured", "damping", "stats", "fit", "provenance")
    # the calibrate stage's tone and the batch's day calibration of the same tone, each as its stage wrote it
    by = {c.origin: c for c in kw["calibrations"]}
    assert set(by) == {"calibrate stage", "batch (tone record)"}
    stage = json.loads((run_out / "calibration" / "R85_tone.json").read_text(encoding="utf-8"))
    assert by["calibrate stage"].factor == stage["calibration_factor"]
    assert by["calibrate stage"].gain == stage["parameters"]["gain"]  # the run's gain, not a constant
    # the example tone was made with Table 4.2's R85 peaks: its factor must come back as 1925
    # (the half-wave fit's peaks within 0.2 % of the printed ones)
    assert stage["calibration_factor"] == pytest.approx(1000 * 2 * 1.414 / (0.7128 + 0.7542) * 0.9987, rel=2e-3)
    # test 4 (29 Nov) has neither a tone record nor a Table 4.2 row: said so, not hidden
    assert "Test 4: no calibration available" in html
    # no damping output holds site 2 (Tables 4.5/4.6 are site 1): said so
    assert "No damping estimate of this site" in html
    # the synthetic record is labelled as such, with its true peak beside the estimate
    assert "SYNTHETIC" in html
    run = next(r for r in kw["runs"] if r.window == "Z")
    # the true peak shown is the record's own: the downward peak of the truth file beside it
    # (stored to 4 decimals of a mm in the record's metadata)
    _, disp, _ = read_truth(RECORDS / "R97Z.truth.parquet")
    assert run.synthetic and run.truth_peak_mm == pytest.approx(-disp.min() * 1e3, abs=6e-5)
    # every run has its trace from a stage output (the displacement record, the batch's traces)
    assert all(r.displacement_mm is not None for r in kw["runs"] if r.window in ("B", "Z"))


def test_thesis_calibration_verdicts():
    from trackaccel.catalog import load_catalog

    cat = load_catalog(CATALOG)
    c1 = thesis_calibrations(1, cat)
    assert [(c.run, c.quality) for c in c1] == [(67, "ok")]
    c3 = thesis_calibrations(3, cat)
    assert c3[0].run == 112 and c3[0].quality == "warning"
    # Table 4.2 prints 1930 for R112; the printed formula gives 1914.8 (0.8 % apart)
    assert c3[0].params["formula_factor"] == pytest.approx(1914.8, abs=0.05)
    assert "1914.8" in c3[0].reasons[0]


@pytest.mark.slow  # end to end (fast set: make test under 90 s; CI runs it)
def test_pdf_has_expected_pages(site2):
    pypdf = pytest.importorskip("pypdf")
    rep, _, _ = site2
    reader = pypdf.PdfReader(str(rep.pdf))
    assert len(reader.pages) == rep.pdf_pages
    # a title page, then every section from a new page (long tables run over more pages)
    assert len(reader.pages) >= 1 + len(rep.sections)
    texts = [p.extract_text() or "" for p in reader.pages]
    assert "calibration report: site 2" in texts[0]
    # one bookmark per section, in order, each on its own page after the title page
    outline = [(o.title, reader.get_destination_page_number(o)) for o in reader.outline]
    titles = ["Site 2 and test days", "Calibration", "Runs processed by trackaccel",
              "Thesis's measured peak displacements", "Damping (logarithmic decrement)", "Site statistics",
              "Fitted ballast stiffness", "Provenance"]
    assert [t for t, _ in outline] == titles
    pages = [p for _, p in outline]
    assert pages[0] == 1 and all(b > a for a, b in zip(pages, pages[1:], strict=False))
    for t, p in outline:
        assert t in texts[p].replace("\n", " ")
    # the figures are in the PDF too
    n_images = sum(len(p.images) for p in reader.pages)
    assert n_images == rep.figures


def _chromium(args, timeout=90):
    return subprocess.run(
        [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync", *args],
        capture_output=True, text=True, timeout=timeout,
    )


PROBE = """<script>
window.__errors = [];
window.addEventListener('error', function (e) {
  window.__errors.push(e.message || ('failed to load ' + (e.target && (e.target.src || e.target.href))));
}, true);
window.addEventListener('load', function () {
  var imgs = Array.prototype.slice.call(document.images);
  var out = {errors: window.__errors, images: imgs.map(function (im) {
    return {complete: im.complete, w: im.naturalWidth, h: im.naturalHeight};
  })};
  var pre = document.createElement('pre');
  pre.id = '__probe';
  pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
});
</script>"""


@pytest.mark.slow  # end to end (fast set: make test under 90 s; CI runs it)
@pytest.mark.browser
def test_page_loads_in_headless_chromium(site2, tmp_path):
    if CHROMIUM is None:
        # in CI the browser check must run: `make test` installs Chromium, so its absence is a failure
        if os.environ.get("CI"):
            pytest.fail("headless Chromium not installed in CI (`make test` installs it: apt-get install chromium)")
        pytest.skip("headless Chromium not installed (`make test` installs it: apt-get install chromium)")
    from PIL import Image as PILImage

    rep, _, _ = site2
    html = rep.html.read_text(encoding="utf-8")
    probe = tmp_path / "probe.html"
    probe.write_text(html.replace("<head>", "<head>" + PROBE, 1), encoding="utf-8")
    udd = tmp_path / "chromium-profile"
    r = _chromium([f"--user-data-dir={udd}", "--virtual-time-budget=10000", "--dump-dom", probe.as_uri()])
    assert r.returncode == 0, r.stderr[-2000:]
    m = re.search(r'<pre id="__probe">(.*?)</pre>', r.stdout, re.S)
    assert m, "the probe did not run: the page did not finish loading"
    res = json.loads(m.group(1).replace("&quot;", '"').replace("&amp;", "&"))
    assert res["errors"] == []
    assert len(res["images"]) == rep.figures
    srcs = IMG_SRC.findall(html)
    for im, src in zip(res["images"], srcs, strict=True):
        png = PILImage.open(io.BytesIO(base64.b64decode(src.split(",", 1)[1])))
        assert im["complete"] and (im["w"], im["h"]) == png.size  # decoded at its own size
    # a screenshot of the real page, to look at
    shot = tmp_path / "site-2.png"
    r = _chromium([f"--user-data-dir={udd}", "--window-size=1300,2600", "--hide-scrollbars",
                   f"--screenshot={shot}", rep.html.as_uri()])
    assert r.returncode == 0 and shot.is_file(), r.stderr[-2000:]
    im = PILImage.open(shot)
    assert im.size == (1300, 2600)
    # not a blank page: the navy header band and plenty of distinct colours
    assert im.convert("RGB").getpixel((20, 20)) == (0x23, 0x39, 0x5D)
    assert len(im.convert("RGB").getcolors(maxcolors=1 << 20) or []) > 50
    print(f"screenshot: {shot}")


def test_text_from_data_files_is_escaped(tmp_path):
    cat_dir = tmp_path / "catalog"
    shutil.copytree(CATALOG, cat_dir)
    runs = cat_dir / "runs.csv"
    lines = runs.read_text(encoding="utf-8").splitlines(keepends=True)
    # the flag (free text, last column) of run 87 (site 2)
    i = next(k for k, ln in enumerate(lines) if ln.startswith("87,"))
    assert lines[i].rstrip("\r\n").endswith(",")
    evil = '<script>alert("x")</script> & <b>bold</b>'
    lines[i] = lines[i].rstrip("\r\n") + '"' + evil.replace('"', '""') + '"\n'
    runs.write_text("".join(lines), encoding="utf-8")
    kw = gather_site_inputs(2, catalog=cat_dir, records=None, with_stats=False)
    rep = build_site_report(2, out_dir=tmp_path / "out", **kw)
    html = rep.html.read_text(encoding="utf-8")
    assert "<script>" not in html and "<b>bold</b>" not in html
    assert "&lt;script&gt;alert(&#34;x&#34;)&lt;/script&gt; &amp; &lt;b&gt;bold&lt;/b&gt;" in html
    # and the PDF shows it as text too (reportlab would choke on it as markup)
    pypdf = pytest.importorskip("pypdf")
    text = "".join(p.extract_text() or "" for p in pypdf.PdfReader(str(rep.pdf)).pages)
    assert "<script>alert" in text.replace("\n", "")


def test_optional_later_stages_slot_in(tmp_path):
    kw = gather_site_inputs(4, catalog=CATALOG, records=None, with_stats=False)
    fit = {
        "site": 4, "kb_n_per_m": 41.0e6, "kb_ci95_n_per_m": [36.0e6, 47.0e6], "thesis_kb_n_per_m": 43.0e6,
        "model_runs": 14, "wall_time_s": 3.2, "combine_rule": "weighted mean of ln kb",
        "vehicles": [{"vehicle": "GM", "target_mm": 1.5, "target_ci95_mm": [1.3, 1.7], "kb_n_per_m": 40e6,
                      "kb_ci95_n_per_m": [35e6, 46e6], "model_mm_at_fit": 1.5, "model_runs": 7,
                      "grid_kb_n_per_m": [20e6, 40e6, 80e6], "grid_mm": [2.4, 1.5, 0.9]}],
        "parameters": {"speed_kmh": 110.0, "defect": "site4"},
    }
    settlement = {
        "site": 4, "defect": "site4", "rate_mm_per_mj": 23.8, "model_runs": 36, "wall_time_s": 20.0,
        "energy_j_per_sleeper": [1.0e4, 3.0e4, 1.2e4], "energy_perfect_j_per_sleeper": [0.9e4, 1.0e4, 0.9e4],
        "settlement_mm_per_sleeper": [0.238, 0.714, 0.286], "differential_settlement_mm_per_sleeper": [0.02, 0.48, 0.07],
        "sleeper_offsets": [-1, 0, 1], "complete": [True, True, True],
        "cells": [{"direction": "westbound", "speed_kmh": 80, "axle_load_t": 14, "bogies": 4534, "preset": "aqmh4247-14t",
                   "peak_energy_j_per_bogie": 2.1, "peak_sleeper_displacement_mm": 1.1, "peak_contact_force_kn": 120.0}],
    }
    base = build_site_report(4, out_dir=tmp_path / "a", **kw)
    kw.update(fit=fit, settlement=settlement, fit_source="fit-4.toml", settlement_source="settlement-4.json")
    full = build_site_report(4, out_dir=tmp_path / "b", **kw)
    assert full.sections[-3:] == ("fit", "settlement", "provenance")
    assert "fit" not in base.sections and "settlement" not in base.sections
    assert full.pdf_pages >= base.pdf_pages + 2
    assert full.figures == base.figures + 2
    html = full.html.read_text(encoding="utf-8")
    assert "Fitted ballast stiffness" in html and "41" in html and "[MN/m]" in html
    assert "Energy and settlement" in html and "settlement [mm]" in html and "23.8" in html


@pytest.mark.slow  # end to end (fast set: make test under 90 s; CI runs it)
def test_bad_or_missing_outputs_are_named(tmp_path, run_out):
    from trackaccel.errors import InputError

    # nothing given: every section that needs a stage output says which one it lacks
    kw = gather_site_inputs(2, catalog=CATALOG, records=RECORDS, with_stats=True)
    assert set(kw["missing"]) == {"calibration", "runs", "damping", "stats"}
    # the records are not processed: the one without an output is named
    assert any("R97Z.txt" in s and "no processing output" in s for s in kw["skipped"])
    rep = build_site_report(2, out_dir=tmp_path / "out", **kw)
    html = rep.html.read_text(encoding="utf-8")
    assert html.count("Missing output:") == 4 and "site_statistics.parquet" in html
    # a stage output that is not one: one error naming the file
    bad = tmp_path / "results.parquet"
    bad.write_bytes(b"not parquet")
    with pytest.raises(InputError, match="results.parquet"):
        gather_site_inputs(2, catalog=CATALOG, records=None, process=bad)
    with pytest.raises(InputError, match="site statistics table"):
        gather_site_inputs(2, catalog=CATALOG, records=None, stats=run_out / "results.parquet")


def test_index_links_every_site(tmp_path):
    for s in (1, 3):
        build_site_report(s, out_dir=tmp_path, **gather_site_inputs(s, catalog=CATALOG, records=None, with_stats=False))
    html = write_index(tmp_path).read_text(encoding="utf-8")
    assert html.count('class="card"') == 2
    assert 'href="site-1/index.html"' in html and 'href="site-3/index.html"' in html


def test_cli_report_json_and_errors(tmp_path):
    runner = CliRunner()
    r = runner.invoke(main, ["report", "--site", "3", "--out", str(tmp_path), "--records", str(tmp_path / "none"),
                             "--no-stats", "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert d["reports"][0]["site"] == 3 and Path(d["reports"][0]["html"]).is_file()
    assert d["index"] == str(tmp_path / "index.html") and d["problems"] == []
    # a missing fit file: one line naming it, exit 2, no traceback, and nothing written for the site
    r = runner.invoke(main, ["report", "--site", "1", "--out", str(tmp_path / "x"), "--no-stats",
                             "--fit", str(tmp_path / "nofit.toml")])
    assert r.exit_code == 2 and "Traceback" not in r.output
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and "nofit.toml" in lines[0] and "not found" in lines[0]
    assert not (tmp_path / "x" / "site-1").exists()
    r = runner.invoke(main, ["report"])
    assert r.exit_code == 2 and "--site" in r.output
    r = runner.invoke(main, ["report", "--help"])
    assert r.exit_code == 0 and "Examples" in r.output and "--site" in r.output


@pytest.mark.slow  # end to end (fast set: make test under 90 s; CI runs it)
def test_site1_damping_shows_the_thesis_cells(tmp_path, run_out):
    import math

    kw = gather_site_inputs(1, catalog=CATALOG, records=None, with_stats=False, damping=run_out / "damping.json")
    rep = build_site_report(1, out_dir=tmp_path, **kw)
    html = rep.html.read_text(encoding="utf-8")
    # the withheld "Decrement %" cells of Tables 4.5/4.6, by the printed formula (1/2) log10(x0/x2)
    for x0, x2 in ((0.0240, 0.0101), (0.0208, 0.0050), (0.0257, 0.0093), (0.0189, 0.0060)):
        cell = 100 * math.log10(x0 / x2) / 2
        assert f"{cell:.5g}" in html, cell
    assert "thesis convention 24.2 %" in html  # "the average of these decrements is 24 %"
    assert "damping ratio 8.8 % of critical (standard)" in html


@pytest.mark.slow  # end to end (fast set: make test under 90 s; CI runs it)
def test_report_from_a_batch_folder(tmp_path, run_out):
    """A `trackaccel batch` folder alone: the report shows its rows, its day factor and the window
    traces it wrote (_traces.arrow), each trace the curve whose peak the table reports."""
    import numpy as np

    from trackaccel import batch as B

    out = run_out / "batch"
    table = B.read_results(out)
    kw = gather_site_inputs(2, catalog=CATALOG, records=None, batch=out, with_stats=False)
    assert len(kw["runs"]) == table.height >= 2
    assert {r.window for r in kw["runs"]} == {"B", "D"}
    cal = [c for c in kw["calibrations"] if c.test == 2]
    assert len(cal) == 1 and cal[0].origin == "batch (tone record)" and cal[0].figure.endswith("test=2.png")
    assert cal[0].factor == float(table["calibration_factor"][0])
    traces = pl.read_ipc(out / "site=2" / "run=97" / "_traces.arrow")
    for w in ("B", "D"):
        r = next(r for r in kw["runs"] if r.window == w and r.displacement_mm is not None)
        np.testing.assert_array_equal(r.displacement_mm, traces.filter(pl.col("window") == w)["displacement_mm"])
    # window B holds the bogie pass: its decimated trace (every 4th sample of a 17 000-sample
    # window) keeps the table's window peak within 1 % (the pass's peak is ~500 samples wide)
    b = next(r for r in kw["runs"] if r.window == "B" and r.displacement_mm is not None)
    assert float(np.max(np.abs(b.displacement_mm))) == pytest.approx(
        float(table.filter(pl.col("window") == "B")["window_peak_mm"][0]), rel=0.01)
    rep = build_site_report(2, out_dir=tmp_path / "out", **kw)
    html = rep.html.read_text(encoding="utf-8")
    assert "batch (tone record)" in html and "R97.parquet" in html
    assert rep.figures == 1 + 2  # the tone and both windows


def test_settlement_section_embeds_the_settlement_commands_figures(tmp_path):
    """The figures `trackaccel settlement` writes beside its JSON (Figs 6.6-6.13) appear in the
    site's report; a file that is not a PNG is not embedded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from trackaccel.report.sections import settlement_section

    src = tmp_path / "site1-settlement.json"
    st = {"site": 1, "energy_j_per_sleeper": [1.0, 2.0], "settlement_mm_per_sleeper": [0.1, 0.2],
          "energy_perfect_j_per_sleeper": [0.5, 0.5], "rate_mm_per_mj": 23.8, "cells": []}
    src.write_text(json.dumps(st), encoding="utf-8")
    fig, ax = plt.subplots()
    ax.plot([0, 1])
    fig.savefig(tmp_path / "site1-energy-per-bogie.png")
    plt.close(fig)
    (tmp_path / "site1-cumulative-energy.png").write_bytes(b"not a png")
    without = settlement_section(st, "")
    with_files = settlement_section(st, str(src))
    assert len(with_files.images) == len(without.images) + 1
    assert "Fig. 6.6" in with_files.images[-1].caption


# ----------------------------------------------------------------------------------------------
# a report reads its run: the same numbers as the run's tables, and a changed table changes it
# ----------------------------------------------------------------------------------------------
def _cells(section, caption_start):
    table = next(t for t in section.tables if t.caption.startswith(caption_start))
    return [dict(zip(table.columns, row, strict=True)) for row in table.rows]


@pytest.mark.slow  # end to end (fast set: make test under 90 s; CI runs it)
def test_report_shows_the_numbers_of_its_run(site2, run_out, tmp_path):
    """Every number of the report is its run's: compared cell by cell (exact: read, not recomputed)."""
    from trackaccel.report import sections as sec

    rep, kw, _ = site2
    cat = kw["catalog"]
    # calibration factors: the calibrate stage's JSON and the batch's day calibration
    cal = {r["from"]: r for r in _cells(sec.calibration_section(2, cat, kw["calibrations"]), "Calibration factor")}
    stage = json.loads((run_out / "calibration" / "R85_tone.json").read_text(encoding="utf-8"))
    day = json.loads((run_out / "batch" / "_calibrations" / "test=2.json").read_text(encoding="utf-8"))
    assert cal["calibrate stage"]["factor [m/s^2 per V]"] == stage["calibration_factor"]
    assert cal["calibrate stage"]["Vpos [V]"] == stage["positive_peak_v"]
    assert cal["batch (tone record)"]["factor [m/s^2 per V]"] == day["factor"]
    assert cal["batch (tone record)"]["gain [-]"] == day["result"]["parameters"]["gain"]
    # peaks: the process stage's table and the batch's partition, row by row
    runs = _cells(sec.runs_section(2, cat, kw["runs"]), "Peak displacement")
    proc = pl.read_parquet(run_out / "results.parquet").row(0, named=True)
    z = next(r for r in runs if r["window"] == "Z")
    assert (z["peak down [mm]"], z["peak up [mm]"], z["peak [mm]"], z["factor [m/s^2 per V]"]) == (
        proc["peak_down_mm"], proc["peak_up_mm"], proc["peak_displacement_mm"], proc["calibration_factor"])
    batch = pl.read_parquet(run_out / "batch" / "site=2" / "run=97" / "part.parquet")
    shown = sorted((r["window"], r["vehicles"], r["peak [mm]"]) for r in runs if r["window"] != "Z")
    assert shown == sorted(zip(batch["window"], batch["vehicle"], batch["peak_displacement_mm"], strict=True))
    # statistics: the stats stage's table
    st = pl.read_parquet(run_out / "stats" / "site_statistics.parquet").filter(pl.col("site") == 2)
    rows = {r["vehicle class"]: r for r in _cells(sec.stats_section(2, replace(kw["stats"], observations=None)),
                                                  "Site statistics")}
    for r in st.iter_rows(named=True):
        assert rows[r["vehicle_class"]]["at reference speed [mm]"] == r["at_speed_mm"]
        assert rows[r["vehicle_class"]]["n"] == r["n"]
    # fitted kb: the fit file's, in MN/m
    fit = _cells(sec.fit_section(kw["fit"], kw["fit_source"]), "Ballast stiffness")
    assert fit[0]["fitted kb [MN/m]"] == 37.25
    # damping (site 1): the damping stage's table
    kw1 = gather_site_inputs(1, catalog=CATALOG, records=None, outputs=run_out, with_stats=False)
    dam = {(r["estimate"], r["n [cycles]"]): r for r in _cells(sec.damping_section(kw1["damping"]), "Damping estimates")}
    table = pl.read_parquet(run_out / "damping.parquet").filter(pl.col("site") == 1)
    assert len(dam) == table.height == 2
    for r in table.iter_rows(named=True):
        assert dam[(r["source"], r["n_cycles"])]["damping ratio [% of critical]"] == pytest.approx(
            r["damping_percent_of_critical"], rel=1e-15)  # the same float, through JSON
    # and the page itself shows them (as the document formats them)
    from trackaccel.report.document import fmt

    html = rep.html.read_text(encoding="utf-8")
    for v in (stage["calibration_factor"], day["factor"], proc["peak_displacement_mm"],
              *batch["peak_displacement_mm"].to_list(), *[x for x in st["at_speed_mm"].to_list() if x is not None]):
        assert fmt(v, 5) in html, v  # tables show 5 significant digits


@pytest.mark.slow  # end to end (fast set: make test under 90 s; CI runs it)
def test_changing_a_stage_output_changes_the_report(run_out, tmp_path):
    """Edit one number in each stage output: the report follows (it reads, it does not recompute)."""
    from trackaccel.report import sections as sec

    out = tmp_path / "out"
    shutil.copytree(run_out, out)
    cal = out / "calibration" / "R85_tone.json"
    d = json.loads(cal.read_text(encoding="utf-8"))
    d["calibration_factor"], d["parameters"]["gain"] = 1234.5, 640.0
    cal.write_text(json.dumps(d), encoding="utf-8")
    res = pl.read_parquet(out / "results.parquet").with_columns(pl.lit(9.876).alias("peak_displacement_mm"))
    res.write_parquet(out / "results.parquet")
    part = out / "batch" / "site=2" / "run=97" / "part.parquet"
    pl.read_parquet(part).with_columns(pl.lit(4.321).alias("peak_displacement_mm")).write_parquet(part)
    stp = out / "stats" / "site_statistics.parquet"
    pl.read_parquet(stp).with_columns(pl.lit(7.654).alias("at_speed_mm")).write_parquet(stp)
    dj = out / "damping.json"
    dd = json.loads(dj.read_text(encoding="utf-8"))
    for e in dd["estimates"]:
        e["result"]["damping_ratio"] = 0.3141
    dj.write_text(json.dumps(dd), encoding="utf-8")
    # the pipeline.json names the original files: point at the copies through the default layout
    (out / "pipeline.json").unlink()

    kw = gather_site_inputs(2, catalog=CATALOG, records=None, outputs=out, fit=out / "fit" / "site2.json")
    cat = kw["catalog"]
    cal_rows = {r["from"]: r for r in _cells(sec.calibration_section(2, cat, kw["calibrations"]), "Calibration")}
    assert cal_rows["calibrate stage"]["factor [m/s^2 per V]"] == 1234.5
    assert cal_rows["calibrate stage"]["gain [-]"] == 640.0
    assert cal_rows["calibrate stage"]["nominal [m/s^2 per V]"] == pytest.approx(640.0 * 0.9987, rel=1e-12)
    peaks = {r["window"]: r["peak [mm]"] for r in _cells(sec.runs_section(2, cat, kw["runs"]), "Peak")}
    assert peaks == {"Z": 9.876, "B": 4.321, "D": 4.321}
    assert {r["at_speed_mm"] for r in kw["stats"].rows.iter_rows(named=True)} == {7.654}
    kw1 = gather_site_inputs(1, catalog=CATALOG, records=None, outputs=out, with_stats=False)
    assert {round(r[8], 6) for r in sec.damping_section(kw1["damping"]).tables[0].rows} == {31.41}


@pytest.mark.slow  # end to end (fast set: make test under 90 s; CI runs it)
def test_cli_reads_a_pipeline_folder_or_named_outputs(run_out, tmp_path):
    from trackaccel.report.document import fmt

    stage = json.loads((run_out / "calibration" / "R85_tone.json").read_text(encoding="utf-8"))
    peak = pl.read_parquet(run_out / "results.parquet")["peak_displacement_mm"][0]
    runner = CliRunner()
    # the run's folder (its pipeline.json says where each stage wrote)
    r = runner.invoke(main, ["report", "--site", "2", "--outputs", str(run_out), "--out", str(tmp_path / "a"),
                             "--no-stats", "--records", str(tmp_path / "none"), "--json"])
    assert r.exit_code == 0, r.output
    html = Path(json.loads(r.output)["reports"][0]["html"]).read_text(encoding="utf-8")
    assert fmt(stage["calibration_factor"], 5) in html and fmt(peak, 5) in html and "pipeline.json" in html
    # the same outputs named one by one
    r = runner.invoke(main, ["report", "--site", "2", "--out", str(tmp_path / "b"), "--no-stats",
                             "--records", str(tmp_path / "none"),
                             "--calibration", str(run_out / "calibration" / "R85_tone.json"),
                             "--process", str(run_out / "results.parquet"), "--damping", str(run_out / "damping.json")])
    assert r.exit_code == 0, r.output
    html = (tmp_path / "b" / "site-2" / "index.html").read_text(encoding="utf-8")
    assert fmt(stage["calibration_factor"], 5) in html and fmt(peak, 5) in html
    assert "Missing output:" not in html  # calibration, runs and damping given; statistics left out
    # a named output that does not exist: one line naming it, exit 2
    r = runner.invoke(main, ["report", "--site", "2", "--out", str(tmp_path / "c"), "--no-stats",
                             "--damping", str(tmp_path / "nodamping.json")])
    assert r.exit_code == 2 and "nodamping.json" in r.output and "Traceback" not in r.output
