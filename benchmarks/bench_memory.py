"""Benchmark: peak memory of ``trackaccel ingest`` and ``trackaccel process`` on long text records,
as a ratio to the size of the text file (issue 11: target <= 3x; it was ~15x).

Run:  .venv/bin/python benchmarks/bench_memory.py [--seconds 60,600] [--content tone,pass] [--keep DIR] [--json]

For each duration a two-column CTRAN text record (time [s], volts; 32 kHz; a 12-bit quantised
noisy tone, like the field records; or, with ``--content pass``, one synthetic train pass in the
middle of rest) is generated on the fly into a temporary folder (not timed, not measured). Each
command then runs in a fresh child process; its peak resident memory (``ru_maxrss`` from
``wait4``) is printed in MB, as a ratio to the file size, and as a ratio of what it adds above
**its own baseline**: a second child, started the same way, that imports exactly the modules the
command had loaded when it ended (its ``sys.modules``, written at exit) and does nothing else
(the interpreter and its libraries: memory that does not grow with the file). ``process`` runs on
the text record and on the Parquet store ``ingest`` wrote (which must stay lean).

The command's own ratio cannot reach 3x for a short record whatever the work costs: numpy,
scipy.signal and scipy.fft alone are ~117 MB resident, 3.2 times a 37 MB (60 s) text file. Both
ratios are printed; the target is read on the ratio above the baseline for a 60 s record and on
both for a 10-minute one (docs/reliability.md, "Memory, measured").

A memory target, not a test: it prints the numbers and never fails the test suite.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

FS = 32000.0
TARGET = 3.0
CLI = "from trackaccel.cli import main; main()"
#: The command, run so that it writes the names of the modules it loaded to ``sys.argv[1]`` at exit.
CLI_RECORDING_MODULES = (
    "import atexit, sys\n"
    "_mods_file = sys.argv[1]\n"
    "def _write_mods():\n"
    "    with open(_mods_file, 'w') as fh:\n"
    "        fh.write('\\n'.join(m for m in list(sys.modules) if m != '__main__'))\n"
    "atexit.register(_write_mods)\n"
    "sys.argv = ['trackaccel'] + sys.argv[2:]\n"
    "from trackaccel.cli import main\n"
    "main()\n")
#: The command's baseline: import the modules named in ``sys.argv[1]`` (in the order the command
#: loaded them), nothing else.
IMPORT_ONLY = (
    "import importlib, sys\n"
    "for _m in open(sys.argv[1]).read().split():\n"
    "    try:\n"
    "        importlib.import_module(_m)\n"
    "    except Exception:\n"
    "        pass\n")
#: The fixed baseline printed before 2026-12-24 evening (kept for comparison): the interpreter with
#: numpy, scipy, pyarrow, polars and trackaccel's process command imported.
BASELINE = "import numpy, scipy.signal, pyarrow.parquet, polars, click; import trackaccel.io, trackaccel.cli.process"


def _write_columns(path: Path, n: int, volts_block) -> int:
    """Write ``n`` samples at 32 kHz ("%.5f %.6g": a fixed-point time column, as the field
    records); ``volts_block(a, b)`` gives the volts of samples a..b. Returns the size [B]."""
    chunk = 1 << 20
    with open(path, "w", encoding="ascii", newline="\n") as fh:
        fh.write("time volts\n")
        for a in range(0, n, chunk):
            b = min(n, a + chunk)
            t = np.arange(a, b) / FS
            v = volts_block(a, b)
            fh.write("\n".join(f"{a_:.5f} {b_:.6g}" for a_, b_ in zip(t.tolist(), v.tolist(), strict=True)))
            fh.write("\n")
    return path.stat().st_size


def write_record(path: Path, seconds: float, seed: int = 11) -> int:
    """A CTRAN text record of ``seconds`` at 32 kHz (5-decimal time, 12-bit volts): a noisy 40 Hz
    tone throughout, so the default route finds no quiet stretch; its size [B]."""
    rng = np.random.default_rng(seed)
    step = 10.0 / 4096  # 12-bit converter over +-5 V

    def block(a: int, b: int) -> np.ndarray:
        t = np.arange(a, b) / FS
        v = 0.8 * np.sin(2 * np.pi * 40.0 * t) + rng.normal(0, 0.05, b - a)
        return np.round(v / step) * step

    return _write_columns(path, int(round(seconds * FS)), block)


def write_pass_record(path: Path, seconds: float, seed: int = 11, run: int = 97, noise: str = "quiet-tape") -> int:
    """A CTRAN text record of ``seconds`` at 32 kHz holding one train pass in its middle: the
    synthetic truth of catalog run ``run`` (its whole consist, the closed-form beam response)
    padded with rest to ``seconds`` and measured through the ``noise`` chain (roll-off, offset,
    drift, hum, white noise, 12-bit digitiser), so that the default route finds quiet stretches
    before and after the pass and takes the quiet-baseline integration; its size [B]."""
    from trackaccel.bogie_plan import plan_run
    from trackaccel.catalog import load_catalog
    from trackaccel.synth.recording import chain_for_test, measure, truth_for_plan

    root = Path(__file__).resolve().parents[1]
    plan = plan_run(load_catalog(root / "raw" / "catalog"), run)
    truth = truth_for_plan(plan, source="beam")
    n = int(round(seconds * FS))
    acc = np.zeros(n)
    a0 = max(0, (n - truth.acc.size) // 2)
    m = min(truth.acc.size, n - a0)
    acc[a0:a0 + m] = truth.acc[:m]
    volts = measure(acc, chain_for_test(plan.test, noise), seed).volts
    del acc
    return _write_columns(path, n, lambda a, b: volts[a:b])


def peak_rss(argv: list[str], env: dict[str, str]) -> tuple[float, float, int, str]:
    """(peak RSS [MB], wall time [s], exit status, last stderr line) of a child process."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
    err = proc.stderr.read().decode(errors="replace")
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    # ru_maxrss is in KiB; MB here are 10^6 bytes, as the file sizes (before 2026-12-24 the peak was
    # in MiB against files in MB, which understated every ratio by 4.9 %)
    return usage.ru_maxrss * 1024 / 1e6, time.perf_counter() - t0, proc.returncode, (lines[-1] if lines else "")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", default="60,600", help="Record durations [s], comma separated (default 60,600).")
    ap.add_argument("--keep", default=None, help="Folder for the generated files (default: a temporary one).")
    ap.add_argument("--json", action="store_true", help="Print the results as JSON.")
    ap.add_argument("--presets", default="fft-5hz,thesis,default",
                    help="Presets `process` runs with, comma separated; 'default' gives none (the context-free "
                         "route). Default fft-5hz,thesis,default.")
    ap.add_argument("--content", default="tone",
                    help="tone: a noisy tone throughout (no quiet stretch: the default route falls back to "
                         "fft-5hz); pass: one synthetic train pass (run 97, quiet-tape chain) in the middle of "
                         "rest, so the default route runs the quiet-baseline integration; 'tone,pass' both "
                         "(default tone).")
    ap.add_argument("--parquet", action=argparse.BooleanOptionalAction, default=True,
                    help="Also run `process` on the Parquet store ingest wrote (default on).")
    ap.add_argument("--write", nargs=3, metavar=("PATH", "SECONDS", "CONTENT"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.write:  # the generator's own child process (see below)
        path, seconds, content = args.write
        (write_record if content == "tone" else write_pass_record)(Path(path), float(seconds))
        return
    env = dict(os.environ)
    src = str(Path(__file__).resolve().parents[1] / "src")
    env["PYTHONPATH"] = src + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    py = sys.executable
    contents = [c.strip() for c in args.content.split(",") if c.strip()]
    bad = [c for c in contents if c not in ("tone", "pass")]
    if bad or not contents:
        ap.error(f"--content takes tone, pass or tone,pass, got {args.content!r}")
    base, _, _, _ = peak_rss([py, "-c", BASELINE], env)
    print(f"fixed baseline (interpreter + numpy, scipy, pyarrow, polars, trackaccel's process imported): {base:.0f} MB")
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(args.keep) if args.keep else Path(tmp)
        d.mkdir(parents=True, exist_ok=True)
        for content in contents:
            for seconds in (float(s) for s in args.seconds.split(",")):
                results += _measure_record(py, env, d, content, seconds, args, base, Path(tmp))
    if args.json:
        print(json.dumps({"baseline_mb": round(base, 1), "target_ratio": TARGET, "results": results}, indent=2))


def _measure_record(py: str, env: dict[str, str], d: Path, content: str, seconds: float, args, base: float,
                    tmp: Path) -> list[dict]:
    """The rows of one record: every command's peak, its own baseline and the ratios."""
    rec = d / (f"rec{seconds:g}s.txt" if content == "tone" else f"pass{seconds:g}s.txt")
    if not (args.keep and rec.is_file()):  # a kept record is reused (the generator is seeded)
        # generated in a child process: a child's ru_maxrss counts the pages of the parent
        # it was forked from, so a parent that had held the generator's arrays (the pass
        # record's chain: ~1.8 GB) would inflate every measurement after it
        subprocess.run([py, str(Path(__file__).resolve()), "--write", str(rec), f"{seconds!r}", content],
                       env=env, check=True)
    size = rec.stat().st_size / 1e6
    store = d / f"store_{rec.stem}"
    runs = {"ingest": ["ingest", str(rec), "--out", str(store)]}
    for preset in args.presets.split(","):
        how = [] if preset == "default" else ["--preset", preset]
        runs[f"process {preset} (text)"] = ["process", str(rec), "--factor", "1925", *how, "--json"]
        if args.parquet:
            runs[f"process {preset} (parquet)"] = ["process", str(store / f"{rec.stem}.parquet"),
                                                  "--factor", "1925", *how, "--json"]
    print(f"\n{seconds:g} s record ({content}): {size:.1f} MB of text ({int(seconds * FS)} lines)")
    print(f"  {'command':30s} {'peak':>8s} {'/ file':>7s} {'baseline':>9s} {'(peak - baseline) / file':>25s}")
    rows = []
    for name, cli_args in runs.items():
        mods = tmp / f"modules_{rec.stem}_{len(rows)}.txt"
        mb, wall, rc, last = peak_rss([py, "-c", CLI_RECORDING_MODULES, str(mods), *cli_args], env)
        # the command's own baseline: its modules imported in a child of the same kind, no work
        own = peak_rss([py, "-c", IMPORT_ONLY, str(mods)], env)[0] if mods.is_file() else float("nan")
        row = {"seconds": seconds, "content": content, "command": name, "file_mb": round(size, 1),
               "peak_mb": round(mb, 1), "ratio": round(mb / size, 2),
               "ratio_above_baseline": round((mb - base) / size, 2),
               "command_baseline_mb": round(own, 1), "above_command_baseline_mb": round(mb - own, 1),
               "ratio_above_command_baseline": round((mb - own) / size, 2),
               "wall_s": round(wall, 1), "exit": rc}
        rows.append(row)
        ok = "ok" if (mb - own) / size <= TARGET else "ABOVE TARGET"
        print(f"  {name:30s} {mb:5.0f} MB {mb / size:6.2f}x {own:6.0f} MB {(mb - own) / size:18.2f}x"
              f"  ({mb - own:4.0f} MB)  {wall:6.1f} s  exit {rc}  [{ok}, target <= {TARGET:g}x]")
        if rc != 0:
            print(f"    stderr: {last}")
    return rows


if __name__ == "__main__":
    main()
