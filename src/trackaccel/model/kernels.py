"""Compiled (numba) helpers of the fixed-step schemes: the banded solve, the symmetric pair
products of ``K`` and ``C``, the walking lookup into the defect table, the wheel/rail contact rows
and their work, the rail-seat (ballast) energy bookkeeping, the stored states, and the Newmark
average-acceleration kernel itself. Used by :mod:`trackaccel.model.solver` (Newmark) and
:mod:`trackaccel.model.explicit` (Zhai); arrays in, arrays out, no Python objects.
"""

from __future__ import annotations

import logging
import math
import os

import numba
import numpy as np
from numba import njit

from trackaccel.errors import ModelError

log = logging.getLogger("trackaccel")

#: numba versions (major, minor) whose cache-loading internals :func:`lean_cache_load` was
#: written against and checked on (bit-identical results; tests/model/test_lean_cache_load.py).
#: Any other version loads its cache the ordinary way.
LEAN_LOAD_NUMBA = ((0, 68),)
#: Set this environment variable (to anything) to load the compiled kernels the ordinary way.
FULL_LOAD_ENV = "TRACKACCEL_NUMBA_FULL_LOAD"


def _numba_minor() -> tuple[int, int]:
    try:
        major, minor = numba.__version__.split(".")[:2]
        return int(major), int(minor)
    except ValueError:  # an unusual version string: no lean load
        return (-1, -1)


def lean_cache_load(dispatcher):
    """``dispatcher`` (an ``@njit(cache=True)`` function), its on-disk cache loaded without numba's
    full registry refresh. Returns the dispatcher (for use as a decorator below ``@njit``).

    On the first call of a cached function in a process numba refreshes its whole target
    context before reading the cache: it imports every lowering module of numba (``numba.np.*``,
    ``numba.cpython.*``, typed containers, ...) and installs their registries, whatever the
    function uses: 0.1-0.35 s of CPU (quiet to busy machine) of a ``trackaccel simulate`` process
    and of every batch pool worker, for a cache load that itself takes ~0.03 s. Reading a cached
    function needs only the runtime (NRT: the kernels allocate arrays) and the code generator,
    so this loader initialises the runtime and reads the cache. A cache miss (first run, changed
    code) returns None as numba's own loader does, and numba then compiles through its normal
    path, which refreshes everything itself. The loaded machine code is the cached one: results
    are bit-identical. Used only for the numba versions in :data:`LEAN_LOAD_NUMBA` (the
    internals are private) and unless :data:`FULL_LOAD_ENV` is set.
    """
    if os.environ.get(FULL_LOAD_ENV) or _numba_minor() not in LEAN_LOAD_NUMBA:
        return dispatcher
    cache = getattr(dispatcher, "_cache", None)
    if cache is None or not hasattr(cache, "_load_overload") or not hasattr(cache, "_guard_against_spurious_io_errors"):
        return dispatcher
    try:
        from numba.core.runtime import rtsys
    except ImportError:  # pragma: no cover - present in every numba with NRT
        return dispatcher

    def load_overload(sig, target_context):
        rtsys.initialize(target_context)
        with cache._guard_against_spurious_io_errors():
            return cache._load_overload(sig, target_context)
        return None  # the guard swallowed an I/O error: compile, as numba's own loader does

    cache.load_overload = load_overload
    return dispatcher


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


@lean_cache_load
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
