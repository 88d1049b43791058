#!/usr/bin/env python
"""The context-free routes' method error (``METHOD_ERROR`` of ``trackaccel.estimate.context_free``) on the study's tapered model truths.

    .venv/bin/python scripts/derive_method_error.py [--seeds 101,102] [--level digital-24bit] [--json]

``METHOD_ERROR[route] = (bias, half-width)``: the relative error of the route's downward peak on
records whose noise is negligible, its mean and the 95th percentile of ``|error - bias|``. The
constants in the code were measured on beam-truth single bogies (``benchmarks/bench_context_free.py
--calibrate``); this script measures them on the truths the study now scores against: the
bundled model's responses tapered to rest (:func:`trackaccel.synth.cases.make_pass_case`), one
vehicle (two bogies) per record, every case set (``in-model`` and the mismatch truths: a
context-free route uses no model, so they are just other tracks), the twelve site/vehicle/speed
combinations of :data:`trackaccel.accuracy.FULL_COMBOS` and
``scripts/derive_model_error.HELD_OUT_COMBOS``, calibration seeds 101-102 (no test or study
table uses them), the ``digital-24bit`` chain. Each route is forced (``route=...``, no
surrogates). Deterministic (seeded); prints a table (or one JSON line) and writes nothing.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from trackaccel.accuracy import FULL_COMBOS
from trackaccel.errors import ParameterError
from trackaccel.estimate.context_free import METHOD_ERROR, estimate_context_free
from trackaccel.signal.peaks import excursions
from trackaccel.synth.cases import FS, MISMATCH_SETS, make_pass_case

HELD_OUT_COMBOS = ((3, "gm", 90.0), (4, "aqmh4247", 70.0), (1, "aqmh4247", 130.0),
                   (2, "aqmh4228", 100.0), (3, "aqmh4228", 65.0), (4, "gm", 115.0))
ROUTES = ("quiet-baseline", "fft-5hz")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="101,102")
    ap.add_argument("--level", default="digital-24bit")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    seeds = [int(x) for x in args.seeds.split(",")]
    errs: dict[str, list[tuple[str, float]]] = {r: [] for r in ROUTES}
    skipped = {r: 0 for r in ROUTES}
    for site, veh, sp in (*FULL_COMBOS, *HELD_OUT_COMBOS):
        for cs in ("in-model", *MISMATCH_SETS):
            for seed in seeds:
                c = make_pass_case(site, veh, sp, seed, noise=args.level, case_set=cs)
                for r in ROUTES:
                    try:
                        est = estimate_context_free(c.acc, FS, factor=c.factor, n_surrogates=0, route=r,
                                                    sensor_highpass=(c.chain.rolloff_hz, c.chain.rolloff_order))
                    except ParameterError:  # e.g. no quiet stretch found on one side
                        skipped[r] += 1
                        continue
                    f0, f1 = est.flat
                    peak = excursions(est.displacement_m, f0, f1).down_m * 1e3
                    errs[r].append((cs, peak / c.true_peak_mm - 1))
    out: dict = {"level": args.level, "seeds": seeds, "routes": {}}
    for r in ROUTES:
        e = np.array([x for _, x in errs[r]])
        b = float(e.mean())
        dev = np.abs(e - b)
        per_set = {cs: float(np.mean([x for s, x in errs[r] if s == cs])) for cs in ("in-model", *MISMATCH_SETS)
                   if any(s == cs for s, _ in errs[r])}
        out["routes"][r] = {"n": int(e.size), "skipped": skipped[r], "bias": b, "sd": float(e.std(ddof=1)),
                            "p95_abs_dev": float(np.quantile(dev, 0.95)), "max_abs_dev": float(dev.max()),
                            "in_code": list(METHOD_ERROR.get(r, ())), "bias_per_set": per_set}
    if args.json:
        print(json.dumps(out))
        return
    print(f"level {args.level}, seeds {args.seeds}")
    print("| route | n | skipped | bias % | sd % | p95 abs(e - bias) % | max % | in the code (bias, half-width) |")
    print("|---|---:|---:|---:|---:|---:|---:|---|")
    for r, s in out["routes"].items():
        code = ", ".join(f"{100 * x:+.1f} %" for x in s["in_code"])
        print(f"| {r} | {s['n']} | {s['skipped']} | {100 * s['bias']:+.1f} | {100 * s['sd']:.1f} | "
              f"{100 * s['p95_abs_dev']:.1f} | {100 * s['max_abs_dev']:.1f} | {code} |")
    for r, s in out["routes"].items():
        print(r, "bias per set:", ", ".join(f"{k} {100 * v:+.1f} %" for k, v in s["bias_per_set"].items()))


if __name__ == "__main__":
    main()
