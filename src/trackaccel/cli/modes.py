"""``trackaccel modes``: natural frequencies and mode shapes of the model (thesis 5.3-5.5)."""

from __future__ import annotations

import dataclasses
from typing import Any, cast

import click

from trackaccel.cli._common import emit, json_option
from trackaccel.errors import ParameterError
from trackaccel.fsutil import atomic_path
from trackaccel.io.params import load_params
from trackaccel.model.modal import frequency_vs_sleepers
from trackaccel.model.modal import modes as compute_modes
from trackaccel.model.params import default_params
from trackaccel.model.sections import SleeperInertia
from trackaccel.plots.modal import plot_frequency_vs_sleepers, plot_mode_shape


def _parse_sweep(text: str) -> list[int]:
    """``20:28`` (inclusive) or ``20,22,24``."""
    try:
        if ":" in text:
            a, b = (int(p) for p in text.split(":", 1))
            counts = list(range(a, b + 1))
        else:
            counts = [int(p) for p in text.split(",") if p.strip()]
    except ValueError:
        raise ParameterError(f"--sweep takes FIRST:LAST or a comma list of sleeper counts, got {text!r}") from None
    if not counts:
        raise ParameterError(f"--sweep {text!r}: no sleeper counts")
    return counts


def _text(res: Any, vehicle: str, sweep: Any | None, out: dict | None = None) -> str:
    lines = []
    if res.component == "sleeper":
        lines.append("free sleeper (3 nodes, 4 DOFs, free-free), thesis section 5.4")
        if out is not None:
            lines.append(f"centre rotary inertia {out['sleeper_centre_inertia_kg_m2']:.4g} kg m^2 "
                         f"({out['sleeper_inertia']})")
    else:
        lines.append(
            f"track + vehicle '{vehicle}': {res.n_sleepers} sleepers ({res.n_bays} bays), "
            f"{len(res.dof_labels)} DOFs, linear Hertz contact {res.k_contact / 1e9:.3f} GN/m per wheel, "
            "body bounce and roll free (thesis section 5.3)")
    lines.append(f"{'mode':>4}  {'f [Hz]':>10}  label")
    for i, (f, lab) in enumerate(zip(res.frequencies_hz, res.labels, strict=True)):
        lines.append(f"{i + 1:>4}  {f:>10.3f}  {lab}")
    if sweep is not None:
        lines.append("")
        lines.append("frequency [Hz] against sleepers (Table 5.1): one row per model, one column per mode")
        head = "sleepers bays " + " ".join(f"{j + 1:>8}" for j in range(sweep.frequencies_hz.shape[1]))
        lines.append(head)
        for n, row in zip(sweep.n_sleepers, sweep.frequencies_hz, strict=True):
            lines.append(f"{n:>8} {n + 1:>4} " + " ".join(f"{v:>8.2f}" for v in row))
    return "\n".join(lines)


@click.command("modes")
@click.option("--component", type=click.Choice(["system", "sleeper"]), default="system", show_default=True,
              help="The track and vehicle together, or one free sleeper.")
@click.option("--sleepers", "n_sleepers", type=int, default=None, metavar="N",
              help="Sleepers in the track model (default 23, i.e. 24 bays; bays = sleepers + 1).")
@click.option("--vehicle", default="aqmh4228", show_default=True, metavar="NAME",
              help="Vehicle preset: gm, aqmh4228, aqmh4247-empty, aqmh4247-14t, aqmh4247-21t, br.")
@click.option("--params", "params_file", type=click.Path(dir_okay=False, path_type=str), default=None,
              help="TOML parameter file (full or partial); its values override the preset's.")
@click.option("--kb", type=float, default=None, metavar="N_PER_M",
              help="Ballast stiffness per sleeper end [N/m] (default 35e6; TREIG4 used 17e6).")
@click.option("--sleeper-inertia", "sleeper_inertia", type=click.Choice(["treig4", "trckv033", "slender-rod"]),
              default=None,
              help="Form of the sleeper centre node's rotary inertia: treig4 = 0.25 ms sl^2/12 (default; "
                   "reproduces the thesis's free-sleeper modes), trckv033 = 3/8 ms sl^2/12, slender-rod = "
                   "(ms/4)(2 sl/3)^2/12 (section 3.2.6). Overrides the --params file.")
@click.option("--n-modes", "n_modes", type=int, default=None, metavar="K",
              help="Report only the lowest K modes (default: all).")
@click.option("--sweep", "sweep", default=None, metavar="FIRST:LAST",
              help="Also compute the lowest modes for each sleeper count, e.g. 20:28 (Table 5.1).")
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False, path_type=str), default=None,
              help="Write a PNG: the shape of --mode I (or, with --sweep, frequency against sleepers).")
@click.option("--mode", "mode", type=int, default=None, metavar="I",
              help="Mode to plot, numbered from 1 as in the thesis (default: 1; the first bending mode "
                   "for the free sleeper).")
@json_option
def modes(
    component: str,
    n_sleepers: int | None,
    vehicle: str,
    params_file: str | None,
    kb: float | None,
    sleeper_inertia: str | None,
    n_modes: int | None,
    sweep: str | None,
    plot_path: str | None,
    mode: int | None,
    as_json: bool,
) -> None:
    """Undamped natural frequencies and mode shapes of the track/vehicle model (thesis 5.3-5.5).

    The system is the two-rail track with flexible sleepers and the half vehicle standing on it,
    the bogie centred, each wheel on a linear spring of the Hertz tangent stiffness at its static
    load, the body's bounce and roll free (they are frozen only in time runs). Every mode is
    labelled by the group of degrees of freedom holding most of its kinetic energy: body bounce,
    body roll, bogie bounce/pitch/roll, sideframe ..., track forced (wheels riding on the track),
    track free, sleeper bending, rail pinned-pinned; symmetric/antisymmetric tells whether the
    two rails move together. The free sleeper has two rigid-body modes (0 Hz) and its symmetric
    and antisymmetric bending modes.

    \b
    Examples:
      trackaccel modes                                  # AQMH 4228, 24 bays (the thesis's case)
      trackaccel modes --n-modes 11 --json              # the 11 modes of Appendix 2
      trackaccel modes --component sleeper              # Table 5.2: the free sleeper
      trackaccel modes --component sleeper --sleeper-inertia slender-rod   # another printed form
      trackaccel modes --component sleeper --plot sleeper.png --mode 3
      trackaccel modes --vehicle aqmh4247-21t --sleepers 27 --n-modes 12
      trackaccel modes --n-modes 11 --sweep 20:28 --plot sweep.png    # Table 5.1
      trackaccel modes --kb 17e6 --plot mode6.png --mode 6

    With --json the object holds frequencies_hz (ascending) and labels (one per mode),
    energy_groups and energy_shares, n_sleepers, n_bays, k_contact_n_per_m, wheel_x_m,
    sleeper_inertia and sleeper_centre_inertia_kg_m2, the parameters and the provenance (and,
    with --sweep, a "sweep" object).
    """
    if n_modes is not None and n_modes < 1:
        raise ParameterError(f"--n-modes must be at least 1, got {n_modes}")
    if component == "sleeper" and (n_sleepers is not None or sweep):
        raise click.UsageError("--sleepers and --sweep apply to --component system only")
    counts = _parse_sweep(sweep) if sweep else None
    params = default_params(vehicle)
    if params_file:
        params = load_params(params_file, base=params)
    if kb is not None:
        try:
            params = params.replace(track=dataclasses.replace(params.track, kb=kb))
        except ParameterError as err:
            raise ParameterError(f"--kb: {err}") from None
    if sleeper_inertia is not None:
        params = params.replace(track=dataclasses.replace(params.track, sleeper_inertia=cast(SleeperInertia, sleeper_inertia), Js=None))  # click.Choice checked it
    res = compute_modes(params, component=component, n_sleepers=n_sleepers, n_modes=n_modes)
    sw = None
    if counts is not None:
        sw = frequency_vs_sleepers(params, counts, n_modes=n_modes or 11, show_progress=True)
    out = res.to_dict()
    out["vehicle"] = params.vehicle.name
    out["sleeper_inertia"] = params.track.sleeper_inertia if params.track.Js is None else "explicit Js"
    out["sleeper_centre_inertia_kg_m2"] = params.track.J_centre
    if sw is not None:
        d = sw.to_dict()
        d.pop("parameters", None)
        d.pop("provenance", None)
        out["sweep"] = d
    if plot_path:
        if sw is not None and mode is None:
            fig = plot_frequency_vs_sleepers(sw)
        else:
            if mode is None:
                first_elastic = next((i for i, f in enumerate(res.frequencies_hz) if f > 0), 0)
                idx = first_elastic if component == "sleeper" else 0
            else:
                if not 1 <= mode <= res.n_modes:
                    raise ParameterError(f"--mode must be 1..{res.n_modes}, got {mode}")
                idx = mode - 1
            fig = plot_mode_shape(res, idx)
            out["mode_plotted"] = idx + 1
        with atomic_path(plot_path) as tmp:
            fig.savefig(tmp, format="png", dpi=110)
        out["plot"] = plot_path
    emit(out, as_json, lambda: _text(res, params.vehicle.name, sw, out))
