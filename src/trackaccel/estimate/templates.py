"""Template responses: the sleeper's response to one passing bogie, simulated.

The model fit (:mod:`trackaccel.estimate.model_fit`) fits these to a record; the synthetic
recordings (:mod:`trackaccel.synth`) use them as their ground truth. Two sources, one interface
(:func:`bogie_response`):

``model``
    The bundled simulation (:func:`trackaccel.model.simulate`, thesis chapter 3): the bogie runs
    over the site's weld profile; the displacement and velocity of the rail-seat node of the
    sleeper nearest the defect are resampled to 32 kHz (cubic spline of the velocity, its
    derivative is the acceleration, its integral checked against the displacement).
``beam``
    A fast closed-form stand-in used by the tests and when the model is unavailable: each wheel
    load moves over a Winkler beam (Zimmermann; rail EI on pads in series with the ballast,
    smeared over the sleeper spacing), the rail-seat force ``F = P s beta / 2 eta(beta |x|)`` drives
    the half sleeper plus participating rail (``mr s + ms / 2``) on the ballast spring and damper
    (a one-degree-of-freedom oscillator, ~50-80 Hz), and every wheel adds a decaying P2-type force
    (Jenkins et al. 1974) when it crosses the site's dip (total dip angle per site, documented in
    ``docs/synth.md``).

Both return the response with time 0 when the bogie centre is over the instrumented sleeper.

References
----------
Thesis chapter 3 (model), 4.11.6 (track parameters), Table 4.8 (vehicles); Zimmermann beam as in
Esveld, *Modern Railway Track* (2001) ch. 4; Jenkins, Stephenson, Clayton, Morland and Lyon
(1974), "The effect of track and vehicle parameters on wheel/rail vertical dynamic forces",
Railway Engineering Journal 3(1).
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import signal as sps
from scipy.interpolate import CubicSpline

from trackaccel.errors import ModelError, ParameterError
from trackaccel.model.params import (
    SITE_KB,
    DefectParams,
    ModelParams,
    RunParams,
    TrackParams,
    VehicleParams,
    vehicle_preset,
)

log = logging.getLogger("trackaccel")

G = 9.81

#: Total dip angle [rad] of each site's weld (beam source only). Sites 1, 2, 4 have weld dips
#: (thesis 4.5, Fig 4.1, roughly 0.5-1 mm over 0.3-0.6 m, i.e. 3-8 mrad in total); site 3 was
#: machine ground (near defect-free control).
SITE_DIP_ANGLE_RAD = {1: 0.006, 2: 0.008, 3: 0.0, 4: 0.005}

#: Distance [m] from the instrumented sleeper to the dip, in the direction of travel: the
#: transducer sits on the sleeper "before dip" (run log); the model puts the profile at 12.2 bays,
#: 0.2 bay past sleeper 12.
DIP_OFFSET_BAYS = 0.2


@dataclass(frozen=True)
class BogieSpec:
    """One bogie to drive past the sleeper.

    Attributes
    ----------
    preset : str
        Model vehicle preset (``gm``, ``aqmh4228``, ``aqmh4247-empty`` ...): the model's vehicle
        is half a vehicle on ONE bogie (:class:`trackaccel.model.params.VehicleParams`).
    axle_load_t : float or None [t]
        Axle load; None keeps the preset's own.
    owner : str
        Vehicle short id (for provenance), e.g. ``GM46`` or ``18(3)``.
    axle_spacing_m : float or None [m]
        Axle spacing (wheelbase); None keeps the preset's own.
    vehicle : VehicleParams or None
        A full description (e.g. from a TOML file) used instead of the preset's.
    """

    preset: str
    axle_load_t: float | None = None
    owner: str = ""
    axle_spacing_m: float | None = None
    vehicle: VehicleParams | None = None


@dataclass(frozen=True)
class Response:
    """Sleeper rail-seat response to one bogie, uniformly sampled.

    Attributes
    ----------
    t : ndarray [s]
        Time, 0 when the bogie centre is over the sleeper.
    disp : ndarray [m]
        Sleeper displacement, positive DOWN (the thesis's plots are downward deflection), from rest.
    acc : ndarray [m/s^2]
        Sleeper acceleration, same sign convention (second derivative of ``disp``).
    fs : float [Hz]
    info : dict
        Source, parameters and peak values.
    """

    t: np.ndarray
    disp: np.ndarray
    acc: np.ndarray
    fs: float
    info: dict[str, Any]
    #: Optional linear parts that sum to (disp, acc): ``{"static": (disp, acc), "dynamic": ...}``
    #: (beam source: the constant wheel loads, and the P2 force at the dip).
    parts: dict[str, tuple[np.ndarray, np.ndarray]] | None = None


def vehicle_of(spec: BogieSpec) -> VehicleParams:
    """The model vehicle a bogie spec stands for (preset or description, load and spacing applied)."""
    v = spec.vehicle if spec.vehicle is not None else vehicle_preset(spec.preset)
    if spec.axle_spacing_m is not None:
        if not spec.axle_spacing_m > 0:
            raise ParameterError(f"{spec.owner or spec.preset}: axle spacing must be > 0 m, got {spec.axle_spacing_m}")
        v = dataclasses.replace(v, axs=float(spec.axle_spacing_m), I_pitch=None)
    if spec.axle_load_t is not None and spec.axle_load_t > 0:
        # scale the half-body mass so that the static axle load matches the consist's
        mv = v.mv + (spec.axle_load_t - v.axle_load_t) * 2 * 1000.0
        if mv <= 0:
            raise ParameterError(f"{spec.owner or spec.preset}: axle load {spec.axle_load_t} t is below "
                                 f"the unsprung and bogie mass of preset {spec.preset!r}")
        v = dataclasses.replace(v, mv=mv)
    return v


def axle_load_t(spec: BogieSpec) -> float:
    """Static axle load [t] of the bogie as modelled."""
    v = vehicle_of(spec)
    return float(v.axle_load_t)


# ----------------------------------------------------------------------------------------------
# beam source
# ----------------------------------------------------------------------------------------------


def _eta(u: np.ndarray) -> np.ndarray:
    u = np.abs(u)
    return np.exp(-u) * (np.cos(u) + np.sin(u))


def beam_track(kb: float, track=None) -> dict[str, float]:
    """Winkler-beam constants for the beam source (per rail) from the model's track parameters."""
    tp = dataclasses.replace(track, kb=kb) if track is not None else TrackParams(kb=kb)
    ksup = tp.kp * kb / (tp.kp + kb)
    k = ksup / tp.spacing
    beta = (k / (4 * tp.EIr)) ** 0.25
    m = tp.mr * tp.spacing + tp.ms / 2
    return dict(kb=kb, kp=tp.kp, ksup=ksup, k=k, beta=beta, EIr=tp.EIr, spacing=tp.spacing,
                m=m, zeta_b=tp.zeta_b, mr=tp.mr, ms=tp.ms)


def _beam_response(spec: BogieSpec, speed_kmh: float, site: int | None, kb: float, fs: float,
                   zeta_b: float | None = None, track: TrackParams | None = None) -> Response:
    veh = vehicle_of(spec)
    tr = beam_track(kb, track)
    if zeta_b is not None:
        tr["zeta_b"] = zeta_b
    v = speed_kmh / 3.6
    P0 = veh.axle_load_t * 1000.0 * G / 2  # wheel load [N]
    axs = veh.axs
    beta = tr["beta"]
    reach = 8.0 / beta + axs / 2
    t_ring = 0.25
    t = np.arange(-(reach / v), reach / v + t_ring, 1.0 / fs)
    xs_axles = np.array([axs / 2, -axs / 2])  # leading axle ahead of the centre
    x_dip = DIP_OFFSET_BAYS * tr["spacing"]
    alpha = SITE_DIP_ANGLE_RAD.get(int(site), 0.0) if site is not None else 0.0
    # P2 force (Jenkins 1974) for the unsprung mass on the track's equivalent spring and mass
    mu = veh.mu + veh.ma / 2
    mt = 0.4 * tr["mr"] / beta + tr["ms"] / 2  # effective track mass under a wheel
    kt = 2 * tr["k"] / beta  # static track stiffness at the wheel, 2k/beta
    w2 = math.sqrt(kt / (mu + mt))
    zeta2 = 0.3
    p2_amp = alpha * v * math.sqrt(mu / (mu + mt)) * math.sqrt(kt * mu)
    F_static = np.zeros_like(t)
    F_dyn = np.zeros_like(t)
    for xa in xs_axles:
        x = xa + v * t  # axle position relative to the sleeper
        share = tr["spacing"] * beta / 2 * _eta(beta * x)
        F_static += P0 * share
        if p2_amp > 0:
            tau = (x - x_dip) / v
            wd = w2 * math.sqrt(1 - zeta2**2)
            F_dyn += np.where(tau > 0, p2_amp * np.exp(-zeta2 * w2 * tau) * np.sin(wd * tau), 0.0) * share
    m, k = tr["m"], tr["kb"]
    c = 2 * tr["zeta_b"] * math.sqrt(k * m)
    # the sleeper oscillator, discretised exactly for a piecewise-linear force (first-order hold),
    # run as two recursive filters from rest (the bogie starts far away: F[0] is ~1e-6 of its peak)
    A = np.array([[0.0, 1.0], [-k / m, -c / m]])
    Bm = np.array([[0.0], [1.0 / m]])
    filt = []
    for C in (np.array([[1.0, 0.0]]), np.array([[0.0, 1.0]])):
        Ad, Bd, Cd, Dd, _ = sps.cont2discrete((A, Bm, C, np.zeros((1, 1))), 1.0 / fs, method="foh")
        num, den = sps.ss2tf(Ad, Bd, Cd, Dd)
        filt.append((num[0], den))

    def oscillate(F):
        d = sps.lfilter(*filt[0], F - F[0]) + F[0] / k
        vel = sps.lfilter(*filt[1], F - F[0])
        a = (F - c * vel - k * d) / m
        return d - d[0], a

    d_s, a_s = oscillate(F_static)
    d_d, a_d = oscillate(F_dyn) if p2_amp > 0 else (np.zeros_like(t), np.zeros_like(t))
    disp, acc = d_s + d_d, a_s + a_d
    for arr in (d_s, a_s, d_d, a_d):
        arr.setflags(write=False)
    info = {"source": "beam", "preset": spec.preset, "axle_load_t": float(veh.axle_load_t),
            "speed_kmh": float(speed_kmh), "site": site, "kb_n_per_m": float(kb),
            "zeta_b": float(tr["zeta_b"]), "dip_angle_rad": alpha, "beta_per_m": beta,
            "p2_amplitude_n": p2_amp, "p2_hz": w2 / 2 / math.pi, "sleeper_hz": math.sqrt(k / m) / 2 / math.pi}
    return Response(t=t, disp=disp, acc=acc, fs=fs, info=info,
                    parts={"static": (d_s, a_s), "dynamic": (d_d, a_d)} if p2_amp > 0 else None)


# ----------------------------------------------------------------------------------------------
# model source
# ----------------------------------------------------------------------------------------------


def site_defect(site: int | None) -> DefectParams:
    """The rail-surface defect of a site (thesis 4.5): the weld profiles of sites 1, 2 and 4;
    site 3 was machine ground (none); no site: none."""
    return DefectParams(name=f"site{site}") if site in (1, 2, 4) else DefectParams(name="none")


def _model_response(spec: BogieSpec, speed_kmh: float, site: int | None, kb: float, fs: float,
                    zeta_b: float | None = None, track: TrackParams | None = None,
                    defect: DefectParams | None = None, dt: float | None = None) -> Response:
    veh = vehicle_of(spec)
    base = track if track is not None else TrackParams()
    track = dataclasses.replace(base, kb=kb) if zeta_b is None else dataclasses.replace(base, kb=kb, zeta_b=zeta_b)
    defect = site_defect(site) if defect is None else defect
    params = ModelParams(track=track, vehicle=veh, run=RunParams(speed_kmh=speed_kmh), defect=defect)
    # the simulation is imported where it runs (docs/architecture.md, "Imports"): it loads numba
    # (~115 MB resident), and a record processed without context (the context-free route), the
    # beam source and every caller of BogieSpec / vehicle_of never run it
    from trackaccel.model.simulate import seat_history, simulate

    # a template needs the response in the fit's band (2-30 Hz), not the contact's kHz: the
    # implicit scheme at a coarse step is 5-10x faster and within 1 % there (docs/accuracy.md)
    if dt is None:
        t_m, d_m, v_m, x_sleeper = _model_sleeper_series(simulate(params, energy=False), params)
    elif params.run.direction == "forward":
        # only the instrumented node's history (the same numbers as the full result's); a lost
        # contact is not warned about: the fit reads the quasi-static response in its band, which
        # the re-contact impacts at this step barely move (docs/fit.md), and the warning repeated
        # for every template run of a batch (docs/batch.md)
        t_m, d_m, v_m, x_sleeper, lost = seat_history(params, dt=dt)
        if lost:
            log.debug("template %s at %g km/h, kb %.4g N/m: a wheel lost contact", veh.name, speed_kmh, kb)
    else:
        res = simulate(params, energy=False, scheme="newmark", dt=dt, warn_liftoff=False)
        t_m, d_m, v_m, x_sleeper = _model_sleeper_series(res, params)
    v = speed_kmh / 3.6
    # time the bogie centre is over the sleeper (trailing axle at x_sleeper - axs/2)
    x_trail0 = params.run.start_bay * params.track.spacing
    t_c = t_m[0] + (x_sleeper - veh.axs / 2 - x_trail0) / v
    t_rel = t_m - t_c
    t = np.arange(math.ceil(t_rel[0] * fs), math.floor(t_rel[-1] * fs) + 1) / fs
    cs = CubicSpline(t_rel, v_m)  # velocity; its derivative is the acceleration
    acc = cs.derivative()(t)
    disp = np.interp(t, t_rel, d_m)
    disp = disp - disp[0]
    info = {"source": "model", "preset": spec.preset, "axle_load_t": float(veh.axle_load_t),
            "speed_kmh": float(speed_kmh), "site": site, "kb_n_per_m": float(kb),
            "zeta_b": float(track.zeta_b), "defect": defect.name, "dt_s": dt}
    return Response(t=t, disp=disp, acc=acc, fs=fs, info=info)


def _model_sleeper_series(res, params):  # pragma: no cover - adapter to the model's result object
    """(time, displacement down, velocity down, sleeper x) of the rail-seat node nearest the defect."""
    for name in ("sleeper_rail_seat", "instrumented_sleeper"):
        fn = getattr(res, name, None)
        if callable(fn):
            out = fn()
            return out
    raise ModelError("model result has no instrumented-sleeper series (see docs/model-interfaces.md)")


SOURCES = ("beam", "model")


def same_physics(spec: BogieSpec) -> BogieSpec:
    """``spec`` without what does not change its response (the ``owner``, provenance only): the
    content key of a template. The vehicles of a consist repeat (a test day's 24 bogies are 6-12
    distinct bogies by owner, fewer by physics)."""
    return dataclasses.replace(spec, owner="") if spec.owner else spec


def bogie_response(spec: BogieSpec, speed_kmh: float, site: int | None, kb: float | None = None,
                   fs: float = 32000.0, source: str = "beam", zeta_b: float | None = None, *,
                   track: TrackParams | None = None, defect: DefectParams | None = None,
                   dt: float | None = None) -> Response:
    """Sleeper response to one bogie at ``speed_kmh`` over ``site``'s defect.

    Parameters
    ----------
    spec : BogieSpec
        Vehicle preset (or description) and axle load.
    speed_kmh : float [km/h]
    site : int or None
        1-4 (sets the defect and, if ``kb`` is None, the thesis's ballast stiffness); None: a
        site the thesis does not know (no defect unless ``defect`` is given; ``kb`` default
        30 MN/m, the middle of the thesis's 17-43 MN/m).
    kb : float, optional [N/m]
        Ballast stiffness per sleeper end; default the thesis's site value (section 4.11.6).
    fs : float [Hz]
        Output sample rate.
    source : {"beam", "model"}
    zeta_b : float, optional [-]
        Ballast damping ratio (default the model's 0.24).
    track : TrackParams, optional
        The track's other parameters (rail, pads, sleepers; e.g. from ``trackaccel fit --out``);
        ``kb`` and ``zeta_b`` replace its own.
    defect : DefectParams, optional
        Rail-surface defect (model source); default the site's (:func:`site_defect`).
    dt : float [s], optional
        Time step of the model source (implicit scheme); default the model's own step.

    Returns
    -------
    Response
        Cached in this process by content (:func:`same_physics` of the spec and every other
        argument): treat its arrays as read-only. Bogies of different owners with the same
        preset, load and spacing share one simulation.
    """
    vehicle_of(spec)  # a bad spec fails here, its message naming the owner
    return _bogie_response(same_physics(spec), speed_kmh, site, kb, fs, source, zeta_b, track=track,
                           defect=defect, dt=dt)


@functools.lru_cache(maxsize=256)
def _bogie_response(spec: BogieSpec, speed_kmh: float, site: int | None, kb: float | None, fs: float,
                    source: str, zeta_b: float | None, *, track: TrackParams | None,
                    defect: DefectParams | None, dt: float | None) -> Response:
    if site is not None and site not in (1, 2, 3, 4):
        raise ParameterError(f"site must be 1-4, got {site!r}")
    if not (0 < speed_kmh <= 300):
        raise ParameterError(f"speed must be in (0, 300] km/h, got {speed_kmh!r}")
    kb = float((SITE_KB[site] if site is not None else DEFAULT_KB) if kb is None else kb)
    if source == "beam":
        r = _beam_response(spec, speed_kmh, site, kb, fs, zeta_b, track)
    elif source == "model":
        r = _model_response(spec, speed_kmh, site, kb, fs, zeta_b, track, defect, dt)
    else:
        raise ParameterError(f"response source must be one of {', '.join(SOURCES)}, got {source!r}")
    for a in (r.t, r.disp, r.acc):
        a.setflags(write=False)
    return r


#: Ballast stiffness [N/m] of a site the thesis does not know: the middle of its 17-43 MN/m.
DEFAULT_KB = 30e6
