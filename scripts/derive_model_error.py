#!/usr/bin/env python
"""Re-derive the model fit's model-error term (``src/trackaccel/data/model_error.json``) and check it on held-out records.

    .venv/bin/python scripts/derive_model_error.py                 # derive (seed 1), check (seeds 2, 3)
    .venv/bin/python scripts/derive_model_error.py --check-only    # check the stored term only

Deterministic: every record's noise comes from its own seed (:func:`trackaccel.synth.cases.case_seed`),
the truths from the bundled model (tapered to rest, :func:`trackaccel.synth.cases.taper_to_rest`).

1. **Derivation records**: :func:`trackaccel.accuracy.run_matrix` with the method
   ``process-record`` only (:func:`trackaccel.estimate.process_record` with the case's context as a
   user hands it over: vehicles by preset and axle load, the labelled speed, the site, the sensor's
   roll-off; no passing times), the six site/vehicle/speed combinations of
   :data:`trackaccel.accuracy.FULL_COMBOS`, seeds ``--seeds`` (default
   :data:`trackaccel.accuracy.MODEL_ERROR_SEEDS`), case sets ``in-model`` and every mismatch set
   (void, hanging, soft-pad, speed-off, no-preset-vehicle, fine-mesh), at every noise level
   (``none``, ``digital-24bit``, ``quiet-tape``, ``fm-tape``). Rows: ``OUT/derivation_rows.parquet``.
2. **The term**: :func:`trackaccel.accuracy.derive_model_error` of those rows, rule ``--rule``
   (default ``separate``): the fit's own sigma as it is (the record's noise, calibrated on
   in-model records), the model error its own term in ``log(1 + e)``: the bias is the mean peak
   error over the mismatch records at ``--base-level`` (default ``digital-24bit``: the model
   error with next to no noise), the half-width about it the smallest that covers >= 95 % of
   the derivation records at every level. (Rule ``joint``, stored before 2026-12-24: the
   half-width and a factor on the fit's sigma chosen together for the narrowest median interval;
   ``quantiles``: the 2.5/97.5 % quantiles of the mismatch errors at the base level, and the
   smallest factor that covers the other levels.) Written to ``--data`` (the package's
   ``model_error.json``).
3. **Held out**, its intervals remade with the new term (:func:`trackaccel.accuracy.rescore_model_fit`):
   (a) the same combinations on seeds ``--held-out`` (default 2: other noise draws; the model
   error of a combination and case set is the same at every seed, so this holds out the noise
   only) and (b) :data:`HELD_OUT_COMBOS`, six other site/vehicle/speed combinations on seed 2
   (other model errors: the honest check of the term). Coverage and median width per level,
   in-model and mismatch records apart and pooled: ``OUT/held_out_rows.parquet``,
   ``OUT/held_out.md`` (and printed). The issue's check: coverage >= 90 % at every level.

Paths are taken relative to the current directory (run it from the repository root) and are
recorded that way in the JSON's provenance.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import polars as pl

from trackaccel.accuracy import (
    FULL_COMBOS,
    MODEL_ERROR_SEEDS,
    derive_model_error,
    rescore_model_fit,
    run_matrix,
)
from trackaccel.accuracy.matrix import _process_record
from trackaccel.estimate.interval import ModelError
from trackaccel.provenance import file_sha256
from trackaccel.synth.cases import MISMATCH_SETS
from trackaccel.synth.chain import LEVELS

CASE_SETS = ("in-model", *MISMATCH_SETS)
#: Site/vehicle/speed combinations of the held-out check (b): none is in :data:`FULL_COMBOS`;
#: every site and vehicle, speeds across the logged range.
HELD_OUT_COMBOS: tuple[tuple[int, str, float], ...] = (
    (3, "gm", 90.0), (4, "aqmh4247", 70.0), (1, "aqmh4247", 130.0),
    (2, "aqmh4228", 100.0), (3, "aqmh4228", 65.0), (4, "gm", 115.0),
)


def study(seeds, levels, combos=FULL_COMBOS):
    return run_matrix(levels, CASE_SETS, combos, seeds, methods={"process-record": _process_record()})


def write_rows(rows, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    pl.DataFrame(rows, infer_schema_length=None).write_parquet(path)


def held_out_table(rows, levels) -> tuple[str, dict]:
    """Markdown table and dict: per level and group, n, MARE, bias, max, coverage, median width."""
    lines = ["| level | records | n | MARE % | bias % | max % | rms z | coverage | median width hi/lo |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    out: dict = {}
    for lv in levels:
        for group, sets in (("in-model", ("in-model",)), ("mismatch", MISMATCH_SETS), ("all", CASE_SETS)):
            rs = [r for r in rows if r["noise"] == lv and r["case_set"] in sets and r["error"] is None]
            if not rs:
                continue
            e = np.array([r["rel_error"] for r in rs])
            cov = [bool(r["covered"]) for r in rs if r["covered"] is not None]
            wid = [r["width_ratio"] for r in rs if r["covered"] is not None]
            # the error in units of the fit's own sigma (log(1 + e) / sigma: the noise part alone)
            zs = [float(np.log1p(r["rel_error"]) / r["fit_sigma_rel"]) for r in rs
                  if r["fit_sigma_rel"] is not None and np.isfinite(r["fit_sigma_rel"]) and r["fit_sigma_rel"] > 0
                  and r["rel_error"] > -1]
            s = {"n": len(rs), "mare": float(np.abs(e).mean()), "bias": float(e.mean()),
                 "max_abs": float(np.abs(e).max()), "coverage": float(np.mean(cov)) if cov else None,
                 "median_width": float(np.median(wid)) if wid else None,
                 "rms_z": float(np.sqrt(np.mean(np.square(zs)))) if zs else None}
            out.setdefault(lv, {})[group] = s
            lines.append(f"| {lv} | {group} | {s['n']} | {100 * s['mare']:.1f} | {100 * s['bias']:+.1f} | "
                         f"{100 * s['max_abs']:.1f} | {s['rms_z'] or float('nan'):.2f} | "
                         f"{100 * (s['coverage'] or 0):.0f} % | "
                         f"{s['median_width'] or float('nan'):.2f} |")
    return "\n".join(lines) + "\n", out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default=",".join(map(str, MODEL_ERROR_SEEDS)))
    ap.add_argument("--held-out", default="2")
    ap.add_argument("--levels", default=",".join(LEVELS))
    ap.add_argument("--base-level", default="digital-24bit")
    ap.add_argument("--rule", default="separate", choices=("separate", "joint", "quantiles"))
    ap.add_argument("--out", default="docs/accuracy/model-error")
    ap.add_argument("--data", default="src/trackaccel/data/model_error.json")
    ap.add_argument("--check-only", action="store_true", help="skip the derivation; check the term in --data")
    args = ap.parse_args()
    levels = tuple(args.levels.split(","))
    out = Path(args.out)
    t0 = time.process_time()
    if not args.check_only:
        res = study(tuple(int(x) for x in args.seeds.split(",")), levels)
        rows_path = out / "derivation_rows.parquet"
        write_rows(res.rows, rows_path)
        doc = derive_model_error([rows_path.as_posix()], base_level=args.base_level,
                                 seeds=[int(x) for x in args.seeds.split(",")], rule=args.rule)
        # the rows' intervals remade with the derived term (the run used the stored one): the
        # derivation reads only the peaks and the fit's sigma, so the term is the same, and a
        # rerun writes the same file
        st = doc["methods"]["model-fit"]
        write_rows(rescore_model_fit(res, ModelError(st["q025"], st["q975"], st["bias"], "derived",
                                                     st["sigma_scale"], st.get("space", "linear"))).rows, rows_path)
        doc["provenance"]["inputs"] = [{"file": rows_path.as_posix(), "sha256": file_sha256(rows_path)}]
        doc["provenance"]["made_by"] = "scripts/derive_model_error.py (trackaccel.accuracy.derive_model_error)"
        doc["provenance"]["command"] = ("scripts/derive_model_error.py --seeds " + args.seeds + " --levels "
                                        + args.levels + " --base-level " + args.base_level
                                        + " --rule " + args.rule)
        Path(args.data).write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n", encoding="utf-8")
        print(f"derived ({time.process_time() - t0:.0f} s CPU):", json.dumps(
            {k: v for k, v in doc["methods"]["model-fit"].items() if k != "per_set"}))
    st = json.loads(Path(args.data).read_text(encoding="utf-8"))["methods"]["model-fit"]
    me = ModelError(st["q025"], st["q975"], st["bias"], f"{args.data} (held-out check)", st["sigma_scale"],
                    st.get("space", "linear"))
    held_seeds = tuple(int(x) for x in args.held_out.split(","))
    a = rescore_model_fit(study(held_seeds, levels), me)
    b = rescore_model_fit(study((2,), levels, HELD_OUT_COMBOS), me)
    write_rows([{**r, "held_out": "noise"} for r in a.rows] + [{**r, "held_out": "combination"} for r in b.rows],
               out / "held_out_rows.parquet")
    md_a, sum_a = held_out_table(a.rows, levels)
    md_b, sum_b = held_out_table(b.rows, levels)
    md_all, sum_all = held_out_table(a.rows + b.rows, levels)
    head = (f"Held-out check of the model-error term (q025 {100 * me.q_lo:+.1f} %, q975 {100 * me.q_hi:+.1f} %, "
            f"bias {100 * me.bias:+.1f} %, fit sigma x {me.sigma_scale:g}, combined in "
            f"{'log(1 + e)' if me.space == 'log' else 'e'}), made by `scripts/derive_model_error.py`.\n\n")
    text = (head + f"**(a) the derivation's combinations, seed(s) {args.held_out}** (noise held out):\n\n" + md_a
            + "\n**(b) six other combinations, seed 2** (model error held out: "
            + ", ".join(f"site {si} {v} {sp:g} km/h" for si, v, sp in HELD_OUT_COMBOS) + "):\n\n" + md_b
            + "\n**(a) and (b) pooled:**\n\n" + md_all)
    (out / "held_out.md").write_text(text, encoding="utf-8")
    print(text)
    print(json.dumps({"held_out_noise": sum_a, "held_out_combination": sum_b, "pooled": sum_all,
                      "cpu_s": round(time.process_time() - t0, 1)}))


if __name__ == "__main__":
    main()
