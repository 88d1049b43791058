"""The explicit (Zhai) scheme's default step: chosen from the highest linearised frequency (Hertz
springs at twice the static wheel load) and the travel per step, and accurate against the RK45
reference."""

import numpy as np
import pytest
import scipy.linalg as la

from trackaccel.errors import ModelError
from trackaccel.model.assembly import contact_matrix
from trackaccel.model.contact import linear_stiffness
from trackaccel.model.defects import make_defect
from trackaccel.model.explicit import omega_max
from trackaccel.model.params import default_params
from trackaccel.model.problem import build_problem
from trackaccel.model.simulate import simulate

# the documented rule (docs/model.md, "Step"): dt = min(0.35 / omega_max, 0.65 mm / V), and
# 0.15 / omega_max when a wheel's force falls below a quarter of the static wheel load
FRACTION = 0.35
TRAVEL = 0.65e-3  # [m]
LIFTOFF_FRACTION = 0.15


def _problem(p):
    return build_problem(p, make_defect(p.defect, p.track.spacing, p.track.length))


def _dense_omega_max(prob, load_factor=2.0):
    """Largest sqrt(eigenvalue) of (K + k_H B^T B, M) by a dense LAPACK solve (independent of the
    power iteration under test)."""
    x = prob.x0 + prob.wheel_off
    B = contact_matrix(prob.track, prob.vehicle, x)
    k = linear_stiffness(load_factor * float(-np.sum(prob.F0)) / 4.0, prob.Ch)
    K = (prob.K + k * (B.T @ B)).toarray()
    lam = la.eigh(K, np.diag(prob.mdiag), eigvals_only=True)
    return float(np.sqrt(lam[-1]))


@pytest.mark.parametrize("vehicle", ["aqmh4228", "br"])
def test_omega_max_is_the_highest_eigenfrequency(vehicle):
    prob = _problem(default_params(vehicle))
    # power iteration with the Rayleigh quotient: (lambda2/lambda1)^(2*150) ~ 1e-10 here, so
    # 1e-4 leaves room for a closer pair of top modes
    assert omega_max(prob) == pytest.approx(_dense_omega_max(prob), rel=1e-4)


def test_default_step_follows_the_highest_frequency():
    # at 40 km/h the frequency bound governs (0.35 / 9.5e3 rad/s = 37 us < 0.65 mm / 11.1 m/s = 58 us)
    p = default_params("aqmh4228", speed_kmh=40.0, start_bay=8.0, end_bay=8.3)
    r = simulate(p, energy=False)
    w = _dense_omega_max(_problem(p))
    # dt = FRACTION / omega_max, shortened to a whole number of steps over the run
    assert r.dt * w <= FRACTION * (1 + 1e-4)
    assert r.dt * w >= FRACTION * (1 - 1e-4) * (1 - 1.0 / r.steps)
    # a 100x stiffer pad raises the highest (rail-on-pad) frequency (3.5x: the rail's bending
    # stiffness takes over): the step follows it
    q = p.replace(track__kp=100 * p.track.kp)
    rq = simulate(q, energy=False)
    wq = _dense_omega_max(_problem(q))
    assert wq > 3 * w
    assert rq.dt * wq == pytest.approx(FRACTION, rel=2.0 / rq.steps + 1e-4)


def test_default_step_limits_the_travel_per_step():
    # at 130 km/h (36.1 m/s) the travel bound governs: 0.65 mm per step, 18 us
    p = default_params("aqmh4228", speed_kmh=130.0, start_bay=8.0, end_bay=9.0)
    r = simulate(p, energy=False)
    V = 130.0 / 3.6
    assert TRAVEL * (1 - 1.0 / r.steps) <= V * r.dt <= TRAVEL * (1 + 1e-9)
    assert r.dt * _dense_omega_max(_problem(p)) < FRACTION


def test_step_is_refined_near_loss_of_contact():
    # the empty wagon at 60 km/h over the site 1 weld: the force falls to ~4 kN of 27 kN
    p = default_params("aqmh4247-empty", speed_kmh=60.0, start_bay=8.5, end_bay=11.3).replace(defect__name="site1")
    r = simulate(p, energy=False)
    P = p.vehicle.total_mass * 9.81 / 4
    assert r.min_contact_force_kn * 1e3 < 0.25 * P
    assert r.provenance["steps"][0]["refined_on_liftoff"] is True
    assert r.dt * _dense_omega_max(_problem(p)) == pytest.approx(LIFTOFF_FRACTION, rel=2.0 / r.steps + 1e-4)
    # a run that stays well in contact is not refined
    q = simulate(p.replace(defect__name="site4"), energy=False)
    assert q.provenance["steps"][0]["refined_on_liftoff"] is False


def test_explicit_dt_override_is_kept():
    p = default_params("aqmh4228", start_bay=8.0, end_bay=9.0)
    r = simulate(p, dt=1.5e-5, energy=False)
    # never lengthened; shortened only to fit a whole number of steps
    assert 1.5e-5 * (1 - 1.0 / r.steps) <= r.dt <= 1.5e-5
    with pytest.raises(ModelError, match="stability limit"):
        simulate(p, dt=1e-4, energy=False)  # omega_max dt ~ 1: above the 0.5 limit


def test_peak_force_error_is_second_order():
    # GM at 130 km/h over the site 1 weld: the case with the largest step error measured
    # (docs/model.md). Against a run at a quarter of the default step, halving the step must cut the
    # error ~4x (second-order scheme); 2.5..6 allows for the parabolic peak refinement's own error.
    p = default_params("gm", speed_kmh=130.0, start_bay=8.5, end_bay=11.3).replace(defect__name="site1")
    r = simulate(p, energy=False)
    half = simulate(p, dt=r.dt / 2, energy=False)
    fine = simulate(p, dt=r.dt / 8, energy=False)
    e1 = r.peak_contact_force_kn - fine.peak_contact_force_kn
    e2 = half.peak_contact_force_kn - fine.peak_contact_force_kn
    assert abs(e1) > 0.0005 * fine.peak_contact_force_kn  # the error is measurable at all
    assert 2.5 < e1 / e2 < 6.0


# Representative subset of the grid (presets x 60-130 km/h x defects; the full grid is
# benchmarks/bench_model.py --grid): the fastest run over the sharpest weld (GM, 130 km/h, site 1),
# the deepest dip, and the two worst cases of a fixed step, both near loss of contact: the empty
# wagon at 60 km/h and the BR track (stiffest system) at 130 km/h, over site 1. Window: trailing axle from bay 8.5 to 11.3, the lead wheelset over the weld at 12.2
# bays (a static start; the defect sleeper's peak is inside). RK45 at 1e-5 (the thesis's ode45
# tolerance) is within 0.02 % of 1e-7 on these peaks, well inside the 0.5 % bound of issue 12.
CASES = [
    ("gm", 130.0, "site1"),
    ("aqmh4228", 95.0, "site2"),
    ("aqmh4247-empty", 60.0, "site1"),
    ("br", 130.0, "site1"),
]


@pytest.mark.slow
@pytest.mark.parametrize("vehicle, speed, defect", CASES)
def test_default_step_is_within_half_a_percent_of_rk45(vehicle, speed, defect):
    p = default_params(vehicle, speed_kmh=speed, start_bay=8.5, end_bay=11.3).replace(defect__name=defect)
    ref = simulate(p, method="reference", rtol=1e-5, atol=1e-9, energy=False)
    fast = simulate(p, energy=False)
    assert fast.method == "default-zhai"
    assert fast.peak_contact_force_kn > 1.1 * p.vehicle.total_mass * 9.81 / 4 / 1e3  # a real impact
    assert fast.peak_contact_force_kn == pytest.approx(ref.peak_contact_force_kn, rel=0.005)
    assert fast.peak_sleeper_displacement_mm == pytest.approx(ref.peak_sleeper_displacement_mm, rel=0.005)
