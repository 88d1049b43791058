"""Benchmark: the full settlement sweep of one site (Table 6.1's 18 cells, each over the defect
and over perfect rail: 36 model runs) with wall time. Target: under 30 s on 2 cores.

Run:  .venv/bin/python benchmarks/bench_settlement.py [--site 2] [--executor local] [--json]

A speed target, not a test: it prints the wall time and whether the target was met; it never
fails the test suite.
"""

from __future__ import annotations

import argparse
import json
import os
import time

TARGET_S = 30.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--site", type=int, default=2)
    ap.add_argument("--executor", default="local")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    from trackaccel.catalog import resolve_catalog_path
    from trackaccel.fit import SITE_DEFECTS
    from trackaccel.model.params import SITE_KB, ModelParams
    from trackaccel.settlement import read_traffic, settlement_study

    # the thesis's fitted stiffness for the site (4.11.6), so the benchmark times the sweep alone
    params = ModelParams().replace(track__kb=SITE_KB[args.site], defect__name=SITE_DEFECTS[args.site])
    cells = read_traffic(resolve_catalog_path() / "traffic_spectrum.csv")
    # warm-up: one run in this process compiles the numba kernels (a pool worker compiles its own)
    from trackaccel.settlement import cell_params, run_energy

    t0 = time.perf_counter()
    run_energy(cell_params(params, cells[0]))
    warm = time.perf_counter() - t0
    # baseline: the same run again, kernels warm, on one core in this process
    t0 = time.perf_counter()
    run_energy(cell_params(params, cells[0]))
    single = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = settlement_study(params, cells, site=args.site, executor=args.executor)
    wall = time.perf_counter() - t0
    out = {
        "benchmark": "settlement sweep, one site",
        "site": args.site,
        "cells": len(cells),
        "model_runs": res.model_runs,
        "executor": res.parameters["executor"],
        "cpus": os.cpu_count(),
        "warmup_single_run_s": round(warm, 3),
        "wall_time_s": round(wall, 3),
        "seconds_per_run_per_worker": round(wall * res.parameters["executor"]["workers"] / res.model_runs, 3),
        # baseline in this process: one warm single run on one core, times the number of runs
        "single_run_s": round(single, 3),
        "serial_estimate_s": round(single * res.model_runs, 3),
        "speedup_vs_serial_estimate": round(single * res.model_runs / wall, 2),
        "target_s": TARGET_S,
        "wall_over_target": round(wall / TARGET_S, 3),
        "met": wall < TARGET_S,
        "peak_energy_j_per_sleeper": max(res.energy_j_per_sleeper),
        "peak_settlement_mm": max(res.settlement_mm_per_sleeper),
    }
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for k, v in out.items():
            print(f"{k:28s} {v}")


if __name__ == "__main__":
    main()
