"""Energy: ballast damper dissipation per sleeper end (TRENG3) and the whole-system balance.

Balance (exact for the continuous equations of motion)::

    E(t) - E(0) + D(t) = W(t)
    E = 1/2 v'Mv + 1/2 u'Ku - F0'u + sum_j 2/5 alpha_j^(5/2) / C^(3/2)
    D = int v'Cv dt                  (all dampers)
    W = int sum_j F_j V (N_j'(x) u_rail + r_j'(x)) dt

``F0`` is the constant load (gravity and the frozen body), ``W`` the work of whatever keeps the
vehicle at constant speed against the slope of the deflected, defective rail under each wheel.

References
----------
Williams (1994), section 5.1 and listing TRENG3 (Appendix 1.3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp


def ballast_energy(t: np.ndarray, v_seat: np.ndarray, cb: np.ndarray) -> np.ndarray:
    """Energy dissipated in each ballast damper, trapezoidal ``int c_b v^2 dt`` [J].

    Parameters
    ----------
    t : ndarray (nt,) [s]
    v_seat : ndarray (nt, ...) [m/s]
        Velocity of each rail-seat node.
    cb : ndarray (...) [N s/m]
        Damping constant of each ballast damper (broadcast against ``v_seat[0]``).

    Returns
    -------
    ndarray (...) [J]

    References
    ----------
    Williams (1994), section 5.1; TRENG3: ``cb*(v_N^2 + v_N+1^2)/2*dt`` summed.
    """
    t = np.asarray(t, float)
    v2 = np.asarray(v_seat, float) ** 2
    dt = np.diff(t).reshape((-1,) + (1,) * (v2.ndim - 1))
    return np.asarray(cb) * np.sum(0.5 * (v2[1:] + v2[:-1]) * dt, axis=0)


def _cumtrapz(y: np.ndarray, t: np.ndarray) -> np.ndarray:
    out = np.zeros_like(y, dtype=float)
    out[1:] = np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))
    return out


@dataclass(frozen=True)
class EnergyBalance:
    """Energy terms on the stored time grid [J]."""

    t: np.ndarray
    kinetic: np.ndarray
    strain: np.ndarray
    load_potential: np.ndarray
    hertz: np.ndarray
    dissipated: np.ndarray
    work: np.ndarray

    @property
    def stored(self) -> np.ndarray:
        """Kinetic + strain + constant-load potential + Hertz spring energy [J]."""
        return self.kinetic + self.strain + self.load_potential + self.hertz

    @property
    def residual(self) -> np.ndarray:
        """``W - (E - E0) - D`` [J]; zero for an exact integration."""
        return self.work - (self.stored - self.stored[0]) - self.dissipated

    def relative_residual(self) -> float:
        """max |residual| / max(max |W|, max |E - E0|, max D) [-]."""
        scale = max(np.max(np.abs(self.work)), np.max(np.abs(self.stored - self.stored[0])),
                    np.max(np.abs(self.dissipated)), 1e-30)
        return float(np.max(np.abs(self.residual)) / scale)


def energy_balance(t: np.ndarray, U: np.ndarray, V: np.ndarray, M: sp.spmatrix, C: sp.spmatrix,
                   K: sp.spmatrix, F0: np.ndarray, alpha: np.ndarray, Ch: float,
                   work: np.ndarray, dissipated: np.ndarray | None = None) -> EnergyBalance:
    """Evaluate every term of the balance on the grid ``t``.

    Parameters
    ----------
    t : ndarray (nt,) [s]
    U, V : ndarray (nt, ndof) [m, m/s]
    M, C, K : sparse (ndof, ndof)
    F0 : ndarray (ndof,) [N]
    alpha : ndarray (nt, 4) [m]
        Contact compressions at ``t``.
    Ch : float [m/N^(2/3)]
    work : ndarray (nt,) [J]
        Cumulative work input at ``t``.
    dissipated : ndarray (nt,) [J], optional
        Cumulative dissipation (if integrated every step); else trapezoid of ``v'Cv`` on ``t``.
    """
    mdiag = M.diagonal()
    kin = 0.5 * np.sum(mdiag * V**2, axis=1)
    strain = 0.5 * np.einsum("ij,ij->i", U, (K @ U.T).T)
    pot = -U @ F0
    a = np.maximum(alpha, 0.0)
    hz = np.sum(0.4 * a**2.5 / Ch**1.5, axis=1)
    if dissipated is None:
        p = np.einsum("ij,ij->i", V, (C @ V.T).T)
        dissipated = _cumtrapz(p, t)
    return EnergyBalance(t, kin, strain, pot, hz, np.asarray(dissipated, float), np.asarray(work, float))
