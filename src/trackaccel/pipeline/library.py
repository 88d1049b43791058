"""The built-in stages: thin wrappers over the trackaccel library, registered in STAGES.

Each stage reads what earlier stages wrote (``ctx.need(name).values``), calls library functions,
writes its files under the output folder with atomic writes, and returns a StageOutput. A stage is
added here only once the library functions it wraps exist (never a placeholder).

Result tables are written twice, as Parquet (with the stage's provenance as JSON in the schema
metadata under the key ``trackaccel``) and as CSV, both atomically.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

from trackaccel.pipeline.params import Param
from trackaccel.pipeline.stages import Stage, StageContext, StageOutput, register

log = logging.getLogger("trackaccel")


# ----------------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------------
def write_table(df: Any, base: Path, meta: dict[str, Any]) -> list[Path]:
    """Write a polars DataFrame as ``base.parquet`` (provenance in its metadata) and ``base.csv``.

    Parameters
    ----------
    df : polars.DataFrame
    base : Path
        Output path without suffix.
    meta : dict
        JSON-serialisable provenance, stored under the ``trackaccel`` schema-metadata key.

    Returns
    -------
    list of Path
        The two files written.
    """
    import pyarrow.parquet as pq

    from trackaccel.cli._common import to_jsonable
    from trackaccel.fsutil import atomic_path

    base.parent.mkdir(parents=True, exist_ok=True)
    pq_path, csv_path = base.with_suffix(".parquet"), base.with_suffix(".csv")
    table = df.to_arrow()
    md = dict(table.schema.metadata or {})
    md[b"trackaccel"] = json.dumps(to_jsonable(meta), sort_keys=True).encode()
    table = table.replace_schema_metadata(md)
    with atomic_path(pq_path) as tmp:
        pq.write_table(table, tmp)
    with atomic_path(csv_path) as tmp:
        df.write_csv(tmp)
    return [pq_path, csv_path]


def _stage_meta(ctx: StageContext, stage: str, params: dict[str, Any], inputs: list[Path]) -> dict[str, Any]:
    from trackaccel.provenance import provenance

    prov = provenance([], params, [{"name": stage, "params": params}])
    from trackaccel.provenance import file_sha256

    prov["inputs"] = [{"path": ctx.rel(p), "sha256": file_sha256(p)} for p in inputs]
    prov["pipeline"] = ctx.rel(ctx.pipeline.path)
    return prov


# ----------------------------------------------------------------------------------------------
# damping (thesis 4.11.5): the peak tables 4.5 and 4.6
# ----------------------------------------------------------------------------------------------
_DAMPING_PARAMS = {
    "catalog": Param("path", "raw/catalog", "field-test catalog folder holding damping_peaks.csv (Tables 4.5, 4.6)"),
    "output": Param("str", "damping", "base name of the result table under the output folder (.parquet and .csv)"),
}


def _damping_inputs(params: dict[str, Any], ctx: StageContext) -> list[Path]:
    return [ctx.path(params["catalog"]) / "damping_peaks.csv"]


def _damping_run(params: dict[str, Any], ctx: StageContext) -> StageOutput:
    import polars as pl

    from trackaccel.catalog import SCHEMAS, read_table
    from trackaccel.signal.damping import damping_from_peaks

    src = _damping_inputs(params, ctx)[0]
    peaks = read_table(src, SCHEMAS["damping_peaks"])
    rows = []
    for (table, run, site, n), grp in peaks.group_by(["table", "run", "site", "n_cycles"], maintain_order=True):
        pairs = [(float(a), float(b)) for a, b in zip(grp["peak_1st_x0_v"], grp["peak_3rd_x2_v"], strict=True)]
        res = damping_from_peaks(pairs, int(n))
        by = {s.sign: s for s in res.series}
        rows.append(
            {
                "source": table,
                "run": int(run),
                "site": int(site),
                "n_cycles": int(n),
                "log_decrement": res.log_decrement,
                "damping_ratio": res.damping_ratio,
                "damping_percent_of_critical": 100.0 * res.damping_ratio,
                "thesis_decrement_percent": res.thesis_decrement_percent,
                "upper_log_decrement": by["upper"].log_decrement if "upper" in by else None,
                "lower_log_decrement": by["lower"].log_decrement if "lower" in by else None,
            }
        )
    df = pl.DataFrame(rows, schema_overrides={"upper_log_decrement": pl.Float64, "lower_log_decrement": pl.Float64})
    files = write_table(df, ctx.output(params["output"]), _stage_meta(ctx, "damping", params, [src]))
    return StageOutput(
        files=files,
        values={
            "table": ctx.rel(files[0]),
            "rows": df.height,
            "damping_percent_of_critical": {f"R{r['run']}": round(r["damping_percent_of_critical"], 3) for r in rows},
        },
    )


register(
    Stage(
        name="damping",
        summary="Track damping by the logarithmic decrement from the peak tables (thesis 4.11.5, Tables 4.5-4.6)",
        params=_DAMPING_PARAMS,
        run=_damping_run,
        inputs=_damping_inputs,
    )
)
