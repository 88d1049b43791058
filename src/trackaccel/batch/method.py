"""The method a batch runs with: name, preset, parameters, the caller's overrides and the study's
error quantiles.
"""

from __future__ import annotations

import logging
from typing import Any

from trackaccel.errors import ParameterError
from trackaccel.estimate.interval import ERROR_STATS
from trackaccel.estimate.methods import CONTEXT_KEYS, resolve_params
from trackaccel.jsonable import to_jsonable

log = logging.getLogger("trackaccel")


def resolve_method(method: str | None = None, preset: str | None = None,
                   **overrides: Any) -> tuple[str, str | None, dict[str, Any]]:
    """Method name, preset name and parameters a batch runs with (the registry's default if none).

    See :func:`trackaccel.estimate.methods.resolve_params`. Parameters the batch fills in from
    the catalog (``bogies``, ``speed_kmh``, ``site``, ``t_guess_s``) are left out.
    """
    if method is not None and preset is not None:
        raise ParameterError("give a method or a preset, not both")
    m, p, params = resolve_params(method, preset, **overrides)
    for k in CONTEXT_KEYS:
        params.pop(k, None)
    return m, p, params


def user_overrides(method: str, preset: str | None, params: dict[str, Any]) -> dict[str, Any]:
    """The parameters of ``params`` that differ from the method/preset's own (what the caller
    changed): :func:`trackaccel.estimate.process_record` gets only these, so a preset run as it
    is keeps its study interval and the model fit takes its stiffness prior from the site."""
    _, _, base = resolve_params(method if preset is None else None, preset)
    return {k: v for k, v in params.items() if k not in base or _jsonable(base[k]) != _jsonable(v)}


def error_quantiles(method: str, preset: str | None) -> tuple[float, float] | None:
    """The method's 2.5/97.5 % relative peak error quantiles from the accuracy study, if known
    (recorded in the manifest and the partition key; the rows' intervals come from
    :func:`trackaccel.estimate.process_record`, which for the model fit also folds in the fit's
    own uncertainty)."""
    for name in (preset, method):
        if name is not None and name in ERROR_STATS:
            return float(ERROR_STATS[name]["q025"]), float(ERROR_STATS[name]["q975"])
    return None


def _jsonable(v: Any) -> Any:
    return to_jsonable(v, unknown_as_str=True)


#: Methods fitted once to the whole run record (one ballast stiffness for every bogie of the
#: train) instead of window by window: the accuracy study halves the error that way.
WHOLE_RUN_METHODS = ("model-fit",)
