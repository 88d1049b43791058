"""Static deflection of the assembled track against the Winkler/Zimmermann beam."""

import numpy as np
import pytest
import scipy.sparse.linalg as sla

from trackaccel.model.assembly import assemble_track
from trackaccel.model.params import TrackParams


def _centre_deflection(spacing, n, kb):
    tp = TrackParams(spacing=spacing, n_sleepers=n, kb=kb)
    t = assemble_track(tp)
    P = 1e5
    F = np.zeros(t.ndof)
    c = n // 2
    # the same load on both rails over the centre sleeper: each rail seat is then carried by the
    # pad and ballast springs in series (the unsupported sleeper centre carries nothing statically)
    F[t.rail_w[:, c]] = -P
    u = sla.spsolve(t.K.tocsc(), F)
    ks = tp.kp * kb / (tp.kp + kb)
    k = ks / spacing  # equivalent continuous foundation modulus [N/m^2]
    beta = (k / (4 * tp.EIr)) ** 0.25
    w0 = P * beta / (2 * k)  # Winkler/Zimmermann: w0 = P beta / (2k)
    assert u[t.rail_w[0, c]] == pytest.approx(u[t.rail_w[1, c]], rel=1e-12)
    return -u[t.rail_w[0, c]], w0, beta * spacing


def test_static_deflection_matches_winkler_within_discrete_support_error():
    # Thesis track (0.66 m, kb 35 MN/m): beta*L = 0.91. The discrete-support correction for a load
    # over a sleeper is of order (beta L)^4 / 100 (about 0.7 % here); 2 % allows for it and nothing
    # more (a wrong pad/ballast series, EI or lumping would be tens of per cent off).
    w, w0, bl = _centre_deflection(0.66, 23, 35e6)
    assert bl == pytest.approx(0.91, abs=0.01)
    assert w == pytest.approx(w0, rel=0.02)


def test_discrete_support_error_vanishes_as_spacing_shrinks():
    # same foundation modulus per metre, finer supports: the error must fall ~ (beta L)^4
    errs = []
    for spacing, n in ((0.66, 23), (0.33, 47), (0.165, 95)):
        w, w0, _ = _centre_deflection(spacing, n, 35e6 * spacing / 0.66)
        errs.append(abs(w / w0 - 1))
    assert errs[1] < errs[0] / 8 and errs[2] < errs[1] / 8
    assert errs[2] < 1e-4
