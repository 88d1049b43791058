"""The track/vehicle model as arrays for the integrators: the :class:`Problem` (mass, damping and
stiffness of the block-diagonal track | vehicle system, the constant load, the contact geometry),
its cached assemblies, and the static start (the body's static position, the track at rest, the
static equilibrium under the wheels by banded Cholesky and the vehicle's Schur complement).

Split out of :mod:`trackaccel.model.solver` (which runs the Newmark and reference integrators);
:mod:`trackaccel.model.kernels` holds the compiled step helpers both fixed-step schemes share.
"""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp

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


def _rows_cols(A: sp.spmatrix) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """(rows, columns, values, unique) of the stored entries; ``unique``: no (row, column) twice.
    A CSR matrix is read in place (its row of each entry from ``indptr``): the COO conversion
    cost ~0.4 ms a call, three to five calls per model run."""
    if isinstance(A, (sp.csr_matrix, sp.csr_array)):
        rows = np.repeat(np.arange(A.shape[0]), np.diff(A.indptr))
        return rows, A.indices, A.data, bool(A.has_canonical_format)
    A = sp.coo_matrix(A)
    return A.row, A.col, A.data, False


def _band_width(A: sp.spmatrix) -> int:
    rows, cols, _, _ = _rows_cols(A)
    return int(np.max(np.abs(rows - cols))) if rows.size else 0


def _to_lower_band(A: sp.spmatrix, bw: int) -> np.ndarray:
    """Symmetric sparse matrix -> lower band storage ``ab[k, j] = A[j+k, j]``."""
    rows, cols, data, unique = _rows_cols(A)
    ab = np.zeros((bw + 1, A.shape[0]))
    keep = rows >= cols
    if unique:  # each entry once (canonical CSR): placed, as adding it to zero would
        ab[rows[keep] - cols[keep], cols[keep]] = data[keep]
    else:
        np.add.at(ab, (rows[keep] - cols[keep], cols[keep]), data[keep])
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


def _built(a: np.ndarray | None, name: str) -> np.ndarray:
    """A field :func:`build_problem` fills (``None`` only on a Problem made by hand)."""
    if a is None:
        raise ModelError(f"Problem.{name} is not set: build the problem with build_problem()")
    return a


def _load_with_body(prob: Problem, q: np.ndarray) -> np.ndarray:
    F0 = _built(prob.F_grav, "F_grav").copy()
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
    u, _ = _static_newton(_built(prob.K_track_band, "K_track_band"), veh.K, F0, B, r, prob.Ch, vehicle.total_mass * G / 4)
    nb = track.ndof + veh.ndof - 2
    return u[nb:nb + 2].copy()


def track_rest_state(prob: Problem) -> np.ndarray:
    """Displacement [m, rad] of the track alone under its own weight (no vehicle): banded Cholesky
    of the track's ``K`` (in place of a sparse LU, which also imported ``scipy.sparse.linalg``)."""
    L = la.cholesky_banded(_built(prob.K_track_band, "K_track_band"), lower=True)
    return la.cho_solve_banded((L, True), _built(prob.F_grav, "F_grav")[: prob.track.ndof], check_finite=False)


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
    return _static_newton(_built(prob.K_track_band, "K_track_band"), prob.vehicle.K, prob.F0, B, _defect_at(prob, x), prob.Ch,
                          float(-np.sum(prob.F0)) / 4.0)


# ---------------------------------------------------------------------------------------------
# Compiled kernels
# ---------------------------------------------------------------------------------------------
