#!/usr/bin/env python
"""Make the small committed set of SYNTHETIC recordings in raw/recordings/.

Two runs of different sites and speeds (R81: site 1, 100 km/h; R94: site 2, 130 km/h; more
with ``trackaccel synth --run N``) and the calibration tone of each test day (R67, R85, R112, R157; 0.25 s, 40
cycles), the true response from the bundled model (``trackaccel.model.simulate``), at
realistic noise with seed 1990, times to 5 decimals (the reader accepts the rounding
jitter) and volts to 4 significant digits (0.1 mV or better, below the 0.61 mV ADC step) to keep
the set near 11 MB (the truth keeps the displacement only, float32). Rerunning reproduces the files exactly.

    .venv/bin/python scripts/make_recordings.py [--out raw/recordings]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

RUNS = (81, 94)
TESTS = (1, 2, 3, 4)
SEED = 1990


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "raw" / "recordings"))
    args = ap.parse_args(argv)
    from trackaccel.catalog import load_catalog
    from trackaccel.synth.recording import write_run, write_tone

    cat = load_catalog()
    for run in RUNS:
        r = write_run(cat, run, args.out, seed=SEED, noise="realistic", source="model", time_decimals=5, value_digits=4,
                      truth_acc=False)
        print(f"{r.path}  true peak {r.peak_true_mm:.3f} mm  factor {r.true_factor:.2f}")
    for test in TESTS:
        t = write_tone(cat, test, args.out, seed=SEED, noise="realistic", duration_s=0.25,
                       time_decimals=5, value_digits=4)
        print(f"{t.path}  true factor {t.true_factor:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
