"""``trackaccel process``: a record -> displacement [mm] by double integration (thesis 4.9).

The command maps its flags to a :class:`~trackaccel.estimate.context.RecordContext` (the
user's ``--vehicle``, ``--speed``, ``--site`` ... on top of the catalog run's, if the record has
one) and calls :func:`trackaccel.estimate.process_record`, which chooses the method: with context
the whole-record model fit (``model-fit``), without it the context-free route, reported with its
noise and a caveat (docs/accuracy.md). ``--preset thesis`` reproduces the thesis's steps.
"""

from __future__ import annotations

import logging
import re

import click

from trackaccel.cli._common import emit, json_option
from trackaccel.errors import ParameterError, TrackaccelError
from trackaccel.estimate.context import RecordContext, user_context
from trackaccel.estimate.methods import resolve_params
from trackaccel.estimate.process import process_record
from trackaccel.io import read, write_parquet
from trackaccel.io.calibration import load_calibration
from trackaccel.provenance import provenance
from trackaccel.signal.integrate import to_acceleration

log = logging.getLogger("trackaccel")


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



def run_context(rec, run: int | None = None, catalog: str | None = None, *,
                required: bool = False) -> tuple[RecordContext | None, str]:
    """The context of a record from the catalog, or None and why not.

    Parameters
    ----------
    rec : Record
        The record (its ``meta.run``, and ``meta.extra["letter"]`` for a single-window record).
    run : int, optional
        Run number (``--run``); default the record's own.
    catalog : path, optional
        Catalog folder (``--catalog``). Given, it must load: a missing or corrupt catalog is an
        error. Not given, the default catalog is used if it exists.
    required : bool
        Raise instead of returning None when the run cannot be used (``--run`` given).

    Returns
    -------
    (RecordContext or None, str)
        The context (:func:`trackaccel.estimate.context.catalog_context`) and a note on where it
        came from (or why there is none).

    References
    ----------
    Thesis 4.7 (windows), Table 4.8 (bogie centres); docs/accuracy.md.
    """
    run = rec.meta.run if run is None else int(run)
    if run is None and catalog is None:
        return None, "the record names no run"
    # imported here (docs/architecture.md, "Imports"): the catalog loads polars (~46 MB resident),
    # and a record that names no run, processed without --catalog, never reads it
    from trackaccel.catalog import load_catalog, resolve_catalog_path
    from trackaccel.estimate.catalog_context import catalog_context

    if catalog is not None:
        cat = load_catalog(catalog)  # missing or corrupt: the error goes to the user
    else:
        if not resolve_catalog_path(None).is_dir():
            if required:
                raise ParameterError("no catalog folder found (raw/catalog or $TRACKACCEL_CATALOG); give --catalog DIR")
            return None, "no catalog"
        cat = load_catalog()
    if run is None:
        return None, "the record names no run (give --run N)"
    try:
        ctx, note = catalog_context(rec, cat, int(run))
    except TrackaccelError as err:
        if required:
            raise
        return None, f"run {run} gives no context ({err})"
    return ctx, note


@click.command("process")
@click.argument("file", type=click.Path(dir_okay=False, path_type=str))
@click.option("--factor", type=float, default=None, help="Calibration factor [m/s^2 per V].")
@click.option("--calibration", "calibration_path", type=click.Path(dir_okay=False, path_type=str), default=None,
              help="JSON written by 'trackaccel calibrate --out'.")
@click.option("--window", "window", default=None, metavar="FROM:TO",
              help="Section of interest in SAMPLES from the start of the record (tails included), "
                   "e.g. 3500:10000; or seconds with an 's' suffix, e.g. 0.1s:0.3s. Default: all. "
                   "With the model fit, the fit uses the whole record and the peaks are read in the window.")
@click.option("--highpass", "highpass_hz", type=float, default=None,
              help="High-pass corner [Hz] of the FFT methods; 0 = off (thesis: 15). Without --preset "
                   "it applies to the context-free fft-5hz preset.")
@click.option("--taper", type=int, default=None, help="Hann taper length [samples], split over both ends (thesis: 2000).")
@click.option("--pad", type=int, default=None, help="Minimum zeros on each side [samples] before the power-of-two FFT (default 2000).")
@click.option("--method", default=None, help="Integration method: fft, time, quiet, fft-inverse, model-fit.")
@click.option("--preset", default=None,
              help="Named parameter set: model-fit (default with run context), fft-5hz (default without), "
                   "thesis (the thesis's exact steps), time-domain, fft-low, quiet, fft-inverse.")
@click.option("--run", "run", type=int, default=None,
              help="Run number of the field log giving the context (bogies, speed, site) for the model "
                   "fit. Default: the record's own run number, if the catalog has it.")
@click.option("--catalog", "catalog_dir", type=click.Path(file_okay=False, path_type=str), default=None,
              help="Catalog folder (default raw/catalog, or $TRACKACCEL_CATALOG).")
@click.option("--polarity", type=click.Choice(["1", "-1"]), default="1", show_default=True,
              help="-1 if the accelerometer's positive axis points down.")
@click.option("--fs", type=float, default=None, help="Sample rate [Hz] if the file has no time column (default 32000).")
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False, path_type=str), default=None,
              help="Write the displacement graph (thesis Fig 4.19) as PNG.")
@click.option("--stages-plot", "stages_path", type=click.Path(dir_okay=False, path_type=str), default=None,
              help="Write the stage figure (raw, acceleration, window, spectrum, displacement).")
@click.option("--out", "out_path", type=click.Path(dir_okay=False, path_type=str), default=None,
              help="Write the displacement record [m] as Parquet (with its history).")
@click.option("--vehicle", "vehicles", multiple=True, metavar="NAME|CLASS|FILE.toml",
              help="A bogie that passes the sleeper, in passing order (repeat for each; NAME*N for N of them): "
                   "a preset (gm, aqmh4228, aqmh4247-empty, aqmh4247-14t, aqmh4247-21t, br), a bogie class "
                   "(primary, three-piece) with --axle-load/--axle-spacing, or a TOML file with a [vehicle] "
                   "table. The model's vehicle is one bogie: a wagon is two.")
@click.option("--axle-load", "axle_loads", type=float, multiple=True, metavar="T",
              help="Axle load [t] of the vehicles (once for all, or once per --vehicle).")
@click.option("--axle-spacing", "axle_spacings", type=float, multiple=True, metavar="M",
              help="Axle spacing [m] of the vehicles (once for all, or once per --vehicle).")
@click.option("--speed", "speed_kmh", type=float, default=None, metavar="KMH",
              help="Train speed [km/h] as logged; the fit searches +/-8 % around it and reports the speed it used.")
@click.option("--site", "site", type=click.IntRange(1, 4), default=None,
              help="Site 1-4: its rail defect profile and fitted ballast stiffness (thesis 4.5, 4.11.6).")
@click.option("--defect", "defect", default=None, metavar="NAME|FILE",
              help="Rail-surface defect of the model: none, corrugation, site1, site2, site4, or a profile CSV.")
@click.option("--kb", "kb_n_per_m", type=float, default=None, metavar="N_PER_M",
              help="Known ballast stiffness per sleeper end [N/m]: the centre of the fit's stiffness prior.")
@click.option("--params", "params_file", type=click.Path(dir_okay=False, path_type=str), default=None,
              help="Track parameters (TOML, e.g. written by 'trackaccel fit --out') for the model's templates.")
@click.option("--sensor-highpass", "sensor_highpass", default=None, metavar="HZ[:ORDER]",
              help="The accelerometer/amplifier's own low-frequency roll-off (Butterworth; default 1:2, "
                   "0 = none), used wherever a method undoes or models it.")
@json_option
def process(file, factor, calibration_path, window, highpass_hz, taper, pad, method, preset, run, catalog_dir,
            polarity, fs, plot_path, stages_path, out_path, vehicles, axle_loads, axle_spacings, speed_kmh, site,
            defect, kb_n_per_m, params_file, sensor_highpass, as_json) -> None:
    """Displacement of a sleeper/rail record [mm] and its peaks, with an uncertainty interval.

    Volts are scaled by the calibration factor (--factor, or --calibration from 'trackaccel
    calibrate --out'); a record already in m/s^2 needs neither. Displacement is positive up.

    Which method (docs/accuracy.md, measured on synthetic 1990-chain recordings):

    \b
    * with context, the model fit (preset model-fit): the bundled model's sleeper response for
      each bogie, fitted to the acceleration in 2-30 Hz over the whole record (stiffness, load
      scales, passing times, and the speed within +/-8 % of the given one); displacement read
      off the fitted model. The context comes from the user (--vehicle and --speed, with
      --site, or --defect and --kb/--params) or from the catalog (the record's run number, or
      --run N: every bogie of that day's consist at the run's speed and site); the user's
      values replace the catalog's. Each --vehicle is one bogie (the model's vehicle is half a
      vehicle on one bogie); where it passes is found in the record. Error on catalog runs:
      bias +4 %, MARE 7 %; on single-pass records with the user's vehicle, speed and site MARE
    4.5 % (docs/accuracy.md, "With user context").
    * without context: the context-free route, chosen from the record's own noise; it reports
      the noise (noise, noise_floor_mm) and a caveat (stderr, one line, and in the JSON).
    * --preset thesis: the thesis's steps exactly (end-point line removed, 2000-point Hann
      taper, zeros to a power of two, FFT, DC and first bin removed, division by -(2 pi f)^2,
      inverse FFT, zero-phase 4th-order Butterworth high-pass at 15 Hz). Keeps about a fifth of
      the true peak (bias -83 %).

    Prints the largest downward and upward excursions [mm] and the 95 % interval of the true
    downward peak: for the model fit its own uncertainty (the record's noise through the fit)
    combined with the model error; otherwise the method's measured error quantiles.

    --json prints peak_down_mm, peak_up_mm, peak_displacement_mm, peak_interval_mm, interval,
    fs_hz, n_samples, method, preset, parameters, caveat (null for a model fit within its
    study), context (what was used), speed_kmh (the speed the fit used), fit (stiffness and
    load scales), noise and noise_floor_mm (context-free route), provenance.

    \b
    Examples:
      trackaccel process raw/recordings/R81.txt --factor 1930.7          # model fit (run 81)
      trackaccel process mine.txt --factor 1925 --vehicle aqmh4228 --speed 100 --site 1 --json
      trackaccel process mine.txt --factor 1925 --vehicle primary --axle-load 18 --axle-spacing 2.0 \\
          --speed 80 --defect none --kb 25e6 --sensor-highpass 0.5:1
      trackaccel process mine.txt --factor 1925 --vehicle gm*2 --speed 95 --params fitted.toml
      trackaccel process rec.txt --factor 1925 --run 97 --catalog raw/catalog --json
      trackaccel process raw/records/R97Z.txt --factor 1925 --preset thesis --plot r97z.png
      trackaccel process store/R97Z.parquet --calibration cal85.json --window 3500:10000 --json
      trackaccel process R115B.mat --factor 1925 --highpass 2 --taper 1000 --stages-plot s.png
      trackaccel process R97Z.txt --factor 1925 --method time
    """
    if factor is not None and calibration_path is not None:
        raise ParameterError("give either --factor or --calibration, not both")
    cal_source = None
    if calibration_path is not None:
        cal = load_calibration(calibration_path)
        factor = cal.calibration_factor
        cal_source = calibration_path
    rec = read(file, fs=fs)
    win = parse_window(window, rec.fs)
    fft = {"highpass_hz": highpass_hz, "taper": taper, "pad": pad}
    given_fft = {k: v for k, v in fft.items() if v is not None}
    if method is None and preset is None:
        wants_fit = not given_fft
    else:
        wants_fit = resolve_params(method, preset)[0] == "model-fit"
    base, note = None, ""
    if wants_fit:
        named_run = run is not None
        base, note = run_context(rec, run, catalog_dir, required=named_run)
    elif catalog_dir is not None:  # asked for: it must load even when no fit uses it
        from trackaccel.catalog import load_catalog  # only with --catalog (see run_context)

        load_catalog(catalog_dir)
    try:
        ctx = user_context(vehicles=vehicles, axle_load_t=axle_loads, axle_spacing_m=axle_spacings,
                           speed_kmh=speed_kmh, site=site, defect=defect, kb_n_per_m=kb_n_per_m,
                           params_file=params_file, sensor_highpass=sensor_highpass, base=base)
    except ParameterError as err:
        raise ParameterError(_flag_names(str(err))) from None
    if ctx is not base:
        note = f"{note} + user" if base is not None else "user context"
    if factor is not None and rec.units == "V" and stages_path is None:
        # scaled here, so that the volts are let go before the work: a long record then holds one
        # copy of itself, not two (issue 11). process_record sees the scale step with this factor
        # and reports the same numbers (the stage figure, which shows the volts, keeps them)
        rec = to_acceleration(rec, factor)
    res = process_record(rec, context=ctx, method=method, preset=preset, factor=factor, window=win,
                         polarity=int(polarity), keep_stages=stages_path is not None, note=note, **given_fft)
    if res.caveat and (method is None and preset is None):
        click.echo(f"trackaccel: {file}: {res.caveat}", err=True)
    if plot_path:
        # matplotlib is imported only when a figure is asked for
        from trackaccel.plots.signal import displacement_figure, save_figure

        save_figure(displacement_figure(res.result), plot_path)
    if stages_path:
        # matplotlib is imported only when a figure is asked for
        from trackaccel.plots.signal import save_figure, stages_figure

        save_figure(stages_figure(res.result), stages_path)
    if out_path:
        write_parquet(res.record, out_path)
    d = res.to_dict()
    d["input"] = file
    d["calibration_file"] = cal_source
    extra_inputs = [p for p in (cal_source, params_file) if p]
    extra_inputs += [v for v in vehicles if str(v).lower().endswith(".toml")]
    d["provenance"] = provenance([file, *extra_inputs], res.result.params, res.record.history_dicts())
    interval = d["peak_interval_mm"]

    def text() -> str:
        r = res.result
        p = r.params
        if r.method == "model-fit" and r.fit:
            f = r.fit
            how = (f"fit over the whole record ({res.note}); kb {f['kb_fit_n_per_m'] / 1e6:.1f} MN/m, "
                   f"speed {f.get('speed_kmh', float('nan')):.1f} km/h, load scales "
                   f"{', '.join(f'{x:.2f}' for x in f.get('load_scales', []))}")
        elif res.context_free is not None:
            how = f"context-free: {res.context_free.get('reason')}"
        else:
            how = f"high-pass {p.get('highpass_hz', 0):g} Hz, taper {p.get('taper')}, pad {p.get('pad')}"
        lines = [
            f"record              {file}  ({r.record.n} samples at {r.record.fs:g} Hz)",
            f"method              {r.method} (preset {r.preset}), window {r.window[0]}:{r.window[1]} samples, "
            f"{how}",
            f"peak down           {r.peak_down_mm:.3f} mm at {d['t_peak_down_s']:.4f} s",
            f"peak up             {r.peak_up_mm:.3f} mm at {d['t_peak_up_s']:.4f} s",
            f"peak displacement   {r.peak_displacement_mm:.3f} mm ({r.peaks.direction})",
        ]
        if interval is not None:
            lines.append(f"true peak down in   {interval[0]:.3f} - {interval[1]:.3f} mm (95 %)")
        if res.noise_floor_mm is not None:
            lines.append(f"noise floor         {res.noise_floor_mm:.3f} mm")
        if res.caveat:
            lines.append(f"caveat              {res.caveat}")
        for label, path in (("plot", plot_path), ("stages plot", stages_path), ("displacement", out_path)):
            if path:
                lines.append(f"wrote {label:<13} {path}")
        return "\n".join(lines)

    emit(d, as_json, text)


#: Library parameter names -> the command's flags (library errors speak of parameters).
_FLAGS = {"vehicle ": "--vehicle ", "axle_load": "--axle-load", "axle_spacing": "--axle-spacing",
          "sensor_highpass": "--sensor-highpass", "defect ": "--defect "}


def _flag_names(msg: str) -> str:
    for k, v in _FLAGS.items():
        if msg.startswith(k) or f" {k}" in msg:
            msg = msg.replace(k, v, 1)
    return msg
