"""Zhai's explicit two-step scheme for the track/vehicle model (compiled).

Zhai (1996) "Two simple fast integration methods for large-scale dynamic problems in engineering",
Int. J. Numer. Meth. Engng 39, 4199-4214, the usual scheme of vehicle-track dynamics::

    u_{n+1} = u_n + v_n dt + (1/2 + psi) a_n dt^2 - psi a_{n-1} dt^2
    v_{n+1} = v_n + (1 + phi) a_n dt - phi a_{n-1} dt
    a_{n+1} = M^-1 (F0 - K u_{n+1} - C v_{n+1} - B(x_{n+1})^T F(alpha_{n+1}))

with ``psi = phi = 1/2`` (``psi = phi = 0`` on the first step). ``M`` is diagonal, so a step is
one banded matrix-vector product with ``K`` and a sparse one with ``C``: no solve, no iteration,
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
import scipy.sparse as sp
from numba import njit

from trackaccel.errors import ModelError
from trackaccel.model.assembly import contact_matrix
from trackaccel.model.contact import linear_stiffness
from trackaccel.model.solver import (
    Problem,
    Trajectory,
    _contact_py,
    _csr_matvec,
    _defect_at,
    _interp_slope,
    _sym_band_matvec,
    _to_lower_band,
    _wheel_rows,
    _wheel_x,
    default_dt,
    quasi_static_velocity,
    static_equilibrium,
)

#: Largest ``omega_max * dt`` accepted (the scheme's limit with psi = phi = 1/2 is near 1).
STABILITY_FRACTION = 0.5


def omega_max(prob: Problem, iters: int = 60) -> float:
    """Highest natural angular frequency [rad/s] of ``M^-1 (K + k_H B^T B)`` (power iteration).

    The contact springs are linearised at twice the static wheel load (stiffer than at rest), with
    the wheels at the start position.
    """
    x = _wheel_x(prob, 0.0)
    B = contact_matrix(prob.track, prob.vehicle, x)
    P = 2.0 * float(-np.sum(prob.F0)) / 4.0
    K = (prob.K + linear_stiffness(P, prob.Ch) * (B.T @ B)).tocsr()
    minv = 1.0 / prob.mdiag
    rng = np.random.default_rng(0)  # explicit seed: deterministic estimate
    y = rng.standard_normal(prob.ndof)
    lam = 0.0
    for _ in range(iters):
        z = minv * (K @ y)
        lam = float(np.linalg.norm(z) / np.linalg.norm(y))
        y = z / np.linalg.norm(z)
    return math.sqrt(lam) * 1.05  # power iteration approaches from below


@njit(cache=True, fastmath=True)
def _zhai_kernel(nsteps, dt, u, v, a, mdiag, Kb, Cp, Ci, Cd, F0, rail_w, rail_t, nst, spacing,
                 wheel_dofs, wheel_rail, wheel_off, x0, V, dxs, dzs, doff, Ch, U, Vs, Fc, Al, Sl,
                 store_every, seats, cb_seat, Eb, seat_min, Dc, Wc, psi, phi):
    n = u.shape[0]
    a_prev = a.copy()
    u_old = np.empty(n)
    ku = np.empty(n)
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
    dt2 = dt * dt
    C15 = Ch ** 1.5
    ns = seats.shape[0]
    vseat = np.empty(ns)
    for q in range(ns):
        vseat[q] = v[seats[q]]
        if u[seats[q]] < seat_min[q]:
            seat_min[q] = u[seats[q]]
    for j in range(4):
        x = x0 + wheel_off[j]
        rail = wheel_rail[j]
        _wheel_rows(x, rail, rail_w, rail_t, nst, spacing, drow, wrow, dwrow)
        for k in range(4):
            pdofs[j, k] = drow[k]
            pwts[j, k] = wrow[k]
        pdofs[j, 4] = wheel_dofs[j]
        pwts[j, 4] = -1.0
        hz, sl = _interp_slope(dxs, dzs, doff[rail], doff[rail + 1], x)
        pr[j] = hz
        pF[j] = Fc[0, j]
    _csr_matvec(Cp, Ci, Cd, v, cv)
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
        for j in range(4):
            x = x0 + V * t + wheel_off[j]
            rail = wheel_rail[j]
            _wheel_rows(x, rail, rail_w, rail_t, nst, spacing, drow, wrow, dwrow)
            al = 0.0
            for k in range(4):
                dofs[j, k] = drow[k]
                wts[j, k] = wrow[k]
                dws[j, k] = dwrow[k]
                if drow[k] >= 0:
                    al += wrow[k] * u[drow[k]]
            dofs[j, 4] = wheel_dofs[j]
            wts[j, 4] = -1.0
            dws[j, 4] = 0.0
            hz, sl = _interp_slope(dxs, dzs, doff[rail], doff[rail + 1], x)
            r[j] = hz
            rs[j] = sl
            al += hz - u[wheel_dofs[j]]
            Al[step, j] = al
            if al > 0.0:
                F[j] = al * math.sqrt(al) / C15
            else:
                F[j] = 0.0
        _sym_band_matvec(Kb, u, ku)
        _csr_matvec(Cp, Ci, Cd, v, cv)
        pd = 0.0
        for i in range(n):
            a_prev[i] = a[i]
            ku[i] = F0[i] - ku[i] - cv[i]
            pd += v[i] * cv[i]
        for j in range(4):
            for k in range(5):
                d = dofs[j, k]
                if d >= 0:
                    ku[d] -= F[j] * wts[j, k]
        for i in range(n):
            a[i] = ku[i] / mdiag[i]
        D += 0.5 * dt * (p_diss + pd)
        p_diss = pd
        # discrete work of the moving contact (as the Newmark kernel)
        for j in range(4):
            h1 = 0.0
            h0 = 0.0
            for k in range(4):
                d = dofs[j, k]
                if d >= 0:
                    h1 += wts[j, k] * 0.5 * (u[d] + u_old[d])
                d = pdofs[j, k]
                if d >= 0:
                    h0 += pwts[j, k] * 0.5 * (u[d] + u_old[d])
            W += 0.5 * (F[j] + pF[j]) * (h1 - h0 + r[j] - pr[j])
            for k in range(5):
                pdofs[j, k] = dofs[j, k]
                pwts[j, k] = wts[j, k]
            pr[j] = r[j]
            pF[j] = F[j]
            Fc[step, j] = F[j]
            s = rs[j]
            for k in range(4):
                d = dofs[j, k]
                if d >= 0:
                    s += dws[j, k] * u[d]
            Sl[step, j] = s
        for q in range(ns):
            vq = v[seats[q]]
            Eb[q] += 0.5 * dt * cb_seat[q] * (vseat[q] * vseat[q] + vq * vq)
            vseat[q] = vq
            uq = u[seats[q]]
            if uq < seat_min[q]:
                seat_min[q] = uq
        if step % store_every == 0:
            kst += 1
            for i in range(n):
                U[kst, i] = u[i]
                Vs[kst, i] = v[i]
            Dc[kst] = D
            Wc[kst] = W
        if not math.isfinite(u[0]):
            return -step
    return nsteps


def run_zhai(prob: Problem, dt: float | None = None, *, store_every: int = 1, psi: float = 0.5,
             phi: float = 0.5) -> Trajectory:
    """Zhai's explicit scheme from the quasi-static start (see the module docstring).

    Parameters
    ----------
    prob : Problem
    dt : float [s], optional
        Step; default :func:`~trackaccel.model.solver.default_dt` (2e-5 s). Must satisfy
        ``omega_max * dt <= STABILITY_FRACTION``.
    store_every : int
        Node-history decimation.
    psi, phi : float
        Zhai's parameters (1/2 each).

    Raises
    ------
    ModelError
        Step above the stability limit, or the solution diverged.
    """
    dt = default_dt(prob) if dt is None else float(dt)
    if not (dt > 0 and math.isfinite(dt)):
        raise ModelError(f"dt must be positive, got {dt}")
    nsteps = max(int(math.ceil(prob.t_end / dt * (1 - 1e-12))), 1)  # never lengthen the step
    dt = prob.t_end / nsteps
    t0 = time.perf_counter()
    wmax = omega_max(prob)
    if wmax * dt > STABILITY_FRACTION:
        raise ModelError(f"explicit step {dt:.3g} s is above the stability limit "
                         f"{STABILITY_FRACTION / wmax:.3g} s (omega_max {wmax:.4g} rad/s); use a smaller dt "
                         "or the implicit scheme (scheme='newmark')")
    u, Fst = static_equilibrium(prob, 0.0)
    v = quasi_static_velocity(prob, u)
    n = prob.ndof
    x = _wheel_x(prob, 0.0)
    B = contact_matrix(prob.track, prob.vehicle, x)
    a = (prob.F0 - prob.K @ u - prob.C @ v - B.T @ Fst) / prob.mdiag
    Kb = _to_lower_band(prob.K, prob.bw)
    Csr = sp.csr_matrix(prob.C)
    Csr.eliminate_zeros()
    nst_store = nsteps // store_every
    U = np.empty((nst_store + 1, n))
    U[0] = u
    Vs = np.empty((nst_store + 1, n))
    Vs[0] = v
    Fc = np.empty((nsteps + 1, 4))
    Fc[0] = Fst
    Al = np.empty((nsteps + 1, 4))
    Al[0] = B @ u + _defect_at(prob, x)
    Sl = np.zeros((nsteps + 1, 4))
    Sl[0] = _contact_py(prob, 0.0, u)[3]
    seats = prob.track.seat.ravel().astype(np.int64)
    cb_seat = prob.track.cb.ravel().astype(float)
    Eb = np.zeros(len(seats))
    seat_min = np.full(len(seats), np.inf)
    Dc = np.zeros(nst_store + 1)
    Wc = np.zeros(nst_store + 1)
    done = _zhai_kernel(
        nsteps, dt, u.copy(), v.copy(), a, prob.mdiag, Kb, Csr.indptr.astype(np.int64),
        Csr.indices.astype(np.int64), Csr.data.astype(float), prob.F0, prob.rail_w, prob.rail_t,
        prob.nst, prob.spacing, prob.wheel_dofs.astype(np.int64), prob.wheel_rail, prob.wheel_off,
        prob.x0, prob.speed, prob.dxs, prob.dzs, prob.doff, prob.Ch, U, Vs, Fc, Al, Sl,
        int(store_every), seats, cb_seat, Eb, seat_min, Dc, Wc, float(psi), float(phi),
    )
    if done < 0:
        raise ModelError(f"explicit integration diverged at step {-done} (dt = {dt:.3g} s)")
    wall = time.perf_counter() - t0
    tfine = np.arange(nsteps + 1) * dt
    tr = Trajectory(tfine[::store_every][: nst_store + 1], U, Vs, Fc, Al, Sl, nsteps, nsteps, 0,
                    wall, "default-zhai", dt)
    tr.t_contact = tfine
    tr.ballast_energy = Eb.reshape(-1, 2)
    tr.seat_min = seat_min.reshape(-1, 2)
    tr.dissipated = Dc
    tr.work = Wc
    tr.store_every = int(store_every)
    return tr
