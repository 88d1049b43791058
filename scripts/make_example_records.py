#!/usr/bin/env python
"""Make the small example records shipped in ``raw/records/`` (deterministic, seeded).

    .venv/bin/python scripts/make_example_records.py            # writes raw/records/
    .venv/bin/python scripts/make_example_records.py --out DIR

What is made (each a stand-in until model-based recordings replace them):

* ``R85_tone.txt`` - the +/-1.414 V calibration tone as recorded on tape for run 85 (CTRAN text,
  0.25 s at 32 kHz, 1 kHz): peaks +0.7128 / -0.7542 V as in Table 4.2, white noise 3 mV RMS.
  ``trackaccel calibrate raw/records/R85_tone.txt --accelerometer-factor 0.9987`` gives ~1925.
* ``R97Z.txt`` - a sleeper record of run 97 (site 2, AQMH 4228, 110 km/h; CTRAN text, 0.6 s).
* ``R115B.mat`` - a sleeper record of run 115 (site 3, GM45 lead bogie, 100 km/h; MAT v5, N x 2
  ``accel`` matrix as the thesis's listings load it).

Sleeper records: the quasi-static deflection under each axle is the Zimmermann (beam on elastic
foundation) influence line ``w(x) = -w0 exp(-beta|x|) (cos beta x + sin beta|x|)`` summed over the
bogie's axles, ``x = v (t - t_axle)``; its acceleration is analytic,
``a = v^2 w''(x) = 2 w0 beta^2 v^2 exp(-beta|x|) (cos beta x - sin beta|x|)``. Added: band-limited
wheel/rail vibration (40-400 Hz, seeded) under the axles. Sensor chain: acceleration / factor
(1925 m/s^2 per V) -> first-order AC coupling at 0.5 Hz -> tape DC offset and white noise. The true
deflection peak (``truth_peak_down_mm``) is stored in the file's metadata (CTRAN comment line).

Everything is seeded (``numpy.random.default_rng(SEED + k)``), so the files are identical on
every run.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from scipy.signal import butter, lfilter, sosfiltfilt

from trackaccel.io import write_ctran, write_matlab
from trackaccel.record import ChannelMeta, Record

SEED = 1990
FS = 32000.0
FACTOR = 1925.0  # m/s^2 per V (Table 4.2, R85)


def tone(duration_s: float = 0.25, f_hz: float = 1000.0, vpos: float = 0.7128, vneg: float = -0.7542,
         noise_v: float = 0.003, seed: int = SEED) -> np.ndarray:
    """Recorded 1 V RMS tone [V] with the given peaks (offset = mean of peaks) and white noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(round(duration_s * FS))) / FS
    amp, off = 0.5 * (vpos - vneg), 0.5 * (vpos + vneg)
    return off + amp * np.sin(2 * np.pi * f_hz * t + 0.3) + rng.normal(0.0, noise_v, t.size)


def zimmermann(x: np.ndarray, w0: float, beta: float) -> tuple[np.ndarray, np.ndarray]:
    """Deflection [m] (negative down) and its second derivative in x [1/m] for one axle."""
    bx = beta * np.abs(x)
    e = np.exp(-bx)
    w = -w0 * e * (np.cos(bx) + np.sin(bx))
    w2 = 2.0 * w0 * beta**2 * e * (np.cos(bx) - np.sin(bx))
    return w, w2


def bogie_pass(duration_s: float, t_centre: float, speed_kmh: float, axle_spacing_m: float, n_axles: int,
               w0_m: float, beta_per_m: float, vib_ms2: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(displacement [m], acceleration [m/s^2]) of a sleeper as one bogie passes."""
    rng = np.random.default_rng(seed)
    n = int(round(duration_s * FS))
    t = np.arange(n) / FS
    v = speed_kmh / 3.6
    offsets = (np.arange(n_axles) - (n_axles - 1) / 2) * axle_spacing_m / v
    d = np.zeros(n)
    a = np.zeros(n)
    env = np.zeros(n)
    for dt in offsets:
        x = v * (t - t_centre - dt)
        w, w2 = zimmermann(x, w0_m, beta_per_m)
        d += w
        a += v**2 * w2
        env += np.exp(-((x * beta_per_m) ** 2))
    sos = butter(4, [40.0, 400.0], btype="bandpass", fs=FS, output="sos")
    vib = sosfiltfilt(sos, rng.normal(0.0, 1.0, n))
    vib *= vib_ms2 / np.std(vib)
    a = a + vib * env
    # its own displacement (exact for the band-limited part, by FFT of a zero-mean burst)
    spec = np.fft.rfft(vib * env)
    f = np.fft.rfftfreq(n, 1 / FS)
    spec[1:] /= -((2 * np.pi * f[1:]) ** 2)
    spec[0] = 0
    d = d + np.fft.irfft(spec, n)
    return d, a


def sensor_chain(acc: np.ndarray, seed: int, offset_v: float = 0.004, noise_v: float = 1e-4) -> np.ndarray:
    """Acceleration [m/s^2] -> recorded volts: / factor, AC coupling 0.5 Hz, offset, noise."""
    rng = np.random.default_rng(seed)
    volts = acc / FACTOR
    b, a = butter(1, 0.5, btype="highpass", fs=FS)
    volts = lfilter(b, a, volts)
    return volts + offset_v + rng.normal(0.0, noise_v, volts.size)


def make(out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    written = []
    tone_rec = Record(
        tone(), FS, meta=ChannelMeta(run=85, site=2, channel=16, position="S2 1 VRMS", tape="PG4", date="1990-11-13",
                                     extra={"kind": "calibration tone", "synthetic": True, "tone_hz": 1000.0}),
    )
    written.append(write_ctran(tone_rec, out / "R85_tone.txt", value_digits=6))

    runs = [
        # name, run, site, date, tape, vehicle, speed, centre [s], axle spacing, axles, w0, beta, vib, fmt
        ("R97Z", 97, 2, "1990-11-13", "PG4", "AQMH 4228", 110.0, 0.21, 1.753, 2, 1.2e-3, 1.0, 6.0, "txt"),
        ("R115B", 115, 3, "1990-11-15", "PG6", "GM45", 100.0, 0.39, 2.007, 3, 0.5e-3, 1.1, 4.0, "mat"),
    ]
    for k, (name, run, site, date, tape, veh, speed, tc, axs, nax, w0, beta, vib, fmt) in enumerate(runs):
        d, a = bogie_pass(0.6, tc, speed, axs, nax, w0, beta, vib, seed=SEED + 10 + k)
        volts = sensor_chain(a, seed=SEED + 20 + k)
        meta = ChannelMeta(
            run=run, site=site, channel=16, position=f"S{site} Sleeper", tape=tape, date=date,
            extra={"vehicle": veh, "speed_kmh": speed, "letter": name[len(f"R{run}"):], "synthetic": True,
                   "truth_peak_down_mm": round(float(-d.min() * 1000), 4), "factor_used": FACTOR,
                   "generator": "scripts/make_example_records.py (Zimmermann influence line)"},
        )
        rec = Record(volts, FS, meta=meta)
        path = out / f"{name}.{fmt}"
        written.append(write_ctran(rec, path, value_digits=6) if fmt == "txt" else write_matlab(rec, path))
    readme = out / "README.md"
    readme.write_text(
        "# Example records (synthetic)\n\n"
        "Made by `scripts/make_example_records.py` (deterministic, seeded); see its docstring for the\n"
        "signal model. Later issues add realistic model-based recordings.\n\n"
        "| file | what | format |\n|---|---|---|\n"
        "| `R85_tone.txt` | 1 V RMS tone, peaks +0.7128/-0.7542 V (Table 4.2 R85), 1 kHz, 0.25 s | CTRAN text |\n"
        "| `R97Z.txt` | sleeper, site 2, AQMH 4228 bogie at 110 km/h, 0.6 s | CTRAN text |\n"
        "| `R115B.mat` | sleeper, site 3, GM45 lead bogie at 100 km/h, 0.6 s | MAT v5, N x 2 `accel` |\n\n"
        "All at 32 000 Hz, volts; calibration factor 1925 m/s^2 per V.\n"
        "`trackaccel calibrate raw/records/R85_tone.txt --accelerometer-factor 0.9987 --out cal.json`,\n"
        "then `trackaccel process raw/records/R97Z.txt --calibration cal.json --plot r97z.png`.\n",
        encoding="utf-8",
    )
    written.append(readme)
    return written


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "raw" / "records")
    args = ap.parse_args()
    for p in make(args.out):
        print(f"{p}  {p.stat().st_size / 1024:.0f} KiB")


if __name__ == "__main__":
    main()
