"""Quiet-baseline integration (signal.baseline) against an analytic pulse through a distorting chain."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal as sps

from trackaccel.errors import ParameterError
from trackaccel.signal.baseline import (
    QuietBaselinePlan,
    quiet_baseline_integrate,
    refine_quiet_spans,
)
from trackaccel.signal.noise import find_quiet_spans

FS = 32000.0
A = 2e-3  # pulse depth [m]: a sleeper under a bogie
T = 0.3  # pulse length [s]: a bogie at ~100 km/h


def pulse(n, t0):
    """d = -A sin^4(pi (t - t0) / T) on [t0, t0 + T] (C^3: at rest before and after) and its exact d''."""
    t = np.arange(n) / FS
    th = np.pi * (t - t0) / T
    w = np.pi / T
    inside = (t >= t0) & (t <= t0 + T)
    s, c = np.sin(th), np.cos(th)
    d = np.where(inside, -A * s**4, 0.0)
    a = np.where(inside, -4 * A * w**2 * s**2 * (3 * c**2 - s**2), 0.0)
    return t, d, a


def distorted(duration_s, phase=0.7):
    """The pulse through a 0.5 Hz first-order sensor roll-off, plus a 1 mV 0.3 Hz drift (1 m/s^2 at
    the chain's 1000 m/s^2 per amplifier volt), an offset of 5 m/s^2 and 0.5 m/s^2 of 50 Hz hum."""
    n = int(round(duration_s * FS))
    t0 = duration_s / 2 - T / 2
    t, d, a = pulse(n, t0)
    sos = sps.butter(1, 0.5, btype="highpass", fs=FS, output="sos")
    am = sps.sosfilt(sos, a) + 1.0 * np.sin(2 * np.pi * 0.3 * t + phase) + 5.0 + 0.5 * np.sin(2 * np.pi * 50 * t)
    spans = ((0, int(t0 * FS)), (int((t0 + T) * FS) + 1, n))
    return am, d, spans


@pytest.mark.parametrize("duration_s", [0.5, 1.25, 3.0, 10.0])
def test_analytic_pulse_through_rolloff_drift_offset_within_2_percent(duration_s):
    # issue 10's check: 0.5 s to 10 s records, the peak within 2 % (measured: < 0.02 %), and the
    # whole displacement within 2 % of the peak everywhere (measured: < 0.05 %)
    am, d, spans = distorted(duration_s)
    disp, info = quiet_baseline_integrate(am, FS, spans, sensor_highpass=(0.5, 1))
    assert -disp.min() == pytest.approx(A, rel=0.02)
    assert np.max(np.abs(disp - d)) < 0.02 * A
    assert info["window"][0] >= 0 and info["window"][1] <= am.size


def test_detected_and_refined_spans_do_as_well_as_given_ones():
    # with white noise of 0.03 m/s^2 on top: the detector's stretches (conservative: its band-pass
    # rings ~0.2 s either side) give the peak within 2 %; refined to where the first displacement
    # moves they lie within 0.15 s of the pulse and still give it within 2 % (measured 1 % and 0.03 %)
    am, d, (given_b, given_a) = distorted(1.25, phase=2.0)
    am = am + np.random.default_rng(1).normal(0, 0.03, am.size)
    qs = find_quiet_spans(am, FS)
    assert qs.both
    assert qs.before[1] <= given_b[1] and qs.after[0] >= given_a[0]
    disp, _ = quiet_baseline_integrate(am, FS, (qs.before, qs.after), sensor_highpass=(0.5, 1))
    assert -disp.min() == pytest.approx(A, rel=0.02)
    rb, ra = refine_quiet_spans(am, FS, (qs.before, qs.after), sensor_highpass=(0.5, 1))
    assert given_b[1] - 0.15 * FS <= rb[1] <= given_b[1] + 0.01 * FS
    assert given_a[0] - 0.01 * FS <= ra[0] <= given_a[0] + 0.15 * FS
    disp, _ = quiet_baseline_integrate(am, FS, (rb, ra), sensor_highpass=(0.5, 1))
    assert -disp.min() == pytest.approx(A, rel=0.02)


def test_a_cubic_baseline_cannot_absorb_the_drift():
    # the contrast that motivates the degree: the same steps with a cubic baseline (what the old
    # `quiet` preset fits) miss the 1.25 s pulse by far more than 2 % (measured: +99 %)
    am, d, spans = distorted(1.25)
    disp, _ = quiet_baseline_integrate(am, FS, spans, sensor_highpass=(0.5, 1), degree=3)
    assert abs(-disp.min() - A) > 0.05 * A


def test_without_undoing_the_rolloff_the_pulse_is_distorted():
    # the roll-off inverse is doing work: leaving it in costs more than the 2 % bound
    am, d, spans = distorted(3.0)
    disp, _ = quiet_baseline_integrate(am, FS, spans, sensor_highpass=None)
    assert np.max(np.abs(disp - d)) > 0.02 * A


def test_plan_is_linear_and_batches():
    am, d, spans = distorted(1.25)
    plan = QuietBaselinePlan(am.size, FS, spans, sensor_highpass=(0.5, 1))
    noise = np.random.default_rng(4).normal(0, 0.1, (3, am.size))
    both, _ = plan.apply(am[None, :] + noise)
    one, _ = plan.apply(am)
    each, _ = plan.apply(noise)
    assert np.allclose(both, one[None, :] + each, atol=1e-12)


def test_bad_spans_are_refused():
    am, _, _ = distorted(1.25)
    with pytest.raises(ParameterError, match="ordered"):
        quiet_baseline_integrate(am, FS, ((30000, 40000), (0, 1000)))
    with pytest.raises(ParameterError, match="too short"):
        quiet_baseline_integrate(am, FS, ((0, 3), (39990, 40000)))


def test_chunked_bases_give_the_same_displacement():
    import trackaccel.signal.baseline as bl

    # a long section's bases are made chunk by chunk (bounded memory); the answer must be the
    # whole-basis one to rounding (normal equations summed in another order: 1e-9 relative)
    am, _, spans = distorted(1.25)
    d0, _ = QuietBaselinePlan(am.size, FS, spans, sensor_highpass=(0.5, 1), keep_basis=True).apply(am)
    old = bl.CHUNK
    try:
        bl.CHUNK = 999
        d1, _ = QuietBaselinePlan(am.size, FS, spans, sensor_highpass=(0.5, 1), keep_basis=False).apply(am)
    finally:
        bl.CHUNK = old
    assert np.max(np.abs(d1 - d0)) < 1e-9 * np.max(np.abs(d0))


def test_piecewise_plan_holds_the_rest_between_two_pulses():
    from trackaccel.signal.baseline import PiecewiseQuietBaselinePlan

    # two analytic pulses with 0.5 s of rest between them, through the roll-off, drift, offset
    # and hum of ``distorted``; the rest in the middle held as a third quiet stretch
    n = int(2.0 * FS)
    t0a, t0b = 0.3, 1.1
    t, _, aa = pulse(n, t0a)
    _, _, ab = pulse(n, t0b)
    a = aa + ab
    sos = sps.butter(1, 0.5, btype="highpass", fs=FS, output="sos")
    am = sps.sosfilt(sos, a) + 1.0 * np.sin(2 * np.pi * 0.3 * t + 0.7) + 5.0 + 0.5 * np.sin(2 * np.pi * 50 * t)
    before, rest, after = (0, int(t0a * FS)), (int((t0a + T) * FS) + 1, int(t0b * FS)), (int((t0b + T) * FS) + 1, n)
    kw = dict(sensor_highpass=(0.5, 1))
    dp, info = PiecewiseQuietBaselinePlan(n, FS, [before, rest, after], **kw).apply(am)
    assert info["pieces"] == 2
    # exact model, no noise: each pulse to 2 % (the bound; measured 0.01 %)
    for t0 in (t0a, t0b):
        i0, i1 = int(t0 * FS), int((t0 + T) * FS)
        assert -dp[i0:i1].min() == pytest.approx(A, rel=0.02)
    # white noise alone: the pieces accumulate less of it than one integration over the whole
    # pass (the noise a double integration gathers grows with the unconstrained length, ~L^1.5;
    # two halves of 0.8 s against 1.4 s: about half; 0.8 bounds it)
    rng = np.random.default_rng(8)
    nz = rng.normal(0.0, 0.5, (6, n))
    one = QuietBaselinePlan(n, FS, (before, after), **kw).apply(nz)[0]
    two = PiecewiseQuietBaselinePlan(n, FS, [before, rest, after], **kw).apply(nz)[0]
    f0, f1 = before[1], after[0]
    assert np.sqrt(np.mean(two[:, f0:f1] ** 2)) < 0.8 * np.sqrt(np.mean(one[:, f0:f1] ** 2))


def test_outer_stretches_are_refined_on_their_own_pieces_between_the_rests():
    # three analytic pulses with 0.5 s rests between them (given, as the detector finds them) and
    # a burst of acceleration noise in the middle piece only, 3000 times the rest of the record's
    # (a piece whose noise rivals its peak: a locomotive's pair of bogies with no rest between).
    # Refined with the rests, each outer stretch is read off its own piece: it ends where the
    # first pulse passes 0.5 % of its peak less the 20 ms pad (26 ms - 20 ms after the pulse
    # starts, by the sin^4 shape), i.e. within 10 ms of the pulse, and never beyond the nearest
    # rest (measured 6.9 ms before / 6.8 ms after). Read off one integration of the whole pass,
    # the burst's displacement set the threshold and the stretches stayed 54 ms and 177 ms away
    # (on a train at quiet-tape the same thing cut the stretch after it 5.8 s into the train).
    n = int(4.0 * FS)
    t0s = (0.8, 1.6, 2.4)
    a = np.zeros(n)
    for t0 in t0s:
        t, _, ai = pulse(n, t0)
        a += ai
    burst = (t > 1.6) & (t < 1.9)
    a = a + np.where(burst, 30.0, 0.01) * np.random.default_rng(5).standard_normal(n)
    am = sps.sosfilt(sps.butter(2, 1.0, btype="highpass", fs=FS, output="sos"), a) + 5.0
    before, after = (0, int(0.6 * FS)), (int(2.9 * FS), n)
    rests = [(int(1.15 * FS), int(1.55 * FS)), (int(1.95 * FS), int(2.35 * FS))]
    kw = dict(sensor_highpass=(1.0, 2), hum_hz=None, degree=7)
    (b0, b1), (a0, a1) = refine_quiet_spans(am, FS, (before, after), rests=rests, **kw)
    assert (b0, a1) == (0, n)
    assert abs(b1 / FS - t0s[0]) < 0.01
    assert abs(a0 / FS - (t0s[-1] + T)) < 0.01
    assert b1 < rests[0][0] and a0 > rests[-1][1]
    # without the rests: one integration over the pass, the stretches far from the pulses
    (_, c1), (c0, _) = refine_quiet_spans(am, FS, (before, after), **kw)
    assert abs(c1 / FS - t0s[0]) > 0.03 or abs(c0 / FS - (t0s[-1] + T)) > 0.03
