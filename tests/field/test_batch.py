"""Batch processing (trackaccel.batch, trackaccel batch).

The recordings are short synthetic runs made here with the synth engineer's chain (the first
bogie windows, B and D, of catalog runs 96 at site 2 and 120 at site 4, through the realistic
measurement chain, with their calibration tones and truths), written as Parquet so the tests are
fast. The true calibration factor and the true displacement are known, so the table's
calibration factor, true peak and error columns are checked against independent computations.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import polars as pl
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

import trackaccel
from trackaccel import batch as B
from trackaccel.catalog import load_catalog
from trackaccel.provenance import file_sha256

RUNS = {96: 2, 120: 3}  # run -> test day (run 96: site 2; run 120: site 4)
LETTERS = ("B", "D")
FS = 32000.0


def _write_truth(path: Path, disp: np.ndarray, acc: np.ndarray) -> None:
    t = np.arange(disp.size) / FS
    tbl = pa.table({"time_s": t, "disp_m": disp, "acc_m_s2": acc})
    meta = {"synthetic": True, "units": {"disp_m": "m (positive up: deflection is negative)"}}
    tbl = tbl.replace_schema_metadata({b"trackaccel.truth": json.dumps(meta).encode()})
    pq.write_table(tbl, path)


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    """Short synthetic runs 96 and 120 (windows B and D), tones of tests 2 and 3, truths."""
    from trackaccel.io import write_parquet
    from trackaccel.record import ChannelMeta, Record
    from trackaccel.synth.chain import measure, tone
    from trackaccel.synth.recording import chain_for_test, plan_run, truth_for_plan

    cat = load_catalog()
    d = tmp_path_factory.mktemp("recordings")
    info = {"true_factor": {}, "truth": {}}
    for test in sorted(set(RUNS.values())):
        chain = chain_for_test(test, "realistic")
        out = tone(chain, seed=100 + test, duration_s=0.5)
        cal_run = int(cat.test_days.filter(pl.col("test") == test)["calibration_run"][0])
        write_parquet(Record(out.volts, FS, "V", ChannelMeta(run=cal_run)), d / f"R{cal_run}_tone.parquet")
        info["true_factor"][test] = out.info["true_factor"]
    for run, test in RUNS.items():
        plan = plan_run(cat, run)
        wins = cat.windows_for_run(run).filter(pl.col("letter").is_in(LETTERS))
        end_s = float(wins["end_s"].max()) + 0.3
        bogies = tuple(b for b in plan.bogies if b.t_centre_s < end_s + 0.5)
        plan = dataclasses.replace(plan, bogies=bogies, n_samples=int(end_s * FS))
        truth = truth_for_plan(plan, source="beam")  # the closed-form source: fast
        out = measure(truth.acc, chain_for_test(test, "realistic"), np.random.SeedSequence([7, run]))
        write_parquet(Record(out.volts, FS, "V", ChannelMeta(run=run, site=plan.site)), d / f"R{run}.parquet")
        _write_truth(d / f"R{run}.truth.parquet", truth.disp, truth.acc)
        info["truth"][run] = truth.disp
    (d / "README.md").write_text("synthetic test recordings\n")
    return d, info


def _batch(rec_dir, out, **kw):
    kw.setdefault("preset", "thesis")
    kw.setdefault("executor", "serial")
    kw.setdefault("windows", LETTERS)
    return B.run_batch(rec_dir, out=out, **kw)


def _mtimes(folder: Path) -> dict[str, int]:
    return {str(p.relative_to(folder)): p.stat().st_mtime_ns for p in folder.rglob("*") if p.is_file()}


@pytest.fixture(scope="module")
def first(recordings, tmp_path_factory):
    rec_dir, _ = recordings
    out = tmp_path_factory.mktemp("results")
    return _batch(rec_dir, out), out


def test_table_schema_and_partitioning(first, recordings):
    res, out = first
    rec_dir, info = recordings
    assert res.failed == [] and res.processed == 2 and res.skipped == 0
    cat = load_catalog()
    parts = sorted(out.rglob("*.parquet"))
    assert [p.relative_to(out).as_posix() for p in parts] == ["site=2/run=96/part.parquet",
                                                             "site=4/run=120/part.parquet"]
    for p in parts:
        t = pq.read_table(p)
        assert tuple(t.column_names) == B.COLUMNS
        df = pl.from_arrow(t)
        site = int(p.parent.parent.name.split("=")[1])
        run = int(p.parent.name.split("=")[1])
        assert set(df["site"]) == {site} and set(df["run"]) == {run}
        assert set(df["window"]) == set(LETTERS)
        assert set(df["speed_kmh"]) == {float(cat.run(run)["speed_kmh"])}
        assert set(df["input_sha256"]) == {file_sha256(rec_dir / f"R{run}.parquet")}
        assert B.partition_key(p) is not None
        # one row per vehicle: the lead window B has one, the pair window D two, split contiguously
        for letter, g in df.group_by("window"):
            w = cat.windows_for_run(run).filter(pl.col("letter") == letter[0]).row(0, named=True)
            owners = w["vehicles"].split("|")
            assert g["vehicle"].to_list() == owners
            assert (g["start_sample"] == int(w["start_s"] * FS)).all()
            segs = list(zip(g["segment_start"], g["segment_end"], strict=True))
            assert all(w["start_s"] * FS <= a < b <= w["end_s"] * FS for a, b in segs)
            if len(segs) == 2:
                assert segs[0][1] == segs[1][0]
            # the window's peak is the largest of its vehicles' peaks
            assert g["window_peak_mm"].max() == pytest.approx(g["peak_displacement_mm"].max(), rel=1e-12)
        assert np.allclose(df["peak_displacement_mm"], np.maximum(df["peak_down_mm"], df["peak_up_mm"]))
        assert json.loads(df["params_json"][0]) == res.params
        assert set(df["method"]) == {"fft"} and set(df["preset"]) == {"thesis"}
        # true peak: the largest excursion of the truth over the vehicle's segment, computed here
        d = info["truth"][run]
        for r in df.iter_rows(named=True):
            seg = d[r["segment_start"]:r["segment_end"]]
            true_mm = 1e3 * max(-seg.min(), seg.max(), 0.0)
            assert r["true_peak_mm"] == pytest.approx(true_mm, rel=1e-12)
            assert r["error_mm"] == pytest.approx(r["peak_displacement_mm"] - true_mm, abs=1e-12)
            assert r["rel_error"] == pytest.approx(r["error_mm"] / true_mm, rel=1e-12)
            # a GM bogie at 110-120 km/h deflects the sleeper by millimetres, not microns or metres
            assert 0.3 < true_mm < 10
    # the flat CSV copy holds the same table
    csv = pl.read_csv(out / B.CSV_NAME, infer_schema_length=None)
    table = B.read_results(out)
    assert csv.height == table.height == res.rows == 6
    assert np.allclose(csv["peak_displacement_mm"], table["peak_displacement_mm"], rtol=1e-12)
    man = json.loads((out / B.MANIFEST).read_text())
    assert set(man["partitions"]) == {"site=2/run=96", "site=4/run=120"}
    # dataset readers take the folder as it is (the manifest, CSV and calibrations are skipped)
    import pyarrow.dataset as ds

    part = ds.partitioning(pa.schema([("site", pa.int64()), ("run", pa.int64())]), flavor="hive")
    t = ds.dataset(out, format="parquet", partitioning=part).to_table()
    assert t.num_rows == 6 and set(t.column("run").to_pylist()) == {96, 120}


def test_calibration_factor_from_tone_matches_truth(first, recordings):
    _, out = first
    _, info = recordings
    df = B.read_results(out)
    for test, true_f in info["true_factor"].items():
        f = df.filter(pl.col("test") == test)["calibration_factor"].unique().to_list()
        assert len(f) == 1
        # the bound: the tone calibration within 0.2 % of the factor that made the record
        assert f[0] == pytest.approx(true_f, rel=2e-3)
    assert set(df["calibration_source"].map_elements(lambda s: Path(s).name, return_dtype=pl.String)) == {
        "R85_tone.parquet", "R112_tone.parquet"}


def test_rerun_recomputes_nothing(first, recordings):
    _, out = first
    rec_dir, _ = recordings
    before = _mtimes(out)
    res = _batch(rec_dir, out)
    assert res.processed == 0 and res.skipped == 2 and res.failed == []
    assert res.rows == 6
    assert _mtimes(out) == before  # not one file of the results folder was rewritten


def test_changing_method_or_input_reprocesses(recordings, tmp_path):
    rec_dir, _ = recordings
    out = tmp_path / "out"
    a = _batch(rec_dir, out)
    peaks_thesis = B.read_results(out)["peak_displacement_mm"].to_numpy()
    b = _batch(rec_dir, out, preset="time-domain")
    assert (a.processed, b.processed, b.skipped) == (2, 2, 0)
    df = B.read_results(out)
    assert set(df["method"]) == {"time"} and set(df["preset"]) == {"time-domain"}
    assert not np.allclose(df["peak_displacement_mm"].to_numpy(), peaks_thesis)
    # a changed method parameter is a changed method
    c = _batch(rec_dir, out, preset=None, method="fft", params={"highpass_hz": 5.0})
    assert c.processed == 2
    assert json.loads(B.read_results(out)["params_json"][0])["highpass_hz"] == 5.0
    # a changed recording reprocesses only its own run
    rec2 = tmp_path / "rec"
    shutil.copytree(rec_dir, rec2)
    out2 = tmp_path / "out2"
    _batch(rec2, out2)
    t = pq.read_table(rec2 / "R96.parquet")
    x = t["samples"].to_numpy().copy()
    x[1000] += 1e-3
    pq.write_table(t.set_column(0, "samples", pa.array(x)), rec2 / "R96.parquet")
    d = _batch(rec2, out2)
    assert (d.processed, d.skipped) == (1, 1)


def test_bad_files_are_reported_and_the_rest_processed(recordings, tmp_path):
    rec_dir, _ = recordings
    rec = tmp_path / "rec"
    shutil.copytree(rec_dir, rec)
    (rec / "R96.parquet").write_bytes(b"PAR1 this is not a parquet file")
    res = _batch(rec, tmp_path / "out")
    assert res.processed == 1 and len(res.failed) == 1
    f = res.failed[0]
    assert Path(f.item).name == "R96.parquet"
    assert "R96.parquet" in f.reason and "\n" not in f.reason
    assert sorted(p.relative_to(tmp_path / "out").as_posix() for p in (tmp_path / "out").rglob("*.parquet")) == [
        "site=4/run=120/part.parquet"]

    # a recording shorter than its windows, and a day without its tone
    rec3 = tmp_path / "rec3"
    shutil.copytree(rec_dir, rec3)
    from trackaccel.io import read, write_parquet

    write_parquet(read(rec3 / "R96.parquet").slice_samples(0, 50000), rec3 / "R96.parquet")  # D ends at 60000
    (rec3 / "R96.truth.parquet").unlink()  # (a truth of another length would fail the run)
    (rec3 / "R112_tone.parquet").unlink()
    res = _batch(rec3, tmp_path / "out3")
    errors = {Path(f.item).name: f.reason for f in res.failed}
    assert set(errors) == {"R96.parquet", "R120.parquet"}
    assert "window D" in errors["R96.parquet"] and "outside the record" in errors["R96.parquet"]
    assert "no calibration tone for test 3" in errors["R120.parquet"] and "R112_tone" in errors["R120.parquet"]
    # the bad window costs that window only: run 96's window B is in the table
    assert res.processed == 1
    df = B.read_results(tmp_path / "out3")
    assert df["run"].to_list() == [96] and df["window"].to_list() == ["B"]
    # a rerun reuses run 96 and still reports its bad window
    again = _batch(rec3, tmp_path / "out3")
    assert (again.processed, again.skipped) == (0, 1)
    assert any("window D" in f.reason and "outside the record" in f.reason for f in again.failed)


def test_kill_leaves_only_complete_partitions_and_resume_completes(recordings, tmp_path, monkeypatch):
    rec_dir, _ = recordings
    out = tmp_path / "out"
    real = pq.write_table
    calls = {"n": 0}

    def dying_write(table, where, *a, **kw):
        calls["n"] += 1
        if calls["n"] == 2:  # the second partition: half a file, then the process is "killed"
            Path(where).write_bytes(b"PAR1" + b"\0" * 100)
            raise KeyboardInterrupt
        return real(table, where, *a, **kw)

    monkeypatch.setattr(pq, "write_table", dying_write)
    with pytest.raises(KeyboardInterrupt):
        _batch(rec_dir, out)
    monkeypatch.setattr(pq, "write_table", real)
    files = [p for p in out.rglob("*") if p.is_file()]
    parts = [p for p in files if p.name == B.PARTITION_FILE]
    assert len(parts) == 1 and pq.read_table(parts[0]).num_rows == 3  # complete: B (1) + D (2)
    assert not [p for p in files if p.suffix == ".part"]  # the temporary is gone
    # a hard kill (SIGKILL) can leave a temporary behind: the next run removes it
    (out / "site=4" / "run=120").mkdir(parents=True, exist_ok=True)
    stray = out / "site=4" / "run=120" / ".part.parquet.x1y2.part"
    stray.write_bytes(b"PAR1")
    res = _batch(rec_dir, out)
    assert (res.processed, res.skipped, res.failed) == (1, 1, [])
    assert not stray.exists()
    assert B.read_results(out).height == 6


def test_results_feed_site_statistics(first):
    from trackaccel.stats import site_statistics

    _, out = first
    table = B.read_results(out)
    st = site_statistics(out)  # the partitioned folder, as `trackaccel stats results/` reads it
    assert set(zip(st["site"], st["vehicle_class"], strict=True)) == {(2, "GM"), (4, "GM")}
    for r in st.iter_rows(named=True):
        g = table.filter((pl.col("site") == r["site"]) & (pl.col("vehicle_class") == r["vehicle_class"]))
        # unit "run": one observation per run, the largest peak of the class in the run
        assert r["n"] == g["run"].n_unique() == 1
        assert r["mean_mm"] == pytest.approx(g["peak_displacement_mm"].max(), rel=1e-12)


def test_plots_per_window(recordings, tmp_path):
    rec_dir, _ = recordings
    res = _batch(rec_dir, tmp_path / "out", plots=tmp_path / "figs", windows=("D",))
    pngs = sorted(p.relative_to(tmp_path / "figs").as_posix() for p in (tmp_path / "figs").rglob("*.png"))
    assert pngs == ["site=2/R96D.png", "site=4/R120D.png"]
    assert all((tmp_path / "figs" / p).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)
    assert res.processed == 2
    again = _batch(rec_dir, tmp_path / "out", plots=tmp_path / "figs", windows=("D",))
    assert again.processed == 0


def test_unknown_method_and_missing_folder_are_one_line_errors(recordings, tmp_path):
    from trackaccel.errors import InputError, ParameterError

    rec_dir, _ = recordings
    with pytest.raises(ParameterError, match="unknown preset 'nope'"):
        _batch(rec_dir, tmp_path / "o", preset="nope")
    with pytest.raises(InputError, match="recordings folder not found"):
        _batch(tmp_path / "missing", tmp_path / "o")


@pytest.mark.slow  # end to end (fast set: make test under 90 s; CI runs it)
def test_cli_json(recordings, tmp_path):
    from trackaccel.cli import main
    from trackaccel.estimate.methods import resolve_params

    rec_dir, _ = recordings
    runner = CliRunner()
    r = runner.invoke(main, ["batch", "--help"])
    assert r.exit_code == 0 and "Examples" in r.output and "--executor" in r.output
    out = tmp_path / "out"
    args = ["batch", str(rec_dir), "--out", str(out), "--executor", "serial", "--windows", "B", "--json"]
    r = runner.invoke(main, args)
    assert r.exit_code == 0, r.output
    j = json.loads(r.stdout)
    for key in ("processed", "skipped", "failed", "results", "wall_time_s"):
        assert key in j
    assert (j["processed"], j["skipped"], j["failed"]) == (2, 0, [])
    assert j["results"] == str(out) and j["rows"] == 2
    assert j["method"] == resolve_params()[0]  # the registry's default, not a hard-coded one
    # a corrupt file: reported in the JSON, the rest done, exit status 1
    rec = tmp_path / "rec"
    shutil.copytree(rec_dir, rec)
    (rec / "R120.parquet").write_text("garbage")
    r = runner.invoke(main, ["batch", str(rec), "--out", str(tmp_path / "o2"), "--executor", "serial",
                             "--windows", "B", "--preset", "thesis", "--json"])
    assert r.exit_code == 1
    j = json.loads(r.stdout)
    assert j["processed"] == 1 and [Path(f["file"]).name for f in j["failed"]] == ["R120.parquet"]
    # the whole batch cannot start: one line, exit 2
    r = runner.invoke(main, ["batch", str(tmp_path / "nothing"), "--out", str(tmp_path / "o3")])
    assert r.exit_code == 2 and "recordings folder not found" in r.stderr


def test_bogie_times_agree_with_the_synthetic_placement():
    """The expected bogie passing times (model-fit guesses, pair split) against synth's own plan,
    an independent placement of every bogie of the run from the same listing windows."""
    from trackaccel.synth.recording import plan_run

    cat = load_catalog()
    for run in (96, 115):
        plan = plan_run(cat, run)
        placed = {(b.owner, b.which): b.t_centre_s for b in plan.bogies}
        owners = B._consist_info(cat, cat.test_for_run(run))
        for w in cat.run_windows(run):
            if w.kind not in ("lead", "trail", "pair"):
                continue
            which = ["trail", "lead"] if w.kind == "pair" else [w.kind]
            got = B.bogie_times(w, owners, plan.speed_kmh)
            for part, role, t in zip(w.parts, which, got, strict=True):
                if part.articulated is not None:  # AQYY 18's articulated bogies are placed by their own windows
                    continue
                # 1 sample at 32 kHz: both compute centre -/+ half the bogie centres over the speed
                assert w.start_s + t == pytest.approx(placed[(part.label, role)], abs=1 / FS), (run, w.letter, part)


def test_results_folder_mirrors_the_recordings(recordings, tmp_path):
    rec_dir, _ = recordings
    rec = tmp_path / "rec"
    shutil.copytree(rec_dir, rec)
    out = tmp_path / "out"
    assert _batch(rec, out).processed == 2
    (rec / "R120.parquet").unlink()
    res = _batch(rec, out)
    assert (res.processed, res.skipped, res.failed) == (0, 1, [])
    assert [p.relative_to(out).as_posix() for p in out.rglob("*.parquet")] == ["site=2/run=96/part.parquet"]
    assert set(pl.read_csv(out / B.CSV_NAME)["run"]) == {96}
    assert set(json.loads((out / B.MANIFEST).read_text())["partitions"]) == {"site=2/run=96"}


def test_partition_records_inputs_parameters_and_steps(first, recordings):
    _, out = first
    rec_dir, _ = recordings
    md = B.partition_metadata(out / "site=2" / "run=96" / B.PARTITION_FILE)
    assert md["sha256"] == file_sha256(rec_dir / "R96.parquet")
    assert md["truth_sha256"] == file_sha256(rec_dir / "R96.truth.parquet")
    assert md["calibration"]["sha256"] == file_sha256(rec_dir / "R85_tone.parquet")
    assert md["method"] == "fft" and md["params"]["highpass_hz"] == 15.0
    names = [s["name"] for s in md["steps"]]
    assert names[-2:] == ["scale", "displacement_fft"]
    assert md["steps"][-1]["params"]["preset"] == "thesis"
    assert md["steps"][-2]["params"]["factor"] == pytest.approx(md["calibration"]["factor"])


def test_clipped_windows_are_flagged(recordings, tmp_path, caplog):
    from trackaccel.io import read, write_parquet

    rec_dir, _ = recordings
    rec = tmp_path / "rec"
    shutil.copytree(rec_dir, rec)
    r = read(rec / "R96.parquet")
    lim = 0.5 * float(np.abs(r.samples).max())
    x = np.clip(r.samples, -lim, lim)  # a digitiser saturating at half the record's peak
    write_parquet(dataclasses.replace(r, samples=x), rec / "R96.parquet")
    with caplog.at_level("WARNING", logger="trackaccel"):
        _batch(rec, tmp_path / "out")
    df = B.read_results(tmp_path / "out")
    flat = B.clipped_mask(x)
    for row in df.filter(pl.col("run") == 96).iter_rows(named=True):
        assert row["clipped_samples"] == int(flat[row["start_sample"]:row["end_sample"]].sum())
    assert df.filter(pl.col("run") == 96)["clipped_samples"].max() > 0
    assert (df.filter(pl.col("run") == 120)["clipped_samples"] == 0).all()  # the clean record
    assert any("clipped" in m and "R96.parquet" in m for m in caplog.messages)


def test_clipped_mask_counts_only_runs_at_the_extremes():
    x = np.sin(np.linspace(0, 20 * np.pi, 20000))
    q = np.round(x * 2047)
    assert not B.clipped_mask(q).any()  # a clean slow 12-bit sine holds its peak code, unclipped
    qc = np.round(np.clip(x, -0.9, 0.9) * 2047)  # the same sine saturating at 90 %
    m = B.clipped_mask(qc)
    assert m.sum() == int(((qc == qc.max()) | (qc == qc.min())).sum())
    assert m.sum() > 0.25 * x.size  # arccos(0.9)/pi = 14 % of the time at each limit
    z = x.copy()
    z[100:105] = z.max()  # five equal samples at the top: too short to be clipping
    assert not B.clipped_mask(z).any()


def test_process_pool_gives_the_serial_numbers(first, recordings, tmp_path):
    rec_dir, _ = recordings
    _, out_serial = first
    res = _batch(rec_dir, tmp_path / "out", executor="local")
    assert res.executor == "local" and res.processed == 2
    a = B.read_results(out_serial).drop("input_file", "truth_file", "calibration_source")
    b = B.read_results(tmp_path / "out").drop("input_file", "truth_file", "calibration_source")
    assert a.equals(b)  # same pure function, same numbers, bit for bit


def test_interval_from_the_accuracy_study_quantiles(recordings, tmp_path, monkeypatch):
    # the study's statistics as the estimation layer reads them (trackaccel.estimate.interval)
    from trackaccel.estimate import interval

    rec_dir, _ = recordings
    out = tmp_path / "out"
    monkeypatch.delitem(interval.ERROR_STATS, "thesis", raising=False)  # as if never studied
    a = _batch(rec_dir, out)
    df = B.read_results(out)
    assert df["peak_low_mm"].is_null().all() and df["peak_high_mm"].is_null().all()  # no study: no interval
    q = (-0.85, -0.55)  # est = true (1 + e): the thesis preset keeps 15-45 % of the peak
    monkeypatch.setitem(interval.ERROR_STATS, "thesis", {"q025": q[0], "q975": q[1], "bias": -0.7, "spread": 0.1,
                                                         "n": 10, "noise": ["realistic"]})
    b = _batch(rec_dir, out)
    assert (a.processed, b.processed) == (2, 2)  # new quantiles are a new result
    df = B.read_results(out)
    pk = df["peak_displacement_mm"].to_numpy()
    assert np.allclose(df["peak_low_mm"], pk / (1 + q[1]), rtol=1e-12)
    assert np.allclose(df["peak_high_mm"], pk / (1 + q[0]), rtol=1e-12)
    assert (df["peak_low_mm"] < df["peak_high_mm"]).all()


# ----------------------------------------------------------------------------------------------
# reuse is verified by the content of what was written (issue 11 items 2-3, issue 9 part 5)
# ----------------------------------------------------------------------------------------------
def _times_ten(part: Path) -> None:
    """Multiply the partition's peaks by 10, keeping its footer metadata (and so its key)."""
    t = pq.read_table(part)
    col = t.schema.get_field_index("peak_displacement_mm")
    t = t.set_column(col, "peak_displacement_mm", pa.compute.multiply(t["peak_displacement_mm"], 10.0))
    pq.write_table(t.replace_schema_metadata(pq.read_schema(part).metadata), part, compression="zstd")
    assert B.partition_key(part) is not None  # the key inside the file is intact


def _corrupt_pages(part: Path) -> None:
    """Overwrite the middle of the data pages, leaving the header and the footer intact."""
    data = bytearray(part.read_bytes())
    footer = int.from_bytes(data[-8:-4], "little") + 8
    lo, hi = 4, len(data) - footer
    data[lo + (hi - lo) // 4: lo + 3 * (hi - lo) // 4] = b"\xa5" * ((hi - lo) // 2)
    part.write_bytes(bytes(data))
    assert B.partition_key(part) is not None  # the footer still reads
    with pytest.raises(Exception):  # noqa: B017 - any reader error: the pages are garbage
        pq.read_table(part)


def test_tampered_or_corrupt_partition_is_rebuilt_not_reused(recordings, tmp_path, caplog):
    rec_dir, _ = recordings
    out = tmp_path / "out"
    _batch(rec_dir, out)
    p96, p120 = out / "site=2" / "run=96" / B.PARTITION_FILE, out / "site=4" / "run=120" / B.PARTITION_FILE
    good96, good120 = p96.read_bytes(), p120.read_bytes()
    ref = B.read_results(out)["peak_displacement_mm"].to_list()
    _times_ten(p96)
    _corrupt_pages(p120)
    with caplog.at_level("WARNING", logger="trackaccel"):
        res = _batch(rec_dir, out)  # no traceback: both are rebuilt
    assert (res.processed, res.skipped, res.failed) == (2, 0, [])
    reasons = {r["run"]: r["reason"] for r in res.reprocessed}
    assert set(reasons) == {96, 120} and all("changed since it was written" in r for r in reasons.values())
    assert "reprocessing run 96" in caplog.text and "reprocessing run 120" in caplog.text
    # the rebuilt files are the originals, byte for byte, and so is the table
    assert p96.read_bytes() == good96 and p120.read_bytes() == good120
    assert B.read_results(out)["peak_displacement_mm"].to_list() == ref
    assert pl.read_csv(out / B.CSV_NAME)["peak_displacement_mm"].to_list() == pytest.approx(ref, rel=1e-12)
    manifest = json.loads((out / B.MANIFEST).read_text())
    assert manifest["partitions"]["site=2/run=96"]["sha256"] == file_sha256(p96)
    # a deleted receipt is not trusted either: the run is redone once, then reused
    (p96.parent / B.RECEIPT).unlink()
    assert _batch(rec_dir, out).processed == 1 and _batch(rec_dir, out).processed == 0


def test_code_key_and_force_reach_the_runs(recordings, tmp_path):
    rec_dir, _ = recordings
    out = tmp_path / "out"
    assert _batch(rec_dir, out, code_key="a").processed == 2
    assert _batch(rec_dir, out, code_key="a").processed == 0
    b = _batch(rec_dir, out, code_key="b")  # changed code recomputes, as in the stage cache
    assert b.processed == 2 and {r["reason"] for r in b.reprocessed} == {"inputs, parameters or code changed"}
    f = _batch(rec_dir, out, code_key="b", force=True)
    assert f.processed == 2 and {r["reason"] for r in f.reprocessed} == {"forced (--force)"}


def test_bad_executor_spec_writes_nothing(recordings, tmp_path):
    from trackaccel.errors import ParameterError

    rec_dir, _ = recordings
    out = tmp_path / "out"
    with pytest.raises(ParameterError, match="unknown executor 'foo'"):
        _batch(rec_dir, out, executor="foo")
    assert not out.exists()
    r = CliRunner().invoke(__import__("trackaccel.cli", fromlist=["main"]).main,
                           ["batch", str(rec_dir), "--out", str(out), "--executor", "foo"])
    assert r.exit_code == 2 and "unknown executor 'foo'" in r.stderr and not out.exists()


# ----------------------------------------------------------------------------------------------
# the same through a pipeline: tamper with a partition and a stage output, rerun, both rebuilt
# ----------------------------------------------------------------------------------------------
@pytest.fixture
def project(recordings, small_pipeline):
    """A small project builder: the synthetic recordings, the catalog, a pipeline file of the
    batch (windows B and D), damping and statistics stages (conftest's shared small pipeline)."""
    def make(where: Path) -> Path:
        small_pipeline.copy(where, recordings=recordings[0], catalog=True)
        return small_pipeline.write(where / "pipelines" / "small.toml", root="..", output="reports",
                                    recordings="raw/recordings")
    return make


@pytest.mark.slow  # end to end (fast set: make test under 90 s; CI runs it)
def test_pipeline_detects_and_rebuilds_a_tampered_partition_and_stage_output(project, tmp_path):
    from trackaccel.pipeline import run_pipeline

    p = project(tmp_path)
    out = tmp_path / "reports"
    r1 = run_pipeline(p, executor="serial")
    assert r1.ok and r1.stage("batch").values["processed"] == 2
    part = out / "batch" / "site=2" / "run=96" / B.PARTITION_FILE
    table = out / "damping.csv"
    good_part, good_table = part.read_bytes(), table.read_bytes()
    good_csv = (out / "batch" / B.CSV_NAME).read_bytes()
    _times_ten(part)
    df = pl.read_csv(table)
    col = next(c for c, t in df.schema.items() if t == pl.Float64)
    df.with_columns(pl.col(col) * 10).write_csv(table)  # a column of the stage's table x10
    r2 = run_pipeline(p, executor="serial")
    st = {s.id: s for s in r2.stages}
    assert st["batch"].status == "ran" and "batch/site=2/run=96/part.parquet was changed" in st["batch"].reason
    assert st["damping"].status == "ran" and "damping.csv was changed" in st["damping"].reason
    assert st["batch"].values["processed"] == 1 and st["batch"].values["up_to_date"] == 1
    assert [r["run"] for r in st["batch"].values["reprocessed"]] == [96]
    assert part.read_bytes() == good_part and table.read_bytes() == good_table
    assert (out / "batch" / B.CSV_NAME).read_bytes() == good_csv  # x10 never reached the table
    # --force reaches the batch's own reuse: every run recomputed
    r3 = run_pipeline(p, executor="serial", force=True)
    assert r3.stage("batch").values["processed"] == 2
    assert run_pipeline(p, executor="serial").status("batch") == "cached"


@pytest.mark.slow  # end to end (fast set: make test under 90 s; CI runs it)
def test_two_copies_of_a_project_give_byte_identical_outputs(project, tmp_path):
    """Paths are recorded relative to the project: nothing of the checkout's location leaks."""
    from trackaccel.pipeline import run_pipeline

    runs = {}
    for name in ("a", "b-elsewhere"):
        where = tmp_path / name / "clone"
        where.mkdir(parents=True)
        p = project(where)
        r = run_pipeline(p, executor="serial")
        assert r.ok
        runs[name] = (where, r)
    (a, ra), (b, rb) = runs["a"], runs["b-elsewhere"]
    assert ra.outputs == rb.outputs and len(ra.outputs) > 10
    for rel in ra.outputs:
        assert (a / rel).read_bytes() == (b / rel).read_bytes(), rel
    # no output, manifest or run record names the checkout's absolute path
    for f in (a / "reports").rglob("*"):
        if f.is_file():
            assert str(a).encode() not in f.read_bytes(), f


@pytest.mark.slow
def test_pipeline_killed_mid_batch_resumes_to_byte_identical_outputs(project, tmp_path):
    """SIGKILL a pipeline run after its first partition is written (no clean-up runs), rerun:
    the finished run is reused, the rest completed, and every output equals an unkilled run's."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from trackaccel.pipeline import run_pipeline

    ref_dir, dead_dir = tmp_path / "ref", tmp_path / "killed"
    ref_dir.mkdir()
    dead_dir.mkdir()
    ref = run_pipeline(project(ref_dir), executor="serial")
    assert ref.ok
    p = project(dead_dir)
    src = str(Path(trackaccel.__file__).resolve().parents[1])  # the src folder of this checkout
    code = f"from trackaccel.pipeline import run_pipeline; run_pipeline({str(p)!r}, executor='serial')"
    proc = subprocess.Popen([sys.executable, "-c", code], env={**os.environ, "PYTHONPATH": src})
    first = dead_dir / "reports" / "batch" / "site=2" / "run=96" / B.RECEIPT
    deadline = time.monotonic() + 120
    while not first.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    assert proc.wait() == -signal.SIGKILL  # killed, not finished
    assert not (dead_dir / "reports" / "pipeline.json").exists()
    again = run_pipeline(p, executor="serial")
    assert again.ok and again.status("batch") == "ran"
    assert again.stage("batch").values["up_to_date"] >= 1  # the partition written before the kill
    assert again.outputs == ref.outputs
    for rel in ref.outputs:
        assert (dead_dir / rel).read_bytes() == (ref_dir / rel).read_bytes(), rel
    assert not list((dead_dir / "reports").rglob("*.part"))


def test_relative_recorded_paths_are_found_from_anywhere(recordings, tmp_path, monkeypatch):
    """With base given, the table names files relative to the project, and recorded_path (what
    the report uses to draw traces) finds them whatever the working folder."""

    rec_dir, _ = recordings
    project = tmp_path / "project"
    shutil.copytree(rec_dir, project / "raw" / "recordings")
    out = project / "reports" / "batch"
    B.run_batch(project / "raw" / "recordings", out=out, base=project, preset="thesis", executor="serial",
                windows=LETTERS)
    df = B.read_results(out)
    assert set(df["input_file"]) == {"raw/recordings/R96.parquet", "raw/recordings/R120.parquet"}
    assert set(df["calibration_source"]) == {"raw/recordings/R85_tone.parquet", "raw/recordings/R112_tone.parquet"}
    assert json.loads((out / B.MANIFEST).read_text())["base"] == "../.."
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    for col in ("input_file", "calibration_source", "truth_file"):
        for v in df[col]:
            assert B.recorded_path(out, v).is_file(), (col, v)
