"""Benchmark: the pipeline runner's cost, cold and cached, per executor.

Runs ``pipelines/quick.toml`` (the signal chain on one record, and the damping tables) into a
temporary output folder: once cold (every stage runs) and once warm (every stage cached), for
each executor asked for. Targets: a cached rerun under 0.5 s (it only hashes inputs and outputs),
and the same output files (SHA-256) from every executor.

Run:  .venv/bin/python benchmarks/bench_pipeline.py [--executor serial --executor local ...] [--json]

A speed target, not a test: it prints wall times and whether the targets were met; it never
fails the test suite.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
WARM_TARGET_S = 0.5


def _pipeline_copy(folder: Path) -> Path:
    text = (REPO / "pipelines" / "quick.toml").read_text()
    text = text.replace('root = ".."', f'root = "{REPO.as_posix()}"')
    text = text.replace('output = "reports/quick"', f'output = "{(folder / "out").as_posix()}"')
    p = folder / "quick.toml"
    p.write_text(text)
    return p


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--executor", action="append", default=None, help="serial, local, dask-local (repeatable)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    from trackaccel.pipeline import run_pipeline

    rows, hashes = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        # one pipeline file and output folder for all (the tables' provenance names them)
        p = _pipeline_copy(Path(tmp))
        for spec in args.executor or ["serial", "local", "dask-local"]:
            shutil.rmtree(Path(tmp) / "out", ignore_errors=True)
            t0 = time.perf_counter()
            cold = run_pipeline(p, executor=spec)
            t_cold = time.perf_counter() - t0
            t0 = time.perf_counter()
            warm = run_pipeline(p, executor=spec)
            t_warm = time.perf_counter() - t0
            rows.append(_row(spec, cold, warm, t_cold, t_warm))
            hashes[spec] = {f["path"]: f["sha256"] for s in cold.stages for f in s.files}
    same = len({json.dumps(h, sort_keys=True) for h in hashes.values()}) == 1
    out = {"benchmark": "pipeline quick.toml", "runs": rows, "same_outputs_every_executor": same}
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for r in rows:
            print(f"{r['executor']:<11} cold {r['cold_s']:7.2f} s   cached {r['warm_s']:6.3f} s "
                  f"({'met' if r['warm_target_met'] else 'MISSED'} < {WARM_TARGET_S} s)  all cached: {r['all_cached']}")
        print(f"same output files (SHA-256) from every executor: {same}")


def _row(spec, cold, warm, t_cold, t_warm):
    return {"executor": spec, "cold_s": round(t_cold, 3), "warm_s": round(t_warm, 3),
            "stages": len(cold.stages), "all_cached": all(s.status == "cached" for s in warm.stages),
            "warm_target_s": WARM_TARGET_S, "warm_target_met": t_warm < WARM_TARGET_S}


if __name__ == "__main__":
    main()
