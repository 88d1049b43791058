"""Time integration of the track/vehicle model: static equilibrium, implicit Newmark, RK reference.

(The default fixed-step scheme, Zhai's explicit method, is in :mod:`trackaccel.model.explicit`
and reuses the problem set-up, static start and compiled helpers of this module.)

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

import functools
import logging
import math
import time
from dataclasses import dataclass

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
from numba import njit

from trackaccel.errors import ModelError
from trackaccel.model.assembly import (
    TrackSystem,
    VehicleSystem,
    assemble_track,
    assemble_vehicle,
    block_system,
    contact_matrix_dense,
)
from trackaccel.model.contact import hertz_constant, linear_stiffness
from trackaccel.model.defects import Defect
from trackaccel.model.params import G, ModelParams, TrackParams, VehicleParams

log = logging.getLogger("trackaccel")


# ---------------------------------------------------------------------------------------------
# The problem in arrays
# ---------------------------------------------------------------------------------------------

@dataclass
class Problem:
    """Everything the integrators need, as arrays (built by :func:`build_problem`)."""

    track: TrackSystem
    vehicle: VehicleSystem
    M: sp.csr_matrix
    C: sp.csr_matrix
    K: sp.csr_matrix
    mdiag: np.ndarray
    F0: np.ndarray
    ndof: int
    bw: int
    Ch: float
    speed: float
    x0: float  # trailing-axle position at t = 0 [m]
    t_end: float
    wheel_dofs: np.ndarray  # global
    wheel_rail: np.ndarray
    wheel_off: np.ndarray
    rail_w: np.ndarray
    rail_t: np.ndarray
    nst: int
    spacing: float
    dxs: np.ndarray
    dzs: np.ndarray
    doff: np.ndarray
    body_q: np.ndarray  # frozen body [bounce, roll]
    defect: Defect
    F_grav: np.ndarray | None = None  # gravity only [N]
    K_track_band: np.ndarray | None = None  # track K in lower band storage (static solutions)


def _band_width(A: sp.spmatrix) -> int:
    A = sp.coo_matrix(A)
    return int(np.max(np.abs(A.row - A.col))) if A.nnz else 0


def _to_lower_band(A: sp.spmatrix, bw: int) -> np.ndarray:
    """Symmetric sparse matrix -> lower band storage ``ab[k, j] = A[j+k, j]``."""
    A = sp.coo_matrix(A)
    n = A.shape[0]
    ab = np.zeros((bw + 1, n))
    keep = A.row >= A.col
    np.add.at(ab, (A.row[keep] - A.col[keep], A.col[keep]), A.data[keep])
    return ab


@functools.lru_cache(maxsize=32)
def _track_system_cached(track: TrackParams) -> TrackSystem:
    return _read_only(assemble_track(track))


@functools.lru_cache(maxsize=32)
def _vehicle_system_cached(vehicle: VehicleParams, frozen_body: bool) -> VehicleSystem:
    return _read_only(assemble_vehicle(vehicle, frozen_body=frozen_body))


def _read_only(system):
    """``system`` with its numpy arrays made read-only (a cached system is shared by runs)."""
    for v in vars(system).values():
        if isinstance(v, np.ndarray):
            v.setflags(write=False)
    return system


def _track_system(track: TrackParams) -> TrackSystem:
    """:func:`~.assembly.assemble_track`, memoised on the (frozen, hashable) parameters: the runs
    of a fit or of a template grid repeat the same track and vehicle (per run ~4 ms of set-up;
    docs/model.md, "Cost of a step"). Unhashable parameters are assembled every time."""
    try:
        return _track_system_cached(track)
    except TypeError:  # unhashable parameter object
        return assemble_track(track)


def _vehicle_system(vehicle: VehicleParams, frozen_body: bool) -> VehicleSystem:
    """:func:`~.assembly.assemble_vehicle`, memoised as :func:`_track_system`."""
    try:
        return _vehicle_system_cached(vehicle, bool(frozen_body))
    except TypeError:
        return assemble_vehicle(vehicle, frozen_body=frozen_body)


def build_problem(params: ModelParams, defect: Defect, *, body_q: np.ndarray | None = None) -> Problem:
    """Assemble the frozen-body system and the run geometry for ``params``.

    ``body_q`` is the frozen body ``[bounce, roll]``; by default the static value with the body
    free (:func:`static_body_position`), scaled by ``run.body_height_factor``, plus
    ``run.body_roll``.
    """
    track = _track_system(params.track)
    veh = _vehicle_system(params.vehicle, True)
    M, C, K = block_system(track, veh)
    n = track.ndof + veh.ndof
    mdiag = M.diagonal().copy()
    rot = np.concatenate([track.is_rotation, veh.is_rotation])
    Ch = hertz_constant(params.contact)
    F_grav = np.where(rot, 0.0, -G * mdiag)
    bw = max(_band_width(K), _band_width(C))
    dxs, dzs, doff = defect.tables(track.length)
    prob = Problem(
        track=track, vehicle=veh, M=M, C=C, K=K, mdiag=mdiag, F0=F_grav.copy(), ndof=n, bw=bw, Ch=Ch,
        speed=params.run.speed, x0=params.run.start_bay * params.track.spacing,
        t_end=(params.run.end_bay - params.run.start_bay) * params.track.spacing / params.run.speed,
        wheel_dofs=veh.wheel_dofs + track.ndof, wheel_rail=veh.wheel_rail.astype(np.int64),
        # the contact interpolates on every rail node (element_length = spacing for 1 element/bay)
        wheel_off=veh.wheel_offset.astype(float), rail_w=track.rail_node_w.astype(np.int64),
        rail_t=track.rail_node_theta.astype(np.int64), nst=track.rail_node_w.shape[1],
        spacing=track.element_length, dxs=dxs, dzs=dzs, doff=doff, body_q=np.zeros(2),
        defect=defect, F_grav=F_grav, K_track_band=_to_lower_band(track.K, _band_width(track.K)),
    )
    if body_q is None:
        qs = static_body_position(prob, params.vehicle)
        body_q = np.array([params.run.body_height_factor * qs[0], qs[1] + params.run.body_roll])
    set_body(prob, body_q)
    return prob


def set_body(prob: Problem, body_q: np.ndarray) -> None:
    """Freeze the body at ``body_q = [bounce, roll]`` [m, rad]: updates the constant load ``F0``."""
    prob.body_q = np.asarray(body_q, float).copy()
    prob.F0 = _load_with_body(prob, prob.body_q)


def _load_with_body(prob: Problem, q: np.ndarray) -> np.ndarray:
    F0 = prob.F_grav.copy()
    F0[prob.track.ndof:] -= prob.vehicle.K_body @ q
    return F0


def _wheel_x(prob: Problem, t: float) -> np.ndarray:
    return prob.x0 + prob.speed * t + prob.wheel_off


def _defect_at(prob: Problem, x: np.ndarray) -> np.ndarray:
    return np.array([prob.defect.height(int(prob.wheel_rail[j]), x[j]) for j in range(4)])


# ---------------------------------------------------------------------------------------------
# Static equilibrium
# ---------------------------------------------------------------------------------------------

def _static_newton(Kt_band: np.ndarray, Kv: np.ndarray, F0: np.ndarray, B: np.ndarray, r: np.ndarray,
                   Ch: float, P_guess: float) -> tuple[np.ndarray, np.ndarray]:
    """Solve ``K u + B^T F(B u + r) = F0`` by Newton on the four contact compressions.

    ``K = diag(K_track, Kv)``: the track in lower band storage ``Kt_band``, the vehicle dense,
    ``B`` the dense (4, ndof) contact matrix (:func:`~.assembly.contact_matrix_dense`). ``K`` alone
    may be singular (the free-body vehicle hangs on the contact), ``A = K + k B^T B`` with the
    contact linearised at ``P_guess`` is not. Adding ``k B^T B u`` to both sides gives
    ``u = u0 + Z (k alpha - F(alpha))`` with ``u0 = A^-1 (F0 - k B^T r)`` and ``Z = A^-1 B^T``, so
    the compressions satisfy the 4x4 system
    ``h(alpha) = alpha - (B u0 + r) - S (k alpha - F(alpha)) = 0``, ``S = B Z``, solved by Newton
    (``J = I - S (k I - diag F'(alpha))``). ``A`` is solved once for the five right-hand sides by
    blocks (:func:`_contact_block_solve`): the same equations as a Newton iteration on all DOFs,
    at a fraction of the cost.
    """
    P = max(P_guess, 1.0)
    k = linear_stiffness(P, Ch)
    a_s = Ch * P ** (2.0 / 3.0)
    rhs = np.empty((B.shape[1], 5))
    rhs[:, 0] = F0 - k * (B.T @ r)
    rhs[:, 1:] = B.T
    X = _contact_block_solve(Kt_band, Kv, B, k, rhs)
    u0, Z = X[:, 0], X[:, 1:]
    a0 = B @ u0 + r
    S = B @ Z
    eye = np.eye(4)
    alpha = a0 + S @ np.full(4, k * a_s - P)  # the linearised-contact solution
    for _ in range(100):
        ap = np.maximum(alpha, 0.0)
        F = (ap / Ch) ** 1.5
        dF = np.where(alpha > 0, 1.5 * np.sqrt(ap) / Ch**1.5, 0.0)
        h = alpha - a0 - S @ (k * alpha - F)
        dal = np.linalg.solve(eye - S * (k - dF)[None, :], -h)
        alpha = alpha + dal
        if np.max(np.abs(dal)) < 1e-18 + 1e-13 * np.max(np.abs(alpha)):
            break
    else:
        raise ModelError("static equilibrium did not converge (Newton, 100 iterations)")
    if np.any(alpha <= 0):
        raise ModelError("static equilibrium: a wheel is not in contact (check loads and defect)")
    F = (alpha / Ch) ** 1.5
    u = u0 + Z @ (k * alpha - F)
    return u, F


def _contact_block_solve(Kt_band: np.ndarray, Kv: np.ndarray, B: np.ndarray, k: float,
                         rhs: np.ndarray) -> np.ndarray:
    """``X = (K + k B^T B)^-1 rhs`` with ``K = diag(K_track, Kv)``, by blocks.

    ``A = [[At, Atv], [Atv^T, Av]]``: ``At = K_track + k Bt^T Bt`` stays inside the track's band
    (a wheel's row touches the two nodes of one rail element), so it is factorised by banded
    Cholesky; the vehicle block goes through its small Schur complement
    ``Av - Atv^T At^-1 Atv`` (11-13 DOFs). This replaced a sparse LU of the whole ``A``
    (scipy's SuperLU plus format conversions: ~7 ms a solve against ~0.3 ms; docs/model.md).
    """
    nt = Kt_band.shape[1]
    bt = Kt_band.shape[0] - 1
    Bt, Bw = B[:, :nt], B[:, nt:]
    ab = Kt_band.copy()
    for j in range(B.shape[0]):
        d = np.flatnonzero(Bt[j])
        for p in d:
            for q in d:
                if p >= q:
                    if p - q > bt:
                        raise ModelError("contact row outside the track band")  # not for this mesh
                    ab[p - q, q] += k * Bt[j, p] * Bt[j, q]
    Atv = k * (Bt.T @ Bw)
    Av = Kv + k * (Bw.T @ Bw)
    try:
        L = la.cholesky_banded(ab, lower=True)
        Y = la.cho_solve_banded((L, True), np.hstack([rhs[:nt], Atv]), check_finite=False)
        m = rhs.shape[1]
        Yr, Ya = Y[:, :m], Y[:, m:]
        Xv = np.linalg.solve(Av - Atv.T @ Ya, rhs[nt:] - Atv.T @ Yr)
    except (la.LinAlgError, np.linalg.LinAlgError) as err:  # a wheel has lost contact
        raise ModelError(f"static equilibrium failed: {err} (is every wheel in contact?)") from None
    return np.vstack([Yr - Ya @ Xv, Xv])


def static_body_position(prob: Problem, vehicle: VehicleParams) -> np.ndarray:
    """Static ``[bounce, roll]`` of the half body with the body free [m, rad] (wheels at ``x0``)."""
    veh = _vehicle_system(vehicle, False)
    track = prob.track
    M = np.concatenate([track.M.diagonal(), np.diag(veh.M)])
    rot = np.concatenate([track.is_rotation, veh.is_rotation])
    F0 = np.where(rot, 0.0, -G * M)
    x = prob.x0 + veh.wheel_offset
    B = contact_matrix_dense(track, veh, x)
    r = _defect_at(prob, x)
    u, _ = _static_newton(prob.K_track_band, veh.K, F0, B, r, prob.Ch, vehicle.total_mass * G / 4)
    nb = track.ndof + veh.ndof - 2
    return u[nb:nb + 2].copy()


def track_rest_state(prob: Problem) -> np.ndarray:
    """Displacement [m, rad] of the track alone under its own weight (no vehicle): banded Cholesky
    of the track's ``K`` (in place of a sparse LU, which also imported ``scipy.sparse.linalg``)."""
    L = la.cholesky_banded(prob.K_track_band, lower=True)
    return la.cho_solve_banded((L, True), prob.F_grav[: prob.track.ndof], check_finite=False)


def quasi_static_velocity(prob: Problem, u0: np.ndarray, h: float = 1e-3) -> np.ndarray:
    """Velocity of the quasi-static solution at ``t = 0``: ``V du_static/dx`` [m/s].

    Starting with these velocities (rather than zero) means the deflection bowl already travels
    with the vehicle, which removes most of the start-up transient of a static start. The
    derivative is a one-sided difference over ``h`` metres of travel.
    """
    dt = h / prob.speed
    u1, _ = static_equilibrium(prob, dt)
    return (u1 - u0) / dt


def static_equilibrium(prob: Problem, t: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Static displacement ``u`` [m, rad] and wheel forces [N] with the wheels at time ``t``.

    References
    ----------
    Williams (1994), section 3.6.2 (initial conditions; here replaced by equilibrium).
    """
    x = _wheel_x(prob, t)
    B = contact_matrix_dense(prob.track, prob.vehicle, x)
    return _static_newton(prob.K_track_band, prob.vehicle.K, prob.F0, B, _defect_at(prob, x), prob.Ch,
                          float(-np.sum(prob.F0)) / 4.0)


# ---------------------------------------------------------------------------------------------
# Compiled kernels
# ---------------------------------------------------------------------------------------------

@njit(cache=True, fastmath=True)
def _band_solve(Lr, Lb, inv_d, b, outp):
    """Solve (L L^T) x = b for a banded Cholesky factor L; x is ``outp[bw:bw+n]``.

    Storage (see :func:`_split_band`): ``Lr[i, m] = L[i, i-bw+m]`` and ``Lb[i, k] = L[i+k+1, i]``,
    zero outside the matrix; ``outp`` has ``bw`` zeros of padding at both ends (the updates that
    fall there add zero). Both substitutions are in column (axpy) form: once ``x[j]`` is known it
    is subtracted from the ``bw`` rows it enters, so a row waits on one multiply-add of the row
    before it, not on a ``bw``-term sum (the dot-product form took 10.4 us for the thesis
    track, this one ~4 us; docs/model.md, "Cost of a step").
    """
    bw = Lr.shape[1]
    n = b.shape[0]
    for i in range(n):
        outp[i + bw] = b[i]
    for j in range(n):
        y = outp[j + bw] * inv_d[j]
        outp[j + bw] = y
        for k in range(bw):
            outp[j + bw + 1 + k] -= Lb[j, k] * y
    for i in range(n - 1, -1, -1):
        x = outp[i + bw] * inv_d[i]
        outp[i + bw] = x
        for m in range(bw):
            outp[i + m] -= Lr[i, m] * x


def _split_band(L: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lower band factor ``L[k, j] = L_{j+k, j}`` -> row-wise forward/backward arrays, 1/diag."""
    bw = L.shape[0] - 1
    n = L.shape[1]
    Lr = np.zeros((n, bw))
    Lb = np.zeros((n, bw))
    for k in range(1, bw + 1):
        Lr[k:, bw - k] = L[k, : n - k]
        Lb[: n - k, k - 1] = L[k, : n - k]
    return Lr, Lb, 1.0 / L[0]


@njit(cache=True, fastmath=True)
def _sym_band_matvec(A, x, out):
    """out = A x for symmetric A in lower band storage."""
    bw = A.shape[0] - 1
    n = x.shape[0]
    for i in range(n):
        out[i] = A[0, i] * x[i]
    for k in range(1, bw + 1):
        for j in range(n - k):
            a = A[k, j]
            if a != 0.0:
                out[j + k] += a * x[j]
                out[j] += a * x[j + k]


def _split_offdiag(A) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``A``'s diagonal and its upper off-diagonal pairs ``(i, j, A[i, j])``, ``i < j``, in order
    of ``j - i`` then ``i`` (the kernel applies ``A[i, j] = A[j, i]`` to both rows).

    The order matters: consecutive updates then touch different rows, so they do not wait on each
    other through memory (in row order they did: 2.0 vs ~5 us per step, docs/model.md, "Cost of a
    step"). ``A`` must be symmetric (the track's and the vehicle's ``K`` and ``C`` are).
    """
    A = A.tocoo()
    if A.nnz and abs(A - A.T).max() > 1e-12 * abs(A).max():
        raise ModelError("the explicit kernel needs symmetric K and C")
    keep = (A.col > A.row) & (A.data != 0.0)
    i, j, x = A.row[keep].astype(np.int64), A.col[keep].astype(np.int64), A.data[keep].astype(float)
    o = np.lexsort((i, j - i))
    return A.diagonal().astype(float), i[o], j[o], x[o]


@njit(cache=True, fastmath=True, inline="always")
def _pair_matvec(d, pi, pj, px, x, out):
    """``out = A x`` for symmetric ``A`` given as its diagonal ``d`` and upper pairs (_split_offdiag)."""
    for i in range(x.shape[0]):
        out[i] = d[i] * x[i]
    for q in range(px.shape[0]):
        out[pi[q]] += px[q] * x[pj[q]]
    for q in range(px.shape[0]):
        out[pj[q]] += px[q] * x[pi[q]]


@njit(cache=True, fastmath=True, inline="always")
def _interp_slope_walk(xs, zs, lo, hi, x, cur, j):
    """Linear interpolation (zero outside) and its slope on one rail's table ``xs[lo:hi]``,
    ``zs[lo:hi]``, at ``x``. ``cur[j]`` holds the table index of wheel ``j`` at the previous
    call and the search walks from there (a wheel moves less than one table interval per step,
    so this replaces a binary search's unpredictable branches by one or two compares; measured
    about 1 us per step less, docs/model.md). It finds the interval ``xs[a] <= x < xs[a + 1]``,
    the one a binary search finds.
    """
    if x <= xs[lo] or x >= xs[hi - 1]:
        return 0.0, 0.0
    a = cur[j]
    if a < lo:
        a = lo
    if a > hi - 2:
        a = hi - 2
    while xs[a + 1] <= x:
        a += 1
    while xs[a] > x:
        a -= 1
    cur[j] = a
    b = a + 1
    s = (zs[b] - zs[a]) / (xs[b] - xs[a])
    return zs[a] + s * (x - xs[a]), s


@njit(cache=True, fastmath=True)
def _wheel_rows(x, rail, rail_w, rail_t, nst, spacing, dofs, w, dw):
    """Rail DOFs, Hermite weights and their x-derivatives under a wheel at x."""
    e = int(x / spacing)
    if e > nst:
        e = nst
    if e < 0:
        e = 0
    xi = (x - e * spacing) / spacing
    le = spacing
    x2 = xi * xi
    x3 = x2 * xi
    w[0] = 1 - 3 * x2 + 2 * x3
    w[1] = le * (xi - 2 * x2 + x3)
    w[2] = 3 * x2 - 2 * x3
    w[3] = le * (-x2 + x3)
    dw[0] = (-6 * xi + 6 * x2) / le
    dw[1] = 1 - 4 * xi + 3 * x2
    dw[2] = (6 * xi - 6 * x2) / le
    dw[3] = -2 * xi + 3 * x2
    left = e - 1
    right = e
    if left >= 0:
        dofs[0] = rail_w[rail, left]
        dofs[1] = rail_t[rail, left]
    else:
        dofs[0] = -1
        dofs[1] = -1
    if right < nst:
        dofs[2] = rail_w[rail, right]
        dofs[3] = rail_t[rail, right]
    else:
        dofs[2] = -1
        dofs[3] = -1


# Step bookkeeping shared by the Newmark kernel below and the Zhai kernel of :mod:`.explicit`.
# ``inline="always"`` inlines them in numba's IR, so the results are bit for bit those of the
# former inline loops (the kernels measured ~5-7 % slower all the same: benchmarks/bench_model.py).
# NOTE numba's cache does not see edits to a helper called from another file: after changing one,
# delete src/trackaccel/model/__pycache__/explicit.*.nbi/.nbc (or touch explicit.py).

@njit(cache=True, fastmath=True, inline="always")
def _contact_rows(xt, wheel_off, wheel_rail, wheel_dofs, rail_w, rail_t, nst, spacing, dxs, dzs,
                  doff, drow, wrow, dwrow, dofs, wts, dws, r, rs, cur):
    """Rows of ``B`` under the four wheels, at ``xt + wheel_off`` [m]: DOFs, weights, slope weights
    [1/m], defect height ``r`` [m] and slope ``rs`` [-] (the wheel DOF is column 4, weight -1).

    The caller passes ``xt = x0 + V t`` [m]: computed in here, the compiled rounding of the sum
    differs by an ulp and the (non-dissipative) Newmark run drifts by ~1e-10. ``cur`` (4,) holds
    each wheel's position in the defect table between calls (:func:`_interp_slope_walk`).
    """
    for j in range(4):
        x = xt + wheel_off[j]
        rail = wheel_rail[j]
        _wheel_rows(x, rail, rail_w, rail_t, nst, spacing, drow, wrow, dwrow)
        for k in range(4):
            dofs[j, k] = drow[k]
            wts[j, k] = wrow[k]
            dws[j, k] = dwrow[k]
        dofs[j, 4] = wheel_dofs[j]
        wts[j, 4] = -1.0
        dws[j, 4] = 0.0
        hz, sl = _interp_slope_walk(dxs, dzs, doff[rail], doff[rail + 1], x, cur, j)
        r[j] = hz
        rs[j] = sl


@njit(cache=True, fastmath=True, inline="always")
def _contact_work(W, F, pF, dofs, wts, pdofs, pwts, r, pr, ua, ub):
    """Add the step's discrete work of the moving contact to ``W`` [J] and return it.

    ``F_mean * (B_new - B_old) u_mean + F_mean * (r_new - r_old)`` with ``u_mean = (ua + ub) / 2``
    (the states at both ends of the step); the new rows, heights and forces then become the old
    ones.
    """
    for j in range(4):
        h1 = 0.0
        h0 = 0.0
        for k in range(4):
            d = dofs[j, k]
            if d >= 0:
                h1 += wts[j, k] * 0.5 * (ua[d] + ub[d])
            d = pdofs[j, k]
            if d >= 0:
                h0 += pwts[j, k] * 0.5 * (ua[d] + ub[d])
        W += 0.5 * (F[j] + pF[j]) * (h1 - h0 + r[j] - pr[j])
        for k in range(5):
            pdofs[j, k] = dofs[j, k]
            pwts[j, k] = wts[j, k]
        pr[j] = r[j]
        pF[j] = F[j]
    return W


@njit(cache=True, fastmath=True, inline="always")
def _record_contact(step, F, rs, dofs, dws, u, Fc, Sl):
    """Store the contact forces [N] and the slopes under the wheels [-] of ``step``."""
    for j in range(4):
        Fc[step, j] = F[j]
        s = rs[j]
        for k in range(4):
            d = dofs[j, k]
            if d >= 0:
                s += dws[j, k] * u[d]
        Sl[step, j] = s


@njit(cache=True, fastmath=True, inline="always")
def _seat_start(seats, u, v, vseat, seat_min):
    """Initial seat velocities [m/s] and running minima of the seat displacements [m]."""
    for q in range(seats.shape[0]):
        vseat[q] = v[seats[q]]
        if u[seats[q]] < seat_min[q]:
            seat_min[q] = u[seats[q]]


@njit(cache=True, fastmath=True, inline="always")
def _seat_step(dt, seats, cb_seat, u, v, vseat, Eb, seat_min):
    """Trapezoidal ballast damper energy ``Eb`` [J] and seat minima [m] over one step."""
    for q in range(seats.shape[0]):
        vq = v[seats[q]]
        Eb[q] += 0.5 * dt * cb_seat[q] * (vseat[q] * vseat[q] + vq * vq)
        vseat[q] = vq
        uq = u[seats[q]]
        if uq < seat_min[q]:
            seat_min[q] = uq


@njit(cache=True, fastmath=True, inline="always")
def _dissipation_power(Cd, ci, cj, cx, v, cv):
    """Damping power ``v . C v`` [W] (``cv`` receives ``C v``; ``C`` as in :func:`_split_offdiag`)."""
    _pair_matvec(Cd, ci, cj, cx, v, cv)
    p = 0.0
    for i in range(v.shape[0]):
        p += v[i] * cv[i]
    return p


@njit(cache=True, fastmath=True, inline="always")
def _store_state(step, store_every, kst, u, v, U, Vs, Dc, Wc, D, W):
    """Every ``store_every`` steps, store the state, dissipation and work; return the row count."""
    if step % store_every == 0:
        kst += 1
        for i in range(u.shape[0]):
            U[kst, i] = u[i]
            Vs[kst, i] = v[i]
        Dc[kst] = D
        Wc[kst] = W
    return kst


@njit(cache=True, fastmath=True)
def _newmark_kernel(nsteps, dt, u, v, a, mdiag, Lf, Lb, inv_d, Cd, ci, cj, cx, F0, Kinv_cols, Kcc, cmap,
                    rail_w, rail_t, nst, spacing, wheel_dofs, wheel_rail, wheel_off, x0, V,
                    dxs, dzs, doff, Ch, U, Vs, Fc, Al, Sl, tol, store_every, seats, cb_seat,
                    Eb, seat_min, Dc, Wc, with_dissipation):
    n = u.shape[0]
    b = np.empty(n)
    tmp = np.empty(n)
    tmp2 = np.empty(n)
    bwp = Lf.shape[1]
    outp = np.zeros(n + 2 * bwp)
    u0 = outp[bwp:bwp + n]
    dofs = np.empty((4, 5), np.int64)
    wts = np.empty((4, 5))
    dws = np.empty((4, 5))
    wrow = np.empty(4)
    dwrow = np.empty(4)
    drow = np.empty(4, np.int64)
    S = np.empty((4, 4))
    alpha0 = np.empty(4)
    alpha = np.empty(4)
    F = np.empty(4)
    dF = np.empty(4)
    r = np.empty(4)
    rs = np.empty(4)
    J = np.empty((4, 4))
    g = np.empty(4)
    c1 = 4.0 / (dt * dt)
    c2 = 4.0 / dt
    c3 = 2.0 / dt
    iters_total = 0
    C15 = Ch ** 1.5
    vseat = np.empty(seats.shape[0])
    _seat_start(seats, u, v, vseat, seat_min)
    cv = np.empty(n)
    p_diss = 0.0
    if with_dissipation:
        p_diss = _dissipation_power(Cd, ci, cj, cx, v, cv)
    D = 0.0
    W = 0.0
    kst = 0
    pdofs = np.empty((4, 5), np.int64)
    pwts = np.empty((4, 5))
    pr = np.empty(4)
    pF = np.empty(4)
    # rows at t = 0 (dws and rs are scratch here: every step rewrites them)
    cur = np.zeros(4, np.int64)
    cf = np.zeros(20)  # coefficients and K_eff^-1 rows of the state update (<= 4 x 5)
    cr = np.zeros(20, np.int64)
    _contact_rows(x0, wheel_off, wheel_rail, wheel_dofs, rail_w, rail_t, nst, spacing, dxs, dzs,
                  doff, drow, wrow, dwrow, pdofs, pwts, dws, pr, rs, cur)
    for j in range(4):
        pF[j] = Fc[0, j]
        alpha[j] = Al[0, j]
    for step in range(1, nsteps + 1):
        t = step * dt
        # --- linear predictor
        for i in range(n):
            tmp[i] = c3 * u[i] + v[i]
        _pair_matvec(Cd, ci, cj, cx, tmp, tmp2)
        for i in range(n):
            b[i] = F0[i] + mdiag[i] * (c1 * u[i] + c2 * v[i] + a[i]) + tmp2[i]
        _band_solve(Lf, Lb, inv_d, b, outp)
        # --- contact geometry at t
        _contact_rows(x0 + V * t, wheel_off, wheel_rail, wheel_dofs, rail_w, rail_t, nst, spacing,
                      dxs, dzs, doff, drow, wrow, dwrow, dofs, wts, dws, r, rs, cur)
        # S = B K_eff^-1 B^T from the contact block of K_eff^-1 ; alpha0 = B u0 + r
        for j in range(4):
            s0 = r[j]
            for k in range(5):
                d = dofs[j, k]
                if d >= 0:
                    s0 += wts[j, k] * u0[d]
            alpha0[j] = s0
        for m in range(4):
            for j in range(m, 4):
                s = 0.0
                for k in range(5):
                    dm = dofs[m, k]
                    if dm >= 0:
                        cm = cmap[dm]
                        wm = wts[m, k]
                        for q in range(5):
                            dj = dofs[j, q]
                            if dj >= 0:
                                s += wm * wts[j, q] * Kcc[cm, cmap[dj]]
                S[m, j] = s
                S[j, m] = s
        # --- Newton on alpha: alpha - alpha0 + S F(alpha) = 0
        converged = False
        for _it in range(60):
            for j in range(4):
                if alpha[j] > 0:
                    sq = math.sqrt(alpha[j])
                    F[j] = alpha[j] * sq / C15
                    dF[j] = 1.5 * sq / C15
                else:
                    F[j] = 0.0
                    dF[j] = 0.0
            gmax = 0.0
            for m in range(4):
                s = alpha[m] - alpha0[m]
                for j in range(4):
                    s += S[m, j] * F[j]
                    J[m, j] = S[m, j] * dF[j]
                J[m, m] += 1.0
                g[m] = -s
                if abs(s) > gmax:
                    gmax = abs(s)
            iters_total += 1
            if gmax < tol:
                converged = True
                break
            # solve J d = g (4x4 Gaussian elimination, partial pivoting)
            for p in range(4):
                piv = p
                big = abs(J[p, p])
                for q in range(p + 1, 4):
                    if abs(J[q, p]) > big:
                        big = abs(J[q, p])
                        piv = q
                if piv != p:
                    for q in range(4):
                        tmpv = J[p, q]
                        J[p, q] = J[piv, q]
                        J[piv, q] = tmpv
                    tmpv = g[p]
                    g[p] = g[piv]
                    g[piv] = tmpv
                for q in range(p + 1, 4):
                    f = J[q, p] / J[p, p]
                    for c in range(p, 4):
                        J[q, c] -= f * J[p, c]
                    g[q] -= f * g[p]
            for p in range(3, -1, -1):
                s = g[p]
                for q in range(p + 1, 4):
                    s -= J[p, q] * g[q]
                g[p] = s / J[p, p]
            for j in range(4):
                anew = alpha[j] + g[j]
                # guard the kink at alpha = 0: step to just below/above it first
                if alpha[j] > 0 and anew < 0:
                    anew = 0.0 if alpha[j] > 1e-12 else anew
                alpha[j] = anew
        if not converged:
            return -step, iters_total
        # --- update state: u = u0 - K_eff^-1 B^T F, four rows of K_eff^-1 per pass over u0
        # (one pass per row re-read and re-wrote u0 20 times a step)
        nr = 0
        for j in range(4):
            if F[j] != 0.0:
                for k in range(5):
                    d = dofs[j, k]
                    if d >= 0:
                        cf[nr] = F[j] * wts[j, k]
                        cr[nr] = cmap[d]
                        nr += 1
        for q in range(nr, (nr + 3) // 4 * 4):
            cf[q] = 0.0
            cr[q] = cr[0]
        for q in range(0, nr, 4):
            f0, f1, f2, f3 = cf[q], cf[q + 1], cf[q + 2], cf[q + 3]
            r0, r1, r2, r3 = cr[q], cr[q + 1], cr[q + 2], cr[q + 3]
            for i in range(n):
                u0[i] -= (f0 * Kinv_cols[r0, i] + f1 * Kinv_cols[r1, i]) + (f2 * Kinv_cols[r2, i] + f3 * Kinv_cols[r3, i])
        # discrete work of the moving contact: F_mean * (B_new - B_old) u_mean + F_mean * dr
        W = _contact_work(W, F, pF, dofs, wts, pdofs, pwts, r, pr, u, u0)
        for i in range(n):
            un = u0[i]
            vn = c3 * (un - u[i]) - v[i]
            an = c1 * (un - u[i]) - c2 * v[i] - a[i]
            u[i] = un
            v[i] = vn
            a[i] = an
        for j in range(4):
            Al[step, j] = alpha[j]
        _record_contact(step, F, rs, dofs, dws, u, Fc, Sl)
        _seat_step(dt, seats, cb_seat, u, v, vseat, Eb, seat_min)
        if with_dissipation:
            pd = _dissipation_power(Cd, ci, cj, cx, v, cv)
            D += 0.5 * dt * (p_diss + pd)
            p_diss = pd
        kst = _store_state(step, store_every, kst, u, v, U, Vs, Dc, Wc, D, W)
    return nsteps, iters_total


# ---------------------------------------------------------------------------------------------
# Drivers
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
