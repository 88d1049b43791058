"""Where the lean (in-place, blocked) paths start (docs/reliability.md, "Memory, measured"): a 60 s
record at 32 kHz takes them (its memory above the libraries then scales as a 10-minute record's),
and every committed record stays below them (numpy's whole-array routes: their results keep
their bits, and short records their speed)."""

from __future__ import annotations

import pytest

from trackaccel.io import read
from trackaccel.signal import double_integration as di
from trackaccel.signal import noise as nz
from trackaccel.signal.fft_inplace import factor_shape
from trackaccel.signal.window import padded_length

FS = 32000.0
PAD = 2000  # the presets' default pad (fft-5hz, thesis)


def test_a_60_second_record_takes_the_lean_paths():
    n = int(60 * FS)
    assert padded_length(n, PAD) >= di.LEAN_MIN_NFFT
    assert n >= nz.LEAN_MIN_SAMPLES
    assert n % 2 == 0 and factor_shape(n // 2) is not None  # the surrogates' in-place transform applies


@pytest.mark.parametrize("name", ["recordings/R81.txt", "recordings/R94.txt", "records/R97Z.txt",
                                  "records/R115B.mat", "records/R85_tone.txt"])
def test_committed_records_stay_on_the_whole_array_paths(repo_root, name):
    n = read(repo_root / "raw" / name).samples.size
    assert padded_length(n, PAD) < di.LEAN_MIN_NFFT
    assert n < nz.LEAN_MIN_SAMPLES
