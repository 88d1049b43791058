"""``trackaccel batch``: every run of a recordings folder into one results table (thin wrapper
over :func:`trackaccel.batch.run_batch`)."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from trackaccel.batch import process_and_receipt, run_batch
from trackaccel.cli._common import emit, json_option
from trackaccel.pipeline.code import code_files, fingerprint


def _text(res) -> str:
    lines = [
        f"method     {res.method} (preset {res.preset or '-'})",
        f"processed  {res.processed} run(s); skipped {res.skipped} up to date; failed {len(res.failed)}",
        f"rows       {res.rows} (one per vehicle of each bogie window)",
        f"results    {res.results}  (site=N/run=M/part.parquet)",
    ]
    if res.csv:
        lines.append(f"csv        {res.csv}")
    lines.append(f"manifest   {res.manifest}")
    for r in res.reprocessed:
        if "changed since" in r["reason"] or "missing" in r["reason"]:
            lines.append(f"REBUILT    run {r['run']}: {r['reason']}")
    lines.append(f"wall time  {res.wall_time_s:.2f} s  (executor {res.executor})")
    for f in res.failed:
        lines.append(f"FAILED     {f.reason}")
    return "\n".join(lines)


@click.command("batch")
@click.argument("recordings_dir", required=False, default="raw/recordings",
                type=click.Path(path_type=Path))
@click.option("--catalog", "catalog_dir", default=None, type=click.Path(path_type=Path),
              help="Catalog folder (default raw/catalog, or $TRACKACCEL_CATALOG).")
@click.option("--out", "out_dir", default="results", show_default=True, type=click.Path(path_type=Path),
              help="Results folder: site=N/run=M/part.parquet, _results.csv, _manifest.json.")
@click.option("--method", default=None, metavar="NAME",
              help="Integration method of the registry (fft, time, quiet, model-fit, ...). Default: model-fit, "
                   "fitted once per run record.")
@click.option("--preset", default=None, metavar="NAME",
              help="Named parameter set (model-fit [default], thesis, fft-5hz, fft-low, quiet, ...). Not with --method.")
@click.option("--executor", default="local", show_default=True, metavar="SPEC",
              help="local (process pool), serial, dask-local or dask://HOST:PORT.")
@click.option("--force", is_flag=True, help="Recompute every run, even those up to date.")
@click.option("--plots", "plots_dir", default=None, type=click.Path(path_type=Path), metavar="DIR",
              help="Write one displacement figure per window (DIR/site=N/R<run><letter>.png).")
@click.option("--windows", default=None, metavar="LETTERS",
              help="Only these window letters of each run, comma-separated (e.g. B,D).")
@json_option
def batch(recordings_dir, catalog_dir, out_dir, method, preset, executor, force, plots_dir, windows, as_json):
    """Calibrate each test day from its tone, cut each run into its bogie windows from the
    catalog, integrate every window and write one results table (thesis 4.7-4.10).

    The default method is the model fit (docs/accuracy.md: MARE 7 % at realistic noise on the
    study's windows, against -83 % bias for the thesis's 15 Hz route): the bundled model's
    sleeper response is fitted ONCE to each whole run record, every bogie of the day's consist
    placed in time from the catalog, at the run's speed and site, so one ballast stiffness
    serves the whole train; each window's peaks are read off the fitted displacement. Every
    other method or preset (--preset thesis: the thesis's exact steps) runs window by window.
    Each peak comes with its 95 % interval (peak_low_mm, peak_high_mm) from the method's
    measured error quantiles.

    RECORDINGS_DIR (default raw/recordings) holds R<run>.<ext> recordings (CTRAN text, Parquet,
    MAT, CSV), one R<calibration run>_tone.<ext> tone per test day and, for synthetic runs,
    R<run>.truth.parquet (then the table has the true peak and the error).

    The table is Parquet partitioned by site and run (OUT/site=N/run=M/part.parquet, one row per
    vehicle of each window) with a flat copy OUT/_results.csv; `trackaccel stats OUT` reads it.
    A rerun recomputes only runs whose recording, tone, method/parameters, catalog rows or code
    changed, or whose partition no longer holds what was written (its SHA-256 is kept in a
    receipt beside it: an edited or corrupted partition is rebuilt, and the summary says so); a
    killed batch leaves only complete partitions and the next run completes the rest. A bad
    file (missing tone, corrupt recording) is reported and skipped, a window outside its record
    costs only that window; the exit status is 1 if anything failed, after the rest is done.

    --json prints {processed, skipped, failed: [{file, error}], results, csv, manifest, rows,
    wall_time_s, method, preset, params, executor, runs, reprocessed: [{run, reason}]}.

    \b
    Examples:
      trackaccel batch                                   # raw/recordings -> results/
      trackaccel batch raw/recordings --out results --json
      trackaccel batch --preset thesis --out results-thesis --plots figs/
      trackaccel batch --executor dask-local --force
      trackaccel stats results/                          # site statistics of the table
    """
    letters = None
    if windows:
        letters = [w.strip() for w in windows.split(",") if w.strip()]
    # runs are reused when their inputs, parameters and the code computing them are unchanged
    # and their files still hold what was written; paths are recorded relative to here
    res = run_batch(recordings_dir, catalog=catalog_dir, out=out_dir, method=method, preset=preset,
                    executor=executor, force=force, plots=plots_dir, windows=letters,
                    code_key=fingerprint(code_files(process_and_receipt)), base=Path.cwd())
    emit(res.to_dict(), as_json, lambda: _text(res))
    if res.failed:
        if not as_json:
            click.echo(f"trackaccel: {len(res.failed)} file(s) failed (listed above)", err=True)
        sys.exit(1)
