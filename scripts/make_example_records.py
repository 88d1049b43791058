#!/usr/bin/env python
"""Make the small SYNTHETIC example records shipped in ``raw/records/`` (deterministic, seeded).

    .venv/bin/python scripts/make_example_records.py            # writes raw/records/
    .venv/bin/python scripts/make_example_records.py --out DIR

Everything comes from the synthetic-recording generator :mod:`trackaccel.synth` (docs/synth.md),
the same one that makes ``raw/recordings/``: the sleeper's true response from the bundled model
(``source="model"``, thesis chapter 3) for every bogie of the test day's consist, placed in time
so the catalog's windows line up, through the documented 1990 measurement chain at the
``realistic`` noise level, seed 1990 (the run number is mixed in by the generator). So the
catalog's run context (bogies, speed, site; ``trackaccel process``'s default model fit) describes
these records exactly as it describes a whole synthesised run.

* ``R85_tone.txt`` - test 2's calibration tone (run 85, 0.25 s) by
  :func:`trackaccel.synth.recording.write_tone`, its true factor in the header.
* ``R97Z.txt`` - window Z of synthesised run 97 (site 2, 110 km/h; the trailing bogie of AQMH
  4228), samples ``start_sample:end_sample`` of the catalog's window (0.5625 s), CTRAN text. The
  metadata names the run, site, channel and window letter; ``R97Z.truth.parquet`` beside it holds
  the window's true displacement sample for sample (``read_truth``).
* ``R115B.mat`` - window B of synthesised run 115 (site 3, 100 km/h; GM45 lead bogie) as a MATLAB
  v5 file with the N x 2 ``accel`` matrix (time [s], volts) as the thesis's listings load it;
  ``R115B.truth.parquet`` beside it.

A window's time column keeps the run record's clock (window Z starts at 7.8125 s); its first
sample is the window's first sample, which is what the process command's run context assumes
for a record naming a window letter. Text precision as in ``raw/recordings`` (times to 5
decimals, volts to 4 significant digits). Rerunning reproduces the files exactly.

References
----------
Thesis 4.7 (windows), 4.8 (calibration tone, Table 4.2), Appendix 3 (consists).
"""

from __future__ import annotations

import argparse
from pathlib import Path

SEED = 1990
NOISE = "realistic"
SOURCE = "model"
TEST_TONE = 2  # test day of runs 85 (tone) and 97
TONE_S = 0.25

#: (run, window letter, format)
WINDOWS = ((97, "Z", "txt"), (115, "B", "mat"))


def window_record(cat, run: int, letter: str):
    """(Record [V] of the window, window truth, meta for the truth file) of one synthesised run."""
    import numpy as np

    from trackaccel.record import Record
    from trackaccel.synth.recording import Truth, _model_summary, synthesize_run

    rec, truth, plan, chain, out = synthesize_run(cat, run, seed=SEED, noise=NOISE, source=SOURCE)
    w = [w for w in plan.windows if str(w["letter"]).upper() == letter]
    if not w:
        raise SystemExit(f"run {run} has no window {letter} in the catalog")
    w = w[0]
    a, b = int(w["start_sample"]), int(w["end_sample"])
    names = {str(r["short_id"]): str(r["vehicle_id"]) for r in cat.consist_for_test(plan.test).to_dicts()}
    vehicles = ", ".join(names.get(v, v) for v in str(w["vehicles"]).split("|"))
    win = rec.slice_samples(a, b)
    meta = win.meta.replace(extra={**win.meta.extra, "letter": letter, "window_kind": str(w["kind"]),
                                   "vehicle": vehicles, "start_sample": a, "end_sample": b,
                                   "truth_peak_down_mm": round(float(-truth.disp[a:b].min() * 1e3), 4),
                                   "generator": "scripts/make_example_records.py (trackaccel.synth, model source)"})
    win = Record(samples=win.samples, fs=win.fs, units=win.units, meta=meta, history=win.history, t0=win.t0)
    wtruth = Truth(disp=truth.disp[a:b], acc=truth.acc[a:b], fs=truth.fs, bogie_peaks=truth.bogie_peaks)
    tmeta = {"synthetic": True, "run": run, "site": plan.site, "test": plan.test, "speed_kmh": plan.speed_kmh,
             "seed": SEED, "noise": NOISE, "response_source": SOURCE, "letter": letter,
             "window": {"start_sample": a, "end_sample": b, "start_s": float(w["start_s"]), "end_s": float(w["end_s"]),
                        "kind": str(w["kind"]), "vehicles": str(w["vehicles"])},
             "units": {"disp_m": "m (positive up: deflection is negative)"},
             "sample_0": "the window's first sample (sample start_sample of the run record)",
             "chain": chain.to_dict(), "chain_info": out.info, "true_factor": out.info["true_factor"],
             "bogies": list(truth.bogie_peaks), "model": _model_summary(SOURCE, plan.site),
             "peak_true_mm": float(-np.min(wtruth.disp) * 1e3)}
    return win, wtruth, tmeta


def make(out: Path) -> list[Path]:
    from trackaccel.catalog import load_catalog
    from trackaccel.io import write_ctran, write_matlab
    from trackaccel.synth.recording import _write_truth, write_tone

    out.mkdir(parents=True, exist_ok=True)
    cat = load_catalog()
    written = [write_tone(cat, TEST_TONE, out, seed=SEED, noise=NOISE, duration_s=TONE_S,
                          time_decimals=5, value_digits=4).path]
    for run, letter, fmt in WINDOWS:
        rec, truth, tmeta = window_record(cat, run, letter)
        name = f"R{run}{letter}"
        path = out / f"{name}.{fmt}"
        tpath = out / f"{name}.truth.parquet"
        rec = rec.__class__(samples=rec.samples, fs=rec.fs, units=rec.units,
                            meta=rec.meta.replace(source=str(path), extra={**rec.meta.extra, "truth": tpath.name}),
                            history=rec.history, t0=rec.t0)
        _write_truth(tpath, truth, tmeta, with_acc=False)
        if fmt == "txt":
            write_ctran(rec, path, time_decimals=5, value_digits=4)
        else:
            write_matlab(rec, path)
        written += [path, tpath]
        print(f"{name}: true peak {tmeta['peak_true_mm']:.3f} mm, factor {tmeta['true_factor']:.2f}, "
              f"{rec.n} samples from {rec.t0:.5f} s")
    return written


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "raw" / "records")
    args = ap.parse_args()
    for p in make(args.out):
        print(f"{p}  {p.stat().st_size / 1024:.0f} KiB")


if __name__ == "__main__":
    main()
