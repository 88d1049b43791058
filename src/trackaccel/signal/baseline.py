"""Quiet-baseline integration: displacement and velocity at rest in both quiet stretches.

Arrays in, arrays out. A pass of a train is a transient between two stretches where the
sleeper is at rest (before the first axle, after the last). What the record carries besides
the sleeper's motion (the tape's DC offset, its slow drift, mains hum, the sensor's own
low-frequency roll-off) is removed by what must hold there: zero displacement and zero velocity.

The steps (:func:`quiet_baseline_integrate`), on a local section around the pass (the pass and
up to ``context`` of each quiet stretch, so a 10 s record costs what a 1 s one does and a drift
never has to be followed over seconds):

1. **Offset**: the mean of the quiet samples is removed.
2. **Hum**: sines and cosines at the mains frequency and its harmonics are fitted to the quiet
   samples by least squares and removed over the whole section (the hum is stationary; a fit,
   unlike a notch filter, leaves no transient at the ends of a short record).
3. **Roll-off**: the accelerometer/amplifier's high-pass ``sensor_highpass=(corner, order)``
   (digital Butterworth, as the chain model has it) is undone by its exact inverse, causal from
   the section's start. Its ``order`` zeros at z = 1 become integrators, so its unknown start
   state and any residual offset turn into a polynomial in time: absorbed by step 5.
4. **Integration**: trapezoid, once to velocity and once to displacement.
5. **Baseline**: a polynomial in time (Legendre basis on the section, degree ``degree``) is fitted
   to the displacement AND the velocity over the quiet samples (both are zero at rest), jointly,
   and removed. A polynomial of degree ``p`` in displacement is one of degree ``p - 2`` in
   acceleration: with ``p = 7`` it absorbs the offset through the inverse roll-off (a quartic,
   ``c w^2 t^4 / 24`` for a 2nd-order roll-off), the inverse filter's start state, the initial
   velocity and displacement, and a slow drift over the section. Measured on the analytic pulse
   of ``tests/signal/test_baseline.py`` (2 mm, 0.3 s, 0.5 Hz first-order roll-off, 1 m/s^2 drift
   at 0.3 Hz, offset, hum) in records of 0.5-10 s, peak error: degree 5: up to 1.1 %, degree 6:
   0.01 %, degree 7: 0.01 %, degree 3: 3.5-99 % (the old ``quiet`` preset, a cubic on 30 ms
   ends: +6 % at 0.5 s, +1 368 % at 1.25 s, +82 300 % at 10 s). 7 leaves a margin for faster
   drift; the noise floor hardly depends on the degree (white noise of 0.77 m/s^2, 1.25 s record:
   0.073, 0.063, 0.056 mm RMS at degrees 5, 7, 9: it is set by the pass's length). The velocity
   rows carry the information that the sleeper is not moving at rest, which a fit of the
   displacement alone gets only through its slope.
6. **At rest**: the displacement's mean over each quiet stretch is set to zero by a straight line
   through the two (the last small fix of the datum; the velocity rows of step 5 keep it small).

Why this and not the `quiet` method of :mod:`trackaccel.signal.methods_extra`: that one fits a
cubic to 30 ms at each end of a window; two short stretches fix only value and slope at each
end, so a drift (which needs a higher degree) is not identifiable, and a 0.3 Hz drift of 1 mV
costs thousands of percent on a 1.25 s record. Here the quiet stretches are as long as the
record gives (up to ``context``), which makes a degree-7 baseline identifiable; the velocity rows
add the at-rest condition the literature uses.

References
----------
Milne, D., Le Pen, L., Thompson, D., Powrie, W. (2018), "Automated processing of railway track
deflection signals obtained from velocity and acceleration measurements", Proc IMechE Part F
232(8): integration artefacts shift the at-rest datum; they read it off the displacement itself
(its cumulative distribution function). Here the record's quiet stretches are known to be at
rest, so the datum is imposed on them directly, on displacement and velocity, and the
displacement of a first pass tightens the stretches (:func:`refine_quiet_spans`). Boore, D. M. (2001), "Effect of baseline corrections on displacements and response spectra
for several recordings of the 1999 Chi-Chi, Taiwan, earthquake", BSSA 91(5); Boore (2005),
"On pads and filters: processing strong-motion data", BSSA 95(2): fitting the velocity baseline
with low-order polynomials constrained by the pre- and post-event segments; Boore, Stephens and
Joyner (2002), BSSA 92(4) (the same for Hector Mine; choose the correction by the velocity's
behaviour). Wang, R., Schurr, B.,
Milkereit, C., Shao, Z., Jin, M. (2011), "An improved automatic scheme for empirical baseline
correction of digital strong-motion records", BSSA 101(5): displacement at rest after the event
as the criterion of the correction.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy import signal as sps
from scipy.integrate import cumulative_trapezoid

from trackaccel.errors import ParameterError

Span = tuple[int, int]

#: Default degree of the displacement baseline polynomial (see step 5 of the module docstring;
#: chosen on the analytic pulse with drift, docs/accuracy.md "Context-free route").
DEFAULT_DEGREE = 7
#: A plan keeps its bases (hum sines, Legendre polynomials and their derivatives) over the whole
#: section up to this many bytes; beyond it they are made in chunks of :data:`CHUNK` samples when
#: used, so a long record costs a few copies of itself, not 26.
BASIS_BYTES = 64 << 20
CHUNK = 1 << 16


def inverse_highpass_sos(fs: float, corner_hz: float, order: int) -> np.ndarray:
    """SOS of the exact inverse of the digital Butterworth high-pass ``(order, corner_hz)``.

    The high-pass has ``order`` zeros at z = 1; its inverse has poles there (integrators), so it
    is stable only over a finite section, where its unknown start state is a polynomial.
    """
    if not 0 < corner_hz < fs / 2:
        raise ParameterError(f"sensor_highpass corner must lie in (0, fs/2), got {corner_hz}")
    if not 1 <= int(order) <= 8:
        raise ParameterError(f"sensor_highpass order must be 1-8, got {order}")
    z, p, k = sps.butter(int(order), corner_hz, btype="highpass", fs=fs, output="zpk")
    return sps.zpk2sos(p, z, 1.0 / k)


def undo_highpass(acc: np.ndarray, fs: float, sensor_highpass: tuple[float, int] | None) -> np.ndarray:
    """``acc`` with the sensor roll-off undone by its exact inverse (causal, from rest)."""
    a = np.asarray(acc, dtype=float)
    if not sensor_highpass:
        return a.copy()
    hz, order = sensor_highpass
    return sps.sosfilt(inverse_highpass_sos(fs, float(hz), int(order)), a)


def _check_spans(n: int, spans) -> tuple[Span, Span]:
    try:
        (b0, b1), (a0, a1) = ((int(s[0]), int(s[1])) for s in spans)
    except (TypeError, ValueError):
        raise ParameterError(f"quiet spans must be ((start, stop), (start, stop)) samples, got {spans!r}") from None
    if not (0 <= b0 < b1 <= a0 < a1 <= n):
        raise ParameterError(f"quiet spans {b0}:{b1} and {a0}:{a1} must be ordered and lie inside the record (0:{n})")
    return (b0, b1), (a0, a1)


def basis_bytes(m: int, n_hum: int, degree: int) -> int:
    """Bytes of a plan's bases kept over a section of ``m`` samples."""
    return m * (2 * n_hum + 2 * (degree + 1)) * 8


class QuietBaselinePlan:
    """The quiet-baseline integration for one record geometry, ready for many inputs.

    Every step is linear in the acceleration, so the projections (hum fit, baseline fit) are
    computed once; :meth:`apply` runs the steps on one record or on a stack of them (the noise
    surrogates of :mod:`trackaccel.estimate.context_free`). Parameters as
    :func:`quiet_baseline_integrate`.
    """

    def __init__(self, n: int, fs: float, spans: tuple[Span, Span], *,
                 sensor_highpass: tuple[float, int] | None = (1.0, 2), hum_hz: float | None = 50.0,
                 hum_harmonics: int = 5, degree: int = DEFAULT_DEGREE, context_s: float | None = None,
                 velocity_weight: float | None = None, keep_basis: bool | None = None) -> None:
        (b0, b1), (a0, a1) = _check_spans(n, spans)
        deg = int(degree)
        if not 1 <= deg <= 12:
            raise ParameterError(f"baseline degree must be 1-12, got {degree}")
        gap = a0 - b1
        ctx = max(int(0.1 * fs), gap) if context_s is None else int(round(context_s * fs))
        s0, s1 = max(b0, b1 - ctx), min(a1, a0 + ctx)
        m = s1 - s0
        qb, qa = b1 - s0, a0 - s0  # quiet samples of the section: [0, qb) and [qa, m)
        rows = np.r_[0:qb, qa:m]
        if qb < 4 or m - qa < 4 or rows.size < 3 * (deg + 1):
            raise ParameterError(f"quiet stretches of {qb} and {m - qa} samples are too short for a "
                                 f"degree-{deg} baseline")
        self.n, self.fs, self.spans = n, float(fs), ((b0, b1), (a0, a1))
        self.section, self.flat, self.rows, self.qb, self.qa, self.m = (s0, s1), (b1, a0), rows, qb, qa, m
        self.sensor_highpass, self.hum_hz, self.degree = sensor_highpass, hum_hz, deg
        self.inv_sos = (inverse_highpass_sos(fs, float(sensor_highpass[0]), int(sensor_highpass[1]))
                        if sensor_highpass else None)
        dt = 1.0 / fs
        self.dt = dt
        self.hum_freqs = ([k * hum_hz for k in range(1, int(hum_harmonics) + 1) if k * hum_hz < fs / 2]
                          if hum_hz else [])
        self.half = 0.5 * (m - 1) * dt
        # d/dt of each Legendre polynomial in the same basis: column j holds legder(e_j) / half
        self._dmat = np.zeros((deg + 1, deg + 1))
        for j in range(1, deg + 1):
            e = np.zeros(deg + 1)
            e[j] = 1.0
            der = np.polynomial.legendre.legder(e)
            self._dmat[: der.size, j] = der / self.half
        self.tau = (max(gap, 1) * dt / (2 * np.pi)) if velocity_weight is None else float(velocity_weight)
        # the bases over the section: kept whole for a short section, made chunk by chunk for a long
        # one (a 10-minute pass would otherwise hold 26 columns of the record's length)
        self._whole: tuple[np.ndarray | None, np.ndarray, np.ndarray] | None = None
        if keep_basis or (keep_basis is None and basis_bytes(m, len(self.hum_freqs), deg) <= BASIS_BYTES):
            self._whole = self._make_basis(0, m)
        # normal equations over the quiet rows (column-scaled when solved: see _solve)
        nh = 2 * len(self.hum_freqs)
        self._Ghum = np.zeros((nh, nh)) if nh else None
        self._Gbase = np.zeros((deg + 1, deg + 1))
        for i0, i1 in self._row_chunks():
            H, P, dP = self._basis(i0, i1)
            if H is not None and self._Ghum is not None:
                self._Ghum += H.T @ H
            self._Gbase += P.T @ P + self.tau**2 * (dP.T @ dP)
        # at rest: a straight line through the quiet stretches' mean displacement
        tt = self._tt(0, m)
        self.tb, self.ta = float(tt[:qb].mean()), float(tt[qa:].mean())

    # -- bases ---------------------------------------------------------------------------------

    def _tt(self, i0: int, i1: int) -> np.ndarray:
        """Section time mapped to [-1, 1] (the Legendre basis's variable) at samples i0:i1."""
        return -1.0 + 2.0 * np.arange(i0, i1) / max(self.m - 1, 1)

    def _make_basis(self, i0: int, i1: int) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
        H = None
        if self.hum_freqs:
            # harmonics by complex powers of the fundamental's phasor: one exp per sample, not ten
            # sines (the chunked path makes these on every use)
            z1 = np.exp(2j * np.pi * float(self.hum_freqs[0]) * self.dt * np.arange(i0, i1))
            H = np.empty((i1 - i0, 2 * len(self.hum_freqs)))
            z = np.ones_like(z1)
            for j in range(len(self.hum_freqs)):
                z = z * z1
                H[:, 2 * j], H[:, 2 * j + 1] = z.imag, z.real
        tt = self._tt(i0, i1)
        deg = self.degree
        P = np.polynomial.legendre.legvander(tt, deg)
        return H, P, P @ self._dmat

    def _basis(self, i0: int, i1: int) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
        if self._whole is not None:
            H, P, dP = self._whole
            return (None if H is None else H[i0:i1]), P[i0:i1], dP[i0:i1]
        return self._make_basis(i0, i1)

    def _chunks(self, a: int, b: int):
        for i0 in range(a, b, CHUNK):
            yield i0, min(b, i0 + CHUNK)

    def _row_chunks(self):
        yield from self._chunks(0, self.qb)
        yield from self._chunks(self.qa, self.m)

    @staticmethod
    def _solve(G: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        """Least squares from normal equations, column-scaled (the basis columns differ in scale)."""
        sc = np.sqrt(np.diag(G))
        sc[sc == 0] = 1.0
        return np.linalg.solve(G / np.outer(sc, sc), rhs / sc[:, None]) / sc[:, None]

    def apply(self, acc: np.ndarray, keep_stages: bool = False) -> tuple[np.ndarray, dict[str, Any]]:
        """Displacement over the section for ``acc`` of shape (n,) or (k, n); zero outside."""
        a = np.asarray(acc, dtype=float)
        one = a.ndim == 1
        X = np.atleast_2d(a)
        if X.shape[-1] != self.n:
            raise ParameterError(f"record of {X.shape[-1]} samples, plan made for {self.n}")
        s0, s1 = self.section
        rows = self.rows
        y = X[:, s0:s1].copy()
        y -= y[:, rows].mean(axis=1, keepdims=True)
        if self._Ghum is not None:
            rhs_h = np.zeros((self._Ghum.shape[0], y.shape[0]))
            for i0, i1 in self._row_chunks():
                H = self._basis(i0, i1)[0]
                assert H is not None  # hum columns exist whenever _Ghum does
                rhs_h += H.T @ y[:, i0:i1].T
            ch = self._solve(self._Ghum, rhs_h)  # (columns, k)
            for i0, i1 in self._chunks(0, self.m):
                H = self._basis(i0, i1)[0]
                assert H is not None
                y[:, i0:i1] -= (H @ ch).T
        a_true = sps.sosfilt(self.inv_sos, y, axis=1) if self.inv_sos is not None else y
        if not keep_stages and a_true is not y:
            del y
        v = cumulative_trapezoid(a_true, dx=self.dt, axis=1, initial=0.0)
        if not keep_stages:
            del a_true
        d = cumulative_trapezoid(v, dx=self.dt, axis=1, initial=0.0)
        if keep_stages:
            raw_v, raw_d = v.copy(), d.copy()
        rhs = np.zeros((self._Gbase.shape[0], d.shape[0]))
        for i0, i1 in self._row_chunks():
            _, P, dP = self._basis(i0, i1)
            rhs += P.T @ d[:, i0:i1].T + self.tau**2 * (dP.T @ v[:, i0:i1].T)
        coef = self._solve(self._Gbase, rhs)  # (deg + 1, k)
        qb, qa = self.qb, self.qa
        for i0, i1 in self._chunks(0, self.m):
            _, P, dP = self._basis(i0, i1)
            d[:, i0:i1] -= (P @ coef).T
            v[:, i0:i1] -= (dP @ coef).T
        mb, ma = d[:, :qb].mean(axis=1, keepdims=True), d[:, qa:].mean(axis=1, keepdims=True)
        for i0, i1 in self._chunks(0, self.m):
            d[:, i0:i1] -= mb + (ma - mb) * (self._tt(i0, i1) - self.tb) / (self.ta - self.tb)
        disp = np.zeros(X.shape)
        disp[:, s0:s1] = d
        info: dict[str, Any] = {
            "nfft": None, "window": self.section, "flat": self.flat, "degree": self.degree,
            "quiet_spans": [list(s) for s in self.spans],
            "quiet_rms_m": float(np.sqrt(np.mean(d[:, rows] ** 2))),
            "quiet_vel_rms_m_s": float(np.sqrt(np.mean(v[:, rows] ** 2))),
            "sensor_highpass": list(self.sensor_highpass) if self.sensor_highpass else None,
            "hum_hz": self.hum_hz,
        }
        if keep_stages and one:
            info["stages"] = {"offset_hum_removed": y[0], "rolloff_undone": a_true[0], "raw_velocity": raw_v[0],
                              "raw_displacement": raw_d[0], "velocity": v[0]}
        return (disp[0] if one else disp), info


class PiecewiseQuietBaselinePlan:
    """The quiet-baseline integration of a pass that comes to rest between its ends.

    ``spans`` are the quiet stretches in order: before the first axle, every rest inside the
    pass (between bogies or vehicles far enough apart: the at-rest datum of Milne et al. 2018
    between the bogies), after the last axle. Each piece between two neighbouring stretches is
    integrated by its own :class:`QuietBaselinePlan` with the sleeper at rest in both. The noise
    a double integration accumulates grows with the length it runs unconstrained (about as its
    1.5th power for white noise, faster for the tape's low-frequency noise), so splitting a
    1.1 s pass at a rest in its middle cuts the noise floor several times. With two stretches
    (no rest inside) this is :class:`QuietBaselinePlan`. Parameters as
    :func:`quiet_baseline_integrate`.
    """

    def __init__(self, n: int, fs: float, spans, **plan_kw: Any) -> None:
        sp = [(int(a), int(b)) for a, b in spans]
        if len(sp) < 2:
            raise ParameterError(f"a quiet-baseline integration needs at least two quiet stretches, got {len(sp)}")
        for (a0, a1), (b0, b1) in zip(sp, sp[1:], strict=False):
            if not (0 <= a0 < a1 <= b0 < b1 <= n):
                raise ParameterError(f"quiet spans {a0}:{a1} and {b0}:{b1} must be ordered and lie inside the "
                                     f"record (0:{n})")
        self.n, self.fs, self.spans = n, float(fs), tuple(sp)
        plans = [QuietBaselinePlan(n, fs, pair, keep_basis=False, **plan_kw) for pair in zip(sp, sp[1:], strict=False)]
        # the pieces keep their bases only while all of them together fit in BASIS_BYTES
        if sum(basis_bytes(p.m, len(p.hum_freqs), p.degree) for p in plans) <= BASIS_BYTES:
            plans = [QuietBaselinePlan(n, fs, pair, keep_basis=True, **plan_kw) for pair in zip(sp, sp[1:], strict=False)]
        self.plans = plans
        self.section = (self.plans[0].section[0], self.plans[-1].section[1])
        self.flat = (self.plans[0].flat[0], self.plans[-1].flat[1])
        self.degree = self.plans[0].degree

    def apply(self, acc: np.ndarray, keep_stages: bool = False) -> tuple[np.ndarray, dict[str, Any]]:
        """Displacement for ``acc`` of shape (n,) or (k, n): each piece over its own section, the
        pieces' mean where two overlap (an inner rest, where both hold the sleeper at rest); zero
        outside the section. ``keep_stages`` (one record): each piece's stages laid over the whole
        section the same way (the raw integrals restart at each piece's section: a diagnostic)."""
        if len(self.plans) == 1:
            return self.plans[0].apply(acc, keep_stages=keep_stages)
        a = np.asarray(acc, dtype=float)
        disp = np.zeros(np.atleast_2d(a).shape)
        wsum = np.zeros(self.n)
        qrms, vrms, cnt = 0.0, 0.0, 0.0
        stages_one = keep_stages and a.ndim == 1
        stages: dict[str, np.ndarray] = {}
        S0, S1 = self.section
        for i, plan in enumerate(self.plans):
            d, info = plan.apply(a, keep_stages=stages_one)
            d = np.atleast_2d(d)
            (l0, _), (_, r1) = plan.spans
            lo = plan.section[0] if i == 0 else max(l0, plan.section[0])
            hi = plan.section[1] if i == len(self.plans) - 1 else min(r1, plan.section[1])
            disp[:, lo:hi] += d[:, lo:hi]
            wsum[lo:hi] += 1.0
            for k, arr in (info.get("stages") or {}).items():  # each piece's stages over the whole section
                acc_k = stages.setdefault(k, np.zeros(S1 - S0))
                p0 = plan.section[0]
                acc_k[lo - S0:hi - S0] += arr[lo - p0:hi - p0]
            k = plan.rows.size
            qrms += info["quiet_rms_m"] ** 2 * k
            vrms += info["quiet_vel_rms_m_s"] ** 2 * k
            cnt += k
        disp /= np.maximum(wsum, 1.0)
        for arr in stages.values():
            arr /= np.maximum(wsum[S0:S1], 1.0)
        out: dict[str, Any] = {
            "nfft": None, "window": self.section, "flat": self.flat, "degree": self.degree,
            "quiet_spans": [list(x) for x in self.spans], "pieces": len(self.plans),
            "quiet_rms_m": float(np.sqrt(qrms / cnt)), "quiet_vel_rms_m_s": float(np.sqrt(vrms / cnt)),
            "sensor_highpass": list(self.plans[0].sensor_highpass) if self.plans[0].sensor_highpass else None,
            "hum_hz": self.plans[0].hum_hz,
        }
        if stages_one:
            out["stages"] = stages
        return (disp[0] if a.ndim == 1 else disp), out


def quiet_baseline_integrate(
    acc: np.ndarray,
    fs: float,
    spans: tuple[Span, Span],
    *,
    sensor_highpass: tuple[float, int] | None = (1.0, 2),
    hum_hz: float | None = 50.0,
    hum_harmonics: int = 5,
    degree: int = DEFAULT_DEGREE,
    context_s: float | None = None,
    velocity_weight: float | None = None,
    keep_stages: bool = False,
) -> tuple[np.ndarray, dict[str, Any]]:
    """Displacement by double integration with the sleeper at rest in both quiet stretches.

    Parameters
    ----------
    acc : ndarray [m/s^2]
        Calibrated acceleration (positive up), the whole record.
    fs : float [Hz]
    spans : ((int, int), (int, int))
        The quiet stretch before the first axle and after the last [samples], e.g. from
        :func:`trackaccel.signal.noise.find_quiet_spans`.
    sensor_highpass : (float, int) or None
        The sensor/amplifier roll-off to undo: (corner [Hz], Butterworth order); None: none.
    hum_hz : float or None [Hz]
        Mains frequency (50 Hz) whose hum (and ``hum_harmonics`` harmonics) is removed.
    degree : int
        Degree of the baseline polynomial in displacement (default 7, see the module docstring).
    context_s : float, optional [s]
        How much of each quiet stretch next to the pass the section takes. Default: the pass's
        own length, at least 0.1 s, at most what the record has.
    velocity_weight : float, optional [s]
        Weight of the velocity rows against the displacement rows of the fit (a time: velocity x
        weight is a displacement). Default: the pass length / (2 pi).
    keep_stages : bool
        Return the intermediate signals in ``info["stages"]``.

    Returns
    -------
    disp : ndarray [m]
        Displacement over the section, zero outside it (the sleeper at rest).
    info : dict
        ``window`` (section), ``flat`` (the pass between the quiet stretches), ``nfft`` None,
        ``degree``, ``quiet_rms_m`` (displacement RMS left over the quiet samples),
        ``quiet_vel_rms_m_s``.
    """
    acc = np.asarray(acc, dtype=float)
    if acc.ndim != 1:
        raise ParameterError(f"acceleration must be 1-D, got shape {acc.shape}")
    plan = QuietBaselinePlan(acc.size, fs, spans, sensor_highpass=sensor_highpass, hum_hz=hum_hz,
                             hum_harmonics=hum_harmonics, degree=degree, context_s=context_s,
                             velocity_weight=velocity_weight)
    return plan.apply(acc, keep_stages=keep_stages)


def refine_quiet_spans(acc: np.ndarray, fs: float, spans: tuple[Span, Span], *, rest_fraction: float = 5e-3,
                       k: float = 4.0, pad_s: float = 0.02, rests=(), **plan_kw: Any) -> tuple[Span, Span]:
    """Tighten the quiet stretches to where the integrated displacement itself moves.

    The envelope detector of :mod:`trackaccel.signal.noise` is conservative: its band-pass rings
    for a few tenths of a second either side of the pass, and the margins add to it. As Milne et
    al. (2018) read the at-rest datum off the displacement itself, the displacement integrated
    with the detector's stretches marks where the sleeper moves: more than ``rest_fraction`` of its peak
    and more than ``k`` times its RMS over the quiet stretches. The stretches are moved up to
    ``pad_s`` from there, never outwards (the gap only shrinks, so nothing the detector called
    moving is called quiet unless the displacement shows it at rest).

    ``rests``: the rests found inside the pass (:attr:`trackaccel.signal.noise.QuietSpans.rests`,
    in order, between the two stretches). When the whole integration's largest displacement is
    more than twice that of the integration in pieces between them (its noise, not the pass),
    each outer stretch is refined on its own piece alone, integrated between it and its nearest rest as the route integrates it (the stretch
    before on the piece up to the first rest, the stretch after on the piece from the last one),
    with that piece's own peak and noise, and never beyond that rest. Over a whole train (several
    seconds) one integration gathers a noise of the order of the peak itself (and a piece between
    short rests may, too), so a threshold on the whole displacement's largest value found the
    train "at rest" almost anywhere: on a 9 s train at ``quiet-tape`` in a 60 s record the stretch
    after it moved 0.85 s in, onto the last bogies, and in a 30 s record 5.8 s in, leaving 1.8 s
    of the train to integrate (peak 90 mm against 3.6 mm; docs/accuracy.md, "A long record").
    """
    n = np.asarray(acc).size
    (b0, b1), (a0, a1) = _check_spans(n, spans)
    inner = [(int(r[0]), int(r[1])) for r in rests if b1 < int(r[0]) < int(r[1]) < a0]
    whole = _refine_pair(acc, fs, (b0, b1), (a0, a1), rest_fraction, k, pad_s, True, True, plan_kw, keep_peak=True)
    if not inner:
        return whole[:2]
    # the whole integration is read unless its largest displacement is not the pass's but its
    # noise's: more than twice the largest of the integration in pieces (two bogies with a rest
    # between them: about equal, and the whole pass is read as before)
    pieces = PiecewiseQuietBaselinePlan(n, fs, [(b0, b1), *inner, (a0, a1)], **plan_kw).apply(acc)[0]
    if whole[2] <= 2.0 * float(np.max(np.abs(pieces[b1:a0]))):
        return whole[:2]
    del pieces
    (nb0, nb1), _ = _refine_pair(acc, fs, (b0, b1), inner[0], rest_fraction, k, pad_s, True, False, plan_kw)
    _, (na0, na1) = _refine_pair(acc, fs, inner[-1], (a0, a1), rest_fraction, k, pad_s, False, True, plan_kw)
    return (nb0, nb1), (na0, na1)


def _refine_pair(acc, fs, left: Span, right: Span, rest_fraction: float, k: float, pad_s: float,
                 do_left: bool, do_right: bool, plan_kw: dict[str, Any], keep_peak: bool = False):
    """:func:`refine_quiet_spans` of the stretch ``left`` (``do_left``) and/or ``right``
    (``do_right``) of one integration between them; the other is returned unchanged. With
    ``keep_peak`` also the integration's largest displacement over the pass [m] (a third item)."""
    plan = QuietBaselinePlan(np.asarray(acc).size, fs, (left, right), **plan_kw)
    d, info = plan.apply(acc)
    (b0, b1), (a0, a1) = plan.spans
    seg = np.abs(d[b1:a0])
    peak = float(seg.max()) if seg.size else 0.0
    out: tuple[Span, Span] = plan.spans
    if seg.size:
        thr = max(rest_fraction * peak, k * info["quiet_rms_m"])
        moving = np.flatnonzero(seg > thr)
        if moving.size:
            pad = int(round(pad_s * fs))
            nb1 = max(b1, b1 + int(moving[0]) - pad) if do_left else b1
            na0 = min(a0, b1 + int(moving[-1]) + pad) if do_right else a0
            if na0 > nb1:
                out = ((b0, nb1), (na0, a1))
    return (*out, peak) if keep_peak else out
