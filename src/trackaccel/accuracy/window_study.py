"""The issue-4 study: bogie-pair windows cut from synthetic trains, one noise level.

A study case is one bogie-pair window like the listing's (mid vehicle to mid vehicle: the
trailing bogie of one vehicle and the leading bogie of the next), cut from a synthetic record of
several identical vehicles passing the instrumented sleeper (so the sensor roll-off carries the
history of the bogies before it), at one speed over one site, through the measurement chain with
its own seed. Every method recovers the peak downward displacement of the window and is
compared with the truth (:func:`run_study`); :func:`noise_floor` is the displacement a method
makes of the chain's noise alone.

The statistics per method: bias (mean relative error of the peak), spread (its standard
deviation), mean absolute relative error (MARE), the 2.5/50/97.5 % quantiles.

References
----------
Thesis 4.9 (processing), 4.10 (peak displacements), 4.7 (windows); issue 4.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from trackaccel.errors import ParameterError
from trackaccel.synth.cases import VEHICLES as _CASE_VEHICLES
from trackaccel.synth.chain import ChainParams, chain_preset, measure
from trackaccel.synth.response import BogieSpec, bogie_response

FS = 32000.0

#: Vehicles of the study: (label, preset, axle load [t] or None, bogie centres [m], length over
#: couplers [m]). Lengths are not in the thesis: 18.9 m (GM class) and 17.5 m (four-wheel-bogie
#: wagons) are documented picks; only the pair spacing and the quiet time at mid vehicle depend
#: on them.
#: (the same table as :data:`trackaccel.synth.cases.VEHICLES`, which the pass cases use.)
VEHICLES: dict[str, tuple[str, float | None, float, float]] = _CASE_VEHICLES
SPEEDS_KMH: tuple[float, ...] = (60, 70, 80, 90, 100, 110, 120, 130)
SITES: tuple[int, ...] = (1, 2, 3, 4)
#: The model fit is given the bogie passing times off by this much [s] (about 0.6 m at 110 km/h),
#: as a window cut by eye would give them; it has to find them itself within ``search_s``.
GUESS_OFFSET_S = 0.02


@dataclass(frozen=True)
class Case:
    """One synthetic window: the measured acceleration, its truth and what is known about it."""

    site: int
    vehicle: str
    speed_kmh: float
    seed: int
    acc: np.ndarray  # calibrated acceleration of the whole record [m/s^2], positive up
    truth: np.ndarray  # true displacement [m], positive up
    window: tuple[int, int]
    bogie_times_s: tuple[float, float]  # bogie centres from the window start [s]
    true_peak_mm: float
    chain: ChainParams
    all_bogie_times_s: tuple[float, ...] = ()  # every bogie centre from the record start [s]

    @property
    def bogies(self) -> tuple[BogieSpec, BogieSpec]:
        preset, load, _, _ = VEHICLES[self.vehicle]
        return (BogieSpec(preset, load), BogieSpec(preset, load))


def make_case(site: int, vehicle: str, speed_kmh: float, seed: int, *, noise: str = "realistic",
              chain: ChainParams | None = None, source: str = "beam", kb: float | None = None,
              zeta_b: float | None = None, n_vehicles: int = 10, calibration_error: float = 0.0) -> Case:
    """Synthesise one study window (see the module docstring).

    Parameters
    ----------
    site : int
    vehicle : {"gm", "aqmh4228", "aqmh4247"}
    speed_kmh : float [km/h]
    seed : int
    noise : {"realistic", "low", "none"}
    chain : ChainParams, optional
        Overrides ``noise``.
    source : {"beam", "model"}
        Simulator of the truth.
    kb, zeta_b : float, optional
        Track of the truth (default the thesis's site stiffness and 24 % damping).
    n_vehicles : int
        Vehicles in the record (>= 2; default 10, a train like the test consists of 11-13
        vehicles); the window runs between the centres of the last two, so the roll-off has
        seen every earlier bogie, and the model fit has the whole train for its one stiffness.
    calibration_error : float [-]
        Relative error of the calibration factor used to turn volts into m/s^2 (0: the true one).
    """
    if vehicle not in VEHICLES:
        raise ParameterError(f"vehicle must be one of {', '.join(VEHICLES)}, got {vehicle!r}")
    preset, load, bc, length = VEHICLES[vehicle]
    spec = BogieSpec(preset, load)
    r = bogie_response(spec, float(speed_kmh), int(site), kb, FS, source, zeta_b)
    v = speed_kmh / 3.6
    lead = 0.6  # s of quiet before the first bogie's response
    t_first = lead - r.t[0]
    centres = [t_first + bc / 2 / v + k * length / v for k in range(n_vehicles)]
    times = []
    for c in centres:
        times += [c - bc / 2 / v, c + bc / 2 / v]
    n = int(math.ceil((times[-1] + r.t[-1] + 0.3) * FS))
    disp = np.zeros(n)
    acc = np.zeros(n)
    for tc in times:
        i0 = int(round((tc + r.t[0]) * FS))
        disp[i0:i0 + r.t.size] += r.disp
        acc[i0:i0 + r.t.size] += r.acc
    disp, acc = -disp, -acc  # positive up
    ch = chain if chain is not None else chain_preset(noise)
    out = measure(acc, ch, np.random.SeedSequence([int(seed), int(site), int(speed_kmh), len(vehicle)]))
    factor = ch.true_factor * (1 + calibration_error)
    acc_meas = (out.volts - np.median(out.volts[: int(0.3 * FS)])) * factor
    w0 = int(round(centres[-2] * FS))
    w1 = int(round(centres[-1] * FS))
    seg = disp[w0:w1]
    tb = (times[-3] - centres[-2], times[-2] - centres[-2])
    return Case(site=site, vehicle=vehicle, speed_kmh=float(speed_kmh), seed=int(seed), acc=acc_meas,
                truth=disp, window=(w0, w1), bogie_times_s=tb, true_peak_mm=float(-seg.min() * 1e3),
                chain=ch, all_bogie_times_s=tuple(times))


# ----------------------------------------------------------------------------------------------
# methods under study
# ----------------------------------------------------------------------------------------------


def _registry_method(name: str, **params: Any) -> Callable[[Case], float]:
    import trackaccel.signal.methods_extra  # noqa: F401  (registers the extra methods)
    from trackaccel.signal.integrate import METHODS, resolve_params
    from trackaccel.signal.peaks import excursions

    mname, _, p = resolve_params(None, name, **params) if name in _presets() else resolve_params(name, None, **params)

    def run(case: Case) -> float:
        disp, info = METHODS[mname].func(case.acc, FS, window=case.window, **p)
        w0, w1 = case.window
        flat = info.get("flat", case.window)
        # the peak is searched where the method is meant to be read, inside the window
        ex = excursions(disp, max(flat[0], w0), min(flat[1], w1))
        return ex.down_m * 1e3

    return run


def _presets() -> dict[str, Any]:
    from trackaccel.signal.integrate import PRESETS

    return PRESETS


#: Ballast-stiffness grid of the model fit [N/m] (beam templates: cheap) and a coarser one for the
#: full model's templates (one simulation per grid point and bogie type).
KB_GRID = (12e6, 17e6, 24e6, 35e6, 50e6, 70e6)
KB_GRID_MODEL = (15e6, 25e6, 40e6, 60e6)


def _model_fit(perturb_kb: float = 1.0, zeta_b: float | None = None, source: str = "beam",
               whole_record: bool = True, grid: tuple[float, ...] | None = None) -> Callable[[Case], float]:
    """The model fit. ``whole_record``: one ballast stiffness for the whole record (every bogie
    of the train passes the same sleeper), load scales per bogie; else the window alone."""
    from trackaccel.signal.methods_extra import model_fit_displacement
    from trackaccel.signal.peaks import excursions

    def run(case: Case) -> float:
        kbs = tuple(k * perturb_kb for k in (grid or (KB_GRID_MODEL if source == "model" else KB_GRID)))
        w0, w1 = case.window
        common = dict(speed_kmh=case.speed_kmh, site=case.site, kb_grid=kbs, zeta_b=zeta_b,
                      rolloff_hz=case.chain.rolloff_hz, rolloff_order=case.chain.rolloff_order, source=source)
        if whole_record:
            spec = case.bogies[0]
            times = tuple(t + GUESS_OFFSET_S for t in case.all_bogie_times_s)
            disp, _ = model_fit_displacement(case.acc, FS, window=(0, case.acc.size),
                                             bogies=(spec,) * len(times), t_guess_s=times, **common)
        else:
            disp, _ = model_fit_displacement(case.acc, FS, window=case.window, bogies=case.bogies,
                                             t_guess_s=tuple(t + GUESS_OFFSET_S for t in case.bogie_times_s),
                                             **common)
        return excursions(disp, w0, w1).down_m * 1e3

    return run


def study_methods(template_source: str = "beam") -> dict[str, Callable[[Case], float]]:
    """The methods compared, by label (thesis preset first).

    ``template_source`` is the simulator of the model fit's templates: with ``beam`` templates on
    a ``beam`` truth the fit is an inverse crime; on a ``model`` truth (the full finite-element
    model) it is not.
    """
    return {
        "thesis (fft, 15 Hz)": _registry_method("thesis"),
        "fft 5 Hz": _registry_method("fft-5hz"),
        "fft-low (2 Hz, long pads)": _registry_method("fft-low"),
        "fft 0.5 Hz": _registry_method("fft", highpass_hz=0.5, pad=32000, dc_bins=1, highpass_domain="frequency"),
        "fft-inverse": _registry_method("fft-inverse"),
        "quiet (no roll-off correction)": _registry_method("quiet", rolloff_hz=0.0),
        "quiet": _registry_method("quiet"),
        "model-fit (window alone)": _model_fit(whole_record=False, source=template_source),
        "model-fit": _model_fit(source=template_source),
        "model-fit, kb grid x0.7, damping 0.12": _model_fit(perturb_kb=0.7, zeta_b=0.12, source=template_source),
    }


@dataclass
class StudyResult:
    """Per-window results (one row per case and method) and per-method statistics."""

    rows: list[dict[str, Any]]
    summary: list[dict[str, Any]]
    params: dict[str, Any] = field(default_factory=dict)


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Bias, spread, MARE and quantiles of the relative peak error, per method."""
    out = []
    methods = list(dict.fromkeys(r["method"] for r in rows))
    for m in methods:
        e = np.array([r["rel_error"] for r in rows if r["method"] == m])
        ratio = 1 + e
        q = np.quantile(e, [0.025, 0.5, 0.975])
        out.append({"method": m, "n": int(e.size), "bias": float(e.mean()), "spread": float(e.std(ddof=1)) if e.size > 1 else 0.0,
                    "mare": float(np.abs(e).mean()), "q025": float(q[0]), "median": float(q[1]),
                    "q975": float(q[2]), "kept_fraction_mean": float(ratio.mean()),
                    "max_abs": float(np.abs(e).max())})
    return out


def run_study(sites: Iterable[int] = SITES, vehicles: Iterable[str] = tuple(VEHICLES),
              speeds: Iterable[float] = SPEEDS_KMH, *, seeds: Iterable[int] = (1,), noise: str = "realistic",
              methods: dict[str, Callable[[Case], float]] | None = None, source: str = "beam",
              progress: Callable | None = None) -> StudyResult:
    """Every method on every (site, vehicle, speed, seed) case.

    Returns
    -------
    StudyResult
        ``rows``: site, vehicle, speed_kmh, seed, method, true_peak_mm, est_peak_mm, rel_error.
    """
    methods = methods or study_methods("beam")
    grid = [(s, v, sp, sd) for s in sites for v in vehicles for sp in speeds for sd in seeds]
    it = grid if progress is None else progress(grid)
    rows = []
    for site, veh, sp, sd in it:
        case = make_case(site, veh, sp, sd, noise=noise, source=source)
        for label, fn in methods.items():
            est = fn(case)
            rows.append({"site": site, "vehicle": veh, "speed_kmh": float(sp), "seed": sd, "method": label,
                         "noise": noise, "true_peak_mm": case.true_peak_mm, "est_peak_mm": est,
                         "rel_error": (est - case.true_peak_mm) / case.true_peak_mm})
    params = {"sites": list(sites), "vehicles": list(vehicles), "speeds_kmh": list(speeds), "seeds": list(seeds),
              "noise": noise, "source": source, "chain": chain_preset(noise).to_dict()}
    return StudyResult(rows=rows, summary=summarise(rows), params=params)



# ----------------------------------------------------------------------------------------------
# noise floor
# ----------------------------------------------------------------------------------------------


def noise_floor(method: str, window_s: float, *, noise: str = "realistic", seeds: Iterable[int] = range(8),
                **params: Any) -> dict[str, Any]:
    """The displacement a method makes of the chain's noise alone (no train): the noise-limited error.

    A record of ``window_s + 2`` s of silence through the chain; the method runs on a section of
    ``window_s`` seconds after the first second (the roll-off settled). Returns the RMS over the
    section and the mean largest downward excursion [mm], over the seeds.

    Parameters
    ----------
    method : str
        A preset or method name of the registry (``thesis``, ``quiet``, ``fft-low`` ...).
    window_s : float [s]
        Section length (the study's windows: 0.5-1.1 s).
    noise : {"realistic", "low", "none"}
    seeds : iterable of int
    **params
        Method parameter overrides.
    """
    import trackaccel.signal.methods_extra  # noqa: F401
    from trackaccel.signal.integrate import METHODS, PRESETS, resolve_params
    from trackaccel.signal.peaks import excursions

    mname, _, p = resolve_params(None, method, **params) if method in PRESETS else resolve_params(method, None, **params)
    ch = chain_preset(noise)
    n = int((window_s + 2) * FS)
    w = (int(FS), int(FS) + int(window_s * FS))
    rms, down = [], []
    for sd in seeds:
        out = measure(np.zeros(n), ch, np.random.SeedSequence([int(sd), 4242]))
        acc = (out.volts - np.median(out.volts[: int(0.3 * FS)])) * ch.true_factor
        disp, info = METHODS[mname].func(acc, FS, window=w, **p)
        f0, f1 = info.get("flat", w)
        f0, f1 = max(f0, w[0]), min(f1, w[1])
        rms.append(float(np.sqrt(np.mean(disp[f0:f1] ** 2))))
        down.append(excursions(disp, f0, f1).down_m)
    return {"method": method, "window_s": window_s, "noise": noise, "rms_mm": 1e3 * float(np.sqrt(np.mean(np.square(rms)))),
            "mean_down_mm": 1e3 * float(np.mean(down))}
