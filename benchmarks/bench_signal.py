#!/usr/bin/env python
"""Benchmark: a 10 s record at 32 kHz from its canonical Parquet file to displacement.

    .venv/bin/python benchmarks/bench_signal.py [--seconds 10] [--repeat 7]

Times the whole chain (read Parquet -> volts to m/s^2 -> thesis FFT double integration with the
15 Hz zero-phase high-pass -> peaks) against numpy's own FFT (``numpy.fft.fft``) of the chain's
FFT length, in the same run. Prints one JSON line. Targets (issue 2): chain within 5x of that
FFT and under 0.2 s. Best of ``--repeat`` interleaved runs of each (after a warm-up).
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from trackaccel.io import read_parquet, write_parquet
from trackaccel.record import Record
from trackaccel.signal.integrate import displacement


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--fs", type=float, default=32000.0)
    ap.add_argument("--repeat", type=int, default=15)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    n = int(args.seconds * args.fs)
    volts = rng.normal(0.0, 0.01, n)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "bench.parquet"
        write_parquet(Record(volts, args.fs), path)
        out = {}

        def chain():
            rec = read_parquet(path)
            out["res"] = displacement(rec, factor=1925.0)

        def chain_freq():
            rec = read_parquet(path)
            displacement(rec, factor=1925.0, highpass_domain="frequency")

        chain()
        nfft = out["res"].nfft
        x = rng.normal(size=nfft)
        # interleaved, best of each: the machine's load (other jobs) affects both alike
        fns = {
            "chain": chain,
            "chain_f": chain_freq,
            "read": lambda: read_parquet(path),
            "fft": lambda: np.fft.fft(x),
            "fft_n": lambda: np.fft.fft(volts),
        }
        res = {k: [] for k in fns}
        for f in fns.values():
            f()  # warm-up
        for _ in range(args.repeat):
            for k, f in fns.items():
                t0 = time.perf_counter()
                f()
                res[k].append(time.perf_counter() - t0)
        t_chain, t_chain_f, t_read, t_fft, t_fft_n = (min(res[k]) for k in fns)
    summary = {
        "benchmark": "signal chain: parquet -> displacement (thesis preset)",
        "n_samples": n,
        "fs_hz": args.fs,
        "nfft": nfft,
        "chain_s": round(t_chain, 5),
        "chain_frequency_domain_highpass_s": round(t_chain_f, 5),
        "read_parquet_s": round(t_read, 5),
        "numpy_fft_nfft_s": round(t_fft, 5),
        "numpy_fft_n_s": round(t_fft_n, 5),
        "ratio_chain_to_fft": round(t_chain / t_fft, 2),
        "target_ratio": 5.0,
        "target_s": 0.2,
        "meets_targets": bool(t_chain / t_fft <= 5.0 and t_chain <= 0.2),
        "machine": platform.machine(),
        "python": platform.python_version(),
        "numpy": np.__version__,
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
