"""The settlement study of a site: every traffic cell run (in parallel), the energy per sleeper,
the settlement at the rate (or the rate from a survey), and its files.
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from trackaccel.catalog import resolve_catalog_path
from trackaccel.errors import InputError, ParameterError
from trackaccel.executor import get_executor
from trackaccel.fit import SITE_DEFECTS, fit_site
from trackaccel.fsutil import atomic_write_text
from trackaccel.io.defects import with_defect_file
from trackaccel.io.params import read_params_document
from trackaccel.jsonable import dumps
from trackaccel.model.params import from_dict
from trackaccel.model.params import to_dict as params_to_dict
from trackaccel.provenance import provenance
from trackaccel.settlement.energy import (
    RATE_MM_PER_MJ,
    _run_job,
    cell_params,
    settlement_from_rate,
    total_energy,
)
from trackaccel.settlement.survey import (
    PERIOD_DAYS,
    Regression,
    SurveyPoint,
    read_survey,
    regress_survey,
)
from trackaccel.settlement.traffic import AXLE_LOAD_PRESETS, TrafficCell, read_traffic

log = logging.getLogger("trackaccel")


@dataclass
class CellResult:
    """One traffic cell: per-bogie energies over the defect and over perfect rail.

    Attributes
    ----------
    cell : TrafficCell
    preset : str
        Vehicle preset (possibly rescaled, see :func:`vehicle_for_axle_load`).
    energy_j : ndarray (n_sleepers, 2) [J]
        Per bogie, over the defect, track frame.
    energy_perfect_j : ndarray (n_sleepers, 2) [J]
        Per bogie, over perfect rail.
    peak_sleeper_displacement_mm, peak_contact_force_kn : float
        Over the defect.
    """

    cell: TrafficCell
    preset: str
    energy_j: np.ndarray
    energy_perfect_j: np.ndarray
    peak_sleeper_displacement_mm: float
    peak_contact_force_kn: float


@dataclass
class SettlementResult:
    """Ballast energy and settlement of one site under a traffic spectrum.

    Attributes
    ----------
    site : int or None
    defect : str
    defect_rail : int
        0 (rail A) or 1 (rail B): the rail whose sleeper ends give the per-sleeper energy.
    cells : list of CellResult
    sleeper_offsets : list of int
        Sleeper index minus the index of the sleeper nearest the defect.
    sleeper_positions_m : list of float [m]
        From the model's left end.
    complete : list of bool
        True where every run's bogie passed the sleeper fully (its load entered and left): the
        energy at the other sleepers is partial (the run starts or ends near them).
    energy_j_per_sleeper : list of float [J]
        Over the period, over the defect, at the defect rail's sleeper end.
    energy_perfect_j_per_sleeper : list of float [J]
        The same over perfect rail.
    energy_j_per_sleeper_end : list of [float, float] [J]
        Over the period, both ends.
    settlement_mm_per_sleeper : list of float [mm]
        ``rate x energy`` (or ``intercept + slope x energy`` from the survey regression).
    differential_settlement_mm_per_sleeper : list of float [mm]
        ``rate x (energy - energy over perfect rail)``: the part due to the defect.
    rate_mm_per_mj : float [mm/MJ]
        The rate used (the regression slope when a survey was given).
    regression : Regression or None
    model_runs : int
    wall_time_s : float [s]
    parameters : dict
    """

    site: int | None
    defect: str
    defect_rail: int
    cells: list[CellResult]
    sleeper_offsets: list[int]
    sleeper_positions_m: list[float]
    complete: list[bool]
    energy_j_per_sleeper: list[float]
    energy_perfect_j_per_sleeper: list[float]
    energy_j_per_sleeper_end: list[list[float]]
    settlement_mm_per_sleeper: list[float]
    differential_settlement_mm_per_sleeper: list[float]
    rate_mm_per_mj: float
    regression: Regression | None
    model_runs: int
    wall_time_s: float
    parameters: dict[str, Any] = field(default_factory=dict)
    provenance: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (the keys of ``trackaccel settlement --json``)."""
        d = self.defect_rail
        return {
            "site": self.site,
            "defect": self.defect,
            "energy_j_per_sleeper": list(self.energy_j_per_sleeper),
            "settlement_mm_per_sleeper": list(self.settlement_mm_per_sleeper),
            "differential_settlement_mm_per_sleeper": list(self.differential_settlement_mm_per_sleeper),
            "energy_perfect_j_per_sleeper": list(self.energy_perfect_j_per_sleeper),
            "energy_j_per_sleeper_end": [list(x) for x in self.energy_j_per_sleeper_end],
            "sleeper_offsets": list(self.sleeper_offsets),
            "sleeper_positions_m": list(self.sleeper_positions_m),
            "complete": list(self.complete),
            "rate_mm_per_mj": self.rate_mm_per_mj,
            "regression": None if self.regression is None else {
                "slope_mm_per_mj": self.regression.slope_mm_per_mj,
                "intercept_mm": self.regression.intercept_mm,
                "slope_se_mm_per_mj": self.regression.slope_se_mm_per_mj,
                "r2": self.regression.r2,
                "n": self.regression.n,
            },
            "cells": [
                {
                    "direction": c.cell.direction,
                    "model_direction": c.cell.model_direction,
                    "speed_kmh": c.cell.speed_kmh,
                    "axle_load_t": c.cell.axle_load_t,
                    "bogies": c.cell.bogies,
                    "preset": c.preset,
                    "energy_j_per_bogie": c.energy_j[:, d].tolist(),
                    "energy_perfect_j_per_bogie": c.energy_perfect_j[:, d].tolist(),
                    "peak_energy_j_per_bogie": float(np.max(c.energy_j[:, d])),
                    "peak_energy_perfect_j_per_bogie": float(np.max(c.energy_perfect_j[:, d])),
                    "peak_sleeper_displacement_mm": c.peak_sleeper_displacement_mm,
                    "peak_contact_force_kn": c.peak_contact_force_kn,
                }
                for c in self.cells
            ],
            "model_runs": self.model_runs,
            "wall_time_s": self.wall_time_s,
            "parameters": self.parameters,
            "provenance": self.provenance,
        }


def _complete_mask(params: Any, influence_bays: float = 2.0) -> np.ndarray:
    """Sleepers that every run's bogie passed fully, in both directions (track frame)."""
    n = params.track.n_sleepers
    bays = np.arange(1, n + 1, dtype=float)
    lead = params.vehicle.axs / params.track.spacing
    lo = params.run.start_bay + lead + influence_bays
    hi = params.run.end_bay - influence_bays
    fwd = (bays >= lo) & (bays <= hi)
    return fwd & fwd[::-1]


def settlement_study(
    params: Any,
    traffic: Sequence[TrafficCell],
    *,
    site: int | None = None,
    rate_mm_per_mj: float = RATE_MM_PER_MJ,
    survey: Sequence[SurveyPoint] | None = None,
    period_days: float = PERIOD_DAYS,
    executor: Any = None,
    inputs: Sequence[str | os.PathLike[str]] = (),
) -> SettlementResult:
    """Run the model over a traffic spectrum and predict settlement per sleeper.

    Every cell is run twice, over the defect in ``params.defect`` and over perfect rail, with
    the cell's vehicle, speed and direction (2 x cells model runs, in parallel through the
    executor). Energies are per bogie; the period total is ``sum bogies x energy``.

    Parameters
    ----------
    params : ModelParams
        The site's track (fitted kb) and defect; vehicle, speed and direction are replaced per cell.
    traffic : sequence of TrafficCell
    site : int, optional
        For labels.
    rate_mm_per_mj : float [mm/MJ]
        Settlement rate (23.8, thesis section 6.3), used when no survey is given.
    survey : sequence of SurveyPoint, optional
        Surveyed settlement; if given, settlement is predicted from its regression on energy.
    period_days : float [days]
        Length of the traffic table's period (28).
    executor : str or Executor, optional
        ``"local"`` (default), ``"serial"``, ``"dask-local"``, ``"dask://HOST:PORT"``.
    inputs : sequence of path
        Files the study read (for provenance).

    Returns
    -------
    SettlementResult

    References
    ----------
    Thesis sections 5.1, 6.3 (Table 6.1, Figures 6.6-6.13, 23.8 mm/MJ).
    """
    t0 = time.perf_counter()
    cells = list(traffic)
    if not cells:
        raise ParameterError("the traffic spectrum has no cells")
    settlement_from_rate(np.zeros(1), rate_mm_per_mj)  # validates the rate
    if not (math.isfinite(period_days) and period_days > 0):
        raise ParameterError(f"period_days must be a positive number of days, got {period_days!r}")
    jobs = []
    for c in cells:
        jobs.append(cell_params(params, c, perfect=False))
        jobs.append(cell_params(params, c, perfect=True))
    own = executor is None or isinstance(executor, str)
    ex = get_executor(executor) if own else executor
    try:
        out = ex.map(_run_job, jobs, desc=f"settlement{'' if site is None else f' site {site}'}")
        ex_desc = ex.describe()
    finally:
        if own:
            ex.close()
    results = []
    for i, c in enumerate(cells):
        d, p = out[2 * i], out[2 * i + 1]
        results.append(CellResult(c, jobs[2 * i].vehicle.name, d.energy_j, p.energy_j,
                                  d.peak_sleeper_displacement_mm, d.peak_contact_force_kn))
    bogies = [c.bogies for c in cells]
    e_end = total_energy(np.stack([r.energy_j for r in results]), bogies)
    e_perf_end = total_energy(np.stack([r.energy_perfect_j for r in results]), bogies)
    # the defect rail and sleeper as the model reports them (deepest point of the profile)
    rail = out[0].defect_rail if params.defect.name.lower() != "none" else (1 if params.defect.rail == "B" else 0)
    e = e_end[:, rail]
    e_perf = e_perf_end[:, rail]
    n = params.track.n_sleepers
    i0 = out[0].report_sleeper
    offsets = [i - i0 for i in range(n)]
    regression = None
    if survey is not None:
        regression = regress_survey(survey, offsets, e, period_days)
        rate_used = regression.slope_mm_per_mj
        settle = regression.intercept_mm + settlement_from_rate(e, 1.0) * regression.slope_mm_per_mj
        diff = settlement_from_rate(e - e_perf, 1.0) * regression.slope_mm_per_mj
    else:
        rate_used = rate_mm_per_mj
        settle = settlement_from_rate(e, rate_mm_per_mj)
        diff = settlement_from_rate(e - e_perf, rate_mm_per_mj)
    parameters = {
        "site": site,
        "model": params_to_dict(params),
        "traffic": [{"direction": c.direction, "speed_kmh": c.speed_kmh, "axle_load_t": c.axle_load_t,
                     "bogies": c.bogies} for c in cells],
        "rate_mm_per_mj": rate_mm_per_mj,
        "survey": survey is not None,
        "period_days": period_days,
        "axle_load_presets": {str(k): v for k, v in AXLE_LOAD_PRESETS.items()},
        "directions": {"westbound": "forward", "eastbound": "reverse"},
        "energy_rail": "AB"[rail],
        "executor": ex_desc,
    }
    wall = time.perf_counter() - t0
    prov = provenance(inputs=list(inputs), params={"settlement": {k: v for k, v in parameters.items() if k != "model"}},
                      steps=[{"name": "settlement_sweep", "model_runs": len(jobs)}])
    return SettlementResult(
        site=site,
        defect=params.defect.name,
        defect_rail=rail,
        cells=results,
        sleeper_offsets=offsets,
        sleeper_positions_m=[(i + 1) * params.track.spacing for i in range(n)],
        complete=_complete_mask(params).tolist(),
        energy_j_per_sleeper=e.tolist(),
        energy_perfect_j_per_sleeper=e_perf.tolist(),
        energy_j_per_sleeper_end=e_end.tolist(),
        settlement_mm_per_sleeper=np.asarray(settle).tolist(),
        differential_settlement_mm_per_sleeper=np.asarray(diff).tolist(),
        rate_mm_per_mj=rate_used,
        regression=regression,
        model_runs=len(jobs),
        wall_time_s=wall,
        parameters=parameters,
        provenance=prov,
    )


def load_site_params(
    site: int, params_file: str | os.PathLike[str] | None = None, *, executor: Any = None, **fit_kw: Any
) -> tuple[Any, list[str]]:
    """The model parameters of a site: from a fit TOML, or fitted now.

    Parameters
    ----------
    site : int
        1-4.
    params_file : path, optional
        A ``trackaccel fit --out`` file (or any model TOML). A ``[fit]`` table whose site differs
        from ``site`` is an error. A file without a ``[defect]`` name gets the site's defect.
        None: :func:`trackaccel.fit.fit_site` is run for the site (measured statistics, both
        vehicles) and its parameters are used.
    executor : str or Executor, optional
        For the on-the-fly fit.
    **fit_kw
        Passed to :func:`trackaccel.fit.fit_site`.

    Returns
    -------
    params : ModelParams
    inputs : list of str
        Files read (for provenance).
    """
    if site not in SITE_DEFECTS:
        raise ParameterError(f"site must be 1, 2, 3 or 4, got {site!r}")
    if params_file is None:
        log.info("no parameter file: fitting site %d first", site)
        return fit_site(site, executor=executor, **fit_kw).params, []
    raw = read_params_document(params_file)
    params = with_defect_file(from_dict(raw, source=str(Path(params_file))))
    fitted_site = raw.get("fit", {}).get("site") if isinstance(raw.get("fit"), dict) else None
    if fitted_site is not None and fitted_site != site:
        raise InputError(params_file, f"was fitted for site {fitted_site}, not site {site}", field="fit.site")
    if "name" not in (raw.get("defect") or {}):
        params = params.replace(defect__name=SITE_DEFECTS[site])
    return params, [str(params_file)]


def settlement_and_write(
    site: int,
    out_dir: str | os.PathLike[str],
    *,
    params_file: str | os.PathLike[str] | None = None,
    traffic_file: str | os.PathLike[str] | None = None,
    survey_file: str | os.PathLike[str] | None = None,
    rate_mm_per_mj: float = RATE_MM_PER_MJ,
    period_days: float = PERIOD_DAYS,
    executor: Any = None,
) -> tuple[SettlementResult, list[Path]]:
    """Run :func:`settlement_study` for a site and write its results under ``out_dir``.

    Writes (atomically) ``siteN-settlement.json`` (the ``--json`` object), ``siteN-settlement.csv``
    (one row per sleeper: offset, position, complete, energy over the defect and perfect rail [J],
    settlement and differential settlement [mm]). The figures are the caller's
    (:func:`trackaccel.plots.settlement.save_figures`): the field room does not draw.

    Parameters
    ----------
    site : int
    out_dir : path
    params_file, traffic_file, survey_file : path, optional
        As ``trackaccel settlement --params/--traffic/--survey`` (default traffic: Table 6.1 from
        the catalog; no params file: the site is fitted first).
    rate_mm_per_mj, period_days, executor
        As :func:`settlement_study`.

    Returns
    -------
    result : SettlementResult
    files : list of Path
    """
    out = Path(out_dir)
    params, inputs = load_site_params(site, params_file, executor=executor)
    if traffic_file is None:
        traffic_file = resolve_catalog_path() / "traffic_spectrum.csv"
    cells = read_traffic(traffic_file)
    inputs.append(str(traffic_file))
    survey = None
    if survey_file is not None:
        survey = read_survey(survey_file)
        inputs.append(str(survey_file))
    res = settlement_study(params, cells, site=site, rate_mm_per_mj=rate_mm_per_mj, survey=survey,
                           period_days=period_days, executor=executor, inputs=inputs)
    files = [atomic_write_text(out / f"site{site}-settlement.json", dumps(res.to_dict()) + "\n")]
    lines = ["sleeper,offset,position_m,complete,energy_j,energy_perfect_j,settlement_mm,differential_settlement_mm"]
    for i, off in enumerate(res.sleeper_offsets):
        lines.append(
            f"{i},{off},{res.sleeper_positions_m[i]:.4f},{str(res.complete[i]).lower()},{res.energy_j_per_sleeper[i]:.6g},"
            f"{res.energy_perfect_j_per_sleeper[i]:.6g},{res.settlement_mm_per_sleeper[i]:.6g},"
            f"{res.differential_settlement_mm_per_sleeper[i]:.6g}"
        )
    files.append(atomic_write_text(out / f"site{site}-settlement.csv", "\n".join(lines) + "\n"))
    return res, files
