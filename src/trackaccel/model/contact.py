"""Hertzian wheel/rail contact (thesis section 3.4, after Lyons).

``alpha = w_rail(x) + defect(x) - w_wheel`` (compression, m, positive in contact) and
``F = (alpha / C)^(3/2)`` for ``alpha > 0``, zero otherwise (loss of contact).

References
----------
Williams (1994), section 3.4; listing TRCRV033 (``kh``); Johnson, *Contact Mechanics* (1985),
section 4.2, for the independent elliptic-integral check in the tests.
"""

from __future__ import annotations

import math

import numpy as np

from trackaccel.model.params import ContactParams


def hertz_constant(contact: ContactParams) -> float:
    """Hertzian flexibility constant ``C`` [m/N^(2/3)] from wheel and rail geometry.

    ``C = gamma (1/(K^2 delta))^(1/3)`` with ``delta = 4/(1/R1 + 1/R1' + 1/R2)``,
    ``K = 4/3 E/(1-nu^2)``, ``theta = acos(delta/4 sqrt((1/R1-1/R1')^2 + (1/R2)^2 +
    2 (1/R1-1/R1') cos(2 phi)/R2))`` in degrees and
    ``gamma = 0.57462 + 0.034745 theta - 0.00021338 theta^2``.

    With the section 3.4 values (R1 = 0.48 m, R1' = inf, R2 = 0.3 m, 2.1e11 Pa, 0.3) this gives
    C = 4.8e-8 m/N^(2/3): 0.10 mm approach at 100 kN, as Hertz theory (the quoted 4.38e-7 is not
    consistent with its own formula).

    Parameters
    ----------
    contact : ContactParams

    Returns
    -------
    float [m/N^(2/3)]

    References
    ----------
    Williams (1994), section 3.4; TRCRV033 (Appendix 1.1).
    """
    c1 = 1.0 / contact.R1
    c1t = 0.0 if math.isinf(contact.R1_tyre) else 1.0 / contact.R1_tyre
    c2 = 1.0 / contact.R2
    delta = 4.0 / (c1 + c1t + c2)
    Kbar = 4.0 / 3.0 * contact.E / (1.0 - contact.nu**2)
    a = c1 - c1t
    arg = delta / 4.0 * math.sqrt(max(a * a + c2 * c2 + 2.0 * a * c2 * math.cos(2.0 * math.radians(contact.phi_deg)), 0.0))
    theta = abs(math.degrees(math.acos(min(max(arg, -1.0), 1.0))))
    gamma = 0.57462 + 0.034745 * theta - 0.00021338 * theta**2
    return gamma * (1.0 / (Kbar**2 * delta)) ** (1.0 / 3.0)


def hertz_force(alpha: float | np.ndarray, C: float) -> np.ndarray:
    """Contact force ``(alpha/C)^(3/2)`` for ``alpha > 0`` else 0 [N].

    Parameters
    ----------
    alpha : float or ndarray [m]
        Compression (positive in contact).
    C : float [m/N^(2/3)]
    """
    a = np.maximum(np.asarray(alpha, float), 0.0)
    return (a / C) ** 1.5


def hertz_approach(force: float | np.ndarray, C: float) -> np.ndarray:
    """Compression ``alpha = C F^(2/3)`` [m] under a force ``F >= 0`` [N]."""
    return C * np.maximum(np.asarray(force, float), 0.0) ** (2.0 / 3.0)


def linear_stiffness(force: float, C: float) -> float:
    """Tangent contact stiffness ``dF/dalpha = 1.5 F^(1/3) / C`` [N/m] at a static load ``F`` [N]."""
    return 1.5 * max(float(force), 0.0) ** (1.0 / 3.0) / C
