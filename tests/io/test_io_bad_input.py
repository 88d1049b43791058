"""Every bad input gives one InputError line naming the file (and line or field)."""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.io import savemat

from trackaccel import io as tio
from trackaccel.cli import main
from trackaccel.errors import InputError
from trackaccel.record import Record

FS = 32000.0


def good_table(n=200):
    t = np.arange(n) / FS
    return [f"{a:.8f} {b:.6f}" for a, b in zip(t, np.sin(t * 2000), strict=True)]


def write(tmp_path, name, lines):
    p = tmp_path / name
    p.write_text("\n".join(lines) + "\n")
    return p


def expect(path, pattern, **kw):
    with pytest.raises(InputError) as ei:
        tio.read(path, **kw)
    msg = str(ei.value)
    assert str(path) in msg and "\n" not in msg
    assert pattern in msg, msg
    return msg


def test_missing_empty_and_directory(tmp_path):
    expect(tmp_path / "nope.txt", "file not found")
    (tmp_path / "empty.txt").write_text("")
    expect(tmp_path / "empty.txt", "file is empty")
    expect(tmp_path, "is a directory")
    write(tmp_path, "comments.txt", ["% only", "# comments"])
    expect(tmp_path / "comments.txt", "no data rows")
    write(tmp_path, "hdr.txt", ["time volts"])
    expect(tmp_path / "hdr.txt", "no data rows")


def test_non_numeric_field_names_the_line(tmp_path):
    lines = good_table()
    lines[41] = "0.00128125 1.2x3"
    p = write(tmp_path, "nn.txt", ["time volts", *lines])
    msg = expect(p, "non-numeric value '1.2x3'")
    assert f"{p}:43:" in msg  # header is line 1, so table row 41 is line 43


def test_single_column(tmp_path):
    p = write(tmp_path, "one.txt", [f"{x:.5f}" for x in np.sin(np.arange(100))])
    expect(p, "single column")
    savemat(tmp_path / "one.mat", {"accel": np.arange(10.0).reshape(-1, 1)})
    expect(tmp_path / "one.mat", "single column")


def test_decreasing_and_non_uniform_time(tmp_path):
    lines = good_table()
    lines[100], lines[101] = lines[101], lines[100]
    msg = expect(write(tmp_path, "dec.txt", lines), "time decreases")
    assert ":102:" in msg and "field 'time'" in msg
    lines = good_table()
    del lines[150]  # a dropped sample: a gap of two steps
    msg = expect(write(tmp_path, "gap.txt", lines), "non-uniform time column")
    assert ":151:" in msg
    lines = good_table()
    lines[60] = lines[59]
    expect(write(tmp_path, "rep.txt", lines), "time repeats")
    savemat(tmp_path / "dec.mat", {"accel": np.column_stack([np.arange(10.0)[::-1], np.ones(10)])})
    expect(tmp_path / "dec.mat", "time decreases")


@pytest.mark.parametrize("bad", ["nan", "NaN", "inf", "-Inf"])
def test_nan_and_inf(tmp_path, bad):
    lines = good_table()
    lines[7] = f"0.00021875 {bad}"
    msg = expect(write(tmp_path, "nan.txt", lines), "NaN or infinite")
    assert ":8:" in msg
    v = np.ones(50)
    v[3] = float(bad)
    savemat(tmp_path / "nan.mat", {"accel": np.column_stack([np.arange(50) / FS, v])})
    expect(tmp_path / "nan.mat", "NaN or infinite")
    (tmp_path / "nan.csv").write_text("time,volts\n" + "\n".join(f"{i / FS!r},{float(x)!r}" for i, x in enumerate(v)))
    expect(tmp_path / "nan.csv", "NaN or infinite")


def test_truncated_files(tmp_path):
    lines = good_table()
    text = "\n".join(lines)
    p = tmp_path / "trunc.txt"
    p.write_text(text[: text.rindex(" ")])  # cut inside the last line
    msg = expect(p, "truncated line?")
    assert f":{len(lines)}:" in msg
    rec = Record(np.sin(np.arange(5000) / 10), FS)
    for name, writer in (("t.mat", tio.write_matlab), ("t.parquet", tio.write_parquet)):
        full = writer(rec, tmp_path / name).read_bytes()
        cut = tmp_path / f"cut_{name}"
        cut.write_bytes(full[: len(full) // 2])
        with pytest.raises(InputError) as ei:
            tio.read(cut, format="matlab" if name.endswith(".mat") else "parquet")
        assert "\n" not in str(ei.value) and str(cut) in str(ei.value)


def test_csv_problems(tmp_path):
    (tmp_path / "nohdr.csv").write_text("1,2\n3,4\n")
    with pytest.raises(InputError, match="no header row"):
        tio.read_csv(tmp_path / "nohdr.csv")
    (tmp_path / "nocol.csv").write_text("time,pressure\n0,1\n")
    with pytest.raises(InputError, match="no value column"):
        tio.read(tmp_path / "nocol.csv", format="csv")
    (tmp_path / "short.csv").write_text("time,volts\n0,1\n0.1\n")
    with pytest.raises(InputError, match=r"short.csv:3: expected 2 fields"):
        tio.read(tmp_path / "short.csv")


def test_parquet_problems(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    pq.write_table(pa.table({"x": [1.0, 2.0]}), tmp_path / "foreign.parquet")
    with pytest.raises(InputError, match="not a trackaccel record"):
        tio.read(tmp_path / "foreign.parquet")
    (tmp_path / "fake.parquet").write_bytes(b"PAR1" + b"\x00" * 50)
    with pytest.raises(InputError, match="not a readable Parquet file"):
        tio.read(tmp_path / "fake.parquet")


def test_mat_problems(tmp_path):
    savemat(tmp_path / "other.mat", {"pressure": np.ones((5, 3))})
    with pytest.raises(InputError, match="no record variable"):
        tio.read(tmp_path / "other.mat")
    savemat(tmp_path / "wide.mat", {"accel": np.ones((5, 3))})
    with pytest.raises(InputError, match="expected N x 2"):
        tio.read(tmp_path / "wide.mat")
    savemat(tmp_path / "mism.mat", {"time": np.arange(5.0), "volts": np.ones(4)})
    with pytest.raises(InputError, match="truncated"):
        tio.read(tmp_path / "mism.mat")
    (tmp_path / "h5.mat").write_bytes(b"\x89HDF\r\n\x1a\n" + b"\x00" * 600)
    with pytest.raises(InputError, match="v7.3"):
        tio.read(tmp_path / "h5.mat", format="matlab")


# ------------------------------------------------------------------------------- through the CLI
def one_error_line(result):
    assert result.exit_code != 0
    err = result.stderr.strip().splitlines()
    assert len(err) == 1, result.stderr
    assert err[0].startswith("trackaccel: error: ")
    assert "Traceback" not in result.output and "Traceback" not in result.stderr
    return err[0]


def test_bad_inputs_through_every_command(tmp_path):
    lines = good_table()
    lines[10] = "0.0003125 abc"
    bad = write(tmp_path, "bad.txt", lines)
    runner = CliRunner()
    for args in (["calibrate", str(bad)], ["process", str(bad), "--factor", "1925"],
                 ["calibrate", str(tmp_path / "missing.txt")], ["process", str(tmp_path / "missing.txt"), "--factor", "1"]):
        line = one_error_line(runner.invoke(main, args))
        assert "bad.txt:11: non-numeric" in line or "missing.txt: file not found" in line


def test_cli_ingest_continues_past_bad_files(tmp_path):
    good = tmp_path / "good.txt"
    tio.write_ctran(Record(np.sin(np.arange(3000) / 5), FS), good)
    empty = tmp_path / "empty.txt"
    empty.write_text("")
    out = tmp_path / "store"
    res = CliRunner().invoke(main, ["ingest", str(empty), str(good), str(tmp_path / "gone.mat"), "--out", str(out), "--json"])
    assert res.exit_code == 1
    import json

    d = json.loads(res.stdout)
    assert [w["input"] for w in d["written"]] == [str(good)]
    assert sorted(f["input"] for f in d["failed"]) == sorted([str(empty), str(tmp_path / "gone.mat")])
    assert (out / "good.parquet").exists() and not (out / "empty.parquet").exists()
    back = tio.read(out / "good.parquet")
    assert back.history[-1].name == "ingest"
    assert not list(out.glob("*.part"))
