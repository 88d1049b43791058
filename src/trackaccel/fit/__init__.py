"""Back-fitting the ballast stiffness of a site to its measured sleeper displacements.

The thesis (section 4.11.4) ran its model "with all of the known parameters and vary[ing] the track
stiffness until the value of the displacement agreed with that determined experimentally" (the
110 km/h values of Table 4.3). This module does the same thing, explicitly:

1. For each vehicle (the GM locomotive and AQMH 4228 by default), the model's peak sleeper
   displacement at the site's defect and the reference speed is a function ``w(kb)`` of the
   ballast stiffness per sleeper end. It is evaluated on a coarse log-spaced grid over the
   physical range (in parallel through the executor); the grid both checks that ``w`` is
   strictly decreasing in ``kb`` (so the root is unique) and brackets the root.
2. ``w(kb) = target`` is solved with :func:`scipy.optimize.brentq` on ``ln kb`` inside the grid
   cell that brackets it, to the stated tolerance ``xtol`` (absolute on ``ln kb``, i.e. relative
   on ``kb``). Every model run is cached by ``kb``, so the grid points serve the root finder.
3. The two ends of the statistics' 95% confidence interval are fitted the same way. The targets
   and intervals come from the pooled site statistics by default (one linear model over all
   sites, :func:`trackaccel.stats.pooled_regression`), which give site 4 a finite interval;
   ``stats_model="per-site"`` uses the per-site lines. Because ``w``
   decreases with ``kb``, the upper end of the displacement interval gives the lower end of the
   stiffness interval.
4. The vehicles are combined by weighted least squares in ``ln kb``: each vehicle's
   ``sigma = (ln kb_hi - ln kb_lo) / (2 * 1.96)`` from its fitted interval, weight
   ``1 / sigma^2``. The combined interval is the weighted standard error, inflated by the Birge
   ratio ``sqrt(chi^2 / (n - 1))`` when the vehicles disagree by more than their intervals allow
   (never deflated), so a disagreement between locomotive and wagon widens the interval instead
   of hiding in it. When a target has no interval (Table 4.3's read-off values) the vehicles get
   equal weights (the geometric mean) and there is no combined interval; the per-vehicle spread
   is reported instead.

A target that no stiffness in the range can reach is a :class:`~trackaccel.errors.ModelError`
with one line naming the site, vehicle, target and the range the model spans.

The model itself is reached only through :func:`peak_displacement_mm` and the module-level job
function :func:`_peak_job` (picklable, for process pools and Dask).

The package: :mod:`~trackaccel.fit.result` (ranges, defaults, the result types),
:mod:`~trackaccel.fit.solve` (the monotone root finder and the combination),
:mod:`~trackaccel.fit.targets` (the site statistics the fit aims at), :mod:`~trackaccel.fit.jobs`
(the model's picklable jobs) and :mod:`~trackaccel.fit.site` (:func:`fit_site`, the TOML). Every
name (and the private job functions the benchmarks use) stays importable from ``trackaccel.fit``.

References
----------
Thesis section 4.10 (Table 4.3, displacements at 110 km/h), 4.11.4 (stiffness determination,
Figure 4.28), 4.11.6 (track summary: kb = 35, 17 and 43 MN/m for sites 1, 2 and 3/4).
"""

from __future__ import annotations

from trackaccel.fit.jobs import (  # noqa: F401
    FIT_DT,
    FIT_EVALUATIONS,
    _custom_peak_job,
    _fit_vehicle_job,
    _peak_job,
    _peak_job_default,
    _vehicle_peak,
    peak_displacement_mm,
    site_params,
)
from trackaccel.fit.result import (  # noqa: F401
    FIT_VEHICLES,
    KB_RANGE_N_PER_M,
    N_GRID,
    SITE_DEFECTS,
    STATS_VEHICLE_LABELS,
    THESIS_KB_N_PER_M,
    XTOL,
    FitResult,
    Target,
    VehicleFit,
)
from trackaccel.fit.site import _drop_none, fit_and_write, fit_site, write_fit_toml  # noqa: F401
from trackaccel.fit.solve import (  # noqa: F401
    CachedPeak,
    _check_range,
    check_monotone,
    combine_log_kb,
    fit_vehicle,
    parse_kb_range,
    solve_kb,
)
from trackaccel.fit.targets import (  # noqa: F401
    SOURCES,
    STATS_MODELS,
    _ci_pair,
    _site_statistics_rows,
    _target_files,
    _vehicle_key,
    load_targets,
)

__all__ = [
    "CachedPeak", "FIT_DT", "FIT_EVALUATIONS", "FIT_VEHICLES", "FitResult", "KB_RANGE_N_PER_M",
    "N_GRID", "SITE_DEFECTS", "SOURCES", "STATS_MODELS", "STATS_VEHICLE_LABELS",
    "THESIS_KB_N_PER_M", "Target", "VehicleFit", "XTOL", "check_monotone", "combine_log_kb",
    "fit_and_write", "fit_site", "fit_vehicle", "load_targets", "parse_kb_range",
    "peak_displacement_mm", "site_params", "solve_kb", "write_fit_toml",
]
