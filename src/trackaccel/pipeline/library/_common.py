"""Helpers of the built-in stages: result tables with provenance, catalog inputs."""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq

from trackaccel.errors import Failure, InputError, TrackaccelError
from trackaccel.fsutil import atomic_path
from trackaccel.jsonable import to_jsonable
from trackaccel.pipeline.stages import StageContext
from trackaccel.provenance import file_sha256, provenance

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
    prov = provenance([], params, [{"name": stage, "params": params}])
    prov["inputs"] = [{"path": ctx.rel(p), "sha256": file_sha256(p)} for p in inputs]
    prov["pipeline"] = ctx.rel(ctx.pipeline.path)
    return prov


def _catalog_files(params: dict[str, Any], ctx: StageContext) -> list[Path]:
    folder = ctx.path(params["catalog"])
    files = sorted(folder.glob("*.csv"))
    if not files:
        raise InputError(ctx.pipeline.path, f"stage '{ctx.stage_id}': no catalog tables (*.csv) in {folder}")
    return files


def per_site(
    ctx: StageContext,
    sites: Iterable[int],
    one: Callable[[int], tuple[Sequence[str | Path], dict[str, Any]]],
    none_done: str,
) -> tuple[list[Path], dict[str, Any], list[Failure]]:
    """Run ``one(site)`` for each site (ascending, once each): it returns the files it wrote and
    the site's entry in the stage's values, or raises a :class:`TrackaccelError`, which makes the
    site a failure (``Failure("site N", str(err))``) and the stage go on with the rest.

    Returns
    -------
    files, sites, failures
        Every file written (in site order), the entries keyed by ``str(site)``, the failures.

    Raises
    ------
    InputError
        No site succeeded: :meth:`StageContext.all_failed` with ``none_done`` and every reason.
    """
    files: list[Path] = []
    done: dict[str, Any] = {}
    failures: list[Failure] = []
    for site in sorted(set(sites)):
        try:
            written, entry = one(site)
        except TrackaccelError as err:
            failures.append(Failure(f"site {site}", str(err)))
            continue
        files += [Path(p) for p in written]
        done[str(site)] = entry
    if not done:
        raise ctx.all_failed(none_done, failures)
    return files, done, failures
