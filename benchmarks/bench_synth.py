"""Benchmark: synthesise one catalog run (R94, 8.3 s at 32 kHz, 24 bogies) with each response
source, and the accuracy study's model fit on one ten-vehicle record.

    .venv/bin/python benchmarks/bench_synth.py

Reports wall times; not a test (no assertion on speed).
"""

from __future__ import annotations

import time


def main() -> None:
    from trackaccel.accuracy import _model_fit, make_case
    from trackaccel.catalog import load_catalog
    from trackaccel.synth.recording import synthesize_run
    from trackaccel.synth.response import bogie_response

    cat = load_catalog()
    for source in ("beam", "model"):
        bogie_response.cache_clear()
        t = time.perf_counter()
        rec, truth, plan, chain, out = synthesize_run(cat, 94, seed=1, source=source)
        dt = time.perf_counter() - t
        print(f"synthesize_run R94 source={source}: {dt:.2f} s for {rec.n} samples, "
              f"{len(plan.bogies)} bogies, true peak {-truth.disp.min() * 1e3:.3f} mm")
    for source in ("beam", "model"):
        bogie_response.cache_clear()
        c = make_case(1, "aqmh4228", 110, 1, source="model")
        t = time.perf_counter()
        est = _model_fit(source=source)(c)
        print(f"model-fit ({source} templates), 10-vehicle record: {time.perf_counter() - t:.2f} s, "
              f"peak {est:.3f} mm against true {c.true_peak_mm:.3f} mm")


if __name__ == "__main__":
    main()
