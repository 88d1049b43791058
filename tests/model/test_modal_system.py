"""Modes of the track + vehicle model (thesis sections 5.3 and 5.5, TREIG4)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import solve_ivp

from trackaccel.errors import ModelError, ParameterError
from trackaccel.model.contact import hertz_constant, hertz_force, linear_stiffness
from trackaccel.model.modal import (
    frequency_vs_sleepers,
    label_modes,
    modal_response,
    modes,
    receptance,
    solve_modes,
    system_matrices,
    track_matrices,
)
from trackaccel.model.params import G, ModelParams, default_params


@pytest.fixture(scope="module")
def res():
    return modes()  # AQMH 4228, 23 sleepers = 24 bays: the thesis's case


def test_default_case_is_the_thesis_case(res) -> None:
    assert res.n_sleepers == 23 and res.n_bays == 24
    assert res.parameters["vehicle"]["name"] == "aqmh4228"
    # 8 DOFs per sleeper station + 11 vehicle + body bounce and roll (free in modal analysis)
    assert len(res.dof_labels) == 8 * 23 + 11 + 2
    assert {"body_w", "body_roll"} <= set(res.dof_labels)
    assert np.all(np.diff(res.frequencies_hz) >= 0)
    assert res.frequencies_hz[0] > 0  # clamped track, no rigid-body mode
    assert len(res.labels) == res.n_modes == len(res.dof_labels)


def test_shapes_are_mass_orthonormal_and_diagonalise_K(res) -> None:
    Phi, M, K = res.shapes, res.M, res.K
    assert np.allclose(Phi.T @ M @ Phi, np.eye(Phi.shape[1]), atol=1e-9)
    lam = (2 * math.pi * res.frequencies_hz) ** 2
    KK = Phi.T @ K @ Phi
    assert np.allclose(np.diag(KK), lam, rtol=1e-8)
    off = KK - np.diag(np.diag(KK))
    assert np.max(np.abs(off)) < 1e-8 * lam.max()


def test_contact_spring_is_hertz_tangent_at_static_load(res) -> None:
    """k_H = dF/dalpha at the static wheel load, checked against a central difference of the
    nonlinear law F = (alpha/C)^(3/2) (step 1e-4 of alpha: truncation ~ 1e-9 relative)."""
    p = default_params()
    C = hertz_constant(p.contact)
    P = p.vehicle.total_mass * G / 4
    alpha0 = C * P ** (2 / 3)
    h = 1e-4 * alpha0
    dF = (hertz_force(alpha0 + h, C) - hertz_force(alpha0 - h, C)) / (2 * h)
    assert res.k_contact == pytest.approx(float(dF), rel=1e-7)
    assert res.k_contact == pytest.approx(linear_stiffness(P, C), rel=1e-12)
    # same order as TREIG4's kh = 1.21e9 N/m
    assert 0.8e9 < res.k_contact < 2.0e9


def test_vehicle_modes_labelled_first(res) -> None:
    first5 = set(res.labels[:5])
    assert first5 == {"body bounce", "body roll", "bogie bounce", "bogie pitch", "bogie roll"}
    # then the wheelsets riding on the track (Appendix 2: "track forced"), then the free track
    assert all(lab.startswith("track forced") for lab in res.labels[5:9])
    # Appendix 2: mode 6 "track forced, symmetric" (all four wheels in phase), 7-9 "asymmetric"
    assert res.labels[5] == "track forced, wheelset bounce"
    assert set(res.labels[6:9]) == {f"track forced, wheelset {k}" for k in ("pitch", "roll", "twist")}
    assert res.labels[9].startswith("track free")
    assert any(lab.startswith("rail pinned-pinned") for lab in res.labels)
    assert any(lab.startswith("sleeper bending") for lab in res.labels)


def _two_mass(m1: float, m2: float, k12: float, k2: float) -> np.ndarray:
    """Frequencies [Hz] of m1 on k12 on m2 on k2 to ground."""
    K = np.array([[k12, -k12], [-k12, k12 + k2]])
    return np.sqrt(scipy.linalg.eigh(K, np.diag([m1, m2]), eigvals_only=True)) / (2 * math.pi)


def test_vehicle_frequencies_against_two_mass_models(res) -> None:
    """Body on secondary springs on the bogie on primary springs, each primary spring in series
    with the Hertz spring and the track's static stiffness under the (four) wheels.

    Body modes: the neglected wheelset and track inertia moves ~1e-4 of the body's, so 1e-4.
    Bogie modes: the two-mass model neglects the wheelsets (2 x 1042 kg moving partly with the
    bogie) and the track mass; 1.5 %. Without the track's flexibility the bogie pitch would be
    2.5 % higher, so the tolerance does test it.
    """
    p = default_params()
    v = p.vehicle
    tm = track_matrices(p.track)
    B = np.array([tm.rail_point(rail, x) for rail, x in zip([0, 1, 0, 1], res.wheel_x, strict=True)])
    flex = B @ np.linalg.solve(tm.K, B.T)  # track deflection under each wheel per unit wheel load
    k_track = 1.0 / flex.sum(axis=1).mean()
    ks = 1.0 / (1.0 / v.ks + 1.0 / res.k_contact + 1.0 / k_track)
    bounce = _two_mass(v.mv, v.mb, 2 * v.kss, 4 * ks)
    roll = _two_mass(v.I_body_roll, v.I_roll, 2 * v.kss * (v.sss / 2) ** 2, 4 * ks * (v.pss / 2) ** 2)
    pitch = math.sqrt(4 * ks * (v.axs / 2) ** 2 / v.I_pitch) / (2 * math.pi)
    f = dict(zip(res.labels[:5], res.frequencies_hz[:5], strict=True))
    assert f["body bounce"] == pytest.approx(bounce[0], rel=1e-4)
    assert f["body roll"] == pytest.approx(roll[0], rel=1e-4)
    assert f["bogie bounce"] == pytest.approx(bounce[1], rel=0.015)
    assert f["bogie roll"] == pytest.approx(roll[1], rel=0.015)
    assert f["bogie pitch"] == pytest.approx(pitch, rel=0.015)
    rigid_pitch = math.sqrt(4 / (1 / v.ks + 1 / res.k_contact) * (v.axs / 2) ** 2 / v.I_pitch) / (2 * math.pi)
    assert abs(f["bogie pitch"] / rigid_pitch - 1) > 0.02


def test_three_piece_bogie_has_sideframe_modes() -> None:
    r = modes(default_params("aqmh4247-21t"), n_modes=40)
    assert {"body bounce", "body roll"} <= set(r.labels[:2])
    r = modes(default_params("aqmh4247-21t"))
    labs = set(r.labels)
    assert {"sideframe bounce, symmetric", "sideframe pitch, symmetric", "sideframe pitch, antisymmetric"} <= labs
    assert not any(lab.startswith("bogie") for lab in labs)
    # sideframes on the 1000 MN/m stand-in for no primary suspension: hundreds of Hz
    f = dict(zip(r.labels, r.frequencies_hz, strict=False))
    assert f["sideframe pitch, symmetric"] > 300.0


def test_frequencies_invariant_to_dof_ordering(res) -> None:
    rng = np.random.default_rng(20261213)
    perm = rng.permutation(res.M.shape[0])
    f2, phi2 = solve_modes(res.K[np.ix_(perm, perm)], res.M[np.ix_(perm, perm)])
    assert f2 == pytest.approx(res.frequencies_hz, rel=1e-9)
    lab2, _, _ = label_modes(phi2, res.M[np.ix_(perm, perm)], [res.dof_labels[i] for i in perm],
                             sleeper_half_length=res.sleeper_half_length)
    # labels of well-separated modes are the same (near-degenerate pairs may swap order)
    assert lab2[:9] == list(res.labels[:9])


def test_convergence_with_number_of_sleepers() -> None:
    """Section 5.3: the frequencies level out as the model grows (thesis: at 24 bays).

    Vehicle modes (1-5) hardly see the model's length (< 0.05 % over 20-28 sleepers); the lowest
    free-track mode falls towards the sleeper-on-ballast resonance with steps that shrink
    monotonically, and the step from 23 to 24 sleepers is below 0.1 %.
    """
    sw = frequency_vs_sleepers(default_params(), range(20, 29), n_modes=11)
    F = sw.frequencies_hz
    assert F.shape == (9, 11)
    assert np.all(np.abs(F[:, :5] / F[4, :5] - 1) < 5e-4)
    step = sw.relative_change()[:, 9]
    assert np.all(np.diff(step) < 0)
    assert step[3] < 1e-3  # 23 -> 24 sleepers
    assert np.all(np.diff(F[:, 9]) < 0)
    df = sw.to_polars()
    assert df.height == 9 * 11 and set(df.columns) >= {"n_sleepers", "n_bays", "mode", "frequency_hz", "label"}


def test_time_domain_free_vibration_matches_modal_superposition(res) -> None:
    """Release the linear undamped model from the static deflection under four 20 kN wheel
    loads and integrate M u'' + K u = 0 with scipy's DOP853 (rtol 1e-10); mode superposition
    with all modes is exact, so the two agree to the integrator's accuracy (1e-6 of the initial
    deflection allows for error growth over ~70 cycles of the fastest modes)."""
    M, K = res.M, res.K
    n = M.shape[0]
    f_ext = np.zeros(n)
    for k in range(1, 5):
        f_ext[res.dof(f"wheel{k}")] = -20e3
    x0 = np.linalg.solve(K, f_ext)
    minv = 1.0 / np.diag(M)
    assert np.allclose(M, np.diag(np.diag(M)))  # lumped masses

    def rhs(t, y):
        return np.concatenate([y[n:], -minv * (K @ y[:n])])

    t_eval = np.linspace(0.0, 0.06, 61)
    sol = solve_ivp(rhs, (0.0, 0.06), np.concatenate([x0, np.zeros(n)]), method="DOP853",
                    rtol=1e-10, atol=1e-14, t_eval=t_eval)
    assert sol.success
    u_modal = modal_response(res, x0, None, t_eval)
    scale = np.max(np.abs(x0))
    assert np.max(np.abs(sol.y[:n] - u_modal)) < 1e-6 * scale
    # and it really moves: the wheel swings through a large part of its initial deflection
    w1 = res.dof("wheel1")
    assert np.ptp(u_modal[w1]) > 0.5 * abs(x0[w1])


def test_modal_sum_equals_undamped_receptance(res) -> None:
    """H(w) = sum_j phi_j(in) phi_j(out) / (w_j^2 - w^2) for the undamped system."""
    p = default_params()
    f = 37.0
    w = 2 * math.pi * f
    i, o = "wheel1", "railA_w[11]"
    H = receptance(p, [f], i, o, component="system", damping=False)[0]
    phi = res.shapes
    wj = 2 * math.pi * res.frequencies_hz
    Hm = np.sum(phi[res.dof(i)] * phi[res.dof(o)] / (wj**2 - w**2))
    assert H.real == pytest.approx(Hm, rel=1e-8)
    assert abs(H.imag) < 1e-12 * abs(H.real)


def test_system_matrices_are_symmetric_and_consistent(res) -> None:
    M, C, K, labels = system_matrices(default_params())
    assert labels == list(res.dof_labels)
    for A in (M, C, K):
        assert np.allclose(A, A.T, rtol=0, atol=1e-9 * np.max(np.abs(A)))
    assert np.array_equal(K, res.K)


def test_n_modes_and_errors() -> None:
    r = modes(n_modes=7)
    assert r.n_modes == 7 and len(r.labels) == 7
    with pytest.raises(ParameterError, match="n_modes"):
        modes(n_modes=0)
    with pytest.raises(ParameterError, match="n_sleepers"):
        modes(n_sleepers=2)
    with pytest.raises(ParameterError, match="n_sleepers"):
        modes(n_sleepers=20.5)
    with pytest.raises(ParameterError, match="ModelParams"):
        modes({"track": {}})
    with pytest.raises(ParameterError, match="wheel_x"):
        modes(wheel_x=[1.0, 2.0])
    with pytest.raises(ParameterError, match="k_contact"):
        modes(k_contact=float("nan"))
    with pytest.raises(ModelError, match="positive definite"):
        solve_modes(np.eye(2), np.diag([1.0, -1.0]))
    with pytest.raises(ModelError, match="symmetric"):
        solve_modes(np.array([[1.0, 2.0], [0.0, 1.0]]), np.eye(2))


def test_short_model_and_result_serialisation() -> None:
    r = modes(n_sleepers=8, n_modes=5)  # the default run window would not fit: pulled back
    d = r.to_dict()
    assert d["n_sleepers"] == 8 and d["n_bays"] == 9
    assert d["frequencies_hz"] == sorted(d["frequencies_hz"]) and len(d["labels"]) == 5
    assert d["provenance"]["steps"][0]["name"] == "modes"
    assert isinstance(r.parameters, dict) and isinstance(ModelParams(), ModelParams)


@pytest.mark.parametrize("kb", [17e6, 35e6])
def test_body_mode_wavelengths_of_section_5_5(kb: float) -> None:
    """Section 5.5: at 110 km/h the body's vertical and roll modes have wavelengths of 30 and 18
    rail bays of 0.66 m. With TREIG4's body roll inertia ``mv sss^2 / 12`` (the listing's
    ``M1(165+32,165+32)=mv*sss^2/12``) the model gives 30.47 and 17.59 bays with TREIG4's
    kb = 17 MN/m and 30.33 and 17.51 with the default 35 MN/m: the thesis's whole-bay figures
    (+-0.5 bay) hold. (At 43 MN/m roll is 17.50 bays, on the rounding edge, so not tested.)
    The default box-shaped roll inertia gives 32 bays: see docs/modal.md."""
    import dataclasses

    p = default_params()
    v = p.vehicle
    p = p.replace(vehicle=dataclasses.replace(v, I_body_roll=v.mv * v.sss**2 / 12), track__kb=kb)
    r = modes(p, n_modes=2)
    f = dict(zip(r.labels, r.frequencies_hz, strict=True))
    speed = 110 / 3.6
    assert abs(speed / f["body bounce"] / 0.66 - 30) < 0.5
    assert abs(speed / f["body roll"] / 0.66 - 18) < 0.5
