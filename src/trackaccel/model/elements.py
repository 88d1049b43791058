"""Element matrices of the track and vehicle model (thesis Tables 3.1-3.3) and Hermite shapes.

Sign convention used everywhere in :mod:`trackaccel.model`: ``z`` (vertical) is positive UP,
rotations are positive by the right-hand rule such that ``theta = dw/dx`` along the rail and
``theta = dw/dy`` across a sleeper or axle (y from rail A to rail B). The thesis's Tables 3.1 and 3.2
use the opposite rotation sign (``theta = -dw/dx``), which flips the sign of every
displacement-rotation coupling term but describes the same physics.

References
----------
Williams (1994), section 3.2.1 (Table 3.1), 3.2.2 (Table 3.2), 3.2.6 (Table 3.3), 3.4 (cubic
rail height, Thomson 10.2-2) and 3.6.3 (encastre load distribution, Shigley A-12).
"""

from __future__ import annotations

import numpy as np


def rail_element_stiffness(EI: float, length: float) -> np.ndarray:
    """Euler-Bernoulli beam element stiffness, DOFs ``[w1, theta1, w2, theta2]`` (Table 3.1).

    Parameters
    ----------
    EI : float [N m^2]
        Flexural rigidity.
    length : float [m]
        Element length (sleeper spacing).

    Returns
    -------
    ndarray (4, 4) [N/m, N, N m]

    References
    ----------
    Williams (1994), Table 3.1 (with ``theta = dw/dx``).
    """
    L = float(length)
    return (EI / L**3) * np.array(
        [
            [12.0, 6 * L, -12.0, 6 * L],
            [6 * L, 4 * L * L, -6 * L, 2 * L * L],
            [-12.0, -6 * L, 12.0, -6 * L],
            [6 * L, 2 * L * L, -6 * L, 4 * L * L],
        ]
    )


def rail_element_consistent_mass(m_per_length: float, length: float) -> np.ndarray:
    """Consistent mass matrix of a beam element ``[w1, theta1, w2, theta2]`` [kg, kg m, kg m^2].

    Provided for comparison; the thesis (Table 3.3) and the model use lumped masses.
    """
    L = float(length)
    return (m_per_length * L / 420.0) * np.array(
        [
            [156, 22 * L, 54, -13 * L],
            [22 * L, 4 * L * L, 13 * L, -3 * L * L],
            [54, 13 * L, 156, -22 * L],
            [-13 * L, -3 * L * L, -22 * L, 4 * L * L],
        ]
    )


def rail_nodal_mass(m_per_length: float, spacing: float) -> tuple[float, float]:
    """Lumped rail node mass and rotary inertia (Table 3.3).

    Returns
    -------
    m : float [kg]
        ``mr * spacing``.
    J : float [kg m^2]
        ``(mr * spacing) * spacing**2 / 12``.
    """
    m = m_per_length * spacing
    return m, m * spacing**2 / 12.0


def sleeper_stiffness(EI: float, half_length: float) -> np.ndarray:
    """Three-node flexible sleeper (or axle), DOFs ``[w_A, w_c, theta_c, w_B]`` (Table 3.2).

    Two cantilevers of length ``half_length`` from the centre node (vertical + rotation) to
    moment-free outer nodes (vertical only): each has the condensed stiffness ``3 EI / sl^3`` on
    the tip displacement relative to the rigid centre, ``w_A - w_c + sl theta_c`` and
    ``w_B - w_c - sl theta_c``.

    Parameters
    ----------
    EI : float [N m^2]
        Effective uniform flexural rigidity.
    half_length : float [m]
        Centre node to outer node distance ``sl``.

    Returns
    -------
    ndarray (4, 4)

    References
    ----------
    Williams (1994), Table 3.2, section 3.3.1 (the wheelset has the same form).
    """
    sl = float(half_length)
    k = 3.0 * EI / sl**3
    ga = np.array([1.0, -1.0, sl, 0.0])
    gb = np.array([0.0, -1.0, -sl, 1.0])
    return k * (np.outer(ga, ga) + np.outer(gb, gb))


def sleeper_masses(ms: float, fractions: tuple[float, float], Js: float) -> np.ndarray:
    """Diagonal sleeper masses ``[m_A, m_c, J_c, m_B]`` [kg, kg, kg m^2, kg] (Table 3.3)."""
    outer, centre = fractions
    return np.array([outer * ms, centre * ms, Js, outer * ms])


def hermite(xi: float | np.ndarray, length: float) -> np.ndarray:
    """Cubic Hermite shape functions for ``[w1, theta1, w2, theta2]`` at ``xi = x/length``.

    They give the rail height between two nodes (section 3.4) and, transposed, the encastre
    (fixed-fixed) beam reactions to a point load (section 3.6.3): a load ``F`` at ``a = xi*L``,
    ``b = L - a`` puts ``F b^2 (3a+b)/L^3`` and ``F a b^2/L^2`` on node 1 and ``F a^2 (3b+a)/L^3``,
    ``-F a^2 b / L^2`` on node 2, which are exactly ``F * hermite(xi, L)``.

    Returns
    -------
    ndarray (4,) or (4, len(xi)) [-, m, -, m]
    """
    x = np.asarray(xi, dtype=float)
    L = float(length)
    return np.array(
        [1 - 3 * x**2 + 2 * x**3, L * (x - 2 * x**2 + x**3), 3 * x**2 - 2 * x**3, L * (-(x**2) + x**3)]
    )


def hermite_slope(xi: float | np.ndarray, length: float) -> np.ndarray:
    """d/dx of :func:`hermite` [1/m, -, 1/m, -]."""
    x = np.asarray(xi, dtype=float)
    L = float(length)
    return np.array([(-6 * x + 6 * x**2) / L, 1 - 4 * x + 3 * x**2, (6 * x - 6 * x**2) / L, -2 * x + 3 * x**2])
