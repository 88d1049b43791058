"""``trackaccel process`` of a record without context does not load the libraries only the other
routes need (docs/architecture.md, "Imports"; docs/reliability.md, "Memory, measured"): numba (the
model's simulation, ~115 MB resident), polars (the catalog, ~46 MB) and pandas (~41 MB, which
pyarrow's ``to_numpy`` and ``parquet.read_table`` import), from a text record or a Parquet store."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from trackaccel.io import read, write_parquet

HEAVY = ("numba", "polars", "pandas")


def _loaded(code: str) -> dict[str, bool]:
    out = subprocess.run([sys.executable, "-c", code + "; import sys, json; "
                          f"print(json.dumps({{m: m in sys.modules for m in {HEAVY!r}}}))"],
                         capture_output=True, text=True, timeout=300, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_importing_the_process_command_loads_none_of_them():
    assert _loaded("import trackaccel.cli.process") == dict.fromkeys(HEAVY, False)
    # the check can fail: the modules that need them still load them
    assert _loaded("import trackaccel.catalog, trackaccel.model.simulate, pandas") == dict.fromkeys(HEAVY, True)


@pytest.mark.parametrize("store", [False, True], ids=["text", "parquet"])
def test_processing_a_record_without_context_loads_none_of_them(tmp_path, store):
    rng = np.random.default_rng(5)
    fs, n = 32000.0, 40000
    t = np.arange(n) / fs
    step = 10.0 / 4096  # a 12-bit digitiser's volts, as the field records
    v = np.round((0.2 * np.sin(2 * np.pi * 40.0 * t) + rng.normal(0, 0.02, n)) / step) * step
    rec = tmp_path / "tone.txt"
    with open(rec, "w") as fh:
        fh.write("time volts\n")
        fh.writelines(f"{a:.5f} {b:.6g}\n" for a, b in zip(t.tolist(), v.tolist(), strict=True))
    if store:  # the Parquet store ingest writes (pyarrow's read_table and to_numpy import pandas)
        write_parquet(read(rec), tmp_path / "tone.parquet")
        rec = tmp_path / "tone.parquet"
    code = ("import sys; from trackaccel.cli import main; sys.argv = ['trackaccel', 'process', "
            f"{str(rec)!r}, '--factor', '1925', '--json']\n"
            "try:\n    main()\nexcept SystemExit as e:\n    assert not e.code, e.code")
    out = subprocess.run([sys.executable, "-c", code + "\nimport json\n"
                          f"print(json.dumps({{m: m in sys.modules for m in {HEAVY!r}}}))"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    lines = out.stdout.strip().splitlines()
    result = json.loads("\n".join(lines[:-1]))
    assert result["method"] is not None  # the command did its work (the context-free route)
    assert json.loads(lines[-1]) == dict.fromkeys(HEAVY, False)
