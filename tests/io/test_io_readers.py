"""Readers and writers: every format round-trips; time columns; format detection."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.io import savemat

from trackaccel import io as tio
from trackaccel.errors import InputError
from trackaccel.record import ChannelMeta, Record, Step

FS = 32000.0


def sample_record(n=3000, seed=0):
    rng = np.random.default_rng(seed)
    meta = ChannelMeta(run=97, site=2, channel=16, position="S2 Sleeper", tape="PG4", date="1990-11-13",
                       source="orig.txt", extra={"vehicle": "4228", "speed_kmh": 110})
    return Record(rng.normal(0, 0.01, n), FS, units="V", meta=meta,
                  history=(Step("ingest", {"format": "ctran"}),), t0=0.25)


def test_parquet_round_trip_is_exact(tmp_path):
    rec = sample_record()
    p = tio.write_parquet(rec, tmp_path / "r.parquet")
    back = tio.read(p)
    assert back == rec  # samples bit for bit, fs, units, meta, history, t0
    assert tio.detect_format(p) == "parquet"
    assert not list(tmp_path.glob("*.part"))


def test_ctran_round_trip(tmp_path):
    rec = sample_record()
    exact = tio.read(tio.write_ctran(rec, tmp_path / "exact.txt", value_digits=17))
    assert exact == rec  # 17 significant digits and the comment header carry everything
    p = tio.write_ctran(rec, tmp_path / "r.txt")  # default 7 significant digits
    back = tio.read(p)
    np.testing.assert_allclose(back.samples, rec.samples, rtol=5e-7, atol=0)
    assert back.fs == FS and back.meta == rec.meta and back.history == rec.history and back.t0 == rec.t0
    # a bare table (no comment header) still reads: the time column gives fs and t0
    bare = tio.read(tio.write_ctran(rec, tmp_path / "bare.txt", header=False))
    assert bare.fs == FS and bare.t0 == pytest.approx(0.25, abs=1e-8)
    assert bare.meta.source.endswith("bare.txt")


@pytest.mark.parametrize("version", ["4", "5"])
def test_matlab_round_trip_v4_v5(tmp_path, version):
    rec = sample_record()
    p = tio.write_matlab(rec, tmp_path / f"r{version}.mat", version=version)
    assert tio.is_matlab(p)
    back = tio.read(p)
    np.testing.assert_array_equal(back.samples, rec.samples)
    assert back.fs == FS and back.t0 == pytest.approx(0.25, abs=1e-12) and back.units == "V"


def test_matlab_vectors_transposed_and_voltage_only(tmp_path):
    t = np.arange(1000) / FS
    v = np.sin(t * 300)
    savemat(tmp_path / "vec.mat", {"time": t.reshape(-1, 1), "volts": v.reshape(1, -1)})
    r = tio.read(tmp_path / "vec.mat")
    np.testing.assert_array_equal(r.samples, v)
    assert r.fs == FS
    savemat(tmp_path / "tr.mat", {"accel": np.vstack([t, v])})  # 2 x N
    np.testing.assert_array_equal(tio.read(tmp_path / "tr.mat").samples, v)
    savemat(tmp_path / "vonly.mat", {"volts": v})
    r = tio.read(tmp_path / "vonly.mat", fs=16000)
    assert r.fs == 16000 and r.n == 1000
    assert tio.read(tmp_path / "vonly.mat").fs == tio.DEFAULT_FS


def test_csv_named_columns(tmp_path):
    t = np.arange(500) / FS
    v = np.cos(t * 100)
    p = tmp_path / "r.csv"
    p.write_text("Time [s],Volts [V]\n" + "".join(f"{a:.8f},{b:.17g}\n" for a, b in zip(t, v, strict=True)))
    r = tio.read(p)
    np.testing.assert_array_equal(r.samples, v)
    assert r.fs == FS and r.units == "V" and tio.detect_format(p) == "csv"
    p2 = tmp_path / "acc.csv"
    p2.write_text("sample,acceleration\n" + "".join(f"{i},{float(b)!r}\n" for i, b in enumerate(v)))
    r2 = tio.read(p2, fs=8000)
    assert r2.units == "m/s^2" and r2.fs == 8000
    assert tio.read(p2).fs == tio.DEFAULT_FS  # no time column: the default rate
    # a headerless numeric .csv is a CTRAN table
    p3 = tmp_path / "plain.csv"
    p3.write_text("".join(f"{a:.8f},{float(b)!r}\n" for a, b in zip(t, v, strict=True)))
    assert tio.detect_format(p3) == "ctran"
    np.testing.assert_array_equal(tio.read(p3).samples, v)


@pytest.mark.parametrize("sep", [" ", "\t", ",", ";", "  ,  "])
def test_ctran_separators_and_header(tmp_path, sep):
    t = np.arange(400) / FS
    v = np.sin(t * 1000)
    body = "".join(f"{a:.8f}{sep}{float(b)!r}\n" for a, b in zip(t, v, strict=True))
    p = tmp_path / "h.txt"
    p.write_text("Time Voltage\n" + body)
    np.testing.assert_array_equal(tio.read(p).samples, v)
    p.write_text(body)
    np.testing.assert_array_equal(tio.read(p).samples, v)


@pytest.mark.parametrize("decimals", [5, 6, 7])
def test_time_printed_with_few_decimals_is_accepted(tmp_path, decimals):
    # 1/32000 s = 3.125e-5 s: with 5 decimals every step jitters between 3e-5 and 4e-5
    n = 18000
    t = np.round(np.arange(n) / FS, decimals)
    p = tmp_path / "r.txt"
    np.savetxt(p, np.column_stack([t, np.ones(n)]), fmt=[f"%.{decimals}f", "%.4f"])
    r = tio.read(p)
    assert r.fs == FS  # the least-squares rate snaps to the whole-number rate it fits
    assert r.t0 == 0.0


def test_fs_from_time_other_rates_and_given_fs(tmp_path):
    t = np.arange(2000) / 4000.0
    fs, t0 = tio.fs_from_time(t, "x")
    assert fs == 4000.0 and t0 == 0.0
    fs, _ = tio.fs_from_time(np.arange(2000) / 1234.5, "x")
    assert fs == pytest.approx(1234.5, rel=1e-12)
    p = tmp_path / "r.txt"
    np.savetxt(p, np.column_stack([t, np.ones(2000)]))
    assert tio.read(p, fs=4000.0).fs == 4000.0
    with pytest.raises(InputError, match="implies 4000 Hz but a sample rate of 32000 Hz was given"):
        tio.read(p, fs=32000.0)


def test_unknown_format_lists_the_known_ones(tmp_path):
    p = tmp_path / "x.bin"
    p.write_bytes(b"\x00\x01\x02garbage" * 10)
    with pytest.raises(InputError) as ei:
        tio.read(p)
    msg = str(ei.value)
    for name in ("parquet", "matlab", "csv", "ctran"):
        assert name in msg
    assert "\n" not in msg


def test_sniffs_are_specific(tmp_path):
    rec = sample_record(200)
    files = {
        "parquet": tio.write_parquet(rec, tmp_path / "a.parquet"),
        "matlab": tio.write_matlab(rec, tmp_path / "a.mat"),
        "ctran": tio.write_ctran(rec, tmp_path / "a.txt"),
    }
    (tmp_path / "a.csv").write_text("time,volts\n0,1\n0.1,2\n")
    files["csv"] = tmp_path / "a.csv"
    sniffs = {"parquet": tio.is_parquet, "matlab": tio.is_matlab, "ctran": tio.is_ctran, "csv": tio.is_csv}
    for fmt, path in files.items():
        for name, sniff in sniffs.items():
            if (fmt, name) == ("csv", "ctran"):
                continue  # a named-column CSV is also a CTRAN table with a header: the suffix decides
            assert sniff(path) == (name == fmt), (fmt, name)
        assert tio.detect_format(path) == fmt
