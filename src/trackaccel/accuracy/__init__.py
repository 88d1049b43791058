"""Accuracy of the displacement against synthetic ground truth (issue 4, item 4; issue 10).

Two studies live here, each in its own module; every name is importable from
``trackaccel.accuracy`` as before the split:

:mod:`.window_study` (issue 4)
    :func:`run_study`: bogie-pair windows cut from trains of several vehicles, one noise level,
    the methods as functions returning a peak; :func:`noise_floor`.
:mod:`.intervals`
    the stored error quantiles (:data:`ERROR_QUANTILES`, :func:`peak_interval`) and the model
    fit's model error (:func:`derive_model_error`), with provenance.
:mod:`.matrix` (issue 10)
    :func:`run_matrix`: single-pass records (:mod:`trackaccel.synth.cases`) at every named noise
    level, in every case set, every method (:func:`matrix_methods`) scored on its peak error and
    on the coverage and width of its 95 % interval.
:mod:`.tables`
    :func:`matrix_markdown` writes the tables of ``docs/accuracy/tables.md``.

:data:`DEFAULT_METHOD` and :data:`CONTEXT_FREE_PRESET` are the estimation layer's
(:mod:`trackaccel.estimate.methods`).

References
----------
Thesis 4.9 (processing), 4.10 (peak displacements), 4.7 (windows); issues 4 and 10.
"""

from __future__ import annotations

from trackaccel.accuracy.intervals import (
    DEFAULT_WINDOW_BOUND,
    ERROR_QUANTILES,
    ERROR_STATS,
    MODEL_ERROR_FILE,
    MODEL_ERROR_SEEDS,
    QUANTILE_LABELS,
    QUANTILE_SEEDS,
    QUANTILES_FILE,
    SIGMA_SCALE_GRID,
    _load_quantiles,
    caveat,
    derive_error_quantiles,
    derive_model_error,
    peak_interval,
)
from trackaccel.accuracy.matrix import (
    FULL_COMBOS,
    QUICK_COMBOS,
    WIDE_INTERVAL_RATIO,
    MethodResult,
    StudyMethod,
    _context_free,
    _level_noise,
    _matrix_part,
    _matrix_row,
    _pass_model_fit,
    _pass_registry,
    _process_record,
    _quantile_interval,
    case_context,
    expand_case_sets,
    expand_levels,
    matrix_methods,
    merge_matrix,
    rescore_model_fit,
    run_matrix,
    run_matrix_jobs,
    summarise_matrix,
)
from trackaccel.accuracy.tables import (
    SUMMARY_GROUPS,
    _pct,
    level_summary_markdown,
    matrix_markdown,
)
from trackaccel.accuracy.window_study import (
    FS,
    GUESS_OFFSET_S,
    KB_GRID,
    KB_GRID_MODEL,
    SITES,
    SPEEDS_KMH,
    VEHICLES,
    Case,
    StudyResult,
    _model_fit,
    _presets,
    _registry_method,
    make_case,
    noise_floor,
    run_study,
    study_methods,
    summarise,
)
from trackaccel.estimate.methods import CONTEXT_FREE_PRESET, DEFAULT_METHOD

__all__ = [
    "CONTEXT_FREE_PRESET",
    "Case",
    "DEFAULT_METHOD",
    "DEFAULT_WINDOW_BOUND",
    "ERROR_QUANTILES",
    "ERROR_STATS",
    "FS",
    "FULL_COMBOS",
    "GUESS_OFFSET_S",
    "KB_GRID",
    "KB_GRID_MODEL",
    "MODEL_ERROR_FILE",
    "MODEL_ERROR_SEEDS",
    "MethodResult",
    "QUANTILES_FILE",
    "QUANTILE_LABELS",
    "QUANTILE_SEEDS",
    "QUICK_COMBOS",
    "SIGMA_SCALE_GRID",
    "SITES",
    "SPEEDS_KMH",
    "SUMMARY_GROUPS",
    "StudyMethod",
    "StudyResult",
    "VEHICLES",
    "WIDE_INTERVAL_RATIO",
    "_context_free",
    "_level_noise",
    "_load_quantiles",
    "_matrix_part",
    "_matrix_row",
    "_model_fit",
    "_pass_model_fit",
    "_pass_registry",
    "_pct",
    "_presets",
    "_process_record",
    "_quantile_interval",
    "_registry_method",
    "case_context",
    "caveat",
    "derive_error_quantiles",
    "derive_model_error",
    "expand_case_sets",
    "expand_levels",
    "level_summary_markdown",
    "make_case",
    "matrix_markdown",
    "matrix_methods",
    "merge_matrix",
    "noise_floor",
    "peak_interval",
    "rescore_model_fit",
    "run_matrix",
    "run_matrix_jobs",
    "run_study",
    "study_methods",
    "summarise",
    "summarise_matrix",
]
