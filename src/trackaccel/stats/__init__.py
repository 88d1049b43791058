"""Site statistics of peak sleeper displacement: per site and vehicle class, against speed.

From the thesis's measured table (``peak_displacements.csv``) or any results table with the same
key columns, this module gives per site and vehicle class the count, mean and standard deviation
of the peak displacement, a regression of peak displacement on speed with its 95 % confidence
band, and the estimate at a reference speed (110 km/h, as Table 4.3) with a 95 % confidence
interval of the mean response (Student t).

Models
------
``"pooled"`` (default, :func:`pooled_regression`)
    one linear model over all groups, fitted with statsmodels OLS: an intercept per site and
    class, one speed slope per vehicle class, one residual variance; a site with few runs (site 4:
    three) borrows the slope and the scatter of the others. :func:`pooling_check` tests the
    pooling (F test of equal slopes across sites; residuals by site).
``"per-site"`` (:func:`speed_regression`)
    a separate least-squares line per site and class, the thesis's method.

Input columns (see ``docs/stats.md``)
-------------------------------------
required
    ``site`` (1-4), ``speed_kmh`` [km/h, 0-200], and a displacement column: ``displacement_mm``
    or ``peak_displacement_mm`` [mm].
vehicle (one of, in this order of preference)
    ``vehicle_class`` (a class label), ``vehicle`` (one vehicle id per row, e.g. ``GM46``,
    ``4228``) or ``vehicles`` (the window's bogie owners, ``|``-separated, e.g. ``GM46|GM47``; a
    window whose vehicles fall in several classes counts once for each class it contains).
optional
    ``run`` (needed for the ``"bogie"`` and ``"run"`` units), ``letter`` or ``window`` (bogie key).

Unit of observation
-------------------
``"run"`` (default)
    the largest value of the class in each run (the train maximum per class). This is the unit
    whose regression reproduces Table 4.3 (see ``docs/stats.md``: within 0.2 mm in 6 of 8 cells).
``"bogie"``
    the largest value per bogie window and vehicle (``run``, ``letter``/``window``, ``vehicle``).
``"value"``
    every row (each axle column of the result tables).

The package
-----------
:mod:`~trackaccel.stats.observations` (the input tables, one observation per unit),
:mod:`~trackaccel.stats.regression` (the per-site line), :mod:`~trackaccel.stats.pooled` (the pooled
model), :mod:`~trackaccel.stats.pooling` (its check), :mod:`~trackaccel.stats.site_table` (the
statistics table) and :mod:`~trackaccel.stats.thesis` (the comparison with Table 4.3). Every name
stays importable from ``trackaccel.stats``.

References
----------
Thesis sec. 4.10 (Figs 4.20-4.27, Table 4.3), sec. 4.6 (Table 4.1), Appendix 3 result tables.
"""

from __future__ import annotations

from trackaccel.stats.observations import (  # noqa: F401
    DISPLACEMENT_COLUMNS,
    UNITS,
    _bogie_key,
    _read_parquet_folder,
    load_observations,
    observations,
    read_results_table,
)
from trackaccel.stats.pooled import (  # noqa: F401
    MODELS,
    POOLED_METHOD,
    GroupLine,
    PooledFit,
    _group_keys,
    line_band,
    pooled_regression,
    row_band,
)
from trackaccel.stats.pooling import (  # noqa: F401
    FTest,
    PoolingCheck,
    _f_test,
    _residual_summary,
    pooling_check,
    pooling_check_from_observations,
)
from trackaccel.stats.regression import REFERENCE_SPEED_KMH, Regression, speed_regression  # noqa: F401
from trackaccel.stats.site_table import (  # noqa: F401
    _STAT_SCHEMA,
    _test_cols,
    filter_statistics,
    site_statistics,
    stats_rows_for_json,
)
from trackaccel.stats.thesis import (  # noqa: F401
    CORK_SOURCE,
    TABLE_4_3_SOURCE,
    compare_with_table_4_3,
    cork_block_maxima,
)

__all__ = [
    "REFERENCE_SPEED_KMH", "UNITS", "MODELS", "Regression", "speed_regression", "GroupLine",
    "PooledFit", "pooled_regression", "line_band", "row_band", "FTest", "PoolingCheck",
    "pooling_check", "pooling_check_from_observations", "observations", "read_results_table",
    "site_statistics", "load_observations", "filter_statistics", "compare_with_table_4_3",
    "cork_block_maxima", "stats_rows_for_json",
]
