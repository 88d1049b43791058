"""Zhai's explicit two-step scheme for the track/vehicle model (compiled).

Zhai (1996) "Two simple fast integration methods for large-scale dynamic problems in engineering",
Int. J. Numer. Meth. Engng 39, 4199-4214, the usual scheme of vehicle-track dynamics::

    u_{n+1} = u_n + v_n dt + (1/2 + psi) a_n dt^2 - psi a_{n-1} dt^2
    v_{n+1} = v_n + (1 + phi) a_n dt - phi a_{n-1} dt
    a_{n+1} = M^-1 (F0 - K u_{n+1} - C v_{n+1} - B(x_{n+1})^T F(alpha_{n+1}))

with ``psi = phi = 1/2`` (``psi = phi = 0`` on the first step). ``M`` is diagonal, so a step is
one sparse matrix-vector product with ``K`` and one with ``C``: no solve, no iteration,
the Hertz forces are evaluated explicitly. It is conditionally stable: :func:`omega_max` estimates
the highest natural frequency (contact springs included) and :func:`run_zhai` refuses a step
above ``STABILITY_FRACTION / omega_max``.

References
----------
Zhai (1996); Williams (1994), chapter 3 (the model).
"""

from __future__ import annotations

import math
import time

import numpy as np
from numba import njit

from trackaccel.errors import ModelError
from trackaccel.model.assembly import contact_matrix_dense
from trackaccel.model.contact import linear_stiffness
from trackaccel.model.kernels import (
    _contact_rows,
    _contact_work,
    _pair_matvec,
    _record_contact,
    _seat_start,
    _seat_step,
    _split_offdiag,
    _store_state,
    lean_cache_load,
)
from trackaccel.model.problem import Problem, _wheel_x, quasi_static_velocity, static_equilibrium
from trackaccel.model.solver import Trajectory, _step_buffers

#: Largest ``omega_max * dt`` accepted (the scheme's limit with psi = phi = 1/2 is near 1).
STABILITY_FRACTION = 0.5
#: Default step rule (accuracy, not stability; docs/model.md, "Step"): ``omega_max * dt`` at most
#: this ...
STEP_FRACTION = 0.35
#: ... and the vehicle travels at most this far per step [m] (the impacts at a weld's sharpest
#: riser, 10 mm long on the site 1 profile, need about 15 steps along it at any speed).
STEP_TRAVEL = 0.65e-3
#: Near loss of contact (a wheel's force below ``LIFTOFF_LOAD_FRACTION`` of the static wheel load
#: at some step) the impacts on re-contact need ``omega_max * dt`` of at most this: the run is
#: repeated at that step (``simulate``, ``dt=None`` only).
LIFTOFF_STEP_FRACTION = 0.15
LIFTOFF_LOAD_FRACTION = 0.25
#: Load (times the static wheel load) at which the Hertz springs enter ``omega_max``.
PEAK_LOAD_FACTOR = 2.0


def omega_max(prob: Problem, iters: int = 150, load_factor: float = PEAK_LOAD_FACTOR) -> float:
    """Highest natural angular frequency [rad/s] of the linearised system ``M^-1 (K + k_H B^T B)``.

    The Hertz springs are linearised (:func:`~trackaccel.model.contact.linear_stiffness`) at
    ``load_factor`` times ``-sum(F0) / 4``, with the wheels at the start position. NOTE that load
    is not the static wheel load: ``F0`` holds the weight of the track as well and the frozen
    body's suspension forces, so it is 1.7x the wheel load for AQMH 4228 (157 vs 93 kN) and
    about 200x on the BR track (its 1e9 N/m secondary spring); the step rule's constants are
    calibrated with this definition (docs/model.md, "The explicit step"), so it stays until they
    are measured again. Power iteration on the symmetric ``M^-1/2 K M^-1/2`` (dense; a
    fixed, seeded start) with the Rayleigh quotient as the estimate: it converges as
    ``(lambda_2/lambda_1)^(2k)``, below 1e-5 relative after 150 iterations for the thesis
    track (the two highest pairs are 4 % apart in frequency).
    """
    x = _wheel_x(prob, 0.0)
    B = contact_matrix_dense(prob.track, prob.vehicle, x)
    P = load_factor * float(-np.sum(prob.F0)) / 4.0
    s = 1.0 / np.sqrt(prob.mdiag)
    A = prob.K.toarray() + linear_stiffness(P, prob.Ch) * (B.T @ B)
    A *= s[:, None]
    A *= s[None, :]
    rng = np.random.default_rng(0)  # explicit seed: deterministic estimate
    y = rng.standard_normal(prob.ndof)
    y /= np.linalg.norm(y)
    lam = 0.0
    for _ in range(iters):
        z = A @ y
        lam = float(y @ z)
        y = z / np.linalg.norm(z)
    return math.sqrt(max(lam, 0.0))


def explicit_step(prob: Problem, wmax: float | None = None) -> float:
    """The default explicit step [s]: ``min(STEP_FRACTION / omega_max, STEP_TRAVEL / V)``.

    The first bound keeps the second-order error on the highest (contact, rail-on-pad) vibrations
    small, the second resolves the rail profile under the wheels (the time scale of an impact at
    a weld shrinks with speed); see docs/model.md, "Step". ``wmax`` is :func:`omega_max` if known.
    (The caller rounds the step down to a whole number of steps.)
    """
    w = omega_max(prob) if wmax is None else float(wmax)
    return min(STEP_FRACTION / w, STEP_TRAVEL / prob.speed)


@lean_cache_load
@njit(cache=True, fastmath=True)
def _zhai_kernel(nsteps, dt, u, v, a, minv, Kd, ki, kj, kx, Cd, ci, cj, cx, F0, rail_w, rail_t, nst,
                 spacing, wheel_dofs, wheel_rail, wheel_off, x0, V, dxs, dzs, doff, Ch, U, Vs, Fc, Al,
                 Sl, store_every, seats, cb_seat, Eb, seat_min, Dc, Wc, psi, phi):
    # ``K u`` and ``C v``: diagonal (vectorised) plus the symmetric off-diagonal pairs (see
    # _split_offdiag); ``minv`` = 1 / diag(M)
    n = a.shape[0]
    a_prev = a.copy()
    u_old = np.empty(n)
    res = np.empty(n)
    cv = np.empty(n)
    dofs = np.empty((4, 5), np.int64)
    wts = np.empty((4, 5))
    dws = np.empty((4, 5))
    pdofs = np.empty((4, 5), np.int64)
    pwts = np.empty((4, 5))
    drow = np.empty(4, np.int64)
    wrow = np.empty(4)
    dwrow = np.empty(4)
    F = np.empty(4)
    pF = np.empty(4)
    r = np.empty(4)
    pr = np.empty(4)
    rs = np.empty(4)
    cur = np.zeros(4, np.int64)
    dt2 = dt * dt
    C15 = Ch ** 1.5
    vseat = np.empty(seats.shape[0])
    _seat_start(seats, u, v, vseat, seat_min)
    # rows at t = 0 (dws and rs are scratch here: every step rewrites them)
    _contact_rows(x0, wheel_off, wheel_rail, wheel_dofs, rail_w, rail_t, nst, spacing, dxs, dzs,
                  doff, drow, wrow, dwrow, pdofs, pwts, dws, pr, rs, cur)
    for j in range(4):
        pF[j] = Fc[0, j]
    _pair_matvec(Cd, ci, cj, cx, v, cv)
    p_diss = 0.0
    for i in range(n):
        p_diss += v[i] * cv[i]
    D = 0.0
    W = 0.0
    kst = 0
    for step in range(1, nsteps + 1):
        t = step * dt
        ps = psi if step > 1 else 0.0
        ph = phi if step > 1 else 0.0
        cu_a = (0.5 + ps) * dt2
        cu_p = ps * dt2
        cv_a = (1.0 + ph) * dt
        cv_p = ph * dt
        for i in range(n):
            u_old[i] = u[i]
            u[i] = u[i] + v[i] * dt + cu_a * a[i] - cu_p * a_prev[i]
            v[i] = v[i] + cv_a * a[i] - cv_p * a_prev[i]
        # contact at t_{n+1}
        _contact_rows(x0 + V * t, wheel_off, wheel_rail, wheel_dofs, rail_w, rail_t, nst, spacing,
                      dxs, dzs, doff, drow, wrow, dwrow, dofs, wts, dws, r, rs, cur)
        for j in range(4):
            al = 0.0
            for k in range(4):
                d = dofs[j, k]
                if d >= 0:
                    al += wts[j, k] * u[d]
            al += r[j] - u[wheel_dofs[j]]
            Al[step, j] = al
            if al > 0.0:
                F[j] = al * math.sqrt(al) / C15
            else:
                F[j] = 0.0
        # F0 - K u - C v and the damping power v . C v
        _pair_matvec(Kd, ki, kj, kx, u, res)
        _pair_matvec(Cd, ci, cj, cx, v, cv)
        pd = 0.0
        for i in range(n):
            res[i] = F0[i] - res[i] - cv[i]
            pd += v[i] * cv[i]
        for j in range(4):
            for k in range(5):
                d = dofs[j, k]
                if d >= 0:
                    res[d] -= F[j] * wts[j, k]
        for i in range(n):
            a_prev[i] = a[i]
            a[i] = res[i] * minv[i]
        D += 0.5 * dt * (p_diss + pd)
        p_diss = pd
        # discrete work of the moving contact (as the Newmark kernel)
        W = _contact_work(W, F, pF, dofs, wts, pdofs, pwts, r, pr, u, u_old)
        _record_contact(step, F, rs, dofs, dws, u, Fc, Sl)
        _seat_step(dt, seats, cb_seat, u, v, vseat, Eb, seat_min)
        kst = _store_state(step, store_every, kst, u, v, U, Vs, Dc, Wc, D, W)
        if not math.isfinite(u[0]):
            return -step
    return nsteps


def run_zhai(prob: Problem, dt: float | None = None, *, store_every: int = 1, psi: float = 0.5,
             phi: float = 0.5, wmax: float | None = None) -> Trajectory:
    """Zhai's explicit scheme from the quasi-static start (see the module docstring).

    Parameters
    ----------
    prob : Problem
    dt : float [s], optional
        Step; default :func:`explicit_step` (``min(STEP_FRACTION / omega_max, STEP_TRAVEL / V)``,
        2.1e-5 s at 110 km/h on the thesis track). Must satisfy ``omega_max * dt <= STABILITY_FRACTION``.
    store_every : int
        Node-history decimation.
    psi, phi : float
        Zhai's parameters (1/2 each).
    wmax : float [rad/s], optional
        :func:`omega_max` of ``prob`` if the caller has it already.

    Raises
    ------
    ModelError
        Step above the stability limit, or the solution diverged.
    """
    t0 = time.perf_counter()
    wmax = omega_max(prob) if wmax is None else float(wmax)
    dt = explicit_step(prob, wmax) if dt is None else float(dt)
    if not (dt > 0 and math.isfinite(dt)):
        raise ModelError(f"dt must be positive, got {dt}")
    nsteps = max(int(math.ceil(prob.t_end / dt * (1 - 1e-12))), 1)  # never lengthen the step
    dt = prob.t_end / nsteps
    if wmax * dt > STABILITY_FRACTION:
        raise ModelError(f"explicit step {dt:.3g} s is above the stability limit "
                         f"{STABILITY_FRACTION / wmax:.3g} s (omega_max {wmax:.4g} rad/s); use a smaller dt "
                         "or the implicit scheme (scheme='newmark')")
    u, Fst = static_equilibrium(prob, 0.0)
    v = quasi_static_velocity(prob, u)
    a, b = _step_buffers(prob, nsteps, store_every, u, v, Fst)
    done = _zhai_kernel(
        nsteps, dt, u.copy(), v.copy(), a, 1.0 / prob.mdiag, *_split_offdiag(prob.K), *_split_offdiag(prob.C),
        prob.F0, prob.rail_w, prob.rail_t, prob.nst, prob.spacing, prob.wheel_dofs.astype(np.int64), prob.wheel_rail,
        prob.wheel_off, prob.x0, prob.speed, prob.dxs, prob.dzs, prob.doff, prob.Ch, b.U, b.V, b.F,
        b.alpha, b.slope, int(store_every), b.seats, b.cb_seat, b.Eb, b.seat_min, b.D, b.W,
        float(psi), float(phi),
    )
    if done < 0:
        raise ModelError(f"explicit integration diverged at step {-done} (dt = {dt:.3g} s)")
    return b.trajectory(nsteps, dt, store_every, 0, time.perf_counter() - t0, "default-zhai")
