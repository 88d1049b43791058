"""``trackaccel process``: a record -> displacement [mm] by double integration (thesis 4.9)."""

from __future__ import annotations

import re

import click

from trackaccel.cli._common import emit, json_option
from trackaccel.errors import ParameterError


def parse_window(text: str | None, fs: float) -> tuple[int, int] | None:
    """``FROM:TO`` in samples, or in seconds with an ``s`` suffix (``0.25s:0.5s``)."""
    if text is None:
        return None
    parts = text.split(":")
    if len(parts) != 2:
        raise ParameterError(f"--window takes FROM:TO (samples, or seconds with 's'), got {text!r}")
    out = []
    for part in parts:
        s = part.strip().lower()
        m = re.fullmatch(r"([-+]?(?:\d+\.?\d*|\.\d+)(?:e[-+]?\d+)?)(s?)", s)
        if not m:
            raise ParameterError(f"--window {text!r}: {part!r} is not a number of samples or seconds")
        val, sec = float(m.group(1)), m.group(2) == "s"
        if sec:
            out.append(int(round(val * fs)))
        else:
            if val != int(val):
                raise ParameterError(f"--window {text!r}: samples must be whole numbers (add 's' for seconds)")
            out.append(int(val))
    return out[0], out[1]


@click.command("process")
@click.argument("file", type=click.Path(dir_okay=False, path_type=str))
@click.option("--factor", type=float, default=None, help="Calibration factor [m/s^2 per V].")
@click.option("--calibration", "calibration_path", type=click.Path(dir_okay=False, path_type=str), default=None,
              help="JSON written by 'trackaccel calibrate --out'.")
@click.option("--window", "window", default=None, metavar="FROM:TO",
              help="Section of interest in SAMPLES from the start of the record (tails included), "
                   "e.g. 3500:10000; or seconds with an 's' suffix, e.g. 0.1s:0.3s. Default: all.")
@click.option("--highpass", "highpass_hz", type=float, default=None, help="High-pass corner [Hz]; 0 = off (thesis: 15).")
@click.option("--taper", type=int, default=None, help="Hann taper length [samples], split over both ends (thesis: 2000).")
@click.option("--pad", type=int, default=None, help="Minimum zeros on each side [samples] before the power-of-two FFT (default 2000).")
@click.option("--method", default=None, help="Integration method: fft (thesis) or time (cumulative trapezoid).")
@click.option("--preset", default=None, help="Named parameter set (default 'thesis'; 'time-domain').")
@click.option("--polarity", type=click.Choice(["1", "-1"]), default="1", show_default=True,
              help="-1 if the accelerometer's positive axis points down.")
@click.option("--fs", type=float, default=None, help="Sample rate [Hz] if the file has no time column (default 32000).")
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False, path_type=str), default=None,
              help="Write the displacement graph (thesis Fig 4.19) as PNG.")
@click.option("--stages-plot", "stages_path", type=click.Path(dir_okay=False, path_type=str), default=None,
              help="Write the stage figure (raw, acceleration, window, spectrum, displacement).")
@click.option("--out", "out_path", type=click.Path(dir_okay=False, path_type=str), default=None,
              help="Write the displacement record [m] as Parquet (with its history).")
@json_option
def process(file, factor, calibration_path, window, highpass_hz, taper, pad, method, preset, polarity, fs,
            plot_path, stages_path, out_path, as_json) -> None:
    """Displacement of a sleeper/rail record by FFT double integration (thesis 4.9).

    Volts are scaled by the calibration factor (--factor, or --calibration from 'trackaccel
    calibrate --out'); a record already in m/s^2 needs neither. The chain (preset 'thesis'):
    end-point line removed, window of ones with a 2000-point Hann split over its ends, zeros to a
    power of two, FFT, DC removed, division by -(2 pi f)^2, inverse FFT, zero-phase 4th-order
    Butterworth high-pass at 15 Hz (-6 dB at the corner). Prints the largest downward and upward
    excursions over the flat part of the window [mm]; displacement is positive up.

    \b
    Examples:
      trackaccel process raw/records/R97Z.txt --factor 1925 --plot r97z.png
      trackaccel process store/R97Z.parquet --calibration cal85.json --window 3500:10000 --json
      trackaccel process R97Z.txt --factor 1925 --highpass 2 --taper 1000 --stages-plot s.png
      trackaccel process R97Z.txt --factor 1925 --method time
    """
    from trackaccel.io import read, write_parquet
    from trackaccel.signal.calibrate import CalibrationResult
    from trackaccel.signal.integrate import displacement

    if factor is not None and calibration_path is not None:
        raise ParameterError("give either --factor or --calibration, not both")
    cal_source = None
    if calibration_path is not None:
        cal = CalibrationResult.load_json(calibration_path)
        factor = cal.calibration_factor
        cal_source = calibration_path
    rec = read(file, fs=fs)
    win = parse_window(window, rec.fs)
    res = displacement(
        rec,
        method,
        preset=preset,
        factor=factor,
        window=win,
        polarity=int(polarity),
        keep_stages=stages_path is not None,
        highpass_hz=highpass_hz,
        taper=taper,
        pad=pad,
    )
    if plot_path:
        from trackaccel.plots.signal import displacement_figure, save_figure

        save_figure(displacement_figure(res), plot_path)
    if stages_path:
        from trackaccel.plots.signal import save_figure, stages_figure

        save_figure(stages_figure(res), stages_path)
    if out_path:
        write_parquet(res.record, out_path)
    d = res.to_dict()
    d["input"] = file
    d["calibration_file"] = cal_source
    from trackaccel.provenance import provenance

    d["provenance"] = provenance([file] + ([cal_source] if cal_source else []), res.params, res.record.history_dicts())

    def text() -> str:
        p = res.params
        lines = [
            f"record              {file}  ({res.record.n} samples at {res.record.fs:g} Hz)",
            f"method              {res.method} (preset {res.preset}), window {res.window[0]}:{res.window[1]} samples, "
            f"high-pass {p.get('highpass_hz', 0):g} Hz, taper {p.get('taper')}, pad {p.get('pad')}",
            f"peak down           {res.peak_down_mm:.3f} mm at {d['t_peak_down_s']:.4f} s",
            f"peak up             {res.peak_up_mm:.3f} mm at {d['t_peak_up_s']:.4f} s",
            f"peak displacement   {res.peak_displacement_mm:.3f} mm ({res.peaks.direction})",
        ]
        for label, path in (("plot", plot_path), ("stages plot", stages_path), ("displacement", out_path)):
            if path:
                lines.append(f"wrote {label:<13} {path}")
        return "\n".join(lines)

    emit(d, as_json, text)
