"""Benchmark: the whole batch over the committed recordings, cold (every run computed) and warm
(a rerun: nothing recomputed), with wall times and the cold wall time per run record. Targets:
issue 4's "batch + fits under a minute"; issue 12's "the default batch under 1 s per run record".

Run:  .venv/bin/python benchmarks/bench_batch.py [RECORDINGS_DIR] [--executor local] [--json]
      .venv/bin/python benchmarks/bench_batch.py --generate 97,115,120   # no committed set yet

``RECORDINGS_DIR`` defaults to ``raw/recordings``. With ``--generate RUNS`` (or when the folder
holds no recordings) the runs are first synthesised into a temporary folder with
:func:`trackaccel.synth.recording.write_run` (CTRAN text, as committed) and their days' tones;
the synthesis is not timed. Results go to a temporary folder, so the repository is not touched.

Both wall and CPU time (this process and its workers) are printed: on the shared 2-core machine
CPU time is the robust measure. The in-process baseline, timed after the batch (so the batch
stays cold): one template model run of the fit's evaluation mode (Newmark at the preset's
``template_dt``), median of 5; the batch's CPU per run record is printed as a ratio to it
(``cpu_per_run_record_in_model_runs``), which load on the machine leaves nearly unchanged. (Since
2026-12-24 evening a template run computes only the instrumented node's history,
``model.simulate.seat_history``: the baseline is ~15 % cheaper than before for the same kernel,
so ratios from before and after that change are not comparable.)

A speed target, not a test: it prints the numbers and never fails the test suite.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path


def _cpu_split() -> tuple[float, float]:
    """CPU time [s] of this process and of its joined worker processes."""
    s = resource.getrusage(resource.RUSAGE_SELF)
    c = resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime, c.ru_utime + c.ru_stime


def _cpu() -> float:
    """CPU time of this process and its joined worker processes [s]."""
    return sum(_cpu_split())


def _generate(runs: list[int], folder: Path) -> None:
    from trackaccel.catalog import load_catalog
    from trackaccel.synth.recording import write_run, write_tone

    cat = load_catalog()
    for test in sorted({cat.test_for_run(r) for r in runs}):
        write_tone(cat, test, folder)
    for r in runs:
        write_run(cat, r, folder)


def _model_run_cpu(repeats: int = 5) -> float:
    """CPU time [s] of one template model run as the model fit makes it (median of ``repeats``,
    each at another stiffness so the in-process memo does not answer)."""
    from trackaccel.estimate.methods import MODEL_FIT_PRESET
    from trackaccel.estimate.templates import BogieSpec, bogie_response

    times = []
    for i in range(repeats + 1):
        c = time.process_time()
        bogie_response(BogieSpec("gm", 19.3), 100.0, 1, 31.7e6 + 1e4 * i, source="model",
                       dt=MODEL_FIT_PRESET["template_dt"])
        times.append(time.process_time() - c)
    return sorted(times[1:])[repeats // 2]  # the first call may load the compiled kernel


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("recordings", nargs="?", default="raw/recordings")
    ap.add_argument("--executor", default="local")
    ap.add_argument("--preset", default=None, help="default: the registry's default preset")
    ap.add_argument("--generate", default=None, metavar="RUNS", help="synthesise these runs first (comma list)")
    ap.add_argument("--keep", action="store_true", help="keep the temporary results folder")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    from trackaccel.batch import run_batch

    tmp = Path(tempfile.mkdtemp(prefix="bench_batch_"))
    rec = Path(args.recordings)
    has_any = rec.is_dir() and any(p.suffix in (".txt", ".parquet", ".mat", ".csv") for p in rec.iterdir())
    if args.generate or not has_any:
        runs = [int(x) for x in (args.generate or "97,115,120").split(",")]
        rec = tmp / "recordings"
        rec.mkdir()
        t = time.perf_counter()
        _generate(runs, rec)
        print(f"synthesised runs {runs} into {rec} in {time.perf_counter() - t:.1f} s (not timed)", file=sys.stderr)
    out = tmp / "results"
    p0, w0 = _cpu_split()
    cold = run_batch(rec, out=out, preset=args.preset, executor=args.executor)
    p1, w1 = _cpu_split()
    cold_cpu = (p1 - p0) + (w1 - w0)
    warm = run_batch(rec, out=out, preset=args.preset, executor=args.executor)
    table_rows = cold.rows
    windows = None
    try:
        from trackaccel.batch import read_results

        df = read_results(out)
        windows = df.select("run", "window").unique().height
        mare = df["rel_error"].abs().mean() if "rel_error" in df.columns and df["rel_error"].null_count() < df.height else None
    except Exception:  # noqa: BLE001 - a benchmark reports what it can
        mare = None
    res = {
        "benchmark": "batch over the recordings", "recordings": str(rec), "executor": args.executor,
        "cpus": os.cpu_count(), "method": cold.method, "preset": cold.preset,
        "runs": cold.runs, "windows": windows, "rows": table_rows, "failed": cold.failed,
        "cold_wall_time_s": round(cold.wall_time_s, 2), "cold_processed": cold.processed,
        "warm_wall_time_s": round(warm.wall_time_s, 2), "warm_processed": warm.processed,
        "mean_abs_rel_error_vs_truth": None if mare is None else round(float(mare), 4),
        "target": "batch + fits for all four sites under 60 s (fits: benchmarks/bench_fit.py)",
    }
    n_runs = len(cold.runs) or cold.processed
    res["cold_wall_time_per_run_s"] = round(cold.wall_time_s / n_runs, 3) if n_runs else None
    res["cold_cpu_time_s"] = round(cold_cpu, 2)
    res["cold_cpu_time_per_run_s"] = round(cold_cpu / n_runs, 3) if n_runs else None
    # the parent's share is serial (tones, catalog, manifest); the workers' runs in parallel
    res["cold_cpu_parent_s"] = round(p1 - p0, 2)
    res["cold_cpu_workers_s"] = round(w1 - w0, 2)
    res["target_under_1s_per_run_record"] = bool(n_runs) and cold.wall_time_s / n_runs < 1.0
    base = _model_run_cpu()
    res["baseline_model_run_cpu_s"] = round(base, 4)
    res["cpu_per_run_record_in_model_runs"] = round(cold_cpu / n_runs / base, 1) if n_runs and base > 0 else None
    res["load_average_1min"] = os.getloadavg()[0]
    if args.keep:
        res["results"] = str(out)
    else:
        shutil.rmtree(tmp, ignore_errors=True)
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        for k, v in res.items():
            print(f"{k:30s} {v}")


if __name__ == "__main__":
    main()
