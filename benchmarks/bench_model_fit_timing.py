"""Benchmark: the model fit's inverse crime, and how it depends on where a bogie falls on the fit's grid.

Run:  .venv/bin/python benchmarks/bench_model_fit_timing.py [--levels digital-24bit] [--seeds 1,2]
      [--shifts 0,4,8,12,16,20,24,28] [--json]

Records: the matrix study's ``in-model`` single-pass records (:func:`trackaccel.synth.cases.make_pass_case`:
the fit's own model as the truth, one vehicle of two bogies, the six site/vehicle/speed
combinations of :data:`trackaccel.accuracy.FULL_COMBOS`), fitted as a user gets it:
:func:`trackaccel.estimate.process_record` with the case's context (vehicle, labelled speed, site,
the sensor's roll-off; no passing times). Each record is also fitted after ``shift`` zeros are
put in front of it (full-rate samples): the truth is the same, only where its bogies fall on the
fit's decimated grid (33 samples at 32 kHz) changes. Truth made by the fit's own model should be
fitted almost exactly: what is left is the templates' coarser time step (0.2 ms against the
model's own), the chain's band limits, and the grid, which this benchmark isolates.

Prints per level: MARE, bias, min and max of the peak error over all records and shifts, the
largest spread (max - min) of one record's error over the shifts, the timing error of the fitted
bogie centres, and the wall time of one fit. A benchmark, not a test: it prints and never fails.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from trackaccel.accuracy import FULL_COMBOS, case_context
from trackaccel.estimate import process_record
from trackaccel.record import Record
from trackaccel.synth.cases import FS, make_pass_case


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--levels", default="digital-24bit")
    ap.add_argument("--seeds", default="1,2")
    ap.add_argument("--shifts", default="0,4,8,12,16,20,24,28")
    ap.add_argument("--json", action="store_true", help="one JSON line instead of the table")
    args = ap.parse_args()
    seeds = [int(x) for x in args.seeds.split(",")]
    shifts = [int(x) for x in args.shifts.split(",")]
    out: dict = {"benchmark": "model-fit-timing", "seeds": seeds, "shifts": shifts, "levels": {}}
    for level in args.levels.split(","):
        errs, spreads, dts, walls = [], [], [], []
        for site, veh, v in FULL_COMBOS:
            for seed in seeds:
                c = make_pass_case(site, veh, v, seed, noise=level, case_set="in-model")
                mine = []
                for sh in shifts:
                    rec = Record(samples=np.r_[np.zeros(sh), c.acc], fs=FS, units="m/s^2")
                    t0 = time.perf_counter()
                    r = process_record(rec, context=case_context(c))
                    walls.append(time.perf_counter() - t0)
                    mine.append(r.peak_down_mm / c.true_peak_mm - 1)
                    t_fit = np.asarray((r.fit or {})["t_fit_s"]) - sh / FS
                    dts += list(1e3 * (t_fit - np.asarray(c.bogie_times_s)))
                errs += mine
                spreads.append(max(mine) - min(mine))
        e = np.asarray(errs)
        out["levels"][level] = {
            "n_fits": int(e.size), "mare_pct": 100 * float(np.mean(np.abs(e))), "bias_pct": 100 * float(e.mean()),
            "min_pct": 100 * float(e.min()), "max_pct": 100 * float(e.max()),
            "max_spread_over_shifts_pct": 100 * float(max(spreads)),
            "timing_error_ms": [float(np.min(dts)), float(np.max(dts))],
            "median_wall_s": float(np.median(walls))}
    if args.json:
        print(json.dumps(out))
        return
    print("| level | fits | MARE % | bias % | min % | max % | spread over shifts % | timing error ms | wall s |")
    print("|---|---:|---:|---:|---:|---:|---:|---|---:|")
    for lv, s in out["levels"].items():
        print(f"| {lv} | {s['n_fits']} | {s['mare_pct']:.2f} | {s['bias_pct']:+.2f} | {s['min_pct']:+.2f} | "
              f"{s['max_pct']:+.2f} | {s['max_spread_over_shifts_pct']:.2f} | "
              f"{s['timing_error_ms'][0]:+.2f} .. {s['timing_error_ms'][1]:+.2f} | {s['median_wall_s']:.2f} |")


if __name__ == "__main__":
    main()
