"""Time integration of the track/vehicle model: static equilibrium, implicit Newmark, RK reference.

(The default fixed-step scheme, Zhai's explicit method, is in :mod:`trackaccel.model.explicit`.
Both fixed-step schemes share the problem set-up and static start of :mod:`trackaccel.model.problem`
and the compiled helpers of :mod:`trackaccel.model.kernels`.)

The equations of motion are ``M a + C v + K u = F0 - B(x(t))^T F(alpha)`` with the constant linear
part (``M`` diagonal, ``C`` and ``K`` banded, block diagonal track | vehicle), a constant load
``F0`` (gravity and the frozen body's secondary spring forces) and the Hertz forces
``F_j = (alpha_j/C)^1.5`` of the four wheels, ``alpha = B u + r`` (:mod:`.contact`).

Implicit scheme (``scheme="newmark"``): Newmark average acceleration (trapezoidal rule; unconditionally stable, no
numerical damping, energy conserving for the linear part). The effective matrix
``K + 2C/dt + 4M/dt^2`` is constant: it is Cholesky-factorised ONCE in band form. Each step needs
one banded solve for the linear predictor and a Newton iteration on the four contact compressions
only, using ``S = B K_eff^-1 B^T`` (4x4) built from precomputed columns of ``K_eff^-1`` at the rail
and wheel DOFs (a Schur/Woodbury low-rank correction). The step loop is compiled with numba.

Reference: scipy ``solve_ivp`` (RK45, as the thesis's ode45, or DOP853) on the first-order system.

References
----------
Williams (1994), sections 3.5-3.6 (RK45 state-space solution); Newmark (1959); Zhai (1996) for
fast schemes in train/track dynamics.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp

from trackaccel.errors import ModelError
from trackaccel.model.assembly import (
    contact_matrix_dense,
)
from trackaccel.model.kernels import _newmark_kernel, _split_band, _split_offdiag
from trackaccel.model.problem import (
    Problem,
    _defect_at,
    _to_lower_band,
    _wheel_x,
    quasi_static_velocity,
    static_equilibrium,
)

log = logging.getLogger("trackaccel")


# ---------------------------------------------------------------------------------------------

@dataclass
class Trajectory:
    """Raw integration output on the time grid ``t`` (see :class:`~.result.SimResult`)."""

    t: np.ndarray
    U: np.ndarray  # (nt, ndof)
    V: np.ndarray
    F: np.ndarray  # (nt, 4) contact forces [N]
    alpha: np.ndarray  # (nt, 4) compressions [m]
    slope: np.ndarray  # (nt, 4) d(rail height + defect)/dx under each wheel [-]
    steps: int
    rhs_evals: int
    newton_iters: int
    wall_time_s: float
    method: str
    dt: float | None
    t_contact: np.ndarray | None = None  # time grid of F/alpha/slope (default: t)
    ballast_energy: np.ndarray | None = None  # (n_sleepers, 2) [J], in-loop trapezoid
    seat_min: np.ndarray | None = None  # (n_sleepers, 2) [m], minimum over every step
    dissipated: np.ndarray | None = None  # cumulative damping dissipation at t [J]
    work: np.ndarray | None = None  # cumulative work input at t [J]
    store_every: int = 1
    refined: bool = False  # rerun at a finer step after a wheel lost (or nearly lost) contact


def default_dt(prob: Problem, f_max: float = 2000.0, points_per_period: int = 25) -> float:
    """Step [s] resolving ``f_max`` (contact / pinned-pinned resonances, 1-2 kHz) with
    ``points_per_period`` steps, rounded so the run has an integer number of steps."""
    dt = 1.0 / (f_max * points_per_period)
    n = max(int(math.ceil(prob.t_end / dt)), 1)
    return prob.t_end / n


def prepare_newmark(prob: Problem, dt: float) -> tuple[np.ndarray, ...]:
    """Factorise ``K_eff`` once; return ``(L_band, C_band, Kinv_cols, cmap, Kinv_cc)``.

    ``Kinv_cols[c]`` is row ``c`` of ``K_eff^-1`` for contact DOF ``c`` (rail DOFs, then wheels);
    ``cmap[dof]`` maps a global DOF to ``c`` (-1 if none); ``Kinv_cc`` is the contact block.
    """
    Keff = (prob.K + (2.0 / dt) * prob.C + (4.0 / dt**2) * sp.diags(prob.mdiag)).tocsr()
    ab = _to_lower_band(Keff, prob.bw)
    try:
        L = la.cholesky_banded(ab, lower=True)
    except la.LinAlgError as err:
        raise ModelError(f"effective stiffness matrix is not positive definite: {err}") from None
    Cb = _to_lower_band(prob.C, prob.bw)
    cdofs = np.concatenate([prob.rail_w.ravel(), prob.rail_t.ravel(), prob.wheel_dofs])
    cmap = -np.ones(prob.ndof, np.int64)
    cmap[cdofs] = np.arange(len(cdofs))
    E = np.zeros((prob.ndof, len(cdofs)))
    E[cdofs, np.arange(len(cdofs))] = 1.0
    cols = la.cho_solve_banded((L, True), E)  # (ndof, nc)
    return L, Cb, np.ascontiguousarray(cols.T), cmap, np.ascontiguousarray(cols[cdofs, :])


@dataclass
class _StepBuffers:
    """The arrays a compiled kernel fills, row 0 holding the start state (see :func:`_step_buffers`)."""

    U: np.ndarray  # (nst_store + 1, ndof) [m]
    V: np.ndarray  # (nst_store + 1, ndof) [m/s]
    F: np.ndarray  # (nsteps + 1, 4) [N]
    alpha: np.ndarray  # (nsteps + 1, 4) [m]
    slope: np.ndarray  # (nsteps + 1, 4) [-]
    seats: np.ndarray  # rail-seat DOFs (sleeper i rail A, rail B)
    cb_seat: np.ndarray  # ballast damping at each seat [N s/m]
    Eb: np.ndarray  # ballast damper energy per seat [J]
    seat_min: np.ndarray  # lowest seat displacement [m]
    D: np.ndarray  # cumulative dissipation at the stored times [J]
    W: np.ndarray  # cumulative contact work at the stored times [J]
    nst_store: int

    def trajectory(self, nsteps: int, dt: float, store_every: int, newton_iters: int, wall: float,
                   method: str, with_dissipation: bool = True) -> Trajectory:
        """The :class:`Trajectory` of a finished fixed-step run."""
        tfine = np.arange(nsteps + 1) * dt
        tr = Trajectory(tfine[::store_every][: self.nst_store + 1], self.U, self.V, self.F, self.alpha,
                        self.slope, nsteps, nsteps, int(newton_iters), wall, method, dt)
        tr.t_contact = tfine
        tr.ballast_energy = self.Eb.reshape(-1, 2)
        tr.seat_min = self.seat_min.reshape(-1, 2)
        tr.dissipated = self.D if with_dissipation else None
        tr.work = self.W
        tr.store_every = int(store_every)
        return tr


def _step_buffers(prob: Problem, nsteps: int, store_every: int, u: np.ndarray, v: np.ndarray,
                  Fst: np.ndarray) -> tuple[np.ndarray, _StepBuffers]:
    """Start acceleration [m/s^2] from the static start ``(u, v, Fst)`` and the output arrays of a
    fixed-step run (shared by :func:`run_newmark` and :func:`~.explicit.run_zhai`)."""
    n = prob.ndof
    x = _wheel_x(prob, 0.0)
    B = contact_matrix_dense(prob.track, prob.vehicle, x)
    a = (prob.F0 - prob.K @ u - prob.C @ v - B.T @ Fst) / prob.mdiag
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
    seats = prob.track.seat.ravel().astype(np.int64)  # order: sleeper i rail A, rail B
    cb_seat = prob.track.cb.ravel().astype(float)
    return a, _StepBuffers(U, Vs, Fc, Al, Sl, seats, cb_seat, np.zeros(len(seats)),
                           np.full(len(seats), np.inf), np.zeros(nst_store + 1), np.zeros(nst_store + 1),
                           nst_store)


def run_newmark(prob: Problem, dt: float | None = None, *, tol: float = 1e-13, store_every: int = 1,
                with_dissipation: bool = True) -> Trajectory:
    """Implicit Newmark average acceleration with Newton on the contact DOFs (compiled).

    Parameters
    ----------
    prob : Problem
    dt : float [s], optional
        Time step; default :func:`default_dt` (25 steps per period of 2 kHz, about 2e-5 s).
    tol : float [m]
        Newton tolerance on the contact compression residual.
    store_every : int
        Keep displacements and velocities of all DOFs every ``store_every`` steps (contact forces,
        ballast energy and the sleeper-seat peaks are always evaluated every step).
    with_dissipation : bool
        Integrate the total damping dissipation ``v^T C v`` (energy balance) in the loop.
    """
    dt = default_dt(prob) if dt is None else float(dt)
    if not (dt > 0 and math.isfinite(dt)):
        raise ModelError(f"dt must be positive, got {dt}")
    nsteps = max(int(round(prob.t_end / dt)), 1)
    dt = prob.t_end / nsteps
    t0 = time.perf_counter()
    u, Fst = static_equilibrium(prob, 0.0)
    v = quasi_static_velocity(prob, u)
    L, Cb, Kc, cmap, Kcc = prepare_newmark(prob, dt)
    Lf, Lb, inv_d = _split_band(L)
    a, b = _step_buffers(prob, nsteps, store_every, u, v, Fst)
    done, iters = _newmark_kernel(
        nsteps, dt, u.copy(), v, a, prob.mdiag, Lf, Lb, inv_d, *_split_offdiag(prob.C), prob.F0, Kc, Kcc,
        cmap, prob.rail_w, prob.rail_t, prob.nst, prob.spacing, prob.wheel_dofs.astype(np.int64),
        prob.wheel_rail, prob.wheel_off, prob.x0, prob.speed, prob.dxs, prob.dzs, prob.doff,
        prob.Ch, b.U, b.V, b.F, b.alpha, b.slope, tol, int(store_every), b.seats, b.cb_seat, b.Eb,
        b.seat_min, b.D, b.W, bool(with_dissipation),
    )
    if done < 0:
        raise ModelError(f"contact Newton iteration did not converge at step {-done} (dt = {dt:.3g} s)")
    return b.trajectory(nsteps, dt, store_every, iters, time.perf_counter() - t0, "default-newmark",
                        with_dissipation)


def _contact_py(prob: Problem, t: float, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Contact forces, generalised force, compressions and slopes at ``(t, u)`` (numpy)."""
    from trackaccel.model.elements import hermite, hermite_slope

    x = _wheel_x(prob, t)
    Q = np.zeros(prob.ndof)
    F = np.zeros(4)
    al = np.zeros(4)
    sl = np.zeros(4)
    for j in range(4):
        rail = int(prob.wheel_rail[j])
        e = min(int(x[j] / prob.spacing), prob.nst)
        xi = (x[j] - e * prob.spacing) / prob.spacing
        N = hermite(xi, prob.spacing)
        dN = hermite_slope(xi, prob.spacing)
        d = []
        if e - 1 >= 0:
            d += [(prob.rail_w[rail, e - 1], 0), (prob.rail_t[rail, e - 1], 1)]
        if e < prob.nst:
            d += [(prob.rail_w[rail, e], 2), (prob.rail_t[rail, e], 3)]
        lo, hi = prob.doff[rail], prob.doff[rail + 1]
        xs, zs = prob.dxs[lo:hi], prob.dzs[lo:hi]
        h = float(np.interp(x[j], xs, zs, left=0.0, right=0.0))
        k = np.searchsorted(xs, x[j]) if xs[0] < x[j] < xs[-1] else -1
        s = (zs[k] - zs[k - 1]) / (xs[k] - xs[k - 1]) if k > 0 else 0.0
        a_ = h - u[prob.wheel_dofs[j]] + sum(N[c] * u[i] for i, c in d)
        f = (a_ / prob.Ch) ** 1.5 if a_ > 0 else 0.0
        for i, c in d:
            Q[i] -= N[c] * f
        Q[prob.wheel_dofs[j]] += f
        F[j], al[j] = f, a_
        sl[j] = s + sum(dN[c] * u[i] for i, c in d)
    return F, Q, al, sl


def run_reference(prob: Problem, t_eval: np.ndarray | None = None, *, method: str = "RK45",
                  rtol: float = 1e-7, atol: float = 1e-10, on_step=None) -> Trajectory:
    """Accurate reference: scipy ``solve_ivp`` on ``y = [u, v]`` from the static equilibrium.

    Parameters
    ----------
    prob : Problem
    t_eval : ndarray [s], optional
        Output times (default: the default scheme's grid).
    method : {"RK45", "DOP853"}
    rtol, atol : float
        Tolerances (``atol`` [m and m/s]); the thesis ran ode45 at 1e-5.
    on_step : callable, optional
        Called as ``on_step(t, t_end)`` after every accepted step (progress display).
    """

    n = prob.ndof
    u0, _ = static_equilibrium(prob, 0.0)
    y0 = np.concatenate([u0, quasi_static_velocity(prob, u0)])
    K, C, F0, m = prob.K, prob.C, prob.F0, prob.mdiag
    nfev = [0]

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        nfev[0] += 1
        u, v = y[:n], y[n:]
        _, Q, _, _ = _contact_py(prob, t, u)
        acc = (F0 + Q - K @ u - C @ v) / m
        return np.concatenate([v, acc])

    if t_eval is None:
        dt = default_dt(prob)
        t_eval = np.linspace(0.0, prob.t_end, int(round(prob.t_end / dt)) + 1)
    t_eval = np.asarray(t_eval, float)
    from scipy.integrate import DOP853, RK45

    cls = {"RK45": RK45, "DOP853": DOP853}.get(method)
    if cls is None:
        raise ModelError(f"reference method must be RK45 or DOP853, got {method!r}")
    t0 = time.perf_counter()
    solver = cls(rhs, 0.0, y0, prob.t_end, rtol=rtol, atol=atol)
    Y = np.empty((len(t_eval), 2 * n))
    k = 0
    while k < len(t_eval) and t_eval[k] <= 0.0:
        Y[k] = y0
        k += 1
    steps = 0
    while solver.status == "running":
        msg = solver.step()
        if solver.status == "failed":
            raise ModelError(f"reference integrator failed: {msg}")
        steps += 1
        if on_step is not None:
            on_step(solver.t, prob.t_end)
        if k < len(t_eval) and t_eval[k] <= solver.t:
            dense = solver.dense_output()
            while k < len(t_eval) and t_eval[k] <= solver.t:
                Y[k] = dense(t_eval[k])
                k += 1
    wall = time.perf_counter() - t0
    U, Vv = Y[:, :n].copy(), Y[:, n:].copy()
    F, A, S = _contact_batch(prob, t_eval, U)
    return Trajectory(t_eval, U, Vv, F, A, S, steps, int(nfev[0]), 0, wall, f"reference-{method}", None)


def _contact_batch(prob: Problem, t: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Contact forces, compressions and slopes for many states at once (vectorised numpy)."""
    from trackaccel.model.elements import hermite, hermite_slope

    nt = len(t)
    F = np.zeros((nt, 4))
    A = np.zeros((nt, 4))
    S = np.zeros((nt, 4))
    rows = np.arange(nt)
    for j in range(4):
        rail = int(prob.wheel_rail[j])
        x = prob.x0 + prob.speed * np.asarray(t) + prob.wheel_off[j]
        e = np.minimum((x / prob.spacing).astype(int), prob.nst)
        xi = (x - e * prob.spacing) / prob.spacing
        N = hermite(xi, prob.spacing)
        dN = hermite_slope(xi, prob.spacing)
        h = np.zeros(nt)
        sl = np.zeros(nt)
        parts = ((prob.rail_w, e - 1), (prob.rail_t, e - 1), (prob.rail_w, e), (prob.rail_t, e))
        for c, (arr, node) in enumerate(parts):
            ok = (node >= 0) & (node < prob.nst)
            d = arr[rail, np.clip(node, 0, prob.nst - 1)]
            val = np.where(ok, U[rows, d], 0.0)
            h += N[c] * val
            sl += dN[c] * val
        lo, hi = prob.doff[rail], prob.doff[rail + 1]
        xs, zs = prob.dxs[lo:hi], prob.dzs[lo:hi]
        r = np.interp(x, xs, zs, left=0.0, right=0.0)
        k = np.clip(np.searchsorted(xs, x), 1, len(xs) - 1)
        inside = (x > xs[0]) & (x < xs[-1])
        rs = np.where(inside, (zs[k] - zs[k - 1]) / (xs[k] - xs[k - 1]), 0.0)
        a = h - U[:, prob.wheel_dofs[j]] + r
        A[:, j] = a
        F[:, j] = (np.maximum(a, 0.0) / prob.Ch) ** 1.5
        S[:, j] = sl + rs
    return F, A, S
