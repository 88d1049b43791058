"""Time-domain runs: static start, quasi-static perfect rail, defect depth, step size, reference,
energy balance, direction of travel, outputs."""

import dataclasses

import numpy as np
import pytest

from trackaccel.io.defects import with_defect_file
from trackaccel.io.simulation import write_simulation
from trackaccel.model.defects import make_defect
from trackaccel.model.energy import ballast_energy
from trackaccel.model.params import default_params
from trackaccel.model.problem import build_problem, static_equilibrium
from trackaccel.model.simulate import simulate
from trackaccel.plots.model import plot_simulation

G = 9.81


@pytest.fixture(scope="module")
def base():
    return default_params("aqmh4228")


@pytest.fixture(scope="module")
def site1_run(base):
    return simulate(base.replace(defect__name="site1"), store_every=1)


def _undamped(p):
    return p.replace(track=dataclasses.replace(p.track, zeta_b=0.0, zeta_p=0.0),
                     vehicle=dataclasses.replace(p.vehicle, zeta_s=0.0, zeta_ss=0.0))


def test_static_start_stays_static_for_a_creeping_vehicle(base):
    # 0.36 km/h over 1 mm: a creeping vehicle must follow the static solution at every position;
    # a start away from equilibrium would ring at the P2 / bogie frequencies with ~kN amplitudes.
    p = base.replace(run__speed_kmh=0.36, run__start_bay=8.0, run__end_bay=8.0 + 0.001 / 0.66)
    r = simulate(p, dt=2e-5)
    P = p.vehicle.total_mass * G / 4
    # total wheel load = weight of everything above the rails (frozen body at its static height)
    assert r.contact_force[0].sum() == pytest.approx(4 * P, rel=1e-6)
    prob = build_problem(p, make_defect(p.defect, p.track.spacing, p.track.length))
    u_end, F_end = static_equilibrium(prob, r.t[-1])
    # quasi-static start (static equilibrium + the travelling bowl's velocity): ~1 N of 93 kN left
    assert np.allclose(r.contact_force[-1], F_end, rtol=3e-5)
    assert np.max(np.abs(r.contact_force - r.contact_force[0])) < 5.0
    w_static = u_end[prob.track.rail_w]
    assert np.max(np.abs(r.rail_w[-1] - w_static)) < 1e-3 * np.max(np.abs(w_static))


def test_perfect_rail_stays_at_the_quasi_static_deflection(base):
    r = simulate(base, store_every=1)
    P = base.vehicle.total_mass * G / 4
    after = r.wheel_x[:, 2] > 6 * base.track.spacing  # thesis 3.7: transients gone by bay 6
    # sleeper-passing (46 Hz) parametric excitation and the moving-load amplification
    # (V/Vcr ~ 0.14 -> ~2 %) are the only departures from the static wheel load: 3 %.
    assert np.all(np.abs(r.contact_force[after] / P - 1) < 0.03)
    prob = build_problem(base, make_defect(base.defect, base.track.spacing, base.track.length))
    i = 11
    for frac in (0.3, 0.5, 0.7, 0.9):
        t = frac * r.t[-1]
        u, _ = static_equilibrium(prob, t)
        k = int(np.argmin(np.abs(r.t - t)))
        w_static = u[prob.track.seat[i, 0]]
        w_dyn = r.sleeper_w[k, i, 0]
        # 3 % of the largest static deflection: same budget as above
        assert abs(w_dyn - w_static) < 0.03 * 1.4e-3


def test_deeper_dip_gives_larger_peak_force(base):
    peaks = [simulate(base.replace(defect__name="site1", defect__scale=s), energy=False).peak_contact_force_kn
             for s in (0.0, 0.5, 1.0)]
    assert peaks[0] < peaks[1] < peaks[2]
    assert peaks[0] < 1.1 * base.vehicle.total_mass * G / 4 / 1e3


def test_halving_the_step_changes_nothing_beyond_the_stated_accuracy(base, site1_run):
    half = simulate(base.replace(defect__name="site1"), dt=site1_run.dt / 2, energy=False)
    assert half.peak_contact_force_kn == pytest.approx(site1_run.peak_contact_force_kn, rel=0.005)
    assert half.peak_sleeper_displacement_mm == pytest.approx(site1_run.peak_sleeper_displacement_mm, rel=0.001)
    assert np.allclose(half.ballast_energy, site1_run.ballast_energy, rtol=0.005)


def test_default_agrees_with_the_reference_integrator(base):
    # lead wheelset over the site 1 weld (12.2 bays) with a static start at bay 8.5; RK45 at the
    # thesis's 1e-5 tolerance is within 0.02 % of 1e-7 on this case (benchmarks/bench_model.py).
    p = base.replace(defect__name="site1", run__start_bay=8.5, run__end_bay=10.3)
    ref = simulate(p, method="reference", rtol=1e-5, atol=1e-9, energy=False)
    fast = simulate(p, energy=False)
    assert fast.peak_contact_force_kn > 150  # the impact is inside the window
    assert fast.peak_contact_force_kn == pytest.approx(ref.peak_contact_force_kn, rel=0.005)
    assert fast.peak_sleeper_displacement_mm == pytest.approx(ref.peak_sleeper_displacement_mm, rel=0.005)


# measured relative residuals at a 2e-5 s step (Newmark's default; Zhai's default is ~3.2e-5 s,
# omega_max dt = 0.3, where they are 2.5x larger) (damped, undamped), both falling ~4x per halving
# (second order): Newmark 8e-4, 3e-4; Zhai 2.2e-3, 4.6e-3
BALANCE_BOUND = {"newmark": 1.5e-3, "zhai": 8e-3}


@pytest.mark.parametrize("scheme", ["zhai", "newmark"])
@pytest.mark.parametrize("damped", [False, True])
def test_energy_balance_closes(base, damped, scheme):
    p = base.replace(defect__name="site1")
    p = p if damped else _undamped(p)
    r = simulate(p, dt=2e-5, store_every=1, scheme=scheme)
    r2 = simulate(p, dt=r.dt / 2, store_every=2, scheme=scheme)
    e, e2 = r.energy, r2.energy
    if not damped:
        assert np.max(np.abs(e.dissipated)) == 0.0
    else:
        assert e.dissipated[-1] > 50.0  # about 150 J into all dampers over the run
    assert e.relative_residual() < BALANCE_BOUND[scheme]
    assert e2.relative_residual() < e.relative_residual() / 3


def test_ballast_energy_is_trengs_trapezoid(site1_run):
    seat = site1_run.sleeper_v[:, :, [0, 3]]
    cb = site1_run.params.track.cb_array()
    post = ballast_energy(site1_run.t, seat, cb)
    assert np.allclose(post, site1_run.ballast_energy, rtol=1e-9)
    i = site1_run.report_sleeper
    # the weld's sleeper end dissipates the most; a few joules per bogie (thesis 5.1)
    assert np.argmax(site1_run.ballast_energy[:, 0]) in (i, i + 1)
    assert 1.0 < site1_run.ballast_energy[i, 0] < 50.0


def test_symmetric_defect_gives_the_same_energy_in_both_directions(base, tmp_path):
    f = tmp_path / "sym.csv"
    f.write_text("x_m,depth_m\n-0.4,0\n-0.2,-0.0006\n0.0,-0.001\n0.2,-0.0006\n0.4,0\n", encoding="utf-8")
    # centred on the model's centre station (12 bays): the track is mirror-symmetric about it
    # the profile file is read at the edge, into the parameters
    p = with_defect_file(base.replace(defect__name=str(f), defect__centre_bay=12.0, run__start_bay=2.0, run__end_bay=19.0))
    fw = simulate(p, energy=False)
    rv = simulate(p.replace(run__direction="reverse"), energy=False)
    i = fw.report_sleeper
    assert i == 11
    assert rv.ballast_energy[i] == pytest.approx(fw.ballast_energy[i], rel=1e-6)
    assert np.allclose(rv.ballast_energy[::-1], fw.ballast_energy, rtol=1e-6)
    # and an asymmetric weld is not the same both ways
    q = base.replace(defect__name="site1")
    a = simulate(q, energy=False).ballast_energy[11, 0]
    b = simulate(q.replace(run__direction="reverse"), energy=False).ballast_energy[11, 0]
    assert abs(a - b) > 0.03 * a


def test_result_outputs(site1_run, tmp_path):
    import polars as pl
    import pyarrow.parquet as pq

    df = site1_run.to_polars()
    assert df.height == len(site1_run.t)
    for col in ("t_s", "wheel1_force_n", "railA_w_11", "sleeper_wA_v_11", "pad_A_11", "ballast_B_0"):
        assert col in df.columns
    path = write_simulation(site1_run, tmp_path / "run.parquet")
    back = pl.read_parquet(path)
    assert back.shape == df.shape
    meta = pq.read_schema(path).metadata
    assert b"trackaccel.params" in meta and b"trackaccel.provenance" in meta
    # pad/ballast forces, compression positive: with the bogie between the clamped end and the weld
    # (trailing axle at 5.5 m) the ballast carries the wheel loads plus the track's own weight;
    # 3 % covers the share taken by the clamped rail ends and the small inertial forces
    k = int(np.argmin(np.abs(site1_run.t - (5.5 - site1_run.wheel_x[0, 2]) / site1_run.params.run.speed)))
    total = site1_run.ballast_force[k].sum()
    assert total == pytest.approx(4 * 93185.19 + 23 * 292.6 * G + 2 * 23 * 47 * 0.66 * G, rel=0.03)
    pads = site1_run.pad_force[k].sum()
    assert pads == pytest.approx(4 * 93185.19 + 2 * 23 * 47 * 0.66 * G, rel=0.03)
    fig = plot_simulation(site1_run)
    assert len(fig.axes) == 3


def test_explicit_step_is_capped_by_stability_and_newmark_is_not(base):
    from trackaccel.errors import ModelError

    # a 100x stiffer pad raises the highest frequency ~10x: the explicit step must shrink
    p = base.replace(track__kp=2.5e10, run__start_bay=8.0, run__end_bay=9.0)
    r = simulate(p, energy=False)
    assert r.dt < 0.75 * 2e-5 and np.all(np.isfinite(r.contact_force))
    with pytest.raises(ModelError, match="stability limit"):
        simulate(p, dt=2e-5, energy=False)
    nm = simulate(p, dt=2e-5, energy=False, scheme="newmark")  # implicit: unconditionally stable
    assert nm.peak_contact_force_kn == pytest.approx(r.peak_contact_force_kn, rel=0.02)


def test_zhai_and_newmark_agree(base, site1_run):
    nm = simulate(base.replace(defect__name="site1"), scheme="newmark", energy=False)
    assert site1_run.method == "default-zhai" and nm.method == "default-newmark"
    assert nm.peak_contact_force_kn == pytest.approx(site1_run.peak_contact_force_kn, rel=0.005)
    assert nm.peak_sleeper_displacement_mm == pytest.approx(site1_run.peak_sleeper_displacement_mm, rel=0.001)
    assert np.allclose(nm.ballast_energy, site1_run.ballast_energy, rtol=0.005)
