"""The model behind one picklable job per evaluation: a site's parameters at a stiffness and the
peak sleeper displacement they give (process pools and Dask send these).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from trackaccel.errors import ParameterError
from trackaccel.fit.result import SITE_DEFECTS, VehicleFit
from trackaccel.fit.solve import CachedPeak, fit_vehicle
from trackaccel.model.params import ModelParams, vehicle_preset
from trackaccel.model.simulate import simulate

log = logging.getLogger("trackaccel")


def site_params(site: int, vehicle: str, speed_kmh: float, kb: float | None = None, base: Any = None) -> Any:
    """Model parameters for a site run: ``base`` (or the defaults) with the vehicle, speed, the
    site's defect and (optionally) the ballast stiffness.

    Parameters
    ----------
    site : int
    vehicle : str
        Model preset name.
    speed_kmh : float [km/h]
    kb : float [N/m], optional
    base : ModelParams, optional
        Track, contact, run extent and defect placement to start from (e.g. a shortened model).

    Returns
    -------
    ModelParams
    """
    base = base if base is not None else ModelParams()
    kw: dict[str, Any] = {"vehicle": vehicle_preset(vehicle), "run__speed_kmh": float(speed_kmh),
                          "defect__name": SITE_DEFECTS[site]}
    if kb is not None:
        kw["track__kb"] = float(kb)
    return base.replace(**kw)


#: How the fit evaluates the model (docs/fit.md, "Model evaluation"): ``newmark`` (default) is
#: the implicit Newmark scheme at ``FIT_DT`` with no node histories kept (the peak is the minimum
#: over every step, tracked in the kernel): 2-3x cheaper per run than the explicit default, the
#: peak sleeper displacement within 0.14 % of it (and of RK45) on the eight fit cases and the
#: fitted kb within 0.3 %; ``default`` is the model's default scheme and step rule.
FIT_EVALUATIONS = ("newmark", "default")


#: Newmark step of the fit's evaluation [s]. The peak sleeper displacement is dominated by the
#: deflection bowl moving with the wheels (a bay passes in 20 ms at 110 km/h, 100 steps), not by
#: the contact impacts the explicit step resolves; measured errors in docs/fit.md.
FIT_DT = 2e-4


def peak_displacement_mm(params: Any, evaluation: str = "newmark") -> float:
    """The model's peak sleeper displacement [mm] for one parameter set.

    The rail-seat node of the sleeper nearest the defect (the model's definition of
    ``peak_sleeper_displacement_mm``), as the field transducer sat on the sleeper at the rail foot.

    Parameters
    ----------
    params : ModelParams
    evaluation : {"newmark", "default"}
        ``newmark``: implicit Newmark at ``FIT_DT`` (2e-4 s), node histories not stored (the fit's
        default); ``default``: :func:`~trackaccel.model.simulate.simulate`'s own scheme and step.

    Returns
    -------
    float [mm], positive downwards
    """
    if evaluation == "newmark":
        # store_every far beyond the run: two history rows; the peak is tracked every step
        res = simulate(params, energy=False, scheme="newmark", dt=FIT_DT, store_every=10**9, warn_liftoff=False)
    elif evaluation == "default":
        res = simulate(params, energy=False)
    else:
        raise ParameterError(f"evaluation must be one of {', '.join(FIT_EVALUATIONS)}, got {evaluation!r}")
    return abs(float(res.peak_sleeper_displacement_mm))


def _peak_job(job: tuple[Any, float]) -> float:
    """Executor job: ``(params, kb) -> peak sleeper displacement [mm]`` (module level: picklable)."""
    params, kb = job
    return peak_displacement_mm(params.replace(track__kb=float(kb)))


def _peak_job_default(job: tuple[Any, float]) -> float:
    """As :func:`_peak_job` with the model's default scheme (``evaluation="default"``)."""
    params, kb = job
    return peak_displacement_mm(params.replace(track__kb=float(kb)), evaluation="default")


def _vehicle_peak(params: Any, job: Callable[[tuple[Any, float]], float], label: str) -> CachedPeak:
    def batch(kbs: list[float]) -> list[float]:
        return [job((params, k)) for k in kbs]

    return CachedPeak(batch, label=label)


def _fit_vehicle_job(args: tuple[Any, ...]) -> VehicleFit:
    """Executor job: one vehicle's whole fit (module level: picklable)."""
    params, target, kb_range, xtol, n_grid, job, label = args
    return fit_vehicle(_vehicle_peak(params, job, label), target, kb_range, xtol, n_grid)


def _custom_peak_job(peak_fn: Callable[[Any], float], job: tuple[Any, float]) -> float:
    params, kb = job
    return abs(float(peak_fn(params.replace(track__kb=float(kb)))))
