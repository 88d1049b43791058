"""Intervals from the studies: each method's stored error quantiles and the model fit's model error.

:func:`derive_error_quantiles` (from the issue-4 study's tables) and :func:`derive_model_error`
(from the matrix study's mismatch cases) make the package data files with their provenance;
:data:`ERROR_STATS` / :data:`ERROR_QUANTILES` are the stored quantiles, :func:`peak_interval`
turns them into an interval for a reported peak.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable
from typing import Any

import numpy as np

from trackaccel.errors import ParameterError
from trackaccel.synth.cases import (
    MISMATCH_SETS,
)

log = logging.getLogger("trackaccel")


# ----------------------------------------------------------------------------------------------
# intervals
# ----------------------------------------------------------------------------------------------

#: Study labels (:func:`study_methods`) -> registry preset names whose error quantiles are kept.
QUANTILE_LABELS: dict[str, str] = {
    "thesis (fft, 15 Hz)": "thesis",
    "fft 5 Hz": "fft-5hz",
    "fft-low (2 Hz, long pads)": "fft-low",
    "model-fit": "model-fit",
}
#: The stored quantiles (package data, with provenance): :func:`derive_error_quantiles`.
QUANTILES_FILE = "error_quantiles.json"
#: Seeds of the study windows the stored quantiles come from; tests of the default must use others.
QUANTILE_SEEDS: tuple[int, ...] = (1, 2)


def derive_error_quantiles(study_files, labels: dict[str, str] | None = None) -> dict[str, Any]:
    """Error statistics and 2.5/97.5 % quantiles per method from study tables, with provenance.

    Parameters
    ----------
    study_files : iterable of path
        Parquet tables written by the study (:func:`run_study` rows: ``method``, ``seed``,
        ``rel_error`` ...). Every row of a kept method is pooled.
    labels : dict, optional
        Study label -> registry name (default :data:`QUANTILE_LABELS`).

    Returns
    -------
    dict
        ``methods``: registry name -> ``q025``, ``q975``, ``bias``, ``spread``, ``mare``, ``n``,
        ``seeds``, ``speeds_kmh``, ``label``; ``provenance``: the files and their SHA-256.

    References
    ----------
    Issue 4, item 4; docs/accuracy.md ("Uncertainty intervals").
    """
    import polars as pl

    from trackaccel.provenance import file_sha256

    labels = labels or QUANTILE_LABELS
    files = [str(f) for f in study_files]
    df = pl.concat([pl.read_parquet(f).select("site", "vehicle", "speed_kmh", "seed", "method", "noise", "rel_error")
                    for f in files], how="vertical")
    out: dict[str, Any] = {}
    for label, name in labels.items():
        sub = df.filter(pl.col("method") == label)
        if sub.height == 0:
            continue
        e = sub["rel_error"].to_numpy()
        q = np.quantile(e, [0.025, 0.975])
        out[name] = {"label": label, "n": int(e.size), "q025": float(q[0]), "q975": float(q[1]),
                     "bias": float(e.mean()), "spread": float(e.std(ddof=1)), "mare": float(np.abs(e).mean()),
                     "seeds": sorted(int(x) for x in sub["seed"].unique()),
                     "speeds_kmh": sorted(float(x) for x in sub["speed_kmh"].unique()),
                     "noise": sorted(str(x) for x in sub["noise"].unique())}
    return {"format": "trackaccel-error-quantiles", "methods": out,
            "provenance": {"inputs": [{"file": f, "sha256": file_sha256(f)} for f in files],
                           "made_by": "trackaccel.accuracy.derive_error_quantiles",
                           "study": "run_study(source='model', noise='realistic'), window truth from the model"}}


#: The model error of the model fit (package data, with provenance): :func:`derive_model_error`.
MODEL_ERROR_FILE = "model_error.json"
#: Seeds of the mismatch-case study the stored model error comes from: the matrix study's
#: seed-1 records (docs/accuracy/tables.md). Coverage checks use others: the matrix's seed 2,
#: the tests' seed 7.
MODEL_ERROR_SEEDS: tuple[int, ...] = (1,)
#: Grid of the factor on the fit's own sigma searched by :func:`derive_model_error`.
SIGMA_SCALE_GRID: tuple[float, ...] = tuple(round(1.0 + 0.05 * i, 2) for i in range(81))
#: Grid of the model error's half-width about its bias searched by the ``joint`` rule of
#: :func:`derive_model_error`.
FLOOR_GRID: tuple[float, ...] = tuple(round(0.01 * i, 2) for i in range(41))
#: Grid of the model error's half-width in ``log(1 + e)`` about its bias searched by the
#: ``separate`` rule of :func:`derive_model_error`.
LOG_HALF_WIDTH_GRID: tuple[float, ...] = tuple(round(0.005 * i, 3) for i in range(161))
#: Rules of :func:`derive_model_error`.
MODEL_ERROR_RULES = ("quantiles", "joint", "separate")


def derive_model_error(study_files, *, method: str = "process-record", base_level: str = "none",
                       target: float = 0.95, name: str = "model-fit",
                       seeds: Iterable[int] | None = None, rule: str = "quantiles") -> dict[str, Any]:
    """The model fit's model-error term from a mismatch-case study, with provenance.

    The study (:func:`run_matrix` rows of ``method`` with the case's context, written as
    Parquet) holds the fit's relative peak error ``e`` and its own noise sigma ``fit_sigma_rel``
    on in-model and mismatch records at several noise levels. Then:

    * ``q025``, ``q975``, ``bias``: the 2.5/97.5 % quantiles and mean of ``e`` over the MISMATCH
      records at ``base_level`` (no noise: what the model cannot express, alone);
    * ``sigma_scale``: the smallest factor ``k`` (:data:`SIGMA_SCALE_GRID`) on the fit's own
      sigma with which the combined interval (:func:`trackaccel.estimate.interval.model_fit_interval`)
      covers at least ``target`` of the records (in-model and mismatch) at every noisy level of
      the study (``base_level`` is covered by the quantiles' construction; its coverage is
      reported).

    ``rule="joint"`` instead chooses the model error's half-width ``m`` about the bias (``q025 = bias
    - m``, ``q975 = bias + m``; :data:`FLOOR_GRID`) and ``sigma_scale`` together: of the pairs
    with which every level (``base_level`` too) is covered at >= ``target``, the one with the
    narrowest median interval over all the records (ties: the smaller ``m``). The fit's own sigma
    grows with its misfit, and a truth outside the model leaves a misfit, so part of the model
    error is carried by the record's own sigma; the mismatch quantiles of the ``quantiles`` rule
    widen every record's interval by the worst mismatch case's error (kept as
    ``empirical_q025`` / ``empirical_q975``).

    ``rule="separate"`` keeps the fit's own sigma as it is (``sigma_scale`` 1: the record's noise,
    calibrated on in-model records) and makes the model error its own term, combined in
    ``log(1 + e)`` (``space="log"`` of :class:`trackaccel.estimate.interval.ModelError`): the bias
    is the mismatch records' mean error at ``base_level``; the half-widths about ``log(1 + bias)``
    are equal-tailed: each side's ``m_lo``, ``m_hi`` the smallest on :data:`LOG_HALF_WIDTH_GRID`
    beyond which at most ``(1 - target) / 2`` of every level's records lie (so every level is
    covered at >= ``target``); ``q025 = exp(log(1 + bias) - m_lo) - 1``,
    ``q975 = exp(log(1 + bias) + m_hi) - 1``.
    ``in_model_sigma_scale`` (reported, not used) is the factor the in-model records alone would
    need on their sigma for ``target`` at every noisy level without any model error: near 1 when
    the sigma is calibrated.

    ``seeds`` selects the records the term is derived from (the others stay held out).

    Returns
    -------
    dict
        ``methods``: ``name`` -> ``q025``, ``q975``, ``bias``, ``sigma_scale``, ``n``,
        ``case_sets``, ``per_set`` (MARE, bias, max per set at ``base_level``), ``coverage``
        (per level, with the derived term), ``median_width_ratio`` (per level);
        ``provenance``: seeds, combinations, levels, case sets, date, input files and SHA-256.
    """
    import datetime

    import polars as pl

    from trackaccel.estimate.interval import ModelError, model_fit_interval
    from trackaccel.provenance import file_sha256

    files = [str(f) for f in study_files]
    df = pl.concat([pl.read_parquet(f).select("noise", "case_set", "site", "vehicle", "speed_kmh", "seed", "method",
                                              "true_peak_mm", "est_peak_mm", "rel_error", "fit_sigma_rel", "error")
                    for f in files], how="vertical")
    df = df.filter((pl.col("method") == method) & pl.col("error").is_null()
                   & pl.col("case_set").is_in(["in-model", *MISMATCH_SETS]))
    if seeds is not None:
        df = df.filter(pl.col("seed").is_in([int(x) for x in seeds]))
    if df.height == 0:
        raise ParameterError(f"no rows of method {method!r} on in-model/mismatch sets in {', '.join(files)}")
    base = df.filter((pl.col("noise") == base_level) & pl.col("case_set").is_in(list(MISMATCH_SETS)))
    if base.height < 20:
        raise ParameterError(f"need >= 20 mismatch rows at level {base_level!r}, got {base.height}")
    if rule not in MODEL_ERROR_RULES:
        raise ParameterError(f"rule must be one of {', '.join(MODEL_ERROR_RULES)}, got {rule!r}")
    e = base["rel_error"].to_numpy()
    q_emp = np.quantile(e, [0.025, 0.975])
    q: tuple[float, float] = (float(q_emp[0]), float(q_emp[1]))
    bias = float(e.mean())
    levels = list(dict.fromkeys(df["noise"].to_list()))
    space = "log" if rule == "separate" else "linear"

    def coverage(k: float) -> tuple[dict[str, float], dict[str, float]]:
        me = ModelError(float(q[0]), float(q[1]), bias, "derivation", k, space)
        cov, wid = {}, {}
        for lv in levels:
            sub = df.filter(pl.col("noise") == lv)
            hits, ws = [], []
            for est, true, sg in zip(sub["est_peak_mm"], sub["true_peak_mm"], sub["fit_sigma_rel"], strict=True):
                iv = model_fit_interval(None if sg is None or not math.isfinite(sg) else sg, me)
                if iv is None:  # no model error given: no interval to score
                    continue
                lo, hi = iv.apply(est)
                hits.append(lo <= true <= hi)
                ws.append(iv.width_ratio())
            cov[lv], wid[lv] = float(np.mean(hits)), float(np.median(ws))
        return cov, wid

    extra: dict[str, Any] = {}
    if rule == "joint":
        q, k_best = _joint_floor_and_scale(df, bias, target)
    elif rule == "separate":
        q, k_best = _separate_half_width(df, bias, target), 1.0
        extra = {"space": "log", "log_half_width_lo": math.log1p(bias) - math.log1p(q[0]),
                 "log_half_width_hi": math.log1p(q[1]) - math.log1p(bias),
                 "in_model_sigma_scale": _in_model_scale(df, target)}
    else:
        # coverage grows with k: bisect the grid for the first k that reaches the target everywhere
        # (no noisy level in the study: k stays 1)
        lo_i, hi_i = 0, (len(SIGMA_SCALE_GRID) - 1 if len(levels) > 1 else 0)
        while lo_i < hi_i:
            mid = (lo_i + hi_i) // 2
            if min(v for lv, v in coverage(SIGMA_SCALE_GRID[mid])[0].items() if lv != base_level) >= target:
                hi_i = mid
            else:
                lo_i = mid + 1
        k_best = SIGMA_SCALE_GRID[lo_i]
    cov, wid = coverage(k_best)
    per_set = {}
    for cs in dict.fromkeys(base["case_set"].to_list()):
        es = base.filter(pl.col("case_set") == cs)["rel_error"].to_numpy()
        per_set[cs] = {"n": int(es.size), "mare": float(np.abs(es).mean()), "bias": float(es.mean()),
                       "max_abs": float(np.abs(es).max())}
    out = {name: {"q025": float(q[0]), "q975": float(q[1]), "bias": bias, "sigma_scale": k_best, "n": int(e.size),
                  "rule": rule, "empirical_q025": float(q_emp[0]), "empirical_q975": float(q_emp[1]),
                  "case_sets": sorted(set(base["case_set"].to_list()), key=list(MISMATCH_SETS).index),
                  "base_level": base_level, "per_set": per_set, "target_coverage": target,
                  "coverage": cov, "median_width_ratio": wid,
                  "n_per_level": {lv: int(df.filter(pl.col("noise") == lv).height) for lv in levels}, **extra}}
    combos = sorted({(int(a), str(b), float(c)) for a, b, c in
                     zip(df["site"], df["vehicle"], df["speed_kmh"], strict=True)})
    return {"format": "trackaccel-model-error", "methods": out,
            "provenance": {"seeds": sorted(int(x) for x in df["seed"].unique()), "combos": [list(c) for c in combos],
                           "levels": levels, "case_sets": sorted(set(df["case_set"].to_list()),
                                                                 key=["in-model", *MISMATCH_SETS].index),
                           "method": method, "date": datetime.datetime.now(datetime.UTC).date().isoformat(),
                           "made_by": "trackaccel.accuracy.derive_model_error",
                           "study": "run_matrix(methods={'process-record': ...}, source='model'), single-pass "
                                    "records, one vehicle (two bogies) each",
                           "inputs": [{"file": f, "sha256": file_sha256(f)} for f in files]}}


def _joint_floor_and_scale(df, bias: float, target: float) -> tuple[tuple[float, float], float]:
    """The ``joint`` rule of :func:`derive_model_error`: ((q025, q975), sigma_scale)."""
    from trackaccel.estimate.interval import Z95

    est = df["est_peak_mm"].to_numpy().astype(float)
    true = df["true_peak_mm"].to_numpy().astype(float)
    sg = np.nan_to_num(df["fit_sigma_rel"].fill_null(float("nan")).to_numpy().astype(float), nan=0.0)
    lv = df["noise"].to_numpy()
    groups = [lv == x for x in dict.fromkeys(lv.tolist())]

    def score(m: float, k: float) -> tuple[float, float]:
        """(least coverage over the levels, median width): as model_fit_interval computes them."""
        half = np.hypot(m, Z95 * k * sg)
        q_lo = np.maximum(bias - half, -0.99)
        q_hi = bias + half
        hit = (est / (1 + q_hi) <= true) & (true <= est / (1 + q_lo))
        return min(float(hit[g].mean()) for g in groups), float(np.median((1 + q_hi) / (1 + q_lo)))

    best: tuple[float, float, float] | None = None  # (median width, m, k)
    for m in FLOOR_GRID:
        if bias - m <= -1:
            break
        lo_i, hi_i = 0, len(SIGMA_SCALE_GRID) - 1
        if score(m, SIGMA_SCALE_GRID[hi_i])[0] < target:
            continue  # no scale on the grid covers with this floor
        while lo_i < hi_i:
            mid = (lo_i + hi_i) // 2
            if score(m, SIGMA_SCALE_GRID[mid])[0] >= target:
                hi_i = mid
            else:
                lo_i = mid + 1
        k = SIGMA_SCALE_GRID[lo_i]
        w = score(m, k)[1]
        if best is None or w < best[0] - 1e-12:
            best = (w, m, k)
    if best is None:
        raise ParameterError(f"no model-error half-width <= {FLOOR_GRID[-1]} and sigma scale <= "
                             f"{SIGMA_SCALE_GRID[-1]} covers {target:.0%} of every level")
    _, m, k = best
    return (bias - m, bias + m), k


def _separate_half_width(df, bias: float, target: float) -> tuple[float, float]:
    """The ``separate`` rule of :func:`derive_model_error`: (q025, q975) of the equal-tailed
    interval in ``log(1 + e)`` about ``log(1 + bias)``: each side's half-width the smallest on
    :data:`LOG_HALF_WIDTH_GRID` beyond which at most ``(1 - target) / 2`` of every level's
    records lie, with the fit's sigma as it is (the mismatch errors are skewed: a void or a
    hanging sleeper reads high, a vehicle without a preset either way)."""
    from trackaccel.estimate.interval import Z95

    est, true, sg, groups = _arrays(df)
    beta = math.log1p(bias)
    with np.errstate(divide="ignore", invalid="ignore"):
        ell = np.log(est / true)  # log(1 + e); a peak <= 0 is never covered
    ell = np.where(np.isfinite(ell), ell, np.inf)
    noise = Z95 * sg
    tail = (1 - target) / 2
    out = []
    for sign in (-1.0, 1.0):
        for m in LOG_HALF_WIDTH_GRID:
            beyond = sign * (ell - beta) > np.hypot(m, noise)
            if max(float(beyond[g].mean()) for g in groups) <= tail + 1e-12:
                out.append(m)
                break
        else:
            raise ParameterError(f"no model-error half-width <= {LOG_HALF_WIDTH_GRID[-1]} in log(1 + e) leaves "
                                 f"at most {tail:.1%} of every level {'below' if sign < 0 else 'above'} the interval")
    return math.expm1(beta - out[0]), math.expm1(beta + out[1])


def _in_model_scale(df, target: float) -> float | None:
    """The smallest factor on the fit's sigma (:data:`SIGMA_SCALE_GRID`, and below 1 in steps of
    0.05) with which ``+/- 1.96 k sigma`` about 0 in ``log(1 + e)`` covers ``target`` of the
    in-model records at every noisy level (None: no such records or no factor)."""
    import polars as pl

    from trackaccel.estimate.interval import Z95

    sub = df.filter((pl.col("case_set") == "in-model") & (pl.col("noise") != "none"))
    if sub.height == 0:
        return None
    est, true, sg, groups = _arrays(sub)
    with np.errstate(divide="ignore", invalid="ignore"):
        ell = np.abs(np.log(est / true))
    for k in (*(round(0.05 * i, 2) for i in range(1, 20)), *SIGMA_SCALE_GRID):
        if min(float((ell[g] <= Z95 * k * sg[g]).mean()) for g in groups) >= target:
            return float(k)
    return None


def _arrays(df):
    """est, true, sigma (0 where missing) and each level's mask of a derivation table."""
    est = df["est_peak_mm"].to_numpy().astype(float)
    true = df["true_peak_mm"].to_numpy().astype(float)
    sg = np.nan_to_num(df["fit_sigma_rel"].fill_null(float("nan")).to_numpy().astype(float), nan=0.0)
    lv = df["noise"].to_numpy()
    return est, true, sg, [lv == x for x in dict.fromkeys(lv.tolist())]


def _load_quantiles() -> dict[str, dict[str, Any]]:
    import json
    from importlib import resources

    try:
        text = resources.files("trackaccel").joinpath("data", QUANTILES_FILE).read_text(encoding="utf-8")
    except (FileNotFoundError, OSError):  # pragma: no cover - broken install
        log.warning("trackaccel data file %s missing: no peak intervals", QUANTILES_FILE)
        return {}
    return dict(json.loads(text)["methods"])


#: Error statistics of each method (registry names) at realistic noise, truth from the bundled
#: model, pooled over the study's windows of seeds 1 and 2 (84 windows for ``model-fit``, one fit
#: per whole train; 48 for the others): ``src/trackaccel/data/error_quantiles.json``.
ERROR_STATS: dict[str, dict[str, Any]] = _load_quantiles()
#: 2.5 % and 97.5 % quantiles of the relative peak error (registry names; the batch and
#: ``trackaccel process`` look them up). ``quiet`` and ``fft-inverse`` have none: their lower
#: quantile is -100 % (an interval without an upper end).
ERROR_QUANTILES: dict[str, tuple[float, float]] = {k: (v["q025"], v["q975"]) for k, v in ERROR_STATS.items()}

# The default method with context (the model fit) and the FFT preset without it are
# :data:`trackaccel.estimate.methods.DEFAULT_METHOD` and :data:`~trackaccel.estimate.methods.CONTEXT_FREE_PRESET`
# (re-exported by :mod:`trackaccel.accuracy`: one constant, defined there).
#: Largest relative error of a single window expected of the default (its 97.5 % |error|
#: quantile at realistic noise, rounded up).
DEFAULT_WINDOW_BOUND = 0.30


def caveat(preset: str) -> str | None:
    """One line on what a method's peak means, from the study (None when the preset has no stats)."""
    st = ERROR_STATS.get(preset)
    if st is None:
        return None
    return (f"context-free result (no run context: bogies, speed, site unknown): preset {preset} has a measured "
            f"bias of {100 * st['bias']:+.0f} % (spread {100 * st['spread']:.0f} %, {st['n']} synthetic windows at "
            f"realistic noise); the true peak is likely in [p/{1 + st['q975']:.3f}, p/{1 + st['q025']:.3f}]; give "
            f"the run (and the catalog) for the model fit")


def peak_interval(peak_mm: float, q_lo: float, q_hi: float) -> tuple[float, float]:
    """Interval for the true peak from a reported one and the method's error quantiles.

    With ``est = true (1 + e)`` and ``q_lo <= e <= q_hi`` for 95 % of windows, the truth lies in
    ``[est / (1 + q_hi), est / (1 + q_lo)]``.
    """
    if not (-1 < q_lo <= q_hi):
        raise ParameterError(f"need -1 < q_lo <= q_hi, got {q_lo}, {q_hi}")
    return peak_mm / (1 + q_hi), peak_mm / (1 + q_lo)
