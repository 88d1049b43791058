"""``simulate(params)``: one run of the bogie over the track, default (fast) or reference scheme.

References
----------
Williams (1994), chapter 3 and sections 3.5-3.8; listings TRCRV033/TRCKV033 (Appendix 1).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import time
from pathlib import Path
from typing import Any, Literal

import numpy as np

from trackaccel.errors import ParameterError
from trackaccel.model.defects import Defect, make_defect
from trackaccel.model.energy import _cumtrapz, ballast_energy, energy_balance
from trackaccel.model.explicit import (
    LIFTOFF_LOAD_FRACTION,
    LIFTOFF_STEP_FRACTION,
    explicit_step,
    omega_max,
    run_zhai,
)
from trackaccel.model.params import ModelParams, to_dict
from trackaccel.model.problem import Problem, build_problem, track_rest_state
from trackaccel.model.result import SimResult
from trackaccel.model.solver import Trajectory, default_dt, run_newmark, run_reference

log = logging.getLogger("trackaccel")

#: Output interval of the node histories [s] (contact forces, peaks and energies use every step).
OUTPUT_INTERVAL = 1e-4
#: Largest number of stored node-history rows by default (memory: ~3 kB per row).
MAX_STORED_ROWS = 20_000
#: Largest number of time steps accepted for one run (the contact histories keep every step).
MAX_STEPS = 5_000_000


def _mirror_params(params: ModelParams) -> ModelParams:
    """Track parameters seen from the other end (per-end ballast overrides reversed)."""
    tr = params.track
    n = tr.n_sleepers
    kw: dict[str, Any] = {}
    if tr.kb_ends:
        kw["kb_ends"] = tuple(np.asarray(tr.kb_ends).reshape(n, 2)[::-1].ravel().tolist())
    if tr.zeta_b_ends:
        kw["zeta_b_ends"] = tuple(np.asarray(tr.zeta_b_ends).reshape(n, 2)[::-1].ravel().tolist())
    if tr.kp_ends:
        kw["kp_ends"] = tuple(np.asarray(tr.kp_ends).reshape(n, 2)[::-1].ravel().tolist())
    return params.replace(track=dataclasses.replace(tr, **kw)) if kw else params


def _defect_centre(defect: Defect) -> tuple[float | None, int]:
    best: tuple[float, float, int] | None = None
    for r, p in enumerate(defect.rails):
        if p is None or not np.any(p.z != 0):
            continue
        k = int(np.argmin(p.z))
        if best is None or p.z[k] < best[0]:
            best = (float(p.z[k]), float(p.x[k]), r)
    if best is None:
        return None, 0
    if defect.name.lower() == "corrugation":
        return None, best[2]
    return best[1], best[2]


def simulate(
    params: ModelParams,
    *,
    method: Literal["default", "reference"] = "default",
    dt: float | None = None,
    store_every: int | None = None,
    reference_method: str = "RK45",
    rtol: float = 1e-6,
    atol: float = 1e-9,
    energy: bool = True,
    progress: bool = False,
    refine_on_liftoff: bool = True,
    scheme: Literal["zhai", "newmark"] = "zhai",
    warn_liftoff: bool = True,
) -> SimResult:
    """Run the vehicle over the track from static equilibrium.

    Parameters
    ----------
    params : ModelParams
        Track, vehicle, contact, run and defect parameters.
    method : {"default", "reference"}
        ``default``: a compiled fixed-step scheme (``scheme``). ``reference``: scipy adaptive
        Runge-Kutta (``reference_method``, RK45 as the thesis's ode45) at ``rtol``/``atol``.
    scheme : {"zhai", "newmark"}
        Fixed-step scheme of the default method. ``zhai`` (default): Zhai's explicit two-step
        scheme (one banded product per step; conditionally stable: a given ``dt`` must satisfy
        ``omega_max dt <= 0.5``). ``newmark``: implicit average acceleration with the constant effective
        matrix factorised once and Newton on the four contact compressions (unconditionally
        stable; reruns at half the step on loss of contact, ``refine_on_liftoff``).
    dt : float [s], optional
        Time step of the default scheme. Default for ``zhai``:
        :func:`~trackaccel.model.explicit.explicit_step`, ``min(0.35 / omega_max, 0.65 mm / V)``
        with ``omega_max`` the highest frequency of the linearised system (Hertz springs at twice
        the static wheel load); 2.1e-5 s at 110 km/h on the thesis track. If a wheel's force
        falls below a quarter of the static wheel load, the run is repeated at
        ``0.15 / omega_max`` (``refined_on_liftoff`` in the provenance). Default for ``newmark``
        2e-5 s (25 steps per period at 2 kHz). For the reference, the output grid spacing
        (default 2e-5 s).
    store_every : int, optional
        Node-history decimation (default: about every 1e-4 s).
    reference_method : {"RK45", "DOP853"}
    rtol, atol : float
        Reference tolerances (atol in m and m/s).
    energy : bool
        Evaluate the whole-system energy balance.
    progress : bool
        Show a progress bar on stderr for the (slow) reference integrator.
    refine_on_liftoff : bool
        Newmark with ``dt=None`` only: if a wheel loses contact, run again at half the step
        (impacts on re-contact converge more slowly with it; see docs/model.md). (The explicit
        scheme always refines near loss of contact when ``dt`` is not given.)
    warn_liftoff : bool
        Newmark with a given ``dt``: log a warning when a wheel loses contact (impact peaks then
        depend on the step). The fit turns it off: it reads the peak sleeper displacement, which
        the impacts barely move (docs/fit.md).

    Returns
    -------
    SimResult

    Raises
    ------
    ParameterError
        Unknown method, defect or bad values.
    ModelError
        Static equilibrium or the contact iteration fails.

    References
    ----------
    Williams (1994), sections 3.5-3.6 (procedure), 3.7 (start-up transients: a static start
    replaces the zero start), 5.1 (energy).
    """
    if method not in ("default", "reference"):
        raise ParameterError(f"method: must be 'default' or 'reference', got {method!r}")
    if scheme not in ("zhai", "newmark"):
        raise ParameterError(f"scheme: must be 'zhai' or 'newmark', got {scheme!r}")
    if not isinstance(params, ModelParams):
        raise ParameterError("params: must be a ModelParams")
    t_start = time.perf_counter()
    tr_p = params.track
    defect = make_defect(params.defect, tr_p.spacing, tr_p.length)
    reverse = params.run.direction == "reverse"
    inner = _mirror_params(params) if reverse else params
    inner_defect = defect.mirrored(tr_p.length) if reverse else defect
    prob = build_problem(inner, inner_defect)
    wmax = None
    if dt is not None:
        step = float(dt)
    elif method == "default" and scheme == "zhai":
        # the explicit step from the highest linearised frequency (Hertz springs at the peak load)
        # and the travel per step (explicit.explicit_step)
        wmax = omega_max(prob)
        step = explicit_step(prob, wmax)
    else:
        step = default_dt(prob)
    if not (step > 0 and np.isfinite(step)):
        raise ParameterError(f"dt: must be positive, got {dt!r}")
    nsteps = int(math.ceil(prob.t_end / step * (1 - 1e-12)))
    if nsteps > MAX_STEPS:
        raise ParameterError(
            f"run: {nsteps} time steps (travel {prob.t_end * prob.speed:.2f} m at {params.run.speed_kmh:g} km/h, "
            f"dt {step:.3g} s) exceeds {MAX_STEPS}; raise the speed, shorten start_bay..end_bay or give a larger dt")
    if store_every is None:
        store_every = _default_store_every(step, nsteps)
    if int(store_every) < 1:
        raise ParameterError(f"store_every: must be >= 1, got {store_every}")
    if method == "default" and scheme == "zhai":
        traj = run_zhai(prob, step, store_every=int(store_every), wmax=wmax)
        p_static = float(np.mean(traj.F[0]))  # the static wheel load (start state)
        fine = LIFTOFF_STEP_FRACTION / wmax if wmax is not None else step
        if dt is None and np.min(traj.F) < LIFTOFF_LOAD_FRACTION * p_static and fine < step:
            # near loss of contact the re-contact impacts need a finer step for 0.5 % peaks
            log.info("a wheel force fell below %g of the static load: rerunning with dt = %.3g s",
                     LIFTOFF_LOAD_FRACTION, fine)
            ratio = step / fine
            step = fine
            se = max(1, int(round(int(store_every) * ratio)))
            traj = run_zhai(prob, step, store_every=se, wmax=wmax)
            traj.refined = True
    elif method == "default":
        traj = run_newmark(prob, step, store_every=int(store_every), with_dissipation=energy)
        if refine_on_liftoff and dt is None and np.min(traj.F) <= 0.0:
            # a wheel left the rail: re-contact impacts need a finer step for 0.5 % peaks
            log.info("a wheel lost contact: rerunning with dt = %.3g s", step / 2)
            step = step / 2
            traj = run_newmark(prob, step, store_every=2 * int(store_every), with_dissipation=energy)
            traj.refined = True
    else:
        nt = max(int(round(prob.t_end / step)), 1)
        bar = None
        on_step = None
        if progress:
            import sys

            from tqdm.auto import tqdm

            bar = tqdm(total=1000, desc="reference RK", file=sys.stderr, leave=False,
                       disable=not sys.stderr.isatty())

            def on_step(t: float, t_end: float) -> None:
                bar.update(int(1000 * t / t_end) - bar.n)
        try:
            traj = run_reference(prob, np.linspace(0.0, prob.t_end, nt + 1), method=reference_method,
                                 rtol=rtol, atol=atol, on_step=on_step)
        finally:
            if bar is not None:
                bar.close()
    res = _make_result(params, prob, traj, defect, reverse, energy)
    res = dataclasses.replace(res, wall_time_s=time.perf_counter() - t_start, integration_s=traj.wall_time_s)
    if (warn_liftoff and np.min(res.contact_force) <= 0.0 and method == "default" and scheme == "newmark"
            and not getattr(traj, "refined", False)):
        log.warning("a wheel lost contact (%s, %g km/h, defect %s): impact peaks depend on the step; "
                    "check them with dt=%.3g s", params.vehicle.name, params.run.speed_kmh,
                    params.defect.name, step / 2)
    log.debug("simulate %s: %d steps, %.3f s integration, %.3f s total", traj.method, traj.steps,
              traj.wall_time_s, res.wall_time_s)
    return res


def _default_store_every(step: float, nsteps: int) -> int:
    """Node-history decimation of a run: about every :data:`OUTPUT_INTERVAL`, at most
    :data:`MAX_STORED_ROWS` rows."""
    return max(1, int(round(OUTPUT_INTERVAL / step)), int(math.ceil(nsteps / MAX_STORED_ROWS)))


def seat_history(params: ModelParams, *, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, bool]:
    """The reported rail-seat node's history of ``simulate(params, scheme="newmark", dt=dt,
    energy=False, warn_liftoff=False)``, and nothing else of the run.

    The same integration and the same numbers as that call's
    :meth:`~trackaccel.model.result.SimResult.sleeper_rail_seat`, without the result's other
    histories (every node's pad and ballast forces, wheel positions, provenance: ~5 ms of a
    ~33 ms template run). For the estimation layer's template runs, which read only this node
    (:func:`trackaccel.estimate.templates.bogie_response`).

    Parameters
    ----------
    params : ModelParams
        Forward travel only (``run.direction == "forward"``; :func:`simulate` for the reverse).
    dt : float [s]
        Newmark step.

    Returns
    -------
    t : ndarray [s]
    disp_down : ndarray [m]
        Displacement positive DOWN from the track's rest state under its own weight.
    vel_down : ndarray [m/s]
    x_sleeper : float [m]
        Position of the reported sleeper (nearest the defect, else the model centre).
    contact_lost : bool
        A wheel's force reached zero at some step.
    """
    if not isinstance(params, ModelParams):
        raise ParameterError("params: must be a ModelParams")
    if params.run.direction == "reverse":
        raise ParameterError("seat_history: forward travel only (use simulate for direction='reverse')")
    step = float(dt)
    if not (step > 0 and np.isfinite(step)):
        raise ParameterError(f"dt: must be positive, got {dt!r}")
    tr_p = params.track
    defect = make_defect(params.defect, tr_p.spacing, tr_p.length)
    prob = build_problem(params, defect)
    nsteps = int(math.ceil(prob.t_end / step * (1 - 1e-12)))
    if nsteps > MAX_STEPS:
        raise ParameterError(f"run: {nsteps} time steps (dt {step:.3g} s) exceeds {MAX_STEPS}; give a larger dt")
    traj = run_newmark(prob, step, store_every=_default_store_every(step, nsteps), with_dissipation=False)
    track = prob.track
    defect_x, r = _defect_centre(defect)
    x = defect_x if defect_x is not None else tr_p.length / 2
    i = int(np.argmin(np.abs(track.x_nodes - x)))
    rest = -track_rest_state(prob)[track.seat[i, r]]
    k = int(track.sleeper[i, 0 if r == 0 else 3])
    return (traj.t, -traj.U[:, k] - rest, -traj.V[:, k], float(track.x_nodes[i]),
            bool(np.min(traj.F) <= 0.0))


def _columns(U: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``U[:, idx]`` for a 2-D index array, as a read-only strided view when the DOFs form a
    regular grid (``idx[i, k] = idx[0, 0] + a i + b k``, as the station layout gives for one rail
    element per bay), else a copy by fancy indexing. The seven gathers of a result took ~9 ms of
    a template run's ~65 (docs/model.md, "Cost of a step")."""
    idx = np.asarray(idx)
    if U.ndim == 2 and idx.ndim == 2 and idx.size and U.flags.c_contiguous:
        a = int(idx[1, 0] - idx[0, 0]) if idx.shape[0] > 1 else 0
        b = int(idx[0, 1] - idx[0, 0]) if idx.shape[1] > 1 else 0
        i, k = np.indices(idx.shape)
        if a >= 0 and b >= 0 and np.array_equal(idx, idx[0, 0] + a * i + b * k) and idx[0, 0] >= 0 \
                and int(idx.max()) < U.shape[1]:
            step = U.strides[1]
            return np.lib.stride_tricks.as_strided(U[:, int(idx[0, 0]):], shape=(U.shape[0],) + idx.shape,
                                                   strides=(U.strides[0], a * step, b * step), writeable=False)
    return U[:, idx]


def _make_result(params: ModelParams, prob: Problem, tr: Trajectory, defect: Defect, reverse: bool,
                 with_energy: bool) -> SimResult:
    from trackaccel.provenance import provenance

    track = prob.track
    U, V = tr.U, tr.V
    rail_w = _columns(U, track.rail_w)
    rail_v = _columns(V, track.rail_w)
    rail_th = _columns(U, track.rail_theta)
    sl_w = _columns(U, track.sleeper)
    sl_v = _columns(V, track.sleeper)
    seat_w = _columns(U, track.seat)
    seat_v = _columns(V, track.seat)
    wr = rail_w.transpose(0, 2, 1)  # = U[:, track.rail_w.T] without a second gather
    vr = rail_v.transpose(0, 2, 1)
    pad = -(track.kp * (wr - seat_w) + track.cp * (vr - seat_v))
    ballast = -(track.kb * seat_w + track.cb * seat_v)
    tc = tr.t_contact if tr.t_contact is not None else tr.t
    wheel_x = prob.x0 + prob.speed * tc[:, None] + prob.wheel_off[None, :]
    Eb = tr.ballast_energy if tr.ballast_energy is not None else ballast_energy(tr.t, seat_v, track.cb)
    peak = -(tr.seat_min if tr.seat_min is not None else seat_w.min(axis=0))
    eb = None
    if with_energy:
        if tr.work is not None:
            work = tr.work
            alpha = tr.alpha[:: tr.store_every][: len(tr.t)]
        else:
            p = np.sum(tr.F * prob.speed * tr.slope, axis=1)
            work = _cumtrapz(p, tr.t)
            alpha = tr.alpha
        eb = energy_balance(tr.t, U, V, prob.M, prob.C, prob.K, prob.F0, alpha, prob.Ch, work, tr.dissipated)
    defect_x, defect_rail = _defect_centre(defect)
    # rest state: the track alone under its own weight (no vehicle)
    u_rest = track_rest_state(prob)
    rest = -u_rest[track.seat]
    L = track.length
    if reverse:
        rail_w, rail_v = rail_w[:, :, ::-1], rail_v[:, :, ::-1]
        rail_th = -rail_th[:, :, ::-1]
        sl_w, sl_v = sl_w[:, ::-1], sl_v[:, ::-1]
        pad, ballast = pad[:, ::-1], ballast[:, ::-1]
        Eb, peak, rest = Eb[::-1], peak[::-1], rest[::-1]
        wheel_x = L - wheel_x
    inputs: list[str | os.PathLike[str]] = [defect.source] if defect.source and Path(defect.source).is_file() else []
    prov = provenance(
        inputs=inputs,
        params=to_dict(params),
        steps=[{"name": "simulate", "method": tr.method, "dt_s": tr.dt, "steps": tr.steps,
                "refined_on_liftoff": bool(getattr(tr, "refined", False)),
                "rhs_evals": tr.rhs_evals, "start": "static equilibrium",
                "body_frozen_at": prob.body_q.tolist()}],
    )
    return SimResult(
        params=params, method=tr.method, t=tr.t, x_nodes=track.x_nodes.copy(), rail_w=rail_w,
        rail_v=rail_v, rail_theta=rail_th, sleeper_w=sl_w, sleeper_v=sl_v, pad_force=pad,
        ballast_force=ballast, t_contact=tc, wheel_x=wheel_x, contact_force=tr.F,
        ballast_energy=np.ascontiguousarray(Eb), seat_peak_down=np.ascontiguousarray(peak),
        seat_rest_down=np.ascontiguousarray(rest),
        energy=eb, steps=tr.steps, rhs_evals=tr.rhs_evals, newton_iters=tr.newton_iters,
        wall_time_s=tr.wall_time_s, dt=tr.dt, defect_x=defect_x, defect_rail=defect_rail,
        provenance=prov,
    )
