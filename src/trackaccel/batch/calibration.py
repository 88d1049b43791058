"""Calibration of each test day from its recorded tone (thesis 4.8, Table 4.2), reused when its
receipt vouches for it.
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from trackaccel.batch.table import SCHEMA_VERSION
from trackaccel.errors import InputError, ParameterError, TrackaccelError
from trackaccel.io import read
from trackaccel.provenance import file_sha256, params_hash
from trackaccel.receipts import receipt_problem
from trackaccel.signal.calibrate import GAIN, calibrate

log = logging.getLogger("trackaccel")


#: Default accelerometer factor (Table 4.2, every day) when the catalog has none for the day.
ACCELEROMETER_FACTOR = 0.9987


@dataclass(frozen=True)
class DayCalibration:
    """The calibration of one test day from its tone.

    Attributes
    ----------
    test : int
    factor : float [m/s^2 per V]
    source : str
        The tone file.
    sha256 : str
        Of the tone file.
    quality : str
        ``good`` or ``poor`` (a ``failed`` tone raises).
    key : str
        Hash of the tone's SHA-256 and the calibration parameters.
    result : dict
        :meth:`CalibrationResult.to_dict` (peaks, diagnostics, parameters).
    """

    test: int
    factor: float
    source: str
    sha256: str
    quality: str
    key: str
    result: dict[str, Any]


def calibration_params(catalog, test: int, gain: float | None = None,
                       accelerometer_factor: float | None = None) -> dict[str, float]:
    """Gain and accelerometer factor used for a day's tone (the catalog's, else Table 4.2's)."""
    if accelerometer_factor is None:
        try:
            accelerometer_factor = float(catalog.calibration_for_test(test).accelerometer_factor)
        except TrackaccelError:  # test 4 has no Table 4.2 row
            accelerometer_factor = ACCELEROMETER_FACTOR
    return {"gain": float(GAIN if gain is None else gain), "accelerometer_factor": float(accelerometer_factor)}


def calibrate_day(tone_path: str | os.PathLike[str], test: int, params: dict[str, float],
                  sha256: str | None = None) -> DayCalibration:
    """Calibrate a test day from its tone file.

    Parameters
    ----------
    tone_path : path
        The recorded 1 V RMS tone (volts).
    test : int
        Test day (1-4).
    params : dict
        ``gain`` and ``accelerometer_factor`` (:func:`calibration_params`).
    sha256 : str, optional
        The file's SHA-256 if already known.

    Returns
    -------
    DayCalibration

    Raises
    ------
    InputError
        Unreadable file, or a tone that is missing, clipped or too short (quality ``failed``).

    References
    ----------
    Thesis 4.8, Table 4.2.
    """
    p = Path(tone_path)
    sha = sha256 or file_sha256(p)
    rec = read(p)
    try:
        res = calibrate(rec, gain=params["gain"], accelerometer_factor=params["accelerometer_factor"])
    except ParameterError as err:
        raise InputError(p, str(err)) from None
    if not res.ok:
        raise InputError(p, f"calibration tone of test {test} unusable: {'; '.join(res.reasons)}")
    if res.quality != "good":
        log.warning("%s: tone quality %s (%s)", p, res.quality, "; ".join(res.reasons))
    key = params_hash({"sha256": sha, "params": params, "version": SCHEMA_VERSION})
    return DayCalibration(test=int(test), factor=float(res.calibration_factor), source=str(p), sha256=sha,
                          quality=res.quality, key=key, result=res.to_dict())


def _cached_calibration(path: Path, key: str) -> DayCalibration | None:
    """The day's calibration written by an earlier batch, when its receipt vouches for it."""
    if receipt_problem(_calibration_receipt(path), key) is not None:
        return None
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
        if d.get("key") == key:
            return DayCalibration(**d)
    except (OSError, ValueError, TypeError):
        pass
    return None


def _calibration_receipt(path: Path) -> Path:
    return path.with_name(path.stem + ".receipt.json")
