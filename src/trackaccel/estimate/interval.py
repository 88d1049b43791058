"""95 % intervals of a reported peak: the record's noise through the method, and the model error.

A reported peak ``p`` relates to the truth ``T`` as ``p = T (1 + e)``. For 95 % of records
``q_lo <= e <= q_hi``; then ``T`` lies in ``[p / (1 + q_hi), p / (1 + q_lo)]``
(:meth:`RelativeInterval.apply`).

For the model fit ``e`` has two independent parts:

* the fit's own uncertainty, from the record's noise: ``peak_sigma_rel`` of
  :func:`trackaccel.estimate.model_fit.model_fit_displacement` (the scales' least-squares
  sandwich and the misfit's curvature in stiffness and speed, with the noise spectrum measured
  from the residual near the bogies), a normal term ``+/- 1.96 sigma`` in ``log(1 + e)``;
* the model error: how far the model's response is from the real track's. It is measured on
  mismatch cases (truth the fit's model does not contain: a void or hanging sleeper, softer
  pads, a speed off its label, a vehicle without a preset, a finer rail mesh;
  :mod:`trackaccel.synth.cases`) by :func:`trackaccel.accuracy.derive_model_error` and stored
  with its provenance (seeds, cases, levels, date, the command that made it:
  ``scripts/derive_model_error.py``) in ``src/trackaccel/data/model_error.json``:
  :data:`STUDY_MODEL_ERROR`. With the stored ``separate`` rule ``q_lo``/``q_hi`` are the ends
  of an equal-tailed interval in ``log(1 + e)`` about ``log(1 + bias)`` that covers 95 % of every
  level of the study with the fit's sigma as it is (``sigma_scale`` 1, ``space="log"``). The
  former ``joint`` rule chose a half-width ``m`` (``bias -/+ m``) and a factor ``sigma_scale``
  on the fit's sigma together (the narrowest covering pair: 11 % and 3.25); the ``quantiles``
  rule takes the mismatch errors' 2.5/97.5 % quantiles. Swap it by passing another :class:`ModelError` (e.g.
  :func:`model_error_from_stats` of another study); :data:`STAND_IN_MODEL_ERROR` is the
  former stand-in (the in-model study's quantiles of ``error_quantiles.json``).

The two are combined about the model error's bias ``b``: each side's half-width in quadrature.
With ``space="linear"`` (the former rules), ``q = b -/+ sqrt((b - q_side)^2 + (1.96 k sigma)^2)``
with ``k`` the model error's ``sigma_scale``; a large ``sigma`` then drives ``q_lo`` towards -1
and the upper end towards ``100 p``. With ``space="log"`` (the ``separate`` rule, stored since
2026-12-24) the combination is made in ``log(1 + e)``: ``beta = log(1 + b)``, the model error's
half-widths ``m_side = |log(1 + q_side) - beta|``, ``h_side = sqrt(m_side^2 + (1.96 k sigma)^2)``
and ``q_lo = exp(beta - h_lo) - 1``, ``q_hi = exp(beta + h_hi) - 1``: the interval is
``[p exp(-beta - h_hi), p exp(-beta + h_lo)]``, finite for any ``sigma``, its width
``exp(h_lo + h_hi)``. There the fit's sigma is the record's noise alone (calibrated on in-model
records: ``k = 1``) and the model error is its own term, not a factor on the noise. The
interval's ``parts`` hold the half-widths.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from importlib import resources
from typing import Any

from trackaccel.errors import ParameterError

Z95 = 1.959964
#: How the fit's sigma and the model error combine (module docstring).
ERROR_SPACES = ("linear", "log")


@dataclass(frozen=True)
class ModelError:
    """The relative error of a method's peak that the record cannot show: quantiles and bias.

    q_lo, q_hi : lower and upper ends of ``e`` (estimate / truth - 1) for 95 % of records (the
        2.5/97.5 % quantiles, or ``bias -/+ m`` of the joint rule)
    bias : mean of ``e``
    source : one line: where the numbers come from
    sigma_scale : factor on the fit's own sigma (1: the sigma is the noise's, calibrated)
    space : ``"linear"`` (combined in ``e``) or ``"log"`` (in ``log(1 + e)``; module docstring)
    """

    q_lo: float
    q_hi: float
    bias: float
    source: str
    sigma_scale: float = 1.0
    space: str = "linear"

    def __post_init__(self) -> None:
        if self.space not in ERROR_SPACES:
            raise ParameterError(f"model error: space must be one of {', '.join(ERROR_SPACES)}, got {self.space!r}")
        if not -1 < self.q_lo <= self.q_hi:
            raise ParameterError(f"model error: need -1 < q_lo <= q_hi, got {self.q_lo}, {self.q_hi}")
        if not (math.isfinite(self.sigma_scale) and self.sigma_scale > 0):
            raise ParameterError(f"model error: sigma_scale must be > 0, got {self.sigma_scale}")


#: The stored error statistics (package data): method/preset -> ``q025``, ``q975``, ``bias`` ...
QUANTILES_FILE = "error_quantiles.json"


def stored_error_stats() -> dict[str, dict[str, Any]]:
    """The error statistics of the stored study (:data:`QUANTILES_FILE`; the same table as
    :data:`trackaccel.accuracy.ERROR_STATS`), or {} when the package data is missing."""
    try:
        text = resources.files("trackaccel").joinpath("data", QUANTILES_FILE).read_text(encoding="utf-8")
    except (FileNotFoundError, OSError):  # pragma: no cover - broken install
        return {}
    return dict(json.loads(text)["methods"])


ERROR_STATS: dict[str, dict[str, Any]] = stored_error_stats()


def model_error_from_stats(name: str, stats: dict[str, dict[str, Any]] | None = None,
                           what: str = "study error quantiles") -> ModelError | None:
    """The :class:`ModelError` of method/preset ``name`` from a table of error statistics
    (``q025``, ``q975``, ``bias``, ``n``, ``noise`` per name; default the stored study's)."""
    table = ERROR_STATS if stats is None else stats
    st = table.get(name)
    if st is None:
        return None
    noise = ", ".join(st.get("noise", [])) or "unknown"
    return ModelError(float(st["q025"]), float(st["q975"]), float(st.get("bias", 0.0)),
                      f"{what} of {name} ({st.get('n', '?')} synthetic windows, {noise} noise; "
                      f"error_quantiles.json)")


#: The former stand-in: the in-model study's error quantiles of the whole-run model fit.
STAND_IN_MODEL_ERROR: ModelError | None = model_error_from_stats("model-fit", what="stand-in: study error quantiles")

#: The stored mismatch-case study of the model fit's model error (package data).
MODEL_ERROR_FILE = "model_error.json"


def stored_model_error(name: str = "model-fit") -> ModelError | None:
    """The :class:`ModelError` of ``name`` from :data:`MODEL_ERROR_FILE` (None when missing)."""
    try:
        text = resources.files("trackaccel").joinpath("data", MODEL_ERROR_FILE).read_text(encoding="utf-8")
    except (FileNotFoundError, OSError):  # pragma: no cover - broken install
        return None
    doc = json.loads(text)
    st = doc["methods"].get(name)
    if st is None:
        return None
    prov = doc.get("provenance", {})
    return ModelError(float(st["q025"]), float(st["q975"]), float(st["bias"]),
                      f"mismatch-case study of {name} ({st['n']} records: {', '.join(st['case_sets'])}; "
                      f"seeds {', '.join(str(x) for x in prov.get('seeds', []))}; {prov.get('date', '?')}; "
                      f"{MODEL_ERROR_FILE})", float(st.get("sigma_scale", 1.0)), str(st.get("space", "linear")))


#: The model error of the model fit (module docstring): the mismatch study, else the stand-in.
STUDY_MODEL_ERROR: ModelError | None = stored_model_error() or STAND_IN_MODEL_ERROR


@dataclass(frozen=True)
class RelativeInterval:
    """Quantiles of the relative error of a peak and how they were made; applies to any peak
    read off the same displacement (e.g. each vehicle's in a batch window)."""

    q_lo: float
    q_hi: float
    how: str
    fit_sigma_rel: float | None = None
    model_error: ModelError | None = None
    parts: dict[str, float] | None = None

    def apply(self, peak_mm: float) -> tuple[float, float]:
        """``[p / (1 + q_hi), p / (1 + q_lo)]`` [mm]."""
        return peak_mm / (1 + self.q_hi), peak_mm / (1 + self.q_lo)

    def width_ratio(self) -> float:
        """hi / lo of the interval (1 = a point; 5 = spans a factor of five)."""
        return (1 + self.q_hi) / (1 + self.q_lo)

    def to_dict(self) -> dict[str, Any]:
        d = {"q_lo": self.q_lo, "q_hi": self.q_hi, "how": self.how, "fit_sigma_rel": self.fit_sigma_rel,
             "width_ratio": self.width_ratio()}
        d["model_error"] = None if self.model_error is None else asdict(self.model_error)
        if self.parts is not None:
            d["parts"] = dict(self.parts)
        return d


def study_interval(name: str) -> RelativeInterval | None:
    """The stored study's quantiles of ``name`` as they are (methods other than the model fit)."""
    me = model_error_from_stats(name)
    if me is None:
        return None
    return RelativeInterval(me.q_lo, me.q_hi, f"study quantiles: {me.source}", None, me)


def model_fit_interval(fit_sigma_rel: float | None, model_error: ModelError | None = STUDY_MODEL_ERROR,
                       ) -> RelativeInterval | None:
    """The model fit's relative interval from its own uncertainty and the model error."""
    s = 0.0 if fit_sigma_rel is None or not math.isfinite(fit_sigma_rel) else float(fit_sigma_rel)
    if model_error is None:
        if s == 0.0:
            return None
        q_lo, q_hi = -Z95 * s, Z95 * s
        return RelativeInterval(max(q_lo, -0.99), q_hi, "fit uncertainty only (no model error known)", s, None)
    b = model_error.bias
    k = model_error.sigma_scale
    scale = "" if k == 1.0 else f" x {k:g}"
    if model_error.space == "log":
        beta = math.log1p(b)
        noise = Z95 * k * s
        m_lo, m_hi = beta - math.log1p(model_error.q_lo), math.log1p(model_error.q_hi) - beta
        h_lo, h_hi = math.hypot(m_lo, noise), math.hypot(m_hi, noise)
        how = (f"fit uncertainty (record noise, sigma {100 * s:.1f} %{scale}) and the model error ({model_error.source}) "
               f"combined in log(1 + e): the true peak in [p exp(-{beta + h_hi:.3f}), p exp({h_lo - beta:.3f})]")
        parts = {"log_bias": beta, "noise_half_width": noise, "model_error_half_width_lo": m_lo,
                 "model_error_half_width_hi": m_hi, "half_width_lo": h_lo, "half_width_hi": h_hi}
        return RelativeInterval(math.expm1(beta - h_lo), math.expm1(beta + h_hi), how, s, model_error, parts)
    q_lo = b - math.hypot(b - model_error.q_lo, Z95 * k * s)
    q_hi = b + math.hypot(model_error.q_hi - b, Z95 * k * s)
    how = (f"fit uncertainty (record noise, sigma {100 * s:.1f} %{scale}) combined with the model error "
           f"({model_error.source})")
    return RelativeInterval(max(q_lo, -0.99), q_hi, how, s, model_error)


__all__ = ["ERROR_SPACES", "MODEL_ERROR_FILE", "STAND_IN_MODEL_ERROR", "STUDY_MODEL_ERROR", "ModelError", "RelativeInterval",
           "model_error_from_stats", "model_fit_interval", "stored_model_error", "study_interval"]
