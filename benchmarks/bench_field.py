"""Benchmark of issue 4's field-data chain: the whole batch over the committed recordings
(default method, cold cache) and the ballast-stiffness fits for all four sites, in one process.

Target: batch + four fits under 60 s on this machine's two cores. The warm rerun of the batch
(everything cached, nothing recomputed) is timed as the in-process baseline.

Usage::

    .venv/bin/python benchmarks/bench_field.py [--executor local] [--json]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TARGET_S = 60.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--executor", default="local")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    from trackaccel.batch import run_batch
    from trackaccel.executor import get_executor
    from trackaccel.fit import fit_site

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "results"
        t0 = time.perf_counter()
        cold = run_batch(REPO / "raw" / "recordings", out=out, executor=args.executor)
        t_batch = time.perf_counter() - t0
        t0 = time.perf_counter()
        warm = run_batch(REPO / "raw" / "recordings", out=out, executor=args.executor)
        t_warm = time.perf_counter() - t0
    fits = {}
    t0 = time.perf_counter()
    with get_executor(args.executor) as ex:
        for site in (1, 2, 3, 4):
            ts = time.perf_counter()
            r = fit_site(site, executor=ex)
            fits[site] = {"kb_mn_per_m": r.kb_n_per_m / 1e6, "wall_time_s": time.perf_counter() - ts,
                          "model_runs": r.model_runs}
    t_fit = time.perf_counter() - t0
    total = t_batch + t_fit
    res = {
        "benchmark": "batch over raw/recordings + fits of sites 1-4",
        "executor": args.executor,
        "batch_cold_s": t_batch, "batch_processed": cold.processed, "batch_failed": len(cold.failed),
        "batch_warm_s": t_warm, "batch_warm_recomputed": warm.processed,
        "cold_over_warm": t_batch / t_warm if t_warm > 0 else None,
        "fits_s": t_fit, "fits": fits,
        "total_s": total, "target_s": TARGET_S, "total_over_target": total / TARGET_S,
        "meets_target": total < TARGET_S,
    }
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        print(f"batch cold {t_batch:.1f} s ({cold.processed} runs, {len(cold.failed)} failed); "
              f"warm rerun {t_warm:.2f} s, {warm.processed} recomputed (cold/warm {res['cold_over_warm']:.0f}x)")
        for s, f in fits.items():
            print(f"fit site {s}: kb {f['kb_mn_per_m']:.1f} MN/m, {f['model_runs']} model runs, {f['wall_time_s']:.1f} s")
        print(f"total {total:.1f} s against target {TARGET_S:.0f} s: ratio {total / TARGET_S:.2f} "
              f"({'meets' if total < TARGET_S else 'MISSES'} target)")


if __name__ == "__main__":
    main()
