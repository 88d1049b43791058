"""The explicit kernel's building blocks against numpy/scipy (issue 12: the faster step loop).

Both helpers replace code that was exact in floating point (a binary search, a banded product),
so they are checked to rounding: the sparse product to 1e-13 relative (1078 terms of mixed sign
summed in a different order: a few ulps of the largest term), the table lookup to 1e-12
(the same interval as a search; the arithmetic is written differently from numpy's).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from trackaccel.errors import ModelError
from trackaccel.model.defects import make_defect
from trackaccel.model.kernels import _interp_slope_walk, _pair_matvec, _split_offdiag
from trackaccel.model.params import default_params
from trackaccel.model.problem import build_problem


@pytest.fixture(scope="module")
def prob():
    p = default_params("aqmh4228", speed_kmh=110.0, start_bay=1.0, end_bay=18.0).replace(defect__name="site1")
    return build_problem(p, make_defect(p.defect, p.track.spacing, p.track.length))


@pytest.mark.parametrize("which", ["K", "C"])
def test_pair_matvec_equals_sparse_product(prob, which):
    A = getattr(prob, which)
    d, i, j, x = _split_offdiag(A)
    # every stored upper entry once, ordered by distance from the diagonal (then row)
    assert np.all(j > i) and np.all(np.diff(j - i) >= 0)
    assert len(x) == (sp.triu(A, 1) != 0).sum()
    rng = np.random.default_rng(3)
    for _ in range(3):
        y = rng.standard_normal(prob.ndof)
        out = np.empty(prob.ndof)
        _pair_matvec(d, i, j, x, y, out)
        ref = A @ y
        assert np.max(np.abs(out - ref)) <= 1e-13 * np.max(np.abs(A).sum(axis=1)) * np.max(np.abs(y))


def test_split_offdiag_refuses_asymmetric():
    A = sp.csr_matrix(np.array([[2.0, 1.0], [0.5, 2.0]]))
    with pytest.raises(ModelError, match="symmetric"):
        _split_offdiag(A)


def _interp_ref(xs, zs, x):
    """numpy's interpolation (zero outside) and the slope of the interval holding ``x``."""
    if x <= xs[0] or x >= xs[-1]:
        return 0.0, 0.0
    a = np.searchsorted(xs, x, side="right") - 1  # xs[a] <= x < xs[a + 1]
    s = (zs[a + 1] - zs[a]) / (xs[a + 1] - xs[a])
    return zs[a] + s * (x - xs[a]), s


def test_interp_walk_matches_search_in_any_order():
    rng = np.random.default_rng(7)
    xs = np.sort(rng.uniform(0.0, 2.0, 30))
    xs[10] = xs[11] = 0.5 * (xs[10] + xs[11])  # a repeated abscissa (a step in a profile)
    xs = np.concatenate([xs[:11], xs[12:]])
    zs = rng.standard_normal(len(xs)) * 1e-4
    # a shared table with an offset: rail 1's table starts at index 3 (as Problem.doff)
    XS = np.concatenate([[0.0, 1.0, 2.0], xs])
    ZS = np.concatenate([[0.0, 0.0, 0.0], zs])
    lo, hi = 3, len(XS)
    cur = np.zeros(4, np.int64)
    # forwards in small steps, a jump back, random jumps, points outside
    pts = np.concatenate([np.linspace(-0.1, 2.1, 400), [1.7, 0.2], rng.uniform(-0.5, 2.5, 200)])
    for x in pts:
        got = _interp_slope_walk(XS, ZS, lo, hi, float(x), cur, 2)
        ref = _interp_ref(xs, zs, float(x))
        assert got[0] == pytest.approx(ref[0], rel=1e-12, abs=1e-18)
        assert got[1] == pytest.approx(ref[1], rel=1e-12, abs=1e-18)
