r"""The free sleeper (thesis section 5.4, Tables 3.2, 3.3 and 5.2).

Closed form, derived by hand from the element matrices
------------------------------------------------------
DOFs ``u = (w_A, w_c, theta_c, w_B)``: rail-seat node A at ``y = -sl``, centre node (vertical and
rotation) at ``y = 0``, rail-seat node B at ``y = +sl``. Table 3.2 is two cantilevers of length
``sl`` clamped in the centre node and moment-free at the rail seats; each has the condensed tip
stiffness ``3 EI / sl^3`` on its tip displacement relative to the rigid centre,

    d_A = w_A - w_c + sl theta_c,    d_B = w_B - w_c - sl theta_c     (theta = dw/dy),

so with ``s = EI / sl^3`` the strain energy is ``U = (3 s / 2) (d_A^2 + d_B^2)``, i.e.

    K = s [[ 3,   -3,    3 sl,   0  ],
           [-3,    6,    0,     -3  ],
           [ 3 sl, 0,    6 sl^2, -3 sl],
           [ 0,   -3,   -3 sl,   3  ]]

(Table 3.2 with the thesis's opposite rotation sign). The lumped masses of Table 3.3 are
``M = diag(m_o, m_c, J, m_o)``, ``m_o = 3/8 ms`` at each rail seat, ``m_c = 1/4 ms`` at the centre.

*Rigid-body modes.* ``d_A = d_B = 0`` for bounce ``(1, 1, 0, 1)`` and for roll ``w = y phi``,
``(-sl, 0, 1, sl)``: K has a two-dimensional null space, so exactly two zero frequencies.

*Symmetric bending.* ``u = (a, b, 0, a)`` gives ``d_A = d_B = a - b``, ``U = 3 s (a - b)^2``,
``T = (2 m_o a'^2 + m_c b'^2) / 2``. Lagrange's equations

    2 m_o a'' + 6 s (a - b) = 0,     m_c b'' - 6 s (a - b) = 0

give ``(a - b)'' = -6 s (1/(2 m_o) + 1/m_c) (a - b)``:

    omega_sym^2 = 6 (EI / sl^3) (1 / (2 m_o) + 1 / m_c)
                = 6 (EI / sl^3) (4 / (3 ms) + 4 / ms) = 32 EI / (ms sl^3)   (Table 3.3 masses).

For the thesis's sleeper (EI = 4.00 MN m^2, ms = 292.6 kg, sl = 0.95 m): 113.68 Hz.

*Antisymmetric bending.* ``u = (c, 0, t, -c)`` gives ``d_A = -d_B = c + sl t``,
``U = 3 s (c + sl t)^2``, ``T = (2 m_o c'^2 + J t'^2) / 2`` and

    omega_anti^2 = 6 (EI / sl^3) (1 / (2 m_o) + sl^2 / J).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from trackaccel.errors import ParameterError
from trackaccel.model.elements import sleeper_stiffness
from trackaccel.model.modal import (
    modes,
    sleeper_bending_closed_form,
    sleeper_closed_form,
    sleeper_matrices,
    solve_modes,
)
from trackaccel.model.params import TrackParams, default_params

# Round-off bound for a "zero" eigenvalue: eigh's backward error is ~ n eps ||M^-1/2 K M^-1/2||
# ~ 4 * 2.2e-16 * 1e7 s^-2 ~ 1e-8 s^-2, against lambda_2 ~ 5e5 s^-2 for the first elastic mode:
# ~ 2e-14 relative. 1e-10 leaves four orders of margin; a mis-entered element (a 2 for a 3) gives
# an eigenvalue of order lambda_2 and fails.
ZERO_REL = 1e-10


def test_exactly_two_rigid_body_modes() -> None:
    K, M, _ = sleeper_matrices(TrackParams())
    lam = scipy.linalg.eigh(K, M, eigvals_only=True)
    assert np.all(np.abs(lam[:2]) < ZERO_REL * lam[2])
    assert lam[2] > 1e3 and lam[3] > lam[2]  # two clearly elastic modes
    res = modes(component="sleeper")
    assert res.frequencies_hz.tolist()[:2] == [0.0, 0.0]
    assert np.all(res.frequencies_hz[2:] > 50.0)
    assert sorted(res.labels[:2]) == ["sleeper rigid bounce", "sleeper rigid roll"]
    assert res.labels[2:] == ("sleeper bending, symmetric", "sleeper bending, antisymmetric")


def test_rigid_mode_check_can_fail() -> None:
    """TREIG4's listing couples the centre rotation with ``2 EIs/sl^2`` instead of ``3 EIs/sl^2``;
    that matrix keeps bounce but loses roll as a zero-energy motion: the check above catches it."""
    t = TrackParams()
    K, M, _ = sleeper_matrices(t)
    K_bad = K.copy()
    k2 = 2.0 * t.EIs / t.sl**2
    K_bad[0, 2] = K_bad[2, 0] = k2
    K_bad[3, 2] = K_bad[2, 3] = -k2
    lam = scipy.linalg.eigh(K_bad, M, eigvals_only=True)
    n_zero = int(np.sum(np.abs(lam) < ZERO_REL * np.max(np.abs(lam))))
    assert n_zero < 2


def test_symmetric_bending_matches_closed_form_thesis_sleeper() -> None:
    t = TrackParams()  # EIs 4.00e6, ms 292.6, sl 0.95, Table 3.3 masses
    res = modes(component="sleeper")
    f_sym = math.sqrt(32.0 * t.EIs / (t.ms * t.sl**3)) / (2 * math.pi)  # Table 3.3 special case
    assert f_sym == pytest.approx(113.685, abs=1e-3)  # the number in the docstring
    assert res.frequencies_hz[2] == pytest.approx(f_sym, rel=1e-12)
    fs, fa = sleeper_closed_form(t)
    assert fs == pytest.approx(f_sym, rel=1e-14)
    assert res.frequencies_hz[3] == pytest.approx(fa, rel=1e-12)


@pytest.mark.parametrize(
    "kw",
    [
        dict(sl=0.75),  # TREIG4's half length 1.5/2
        dict(sl=0.75, Js=0.25 * 292.6 * 0.75**2 / 12),  # TREIG4's centre rotary inertia
        dict(sleeper_mass_fractions=(0.3, 0.4)),
        dict(Js=0.25 * 292.6 * (0.33 * 1.9) ** 2),  # Table 3.3 as printed (no /12)
    ],
)
def test_closed_form_for_documented_alternatives(kw: dict) -> None:
    t = TrackParams(**kw)
    res = modes(default_params().replace(track=t), component="sleeper")
    fs, fa = sleeper_closed_form(t)
    assert res.frequencies_hz[2:] == pytest.approx(sorted([fs, fa]), rel=1e-11)


@settings(max_examples=40, deadline=None)
@given(
    ei=st.floats(1e5, 1e8),
    sl=st.floats(0.3, 1.5),
    ms=st.floats(50.0, 600.0),
    outer=st.floats(0.05, 0.45),
    jrel=st.floats(0.01, 2.0),
)
def test_closed_form_property(ei: float, sl: float, ms: float, outer: float, jrel: float) -> None:
    m_o, m_c, j = outer * ms, (1 - 2 * outer) * ms, jrel * ms * sl**2 / 12
    K = sleeper_stiffness(ei, sl)
    M = np.diag([m_o, m_c, j, m_o])
    f, _ = solve_modes(K, M)
    fs, fa = sleeper_bending_closed_form(ei, sl, m_o, m_c, j)
    assert f[:2].tolist() == [0.0, 0.0]
    assert f[2:] == pytest.approx(sorted([fs, fa]), rel=1e-9)


def test_element_is_two_cantilevers() -> None:
    """Independent check of the stiffness the closed form rests on: with the centre node clamped,
    a tip force P at a rail seat deflects it by the cantilever value P sl^3 / (3 EI)."""
    ei, sl, P = 4.0e6, 0.95, 1.0e4
    K = sleeper_stiffness(ei, sl)
    free = [0, 3]
    u = np.linalg.solve(K[np.ix_(free, free)], np.array([P, 0.0]))
    assert u[0] == pytest.approx(P * sl**3 / (3 * ei), rel=1e-12)
    assert u[1] == pytest.approx(0.0, abs=1e-15)


def test_mode_shapes_symmetry() -> None:
    res = modes(component="sleeper")
    sym, anti = res.shape(2), res.shape(3)
    assert sym[0] == pytest.approx(sym[3], rel=1e-9) and abs(sym[2]) < 1e-9 * np.max(np.abs(sym))
    assert anti[0] == pytest.approx(-anti[3], rel=1e-9) and abs(anti[1]) < 1e-9 * np.max(np.abs(anti))
    # symmetric mode is orthogonal to rigid bounce in M: 2 m_o a + m_c b = 0
    t = TrackParams()
    m_o, m_c = 0.375 * t.ms, 0.25 * t.ms
    assert 2 * m_o * sym[0] + m_c * sym[1] == pytest.approx(0.0, abs=1e-12)


def test_sleeper_rejects_system_only_arguments() -> None:
    with pytest.raises(ParameterError, match="system"):
        modes(component="sleeper", n_sleepers=20)
    with pytest.raises(ParameterError, match="component"):
        modes(component="rail")


def test_bad_sleeper_parameters_refused() -> None:
    with pytest.raises(ParameterError):
        sleeper_bending_closed_form(-1.0, 0.95, 100.0, 70.0, 2.0)
    with pytest.raises(ParameterError):
        sleeper_bending_closed_form(4e6, float("nan"), 100.0, 70.0, 2.0)
    with pytest.raises(ParameterError):
        dataclasses.replace(TrackParams(), EIs=0.0)
