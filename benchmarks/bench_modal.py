"""Benchmark: modal analysis (issue 3 item 9): all modes of the 24-bay AQMH 4228 model, the
Table 5.1 sweep over 20-28 sleepers, the free sleeper, and a 1000-point rail receptance.

Run:  .venv/bin/python benchmarks/bench_modal.py [--json]

A speed target, not a test: it prints the numbers and never fails the test suite.
Target: one full modal analysis (197 DOFs, all modes, labelled) under 1 s; the sweep under 5 s.
"""

from __future__ import annotations

import argparse
import json
import time


def _timed(fn, repeat: int = 3) -> tuple[float, object]:
    best, out = float("inf"), None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    import numpy as np

    from trackaccel.model.modal import frequency_vs_sleepers, modes, receptance
    from trackaccel.model.params import default_params

    p = default_params()
    modes(p)  # warm imports and BLAS
    t_modes, res = _timed(lambda: modes(p))
    t_sweep, _ = _timed(lambda: frequency_vs_sleepers(p, range(20, 29), n_modes=11), repeat=1)
    t_sleeper, _ = _timed(lambda: modes(p, component="sleeper"))
    f = np.linspace(10.0, 1500.0, 1000)
    x = 12.5 * p.track.spacing
    t_rec, _ = _timed(lambda: receptance(p, f, ("A", x), ("A", x)), repeat=1)
    out = {
        "modes_s": t_modes, "n_dof": len(res.dof_labels), "sweep_20_28_s": t_sweep,
        "sleeper_s": t_sleeper, "receptance_1000_freqs_s": t_rec,
        "targets": {"modes_s": 1.0, "sweep_20_28_s": 5.0},
    }
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for k, v in out.items():
            print(f"{k:<26} {v}")


if __name__ == "__main__":
    main()
