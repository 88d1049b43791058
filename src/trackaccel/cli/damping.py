"""``trackaccel damping``: track damping from a free vibration (thesis 4.11.5)."""

from __future__ import annotations

import math
from typing import Any

import click

from trackaccel.cli._common import emit, json_option
from trackaccel.errors import ParameterError
from trackaccel.fsutil import atomic_path
from trackaccel.io import read
from trackaccel.plots.damping import plot_damping
from trackaccel.provenance import provenance
from trackaccel.signal import damping as dm


def _parse_pair(text: str) -> tuple[float, float]:
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 2:
        raise ParameterError(f"--peaks takes X0,XN (two numbers separated by a comma), got {text!r}")
    try:
        x0, xn = float(parts[0]), float(parts[1])
    except ValueError:
        raise ParameterError(f"--peaks {text!r}: X0 and XN must be numbers") from None
    if not (math.isfinite(x0) and math.isfinite(xn)):
        raise ParameterError(f"--peaks {text!r}: X0 and XN must be finite")
    return x0, xn


def _text(res: Any, source: str | None) -> str:
    lines = []
    if source:
        lines.append(f"record            {source}")
    if res.stretch is not None:
        st = res.stretch
        lines.append(
            f"free vibration    {st.start_s:.4f} - {st.end_s:.4f} s  ({st.n_peaks} peaks, SNR {st.snr:.0f})"
        )
    for s in res.series:
        lines.append(
            f"{s.sign:<6} series     x0 = {s.x0:.4g}, x{s.n_cycles} = {s.xn:.4g}: "
            f"delta = {s.log_decrement:.4f}, zeta = {100 * s.damping_ratio:.2f} %, "
            f"thesis {100 * s.thesis_decrement:.1f} %"
        )
    lines.append(f"log decrement     {res.log_decrement:.4f} per cycle (natural log, over {res.n_cycles} cycles)")
    lines.append(f"damping ratio     {100 * res.damping_ratio:.2f} % of critical  (zeta = delta/sqrt(4 pi^2 + delta^2))")
    if res.fit is not None:
        lines.append(
            f"fit               zeta = {100 * res.fit.damping_ratio:.2f} ± {100 * res.fit.damping_ratio_sd:.2f} % "
            f"(1 sd), f_d = {res.fit.frequency_hz:.2f} ± {res.fit.frequency_sd_hz:.2f} Hz"
        )
    if res.frequency_hz is not None:
        lines.append(f"damped frequency  {res.frequency_hz:.2f} Hz")
    lines.append(
        f"thesis decrement  {res.thesis_decrement_percent:.1f} %  ((1/n) log10(x0/xn), the thesis's convention, "
        "read there as % of critical; not a damping ratio)"
    )
    if res.equivalent_damping_n_s_per_m is not None:
        lines.append(
            f"damping constant  {res.equivalent_damping_n_s_per_m / 1e3:.2f} kN s/m  "
            f"(c = zeta 2 sqrt(k m), k = {res.k_n_per_m:g} N/m, m = {res.m_kg:g} kg)"
        )
    return "\n".join(lines)


@click.command("damping")
@click.argument("file", required=False, type=click.Path(dir_okay=False, path_type=str))
@click.option("--start", type=float, default=None, help="Start of a given free-vibration stretch [s, record time].")
@click.option("--end", type=float, default=None, help="End of the stretch [s].")
@click.option("--cycles", "n_cycles", type=int, default=None,
              help="Cycles n between x0 and xn (default: all above the noise, for a record; 2 for --peaks).")
@click.option("--fs", type=float, default=None, help="Sample rate [Hz] if the file has no time column (default 32000).")
@click.option("--k", "k", type=float, default=None, metavar="N_PER_M", help="Stiffness for the damping constant [N/m].")
@click.option("--m", "m", type=float, default=None, metavar="KG", help="Vibrating mass for the damping constant [kg].")
@click.option("--peaks", "peaks", multiple=True, metavar="X0,XN",
              help="Peaks instead of a record: first peak and the peak n cycles later. Repeat for the upper and lower series.")
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False, path_type=str), default=None,
              help="Write a PNG of the stretch, its peaks and the fitted envelope.")
@json_option
def damping(
    file: str | None,
    start: float | None,
    end: float | None,
    n_cycles: int | None,
    fs: float | None,
    k: float | None,
    m: float | None,
    peaks: tuple[str, ...],
    plot_path: str | None,
    as_json: bool,
) -> None:
    """Track damping from a free vibration by the logarithmic decrement (thesis 4.11.5).

    Finds a free-vibration stretch in FILE (a decaying oscillation not driven by a wheel: after
    the last bogie or a wheel lift-off), or takes the one given by --start/--end, picks the upper
    and lower peaks, and reports the standard logarithmic decrement delta = (1/n) ln(x0/xn), the
    damping ratio zeta = delta / sqrt(4 pi^2 + delta^2), the damped frequency, a least-squares
    fit of a decaying sinusoid with its uncertainty, and, labelled apart, the thesis's
    (1/n) log10(x0/xn), which the thesis read as a fraction of critical damping.

    \b
    Examples:
      trackaccel damping raw/records/R76.txt --plot r76-damping.png
      trackaccel damping R76.txt --start 0.512 --end 0.560 --cycles 2 --json
      trackaccel damping R76.txt --k 43e6 --m 174        # also c = zeta 2 sqrt(k m) [N s/m]
      trackaccel damping --peaks 0.0240,0.0101 --peaks=-0.0208,-0.0050 --cycles 2
                                                       # Table 4.5 (run 76), upper and lower

    With --json the object holds log_decrement, damping_ratio, thesis_decrement,
    frequency_hz (null for --peaks), n_cycles, the per-series values, the fit and the provenance.
    A record with no free vibration is an error (exit 2), never a number.
    """
    if peaks and file:
        raise click.UsageError("give either FILE or --peaks, not both")
    if peaks:
        for name, val in (("--start", start), ("--end", end), ("--fs", fs), ("--plot", plot_path)):
            if val is not None:
                raise click.UsageError(f"{name} needs a record FILE; it does not apply to --peaks")
        pairs = [_parse_pair(p) for p in peaks]
        res = dm.damping_from_peaks(pairs, 2 if n_cycles is None else n_cycles, k=k, m=m)
        out = res.to_dict()
        out["provenance"] = provenance([], res.params, [])
        emit(out, as_json, lambda: _text(res, None))
        return
    if file is None:
        raise click.UsageError("give a record FILE, or --peaks X0,XN --cycles N")

    rec = read(file, fs=fs)
    res = dm.analyse_record(rec, start=start, end=end, n_cycles=n_cycles, k=k, m=m)
    out = res.to_dict()
    out["source"] = file
    out["units"] = rec.units
    out["provenance"] = provenance([file], {kk: v for kk, v in res.params.items() if kk != "history"},
                                   rec.history_dicts() + [{"name": "damping", "params": {
                                       "start_s": start, "end_s": end, "n_cycles": n_cycles}}])
    if plot_path:
        fig = plot_damping(rec.samples, rec.fs, res, t0=rec.t0, units=rec.units,
                           title=None)
        with atomic_path(plot_path) as tmp:
            fig.savefig(tmp, format="png")
        out["plot"] = plot_path
    emit(out, as_json, lambda: _text(res, file))
