"""Stage batch: every run of a recordings folder into one results table (thesis 4.7-4.10)."""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

from trackaccel.batch import run_batch
from trackaccel.errors import Failure, InputError
from trackaccel.pipeline.code import code_files, fingerprint
from trackaccel.pipeline.library._common import _catalog_files
from trackaccel.pipeline.params import Param
from trackaccel.pipeline.stages import Stage, StageContext, StageOutput, register

log = logging.getLogger("trackaccel")


# ----------------------------------------------------------------------------------------------
# batch (thesis 4.7-4.10): every run of a recordings folder -> one partitioned results table
# ----------------------------------------------------------------------------------------------
_BATCH_PARAMS = {
    "recordings": Param("path", "raw/recordings", "folder of R<run>.<ext> recordings, R<cal run>_tone.<ext> tones, truths"),
    "catalog": Param("path", "raw/catalog", "field-test catalog folder (runs, windows, consists, Table 4.2)"),
    "method": Param("str", None, "integration method (fft, time, quiet, ...); default: the default preset's"),
    "preset": Param("str", None, "named parameter set (thesis, time-domain, ...); not with 'method'"),
    "params": Param("table", {}, "overrides of the method's parameters, e.g. { highpass_hz = 5.0 }"),
    "polarity": Param("int", 1, "-1 if the accelerometers' positive axis points down", choices=(1, -1)),
    "gain": Param("float", None, "amplifier gain (default 1000)", min=1e-12),
    "accelerometer_factor": Param("float", None, "accelerometer factor (default: the catalog's, 0.9987)", min=1e-12),
    "windows": Param("list[str]", None, "only these window letters of each run (default all)"),
    "plots": Param("bool", False, "one displacement figure per window (many files)"),
    "folder": Param("str", "batch", "results folder under the output folder"),
}


def _batch_inputs(params: dict[str, Any], ctx: StageContext) -> list[Path]:
    rec = ctx.path(params["recordings"])
    if not rec.is_dir():
        raise InputError(ctx.pipeline.path, f"stage '{ctx.stage_id}': recordings folder {rec} not found")
    files = sorted(p for p in rec.rglob("*") if p.is_file() and not p.name.startswith("."))
    return files + _catalog_files(params, ctx)


def _batch_run(params: dict[str, Any], ctx: StageContext) -> StageOutput:
    out = ctx.output(params["folder"])
    # the batch's per-run reuse is keyed like the stage cache: content of the inputs, parameters,
    # this stage's code; --force reaches it; paths are recorded relative to the project root
    res = run_batch(
        ctx.path(params["recordings"]), catalog=ctx.path(params["catalog"]), out=out, method=params["method"],
        preset=params["preset"], params=dict(params["params"]) or None, executor=ctx.executor.borrowed(),
        plots=out / "plots" if params["plots"] else None, polarity=params["polarity"], gain=params["gain"],
        accelerometer_factor=params["accelerometer_factor"], windows=params["windows"], force=ctx.force,
        code_key=fingerprint(code_files(_batch_run)), base=ctx.root,
    )
    _tone_figures(out, ctx.path)
    files = sorted(p for p in out.rglob("*") if p.is_file() and not p.name.startswith("."))
    return StageOutput(
        files=files,
        values={"results": ctx.rel(out), "csv": ctx.rel(res.csv) if res.csv else None, "manifest": ctx.rel(res.manifest),
                "rows": res.rows, "runs": res.runs, "processed": res.processed, "up_to_date": res.skipped,
                "method": res.method, "preset": res.preset, "reprocessed": res.reprocessed},
        failures=[Failure(ctx.rel(f.item), f.reason) for f in res.failed],
    )


def _tone_figures(out: Path, resolve: Callable[[str], Path]) -> None:
    """Beside each day calibration ``_calibrations/test=N.json``, the tone with its fitted peaks
    (``test=N.png``, as the calibrate stage draws it): the figure the reports show.

    The calibration records its tone relative to the project root (``resolve`` maps it back, so
    the figure is drawn whatever the working folder); the receipts beside it are not calibrations.
    """
    import json

    import matplotlib.pyplot as plt

    from trackaccel.batch import CALIBRATION_DIR
    from trackaccel.errors import TrackaccelError
    from trackaccel.io import read
    from trackaccel.plots.signal import calibration_figure, save_figure
    from trackaccel.signal.calibrate import CalibrationResult

    for cj in sorted((out / CALIBRATION_DIR).glob("test=*.json")):
        if cj.name.endswith(".receipt.json"):
            continue
        try:
            d = json.loads(cj.read_text(encoding="utf-8"))
            fig = calibration_figure(read(resolve(d["source"])), CalibrationResult.from_dict(d["result"]))
        except (OSError, ValueError, KeyError, TypeError, TrackaccelError) as err:
            log.warning("%s: no tone figure: %s", cj, err)
            continue
        save_figure(fig, cj.with_suffix(".png"))
        plt.close(fig)


register(
    Stage(
        name="batch",
        summary="Every run of a recordings folder: day calibration, bogie windows, double integration, one results table (thesis 4.7-4.10)",
        params=_BATCH_PARAMS,
        run=_batch_run,
        inputs=_batch_inputs,
    )
)
