"""What a stiffness back-fit gives: the ranges and defaults it works with, each vehicle's fit and the
site's combined result.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

log = logging.getLogger("trackaccel")


#: Default physical range of ballast stiffness per sleeper end [N/m]. Table 4.4 quotes 20-104
#: MN/m from the literature (continuous models corrected by 0.4); the thesis found 17-43 MN/m on
#: thin Australian National ballast. 5-200 MN/m covers a void-like soft spot to very stiff track.
KB_RANGE_N_PER_M: tuple[float, float] = (5.0e6, 200.0e6)


#: Default tolerance of the root finder: absolute on ln(kb), so 1e-3 is 0.1% of kb.
XTOL: float = 1.0e-3


#: Default number of log-spaced grid points used to check monotonicity and bracket the root.
N_GRID: int = 5


#: Vehicle classes that can be fitted, mapped to the model preset that stands for each.
FIT_VEHICLES: dict[str, str] = {"gm": "gm", "aqmh4228": "aqmh4228"}


#: Site -> model defect name (see docs/fit.md; the model engineer's mapping of weld profiles).
SITE_DEFECTS: dict[int, str] = {1: "site1", 2: "site2", 3: "none", 4: "site4"}


#: The thesis's fitted values (section 4.11.6) [N/m], for comparison only.
THESIS_KB_N_PER_M: dict[int, float] = {1: 35e6, 2: 17e6, 3: 43e6, 4: 43e6}


#: Vehicle labels used by the site statistics for the fitted vehicle classes.
STATS_VEHICLE_LABELS: dict[str, tuple[str, ...]] = {
    "gm": ("gm", "gm locomotive", "gm loco", "gm locomotives"),
    "aqmh4228": ("aqmh4228", "aqmh 4228", "4228"),
}


@dataclass(frozen=True)
class Target:
    """A displacement to match: the site statistic for one vehicle class at the reference speed.

    Attributes
    ----------
    vehicle : str
        Fit vehicle key (``"gm"`` or ``"aqmh4228"``).
    mm : float [mm]
        Peak sleeper displacement at the reference speed.
    ci95_mm : tuple of float or None [mm]
        Lower and upper end of its 95% confidence interval, or None when the source gives none.
    n : int or None
        Number of measurements behind the statistic.
    source : str
        Where the value came from.
    """

    vehicle: str
    mm: float
    ci95_mm: tuple[float, float] | None = None
    n: int | None = None
    source: str = ""


@dataclass(frozen=True)
class VehicleFit:
    """The stiffness fitted for one vehicle.

    Attributes
    ----------
    vehicle : str
        Fit vehicle key.
    target_mm : float [mm]
        The matched displacement.
    target_ci95_mm : tuple of float or None [mm]
    kb_n_per_m : float [N/m]
        Stiffness at which the model's peak sleeper displacement equals ``target_mm``.
    kb_ci95_n_per_m : tuple of float or None [N/m]
        Stiffnesses matching the upper and lower end of the displacement interval (in increasing
        order of stiffness). An end that cannot be matched inside the range is clipped to the range
        end and listed in ``clipped``.
    model_mm_at_fit : float [mm]
        The model's displacement at the fitted stiffness (equals the target to the tolerance).
    grid_kb_n_per_m, grid_mm : list of float
        The monotonicity/bracketing grid and the model's displacement on it.
    model_runs : int
        Model runs spent on this vehicle.
    clipped : tuple of str
        ``"low"`` and/or ``"high"`` when an interval end was clipped to the range.
    """

    vehicle: str
    target_mm: float
    target_ci95_mm: tuple[float, float] | None
    kb_n_per_m: float
    kb_ci95_n_per_m: tuple[float, float] | None
    model_mm_at_fit: float
    grid_kb_n_per_m: list[float]
    grid_mm: list[float]
    model_runs: int
    clipped: tuple[str, ...] = ()


@dataclass
class FitResult:
    """The fitted ballast stiffness of one site.

    Attributes
    ----------
    site : int
    kb_n_per_m : float [N/m]
        Combined stiffness (weighted least squares in ln kb over the vehicles).
    kb_ci95_n_per_m : tuple of float or None [N/m]
    target_mm : dict
        Vehicle -> matched displacement [mm].
    vehicles : list of VehicleFit
    model_runs : int
        Total model runs.
    wall_time_s : float [s]
    combine_rule : str
    thesis_kb_n_per_m : float [N/m]
        The thesis's value for the site (section 4.11.6), for comparison.
    parameters : dict
        Everything the fit used (site, defect, speed, range, tolerance, source, grid size).
    params : object
        The model parameters with the fitted stiffness (what ``--out`` writes), or None.
    """

    site: int
    kb_n_per_m: float
    kb_ci95_n_per_m: tuple[float, float] | None
    target_mm: dict[str, float]
    vehicles: list[VehicleFit]
    model_runs: int
    wall_time_s: float
    combine_rule: str
    thesis_kb_n_per_m: float | None
    parameters: dict[str, Any] = field(default_factory=dict)
    params: Any = None
    provenance: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (the keys of ``trackaccel fit --json``)."""
        return {
            "site": self.site,
            "kb_n_per_m": self.kb_n_per_m,
            "kb_ci95_n_per_m": list(self.kb_ci95_n_per_m) if self.kb_ci95_n_per_m else None,
            "kb_vehicle_range_n_per_m": [min(v.kb_n_per_m for v in self.vehicles),
                                         max(v.kb_n_per_m for v in self.vehicles)],
            "target_mm": dict(self.target_mm),
            "model_runs": self.model_runs,
            "wall_time_s": self.wall_time_s,
            "combine_rule": self.combine_rule,
            "thesis_kb_n_per_m": self.thesis_kb_n_per_m,
            "vehicles": [
                {
                    "vehicle": v.vehicle,
                    "target_mm": v.target_mm,
                    "target_ci95_mm": list(v.target_ci95_mm) if v.target_ci95_mm else None,
                    "kb_n_per_m": v.kb_n_per_m,
                    "kb_ci95_n_per_m": list(v.kb_ci95_n_per_m) if v.kb_ci95_n_per_m else None,
                    "model_mm_at_fit": v.model_mm_at_fit,
                    "grid_kb_n_per_m": list(v.grid_kb_n_per_m),
                    "grid_mm": list(v.grid_mm),
                    "model_runs": v.model_runs,
                    "clipped": list(v.clipped),
                }
                for v in self.vehicles
            ],
            "parameters": dict(self.parameters),
            "provenance": dict(self.provenance),
        }
