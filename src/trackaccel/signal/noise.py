"""A record's own noise, measured where the sleeper is at rest (arrays in, arrays out).

A train's pass is a transient between two quiet stretches: before the first axle and after the
last. :func:`find_quiet_spans` finds them from the envelope of the band-passed acceleration;
:func:`measure_noise` measures what the record carries there (RMS, Welch spectrum, its mean
density in the band where the displacement lives, 1-30 Hz, and the displacement that noise
integrates to); :func:`noise_surrogates` makes noise records with that spectrum, for
propagating the noise through an integration method (the record's noise floor and interval).

The detector
------------
The acceleration is band-passed to 4-30 Hz (2nd-order Butterworth, zero phase): the band of the
quasi-static pulse's own acceleration, above the tape's slow drift and below the 50 Hz hum. Its
envelope is the RMS over a sliding window (``win_s``, 50 ms: about 3 degrees of freedom of the
band per window, so pure noise exceeds 4 times its RMS in fewer than 1e-6 of windows). The noise
RMS of the band is found iteratively from the samples not flagged as active (starting from the
quietest tenth of the record), so it holds whether the pass fills most of the record or a small
part of it. Activity is an envelope above ``k`` (4) times the noise RMS; the first axle is the
first active sample, the last axle the last. The deflection basin reaches further than the
detectable acceleration when the noise hides its tail, so each quiet stretch starts a margin
away from the activity: the time the envelope, decaying at the rate measured on its own flank
(the basin's exponential ``exp(-beta |x|)`` at the train's speed; timed on the flank's rise above
the threshold's neighbourhood, where the envelope may idle on a trailing lobe), takes to fall from the
threshold to the at-rest level (``rest_level``, 0.2 % of the envelope's peak), at most 0.3 s.
At 60 km/h through tape noise the Winkler basin's uplift lobe (4 % of the peak, 2-4 m beyond the
axles) has too little acceleration to be seen and can reach into a stretch; its effect on the
peak is part of the route's measured bias. The zero-phase band-pass rings a little either side
of the pass, which makes the stretches conservative;
:func:`trackaccel.signal.baseline.refine_quiet_spans` then tightens them to
where the integrated displacement moves.

References
----------
Milne, D., Le Pen, L., Thompson, D., Powrie, W. (2018), "Automated processing of railway track
deflection signals obtained from velocity and acceleration measurements", Proc IMechE Part F
232(8) (the at-rest datum of track deflection signals, read off the displacement's cumulative
distribution; this module finds the stretches where that datum holds from the acceleration's
envelope instead, and :func:`trackaccel.signal.baseline.refine_quiet_spans` checks them on the
displacement). Welch, P. D. (1967), IEEE Trans. Audio Electroacoust. 15(2) (the spectrum).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import signal as sps

from trackaccel.errors import ParameterError
from trackaccel.heap import release_freed_heap
from trackaccel.signal.fft_inplace import factor_shape, irfft_inplace
from trackaccel.signal.filtfilt_inplace import sosfiltfilt_inplace
from trackaccel.signal.order_stats import quantile
from trackaccel.signal.sliding_mean import uniform_nearest, uniform_nearest_blocks

Span = tuple[int, int]

#: Band of the detector and of the reported noise density [Hz].
DETECT_BAND_HZ = (4.0, 30.0)
DENSITY_BAND_HZ = (1.0, 30.0)
#: Samples per chunk of the hum fit (:func:`band_envelope`): its columns cost a few MB, not
#: copies of the record.
HUM_CHUNK = 1 << 16
#: Samples per block of the detector's in-place band-pass and of its envelope's running mean
#: (2 MB of float64): a long record costs its band-pass and its envelope, not their copies.
BLOCK = 1 << 18


@dataclass(frozen=True)
class QuietSpans:
    """Where the record is quiet.

    before, after : (int, int) or None
        Quiet stretch before the first axle and after the last [samples]; None where the record
        has none of at least ``min_quiet_s``.
    active : (int, int) or None
        First and last active sample (None: no pass found).
    noise_band_rms : float
        RMS of the band-passed acceleration at rest [input units].
    threshold : float
        Envelope level above which the record counts as active.
    rests : tuple of (int, int)
        Stretches inside the pass where the sleeper is at rest again (between bogies or vehicles
        far enough apart), in order, each at least ``min_rest_s`` long after its margins.
    """

    before: Span | None
    after: Span | None
    active: Span | None
    noise_band_rms: float
    threshold: float
    rests: tuple[Span, ...] = ()

    @property
    def both(self) -> bool:
        """True when the record has a quiet stretch on both sides of the pass."""
        return self.before is not None and self.after is not None

    def spans(self) -> list[Span]:
        return [s for s in (self.before, self.after) if s is not None]


def band_envelope(acc: np.ndarray, fs: float, band: tuple[float, float] = DETECT_BAND_HZ,
                  win_s: float = 0.05, hum_hz: float | None = 50.0,
                  hum_rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(band-passed signal, its sliding-RMS envelope over ``win_s``).

    Mains hum (``hum_hz`` and its 2nd and 3rd harmonics) is first fitted over ``hum_rows`` (a
    boolean mask; default the whole record) and removed: the band-pass alone leaves a tenth of it,
    which would set the detector's floor.
    """
    x = np.asarray(acc, dtype=float)
    n = x.size
    lo, hi = band
    if not 0 < lo < hi < fs / 2:
        raise ParameterError(f"band must satisfy 0 < low < high < fs/2, got {band!r}")
    # 2nd order (4th after the forward-backward pass): a sharper band-pass rings longer into the
    # quiet stretches. The ends are extended by a straight line fitted to their first/last tenth
    # of a second, three periods of the low corner long (the filter's start transient dies out
    # before the record): a reflection pivots on one noisy sample (odd) or kinks a slow drift
    # (even), and either rings into the ends of a short record.
    sos = sps.butter(2, [lo, hi], btype="bandpass", fs=fs, output="sos")
    L = int(3 * fs / lo)
    # memory: one buffer (the record, its extensions) filtered in place, and the envelope; every
    # step in blocks with the arithmetic of the whole-array one (the same bits as
    # ``sosfiltfilt(r_[ext, x, ext] - mean, padlen=0)`` and ``sqrt(uniform_filter1d(bp**2))``)
    buf = np.empty(n + 2 * L)
    xs = buf[L:L + n]
    if hum_hz:
        _remove_hum(x, fs, [k * hum_hz for k in (1, 2, 3) if k * hum_hz < fs / 2], hum_rows, out=xs)
    else:
        xs[:] = x
    W = max(8, min(int(0.1 * fs), n // 4))
    for seg, tt, dst in ((xs[:W], -np.arange(L, 0, -1), buf[:L]),
                         (xs[-W:], W - 1 + np.arange(1, L + 1), buf[L + n:])):
        c = np.polyfit(np.arange(W), seg, 1)
        dst[:] = np.polyval(c, tt)
    buf -= xs.mean()
    sosfiltfilt_inplace(sos, buf, block=BLOCK, padlen=0)
    bp = xs
    w = max(1, int(round(win_s * fs)))
    env = uniform_nearest(bp, w, square=True, block=BLOCK)
    np.sqrt(env, out=env)
    return bp, env


def _remove_hum(x: np.ndarray, fs: float, freqs: list[float], rows: np.ndarray | None,
                chunk: int | None = None, out: np.ndarray | None = None) -> np.ndarray:
    """``x`` less the sines and cosines at ``freqs`` fitted by least squares over ``rows`` (a
    boolean mask; default every sample), in ``out`` (default a new array; not ``x``). Normal
    equations accumulated and the fit removed chunk by chunk: memory of one copy of ``x`` however
    long (the columns over a 10-minute record would be six copies)."""
    out = np.empty(x.size) if out is None else out
    if not freqs:
        out[:] = x
        return out
    chunk = HUM_CHUNK if chunk is None else int(chunk)
    mean = float(x.mean())
    k = 2 * len(freqs)
    G = np.zeros((k, k))
    rhs = np.zeros(k)

    def basis(i0: int, i1: int) -> np.ndarray:
        t = np.arange(i0, i1) / fs
        return np.column_stack([f(2 * np.pi * fh * t) for fh in freqs for f in (np.sin, np.cos)])

    mask = None if rows is None else np.asarray(rows, bool)
    for i0 in range(0, x.size, chunk):
        i1 = min(x.size, i0 + chunk)
        H = basis(i0, i1)
        y = x[i0:i1] - mean
        if mask is not None:
            H, y = H[mask[i0:i1]], y[mask[i0:i1]]
        G += H.T @ H
        rhs += H.T @ y
    sc = np.sqrt(np.diag(G))
    sc[sc == 0] = 1.0
    coef = np.linalg.lstsq(G / np.outer(sc, sc), rhs / sc, rcond=None)[0] / sc
    out[:] = x
    for i0 in range(0, x.size, chunk):
        i1 = min(x.size, i0 + chunk)
        out[i0:i1] -= basis(i0, i1) @ coef
    return out


def find_quiet_spans(acc: np.ndarray, fs: float, *, band: tuple[float, float] = DETECT_BAND_HZ,
                     win_s: float = 0.05, k: float = 4.0, margin_s: float | None = None,
                     min_quiet_s: float = 0.05, rest_level: float = 2e-3,
                     min_rest_s: float = 0.05, inner_rest_level: float = 0.02) -> QuietSpans:
    """The quiet stretches before the first axle and after the last (see the module docstring).

    Parameters
    ----------
    acc : ndarray
        Acceleration (any units; volts work as well).
    fs : float [Hz]
    band : (float, float) [Hz]
        Band of the detector.
    win_s : float [s]
        Envelope window.
    k : float
        Activity threshold in units of the band's noise RMS.
    margin_s : float, optional [s]
        Distance from the activity to each quiet stretch; default from the envelope's own
        decay on each flank (see :func:`_flank_margin`).
    min_quiet_s : float [s]
        Shortest stretch that counts as quiet.
    rest_level : float
        Envelope level, relative to its largest value, below which the sleeper counts as at
        rest (2e-3: the basin's displacement decays with the same exponential as its
        acceleration, so the rest of the deflection there is ~0.2 % of its peak).
    min_rest_s : float [s]
        Shortest rest inside the pass that counts (after a margin on each side, measured on its
        own flanks as for the outer stretches): the at-rest datum between bogies or vehicles.
    inner_rest_level : float
        ``rest_level`` of the rests inside the pass (2e-2): a rest there is held by the pieces on
        both sides, and a datum off by 2 % of the peak costs less than the noise an integration
        gathers over the whole pass (its floor is 10-25 % of the peak on a whole vehicle at
        ``quiet-tape``); at 0.2 % the margins close every gap between a vehicle's bogies. Where
        the threshold lies below this level (a 24-bit chain), the gaps are looked for at this
        level itself.

    Returns
    -------
    QuietSpans
    """
    x = np.asarray(acc, dtype=float)
    n = x.size
    if n < int(4 * win_s * fs):
        raise ParameterError(f"record of {n} samples is too short to find quiet stretches in")
    # the hum is fitted away from the pass (the sleeper rings at 50-80 Hz under a bogie: a fit
    # over the whole record would spread that over the quiet stretches as a steady sinusoid)
    # memory (a long record): at most two record-length float arrays at once besides the input;
    # the median's scratch is the first band-pass's buffer (the same order statistic as numpy's
    # own copy), the quantile needs none, and from LEAN_MIN_SAMPLES the masked mean squares are
    # summed in blocks (to rounding; below it numpy's, the same bits)
    bp0, env0 = band_envelope(x, fs, band, win_s, hum_hz=None)
    bp0[:] = env0
    calm = env0 <= 3.0 * np.median(bp0, overwrite_input=True)
    del bp0, env0
    bp, env = band_envelope(x, fs, band, win_s, hum_rows=calm if calm.sum() > x.size // 10 else None)
    del calm
    w = max(1, int(round(win_s * fs)))
    lean = n >= LEAN_MIN_SAMPLES
    quiet = env <= quantile(env, 0.1)  # numpy's quantile without its copy of env
    sigma = math.sqrt(_mean_square(bp, quiet, lean))
    del quiet
    near = np.empty(n, dtype=bool)
    for _ in range(8):
        active = env > k * sigma
        # keep the samples next to activity out of the noise estimate (the envelope's own reach):
        # uniform_filter1d(active, 3 w, mode="nearest") > 0, in blocks
        for a, b, m in uniform_nearest_blocks(active, 3 * w, block=BLOCK):
            np.greater(m, 0, out=near[a:b])
        del active
        rest = ~near
        if rest.sum() < w:
            break
        new = math.sqrt(_mean_square(bp, rest, lean))
        del rest
        if math.isclose(new, sigma, rel_tol=1e-3):
            sigma = new
            break
        sigma = new
    del bp
    if lean:
        release_freed_heap()  # the blocks' pages (a long record: tens of MB under every later peak)
    env_max = float(env.max())
    floor = rest_level * env_max
    thr = max(k * sigma, floor)
    idx = np.flatnonzero(env > thr)
    q_min = int(round(min_quiet_s * fs))
    if idx.size == 0 or env_max == 0:
        return QuietSpans(None, None, None, sigma, thr)
    first, last = int(idx[0]), int(idx[-1])
    if margin_s is None:
        mb = _flank_margin(env[first:], thr, floor, env_max, fs)
        ma = _flank_margin(env[last::-1], thr, floor, env_max, fs)
    else:
        mb = ma = float(margin_s)
    mb, ma = (int(round(max(m, 0.5 * win_s) * fs)) for m in (mb, ma))
    b1 = first - mb
    a0 = last + ma
    before = (0, b1) if b1 >= q_min else None
    after = (a0, n) if n - a0 >= q_min else None
    # a rest inside the pass is where the envelope is below ``inner_rest_level`` of its peak (after
    # the margins); where the noise's threshold lies below that level (a quiet chain), the gaps are
    # looked for at that level itself, not at the threshold: else a 24-bit record would need the
    # sleeper at 0.5 % between its bogies and a tape record at 2 %, and the long records the
    # quietest chains could integrate best would be integrated whole (whole-run digital-24bit:
    # no rest found between a GM's bogies, a 3.6 s integration, noise floor 1 mm)
    in_floor = inner_rest_level * env_max
    in_thr = max(thr, in_floor)
    if in_thr != thr:
        del idx  # (one index array alive at a time: a long record's activity is most of it)
        idx = np.flatnonzero(env > in_thr)
    rests = _interior_rests(env, idx, in_thr, in_floor, env_max, fs, margin_s, win_s,
                            int(round(min_rest_s * fs)))
    return QuietSpans(before, after, (first, last), sigma, thr, rests)


def _mean_square(x: np.ndarray, mask: np.ndarray, lean: bool) -> float:
    """``mean(x[mask] ** 2)``: numpy's (a copy of the selection, squared in place) for a short
    record; for a long one (``lean``) summed in blocks, with no copy (the same to rounding)."""
    if not lean:
        r = x[mask]
        np.square(r, out=r)
        return float(np.mean(r))
    sq, cnt = 0.0, 0
    for a in range(0, x.size, BLOCK):
        r = x[a : a + BLOCK][mask[a : a + BLOCK]]
        sq += float(np.dot(r, r))
        cnt += r.size
    return sq / cnt if cnt else math.nan


def _interior_rests(env: np.ndarray, idx: np.ndarray, thr: float, floor: float, env_max: float, fs: float,
                    margin_s: float | None, win_s: float, min_len: int) -> tuple[Span, ...]:
    """Gaps in the activity ``idx`` (samples above ``thr``) that stay at rest after a margin on
    each side (from that flank's own decay, as :func:`_flank_margin`), at least ``min_len`` long."""
    if idx.size < 2:
        return ()
    jumps = np.flatnonzero(np.diff(idx) > 1)
    out: list[Span] = []
    for j in jumps:
        g0, g1 = int(idx[j]) + 1, int(idx[j + 1])  # the gap: [g0, g1) below the threshold
        if g1 - g0 < min_len:
            continue
        if margin_s is None:
            ml = _flank_margin(env[g0 - 1::-1], thr, floor, env_max, fs)  # the flank before, into its pass
            mr = _flank_margin(env[g1:], thr, floor, env_max, fs)
        else:
            ml = mr = float(margin_s)
        r0 = g0 + int(round(max(ml, 0.5 * win_s) * fs))
        r1 = g1 - int(round(max(mr, 0.5 * win_s) * fs))
        if r1 - r0 >= min_len:
            out.append((r0, r1))
    return tuple(out)


def _flank_margin(env_side: np.ndarray, thr: float, floor: float, env_max: float, fs: float,
                  max_s: float = 0.3) -> float:
    """How far [s] beyond the detection the basin still moves, from the flank's own decay rate.

    ``env_side`` starts at the detected edge and runs into the pass. The envelope rises from the
    threshold to the geometric middle ``sqrt(thr * env_max)`` at an exponential rate gamma (the
    basin's ``beta v``); it falls from ``thr`` to ``floor`` (the at-rest level) outside the
    detection in ``ln(thr / floor) / gamma``. Zero when the threshold is already at rest level.
    """
    if thr <= floor * 1.0001:
        return 0.0
    mid = math.sqrt(thr * env_max)
    above = np.flatnonzero(env_side >= mid)
    if above.size == 0 or above[0] == 0:
        return max_s
    # the rise is timed from the last time the envelope was below the threshold before it reaches
    # ``mid``, not from the detected edge: the edge may sit on a small bump of its own (the basin's
    # trailing uplift lobe plus the noise, at 1-1.3 thresholds) that dips below the threshold again
    # before the main flank rises; timing from the edge measures that bump as a slow decay (site 1,
    # GM at 120 km/h, quiet-tape seed 2: a 165 ms margin, the truth at rest 15 ms past the edge).
    # A flank that rises without dipping (a basin's slow tail at 60 km/h) is timed from the edge.
    below = np.flatnonzero(env_side[: int(above[0])] < thr)
    i_lo = int(below[-1]) + 1 if below.size else 0
    gamma = math.log(mid / thr) / (max(int(above[0]) - i_lo, 1) / fs)
    return float(min(max_s, math.log(thr / floor) / gamma))


@dataclass(frozen=True)
class NoiseEstimate:
    """The noise of a record's quiet stretches.

    rms : float
        RMS about each stretch's mean [input units].
    freq_hz, psd : ndarray
        Welch one-sided power spectral density [units^2/Hz] (linear detrend per segment, Hann).
    density_band : float
        sqrt of the mean PSD over ``band_hz`` [units/sqrt(Hz)].
    band_hz : (float, float)
    n_samples : int
        Quiet samples measured.
    spans : list of (int, int)
    """

    rms: float
    freq_hz: np.ndarray
    psd: np.ndarray
    density_band: float
    band_hz: tuple[float, float]
    n_samples: int
    spans: list[Span]

    def displacement_rms(self, f_lo: float, f_hi: float | None = None) -> float:
        """RMS displacement [units x s^2] the noise integrates to between ``f_lo`` and ``f_hi`` (def. fs/2).

        ``sqrt(int S(f) / (2 pi f)^4 df)``, the PSD held flat below its lowest resolved bin.
        """
        return displacement_rms_from_psd(self.freq_hz, self.psd, f_lo, f_hi)

    def to_json(self, factor: float | None = None) -> dict[str, Any]:
        """The JSON ``noise`` object (input units m/s^2; volts through ``factor`` [m/s^2 per V])."""
        d = {
            "rms_ms2": float(self.rms),
            "rms_v": None if factor is None else float(self.rms / factor),
            "density_1_30_ms2_per_rthz": float(self.density_band),
            "density_1_30_v_per_rthz": None if factor is None else float(self.density_band / factor),
            "density_band_hz": list(self.band_hz),
            "quiet_spans_samples": [list(s) for s in self.spans],
            "quiet_samples": int(self.n_samples),
            "disp_rms_above_1hz_mm": 1e3 * self.displacement_rms(1.0),
            "disp_rms_above_5hz_mm": 1e3 * self.displacement_rms(5.0),
        }
        return d


def measure_noise(acc: np.ndarray, fs: float, spans, *, band_hz: tuple[float, float] = DENSITY_BAND_HZ,
                  nperseg_s: float = 0.25, min_span_s: float = 0.02) -> NoiseEstimate:
    """RMS and Welch spectrum of ``acc`` over the quiet ``spans`` [samples].

    Every span uses the same segment length (``nperseg_s`` or the shortest span, whichever is
    shorter) so the spectra share one frequency grid; they are averaged weighted by their number
    of segments. The band density is the square root of the PSD's mean over ``band_hz`` (at least
    the one bin nearest the band when the segments are too short to resolve it).
    """
    x = np.asarray(acc, dtype=float)
    good = [(int(a), int(b)) for a, b in spans if int(b) - int(a) >= max(8, int(min_span_s * fs))]
    if not good:
        raise ParameterError(f"no quiet stretch of at least {min_span_s} s to measure the noise on")
    for a, b in good:
        if not 0 <= a < b <= x.size:
            raise ParameterError(f"quiet span {a}:{b} lies outside the record (0:{x.size})")
    nper = min(int(round(nperseg_s * fs)), min(b - a for a, b in good))
    sq, cnt, wsum = 0.0, 0, 0.0
    psd_sum: np.ndarray | None = None
    f: np.ndarray | None = None
    for a, b in good:
        seg = x[a:b]
        sq += float(np.sum((seg - seg.mean()) ** 2))
        cnt += seg.size
        f, p = sps.welch(seg, fs=fs, window="hann", nperseg=nper, noverlap=nper // 2, detrend="linear")
        nseg = 1 + max(0, (seg.size - nper) // (nper - nper // 2))
        psd_sum = p * nseg if psd_sum is None else psd_sum + p * nseg
        wsum += nseg
    assert f is not None and psd_sum is not None  # ``good`` holds at least one stretch
    psd = np.asarray(psd_sum / wsum)
    lo, hi = band_hz
    inb = np.asarray((f >= lo) & (f <= hi))
    if not inb.any():
        inb = np.zeros_like(inb)
        inb[int(np.argmin(np.abs(f[1:] - 0.5 * (lo + hi)))) + 1] = True
    dens = float(np.sqrt(np.mean(psd[inb])))
    return NoiseEstimate(rms=math.sqrt(sq / cnt), freq_hz=f, psd=psd, density_band=dens,
                         band_hz=(float(lo), float(hi)), n_samples=cnt, spans=good)


def displacement_rms_from_psd(f: np.ndarray, psd: np.ndarray, f_lo: float, f_hi: float | None = None) -> float:
    """sqrt(int_{f_lo}^{f_hi} S(f) / (2 pi f)^4 df), S held flat below its first non-DC bin."""
    f = np.asarray(f, float)
    psd = np.asarray(psd, float)
    if f_lo <= 0:
        raise ParameterError("f_lo must be > 0 (double integration of noise diverges at 0 Hz)")
    f_hi = float(f[-1]) if f_hi is None else float(f_hi)
    g = np.geomspace(f_lo, f_hi, 512)
    s = np.interp(g, f[1:], psd[1:])  # np.interp holds the end values
    return float(np.sqrt(np.trapezoid(s / (2 * np.pi * g) ** 4, g)))


def psd_on_grid(est: NoiseEstimate, f: np.ndarray, flat_below_hz: float | None = None) -> np.ndarray:
    """The measured PSD interpolated onto frequencies ``f``, held flat beyond its resolved bins.

    Below ``flat_below_hz`` (default the top of the density band, 30 Hz) the band's mean PSD
    stands in: a quiet stretch of a few tenths of a second gives each low bin only a few degrees of
    freedom (a factor of two either way), and the displacement a route makes of noise is
    dominated by exactly those bins; the band mean pools them.
    """
    out = np.interp(f, est.freq_hz[1:], est.psd[1:])
    top = est.band_hz[1] if flat_below_hz is None else float(flat_below_hz)
    if top > 0:
        out = np.where(f <= top, est.density_band**2, out)
    return out


def _surrogate_amplitudes(est: NoiseEstimate, n: int, fs: float, flat_below_hz: float | None,
                          a: int = 0, b: int | None = None) -> np.ndarray:
    """The amplitudes of rfft bins ``a:b`` (default all) of an ``n``-sample surrogate; a block is
    the same numbers as that block of the whole vector (``rfftfreq``'s own arithmetic)."""
    nb = n // 2 + 1
    b = nb if b is None else b
    f = np.arange(a, b) * (1.0 / (n * (1.0 / fs)))  # as numpy.fft.rfftfreq(n, 1 / fs)
    amp = np.sqrt(n * fs * psd_on_grid(est, f, flat_below_hz) / 4.0)
    if a == 0:
        amp[0] = 0.0
    if n % 2 == 0 and b == nb:
        amp[-1] *= math.sqrt(2.0)  # the Nyquist bin is real
    return amp


#: From this many samples on (2^20: a record of 33 s or more at 32 kHz), when the record's
#: half-length factors (:func:`~trackaccel.signal.fft_inplace.factor_shape`), a surrogate is drawn
#: and transformed in its own buffer (:func:`~trackaccel.signal.fft_inplace.irfft_inplace`), and the
#: detector's masked mean squares are summed in blocks: numpy's ``irfft`` holds the spectrum, the
#: output and about two record lengths of scratch (0.6 GB for a 10-minute record). Below it
#: numpy's, so short records keep their bits and their speed (the in-place transform is slower
#: there: CPU per surrogate 3.4x at 40 000 samples, 2.1x at 320 000, 1.4x at 1.92 M; 2026-12-24).
#: Was 2^22 (two minutes) until 2026-12-24.
LEAN_MIN_SAMPLES = 1 << 20


def _skip_normals(rng: np.random.Generator, count: int, chunk: int = 1 << 20) -> None:
    """Advance ``rng`` past ``count`` standard normals (drawn and dropped in bounded chunks: the
    ziggurat consumes a variable number of raw draws, so the stream cannot be jumped)."""
    while count > 0:
        k = min(chunk, count)
        rng.standard_normal(k)
        count -= k


def iter_noise_surrogates(est: NoiseEstimate, n: int, fs: float, count: int, seed: int | np.random.SeedSequence,
                          flat_below_hz: float | None = None) -> Iterator[np.ndarray]:
    """The rows of :func:`noise_surrogates`, bit for bit, one at a time (memory of one record).

    The batch draws every real part first (``count`` x bins), then every imaginary part; here one
    generator walks the real parts and a second one, from the same seed and advanced past them,
    the imaginary parts, so row ``i`` is the batch's row ``i``.
    """
    nb = n // 2 + 1
    seed_v = seed if isinstance(seed, np.random.SeedSequence) else int(seed)
    rng_re = np.random.default_rng(seed_v)
    rng_im = np.random.default_rng(seed_v)
    _skip_normals(rng_im, int(count) * nb)
    if n >= LEAN_MIN_SAMPLES and n % 2 == 0 and factor_shape(n // 2) is not None:
        # a long record: the same draws (in consecutive pieces: the same stream), each piece's
        # amplitudes made when used, the transform in the record's own buffer (to rounding)
        def spectrum(a: int, b: int) -> np.ndarray:
            g = np.empty(b - a, dtype=complex)
            g.real = rng_re.standard_normal(b - a)
            g.imag = rng_im.standard_normal(b - a)
            if b == nb:
                g[-1] = g[-1].real
            g *= _surrogate_amplitudes(est, n, fs, flat_below_hz, a, b)
            return g

        # the pages the work before left in the C heap (the detector's and the route's blocks: a
        # 60 s record's arrays are below glibc's mmap threshold and live there) go back first,
        # not to sit under every surrogate's transform
        release_freed_heap()
        for _ in range(int(count)):
            yield irfft_inplace(np.empty(n), spectrum)
        return
    amp = _surrogate_amplitudes(est, n, fs, flat_below_hz)
    for _ in range(int(count)):
        # filled and scaled in place (the same values as ``amp * (re + 1j im)``): a long record's
        # surrogate costs its spectrum once, not three times
        g = np.empty(nb, dtype=complex)
        g.real = rng_re.standard_normal(nb)
        g.imag = rng_im.standard_normal(nb)
        if n % 2 == 0:
            g[-1] = g[-1].real
        g *= amp
        x = np.fft.irfft(g, n)
        del g  # not kept while the caller uses the record (a long record's spectrum is as large)
        yield x


def noise_surrogates(est: NoiseEstimate, n: int, fs: float, count: int, seed: int | np.random.SeedSequence,
                     flat_below_hz: float | None = None) -> np.ndarray:
    """``count`` Gaussian noise records of ``n`` samples with the measured spectrum (random phases).

    Each Fourier coefficient is ``sqrt(n fs S(f) / 4) (g1 + i g2)`` with g standard normal, so
    ``E[x^2] = int S df``; ``S`` from :func:`psd_on_grid`; the DC bin is zero (an offset is a
    baseline, not noise). Returns an array of shape (count, n): ``count`` x ``n`` x 8 bytes; for a
    long record use :func:`iter_noise_surrogates` (the same rows, one at a time).
    """
    rng = np.random.default_rng(seed)
    amp = _surrogate_amplitudes(est, n, fs, flat_below_hz)
    g = rng.standard_normal((count, amp.size)) + 1j * rng.standard_normal((count, amp.size))
    if n % 2 == 0:
        g[:, -1] = g[:, -1].real
    return np.fft.irfft(amp * g, n, axis=1)


def quantisation_step(x: np.ndarray, max_codes: int = 1 << 20) -> float | None:
    """The digitiser's step in ``x``'s units, or None when the samples are not on a uniform grid.

    The smallest positive difference between distinct sample values is the candidate; it is
    accepted when every value lies within 1e-3 of a step on the grid through the first sample
    (a record of volts times a factor keeps the grid; a resampled or filtered one does not).
    """
    x = np.asarray(x, dtype=float)
    u = np.unique(x)
    if u.size < 2 or u.size > max_codes:
        return None
    step = float(np.min(np.diff(u)))
    if step <= 0 or not math.isfinite(step):
        return None
    k = (u - u[0]) / step
    if np.max(np.abs(k - np.rint(k))) > 1e-3:
        return None
    return step


def iter_quantisation_surrogates(x: np.ndarray, fs: float, step: float, count: int,
                                 seed: int | np.random.SeedSequence, smooth_hz: float = 30.0) -> Iterator[np.ndarray]:
    """The rows of :func:`quantisation_surrogates`, bit for bit, one at a time."""
    rng = np.random.default_rng(seed)
    sos = sps.butter(4, smooth_hz, btype="lowpass", fs=fs, output="sos")
    s = sps.sosfiltfilt(sos, np.asarray(x, dtype=float))
    for _ in range(int(count)):
        u = rng.uniform(0.0, step)
        yield np.rint((s - u) / step) * step + u - s


def quantisation_surrogates(x: np.ndarray, fs: float, step: float, count: int,
                            seed: int | np.random.SeedSequence, smooth_hz: float = 30.0) -> np.ndarray:
    """Realisations of the digitiser's error on this record when it is not dithered by noise.

    Without noise of at least half a step, the rounding error follows the signal (a slow
    staircase, not white noise) and double integration turns it into displacement. The record
    low-passed to ``smooth_hz`` (zero phase) stands in for the signal; it is re-quantised on grids
    shifted by a random fraction of the step, and the error against it is returned, shape
    (count, n) (:func:`iter_quantisation_surrogates`: one at a time).
    """
    return np.array(list(iter_quantisation_surrogates(x, fs, step, count, seed, smooth_hz))).reshape(int(count), -1)
