"""The rail's pinned-pinned resonance (Equation 2.2) in the model's receptance.

Equation 2.2 is the first mode of a uniform Euler-Bernoulli span ``L`` on rigid point supports:
``f_pp = (pi/L)^2 / (2 pi) sqrt(EI/m)`` = 939.5 Hz for 47 kg/m rail (3.19 MN m^2) at 0.66 m.
The thesis's model has ONE beam element per bay with lumped masses (Tables 3.1, 3.3); in its
pinned-pinned mode the rail nodes stand still and the rotations alternate, which makes that mode
exact for the discrete model at ``sqrt(48 EI/(m L^4)) / (2 pi) = sqrt(48)/pi^2 f_pp`` = 659.5 Hz
(:func:`pinned_pinned_frequency_lumped`). Refining the rail mesh (``rail_refinement``) converges
to Equation 2.2; the small remaining gap is the pads' flexibility (with rigid pads it closes).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from trackaccel.errors import ParameterError
from trackaccel.model.assembly import assemble_track
from trackaccel.model.modal import (
    pinned_pinned_frequency,
    pinned_pinned_frequency_lumped,
    receptance,
    track_matrices,
)
from trackaccel.model.params import default_params

P = default_params()
L = P.track.spacing
X_MID = 12 * L + L / 2  # midway between stations 11 and 12, the centre bay of the 24-bay model
X_SLEEPER = 12 * L  # above station 11
F_PP = pinned_pinned_frequency(P.track.EIr, P.track.mr, L)


def _peak(params, r: int, lo: float, hi: float, x: float = X_MID) -> tuple[float, float]:
    """Frequency [Hz] and |H| of the largest receptance peak in [lo, hi] (1 Hz scan, 0.02 Hz refine)."""
    fr = np.arange(lo, hi, 1.0)
    H = np.abs(receptance(params, fr, ("A", x), ("A", x), rail_refinement=r))
    i = int(np.argmax(H))
    fr2 = np.arange(fr[i] - 1.0, fr[i] + 1.0, 0.02)
    H2 = np.abs(receptance(params, fr2, ("A", x), ("A", x), rail_refinement=r))
    j = int(np.argmax(H2))
    return float(fr2[j]), float(H2[j])


def test_equation_2_2_value() -> None:
    assert F_PP == pytest.approx(939.46, abs=0.01)
    assert pinned_pinned_frequency_lumped(P.track.EIr, P.track.mr, L) == pytest.approx(
        math.sqrt(48) / math.pi**2 * F_PP, rel=1e-14)


def test_track_matrices_are_the_models() -> None:
    ts = assemble_track(P.track)
    tm = track_matrices(P.track)
    for a, b in ((tm.K, ts.K), (tm.M, ts.M), (tm.C, ts.C)):
        assert np.array_equal(a, b.toarray())


def test_models_rail_peaks_at_its_discrete_pinned_pinned_frequency() -> None:
    """The thesis's rail mesh: the midspan receptance peaks at sqrt(48)/pi^2 of Equation 2.2.

    Tolerance 1 %: the mode is exact for a periodic rail; the clamped ends of a 24-bay model and
    the pads (which see a little vertical motion away from perfect periodicity) move it by a few
    tenths of a per cent (measured -0.3 %). A 0.7 factor (the whole discretisation gap) is 30 %.
    """
    f_lumped = pinned_pinned_frequency_lumped(P.track.EIr, P.track.mr, L)
    f, h_mid = _peak(P, 1, 560.0, 800.0)
    assert f == pytest.approx(f_lumped, rel=0.01)
    # above a sleeper the pinned-pinned mode has a node: no such peak there
    h_sl = abs(receptance(P, [f], ("A", X_SLEEPER), ("A", X_SLEEPER))[0])
    assert h_sl < 0.5 * h_mid


def test_refined_rail_on_rigid_pads_reproduces_equation_2_2() -> None:
    """With pads 4000x stiffer (rigid point supports, Eq. 2.2's assumption) and 8 lumped elements
    per bay, the peak is Equation 2.2 within 0.5 % (measured +0.03 %): the lumped-mass mesh error
    at 8 elements per span is ~1e-3 for the first span mode."""
    stiff = P.replace(track__kp=1e12)
    f, _ = _peak(stiff, 8, 880.0, 1000.0)
    assert f == pytest.approx(F_PP, rel=0.005)


def test_refinement_converges_towards_equation_2_2() -> None:
    """With the real 250 MN/m pads: errors fall monotonically with the mesh (30 %, 10 %, 3 %,
    1.4 % for 1, 2, 4, 8 elements per bay) and at 8 elements the peak is within 2 % of Eq. 2.2
    (the pads' flexibility lowers the limit by about 1 %)."""
    errs = []
    for r, (lo, hi) in ((1, (560.0, 800.0)), (2, (760.0, 940.0)), (4, (850.0, 960.0)), (8, (880.0, 980.0))):
        f, _ = _peak(P, r, lo, hi)
        errs.append(abs(f / F_PP - 1))
    assert errs == sorted(errs, reverse=True)
    assert errs[0] == pytest.approx(1 - math.sqrt(48) / math.pi**2, abs=0.01)
    assert errs[-1] < 0.02


def test_receptance_reciprocity_and_static_limit() -> None:
    """Maxwell-Betti: H(a, b) = H(b, a) at every frequency; at 0 Hz H is the static flexibility."""
    fr = np.array([0.0, 50.0, 333.0, 900.0])
    a, b = ("A", X_MID), "sleeper_wc[9]"
    Hab = receptance(P, fr, a, b)
    Hba = receptance(P, fr, b, a)
    assert np.allclose(Hab, Hba, rtol=1e-9, atol=0)
    tm = track_matrices(P.track)
    ba = tm.rail_point(0, X_MID)
    bb = np.zeros(tm.K.shape[0])
    bb[tm.labels.index("sleeper_wc[9]")] = 1.0
    assert Hab[0].real == pytest.approx(bb @ np.linalg.solve(tm.K, ba), rel=1e-10)


def test_receptance_argument_errors() -> None:
    with pytest.raises(ParameterError, match="rail"):
        receptance(P, [10.0], ("C", 1.0), 0)
    with pytest.raises(ParameterError, match="outside"):
        receptance(P, [10.0], ("A", 99.0), 0)
    with pytest.raises(ParameterError, match="unknown DOF label"):
        receptance(P, [10.0], "rail_w[0]", 0)
    with pytest.raises(ParameterError, match="DOF index"):
        receptance(P, [10.0], 10_000, 0)
    with pytest.raises(ParameterError, match="freqs"):
        receptance(P, [float("nan")], 0, 0)
    with pytest.raises(ParameterError, match="component"):
        receptance(P, [10.0], 0, 0, component="vehicle")
    with pytest.raises(ParameterError, match="rail_refinement"):
        receptance(P, [10.0], 0, 0, rail_refinement=0)
