"""Assembly of the constant linear parts: track M, C, K; vehicle M, C, K; linearised coupling.

DOF numbering (all displacements positive up, ``theta = dw/dx`` along rails, ``dw/dy`` across):

Track, 8 DOFs per sleeper station ``i = 0 .. n_sleepers-1`` at ``x_i = (i+1) * spacing`` from the
left (clamped) rail end, offset ``8 i``::

    +0 rail A vertical   +1 rail A rotation   +2 rail B vertical   +3 rail B rotation
    +4 sleeper node under rail A (vertical)   +5 sleeper centre vertical
    +6 sleeper centre rotation                +7 sleeper node under rail B (vertical)

The rail ends at ``x = 0`` and ``x = (n_sleepers+1) * spacing`` are clamped (w = theta = 0), as in
the listing's 23x23 rail matrices. Pads join rail and sleeper seat nodes; ballast springs and
dampers join each seat node to the ground.

With ``TrackParams.rail_elements_per_bay = r > 1`` every bay also carries ``r - 1`` intermediate
rail nodes (4 DOFs each: rail A w, theta, rail B w, theta, in order of x), numbered just before the
station that closes the bay, so the matrices stay banded: station ``i`` is at offset
``i (8 + 4 (r-1)) + 4 (r-1)`` and the last bay's intermediate nodes come after the last station.
For ``r = 1`` this is the layout above, bit for bit.

Vehicle (local numbering)::

    0 wheel 1 (leading axle, rail A)   1 axle 1 centre vertical   2 axle 1 rotation
    3 wheel 2 (leading axle, rail B)   4 wheel 3 (trailing axle, rail A)
    5 axle 2 centre vertical           6 axle 2 rotation          7 wheel 4 (trailing, rail B)
    rigid:        8 bogie bounce, 9 bogie pitch, 10 bogie roll
    three_piece:  8 sideframe A bounce, 9 sideframe A pitch, 10 sideframe B bounce, 11 sideframe B pitch
    then, unless frozen: body bounce, body roll

Pitch is positive when the leading end (ahead, +x) rises; roll positive when rail B side rises.

References
----------
Williams (1994), sections 3.2-3.3, Figures 3.4-3.12, listing TRCKV033 (Appendix 1.2).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from trackaccel.errors import ModelError, ParameterError
from trackaccel.model.contact import hertz_constant, linear_stiffness
from trackaccel.model.elements import (
    hermite,
    rail_element_stiffness,
    rail_nodal_mass,
    sleeper_masses,
    sleeper_stiffness,
)
from trackaccel.model.params import ModelParams, TrackParams, VehicleParams

N_TRACK_PER_STATION = 8


@dataclass(frozen=True)
class TrackSystem:
    """Assembled track: sparse (CSR) ``M``, ``C``, ``K`` and the DOF map.

    Attributes
    ----------
    M, C, K : scipy.sparse.csr_matrix (ndof, ndof) [kg | N s/m | N/m, with rotational analogues]
    ndof : int
    x_nodes : ndarray (n,) [m]
        Positions of the sleeper stations from the left rail end.
    rail_w, rail_theta : ndarray (2, n) of int
        DOF index of rail vertical / rotation, per rail (0 = A, 1 = B) per station.
    sleeper : ndarray (n, 4) of int
        Sleeper DOFs ``[w_A, w_c, theta_c, w_B]``.
    seat : ndarray (n, 2) of int
        Sleeper rail-seat (outer) node DOF per rail (= ``sleeper[:, [0, 3]]``).
    kb, cb : ndarray (n, 2) [N/m, N s/m]
        Ballast spring and damper per sleeper end.
    kp, cp : ndarray (n, 2) [N/m, N s/m]
        Pad spring and damper per sleeper end (uniform unless ``TrackParams.kp_ends``).
    is_rotation : ndarray (ndof,) of bool
    labels : list of str
    spacing, length : float [m]
    rail_node_w, rail_node_theta : ndarray (2, n_rail_nodes) of int
        DOFs of EVERY free rail node in order of x (node ``j`` at ``(j+1) * element_length``);
        equal to ``rail_w`` / ``rail_theta`` for one element per bay. The wheel/rail contact
        interpolates on these.
    element_length : float [m]
        Rail element length ``spacing / rail_elements_per_bay``.
    rail_elements_per_bay : int
    """

    M: sp.csr_matrix
    C: sp.csr_matrix
    K: sp.csr_matrix
    ndof: int
    x_nodes: np.ndarray
    rail_w: np.ndarray
    rail_theta: np.ndarray
    sleeper: np.ndarray
    seat: np.ndarray
    kb: np.ndarray
    cb: np.ndarray
    kp: np.ndarray
    cp: np.ndarray
    is_rotation: np.ndarray
    labels: list[str]
    spacing: float
    length: float
    rail_node_w: np.ndarray
    rail_node_theta: np.ndarray
    element_length: float
    rail_elements_per_bay: int = 1

    def locate(self, x: float) -> tuple[int, float]:
        """Rail element ``e`` (0 = the one at the left clamped end; with one element per bay,
        the bay) and ``xi`` in [0, 1] along it."""
        return locate(x, self.element_length, self.length)


def locate(x: float, spacing: float, length: float) -> tuple[int, float]:
    """Element of position ``x`` [m] on a rail of elements ``spacing`` long and the local
    coordinate ``xi = (x - e*spacing)/spacing``."""
    if not (0.0 <= x <= length):
        raise ModelError(f"wheel position {x:.4f} m is outside the track model (0 .. {length:.4f} m)")
    e = min(int(x // spacing), int(round(length / spacing)) - 1)
    return e, (x - e * spacing) / spacing


def assemble_track(track: TrackParams) -> TrackSystem:
    """Assemble the two-rail, flexible-sleeper track (section 3.2) once.

    Parameters
    ----------
    track : TrackParams

    Returns
    -------
    TrackSystem

    References
    ----------
    Williams (1994), sections 3.2.1-3.2.6, Tables 3.1-3.3.
    """
    n = track.n_sleepers
    r = int(track.rail_elements_per_bay)
    ni = r - 1  # intermediate rail nodes per bay
    blk = N_TRACK_PER_STATION + 4 * ni
    ndof = N_TRACK_PER_STATION * n + 4 * ni * (n + 1)
    base = blk * np.arange(n) + 4 * ni
    rail_w = np.vstack([base + 0, base + 2])
    rail_t = np.vstack([base + 1, base + 3])
    sleeper = np.column_stack([base + 4, base + 5, base + 6, base + 7])
    seat = sleeper[:, [0, 3]]
    if ni:
        # intermediate node k (1..r-1) of bay i (i = 0..n, bay i ends at station i) at 4 DOFs
        # from bay_start(i) + 4 (k-1); in x order the free rail nodes are bay 0's, station 0,
        # bay 1's, station 1, ..., station n-1, bay n's
        bay_start = blk * np.arange(n + 1)
        inter = bay_start[:, None] + 4 * np.arange(ni)[None, :]  # (n+1, ni)
        node_base = np.empty((n + 1, r), dtype=int)
        node_base[:, :ni] = inter
        node_base[:n, ni] = base
        node_base = node_base.ravel()[: (n + 1) * r - 1]
        rail_node_w = np.vstack([node_base + 0, node_base + 2])
        rail_node_t = np.vstack([node_base + 1, node_base + 3])
    else:
        rail_node_w, rail_node_t = rail_w, rail_t
    h = track.spacing / r

    m_node, j_node = rail_nodal_mass(track.mr, h)
    mdiag = np.zeros(ndof)
    mdiag[rail_node_w.ravel()] = m_node
    mdiag[rail_node_t.ravel()] = j_node
    smass = sleeper_masses(track.ms, track.sleeper_mass_fractions, track.J_centre)
    for k in range(4):
        mdiag[sleeper[:, k]] = smass[k]

    ke = rail_element_stiffness(track.EIr, h)
    kb = track.kb_array()
    cb = track.cb_array()
    kp = track.kp_array()
    cp = track.cp_array()
    krows: list[np.ndarray] = []
    kcols: list[np.ndarray] = []
    kvals: list[np.ndarray] = []
    crows: list[np.ndarray] = []
    ccols: list[np.ndarray] = []
    cvals: list[np.ndarray] = []

    def add_blocks(block: np.ndarray, dofs: np.ndarray, rows: list, cols: list, vals: list) -> None:
        """Scatter ``block`` (m, m) or per-element blocks (ne, m, m) at ``dofs`` (ne, m); -1 = clamped."""
        d = np.atleast_2d(dofs)
        blk = np.broadcast_to(block, (d.shape[0],) + block.shape[-2:])
        r = np.repeat(d[:, :, None], d.shape[1], axis=2)
        c = np.repeat(d[:, None, :], d.shape[1], axis=1)
        keep = (r >= 0) & (c >= 0)
        rows.append(r[keep])
        cols.append(c[keep])
        vals.append(blk[keep])

    for rail in range(2):
        w = np.concatenate([[-1], rail_node_w[rail], [-1]])
        th = np.concatenate([[-1], rail_node_t[rail], [-1]])
        dofs = np.column_stack([w[:-1], th[:-1], w[1:], th[1:]])  # (n+1) r elements incl. the end ones
        add_blocks(ke, dofs, krows, kcols, kvals)
    add_blocks(sleeper_stiffness(track.EIs, track.sl), sleeper, krows, kcols, kvals)
    pair = np.array([[1.0, -1.0], [-1.0, 1.0]])
    for rail in range(2):
        d = np.column_stack([rail_w[rail], seat[:, rail]])
        add_blocks(kp[:, rail, None, None] * pair, d, krows, kcols, kvals)
        add_blocks(cp[:, rail, None, None] * pair, d, crows, ccols, cvals)
        krows.append(seat[:, rail])
        kcols.append(seat[:, rail])
        kvals.append(kb[:, rail])
        crows.append(seat[:, rail])
        ccols.append(seat[:, rail])
        cvals.append(cb[:, rail])

    K = sp.csr_matrix((np.concatenate(kvals), (np.concatenate(krows), np.concatenate(kcols))), shape=(ndof, ndof))
    C = sp.csr_matrix((np.concatenate(cvals), (np.concatenate(crows), np.concatenate(ccols))), shape=(ndof, ndof))
    M = sp.diags(mdiag).tocsr()
    is_rot = np.zeros(ndof, bool)
    is_rot[rail_node_t.ravel()] = True
    is_rot[sleeper[:, 2]] = True
    labels = [""] * ndof
    if ni:
        for j in range(rail_node_w.shape[1]):
            if (j + 1) % r:
                x = (j + 1) * h
                for rail, rn in enumerate("AB"):
                    labels[rail_node_w[rail, j]] = f"rail{rn}_w(x={x:.4f})"
                    labels[rail_node_t[rail, j]] = f"rail{rn}_theta(x={x:.4f})"
    for i in range(n):
        for rail, rn in enumerate("AB"):
            labels[rail_w[rail, i]] = f"rail{rn}_w[{i}]"
            labels[rail_t[rail, i]] = f"rail{rn}_theta[{i}]"
        labels[sleeper[i, 0]] = f"sleeper_wA[{i}]"
        labels[sleeper[i, 1]] = f"sleeper_wc[{i}]"
        labels[sleeper[i, 2]] = f"sleeper_theta[{i}]"
        labels[sleeper[i, 3]] = f"sleeper_wB[{i}]"
    return TrackSystem(
        M=M, C=C, K=K, ndof=ndof, x_nodes=(np.arange(n) + 1.0) * track.spacing,
        rail_w=rail_w, rail_theta=rail_t, sleeper=sleeper, seat=seat, kb=kb, cb=cb,
        kp=kp, cp=cp, is_rotation=is_rot, labels=labels,
        spacing=float(track.spacing), length=float(track.length),
        rail_node_w=rail_node_w, rail_node_theta=rail_node_t, element_length=float(h),
        rail_elements_per_bay=r,
    )


@dataclass(frozen=True)
class VehicleSystem:
    """Assembled half vehicle.

    Attributes
    ----------
    M, C, K : ndarray (n, n)
        Over the FREE DOFs (body excluded when frozen).
    labels : list of str
    wheel_dofs : ndarray (4,) of int
        Wheels 1-4 (1, 2 leading axle on rails A, B; 3, 4 trailing axle on A, B).
    wheel_rail : ndarray (4,) of int
        Rail (0 = A, 1 = B) under each wheel.
    wheel_offset : ndarray (4,) [m]
        Longitudinal offset of each wheel ahead of the trailing axle (``axs`` or 0).
    is_rotation : ndarray (n,) of bool
    frozen_body : bool
    K_body, C_body : ndarray (n, 2)
        Coupling of the free DOFs to the prescribed body ``[bounce, roll]`` (frozen only; zero
        otherwise): the force on the free DOFs is ``-(K_body @ q_body + C_body @ qdot_body)``.
    mass_body : ndarray (2,)
        Body mass and roll inertia ``[mv, I_body_roll]``.
    K_bb : ndarray (2, 2)
        Stiffness of the body DOFs on the secondary springs (frozen only).
    """

    M: np.ndarray
    C: np.ndarray
    K: np.ndarray
    labels: list[str]
    wheel_dofs: np.ndarray
    wheel_rail: np.ndarray
    wheel_offset: np.ndarray
    is_rotation: np.ndarray
    frozen_body: bool
    K_body: np.ndarray
    C_body: np.ndarray
    mass_body: np.ndarray = field(default_factory=lambda: np.zeros(2))
    K_bb: np.ndarray = field(default_factory=lambda: np.zeros((2, 2)))

    @property
    def ndof(self) -> int:
        return self.M.shape[0]


def assemble_vehicle(vehicle: VehicleParams, frozen_body: bool = True) -> VehicleSystem:
    """Assemble the half vehicle (section 3.3): two flexible wheelsets, rigid bogie or sideframes,
    secondary suspension to the half body (bounce, roll), the body frozen or free.

    Parameters
    ----------
    vehicle : VehicleParams
    frozen_body : bool
        True for time runs (section 3.3.3): body DOFs removed, their coupling kept in ``K_body``.

    Returns
    -------
    VehicleSystem

    References
    ----------
    Williams (1994), sections 3.3.1-3.3.3, 5.5; TRCKV033 (Appendix 1.2).
    """
    v = vehicle
    three = v.kind == "three_piece"
    nb = 12 if three else 11
    n_all = nb + 2
    a = v.axle_half_length
    labels = ["wheel1", "axle1_w", "axle1_theta", "wheel2", "wheel3", "axle2_w", "axle2_theta", "wheel4"]
    labels += (["sideframeA_w", "sideframeA_pitch", "sideframeB_w", "sideframeB_pitch"] if three
               else ["bogie_w", "bogie_pitch", "bogie_roll"])
    labels += ["body_w", "body_roll"]
    bw, br = nb, nb + 1
    m = np.zeros(n_all)
    m[[0, 3, 4, 7]] = v.mu
    m[[1, 5]] = v.ma
    m[[2, 6]] = v.J_axle
    if three:
        m[[8, 10]] = v.mb
        m[[9, 11]] = v.I_pitch
    else:
        m[8], m[9], m[10] = v.mb, v.I_pitch, v.I_roll
    m[bw], m[br] = v.mv, v.I_body_roll
    K = np.zeros((n_all, n_all))
    C = np.zeros((n_all, n_all))

    def spring(g: dict[int, float], k: float, c: float) -> None:
        idx = np.array(list(g))
        vec = np.array(list(g.values()))
        K[np.ix_(idx, idx)] += k * np.outer(vec, vec)
        C[np.ix_(idx, idx)] += c * np.outer(vec, vec)

    ka = sleeper_stiffness(v.EIa, a)
    for dofs in ([0, 1, 2, 3], [4, 5, 6, 7]):
        K[np.ix_(dofs, dofs)] += ka
    # primary springs at each wheel: (wheel dof, s ahead of bogie centre, rail side sign)
    wheels = [(0, +v.axs / 2, -1.0), (3, +v.axs / 2, +1.0), (4, -v.axs / 2, -1.0), (7, -v.axs / 2, +1.0)]
    for wd, s, side in wheels:
        if three:
            zf, pf = (8, 9) if side < 0 else (10, 11)
            spring({wd: 1.0, zf: -1.0, pf: -s}, v.ks, v.c_primary)
        else:
            spring({wd: 1.0, 8: -1.0, 9: -s, 10: -side * v.pss / 2}, v.ks, v.c_primary)
    for side in (-1.0, +1.0):
        y = side * v.sss / 2
        if three:
            zf = 8 if side < 0 else 10
            spring({zf: 1.0, bw: -1.0, br: -y}, v.kss, v.c_secondary)
        else:
            spring({8: 1.0, 10: y, bw: -1.0, br: -y}, v.kss, v.c_secondary)
    is_rot = np.zeros(n_all, bool)
    is_rot[[2, 6]] = True
    is_rot[[9, 11] if three else [9, 10]] = True
    is_rot[br] = True
    wheel_dofs = np.array([0, 3, 4, 7])
    wheel_rail = np.array([0, 1, 0, 1])
    wheel_offset = np.array([v.axs, v.axs, 0.0, 0.0])
    if frozen_body:
        free = np.arange(nb)
        body = np.array([bw, br])
        return VehicleSystem(
            M=np.diag(m[free]), C=C[np.ix_(free, free)].copy(), K=K[np.ix_(free, free)].copy(),
            labels=labels[:nb], wheel_dofs=wheel_dofs, wheel_rail=wheel_rail, wheel_offset=wheel_offset,
            is_rotation=is_rot[free], frozen_body=True, K_body=K[np.ix_(free, body)].copy(),
            C_body=C[np.ix_(free, body)].copy(), mass_body=m[body].copy(),
            K_bb=K[np.ix_(body, body)].copy(),
        )
    return VehicleSystem(
        M=np.diag(m), C=C, K=K, labels=labels, wheel_dofs=wheel_dofs, wheel_rail=wheel_rail,
        wheel_offset=wheel_offset, is_rotation=is_rot, frozen_body=False,
        K_body=np.zeros((n_all, 2)), C_body=np.zeros((n_all, 2)), mass_body=m[[bw, br]].copy(),
    )


def contact_rows(track: TrackSystem, rail: int, x: float) -> tuple[np.ndarray, np.ndarray]:
    """Track DOFs and weights giving the rail height under a wheel at ``x`` [m].

    ``w_rail(x) = weights @ u[dofs]`` by cubic Hermite interpolation of the two nodes' vertical
    displacement and rotation (section 3.4). Clamped end nodes contribute nothing. The same
    weights distribute a wheel force to the nodes as encastre beam reactions (section 3.6.3).

    Returns
    -------
    dofs : ndarray (4,) of int (-1 where the node is a clamped end)
    weights : ndarray (4,) [-, m, -, m]
    """
    e, xi = track.locate(x)
    n = track.rail_node_w.shape[1]
    N = hermite(xi, track.element_length)
    left, right = e - 1, e
    dofs = np.array([
        track.rail_node_w[rail, left] if left >= 0 else -1,
        track.rail_node_theta[rail, left] if left >= 0 else -1,
        track.rail_node_w[rail, right] if right < n else -1,
        track.rail_node_theta[rail, right] if right < n else -1,
    ])
    N = np.where(dofs >= 0, N, 0.0)
    return dofs, N


def contact_matrix(track: TrackSystem, vehicle: VehicleSystem, wheel_x: np.ndarray) -> sp.csr_matrix:
    """The (4, ndof_track + ndof_vehicle) matrix ``B`` with ``alpha = B u + r`` (compression).

    Row ``j``: ``+weights`` on the rail DOFs under wheel ``j``, ``-1`` on the wheel DOF (vehicle
    DOFs follow the track DOFs). The generalised contact force on the system is ``-B.T @ F``.
    """
    wheel_x = np.asarray(wheel_x, float)
    if wheel_x.shape != (4,):
        raise ParameterError(f"wheel_x: needs 4 positions (wheels 1-4), got shape {wheel_x.shape}")
    rows, cols, vals = [], [], []
    for j in range(4):
        dofs, N = contact_rows(track, int(vehicle.wheel_rail[j]), float(wheel_x[j]))
        for d, w in zip(dofs, N, strict=True):
            if d >= 0:
                rows.append(j)
                cols.append(int(d))
                vals.append(float(w))
        rows.append(j)
        cols.append(track.ndof + int(vehicle.wheel_dofs[j]))
        vals.append(-1.0)
    return sp.csr_matrix((vals, (rows, cols)), shape=(4, track.ndof + vehicle.ndof))


def contact_matrix_dense(track: TrackSystem, vehicle: VehicleSystem, wheel_x: np.ndarray) -> np.ndarray:
    """:func:`contact_matrix` as a dense (4, ndof) array (the static solutions and start state
    use it as such; building the sparse one costs ~1 ms of scipy overhead per call)."""
    wheel_x = np.asarray(wheel_x, float)
    if wheel_x.shape != (4,):
        raise ParameterError(f"wheel_x: needs 4 positions (wheels 1-4), got shape {wheel_x.shape}")
    B = np.zeros((4, track.ndof + vehicle.ndof))
    for j in range(4):
        dofs, N = contact_rows(track, int(vehicle.wheel_rail[j]), float(wheel_x[j]))
        ok = dofs >= 0
        B[j, dofs[ok]] = N[ok]
        B[j, track.ndof + int(vehicle.wheel_dofs[j])] = -1.0
    return B


def wheel_positions(params: ModelParams, x_trailing: float) -> np.ndarray:
    """Positions of wheels 1-4 [m] for a trailing-axle position ``x_trailing`` [m]."""
    a = params.vehicle.axs
    return np.array([x_trailing + a, x_trailing + a, x_trailing, x_trailing])


def block_system(track: TrackSystem, vehicle: VehicleSystem) -> tuple[sp.csr_matrix, sp.csr_matrix, sp.csr_matrix]:
    """Block-diagonal uncoupled ``(M, C, K)``: track DOFs first, then vehicle DOFs.

    (Built from the triplets in one conversion each: ``scipy.sparse.block_diag`` took ~7 ms per
    call in format conversions, a fifth of a fit run's set-up.)
    """
    nt = track.ndof
    n = nt + vehicle.ndof

    def stack(At: sp.spmatrix, Av: np.ndarray) -> sp.csr_matrix:
        A = sp.coo_matrix(At)
        r, c = np.nonzero(Av)
        return sp.csr_matrix((np.concatenate([A.data, Av[r, c]]),
                              (np.concatenate([A.row, r + nt]), np.concatenate([A.col, c + nt]))), shape=(n, n))

    return stack(track.M, vehicle.M), stack(track.C, vehicle.C), stack(track.K, vehicle.K)


def coupled_linear_system(
    params: ModelParams,
    wheel_x: np.ndarray | None = None,
    k_contact: float | np.ndarray | None = None,
    *,
    frozen_body: bool = False,
) -> tuple[sp.csr_matrix, sp.csr_matrix, sp.csr_matrix, list[str]]:
    """Track + vehicle coupled by linear contact springs ``k_contact`` at ``wheel_x``.

    Parameters
    ----------
    params : ModelParams
    wheel_x : ndarray (4,) [m], optional
        Wheel 1-4 positions; default: bogie centred on the model (section 5.3).
    k_contact : float or ndarray (4,) [N/m], optional
        Linearised Hertz stiffness per wheel; default: the tangent stiffness at the static wheel
        load, :func:`trackaccel.model.contact.linear_stiffness`.
    frozen_body : bool
        False (default, modal analysis): body bounce and roll are free DOFs.

    Returns
    -------
    M, C, K : scipy.sparse.csr_matrix
    labels : list of str
        Track labels then vehicle labels.

    References
    ----------
    Williams (1994), sections 5.2-5.3 (TREIG4): modal analysis with a linear Hertz spring.
    """
    track = assemble_track(params.track)
    veh = assemble_vehicle(params.vehicle, frozen_body=frozen_body)
    if wheel_x is None:
        xc = params.track.length / 2 - params.vehicle.axs / 2
        wheel_x = wheel_positions(params, xc)
    if k_contact is None:
        Cf = hertz_constant(params.contact)
        load = params.vehicle.total_mass * 9.81 / 4  # static wheel load [N]
        k_contact = linear_stiffness(load, Cf)
    kc = np.broadcast_to(np.asarray(k_contact, float), (4,))
    B = contact_matrix(track, veh, np.asarray(wheel_x, float))
    M, C, K = block_system(track, veh)
    K = (K + B.T @ sp.diags(kc) @ B).tocsr()
    return M, C, K, track.labels + veh.labels
