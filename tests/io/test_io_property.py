"""Property: random, truncated and mangled files make the readers raise only TrackaccelError."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from trackaccel import io as tio
from trackaccel.errors import TrackaccelError
from trackaccel.record import ChannelMeta, Record

SUFFIXES = [".txt", ".csv", ".mat", ".parquet", ".dat", ".bin", ""]
SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _valid_files() -> dict[str, bytes]:
    rec = Record(np.sin(np.arange(300) / 7.0), 32000.0, meta=ChannelMeta(run=1, site=2))
    out = {}
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        out[".txt"] = tio.write_ctran(rec, d / "a.txt").read_bytes()
        out[".mat"] = tio.write_matlab(rec, d / "a.mat").read_bytes()
        out[".mat4"] = tio.write_matlab(rec, d / "b.mat", version="4").read_bytes()
        out[".parquet"] = tio.write_parquet(rec, d / "a.parquet").read_bytes()
        t = np.arange(300) / 32000.0
        out[".csv"] = ("time,volts\n" + "".join(f"{a:.8f},{b:.6f}\n" for a, b in zip(t, rec.samples, strict=True))).encode()
    return out


VALID = _valid_files()


def _read_only_our_errors(data: bytes, suffix: str) -> None:
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / f"f{suffix}"
        p.write_bytes(data)
        try:
            rec = tio.read(p)
        except TrackaccelError as exc:
            assert "\n" not in str(exc)
        else:
            assert isinstance(rec, Record) and rec.n >= 1 and np.all(np.isfinite(rec.samples))


@SETTINGS
@given(data=st.binary(max_size=600), suffix=st.sampled_from(SUFFIXES))
def test_random_bytes(data, suffix):
    _read_only_our_errors(data, suffix)


@SETTINGS
@given(data=st.text(alphabet="0123456789.-+eE, \t\n;%#natifNAx", max_size=400), suffix=st.sampled_from([".txt", ".csv", ""]))
def test_random_numeric_looking_text(data, suffix):
    _read_only_our_errors(data.encode(), suffix)


@SETTINGS
@given(kind=st.sampled_from(sorted(VALID)), frac=st.floats(0.0, 1.0))
def test_truncated_valid_files(kind, frac):
    blob = VALID[kind]
    _read_only_our_errors(blob[: int(len(blob) * frac)], ".mat" if kind == ".mat4" else kind)


@SETTINGS
@given(
    kind=st.sampled_from(sorted(VALID)),
    edits=st.lists(st.tuples(st.floats(0.0, 1.0, exclude_max=True), st.binary(min_size=1, max_size=4)), min_size=1, max_size=6),
)
def test_mangled_valid_files(kind, edits):
    blob = bytearray(VALID[kind])
    for pos, new in edits:
        i = int(pos * len(blob))
        blob[i : i + len(new)] = new
    _read_only_our_errors(bytes(blob), ".mat" if kind == ".mat4" else kind)
