"""Study cases of issue 10: single-pass records with their truth, inside and outside the fit's model.

A *pass case* is what a track engineer brings from a site the catalog does not know: one vehicle
(two bogies; ``n_vehicles`` for more) passing the instrumented sleeper, with quiet track before
the first axle and after the last, about 1.2-1.6 s at 32 kHz, through one noise level of the
measurement chain (:mod:`.chain`). It carries the truth (the sleeper displacement that made the
record) and the *context* a user would hand over (vehicle, speed, site), which the methods may
use or ignore.

The *case set* says how the truth relates to the model the fit uses (:data:`CASE_SETS`):

``in-model``
    truth from the fit's own model (:func:`trackaccel.model.simulate` with the site's track and the
    vehicle's preset): the inverse crime, with context;
``in-model-no-context``
    the same records, the context withheld (what a context-free route sees);
``void``, ``hanging``, ``soft-pad``, ``speed-off``, ``no-preset-vehicle``, ``fine-mesh``
    truth from a model the fit does not contain (each :class:`Mismatch` says what differs), the
    context as a user would state it (the preset track, the labelled speed, the nearest preset).

Every random draw comes from ``numpy.random.SeedSequence([seed, site, speed, vehicle])``: the
same case at another level or in another case set has the same seed (paired comparisons).

References
----------
Issue 10, items 4-5; thesis 4.4 (instrumentation), 4.11.6 (track), Table 4.8 (vehicles);
``docs/accuracy.md`` ("Every method at every noise level").
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.interpolate import CubicSpline

from trackaccel.errors import ParameterError
from trackaccel.model.params import (
    SITE_KB,
    DefectParams,
    ModelParams,
    RunParams,
    TrackParams,
    VehicleParams,
    vehicle_preset,
)
from trackaccel.model.simulate import simulate
from trackaccel.synth.chain import ChainParams, chain_preset, measure
from trackaccel.synth.response import BogieSpec, bogie_response

FS = 32000.0
#: Quiet track kept before the first response sample and after the last [s]. The model's
#: response itself starts with the bogie 7 m away (about 0.2 s of near rest), so each record
#: has about 0.5 s of quiet at each end.
LEAD_S = 0.3
TAIL_S = 0.3
#: The methods that need passing times are given them this far off [s] (as a cut by eye
#: would); they search for the true ones.
GUESS_OFFSET_S = 0.02

#: Vehicles of the study: label -> (model preset, axle load [t] or None (the preset's own), bogie
#: centres [m] (Table 4.8), length over couplers [m]). The lengths are not in the thesis: 18.9 m
#: (GM class) and 17.5 m (four-wheel-bogie wagons) are documented picks; only a record of several
#: vehicles depends on them.
VEHICLES: dict[str, tuple[str, float | None, float, float]] = {
    "gm": ("gm", 19.3, 10.363, 18.9),
    "aqmh4228": ("aqmh4228", None, 14.935, 17.5),
    "aqmh4247": ("aqmh4247-14t", 17.43, 14.935, 17.5),
}
#: Bogie class of each preset as a user would name it (issue 10: ``--vehicle primary`` /
#: ``--vehicle three-piece``).
PRESET_CLASS = {"gm": "primary", "aqmh4228": "primary", "aqmh4247-14t": "three-piece",
                "aqmh4247-empty": "three-piece", "aqmh4247-21t": "three-piece"}

#: A vehicle with no preset, described to the user only by its axle load and axle spacing (and
#: bogie class): a primary-suspension bogie of 22.5 t axle load, 2.1 m wheelbase, with a heavier
#: frame and unsprung mass and a stiffer suspension than either preset (primary 6 MN/m per wheel:
#: 17 mm static deflection; secondary 4 MN/m per side: 48 mm). SYNTHETIC values of the order of
#: modern freight/passenger bogies, not a vehicle of the thesis.
BUILT_VEHICLE: dict[str, Any] = dict(name="built-22.5t", kind="rigid", mv=39100.0, mb=2500.0, mu=650.0,
                                     ma=400.0, axs=2.1, ks=6.0e6, zeta_s=0.15, kss=4.0e6, zeta_ss=0.25)
BUILT_BOGIE_CENTRES_M = 13.0
BUILT_LENGTH_M = 17.5
#: The preset the fit is given for it (same bogie class; the axle load is scaled, the spacing and
#: suspension stay the preset's).
BUILT_NEAREST_PRESET = "aqmh4228"

#: Name of the model parameter for several rail elements per sleeper bay (helper "modal" adds it
#: to :class:`trackaccel.model.params.TrackParams`); the ``fine-mesh`` case needs it.
FINE_MESH_PARAM = "rail_elements_per_bay"
FINE_MESH_ELEMENTS = 4


class CaseUnavailable(ParameterError):
    """A case set that this installation cannot make (the reason is the message)."""


@dataclass(frozen=True)
class Mismatch:
    """How a case set's truth differs from the model the fit uses.

    Attributes
    ----------
    name : str
    description : str
        One line for the tables.
    context : bool
        Whether the methods are given the user's context (vehicle, speed, site).
    seat_kb_factor : float [-]
        Ballast stiffness under the MEASURED rail seat (the instrumented sleeper's seat on the
        defect rail) as a fraction of the site's.
    sleeper_kb_factor : float [-]
        Ballast stiffness under both rail seats of the measured sleeper, as a fraction.
    kp_factor : float [-]
        Rail pad stiffness (every pad) as a fraction of the model's 250 MN/m.
    speed_factor : float [-]
        True speed / labelled speed.
    vehicle : str or None
        ``"built"``: the truth's vehicle is :data:`BUILT_VEHICLE`, not the case's preset.
    track_extra : tuple of (name, value)
        Further :class:`~trackaccel.model.params.TrackParams` fields of the truth.
    expect : str
        What the truth's peak should do against the in-model truth (checked in the tests).
    note : str
    """

    name: str
    description: str
    context: bool = True
    seat_kb_factor: float = 1.0
    sleeper_kb_factor: float = 1.0
    kp_factor: float = 1.0
    speed_factor: float = 1.0
    vehicle: str | None = None
    track_extra: tuple[tuple[str, Any], ...] = ()
    expect: str = ""
    note: str = ""

    @property
    def in_model(self) -> bool:
        return (self.seat_kb_factor == 1 and self.sleeper_kb_factor == 1 and self.kp_factor == 1
                and self.speed_factor == 1 and self.vehicle is None and not self.track_extra)


#: The case sets, in table order.
CASE_SETS: dict[str, Mismatch] = {m.name: m for m in (
    Mismatch("in-model", "truth from the fit's own model; vehicle, speed and site given"),
    Mismatch("in-model-no-context", "the same records; no context given", context=False),
    Mismatch("void", "void under the measured rail seat: its ballast stiffness x 0.1",
             seat_kb_factor=0.1, expect="peak up, by tens of %",
             note="the model's per-sleeper kb list (TrackParams.kb_ends): a void is a small kb"),
    Mismatch("hanging", "hanging sleeper: both seats of the measured sleeper at kb x 0.02",
             sleeper_kb_factor=0.02, expect="peak up, more than the void",
             note="the model has no gap element (a hanging sleeper closes a gap of about a mm and then "
                  "bears); a very small linear kb stands in: the sleeper rides on the rail through the "
                  "pads, as a hanging sleeper does until the gap closes"),
    Mismatch("soft-pad", "much softer pads: kp x 0.25 (62.5 MN/m)", kp_factor=0.25,
             expect="peak down by a few % to 20 % (the load spreads over more sleepers)"),
    Mismatch("speed-off", "true speed 1.04 x the labelled speed", speed_factor=1.04,
             expect="pulses 4 % shorter; peak within a few %"),
    Mismatch("no-preset-vehicle", "a 22.5 t, 2.1 m wheelbase primary bogie with no preset; the fit "
             "is given the nearest preset at that axle load", vehicle="built",
             expect="peak of the order of the preset at 22.5 t (within 20 %)"),
    Mismatch("fine-mesh", f"truth with {FINE_MESH_ELEMENTS} rail elements per sleeper bay",
             track_extra=((FINE_MESH_PARAM, FINE_MESH_ELEMENTS),), expect="peak within a few %",
             note=f"needs TrackParams.{FINE_MESH_PARAM} (helper 'modal'); skipped where it does not exist"),
)}
#: Case sets whose truth is not the fit's model.
MISMATCH_SETS: tuple[str, ...] = tuple(k for k, m in CASE_SETS.items() if not m.in_model)


@dataclass(frozen=True)
class PassCase:
    """One single-pass record with its truth and the context a user would give.

    Attributes
    ----------
    case_set, site, vehicle, speed_kmh, seed, noise
        What the case is (``speed_kmh`` is the LABELLED speed).
    acc : ndarray [m/s^2]
        Calibrated measured acceleration (positive up), the offset of the first 0.2 s removed.
    volts : ndarray [V]
        What the digitiser delivered.
    factor : float [m/s^2 per V]
        The calibration factor used (the chain's true one).
    truth : ndarray [m]
        True sleeper displacement, positive up.
    window : (int, int)
        The whole record [samples]: a pass record is read whole.
    true_peak_mm : float
        Largest downward true displacement [mm].
    chain : ChainParams
    context : dict or None
        ``vehicles`` (one dict per bogie in passing order: ``preset``, ``axle_load_t``,
        ``class``, ``axle_spacing_m``), ``speed_kmh``, ``site``, ``t_guess_s`` (bogie centre
        times, :data:`GUESS_OFFSET_S` off). None for a set without context.
    bogie_times_s : tuple of float
        True bogie centre times from the record start [s].
    truth_info : dict
        What made the truth (JSON-ready).
    """

    case_set: str
    site: int
    vehicle: str
    speed_kmh: float
    seed: int
    noise: str
    acc: np.ndarray
    volts: np.ndarray
    factor: float
    truth: np.ndarray
    window: tuple[int, int]
    true_peak_mm: float
    chain: ChainParams
    context: dict[str, Any] | None
    bogie_times_s: tuple[float, ...]
    truth_info: dict[str, Any] = field(default_factory=dict)

    @property
    def key(self) -> tuple:
        """(site, vehicle, speed, seed, noise): cases with the same key share the noise draw."""
        return (self.site, self.vehicle, self.speed_kmh, self.seed, self.noise)


# ----------------------------------------------------------------------------------------------
# truth
# ----------------------------------------------------------------------------------------------


def _preset_vehicle(preset: str, axle_load_t: float | None):
    """The model vehicle of a preset, its half-body mass scaled to the axle load (as the study's
    response source does)."""
    v = vehicle_preset(preset)
    if axle_load_t is not None and axle_load_t > 0:
        v = dataclasses.replace(v, mv=v.mv + (axle_load_t - v.axle_load_t) * 2 * 1000.0)
    return v


def built_vehicle():
    """:data:`BUILT_VEHICLE` as model parameters."""
    return VehicleParams(**BUILT_VEHICLE)


def _defect(site: int):
    return DefectParams(name=f"site{site}") if site in (1, 2, 4) else DefectParams(name="none")


#: Length of the taper that brings the model's response to rest at each end of its
#: run [s] (:func:`taper_to_rest`).
TAPER_S = 0.03


def taper_to_rest(t: np.ndarray, disp: np.ndarray, vel: np.ndarray, acc: np.ndarray,
                  taper_s: float = TAPER_S) -> tuple[np.ndarray, np.ndarray]:
    """(displacement, acceleration) brought to rest at both ends of a finite model run, consistently.

    The model runs over a finite stretch of track: when its run ends the sleeper still moves (on
    the study's runs about 2 mm/s and 1 m/s^2 of ringing with the bogie about 5 m past, 0.001-0.02
    mm of displacement). Cutting the series there leaves an acceleration that does not integrate
    to the displacement it is paired with: the lost velocity step is a ramp of ~1 mm per second
    of record in the double integral, which no real sleeper (at rest after the train) has. Here
    the displacement is multiplied by ``w`` (1 in the middle, a quintic smoothstep to 0 over
    ``taper_s`` at each end, continuous to its second derivative so a sampled integration sees
    no step) and the acceleration is its exact second derivative, ``w a + 2 w' v
    + w'' d``: the pair stays consistent and both are at rest at the ends. The peak (mid-run) is
    untouched.
    """
    n = t.size
    k = int(round(taper_s / (t[1] - t[0]))) if n > 1 else 0
    if k < 2 or 2 * k > n:
        return disp, acc
    dt = float(t[1] - t[0])
    T = k * dt
    u = np.arange(k) * dt  # time from the end [s]
    w = np.ones(n)
    dw = np.zeros(n)
    d2w = np.zeros(n)
    s = u / T  # the quintic smoothstep: value, slope and curvature continuous at both joins
    ramp, dramp, d2ramp = (s**3 * (10 - 15 * s + 6 * s**2), 30 * s**2 * (1 - s) ** 2 / T,
                           60 * s * (1 - s) * (1 - 2 * s) / T**2)
    w[:k], dw[:k], d2w[:k] = ramp, dramp, d2ramp
    w[n - k:], dw[n - k:], d2w[n - k:] = ramp[::-1], -dramp[::-1], d2ramp[::-1]
    return w * disp, w * acc + 2 * dw * vel + d2w * disp


@functools.lru_cache(maxsize=128)
def _simulate(vehicle, track, speed_kmh: float, site: int, fs: float = FS):
    """One model run: (t [s] from the bogie centre over the sleeper, displacement DOWN [m],
    acceleration DOWN [m/s^2], report sleeper, defect rail). Cached: treat as read-only."""
    params = ModelParams(track=track, vehicle=vehicle, run=RunParams(speed_kmh=speed_kmh), defect=_defect(site))
    res = simulate(params)
    t_m, d_m, v_m, x_sleeper = res.sleeper_rail_seat()
    v = speed_kmh / 3.6
    # the bogie centre is over the sleeper when the trailing axle is axs/2 short of it
    t_c = t_m[0] + (x_sleeper - vehicle.axs / 2 - params.run.start_bay * track.spacing) / v
    t_rel = t_m - t_c
    t = np.arange(math.ceil(t_rel[0] * fs), math.floor(t_rel[-1] * fs) + 1) / fs
    vel_s = CubicSpline(t_rel, v_m)  # the velocity's spline: its derivative is the acceleration
    disp = np.interp(t, t_rel, d_m)
    disp = disp - disp[0]
    disp, acc = taper_to_rest(t, disp, vel_s(t), vel_s.derivative()(t))
    for a in (t, disp, acc):
        a.setflags(write=False)
    return t, disp, acc, int(res.report_sleeper), int(res.defect_rail)


def truth_track(site: int, mismatch: Mismatch, vehicle, speed_kmh: float):
    """The truth's :class:`~trackaccel.model.params.TrackParams` for a case set."""
    base = TrackParams(kb=SITE_KB[int(site)])
    changes: dict[str, Any] = {}
    if mismatch.kp_factor != 1:
        changes["kp"] = base.kp * mismatch.kp_factor
    if mismatch.track_extra:
        known = {f.name for f in dataclasses.fields(TrackParams)}
        for name, value in mismatch.track_extra:
            if name not in known:
                raise CaseUnavailable(f"case set {mismatch.name!r} needs the model parameter TrackParams.{name}, "
                                      "which this installation does not have (skipped)")
            changes[name] = value
    if mismatch.seat_kb_factor != 1 or mismatch.sleeper_kb_factor != 1:
        # which rail seat is measured: the model's report sleeper on the defect rail
        *_, sleeper, rail = _simulate(vehicle, base, float(speed_kmh), int(site))
        kb = base.kb_array().copy()
        kb[sleeper, :] *= mismatch.sleeper_kb_factor
        kb[sleeper, rail] *= mismatch.seat_kb_factor
        changes["kb_ends"] = tuple(float(x) for x in kb.ravel())
    return dataclasses.replace(base, **changes) if changes else base


def truth_response(site: int, vehicle: str, speed_kmh: float, mismatch: Mismatch | str = "in-model", *,
                   source: str = "model"):
    """The true sleeper response to one bogie of a case.

    Returns
    -------
    t : ndarray [s]
        Time, 0 when the bogie centre is over the sleeper.
    disp, acc : ndarray [m], [m/s^2]
        Rail-seat displacement and acceleration, positive DOWN, from rest.
    info : dict
        What made it (JSON-ready).
    """
    m = CASE_SETS[mismatch] if isinstance(mismatch, str) else mismatch
    if vehicle not in VEHICLES:
        raise ParameterError(f"vehicle must be one of {', '.join(VEHICLES)}, got {vehicle!r}")
    preset, load, _, _ = VEHICLES[vehicle]
    speed_true = float(speed_kmh) * m.speed_factor
    if source == "beam":
        if not m.in_model:
            raise CaseUnavailable(f"case set {m.name!r} needs the model source (the beam cannot express it)")
        r = bogie_response(BogieSpec(preset, load), speed_true, int(site), None, FS, "beam")
        return r.t, r.disp, r.acc, {"source": "beam", "preset": preset, "axle_load_t": r.info["axle_load_t"],
                                    "speed_kmh": speed_true, "case_set": m.name}
    if source != "model":
        raise ParameterError(f"truth source must be 'model' or 'beam', got {source!r}")
    veh = built_vehicle() if m.vehicle == "built" else _preset_vehicle(preset, load)
    track = truth_track(site, m, veh, speed_true)
    t, disp, acc, *_ = _simulate(veh, track, speed_true, int(site))
    info = {"source": "model", "case_set": m.name, "vehicle": veh.name, "axle_load_t": float(veh.axle_load_t),
            "axle_spacing_m": float(veh.axs), "speed_kmh": speed_true, "kp_n_per_m": float(track.kp),
            "kb_n_per_m": float(track.kb), "changes": _changes(m), "note": m.note}
    return t, disp, acc, info


def _changes(m: Mismatch) -> dict[str, Any]:
    d = {k: getattr(m, k) for k in ("seat_kb_factor", "sleeper_kb_factor", "kp_factor", "speed_factor")
         if getattr(m, k) != 1}
    if m.vehicle:
        d["vehicle"] = BUILT_VEHICLE if m.vehicle == "built" else m.vehicle
    d.update(dict(m.track_extra))
    return d


# ----------------------------------------------------------------------------------------------
# records
# ----------------------------------------------------------------------------------------------


def case_seed(seed: int, site: int, speed_kmh: float, vehicle: str) -> np.random.SeedSequence:
    """The noise seed of a case (the same at every level and in every case set)."""
    return np.random.SeedSequence([int(seed), int(site), int(round(speed_kmh)), list(VEHICLES).index(vehicle)])


def make_pass_case(site: int, vehicle: str, speed_kmh: float, seed: int, *, noise: str = "fm-tape",
                   case_set: str = "in-model", n_vehicles: int = 1, source: str = "model",
                   chain: ChainParams | None = None) -> PassCase:
    """Synthesise one single-pass record (see the module docstring).

    Parameters
    ----------
    site : int
        1-4.
    vehicle : {"gm", "aqmh4228", "aqmh4247"}
        The labelled vehicle (the truth's, except in ``no-preset-vehicle``).
    speed_kmh : float [km/h]
        The labelled speed.
    seed : int
    noise : str
        A level of :data:`trackaccel.synth.chain.NOISE_LEVELS`.
    case_set : str
        A key of :data:`CASE_SETS`.
    n_vehicles : int
        Vehicles passing (1: one vehicle, two bogies).
    source : {"model", "beam"}
        Simulator of the truth (``beam`` only for the in-model sets).
    chain : ChainParams, optional
        Overrides ``noise``.

    Raises
    ------
    CaseUnavailable
        The case set needs something this installation lacks (the fine mesh).
    """
    if case_set not in CASE_SETS:
        raise ParameterError(f"case set must be one of {', '.join(CASE_SETS)}, got {case_set!r}")
    if site not in (1, 2, 3, 4):
        raise ParameterError(f"site must be 1-4, got {site!r}")
    if n_vehicles < 1:
        raise ParameterError(f"n_vehicles must be >= 1, got {n_vehicles}")
    m = CASE_SETS[case_set]
    t_r, d_r, a_r, info = truth_response(site, vehicle, speed_kmh, m, source=source)
    preset, load, bc, length = VEHICLES[vehicle]
    if m.vehicle == "built":
        bc, length = BUILT_BOGIE_CENTRES_M, BUILT_LENGTH_M
    v = float(speed_kmh) * m.speed_factor / 3.6
    t0 = LEAD_S - t_r[0]  # first bogie centre
    times = []
    for k in range(n_vehicles):
        c = t0 + bc / 2 / v + k * length / v
        times += [c - bc / 2 / v, c + bc / 2 / v]
    n = int(math.ceil((times[-1] + t_r[-1] + TAIL_S) * FS))
    disp = np.zeros(n)
    acc = np.zeros(n)
    for tc in times:
        i0 = int(round((tc + t_r[0]) * FS))
        disp[i0:i0 + t_r.size] += d_r
        acc[i0:i0 + t_r.size] += a_r
    disp, acc = -disp, -acc  # positive up
    ch = chain if chain is not None else chain_preset(noise)
    out = measure(acc, ch, case_seed(seed, site, speed_kmh, vehicle))
    factor = ch.true_factor
    acc_meas = (out.volts - np.median(out.volts[: int(0.2 * FS)])) * factor
    ctx = None
    if m.context:
        if m.vehicle == "built":
            veh = {"preset": BUILT_NEAREST_PRESET, "axle_load_t": round(info["axle_load_t"], 2), "class": "primary",
                   "axle_spacing_m": info["axle_spacing_m"]}
        else:
            veh = {"preset": preset, "axle_load_t": load, "class": PRESET_CLASS[preset],
                   "axle_spacing_m": float(_preset_vehicle(preset, load).axs)}
        ctx = {"vehicles": [dict(veh) for _ in times], "speed_kmh": float(speed_kmh), "site": int(site),
               "t_guess_s": [t + GUESS_OFFSET_S for t in times]}
    return PassCase(case_set=case_set, site=int(site), vehicle=vehicle, speed_kmh=float(speed_kmh), seed=int(seed),
                    noise=noise, acc=acc_meas, volts=out.volts, factor=factor, truth=disp, window=(0, n),
                    true_peak_mm=float(-disp.min() * 1e3), chain=ch, context=ctx, bogie_times_s=tuple(times),
                    truth_info={**info, "n_vehicles": n_vehicles, "n_clipped": out.n_clipped})
