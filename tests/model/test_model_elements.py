"""Element matrices against beam theory; Hermite shapes equal the encastre reactions (Shigley)."""

import numpy as np
import pytest

from trackaccel.model.elements import (
    hermite,
    hermite_slope,
    rail_element_stiffness,
    sleeper_stiffness,
)


def test_beam_element_rigid_modes_and_cantilever():
    EI, L = 3.19e6, 0.66
    k = rail_element_stiffness(EI, L)
    assert np.allclose(k, k.T)
    # rigid translation and rotation (w = a + b x, theta = b) carry no force
    for mode in (np.array([1.0, 0, 1.0, 0]), np.array([0.0, 1.0, L, 1.0])):
        assert np.allclose(k @ mode, 0.0, atol=1e-6 * np.abs(k).max())
    # cantilever clamped at node 1, tip load P: w = P L^3 / (3 EI), theta = P L^2 / (2 EI) (exact)
    P = 1e4
    u = np.linalg.solve(k[2:, 2:], np.array([P, 0.0]))
    assert u[0] == pytest.approx(P * L**3 / (3 * EI), rel=1e-12)
    assert u[1] == pytest.approx(P * L**2 / (2 * EI), rel=1e-12)


def test_hermite_interpolates_cubics_exactly_and_gives_encastre_reactions():
    L = 0.66
    xi = np.linspace(0, 1, 11)
    c = np.array([0.3, -1.2, 0.7, 2.0])
    def f(x):
        return c[0] + c[1] * x + c[2] * x**2 + c[3] * x**3

    def df(x):
        return c[1] + 2 * c[2] * x + 3 * c[3] * x**2

    nodal = np.array([f(0), df(0), f(L), df(L)])
    assert np.allclose(nodal @ hermite(xi, L), f(xi * L))
    assert np.allclose(nodal @ hermite_slope(xi, L), df(xi * L))
    # Shigley Table fixed-fixed beam, load F at a from node 1 (b = L - a): reactions
    F, a = 1.0, 0.25
    b = L - a
    shigley = np.array([F * b**2 * (3 * a + b) / L**3, F * a * b**2 / L**2,
                        F * a**2 * (3 * b + a) / L**3, -F * a**2 * b / L**2])
    assert np.allclose(F * hermite(a / L, L), shigley)


def test_sleeper_element_has_two_rigid_modes_and_table_3_2_entries():
    EI, sl = 4.0e6, 0.95
    k = sleeper_stiffness(EI, sl)
    w = np.linalg.eigvalsh(k)
    assert np.sum(np.abs(w) < 1e-9 * w.max()) == 2  # bounce and roll, as section 5.4
    # Table 3.2 magnitudes (sign of the rotation coupling follows theta = dw/dy here)
    assert k[0, 0] == pytest.approx(3 * EI / sl**3)
    assert k[1, 1] == pytest.approx(6 * EI / sl**3)
    assert k[2, 2] == pytest.approx(6 * EI / sl)
    assert abs(k[0, 2]) == pytest.approx(3 * EI / sl**2)
    assert k[0, 3] == 0.0 and k[1, 2] == 0.0
