"""``trackaccel simulate``: one run of the bundled vehicle/track model (thesis chapter 3)."""

from __future__ import annotations

from pathlib import Path

import click

from trackaccel.cli._common import emit, json_option
from trackaccel.errors import ParameterError
from trackaccel.fsutil import atomic_path

# trackaccel.io (pyarrow, pandas), trackaccel.model (numba; its parameter dataclasses alone take
# 0.3 s) and trackaccel.plots (matplotlib) are imported where they are used, so that
# `trackaccel simulate --help` loads none of them (python -X importtime: the same 334 modules as
# before imports moved to the top elsewhere).


def build_params(vehicle: str | None, speed: float | None, kb: float | None, defect: str | None,
                 direction: str | None, params_file: str | None, sleeper_inertia: str | None = None):
    """ModelParams from the command-line choices (the file first, then the flags override it)."""
    from trackaccel.io.defects import with_defect_file  # deferred: see the note at the top
    from trackaccel.io.params import load_params
    from trackaccel.model.params import ModelParams, default_params, vehicle_preset

    if params_file:
        p = load_params(params_file, base=ModelParams())
        if vehicle:
            p = p.replace(vehicle=vehicle_preset(vehicle))
    else:
        p = default_params(vehicle or "aqmh4228")
    if speed is not None:
        p = p.replace(run__speed_kmh=float(speed))
    if kb is not None:
        if not kb > 0:
            raise ParameterError(f"--kb: must be > 0 N/m, got {kb}")
        p = p.replace(track__kb=float(kb), track__kb_ends=())
    if defect is not None:
        p = p.replace(defect__name=defect)
    if direction is not None:
        if direction not in ("forward", "reverse"):
            raise ParameterError(f"--direction: must be 'forward' or 'reverse', got {direction!r}")
        p = p.replace(run__direction=direction)
    if sleeper_inertia is not None:
        p = p.replace(track__sleeper_inertia=sleeper_inertia, track__Js=None)
    return with_defect_file(p)  # a --defect FILE is read here, at the edge


@click.command("simulate")
@click.option("--vehicle", default=None, metavar="NAME",
              help="Vehicle preset: gm, aqmh4228, aqmh4247-empty, aqmh4247-14t, aqmh4247-21t, br "
                   "[default: aqmh4228, or the --params file's vehicle].")
@click.option("--speed", type=float, default=None, metavar="KMH", help="Speed [km/h] [default 110].")
@click.option("--kb", type=float, default=None, metavar="N_PER_M",
              help="Ballast stiffness per rail-seat [N/m], e.g. 35e6 (site 1), 17e6 (site 2), 43e6 (sites 3/4).")
@click.option("--defect", default=None, metavar="NAME|FILE",
              help="none, corrugation, site1, site2, site4, or a CSV file with columns x_m,depth_m "
                   "(metres, negative = dip, x relative to 12.2 bays) [default none].")
@click.option("--direction", default=None, metavar="forward|reverse",
              help="Direction of travel over the defect [default forward].")
@click.option("--params", "params_file", type=click.Path(dir_okay=False), default=None, metavar="FILE",
              help="TOML parameters, full or partial (e.g. written by 'trackaccel fit --out'); flags override it.")
@click.option("--out", "out_path", type=click.Path(dir_okay=False), default=None, metavar="FILE",
              help="Write the time histories as Parquet (summary, parameters, provenance in its metadata).")
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False), default=None, metavar="FILE",
              help="Write contact force and sleeper displacement against position (PNG/PDF/SVG).")
@click.option("--method", default="default", show_default=True, metavar="default|reference",
              help="default: compiled fixed-step scheme (fast); reference: scipy RK45 (slow, accurate).")
@click.option("--scheme", default="zhai", show_default=True, metavar="zhai|newmark",
              help="Fixed-step scheme of the default method: zhai (explicit, fastest) or newmark (implicit).")
@click.option("--dt", type=float, default=None,
              help="Time step [s]. Default for zhai: min(0.35/omega_max, 0.65 mm / speed), omega_max "
                   "the highest linearised frequency (2.1e-5 s at 110 km/h on the thesis track), "
                   "0.15/omega_max near loss of contact; for newmark 2e-5. A zhai step above "
                   "0.5/omega_max is refused.")
@click.option("--sleeper-inertia", "sleeper_inertia", type=click.Choice(["treig4", "trckv033", "slender-rod"]),
              default=None, help="Sleeper centre rotary inertia form (see 'trackaccel modes --help') [default treig4].")
@json_option
def simulate(vehicle, speed, kb, defect, direction, params_file, out_path, plot_path, method, scheme, dt,
             sleeper_inertia, as_json) -> None:
    """Run half a vehicle over the two-rail track model from static equilibrium.

    Prints the peak downward displacement of the rail-seat node of the sleeper nearest the defect
    (model centre without one) [mm], the largest and smallest wheel/rail force [kN], the energy
    dissipated in every ballast damper [J] (sleeper 0 rail A, sleeper 0 rail B, ...), the wall
    time and the number of steps. Travel is left to right; 'reverse' runs the other way.

    \b
    Examples:
      trackaccel simulate --vehicle aqmh4228 --speed 110 --kb 35e6 --defect site1
      trackaccel simulate --vehicle gm --speed 80 --defect site2 --direction reverse --json
      trackaccel simulate --params fitted_site2.toml --vehicle aqmh4247-21t --plot run.png
      trackaccel simulate --vehicle aqmh4228 --speed 110 --defect mydip.csv --out run.parquet
      trackaccel simulate --vehicle aqmh4228 --speed 110 --defect site1 --method reference
    """
    from trackaccel.model.simulate import simulate as run  # deferred: see the note at the top

    if method not in ("default", "reference"):
        raise ParameterError(f"--method: must be 'default' or 'reference', got {method!r}")
    if scheme not in ("zhai", "newmark"):
        raise ParameterError(f"--scheme: must be 'zhai' or 'newmark', got {scheme!r}")
    params = build_params(vehicle, speed, kb, defect, direction, params_file, sleeper_inertia)
    # the whole-system energy balance is in the --json summary and the --out file's metadata, not
    # in the text: the text alone does not pay for it (~10 % of the run after the imports)
    res = run(params, method=method, dt=dt, progress=method == "reference", scheme=scheme,
              energy=bool(as_json or out_path))
    if out_path:
        # deferred on purpose: pyarrow costs ~1 s of the process and only --out needs it
        from trackaccel.io.simulation import write_simulation

        write_simulation(res, out_path)
    if plot_path:
        # deferred on purpose: matplotlib costs ~2 s of the process and only --plot needs it
        from trackaccel.plots.model import plot_simulation

        fig = plot_simulation(res)
        suffix = Path(plot_path).suffix or ".png"
        with atomic_path(plot_path) as tmp:
            fig.savefig(tmp, format=suffix.lstrip(".") or "png", dpi=130)
    summary = res.summary()
    if out_path:
        summary["out"] = str(out_path)
    if plot_path:
        summary["plot"] = str(plot_path)

    def text() -> str:
        eb = res.ballast_energy
        i = res.report_sleeper
        lines = [
            f"{params.vehicle.name} at {params.run.speed_kmh:g} km/h, kb = {params.track.kb / 1e6:g} MN/m, "
            f"defect {params.defect.name} ({params.run.direction}), method {res.method}",
            f"peak sleeper displacement (sleeper {i}, rail {'AB'[res.defect_rail]}): "
            f"{res.peak_sleeper_displacement_mm:.3f} mm",
            f"contact force: peak {res.peak_contact_force_kn:.1f} kN, minimum {res.min_contact_force_kn:.1f} kN",
            f"ballast energy at sleeper {i}: rail A {eb[i, 0]:.3f} J, rail B {eb[i, 1]:.3f} J; "
            f"total {eb.sum():.2f} J over {eb.size} ends",
            f"{res.steps} steps in {res.wall_time_s:.3f} s",
        ]
        if out_path:
            lines.append(f"wrote {out_path}")
        if plot_path:
            lines.append(f"wrote {plot_path}")
        return "\n".join(lines)

    emit(summary, as_json, text)
