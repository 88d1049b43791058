"""Where a site report's stage outputs are: :class:`StageFiles`, from a pipeline run's recorded
values (the report stage), from a pipeline output folder (its ``pipeline.json``, else the default
layout of ``pipelines/thesis.toml``), or named one by one (the command's flags).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from trackaccel.errors import InputError
from trackaccel.report.document import display_path


# ----------------------------------------------------------------------------------------------
# where the stage outputs are
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class StageFiles:
    """The stage outputs a site report reads (None or empty: not given).

    Attributes
    ----------
    calibration : tuple of Path
        Calibrate-stage JSONs (``trackaccel calibrate --out``); a PNG of the same name beside each
        is its tone figure.
    process : Path or None
        The process stage's results table (``results.parquet`` or ``.csv``).
    displacement : Path or None
        Folder of the process stage's displacement records (``<record>.parquet``, metres).
    batch : Path or None
        A ``trackaccel batch`` results folder.
    damping : Path or None
        The damping stage's ``damping.json`` (or its table, with the JSON beside it).
    stats : Path or None
        The stats stage's ``site_statistics.parquet`` (or its folder).
    fit, settlement : mapping of site -> Path, or a path template with ``{site}``, or None
    origin : str
        Where these paths came from (a pipeline run's ``pipeline.json``, a folder, the command line).
    """

    calibration: tuple[Path, ...] = ()
    process: Path | None = None
    displacement: Path | None = None
    batch: Path | None = None
    damping: Path | None = None
    stats: Path | None = None
    fit: Mapping[int, Path] | str | None = None
    settlement: Mapping[int, Path] | str | None = None
    origin: str = ""

    def for_site(self, what: str, site: int) -> Path | None:
        """The ``fit`` or ``settlement`` file of ``site`` (None when not given)."""
        v = getattr(self, what)
        if v is None:
            return None
        if isinstance(v, str):
            return Path(v.replace("{site}", str(site)))
        p = v.get(site)
        return None if p is None else Path(p)

    def merged(self, **override: Any) -> StageFiles:
        """These paths with the given ones (not None / not empty) taking precedence."""
        return replace(self, **{k: v for k, v in override.items() if v not in (None, (), [])})


def _latest_by_stage(stages: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Stage name -> the latest successful stage of that name (as the pipeline's later stages see it)."""
    out: dict[str, dict[str, Any]] = {}
    for st in stages:
        if st.get("status") in ("ran", "cached"):
            out[str(st.get("stage"))] = st
    return out


def stage_files_from_values(values: Mapping[str, Mapping[str, Any]], resolve: Any,
                            process_displacement: str | None = None, origin: str = "") -> StageFiles:
    """:class:`StageFiles` from the stages' JSON values (stage name -> ``values``), paths
    resolved by ``resolve`` (a pipeline's root). ``process_displacement`` is the process stage's
    displacement folder when it wrote no record."""
    def p(v: Any) -> Path | None:
        return None if v in (None, "") else Path(resolve(v))

    cal = values.get("calibrate") or {}
    proc = values.get("process") or {}
    disp = None
    if proc.get("displacement") and (first := p(proc["displacement"][0])) is not None:
        disp = first.parent
    elif process_displacement:
        disp = p(process_displacement)
    dam = values.get("damping") or {}
    fit = {int(k): Path(resolve(v["json"])) for k, v in ((values.get("fit") or {}).get("sites") or {}).items() if v.get("json")}
    st = {int(k): Path(resolve(v["json"])) for k, v in ((values.get("settlement") or {}).get("sites") or {}).items()
          if v.get("json")}
    return StageFiles(
        calibration=tuple(x for x in (p(cal.get("calibration_json")),) if x is not None),
        process=p(proc.get("table")), displacement=disp,
        batch=p((values.get("batch") or {}).get("results")),
        damping=p(dam.get("json") or dam.get("table")),
        stats=p((values.get("stats") or {}).get("table")),
        fit=fit or None, settlement=st or None, origin=origin,
    )


def _per_site_files(folder: Path, pattern: str) -> dict[int, Path] | None:
    """Site -> ``folder/pattern`` for the sites 1-4 whose file exists; None without the folder."""
    if not folder.is_dir():
        return None
    return {s: folder / pattern.format(site=s) for s in (1, 2, 3, 4) if (folder / pattern.format(site=s)).is_file()}


def find_stage_outputs(folder: str | os.PathLike[str]) -> StageFiles:
    """The stage outputs of a pipeline output folder.

    With its ``pipeline.json`` (written after every ``trackaccel run``), each stage's files as that
    run recorded them (the latest stage of each name, as the pipeline's report stage reads them);
    without one, the default layout of ``pipelines/thesis.toml`` (``calibration/*.json``,
    ``results.parquet``, ``displacement/``, ``batch-default/`` or ``batch/``, ``damping.json``,
    ``stats/site_statistics.parquet``, ``fit/site{site}.json``,
    ``settlement/site-{site}/site{site}-settlement.json``), each taken when it exists.

    Raises
    ------
    InputError
        The folder does not exist, or its ``pipeline.json`` is unreadable.
    """
    root = Path(folder)
    if not root.is_dir():
        raise InputError(root, "pipeline output folder not found")
    manifest = root / "pipeline.json"
    if manifest.is_file():
        try:
            d = json.loads(manifest.read_text(encoding="utf-8"))
            stages = list(d["stages"])
            base = Path(d.get("root") or root.parent)
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise InputError(manifest, f"not a trackaccel pipeline record: {exc}") from None
        latest = _latest_by_stage(stages)
        proc = latest.get("process") or {}
        disp = (proc.get("params") or {}).get("displacement")
        return stage_files_from_values(
            {k: v.get("values") or {} for k, v in latest.items()},
            lambda v: v if Path(v).is_absolute() else base / v,
            process_displacement=str(root / disp) if disp else None, origin=display_path(manifest),
        )

    def there(p: Path) -> Path | None:
        return p if p.exists() else None

    batch = there(root / "batch-default") or there(root / "batch")
    return StageFiles(
        calibration=tuple(sorted((root / "calibration").glob("*.json"))),
        process=there(root / "results.parquet"), displacement=there(root / "displacement"),
        batch=batch, damping=there(root / "damping.json"),
        stats=there(root / "stats" / "site_statistics.parquet"),
        fit=_per_site_files(root / "fit", "site{site}.json"),
        settlement=_per_site_files(root / "settlement", "site-{site}/site{site}-settlement.json"),
        origin=f"{display_path(root)} (default layout, no pipeline.json)",
    )
