"""``trackaccel accuracy``: how accurate is the displacement? Every method against synthetic truth."""

from __future__ import annotations

import click

from trackaccel.cli._common import emit, json_option, progress
from trackaccel.errors import ParameterError


def _floats(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise ParameterError(f"expected comma-separated numbers, got {text!r}") from None


@click.command("accuracy")
@click.option("--noise", type=click.Choice(["realistic", "low", "none"]), default="realistic", show_default=True)
@click.option("--speeds", default="60,70,80,90,100,110,120,130", show_default=True, help="Speeds [km/h].")
@click.option("--sites", default="1,2,3,4", show_default=True)
@click.option("--vehicles", default="gm,aqmh4228,aqmh4247", show_default=True)
@click.option("--seeds", type=int, default=1, show_default=True, help="Noise realisations per case.")
@click.option("--source", type=click.Choice(["beam", "model"]), default="beam", show_default=True,
              help="Simulator of the truth: the fast closed-form beam or the bundled model.")
@click.option("--templates", type=click.Choice(["beam", "model"]), default=None,
              help="Simulator of the model fit's templates (default: the truth's, an inverse crime "
                   "the docs discuss; 'beam' on a 'model' truth measures model error).")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=str), default="reports/accuracy",
              show_default=True, help="Folder for accuracy.parquet, accuracy.csv, summary.csv, summary.md.")
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False, path_type=str), default=None,
              help="Write the error figure (PNG).")
@json_option
def accuracy(noise, speeds, sites, vehicles, seeds, source, templates, out_dir, plot_path, as_json):
    """Compare every displacement method with the SYNTHETIC ground truth.

    Each case is a bogie-pair window (mid vehicle to mid vehicle) of four identical vehicles at
    one speed over one site, through the measurement chain at the chosen noise level. For every
    method: bias and spread of the relative peak error, mean absolute relative error (MARE) and
    the 2.5/97.5 % error quantiles that give each reported peak its interval.

    \b
    Examples:
      trackaccel accuracy --plot reports/accuracy/errors.png
      trackaccel accuracy --noise low --speeds 80,110 --sites 1 --json
      trackaccel accuracy --source model --speeds 60,80,110,130 --out docs/accuracy/model-realistic
    """
    from pathlib import Path

    import polars as pl

    from trackaccel.accuracy import VEHICLES, run_study, study_methods
    from trackaccel.fsutil import atomic_path, atomic_write_text

    sp = _floats(speeds)
    st = tuple(int(x) for x in _floats(sites))
    vs = tuple(v.strip() for v in vehicles.split(",") if v.strip())
    for v in vs:
        if v not in VEHICLES:
            raise ParameterError(f"--vehicles: unknown {v!r}; known: {', '.join(VEHICLES)}")
    for s in st:
        if s not in (1, 2, 3, 4):
            raise ParameterError(f"--sites: site {s} is not 1-4")
    if seeds < 1:
        raise ParameterError("--seeds must be >= 1")
    res = run_study(st, vs, sp, seeds=tuple(range(1, seeds + 1)), noise=noise, source=source,
                    methods=study_methods(templates or source),
                    progress=lambda it: progress(it, desc="accuracy", total=len(it)))
    out = Path(out_dir)
    df = pl.DataFrame(res.rows)
    summ = pl.DataFrame(res.summary)
    with atomic_path(out / "accuracy.parquet") as tmp:
        df.write_parquet(tmp)
    with atomic_path(out / "accuracy.csv") as tmp:
        df.write_csv(tmp)
    with atomic_path(out / "summary.csv") as tmp:
        summ.write_csv(tmp)
    atomic_write_text(out / "summary.md", summary_markdown(res.summary, res.params))
    if plot_path:
        from trackaccel.plots.accuracy import error_figure

        fig = error_figure(res.rows, title=f"Peak displacement error, {noise} noise (synthetic truth)")
        with atomic_path(plot_path) as tmp:
            fig.savefig(tmp, format="png", dpi=110)
    payload = {"noise": noise, "n_cases": len(res.rows) // max(1, len(res.summary)), "summary": res.summary,
               "out": str(out), "plot": plot_path, "parameters": res.params}
    emit(payload, as_json, lambda: summary_markdown(res.summary, res.params))


def summary_markdown(summary, params) -> str:
    """The per-method statistics as a markdown table."""
    lines = [f"Noise: {params.get('noise')}; cases per method: {summary[0]['n'] if summary else 0}; "
             "errors relative to the true peak downward displacement.", "",
             "| method | bias % | spread % | MARE % | 2.5 % q | median | 97.5 % q | max abs % |",
             "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for s in summary:
        lines.append(f"| {s['method']} | {100*s['bias']:+.1f} | {100*s['spread']:.1f} | {100*s['mare']:.1f} | "
                     f"{100*s['q025']:+.1f} | {100*s['median']:+.1f} | {100*s['q975']:+.1f} | {100*s['max_abs']:.0f} |")
    return "\n".join(lines) + "\n"
