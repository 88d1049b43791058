"""Signal processing on arrays (pure functions, sample rate passed in) and thin Record wrappers.

Modules: :mod:`~trackaccel.signal.window` (end-point line, Hann-tailed window, padding),
:mod:`~trackaccel.signal.filters` (zero-phase Butterworth), :mod:`~trackaccel.signal.integrate`
(double integration: method registry and presets), :mod:`~trackaccel.signal.peaks` (peak
displacement), :mod:`~trackaccel.signal.calibrate` (the 1 V RMS tone).
"""
