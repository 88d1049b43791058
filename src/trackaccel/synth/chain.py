"""The measurement chain of the 1990 field trials, as a model on arrays with explicit seeds.

acceleration [m/s^2] -> piezo accelerometer + charge amplifier (sensitivity, low-frequency
roll-off) -> amplifier output [V] -> FM instrumentation tape (band limit, wow and flutter as a
time-base error AND as the FM speed-error voltage, carrier noise, slow drift, DC offset, gain)
-> mains hum -> 12-bit digitiser at 32 kHz (full-scale range, clipping, quantisation) -> volts.

Every parameter is a field of the frozen :class:`ChainParams`; its docstring justifies the value.
Every random component draws from its own child of one ``numpy.random.default_rng(seed)`` so a
seed gives the same record bit for bit, and switching one component off does not change the
others' noise.

The calibration tone (thesis 4.8) is injected at the amplifier OUTPUT (the amplifier "transmits a
+/-1.414 V signal ... recorded onto the analogue tape"), so it passes the tape and digitiser but
not the sensor roll-off. Its true calibration factor is :func:`true_factor`.

References
----------
Thesis sections 4.4 (instrumentation), 4.7 (digitisation at 32 000 Hz), 4.8 (calibration, Table
4.2). Solomon, O. M. (1982), "A nonmystical treatment of tape speed compensation for frequency
modulated signals", Proc. Int. Telemetering Conf. (flutter of an FM recorder appears as an
additive error proportional to centre-frequency/deviation times the flutter). IRIG 106 wideband
FM recording (+/-40 % deviation). See ``docs/synth.md`` for the choice of every value.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import signal as sps

from trackaccel.errors import ParameterError

#: Peak of the calibration tone at the amplifier output [V] (1 V RMS; thesis 4.8).
TONE_PEAK_V = 1.414


@dataclass(frozen=True)
class ChainParams:
    """Parameters of the sensor / amplifier / tape / digitiser chain.

    Attributes
    ----------
    fs_hz : float [Hz]
        Digitiser sample rate: 32 000 Hz (thesis 4.7).
    amp_units_per_volt : float [m/s^2 per V]
        Amplifier output scaling: 1 V at the amplifier output is 1000 m/s^2 times the
        accelerometer factor (the "amplification factor (x 1000)" of the calibration formula,
        thesis 4.8).
    accelerometer_factor : float [-]
        Manufacturer's accelerometer factor, 0.9987 for every day of Table 4.2.
    rolloff_hz : float [Hz]
        Low-frequency corner (-3 dB) of the piezo accelerometer + charge amplifier. Charge
        amplifiers of the period (e.g. B&K 2635: selectable 0.2 / 2 Hz lower limits; Kistler 5007
        "long"/"short" time constants) put it between 0.2 and 2 Hz; 1 Hz is the middle of the range
        a field set-up with 300 m of cable would use (a short time constant keeps the output from
        wandering). It is the one linear distortion that integration methods must undo.
    rolloff_order : int [-]
        Order of that high-pass (Butterworth). 2: one pole from the charge amplifier's feedback
        RC and one from its AC-coupled output stage (each charge amplifier stage rolls off at 6 dB
        per octave).
    amp_lowpass_hz : float [Hz]
        Upper limit of the charge amplifier (2nd-order Butterworth low-pass); 10 kHz, typical
        "upper frequency limit" setting. The tape band limit below it dominates.
    tape_gain : float [-]
        Record-to-replay gain of the tape channel. Table 4.2 shows the +/-1.414 V tone replayed with
        a peak-to-peak difference of 1.463 V (R67): gain 1.463 / 2.828 = 0.517.
    tape_offset_v : float [V]
        DC offset of the replayed signal: Table 4.2's peaks are asymmetric about zero by
        (0.6925 - 0.7705) / 2 = -0.039 V (R67).
    tape_bandwidth_hz : float [Hz]
        FM record/replay band limit: DC to 5 kHz (IRIG wideband group at 15 in/s / 38 cm/s, the
        usual speed for vibration work on eight-track instrumentation recorders of the period,
        e.g. Racal Store 7, TEAC XR-series, HP 3968A). FM recording is DC-coupled: the tape adds
        no low-frequency roll-off of its own.
    tape_lowpass_order : int [-]
        Order of the replay low-pass (Butterworth, causal).
    tape_snr_db : float [dB]
        Wideband signal-to-noise ratio of the tape channel re a 1 V RMS full-deviation sine, in
        the tape band: 45 dB (FM instrumentation recorders quote 40-50 dB at 15 in/s). This is
        the carrier/electronics noise; flutter noise is added separately (``flutter_pp``).
    tape_noise_spectrum : {"white", "triangular"}
        Shape of the carrier noise in the replayed band. FM demodulation of noise on the carrier
        gives a noise voltage density rising with frequency ("triangular"); ``white`` is the
        conservative choice and the default, so the low-frequency band, where the displacement
        lives, is not flattered.
    flutter_pp : float [-]
        Cumulative wow and flutter, peak to peak, as a fraction of tape speed: 0.3 % p-p
        (instrumentation recorders quote 0.2-0.5 % p-p at 15 in/s over a 0.2 Hz-5 kHz band;
        field machines sit at the upper end). Modelled as Gaussian with p-p = 6 sigma.
    flutter_band_hz : tuple of float [Hz]
        Band of the speed fluctuation (flat spectrum inside): 0.5 Hz (capstan servo hunting, reel
        eccentricity) to 300 Hz (capstan and idler rotation; the band of mechanical flutter
        meters).
    fm_deviation : float [-]
        Full-scale carrier deviation of the FM channel: +/-40 % (IRIG wideband). A speed error d
        shifts the carrier by d and reads as an additive error of (d / deviation) x the full-scale
        peak (Solomon 1982): the dominant low-frequency noise of FM tape.
    full_scale_peak_v : float [V]
        Tape input level at full deviation: 1.414 V peak (1 V RMS, the calibration tone's level).
    tape_speed_compensation_db : float [dB]
        Reduction of the FM speed-error voltage by a tape-speed-compensation (reference-track)
        channel. 0 dB: the thesis does not mention one on its two data channels.
    drift_rms_v : float [V]
        Slow drift of the replayed DC level (band below ``drift_corner_hz``), RMS over a record,
        at the amplifier-output scale. 1 mV (0.07 % of full scale): FM recorders quote DC drift of
        about +/-0.5 % of full scale over hours; over seconds it is far less.
    drift_corner_hz : float [Hz]
        Upper frequency of the drift (flat spectrum from 0 to this).
    hum_v : float [V]
        50 Hz mains hum at the amplifier output, amplitude: 0.5 mV (-69 dB re full scale), the
        level a 300 m unbalanced cable run to the amplifiers (thesis 4.4) picks up with care.
    hum_hz : float [Hz]
        Mains frequency, 50 Hz (South Australia).
    hum_harmonics : tuple of float [-]
        Relative amplitudes of the 2nd, 3rd, 4th, 5th ... harmonics (ground loops and rectifier
        loads give mostly odd harmonics): 0.05, 0.3, 0.02, 0.1.
    adc_bits : int [-]
        Digitiser resolution: 12 bits (PC data-acquisition boards of 1990 used by CTRAN).
    adc_full_scale_v : float [V]
        Digitiser input range +/- this: 1.25 V (a +/-10 V board at gain 8, e.g. the Data
        Translation DT2821 series). The replayed tone (+/-0.77 V) fits with 4 dB headroom;
        an acceleration above about 1.25 V x 1930 m/s^2/V = 2400 m/s^2 clips.
    sensor_noise_density : float [m/s^2 per sqrt(Hz)]
        Self-noise of the accelerometer, white from DC to Nyquist, added to the true
        acceleration before the roll-off (so the roll-off and band limits shape it as they shape
        the signal). 0 for the 1990 chain (its charge amplifier's noise is far below the tape's);
        ``digital-24bit``: 80 ug/sqrt(Hz) = 7.8e-4 m/s^2/sqrt(Hz), the ADXL356 MEMS datasheet's
        noise density (the noisier of the sensor types a modern sleeper logger uses).
    adc_noise_rms_v : float [V]
        Input-referred noise of the digitiser, white from DC to Nyquist, RMS over that band. 0 for
        the 12-bit board (its quantisation step dominates); ``digital-24bit``: 20 uV, a 24-bit
        delta-sigma input of +/-5 V at 105 dB dynamic range (practical 24-bit systems reach
        100-115 dB, not the 144 dB of the word length).

    The last two fields are left out of :meth:`to_dict` while they are 0, so the provenance (and
    its hash) of a 1990-chain record is what it was before they existed.
    """

    fs_hz: float = 32000.0
    amp_units_per_volt: float = 1000.0
    accelerometer_factor: float = 0.9987
    rolloff_hz: float = 1.0
    rolloff_order: int = 2
    amp_lowpass_hz: float = 10000.0
    tape_gain: float = 1.463 / 2.828
    tape_offset_v: float = -0.039
    tape_bandwidth_hz: float = 5000.0
    tape_lowpass_order: int = 4
    tape_snr_db: float = 45.0
    tape_noise_spectrum: str = "white"
    flutter_pp: float = 0.003
    flutter_band_hz: tuple[float, float] = (0.5, 300.0)
    fm_deviation: float = 0.40
    full_scale_peak_v: float = TONE_PEAK_V
    tape_speed_compensation_db: float = 0.0
    drift_rms_v: float = 1.0e-3
    drift_corner_hz: float = 0.2
    hum_v: float = 0.5e-3
    hum_hz: float = 50.0
    hum_harmonics: tuple[float, ...] = (0.05, 0.3, 0.02, 0.1)
    adc_bits: int = 12
    adc_full_scale_v: float = 1.25
    sensor_noise_density: float = 0.0
    adc_noise_rms_v: float = 0.0

    def __post_init__(self) -> None:
        pos = ("fs_hz", "amp_units_per_volt", "accelerometer_factor", "rolloff_hz", "amp_lowpass_hz",
               "tape_gain", "tape_bandwidth_hz", "fm_deviation", "full_scale_peak_v", "hum_hz",
               "adc_full_scale_v", "drift_corner_hz")
        for name in pos:
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or v <= 0:
                raise ParameterError(f"chain.{name}: must be a positive finite number, got {v!r}")
        for name in ("flutter_pp", "drift_rms_v", "hum_v", "tape_speed_compensation_db", "sensor_noise_density",
                     "adc_noise_rms_v"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ParameterError(f"chain.{name}: must be >= 0 and finite, got {v!r}")
        if not math.isfinite(self.tape_offset_v):
            raise ParameterError("chain.tape_offset_v: must be finite")
        if not (isinstance(self.tape_snr_db, (int, float)) and (self.tape_snr_db > 0)):
            raise ParameterError(f"chain.tape_snr_db: must be > 0 dB (inf = no noise), got {self.tape_snr_db!r}")
        for name in ("rolloff_order", "tape_lowpass_order", "adc_bits"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or not 1 <= v <= 24:
                raise ParameterError(f"chain.{name}: must be an integer 1-24, got {v!r}")
        if self.tape_noise_spectrum not in ("white", "triangular"):
            raise ParameterError(f"chain.tape_noise_spectrum: 'white' or 'triangular', got {self.tape_noise_spectrum!r}")
        lo, hi = self.flutter_band_hz
        if not 0 < lo < hi:
            raise ParameterError(f"chain.flutter_band_hz: need 0 < low < high, got {self.flutter_band_hz!r}")
        nyq = self.fs_hz / 2
        for name in ("amp_lowpass_hz", "tape_bandwidth_hz"):
            if getattr(self, name) >= nyq:
                raise ParameterError(f"chain.{name}: must be below Nyquist ({nyq:g} Hz)")
        if hi >= nyq or self.rolloff_hz >= nyq:
            raise ParameterError("chain: flutter band and roll-off must lie below Nyquist")

    # -- derived ---------------------------------------------------------------------------
    @property
    def true_factor(self) -> float:
        """True conversion from digitised volts to acceleration [m/s^2 per V]."""
        return true_factor(self)

    @property
    def lsb_v(self) -> float:
        """Quantisation step of the digitiser [V]."""
        return 2.0 * self.adc_full_scale_v / 2**self.adc_bits

    def replace(self, **changes: Any) -> ChainParams:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        for k in _OMIT_WHEN_ZERO:
            if d[k] == 0:
                del d[k]
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ChainParams:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ParameterError(f"chain: unknown parameter(s) {', '.join(sorted(unknown))}")
        kw: dict[str, Any] = {k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()}
        return cls(**kw)


#: Fields that :meth:`ChainParams.to_dict` leaves out while they are 0 (added after the committed
#: recordings were made; their provenance must not change).
_OMIT_WHEN_ZERO = ("sensor_noise_density", "adc_noise_rms_v")

#: g [m/s^2] (the sensor datasheets quote noise in ug/sqrt(Hz) and sensitivity in mV/g).
G_N = 9.80665

_DIGITAL_24BIT = dict(
    # a modern digital chain: ADXL356-class MEMS accelerometer on the +/-40 g range (20 mV/g,
    # 80 ug/sqrt(Hz)) into a +/-5 V, 24-bit delta-sigma input at 105 dB dynamic range; a
    # battery logger beside the sleeper: no tape, no cable run, no mains loop, no drift over
    # seconds (the MEMS offset drifts with temperature over minutes). The roll-off stays the
    # 1990 chain's 1 Hz, 2nd order (an IEPE input's is a 1st-order 0.1 or 1 Hz high-pass), so
    # the levels differ in noise only.
    amp_units_per_volt=G_N / 0.020, accelerometer_factor=1.0, tape_gain=1.0, tape_offset_v=0.0,
    tape_snr_db=math.inf, flutter_pp=0.0, drift_rms_v=0.0, hum_v=0.0, adc_bits=24,
    adc_full_scale_v=5.0, sensor_noise_density=80e-6 * G_N, adc_noise_rms_v=20e-6,
)

#: Named noise levels (``docs/synth.md`` gives the evidence for each):
#:
#: ``none``
#:     every random component off (offset, gain, roll-off, band limits and 12-bit quantisation
#:     stay: they are not noise).
#: ``digital-24bit``
#:     a modern 24-bit digital chain (MEMS/IEPE sensor noise, 24-bit digitiser noise).
#: ``quiet-tape``
#:     the analogue tape chain with only what the thesis names or implies: the DC offset and
#:     the low-frequency drift of the replayed tape (thesis 4.9.9, 4.9.13), the mains hum of a
#:     300 m cable run, and modest white noise (65 dB re 1 V RMS, no flutter).
#: ``fm-tape``
#:     the FM instrumentation tape at vendor ranges: the defaults above (45 dB white carrier
#:     noise, 0.3 % p-p flutter read as an FM speed-error voltage).
#: ``realistic``
#:     alias of ``fm-tape`` (the name the committed recordings were made with).
#: ``low``
#:     the earlier "well-kept laboratory chain" (55 dB tape, 0.1 % p-p flutter with 20 dB speed
#:     compensation, a tenth of the hum and drift); kept for old scripts, not in :data:`LEVELS`.
NOISE_LEVELS: dict[str, dict[str, Any]] = {
    "realistic": {},
    "low": dict(tape_snr_db=55.0, flutter_pp=0.001, tape_speed_compensation_db=20.0,
                drift_rms_v=1.0e-4, hum_v=0.5e-4),
    "none": dict(tape_snr_db=math.inf, flutter_pp=0.0, drift_rms_v=0.0, hum_v=0.0),
    "digital-24bit": _DIGITAL_24BIT,
    "quiet-tape": dict(tape_snr_db=65.0, flutter_pp=0.0),
    "fm-tape": {},
}
#: The named levels every study runs, quietest first (``--noise all``).
LEVELS: tuple[str, ...] = ("none", "digital-24bit", "quiet-tape", "fm-tape")
#: Aliases kept working: name -> the level it is.
ALIASES: dict[str, str] = {"realistic": "fm-tape"}
#: Levels recorded on the 1990 tape (a test day's Table 4.2 gain and offset apply to them).
TAPE_LEVELS: tuple[str, ...] = ("none", "low", "quiet-tape", "fm-tape", "realistic")


def chain_preset(noise: str = "realistic", **overrides: Any) -> ChainParams:
    """ChainParams for a named noise level plus overrides.

    Parameters
    ----------
    noise : str
        One of :data:`LEVELS` (``none``, ``digital-24bit``, ``quiet-tape``, ``fm-tape``), or
        ``realistic`` (= ``fm-tape``) or ``low`` (the earlier laboratory level).
    **overrides
        Any :class:`ChainParams` field.
    """
    if noise not in NOISE_LEVELS:
        raise ParameterError(f"noise: unknown level {noise!r}; known: {', '.join(NOISE_LEVELS)}")
    return ChainParams(**{**NOISE_LEVELS[noise], **overrides})


def true_factor(p: ChainParams) -> float:
    """The factor [m/s^2 per V] that turns digitised volts back into acceleration.

    A tone of +/-1.414 V at the amplifier output replays as +/-1.414 x ``tape_gain`` about the
    offset, so the thesis's formula ``1000 * 2 * 1.414 / difference * accelerometer_factor``
    gives ``amp_units_per_volt * accelerometer_factor / tape_gain``: this function.

    References
    ----------
    Thesis 4.8, Table 4.2.
    """
    return p.amp_units_per_volt * p.accelerometer_factor / p.tape_gain


# ----------------------------------------------------------------------------------------------
# components (pure functions on arrays)
# ----------------------------------------------------------------------------------------------


def rolloff_sos(p: ChainParams) -> np.ndarray:
    """Second-order sections of the sensor / charge-amplifier high-pass (digital, at ``fs_hz``)."""
    return sps.butter(p.rolloff_order, p.rolloff_hz, btype="highpass", fs=p.fs_hz, output="sos")


def rolloff_response(f: np.ndarray, p: ChainParams) -> np.ndarray:
    """Complex analog response of the roll-off high-pass at frequencies ``f`` [Hz].

    ``|H(rolloff_hz)| = 1/sqrt(2)`` (-3 dB) for every order (Butterworth).
    """
    b, a = sps.butter(p.rolloff_order, 2 * np.pi * p.rolloff_hz, btype="highpass", analog=True)
    _, h = sps.freqs(b, a, worN=2 * np.pi * np.asarray(f, dtype=float))
    return h


def sensor_amplifier(acc: np.ndarray, p: ChainParams) -> np.ndarray:
    """Accelerometer + charge amplifier: acceleration [m/s^2] -> amplifier output [V].

    Causal Butterworth high-pass (``rolloff_hz``, ``rolloff_order``) and low-pass
    (``amp_lowpass_hz``, 2nd order), then scaling by ``1 / (amp_units_per_volt *
    accelerometer_factor)``. The filters start from rest (the sensor had been still).
    """
    x = np.asarray(acc, dtype=float)
    y = sps.sosfilt(rolloff_sos(p), x)
    lp = sps.butter(2, p.amp_lowpass_hz, btype="lowpass", fs=p.fs_hz, output="sos")
    y = sps.sosfilt(lp, y)
    return y / (p.amp_units_per_volt * p.accelerometer_factor)


def band_noise(rng: np.random.Generator, n: int, fs: float, lo: float, hi: float,
               rms: float, shape: str = "white") -> np.ndarray:
    """Gaussian noise of exact RMS ``rms`` with a flat (or f^2 'triangular') PSD in ``[lo, hi]`` Hz."""
    if rms == 0 or n == 0:
        return np.zeros(n)
    spec = rng.standard_normal(n // 2 + 1) + 1j * rng.standard_normal(n // 2 + 1)
    f = np.fft.rfftfreq(n, 1.0 / fs)
    mask = (f >= lo) & (f <= hi)
    if not mask.any():  # record too short to hold the band: the lowest bin above DC stands in
        mask[min(1, f.size - 1)] = True
    w = mask.astype(float)
    if shape == "triangular":
        w = w * (f / hi)
    x = np.fft.irfft(spec * w, n)
    s = float(np.sqrt(np.mean(x**2)))  # RMS about zero: a band reaching DC keeps its offset
    return x * (rms / s) if s > 0 else x


def flutter(rng: np.random.Generator, n: int, p: ChainParams) -> np.ndarray:
    """Relative tape-speed error d(t) [-]: Gaussian, flat in ``flutter_band_hz``, p-p = 6 sigma."""
    lo, hi = p.flutter_band_hz
    return band_noise(rng, n, p.fs_hz, lo, hi, p.flutter_pp / 6.0)


def time_base_warp(x: np.ndarray, d: np.ndarray, fs: float) -> np.ndarray:
    """Replay ``x`` with the time-base error of speed error ``d``: y(t) = x(t - tau(t)), tau' = d."""
    if not np.any(d):
        return np.asarray(x, dtype=float).copy()
    t = np.arange(x.size) / fs
    tau = np.cumsum(d) / fs
    tau -= tau.mean()
    return np.interp(t - tau, t, x)


def tape(v_in: np.ndarray, p: ChainParams, rng: np.random.Generator) -> tuple[np.ndarray, dict[str, Any]]:
    """FM instrumentation tape: amplifier-output volts in -> replayed volts out.

    In order: wow and flutter as a time-base error; replay low-pass (``tape_bandwidth_hz``); the
    FM speed-error voltage ``d / fm_deviation * full_scale_peak_v`` (less the speed compensation);
    carrier noise at ``tape_snr_db`` re 1 V RMS; gain ``tape_gain``; slow drift; DC offset.

    Returns
    -------
    v_out : ndarray [V]
    info : dict
        RMS of each noise component at the tape output [V] (for provenance and tests).
    """
    rngs = rng.spawn(3)
    n = v_in.size
    d = flutter(rngs[0], n, p)
    v = time_base_warp(v_in, d, p.fs_hz)
    lp = sps.butter(p.tape_lowpass_order, p.tape_bandwidth_hz, btype="lowpass", fs=p.fs_hz, output="sos")
    v = sps.sosfilt(lp, v)
    comp = 10 ** (-p.tape_speed_compensation_db / 20)
    fm_err = d / p.fm_deviation * p.full_scale_peak_v * comp
    noise_rms = 0.0 if math.isinf(p.tape_snr_db) else 1.0 * 10 ** (-p.tape_snr_db / 20)
    carrier = band_noise(rngs[1], n, p.fs_hz, 0.0, p.tape_bandwidth_hz, noise_rms, p.tape_noise_spectrum)
    drift = band_noise(rngs[2], n, p.fs_hz, 0.0, p.drift_corner_hz, p.drift_rms_v)
    out = p.tape_gain * (v + fm_err + carrier + drift) + p.tape_offset_v
    info = {
        "flutter_rms": float(d.std()),
        "fm_speed_error_rms_v": float(p.tape_gain * fm_err.std()),
        "carrier_noise_rms_v": float(p.tape_gain * carrier.std()),
        "drift_rms_v": float(p.tape_gain * drift.std()),
    }
    return out, info


def hum(n: int, p: ChainParams, phase: float = 0.0) -> np.ndarray:
    """Mains hum [V]: ``hum_v`` at ``hum_hz`` plus the relative harmonics, starting at ``phase``."""
    if p.hum_v == 0:
        return np.zeros(n)
    t = np.arange(n) / p.fs_hz
    y = np.sin(2 * np.pi * p.hum_hz * t + phase)
    for k, rel in enumerate(p.hum_harmonics, start=2):
        if k * p.hum_hz < p.fs_hz / 2:
            y = y + rel * np.sin(2 * np.pi * k * p.hum_hz * t + k * phase)
    return p.hum_v * y


def digitise(v: np.ndarray, p: ChainParams) -> tuple[np.ndarray, int]:
    """12-bit digitiser: clip to +/-``adc_full_scale_v``, round to the nearest code, back to volts.

    Codes run from ``-2**(bits-1)`` to ``2**(bits-1) - 1``; the step is :attr:`ChainParams.lsb_v`.

    Returns
    -------
    volts : ndarray [V]
        Quantised values (exact multiples of the step).
    n_clipped : int
        Samples that hit either end of the range.
    """
    q = p.lsb_v
    lo, hi = -(2 ** (p.adc_bits - 1)), 2 ** (p.adc_bits - 1) - 1
    codes = np.rint(np.asarray(v, dtype=float) / q)
    n_clipped = int(np.count_nonzero((codes <= lo) | (codes >= hi)))
    codes = np.clip(codes, lo, hi)
    return codes * q, n_clipped


# ----------------------------------------------------------------------------------------------
# whole chain
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ChainOutput:
    """What the chain produced: digitised volts and what went into them."""

    volts: np.ndarray
    fs: float
    n_clipped: int
    info: dict[str, Any] = field(default_factory=dict)


def measure(acc: np.ndarray, p: ChainParams, seed: int | np.random.SeedSequence) -> ChainOutput:
    """Pass a true acceleration at ``p.fs_hz`` through the whole chain.

    Parameters
    ----------
    acc : ndarray [m/s^2]
        True sleeper acceleration, sampled at ``p.fs_hz``.
    p : ChainParams
    seed : int or SeedSequence
        Seed of ``numpy.random.default_rng``; the same seed gives the same record.

    Returns
    -------
    ChainOutput
        ``volts`` [V] as the digitiser delivered them; ``true_factor`` in ``info``.

    References
    ----------
    Thesis 4.4, 4.7, 4.8.
    """
    rng = np.random.default_rng(seed)
    r_tape, r_hum = rng.spawn(2)
    # the two later components draw from children 2 and 3: the 1990 chain's draws (children 0
    # and 1) are what they were before these existed
    r_sensor, r_adc = rng.spawn(2)
    acc = np.asarray(acc, dtype=float)
    sens = white_noise(r_sensor, acc.size, p.fs_hz, p.sensor_noise_density)
    v_amp = sensor_amplifier(acc + sens if p.sensor_noise_density > 0 else acc, p)
    v_amp = v_amp + hum(v_amp.size, p, phase=float(r_hum.uniform(0, 2 * np.pi)))
    v_tape, info = tape(v_amp, p, r_tape)
    volts, n_clip = digitise(_adc_input(v_tape, p, r_adc), p)
    info = {**info, "true_factor": true_factor(p), "lsb_v": p.lsb_v}
    if p.sensor_noise_density > 0 or p.adc_noise_rms_v > 0:
        info["sensor_noise_rms_m_s2"] = float(sens.std())
        info["adc_noise_rms_v"] = float(p.adc_noise_rms_v)
    return ChainOutput(volts=volts, fs=p.fs_hz, n_clipped=n_clip, info=info)


def white_noise(rng: np.random.Generator, n: int, fs: float, density: float) -> np.ndarray:
    """White Gaussian noise of one-sided density ``density`` [units/sqrt(Hz)] from DC to Nyquist.

    Its RMS is ``density * sqrt(fs / 2)`` (exactly: :func:`band_noise` scales to it).
    """
    if density <= 0:
        return np.zeros(n)
    return band_noise(rng, n, fs, 0.0, fs / 2, density * math.sqrt(fs / 2))


def _adc_input(v: np.ndarray, p: ChainParams, rng: np.random.Generator) -> np.ndarray:
    """The digitiser's own input noise (white to Nyquist, ``adc_noise_rms_v``) added to ``v``."""
    if p.adc_noise_rms_v <= 0:
        return v
    return v + band_noise(rng, v.size, p.fs_hz, 0.0, p.fs_hz / 2, p.adc_noise_rms_v)


def tone(p: ChainParams, seed: int | np.random.SeedSequence, duration_s: float = 2.0,
         freq_hz: float = 159.155, lead_s: float = 0.0) -> ChainOutput:
    """The +/-1.414 V (1 V RMS) calibration tone, recorded through the tape part of the chain.

    The tone is switched on after ``lead_s`` seconds of silence (amplifier idle; default 0, as
    the digitised sections of Figures 4.4-4.6 hold the tone only) and stays on to the end. 159.155 Hz (omega = 1000 rad/s) is the usual reference frequency of accelerometer
    calibrators; the thesis does not give the tone's frequency.

    Returns
    -------
    ChainOutput
        ``info["true_factor"]`` is the factor that the thesis's formula should recover.

    References
    ----------
    Thesis 4.8, Figures 4.4-4.6, Table 4.2.
    """
    if not duration_s > lead_s >= 0:
        raise ParameterError(f"tone: duration_s ({duration_s}) must exceed lead_s ({lead_s})")
    rng = np.random.default_rng(seed)
    r_tape, r_hum = rng.spawn(2)
    n = int(round(duration_s * p.fs_hz))
    t = np.arange(n) / p.fs_hz
    on = t >= lead_s
    v_amp = np.where(on, TONE_PEAK_V * np.sin(2 * np.pi * freq_hz * (t - lead_s)), 0.0)
    v_amp = v_amp + hum(n, p, phase=float(r_hum.uniform(0, 2 * np.pi)))
    v_tape, info = tape(v_amp, p, r_tape)
    _, r_adc = rng.spawn(2)  # children 2, 3 as in measure(); the tone bypasses the sensor
    volts, n_clip = digitise(_adc_input(v_tape, p, r_adc), p)
    info = {**info, "true_factor": true_factor(p), "lsb_v": p.lsb_v, "tone_hz": freq_hz,
            "tone_peak_v": TONE_PEAK_V, "lead_s": lead_s}
    return ChainOutput(volts=volts, fs=p.fs_hz, n_clipped=n_clip, info=info)


# ----------------------------------------------------------------------------------------------
# what a level's noise is, measured
# ----------------------------------------------------------------------------------------------


def noise_stats(volts: np.ndarray, fs: float, factor: float | None = None,
                bands: tuple[tuple[float, float], ...] = ((1.0, 30.0), (2.0, 30.0)),
                segment_s: float = 4.0) -> dict[str, Any]:
    """RMS and mean band densities of a quiet record (no train) [V, and m/s^2 with ``factor``].

    The RMS is about the record's mean (an offset is not noise). A band's density is the square
    root of the mean one-sided Welch PSD over the band (Hann segments of ``segment_s``, linear
    detrend per segment, so the drift below 0.2 Hz does not leak into 1 Hz).

    Returns
    -------
    dict
        ``rms_v``, ``density_<lo>_<hi>_v_per_rthz`` per band, and the same in m/s^2
        (``rms_m_s2``, ``density_<lo>_<hi>_m_s2_per_rthz``) when ``factor`` is given.
    """
    x = np.asarray(volts, dtype=float)
    x = x - x.mean()
    nper = min(x.size, int(round(segment_s * fs)))
    f, pxx = sps.welch(x, fs=fs, nperseg=nper, detrend="linear")
    out: dict[str, Any] = {"rms_v": float(np.sqrt(np.mean(x**2))), "segment_s": nper / fs}
    for lo, hi in bands:
        m = (f >= lo) & (f <= hi)
        d = float(np.sqrt(np.mean(pxx[m]))) if m.any() else float("nan")
        out[f"density_{lo:g}_{hi:g}_v_per_rthz"] = d
        if factor is not None:
            out[f"density_{lo:g}_{hi:g}_m_s2_per_rthz"] = d * factor
    if factor is not None:
        out["rms_m_s2"] = out["rms_v"] * factor
    return out


def quiet_noise(noise: str | ChainParams, seed: int = 0, duration_s: float = 16.0) -> dict[str, Any]:
    """:func:`noise_stats` of ``duration_s`` of silence (no train) through a level's chain."""
    p = chain_preset(noise) if isinstance(noise, str) else noise
    out = measure(np.zeros(int(round(duration_s * p.fs_hz))), p, seed)
    return {**noise_stats(out.volts, p.fs_hz, factor=p.true_factor), "duration_s": duration_s, "seed": seed}
