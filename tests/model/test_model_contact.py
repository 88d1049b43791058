"""Hertz constant of section 3.4 against the exact elliptical Hertz solution (Johnson 1985)."""

import numpy as np
import pytest
from scipy.optimize import brentq
from scipy.special import ellipe, ellipk

from trackaccel.model.contact import hertz_approach, hertz_constant, hertz_force, linear_stiffness
from trackaccel.model.params import ContactParams


def exact_hertz_approach(P, R_long, R_lat, E, nu):
    """Approach of a wheel (radius R_long) on a rail crown (radius R_lat), identical steels.

    Johnson, Contact Mechanics, section 4.2: with gap A x^2 + B y^2 (A = 1/2R_long, B = 1/2R_lat),
    B/A = ((a/b)^2 E(e) - K(e)) / (K(e) - E(e)), delta = (p0 b / E*) K(e), P = 2/3 pi p0 a b.
    """
    A, B = 1 / (2 * R_long), 1 / (2 * R_lat)
    Es = E / (2 * (1 - nu**2))
    def ratio(m):
        return (ellipe(m) / (1 - m) - ellipk(m)) / (ellipk(m) - ellipe(m))

    m = brentq(lambda m: ratio(m) - B / A, 1e-12, 1 - 1e-12)
    lam = A * m / (ellipk(m) - ellipe(m))  # = p0 b / (E* a^2)
    a = (3 * P / (2 * np.pi * lam * Es)) ** (1 / 3)
    return lam * a**2 * ellipk(m)


def test_hertz_constant_matches_exact_hertz_theory():
    c = ContactParams()
    C = hertz_constant(c)
    # The check: about 0.1 mm of approach at 100 kN (not the OCR's 4.38e-7).
    assert hertz_approach(1e5, C) == pytest.approx(1.0e-4, rel=0.1)
    # Lyons's gamma(theta) is a curve fit of the elliptic integrals: 1 % covers it.
    for P in (2e4, 1e5, 3e5):
        assert hertz_approach(P, C) == pytest.approx(exact_hertz_approach(P, c.R1, c.R2, c.E, c.nu), rel=0.01)
    # a second geometry (TRCRV033 wheel, worn-ish rail): still within 1 %
    c2 = ContactParams(R1=0.505, R2=0.25)
    assert hertz_approach(1e5, hertz_constant(c2)) == pytest.approx(
        exact_hertz_approach(1e5, 0.505, 0.25, c2.E, c2.nu), rel=0.01)


def test_force_law_and_loss_of_contact():
    C = 4.8e-8
    assert hertz_force(-1e-6, C) == 0.0
    a = hertz_approach(9e4, C)
    assert hertz_force(a, C) == pytest.approx(9e4)
    # tangent stiffness = numerical derivative
    h = 1e-9
    assert linear_stiffness(9e4, C) == pytest.approx((hertz_force(a + h, C) - hertz_force(a - h, C)) / (2 * h), rel=1e-5)
