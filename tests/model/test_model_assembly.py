"""Assembly: DOF map, symmetry, grounding, and the coupled linear system used by modal analysis."""

import numpy as np
import pytest
import scipy.linalg as la
from hypothesis import given, settings
from hypothesis import strategies as st

from trackaccel.model.assembly import (
    assemble_track,
    assemble_vehicle,
    contact_rows,
    coupled_linear_system,
)
from trackaccel.model.params import (
    ModelParams,
    RunParams,
    TrackParams,
    default_params,
    from_dict,
    to_dict,
    vehicle_preset,
)


def test_track_dof_map_and_masses():
    tp = TrackParams()
    t = assemble_track(tp)
    assert t.ndof == 8 * 23
    assert sorted(np.concatenate([t.rail_w.ravel(), t.rail_theta.ravel(), t.sleeper.ravel()])) == list(range(t.ndof))
    m = t.M.diagonal()
    # total translational mass = 2 rails over 23 nodes + 23 sleepers (Table 3.3 lumping)
    assert m[~t.is_rotation].sum() == pytest.approx(2 * 23 * 47 * 0.66 + 23 * 292.6)
    assert abs(t.K - t.K.T).max() == 0 and abs(t.C - t.C.T).max() == 0
    # grounded by the ballast: K positive definite
    assert la.eigvalsh(t.K.toarray()).min() > 0


def test_contact_rows_interpolate_node_values():
    t = assemble_track(TrackParams())
    dofs, w = contact_rows(t, 0, t.x_nodes[5])  # exactly over station 5
    assert w[list(dofs).index(t.rail_w[0, 5])] == pytest.approx(1.0)
    assert np.sum(np.abs(w)) == pytest.approx(1.0)
    dofs, w = contact_rows(t, 1, 0.3 * 0.66)  # first bay: left node is the clamped end
    assert dofs[0] == -1 and dofs[1] == -1 and w[0] == 0 and w[1] == 0


@pytest.mark.parametrize("name", ["aqmh4228", "aqmh4247-21t"])
def test_vehicle_frozen_and_free(name):
    v = vehicle_preset(name)
    free = assemble_vehicle(v, frozen_body=False)
    frozen = assemble_vehicle(v, frozen_body=True)
    assert free.ndof == frozen.ndof + 2
    # free vehicle without rails: rigid-body modes (body+bogie+wheelsets bounce/roll, pitch ...)
    w = la.eigvalsh(free.K)
    assert np.sum(np.abs(w) < 1e-6 * w.max()) >= 2
    assert np.allclose(free.K, free.K.T)
    assert list(frozen.labels[:8]) == ["wheel1", "axle1_w", "axle1_theta", "wheel2", "wheel3", "axle2_w",
                                       "axle2_theta", "wheel4"]


def test_coupled_linear_system_is_grounded_and_symmetric():
    p = default_params("aqmh4228")
    M, C, K, labels = coupled_linear_system(p)
    assert M.shape == K.shape == C.shape == (len(labels), len(labels))
    assert abs(K - K.T).max() < 1e-6 * abs(K).max()
    w = la.eigh(K.toarray(), M.toarray(), eigvals_only=True)
    assert w.min() > 0  # contact springs ground the vehicle; body free
    f = np.sqrt(w) / (2 * np.pi)
    assert 0.5 < f[0] < 3.0  # body bounce/roll, 1-2 Hz (thesis 3.7)


@settings(max_examples=25, deadline=None)
@given(kb=st.floats(1e6, 2e8), zeta=st.floats(0, 1), n=st.integers(5, 40), sl=st.floats(0.5, 1.3),
       speed=st.floats(1, 300))
def test_param_dict_round_trip(kb, zeta, n, sl, speed):
    p = ModelParams(track=TrackParams(kb=kb, zeta_b=zeta, n_sleepers=n, sl=sl), vehicle=vehicle_preset("gm"),
                    run=RunParams(speed_kmh=speed, end_bay=float(n) - 3.5))
    assert from_dict(to_dict(p)) == p
