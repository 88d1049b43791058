"""Benchmark: the context-free route (issue 10, parts 2 and 3) on synthetic records, per noise level.

Run:  .venv/bin/python benchmarks/bench_context_free.py [--calibrate] [--seeds 1,2] [--whole-run] [--json]

For each noise level (``none``, ``digital-24bit``, ``quiet-tape``, ``fm-tape``) and each route
(the chosen one ``auto``, ``quiet-baseline`` forced, ``fft-5hz`` forced, the old ``quiet``
preset), on 1.25 s single-bogie records at 32 kHz (beam truth; sites 1-4, three vehicles,
60/80/100/130 km/h): MARE, bias, max, coverage of the 95 % interval, median interval width
(hi / lo) and wall time per record. ``--whole-run`` adds records of a four-vehicle train
(:func:`trackaccel.accuracy.make_case`, the peak over the whole record). ``--calibrate`` prints
the routes' bias and 95 % half-width on the calibration seeds 101-102 at the ``digital-24bit``
level (the numbers in :data:`trackaccel.estimate.context_free.METHOD_ERROR`).

A target, not a test: it prints numbers and never fails the suite.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from trackaccel.errors import ParameterError
from trackaccel.estimate.context_free import estimate_context_free
from trackaccel.signal.integrate import METHODS, resolve_params
from trackaccel.signal.peaks import excursions
from trackaccel.synth.chain import ChainParams, chain_preset, measure
from trackaccel.synth.response import BogieSpec, bogie_response

FS = 32000.0
VEHICLES = {"gm": ("gm", 19.3), "aqmh4228": ("aqmh4228", None), "aqmh4247": ("aqmh4247-14t", 17.43)}
LEVELS = ("none", "digital-24bit", "quiet-tape", "fm-tape")


def chain_level(name: str) -> ChainParams:
    """The named noise level; until synth's named levels land in ``chain_preset``, equivalent
    overrides of today's ``realistic`` preset (docs/accuracy.md "Context-free route")."""
    try:
        return chain_preset(name)
    except ParameterError:
        pass
    if name == "digital-24bit":  # 24-bit ADC, no tape noise/flutter; ~1e-5 V drift and hum
        return chain_preset("realistic", tape_snr_db=110.0, flutter_pp=0.0, drift_rms_v=1e-5, hum_v=1e-5,
                            adc_bits=24, tape_offset_v=-1e-3)
    if name == "quiet-tape":  # offset, drift, hum as today, white noise 20 dB lower, no flutter
        return chain_preset("realistic", tape_snr_db=65.0, flutter_pp=0.0)
    if name == "fm-tape":
        return chain_preset("realistic")
    raise ParameterError(f"unknown level {name!r}")


def single_pass(site: int, vehicle: str, speed_kmh: float, seed: int, chain: ChainParams,
                duration_s: float = 1.25, jitter_s: float = 0.05):
    """One bogie past the sleeper in a record of ``duration_s``: (acc [m/s^2], truth [m], true peak [mm]).

    The bogie centre passes at the middle +/- ``jitter_s`` (seeded); a second of rest precedes the
    record so the sensor has settled; the offset is removed as a user would (median of the first
    0.1 s) and the volts are calibrated with the chain's true factor.
    """
    preset, load = VEHICLES[vehicle]
    r = bogie_response(BogieSpec(preset, load), float(speed_kmh), int(site), None, FS, "beam")
    n = int(round(duration_s * FS))
    rng = np.random.default_rng([int(seed), 77])
    tc = duration_s / 2 + rng.uniform(-jitter_s, jitter_s)
    t = np.arange(n) / FS
    disp = -np.interp(t - tc, r.t, r.disp, left=0.0, right=0.0)
    acc = -np.interp(t - tc, r.t, r.acc, left=0.0, right=0.0)
    lead = int(FS)
    out = measure(np.r_[np.zeros(lead), acc], chain,
                  np.random.SeedSequence([int(seed), int(site), int(speed_kmh), list(VEHICLES).index(vehicle)]))
    v = out.volts[lead:]
    acc_m = (v - np.median(v[: int(0.1 * FS)])) * chain.true_factor
    return acc_m, disp, float(-disp.min() * 1e3)


def cases(seeds, speeds=(60, 80, 100, 130)):
    for seed in seeds:
        for site in (1, 2, 3, 4):
            for vehicle in VEHICLES:
                for sp in speeds:
                    yield site, vehicle, sp, seed


def old_quiet_peak(acc):
    mname, _, p = resolve_params(None, "quiet")
    d, info = METHODS[mname].func(acc, FS, **p)
    f0, f1 = info["flat"]
    return 1e3 * excursions(d, f0, f1).down_m


def evaluate(level: str, seeds, routes=("auto", "quiet-baseline", "fft-5hz", "quiet"), whole_run=False,
             speeds=(60, 80, 100, 130)):
    ch = chain_level(level)
    rows = {r: [] for r in routes}
    for site, vehicle, sp, seed in cases(seeds, speeds):
        if whole_run:
            from trackaccel.accuracy import make_case
            c = make_case(site, vehicle, sp, seed, chain=ch, n_vehicles=4)
            acc, tp = c.acc, float(-c.truth.min() * 1e3)
        else:
            acc, _, tp = single_pass(site, vehicle, sp, seed, ch)
        for r in routes:
            t0 = time.perf_counter()
            if r == "quiet":
                try:
                    p, iv, chosen = old_quiet_peak(acc), None, "quiet"
                except ParameterError:
                    continue
            else:
                try:
                    e = estimate_context_free(acc, FS, route=r, seed=seed)
                except ParameterError:
                    continue
                p, iv, chosen = e.peak_mm, e.peak_interval_mm, e.method
            dt = time.perf_counter() - t0
            rows[r].append({"err": (p - tp) / tp, "cover": None if iv is None else iv[0] <= tp <= iv[1],
                            "ratio": None if iv is None or iv[0] <= 0 else iv[1] / iv[0], "s": dt,
                            "chosen": chosen})
    out = {}
    for r, rs in rows.items():
        if not rs:
            out[r] = {"n": 0}
            continue
        e = np.array([x["err"] for x in rs])
        cov = [x["cover"] for x in rs if x["cover"] is not None]
        rat = [x["ratio"] if x["ratio"] is not None else math.inf for x in rs if x["cover"] is not None]
        out[r] = {"n": len(rs), "mare_pct": 100 * float(np.mean(np.abs(e))), "bias_pct": 100 * float(np.mean(e)),
                  "max_pct": 100 * float(np.max(np.abs(e))),
                  "coverage_pct": 100 * float(np.mean(cov)) if cov else None,
                  "median_ratio": float(np.median(rat)) if rat else None,
                  "s_per_record": float(np.mean([x["s"] for x in rs])),
                  "chosen": {k: sum(1 for x in rs if x["chosen"] == k) for k in {x["chosen"] for x in rs}}}
    return out


def calibrate(seeds=(101, 102), routes=("quiet-baseline", "fft-5hz")):
    ch = chain_level("digital-24bit")
    res = {}
    for r in routes:
        errs, worst = [], []
        for site, vehicle, sp, seed in cases(seeds):
            acc, _, tp = single_pass(site, vehicle, sp, seed, ch)
            try:
                e = estimate_context_free(acc, FS, route=r, n_surrogates=0)
            except ParameterError:
                continue
            errs.append((e.peak_mm - tp) / tp)
            worst.append(((e.peak_mm - tp) / tp, site, vehicle, sp, seed))
        errs = np.array(errs)
        b = float(np.mean(errs))
        res[r] = {"n": int(errs.size), "bias": b, "max_abs_dev": float(np.max(np.abs(errs - b))),
                  "p95_abs_dev": float(np.quantile(np.abs(errs - b), 0.95)), "sd": float(np.std(errs, ddof=1)),
                  "worst": sorted(worst, key=lambda w: -abs(w[0]))[:4]}
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calibrate", action="store_true")
    ap.add_argument("--routes", default="", help="routes (default: all; --calibrate: quiet-baseline,fft-5hz)")
    ap.add_argument("--seeds", default="1,2")
    ap.add_argument("--levels", default=",".join(LEVELS))
    ap.add_argument("--whole-run", action="store_true")
    ap.add_argument("--speeds", default="60,80,100,130")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    if a.calibrate:
        res = calibrate(routes=tuple((a.routes or "quiet-baseline,fft-5hz").split(",")))
        print(json.dumps(res, indent=2))
        return
    seeds = [int(s) for s in a.seeds.split(",")]
    allres = {}
    for lev in a.levels.split(","):
        routes = tuple(a.routes.split(",")) if a.routes else ("auto", "quiet-baseline", "fft-5hz", "quiet")
        allres[lev] = evaluate(lev, seeds, routes=routes, whole_run=a.whole_run,
                               speeds=tuple(float(v) for v in a.speeds.split(",")))
        if not a.json:
            print(f"## {lev} ({'whole run, 4 vehicles' if a.whole_run else '1.25 s single bogie'})")
            print("| route | n | MARE % | bias % | max % | coverage % | median hi/lo | s/record | chosen |", flush=True)
            print("|---|---:|---:|---:|---:|---:|---:|---:|---|")
            for r, s in allres[lev].items():
                if not s.get("n"):
                    print(f"| {r} | 0 | | | | | | | |")
                    continue
                cov = "-" if s["coverage_pct"] is None else f"{s['coverage_pct']:.0f}"
                rat = "-" if s["median_ratio"] is None else f"{s['median_ratio']:.2f}"
                print(f"| {r} | {s['n']} | {s['mare_pct']:.1f} | {s['bias_pct']:+.1f} | {s['max_pct']:.0f} | {cov} | "
                      f"{rat} | {s['s_per_record']:.2f} | {s['chosen']} |")
    if a.json:
        print(json.dumps(allres, indent=2))


if __name__ == "__main__":
    main()
