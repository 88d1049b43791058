"""The site fit: :func:`fit_site` (targets, every vehicle fitted in parallel, combined) and writing
its result as the model's parameter TOML.
"""

from __future__ import annotations

import functools
import logging
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from trackaccel.errors import ParameterError
from trackaccel.executor import get_executor
from trackaccel.fit.jobs import (
    FIT_DT,
    FIT_EVALUATIONS,
    _custom_peak_job,
    _fit_vehicle_job,
    _peak_job,
    _peak_job_default,
    _vehicle_peak,
    site_params,
)
from trackaccel.fit.result import (
    FIT_VEHICLES,
    KB_RANGE_N_PER_M,
    N_GRID,
    SITE_DEFECTS,
    THESIS_KB_N_PER_M,
    XTOL,
    FitResult,
    Target,
    VehicleFit,
)
from trackaccel.fit.solve import _check_range, combine_log_kb, fit_vehicle
from trackaccel.fit.targets import STATS_MODELS, _target_files, load_targets
from trackaccel.fsutil import atomic_write_text
from trackaccel.io.params import save_params
from trackaccel.jsonable import dumps
from trackaccel.model.params import ModelParams
from trackaccel.model.params import to_dict as params_to_dict
from trackaccel.provenance import provenance

log = logging.getLogger("trackaccel")


def fit_site(
    site: int,
    vehicles: Sequence[str] = ("gm", "aqmh4228"),
    *,
    source: str = "measured",
    targets: Sequence[Target] | None = None,
    reference_speed_kmh: float = 110.0,
    kb_range: tuple[float, float] = KB_RANGE_N_PER_M,
    xtol: float = XTOL,
    n_grid: int = N_GRID,
    base_params: Any = None,
    executor: Any = None,
    catalog: str | None = None,
    peak_fn: Callable[[Any], float] | None = None,
    stats_model: str = "pooled",
    evaluation: str = "newmark",
) -> FitResult:
    """Back-fit the ballast stiffness of a site (``trackaccel fit``).

    Parameters
    ----------
    site : int
        1-4 (defects: site1, site2, none, site4; see :data:`SITE_DEFECTS`).
    vehicles : sequence of str
        ``("gm", "aqmh4228")`` (both, default), or one of them.
    source : str
        Where the targets come from (see :func:`load_targets`); ignored when ``targets`` is given.
    targets : sequence of Target, optional
        Explicit targets (e.g. a synthetic site).
    reference_speed_kmh : float [km/h]
        Speed of the targets and of the model runs (110, as Table 4.3).
    kb_range : (float, float) [N/m]
        Physical range searched (default 5-200 MN/m).
    xtol : float
        Tolerance of the root finder, absolute on ln kb (relative on kb; default 1e-3 = 0.1%).
    n_grid : int
        Log-spaced grid points per vehicle that check monotonicity and bracket the root.
    base_params : ModelParams, optional
        Track, contact and run extent to start from (default: the thesis's model).
    executor : str or Executor, optional
        Where the grid runs go (default ``"local"``; see :func:`trackaccel.executor.get_executor`).
        The root finder's runs are sequential, in this process.
    catalog : str, optional
        Catalog folder.
    peak_fn : callable, optional
        ``peak_fn(params) -> mm`` replacing the model (for tests of the fit logic only).
    stats_model : {"pooled", "per-site"}
        Model of the site statistics that give the targets and their intervals (source
        ``measured`` or a results table): the pooled model (default) or the per-site line.
    evaluation : {"newmark", "default"}
        How the model is evaluated (:func:`peak_displacement_mm`): Newmark at 2e-4 s (default,
        fitted kb within 0.3 % of ``default``'s) or the model's default explicit scheme.

    Returns
    -------
    FitResult
        With ``params`` = ``base_params`` with the fitted kb and the site's defect.

    Raises
    ------
    ModelError
        When no stiffness in the range reproduces a target (one line naming site and vehicle),
        or when the model is not monotone in kb.

    References
    ----------
    Thesis section 4.11.4 (stiffness determination), 4.11.6 (fitted values).
    """
    t0 = time.perf_counter()
    if site not in SITE_DEFECTS:
        raise ParameterError(f"site must be 1, 2, 3 or 4, got {site!r}")
    if not vehicles:
        raise ParameterError("no vehicle to fit")
    lo, hi = _check_range(kb_range)
    if not (math.isfinite(xtol) and 0 < xtol < 0.5):
        raise ParameterError(f"xtol must be in (0, 0.5) (absolute on ln kb), got {xtol!r}")
    if stats_model not in STATS_MODELS:
        raise ParameterError(f"stats model must be one of {', '.join(STATS_MODELS)}, got {stats_model!r}")
    explicit = targets is not None
    if targets is None:
        targets = load_targets(site, vehicles, source, reference_speed_kmh, catalog, stats_model)
    by_vehicle = {t.vehicle: t for t in targets}
    missing = [v for v in vehicles if v not in by_vehicle]
    if missing:
        raise ParameterError(f"no target for vehicle(s) {', '.join(missing)}")
    for t in targets:
        if not (math.isfinite(t.mm) and t.mm > 0):
            raise ParameterError(f"site {site}, {t.vehicle}: target displacement must be > 0 mm, got {t.mm!r}")

    if evaluation not in FIT_EVALUATIONS:
        raise ParameterError(f"evaluation must be one of {', '.join(FIT_EVALUATIONS)}, got {evaluation!r}")
    if peak_fn is None:
        job: Callable[[tuple[Any, float]], float] = _peak_job if evaluation == "newmark" else _peak_job_default
    else:
        job = functools.partial(_custom_peak_job, peak_fn)
    grid = [float(k) for k in np.geomspace(lo, hi, n_grid)]
    params_v = {v: site_params(site, FIT_VEHICLES[v], reference_speed_kmh, None, base_params) for v in vehicles}
    fits: list[VehicleFit] = []
    own = executor is None or isinstance(executor, str)
    ex = get_executor(executor) if own else executor
    try:
        ex_desc = ex.describe()
        if len(vehicles) > 1 and ex.workers > 1:
            # one whole fit (grid + Brent) per vehicle, the vehicles in parallel
            fits = ex.map(_fit_vehicle_job,
                          [(params_v[v], by_vehicle[v], (lo, hi), xtol, n_grid, job, f"site {site}, {v}") for v in vehicles],
                          desc=f"fit site {site}")
        else:
            # one vehicle (or one worker): the grid runs in parallel, Brent's steps in this process
            jobs = [(params_v[v], k) for v in vehicles for k in grid]
            grid_mm = ex.map(job, jobs, desc=f"fit site {site}: grid")
            for iv, v in enumerate(vehicles):
                peak = _vehicle_peak(params_v[v], job, f"site {site}, {v}")
                for k, mm in zip(grid, grid_mm[iv * n_grid:(iv + 1) * n_grid], strict=True):
                    peak.cache[k] = float(mm)
                peak.runs = n_grid
                fits.append(fit_vehicle(peak, by_vehicle[v], (lo, hi), xtol, n_grid))
    finally:
        if own:
            ex.close()
    for f in fits:
        log.info("site %d %s: kb = %.4g N/m (%d runs)", site, f.vehicle, f.kb_n_per_m, f.model_runs)
    kb, ci, rule = combine_log_kb(fits)
    base = base_params
    if base is None:
        base = ModelParams()
    fitted = base.replace(track__kb=kb, defect__name=SITE_DEFECTS[site])
    runs = sum(f.model_runs for f in fits)
    parameters = {
        "site": site,
        "defect": SITE_DEFECTS[site],
        "vehicles": list(vehicles),
        "source": "explicit targets" if explicit else source,
        "stats_model": None if explicit or source == "table4.3" else stats_model,
        "targets": [{"vehicle": t.vehicle, "mm": t.mm, "ci95_mm": list(t.ci95_mm) if t.ci95_mm else None,
                     "n": t.n, "source": t.source} for t in targets],
        "reference_speed_kmh": reference_speed_kmh,
        "kb_range_n_per_m": [lo, hi],
        "xtol_ln_kb": xtol,
        "n_grid": n_grid,
        "model_evaluation": None if peak_fn is not None else (
            {"scheme": "newmark", "dt_s": FIT_DT} if evaluation == "newmark" else {"scheme": "default"}),
        "root_finder": "scipy.optimize.brentq on ln(kb) inside the bracketing grid cell",
        "executor": ex_desc,
    }
    prov = provenance(
        inputs=[] if explicit else _target_files(source, catalog),
        params={"fit": parameters, "base_model": params_to_dict(base)},
        steps=[{"name": "fit_kb", "model_runs": runs, "vehicles": [f.vehicle for f in fits]}],
    )
    return FitResult(
        site=site,
        kb_n_per_m=kb,
        kb_ci95_n_per_m=ci,
        target_mm={f.vehicle: f.target_mm for f in fits},
        vehicles=fits,
        model_runs=runs,
        wall_time_s=time.perf_counter() - t0,
        combine_rule=rule,
        thesis_kb_n_per_m=THESIS_KB_N_PER_M.get(site),
        parameters=parameters,
        params=fitted,
        provenance=prov,
    )


def write_fit_toml(result: FitResult, path: Any) -> Any:
    """Write the fitted parameters as TOML that ``trackaccel simulate --params FILE`` reads.

    The ``[track]``, ``[vehicle]``, ``[contact]``, ``[run]`` and ``[defect]`` sections are the
    model's own (:func:`trackaccel.model.params.save_params`); a ``[fit]`` table records the
    fitted stiffness, its interval, the targets and a ``[provenance]`` table the inputs and
    parameters (both ignored by the model's loader).

    Parameters
    ----------
    result : FitResult
    path : path
        Written atomically.

    Returns
    -------
    Path
    """
    d = result.to_dict()
    fit_table: dict[str, Any] = {
        "site": result.site,
        "kb_n_per_m": result.kb_n_per_m,
        "combine_rule": result.combine_rule,
        "model_runs": result.model_runs,
        "vehicles": [
            {k: v for k, v in veh.items() if v is not None and k not in ("grid_kb_n_per_m", "grid_mm")}
            for veh in d["vehicles"]
        ],
    }
    if result.kb_ci95_n_per_m:
        fit_table["kb_ci95_n_per_m"] = list(result.kb_ci95_n_per_m)
    if result.thesis_kb_n_per_m:
        fit_table["thesis_kb_n_per_m"] = result.thesis_kb_n_per_m
    prov = result.provenance or provenance(params=_drop_none(result.parameters),
                                            steps=[{"name": "fit_kb", "model_runs": result.model_runs}])
    return save_params(result.params, path, extra={"fit": _drop_none(fit_table), "provenance": _drop_none(prov)})


def _drop_none(obj: Any) -> Any:
    """TOML has no null: drop None values recursively."""
    if isinstance(obj, dict):
        return {str(k): _drop_none(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, (list, tuple)):
        return [_drop_none(v) for v in obj if v is not None]
    return obj


def fit_and_write(site: int, out_dir: Any, **fit_kw: Any) -> tuple[FitResult, list[Any]]:
    """Fit a site and write ``siteN.toml`` (the fitted parameters) and ``siteN.json`` (the result).

    For pipeline stages and reports: both files are written atomically under ``out_dir``.

    Parameters
    ----------
    site : int
    out_dir : path
    **fit_kw
        Passed to :func:`fit_site` (``source``, ``vehicles``, ``kb_range``, ``xtol``, ``executor`` ...).

    Returns
    -------
    result : FitResult
    files : list of Path
        ``[toml, json]``.
    """
    out = Path(out_dir)
    res = fit_site(site, **fit_kw)
    toml_path = write_fit_toml(res, out / f"site{site}.toml")
    json_path = atomic_write_text(out / f"site{site}.json", dumps(res.to_dict()) + "\n")
    return res, [toml_path, json_path]
