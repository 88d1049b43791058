"""The issue-10 matrix study: every method at every noise level, in and outside the fit's model.

Single-pass records (:mod:`trackaccel.synth.cases`) at every named noise level, in every case set
(in the fit's model with and without the run's context, and truths the fit's model does not
contain), every method (:func:`matrix_methods`) scored on its peak error and on the coverage and
width of its 95 % interval (:func:`run_matrix`, :func:`summarise_matrix`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from trackaccel.accuracy.intervals import ERROR_QUANTILES, peak_interval
from trackaccel.accuracy.window_study import FS, KB_GRID, KB_GRID_MODEL, StudyResult
from trackaccel.errors import ParameterError
from trackaccel.synth.cases import (
    CASE_SETS,
    MISMATCH_SETS,
    CaseUnavailable,
    PassCase,
    make_pass_case,
)
from trackaccel.synth.chain import ALIASES, LEVELS, quiet_noise
from trackaccel.synth.response import BogieSpec

# ----------------------------------------------------------------------------------------------
# issue 10: every method at every noise level, in and outside the fit's model
# ----------------------------------------------------------------------------------------------

#: (site, vehicle, labelled speed [km/h]) of the full matrix study: every site, every vehicle,
#: speeds across the logged range (6 records per case set and level).
FULL_COMBOS: tuple[tuple[int, str, float], ...] = (
    (1, "aqmh4228", 100.0), (2, "gm", 80.0), (3, "aqmh4247", 110.0),
    (4, "aqmh4228", 130.0), (1, "gm", 120.0), (2, "aqmh4247", 60.0),
)
#: The quick set (tests, ``--quick``): one record per case set and level.
QUICK_COMBOS: tuple[tuple[int, str, float], ...] = ((1, "aqmh4228", 110.0),)


@dataclass(frozen=True)
class MethodResult:
    """What a method made of one case: its peak and, if it claims one, its 95 % interval [mm]."""

    peak_mm: float
    interval_mm: tuple[float, float] | None = None
    info: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class StudyMethod:
    """A method of the matrix study.

    Attributes
    ----------
    run : callable
        ``run(case: PassCase) -> MethodResult``.
    uses_context : bool
        Its result depends on ``case.context`` (else it is computed once per record and reused
        in the set without context).
    needs_context : bool
        It cannot run without context (no row in ``in-model-no-context``).
    unavailable : str or None
        Why it cannot run in this installation (the study lists it as skipped).
    description : str
    """

    run: Callable[[PassCase], MethodResult] | None
    uses_context: bool = False
    needs_context: bool = False
    unavailable: str | None = None
    description: str = ""


def _quantile_interval(name: str, peak_mm: float) -> tuple[float, float] | None:
    q = ERROR_QUANTILES.get(name)
    return peak_interval(peak_mm, *q) if q is not None else None


def _pass_registry(name: str, **params: Any) -> Callable[[PassCase], MethodResult]:
    """A registry preset on the whole pass record, read inside its flat section; the interval
    from the preset's stored error quantiles (fm-tape study windows) where it has them."""
    import trackaccel.signal.methods_extra  # noqa: F401  (registers the extra methods)
    from trackaccel.signal.integrate import METHODS, resolve_params
    from trackaccel.signal.peaks import excursions

    mname, _, base = resolve_params(None, name)

    def run(case: PassCase) -> MethodResult:
        p = dict(base)
        if "rolloff_hz" in p and name != "fft-low":
            p.update(rolloff_hz=case.chain.rolloff_hz, rolloff_order=case.chain.rolloff_order)
        p.update(params)
        disp, info = METHODS[mname].func(case.acc, FS, window=case.window, **p)
        f0, f1 = info.get("flat", case.window)
        peak = excursions(disp, max(f0, case.window[0]), min(f1, case.window[1])).down_m * 1e3
        return MethodResult(peak, _quantile_interval(name, peak))

    return run


def _pass_model_fit(source: str = "model", grid: tuple[float, ...] | None = None) -> Callable[[PassCase], MethodResult]:
    """The whole-record model fit with the case's context (bogies, labelled speed, site, passing
    times 20 ms off); interval from the fit's own uncertainty and the model error
    (:func:`trackaccel.estimate.interval.model_fit_interval`)."""
    from trackaccel.estimate.interval import model_fit_interval
    from trackaccel.signal.methods_extra import model_fit_displacement
    from trackaccel.signal.peaks import excursions

    kbs = grid or (KB_GRID_MODEL if source == "model" else KB_GRID)

    def run(case: PassCase) -> MethodResult:
        ctx = case.context
        if ctx is None:
            raise ParameterError("the model fit needs the case's context (vehicles, speed, site)")
        bogies = tuple(BogieSpec(v["preset"], v["axle_load_t"]) for v in ctx["vehicles"])
        disp, info = model_fit_displacement(
            case.acc, FS, window=case.window, bogies=bogies, t_guess_s=tuple(ctx["t_guess_s"]),
            speed_kmh=float(ctx["speed_kmh"]), site=int(ctx["site"]), kb_grid=kbs,
            rolloff_hz=case.chain.rolloff_hz, rolloff_order=case.chain.rolloff_order, source=source)
        peak = excursions(disp, *case.window).down_m * 1e3
        iv = model_fit_interval(info.get("peak_sigma_rel"))
        return MethodResult(peak, iv.apply(peak) if iv is not None else None,
                            {"kb_fit_n_per_m": info.get("kb_fit_n_per_m"), "fit_sigma_rel": info.get("peak_sigma_rel")})

    return run


def _context_free() -> StudyMethod:
    """``trackaccel.estimate.context_free.estimate_context_free`` on the whole record."""
    try:
        from trackaccel.estimate.context_free import estimate_context_free
    except ImportError as exc:  # pragma: no cover - the package is part of the tree
        return StudyMethod(None, unavailable=f"trackaccel.estimate.context_free not importable ({exc})")
    from trackaccel.signal.peaks import excursions

    def run(case: PassCase) -> MethodResult:
        est = estimate_context_free(case.acc, FS, factor=case.factor, window=None,
                                    sensor_highpass=(case.chain.rolloff_hz, case.chain.rolloff_order))
        f0, f1 = est.flat
        peak = excursions(est.displacement_m, f0, f1).down_m * 1e3
        iv = (float(est.peak_interval_mm[0]), float(est.peak_interval_mm[1])) if est.peak_interval_mm is not None else None
        return MethodResult(peak, iv, {"method": est.method, "noise_floor_mm": est.noise_floor_mm,
                                       "reason": est.reason})

    return StudyMethod(run, description="the context-free route (its own choice per record)")


def case_context(case: PassCase):
    """The :class:`trackaccel.estimate.RecordContext` a user would hand over for ``case``: the
    vehicles as named (preset and axle load, per bogie), the labelled speed, the site and the
    sensor's roll-off; no passing times (a user has none). None for a set without context."""
    from trackaccel.estimate.context import user_context

    if case.context is None:
        return None
    vs = case.context["vehicles"]
    return user_context(vehicles=[v["preset"] for v in vs],
                        axle_load_t=[float(v["axle_load_t"]) for v in vs] if all(
                            v.get("axle_load_t") is not None for v in vs) else (),
                        speed_kmh=float(case.context["speed_kmh"]), site=int(case.context["site"]),
                        sensor_highpass=(case.chain.rolloff_hz, case.chain.rolloff_order))


def _process_record(model_error=None) -> StudyMethod:
    """:func:`trackaccel.estimate.process_record` as a user gets it: the DEFAULTS, with the
    case's context (:func:`case_context`) in the sets that have one and none in the others; its
    own interval and caveat. ``model_error``: override of the model fit's model-error term
    (default the package's, :data:`trackaccel.estimate.interval.STUDY_MODEL_ERROR`)."""
    from trackaccel.estimate import process_record
    from trackaccel.estimate.interval import STUDY_MODEL_ERROR
    from trackaccel.record import Record

    me = STUDY_MODEL_ERROR if model_error is None else model_error

    def run(case: PassCase) -> MethodResult:
        rec = Record(samples=case.acc, fs=FS, units="m/s^2")
        res = process_record(rec, context=case_context(case), model_error=me)
        peak = float(res.peak_down_mm)
        iv = res.peak_interval_mm
        fit = res.fit or {}
        return MethodResult(peak, (float(iv[0]), float(iv[1])) if iv is not None else None,
                            {"method": res.method, "caveat": res.caveat,
                             "fit_sigma_rel": None if res.interval is None else res.interval.fit_sigma_rel,
                             "peak_sigma_rel": fit.get("peak_sigma_rel")})

    return StudyMethod(run, uses_context=True, description="trackaccel.estimate.process_record: the defaults, "
                       "with the case's context where the set has one")


def matrix_methods(template_source: str = "model") -> dict[str, StudyMethod]:
    """The methods of the matrix study, by label.

    ``thesis``, ``fft-5hz``, ``quiet``, ``fft-inverse`` (registry presets, the whole record),
    ``model-fit`` (with the context; templates from ``template_source``), ``context-free``
    (:func:`trackaccel.estimate.context_free.estimate_context_free`) and ``process-record``
    (:func:`trackaccel.estimate.process_record`, with or without the context; listed as
    unavailable until it exists).
    """
    return {
        "thesis": StudyMethod(_pass_registry("thesis"), description="FFT, 15 Hz high-pass (thesis 4.9)"),
        "fft-5hz": StudyMethod(_pass_registry("fft-5hz"), description="FFT, 5 Hz corner"),
        "quiet": StudyMethod(_pass_registry("quiet"), description="quiet-stretch integration, roll-off undone"),
        "fft-inverse": StudyMethod(_pass_registry("fft-inverse"), description="FFT with the roll-off inverted"),
        "model-fit": StudyMethod(_pass_model_fit(template_source), uses_context=True, needs_context=True,
                                 description=f"whole-record model fit ({template_source} templates)"),
        "context-free": _context_free(),
        "process-record": _process_record(),
    }


def expand_levels(levels: Iterable[str]) -> tuple[str, ...]:
    """``all`` -> :data:`LEVELS`; aliases -> their level; duplicates dropped, order kept."""
    out: list[str] = []
    for lv in levels:
        for x in (LEVELS if lv == "all" else (ALIASES.get(lv, lv),)):
            if x not in out:
                out.append(x)
    return tuple(out)


def expand_case_sets(names: Iterable[str]) -> tuple[str, ...]:
    """``all`` -> every case set; ``mismatch`` -> the mismatch sets; order of :data:`CASE_SETS`."""
    want: set[str] = set()
    for nm in names:
        if nm == "all":
            want |= set(CASE_SETS)
        elif nm == "mismatch":
            want |= set(MISMATCH_SETS)
        elif nm in CASE_SETS:
            want.add(nm)
        else:
            raise ParameterError(f"unknown case set {nm!r}; known: all, mismatch, {', '.join(CASE_SETS)}")
    return tuple(k for k in CASE_SETS if k in want)


def run_matrix(levels: Iterable[str] = LEVELS, case_sets: Iterable[str] = tuple(CASE_SETS),
               combos: Iterable[tuple[int, str, float]] = FULL_COMBOS, seeds: Iterable[int] = (1,), *,
               methods: dict[str, StudyMethod] | None = None, source: str = "model", n_vehicles: int = 1,
               progress: Callable | None = None) -> StudyResult:
    """Every method on every pass case of every case set at every noise level.

    Parameters
    ----------
    levels : iterable of str
        Noise levels (``all`` and aliases expanded by :func:`expand_levels`).
    case_sets : iterable of str
        Keys of :data:`trackaccel.synth.cases.CASE_SETS` (``all``, ``mismatch`` expanded).
    combos : iterable of (site, vehicle, speed_kmh)
    seeds : iterable of int
    methods : dict, optional
        Default :func:`matrix_methods` with ``source`` templates.
    source : {"model", "beam"}
        Simulator of the truth (``beam``: in-model sets only; the mismatch sets are skipped).
    n_vehicles : int
    progress : callable, optional
        Wraps the list of (combo, seed).

    Returns
    -------
    StudyResult
        ``rows``: one per (level, case set, record, method): ``noise``, ``case_set``, ``site``,
        ``vehicle``, ``speed_kmh``, ``seed``, ``method``, ``true_peak_mm``, ``est_peak_mm``,
        ``rel_error``, ``lo_mm``, ``hi_mm``, ``covered``, ``width_ratio``, ``error``;
        ``summary``: :func:`summarise_matrix`; ``params``: the grid, the skipped sets and methods
        with their reasons, CPU seconds per method.
    """
    import time

    lv = expand_levels(levels)
    cs_list = expand_case_sets(case_sets)
    combos = tuple((int(a), str(b), float(c)) for a, b, c in combos)
    seeds = tuple(int(x) for x in seeds)
    methods = methods if methods is not None else matrix_methods(source)
    skipped = [{"method": k, "reason": m.unavailable} for k, m in methods.items() if m.unavailable]
    cpu = {k: 0.0 for k in methods}
    memo: dict[tuple, MethodResult | Exception] = {}
    rows: list[dict[str, Any]] = []
    grid = [(c, sd) for c in combos for sd in seeds]
    unavailable_sets: dict[str, str] = {}
    t_start = time.process_time()
    for (site, veh, sp), sd in (grid if progress is None else progress(grid)):
        for cs in cs_list:
            if cs in unavailable_sets:
                continue
            truth_key = "in-model" if CASE_SETS[cs].in_model else cs
            for level in lv:
                try:
                    case = make_pass_case(site, veh, sp, sd, noise=level, case_set=cs, n_vehicles=n_vehicles,
                                          source=source)
                except CaseUnavailable as exc:
                    unavailable_sets[cs] = str(exc)
                    break
                for label, m in methods.items():
                    if m.unavailable or m.run is None or (m.needs_context and case.context is None):
                        continue
                    key = (site, veh, sp, sd, level, truth_key, label, m.uses_context and case.context is not None)
                    res = memo.get(key) if not m.uses_context else None
                    if res is None:
                        t0 = time.process_time()
                        try:
                            res = m.run(case)
                        except (ParameterError, ValueError, FloatingPointError, np.linalg.LinAlgError) as exc:
                            res = exc
                        cpu[label] += time.process_time() - t0
                        memo[key] = res
                    rows.append(_matrix_row(case, label, res))
    skipped += [{"case_set": k, "reason": v} for k, v in unavailable_sets.items()]
    params = {"levels": list(lv), "case_sets": [c for c in cs_list if c not in unavailable_sets],
              "combos": [list(c) for c in combos], "seeds": list(seeds), "source": source, "n_vehicles": n_vehicles,
              "methods": {k: m.description for k, m in methods.items() if not m.unavailable},
              "skipped": skipped, "method_cpu_s": {k: round(v, 2) for k, v in cpu.items() if not methods[k].unavailable},
              "cpu_s": round(time.process_time() - t_start, 1),
              "level_noise": {lvl: _level_noise(lvl) for lvl in lv},
              "case_set_descriptions": {k: CASE_SETS[k].description for k in cs_list}}
    return StudyResult(rows=rows, summary=summarise_matrix(rows), params=params)


def _matrix_part(args: tuple) -> StudyResult:
    """One process's share of :func:`run_matrix_jobs` (module level: picklable)."""
    levels, case_sets, combos, seeds, templates, source, n_vehicles = args
    return run_matrix(levels, case_sets, combos, seeds, methods=matrix_methods(templates), source=source,
                      n_vehicles=n_vehicles)


def run_matrix_jobs(levels: Iterable[str] = LEVELS, case_sets: Iterable[str] = tuple(CASE_SETS),
                    combos: Iterable[tuple[int, str, float]] = FULL_COMBOS, seeds: Iterable[int] = (1,), *,
                    jobs: int = 1, templates: str = "model", source: str = "model", n_vehicles: int = 1,
                    progress: Callable | None = None) -> StudyResult:
    """:func:`run_matrix` with the default methods, the combinations shared out over ``jobs``
    processes (each combination's truths are simulated in one process) and merged
    (:func:`merge_matrix`); ``jobs=1`` runs in this process (``progress`` is used only then). Results are the same as one run's:
    every record's noise comes from its own seed."""
    import concurrent.futures as cf

    combos = tuple((int(a), str(b), float(c)) for a, b, c in combos)
    lv, cs, seeds = tuple(levels), tuple(case_sets), tuple(int(x) for x in seeds)
    if jobs < 1:
        raise ParameterError(f"jobs must be >= 1, got {jobs}")
    if jobs == 1 or len(combos) == 1:
        return run_matrix(lv, cs, combos, seeds, methods=matrix_methods(templates), source=source,
                          n_vehicles=n_vehicles, progress=progress)
    tasks = [(lv, cs, (c,), seeds, templates, source, n_vehicles) for c in combos]
    with cf.ProcessPoolExecutor(max_workers=min(jobs, len(tasks))) as ex:
        parts = list(ex.map(_matrix_part, tasks))  # in combination order
    return merge_matrix(parts)


def merge_matrix(parts: Iterable[StudyResult]) -> StudyResult:
    """One matrix study from studies of disjoint parts (e.g. one per site/vehicle/speed
    combination, seed or level, run in parallel processes) with the same methods and truth
    source: rows concatenated, summary remade, CPU seconds summed, levels, case sets,
    combinations and seeds joined."""
    parts = list(parts)
    if not parts:
        raise ParameterError("merge_matrix: no studies given")
    p0 = parts[0].params
    for p in parts[1:]:
        for k in ("source", "n_vehicles"):
            if p.params[k] != p0[k]:
                raise ParameterError(f"merge_matrix: studies differ in {k}: {p0[k]!r} vs {p.params[k]!r}")
    order = {lv: i for i, lv in enumerate(LEVELS)}
    rows = sorted((r for p in parts for r in p.rows), key=lambda r: order.get(r["noise"], len(order)))
    params = dict(p0)
    got = {lv for p in parts for lv in p.params["levels"]}
    params["levels"] = [lv for lv in LEVELS if lv in got] + sorted(got - set(LEVELS))
    params["level_noise"] = {k: v for p in parts for k, v in p.params["level_noise"].items()}
    params["case_sets"] = [c for c in CASE_SETS if any(c in p.params["case_sets"] for p in parts)]
    params["combos"] = [list(c) for c in dict.fromkeys(tuple(c) for p in parts for c in p.params["combos"])]
    params["seeds"] = sorted({s for p in parts for s in p.params["seeds"]})
    params["cpu_s"] = round(sum(float(p.params["cpu_s"]) for p in parts), 1)
    params["method_cpu_s"] = {k: round(sum(float(p.params["method_cpu_s"].get(k, 0.0)) for p in parts), 2)
                              for k in p0["method_cpu_s"]}
    params["n_parts"] = len(parts)
    skipped: list[dict[str, Any]] = []
    for p in parts:
        skipped += [s for s in p.params["skipped"] if s not in skipped]
    params["skipped"] = skipped
    return StudyResult(rows=rows, summary=summarise_matrix(rows), params=params)


#: Width hi/lo above which :func:`trackaccel.estimate.process_record` gives the model fit's
#: result a caveat (the value in ``estimate/process.py``).
WIDE_INTERVAL_RATIO = 2.0


def rescore_model_fit(result: StudyResult, model_error=None) -> StudyResult:
    """The model fit's intervals of a matrix study remade with another model-error term.

    The model fit's interval is a function of its peak, its own noise sigma (``fit_sigma_rel``,
    kept in every row) and the model error alone
    (:func:`trackaccel.estimate.interval.model_fit_interval`), so a study run before the model
    error was derived is rescored exactly: rows of ``model-fit`` and of ``process-record`` where
    the default chose the model fit get new ``lo_mm``, ``hi_mm``, ``covered``, ``width_ratio``
    (and, for ``process-record``, the wide-interval caveat). ``model_error`` default: the
    package's (:data:`trackaccel.estimate.interval.STUDY_MODEL_ERROR`).
    """
    from trackaccel.estimate.interval import STUDY_MODEL_ERROR, model_fit_interval

    me = STUDY_MODEL_ERROR if model_error is None else model_error
    rows = []
    for r in result.rows:
        r = dict(r)
        fit_row = r["method"] == "model-fit" or (r["method"] == "process-record" and r.get("chosen_method") == "model-fit")
        if fit_row and r["error"] is None:
            sg = r.get("fit_sigma_rel")
            iv = model_fit_interval(None if sg is None or not math.isfinite(sg) else sg, me)
            if iv is None:
                r.update(lo_mm=math.nan, hi_mm=math.nan, covered=None, width_ratio=math.nan)
            else:
                lo, hi = iv.apply(r["est_peak_mm"])
                r.update(lo_mm=lo, hi_mm=hi, covered=bool(lo <= r["true_peak_mm"] <= hi), width_ratio=hi / lo)
                if r["method"] == "process-record":
                    r["caveat"] = (f"the 95 % interval spans a factor of {iv.width_ratio():.1f}: the record's noise "
                                   "leaves the peak poorly determined" if iv.width_ratio() > WIDE_INTERVAL_RATIO
                                   else None)
        rows.append(r)
    params = {**result.params, "model_error": None if me is None else {
        "q_lo": me.q_lo, "q_hi": me.q_hi, "bias": me.bias, "sigma_scale": me.sigma_scale, "source": me.source}}
    return StudyResult(rows=rows, summary=summarise_matrix(rows), params=params)


def _level_noise(level: str) -> dict[str, float]:
    q = quiet_noise(level, seed=0, duration_s=8.0)
    return {"rms_m_s2": q["rms_m_s2"], "density_2_30_m_s2_per_rthz": q["density_2_30_m_s2_per_rthz"],
            "density_1_30_m_s2_per_rthz": q["density_1_30_m_s2_per_rthz"]}


def _matrix_row(case: PassCase, label: str, res: MethodResult | Exception) -> dict[str, Any]:
    row = {"noise": case.noise, "case_set": case.case_set, "site": case.site, "vehicle": case.vehicle,
           "speed_kmh": case.speed_kmh, "seed": case.seed, "method": label, "true_peak_mm": case.true_peak_mm,
           "est_peak_mm": math.nan, "rel_error": math.nan, "lo_mm": math.nan, "hi_mm": math.nan,
           "covered": None, "width_ratio": math.nan, "error": None, "fit_sigma_rel": math.nan,
           "chosen_method": None, "caveat": None}
    if isinstance(res, Exception):
        row["error"] = f"{type(res).__name__}: {res}"
        return row
    row["est_peak_mm"] = float(res.peak_mm)
    fs_rel = res.info.get("fit_sigma_rel")
    row["fit_sigma_rel"] = float(fs_rel) if fs_rel is not None else math.nan
    row["chosen_method"] = res.info.get("method")
    row["caveat"] = res.info.get("caveat")
    row["rel_error"] = (res.peak_mm - case.true_peak_mm) / case.true_peak_mm
    if res.interval_mm is not None:
        lo, hi = (float(x) for x in res.interval_mm)
        row.update(lo_mm=lo, hi_mm=hi, covered=bool(lo <= case.true_peak_mm <= hi),
                   width_ratio=hi / lo if lo > 0 else math.inf)
    return row


def summarise_matrix(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (noise, case set, method): n, MARE, bias, max |error|, coverage of the 95 % interval
    (over the rows that have one), median interval width hi/lo; plus a pooled ``mismatch (all)``
    set per level and method."""
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["noise"], r["case_set"], r["method"]), []).append(r)
        if r["case_set"] in MISMATCH_SETS:
            groups.setdefault((r["noise"], "mismatch (all)", r["method"]), []).append(r)
    out = []
    for (lvl, cs, m), rs in groups.items():
        e = np.array([r["rel_error"] for r in rs if r["error"] is None], dtype=float)
        cov = [r["covered"] for r in rs if r["covered"] is not None]
        wid = np.array([r["width_ratio"] for r in rs if r["covered"] is not None], dtype=float)
        out.append({"noise": lvl, "case_set": cs, "method": m, "n": int(e.size),
                    "n_failed": sum(1 for r in rs if r["error"] is not None),
                    "mare": float(np.abs(e).mean()) if e.size else math.nan,
                    "bias": float(e.mean()) if e.size else math.nan,
                    "max_abs": float(np.abs(e).max()) if e.size else math.nan,
                    "n_interval": len(cov), "coverage": float(np.mean(cov)) if cov else math.nan,
                    "median_width_ratio": float(np.median(wid)) if wid.size else math.nan,
                    "caveat_share": (float(np.mean([bool(r.get("caveat")) for r in ok]))
                                     if (ok := [r for r in rs if r["error"] is None and "caveat" in r
                                                and r.get("chosen_method") is not None]) else math.nan)})
    order_l = {k: i for i, k in enumerate(dict.fromkeys(r["noise"] for r in rows))}
    order_c = {k: i for i, k in enumerate(list(CASE_SETS) + ["mismatch (all)"])}
    order_m = {k: i for i, k in enumerate(dict.fromkeys(r["method"] for r in rows))}
    out.sort(key=lambda s: (order_l[str(s["noise"])], order_c[str(s["case_set"])], order_m[str(s["method"])]))
    return out
