"""Better displacement methods than the thesis's 15 Hz route (arrays in, arrays out).

The sleeper's deflection under a bogie is one-sided and lasts a few tenths of a second: most of
it lies below 10 Hz and its mean is not zero, so any high-pass takes part of it away. These
methods recover it from the record instead of filtering it out.

``quiet``
    Integration constrained by the record's quiet stretches. The section is cut so that the
    sleeper is at rest at both ends (the listing's windows run from mid vehicle to mid vehicle;
    a whole run starts and ends with no train). The mean acceleration is removed; the sensor's
    own low-frequency roll-off (a Butterworth high-pass of known corner and order, from the
    charge amplifier's data) is undone by its exact inverse filter; the result is integrated
    twice (trapezoid). The unknown initial state of the roll-off (``order`` values), the unknown
    initial velocity and displacement, and the residual offset make the error a polynomial in
    time of degree ``order + 2``, which is fitted to the two quiet stretches (where the true
    displacement is zero) and removed. No high-pass is applied.
``fft-inverse``
    The FFT route with the roll-off undone by a regularised (Tikhonov) inverse
    ``H* / (|H|^2 + lam^2)`` and a low high-pass corner: the frequency-domain counterpart of
    ``quiet`` for records without quiet stretches.

Both are entries of :data:`trackaccel.signal.integrate.METHODS` (which imports this module;
this module imports nothing of it). The model fit, which needs the vehicle/track model, lives
in the estimation layer: :func:`trackaccel.estimate.model_fit.model_fit_displacement`.

References
----------
Thesis 4.9 (the FFT route these improve on) and 4.11 (the model); Tikhonov regularisation of
deconvolution as in e.g. Hansen, *Discrete Inverse Problems* (SIAM 2010), ch. 4.
"""

from __future__ import annotations

import importlib
from typing import Any

import numpy as np
from scipy import signal as sps
from scipy.integrate import cumulative_trapezoid

from trackaccel.errors import ParameterError
from trackaccel.signal.filters import highpass_gain_zero_phase
from trackaccel.signal.window import prepare_section as _prepare
from trackaccel.signal.window import record_section, section_info, section_stages

Window = tuple[int, int] | None


def rolloff_inverse_sos(fs: float, corner_hz: float, order: int) -> np.ndarray:
    """SOS of the exact inverse of the digital Butterworth high-pass ``(order, corner_hz)``.

    The high-pass has ``order`` zeros at z = 1, so the inverse has poles there (integrators):
    stable only over a finite section, where its unknown start state is a polynomial.
    """
    z, p, k = sps.butter(order, corner_hz, btype="highpass", fs=fs, output="zpk")
    return sps.zpk2sos(p, z, 1.0 / k)


def undo_rolloff(acc: np.ndarray, fs: float, corner_hz: float, order: int) -> np.ndarray:
    """Apply the exact inverse of the sensor's roll-off high-pass from rest (see above)."""
    if order <= 0 or corner_hz <= 0:
        return np.asarray(acc, dtype=float).copy()
    return sps.sosfilt(rolloff_inverse_sos(fs, corner_hz, order), acc)


def quiet_integrate(
    acc: np.ndarray,
    fs: float,
    *,
    window: Window = None,
    quiet_s: float = 0.03,
    rolloff_hz: float = 1.0,
    rolloff_order: int = 2,
    poly_degree: int | None = None,
    offset: str = "mean",
    keep_stages: bool = False,
) -> tuple[np.ndarray, dict[str, Any]]:
    """Displacement by double integration constrained to zero over the section's quiet ends.

    Parameters
    ----------
    acc : ndarray [m/s^2]
        Acceleration (positive up).
    fs : float [Hz]
    window : (int, int), optional
        Section [samples] whose first and last ``quiet_s`` seconds the sleeper is at rest in.
        Default the whole record. Outside the section the result is zero.
    quiet_s : float [s]
        Length of each quiet stretch (default 0.03 s: at 130 km/h the nearest axle of a wagon
        at mid vehicle stays > 5 m, i.e. > 6 / beta, from the sleeper over the stretch).
    rolloff_hz : float [Hz]
        Corner of the sensor/charge-amplifier roll-off to undo (0 = leave it).
    rolloff_order : int
        Order of that Butterworth high-pass.
    poly_degree : int, optional
        Degree of the polynomial fitted to the quiet stretches; default 3 (for a 2nd-order
        roll-off: its start state, initial velocity and displacement; without the correction the
        cubic also takes up part of the roll-off's distortion). Two short stretches fix value and slope at each end, so a degree above 3
        is not identifiable (``(t^2 - 1)^2`` vanishes there with its slope).
    offset : {"mean", "none"}
        ``mean``: remove the section's mean acceleration first (needed when the record still
        carries the tape's DC offset). Undoing the roll-off turns any residual offset e into a
        quartic ``e omega^2 t^4 / 24`` that the end constraints cannot see, so the mean (which
        is not exactly the offset under a roll-off) costs about 3 % on a 0.8 s window.
        ``none``: the offset was removed beforehand (e.g. from the quiet stretch before the
        train); then the inverse is exact.
    keep_stages : bool

    Returns
    -------
    disp : ndarray [m]
    info : dict
        ``window``, ``flat`` (the section between the quiet stretches), ``nfft`` None, and the
        RMS of the fitted residual over the quiet stretches ``quiet_rms_m``.

    References
    ----------
    Thesis 4.9 (double integration); the sleeper at rest before and after a bogie, 4.7.
    """
    acc = np.asarray(acc, dtype=float)
    n = acc.size
    start, stop = record_section(n, window)
    q = int(round(quiet_s * fs))
    if q < 2 or 2 * q >= stop - start:
        raise ParameterError(
            f"quiet stretches of {quiet_s} s ({q} samples each) do not fit in the section of "
            f"{stop - start} samples")
    deg = 3 if poly_degree is None else int(poly_degree)
    if not 0 <= deg <= 8:
        raise ParameterError(f"poly_degree must be 0-8, got {deg}")
    if offset not in ("mean", "none"):
        raise ParameterError(f"offset must be 'mean' or 'none', got {offset!r}")
    a = acc[start:stop] - (acc[start:stop].mean() if offset == "mean" else 0.0)
    a_true = undo_rolloff(a, fs, rolloff_hz, rolloff_order) if rolloff_hz else a
    dt = 1.0 / fs
    v = cumulative_trapezoid(a_true, dx=dt, initial=0.0)
    d = cumulative_trapezoid(v, dx=dt, initial=0.0)
    m = stop - start
    tt = (np.arange(m) - m / 2) / (m / 2)  # scaled to [-1, 1] for conditioning
    qi = np.r_[0:q, m - q:m]
    coef = np.polynomial.polynomial.polyfit(tt[qi], d[qi], deg)
    d_fit = d - np.polynomial.polynomial.polyval(tt, coef)
    disp = np.zeros(n)
    disp[start:stop] = d_fit
    info: dict[str, Any] = {"nfft": None, "window": (start, stop), "flat": (start + q, stop - q),
                            "quiet_rms_m": float(np.sqrt(np.mean(d_fit[qi] ** 2))), "poly_degree": deg}
    if keep_stages:
        info["stages"] = {"rolloff_undone": a_true, "raw_displacement": d}
    return disp, info


def fft_inverse_integrate(
    acc: np.ndarray,
    fs: float,
    *,
    window: Window = None,
    taper: int = 2000,
    pad: int = 32000,
    detrend: str = "endpoints",
    rolloff_hz: float = 1.0,
    rolloff_order: int = 2,
    reg: float = 0.05,
    highpass_hz: float = 0.5,
    order: int = 4,
    keep_stages: bool = False,
) -> tuple[np.ndarray, dict[str, Any]]:
    """FFT double integration with the sensor roll-off undone by a regularised inverse.

    The thesis's steps (:func:`~trackaccel.signal.integrate.fft_double_integrate`) with its
    high-pass moved down to ``highpass_hz`` (applied in the frequency domain, exactly zero
    phase) and the spectrum multiplied by ``conj(H) / (|H|^2 + reg^2)``, H the analog
    Butterworth roll-off ``(rolloff_order, rolloff_hz)``.

    Parameters
    ----------
    acc : ndarray [m/s^2]
    fs : float [Hz]
    window, taper, pad, detrend, order
        As in the thesis route (``pad`` longer by default: 1 s each side).
    rolloff_hz : float [Hz]
    rolloff_order : int
    reg : float [-]
        Tikhonov parameter: the inverse gain is capped near ``1 / (2 reg)`` where |H| ~ reg.
    highpass_hz : float [Hz]
        Zero-phase high-pass corner (-6 dB) of the result.

    Returns
    -------
    disp : ndarray [m]
    info : dict
    """
    if reg <= 0:
        raise ParameterError(f"reg must be > 0, got {reg}")
    a1, w, a2, padded, lead, nfft, sec = _prepare(acc, fs, window, taper, pad, detrend)
    spec = np.fft.rfft(padded)
    f = np.fft.rfftfreq(nfft, 1.0 / fs)
    if rolloff_hz > 0 and rolloff_order > 0:
        b, a = sps.butter(rolloff_order, 2 * np.pi * rolloff_hz, btype="highpass", analog=True)
        _, h = sps.freqs(b, a, worN=2 * np.pi * f)
        spec = spec * np.conj(h) / (np.abs(h) ** 2 + reg**2)
    dspec = np.zeros_like(spec)
    dspec[1:] = spec[1:] / (-((2 * np.pi * f[1:]) ** 2))
    if highpass_hz > 0:
        dspec = dspec * highpass_gain_zero_phase(f, highpass_hz, order)
    raw = np.fft.irfft(dspec, nfft)
    disp = raw[lead:lead + a2.size].copy()
    info = section_info(nfft, sec, taper)
    if keep_stages:
        info["stages"] = {**section_stages(a1, w, a2, np.fft.rfft(padded), nfft, fs),
                          "disp_spectrum": np.abs(dspec) / nfft, "raw_displacement": disp}
    return disp, info


def __getattr__(name: str) -> Any:
    """``model_fit_displacement`` moved to :mod:`trackaccel.estimate.model_fit`; this keeps the
    old import working for callers not yet moved (``trackaccel.accuracy``, its tests). Resolved on
    access by name, so the signal layer does not import the estimation layer."""
    if name == "model_fit_displacement":
        return importlib.import_module("trackaccel.estimate.model_fit").model_fit_displacement
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
