"""Energy dissipated in the ballast per sleeper: one model run per traffic cell (a picklable job),
summed over the bogies that pass, and the settlement it gives at a rate [mm/MJ].
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from trackaccel.errors import ModelError, ParameterError
from trackaccel.model.params import vehicle_preset
from trackaccel.model.simulate import simulate
from trackaccel.settlement.traffic import TrafficCell, vehicle_for_axle_load

log = logging.getLogger("trackaccel")


#: Thesis section 6.3: differential settlement rate from the regression of sites 2 and 4 [mm/MJ].
RATE_MM_PER_MJ: float = 23.8


def total_energy(per_bogie_j: np.ndarray, bogies: Sequence[int]) -> np.ndarray:
    """Energy over the period: ``sum_cells bogies[c] * per_bogie_j[c]``.

    Parameters
    ----------
    per_bogie_j : ndarray, shape (n_cells, ...) [J]
        Energy per bogie of each cell (per sleeper, or per sleeper end).
    bogies : sequence of int, length n_cells

    Returns
    -------
    ndarray, shape (...) [J]

    References
    ----------
    Thesis section 5.1 (linear superposition of bogies), 6.3.
    """
    e = np.asarray(per_bogie_j, dtype=float)
    b = np.asarray(bogies, dtype=float)
    if e.shape[0] != b.shape[0]:
        raise ParameterError(f"{e.shape[0]} cells of energy but {b.shape[0]} bogie counts")
    return np.tensordot(b, e, axes=(0, 0))


def settlement_from_rate(energy_j: np.ndarray, rate_mm_per_mj: float = RATE_MM_PER_MJ) -> np.ndarray:
    """Settlement [mm] = rate [mm/MJ] x energy [MJ].

    Parameters
    ----------
    energy_j : array [J]
    rate_mm_per_mj : float [mm/MJ]
        Default 23.8 (thesis section 6.3).

    Returns
    -------
    ndarray [mm]
    """
    if not (math.isfinite(rate_mm_per_mj) and rate_mm_per_mj >= 0):
        raise ParameterError(f"settlement rate must be a finite number >= 0 mm/MJ, got {rate_mm_per_mj!r}")
    return np.asarray(energy_j, dtype=float) * 1e-6 * rate_mm_per_mj


def cell_params(base: Any, cell: TrafficCell, perfect: bool = False) -> Any:
    """Model parameters of one traffic cell: ``base`` (track, contact, run extent, defect) with
    the cell's vehicle, speed and direction; ``perfect=True`` replaces the defect by ``none``.

    Parameters
    ----------
    base : ModelParams
    cell : TrafficCell
    perfect : bool

    Returns
    -------
    ModelParams
    """
    preset, rescale = vehicle_for_axle_load(cell.axle_load_t)
    veh = vehicle_preset(preset)
    if rescale is not None:
        nb = 2 if veh.kind == "three_piece" else 1
        mv = rescale * 2000.0 - (nb * veh.mb + 2 * (2 * veh.mu + veh.ma))
        if mv <= 0:
            raise ParameterError(f"axle load {cell.axle_load_t:g} t is below the unsprung and bogie mass of {preset}")
        veh = dataclasses.replace(veh, mv=mv, name=f"{preset}@{rescale:g}t")
    kw: dict[str, Any] = {"vehicle": veh, "run__speed_kmh": float(cell.speed_kmh),
                          "run__direction": cell.model_direction}
    if perfect:
        kw["defect__name"] = "none"
    return base.replace(**kw)


@dataclass(frozen=True)
class RunEnergy:
    """What one model run contributes: ballast energy per sleeper end for one bogie.

    Attributes
    ----------
    energy_j : ndarray, shape (n_sleepers, 2) [J]
        Energy dissipated in each ballast damper (sleeper, rail A/B) during the run, in the
        *track* frame (the model returns a reverse run flipped back, so index i is the same
        physical sleeper in both directions).
    peak_sleeper_displacement_mm : float [mm]
        Of the rail-seat node nearest the defect (model centre without one), defect rail.
    peak_contact_force_kn : float [kN]
    report_sleeper : int
        Index of that sleeper (track frame).
    defect_rail : int
        0 (rail A) or 1 (rail B).
    wall_time_s : float [s]
    """

    energy_j: np.ndarray
    peak_sleeper_displacement_mm: float
    peak_contact_force_kn: float
    report_sleeper: int
    defect_rail: int
    wall_time_s: float


def run_energy(params: Any) -> RunEnergy:
    """Run the model once and return the ballast energy per sleeper end (track frame).

    Parameters
    ----------
    params : ModelParams

    Returns
    -------
    RunEnergy

    References
    ----------
    Thesis section 5.1 and listing TRENG3 (energy = trapezoidal integral of c_b v^2 per damper,
    evaluated by the model at every integration step).
    """
    t0 = time.perf_counter()
    res = simulate(params, energy=False)  # the whole-system balance is not needed here
    e = np.asarray(res.ballast_energy, dtype=float).reshape(params.track.n_sleepers, 2)
    if not np.all(np.isfinite(e)):
        raise ModelError(f"model gave non-finite ballast energy for {params.vehicle.name} at {params.run.speed_kmh:g} km/h")
    return RunEnergy(
        energy_j=e.copy(),
        peak_sleeper_displacement_mm=float(res.peak_sleeper_displacement_mm),
        peak_contact_force_kn=float(res.peak_contact_force_kn),
        report_sleeper=int(res.report_sleeper),
        defect_rail=int(res.defect_rail),
        wall_time_s=time.perf_counter() - t0,
    )


def _run_job(params: Any) -> RunEnergy:
    """Executor job (module level, picklable): one model run -> :class:`RunEnergy`."""
    return run_energy(params)
