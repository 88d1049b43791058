"""Ballast energy and differential settlement under a traffic mix (thesis chapter 6).

For one site (its track parameters, usually from ``trackaccel fit``, and its weld-dip defect) the
model is run for every cell of a traffic spectrum (Table 6.1: direction x speed x axle load, with
the number of bogies that passed in the period), once over the defect and once over perfect rail.
Each run gives the energy dissipated in every ballast damper during the passage of one bogie
(section 5.1, TRENG3: the trapezoidal time integral of ``c_b v^2``). Bogies superpose linearly
(section 5.1: the interaction between the closest bogies is insignificant), so the energy per
sleeper over the period is ``sum_cells bogies x energy_per_bogie``. The settlement per sleeper is
the thesis's rate times that energy (23.8 mm per MJ, section 6.3), or, when a survey is given, a
least-squares line of surveyed settlement against energy.

Conventions (decided in ``docs/settlement.md``):

* **Energy per sleeper** is the energy of the ballast damper under the *defect rail's* end of the
  sleeper: the thesis's TRENG3 integrates one ballast element per sleeper (one rail), and its
  differential settlement is surveyed under the dipped rail. Both ends are kept in the result.
* **Axle load -> vehicle**: a three-piece wagon (the AQMH 4247 presets). An axle load within
  ``AXLE_LOAD_MATCH_T`` of a preset's nominal load (5.8, 14, 21 t) uses that preset; any other
  load uses the nearest preset with its half-body mass changed so the static axle load is the
  one asked for.
* **Direction**: westbound = ``forward`` (left to right along the model), eastbound = ``reverse``.

The model is reached only through :func:`_run_job` (module level, picklable), so the sweep runs
unchanged on a local process pool or a Dask cluster through :mod:`trackaccel.executor`.

The package: :mod:`~trackaccel.settlement.traffic` (the traffic spectrum),
:mod:`~trackaccel.settlement.survey` (surveys and their regression on energy),
:mod:`~trackaccel.settlement.energy` (the model's energy per cell and its sums) and
:mod:`~trackaccel.settlement.study` (:func:`settlement_study` and its files). Every name stays
importable from ``trackaccel.settlement``.

References
----------
Thesis sections 5.1 (ballast energy, TRENG3), 6.1-6.3 (Table 6.1, settlement rate 23.8 mm/MJ,
Figures 6.6-6.13).
"""

from __future__ import annotations

from trackaccel.settlement.energy import (  # noqa: F401
    RATE_MM_PER_MJ,
    RunEnergy,
    _run_job,
    cell_params,
    run_energy,
    settlement_from_rate,
    total_energy,
)
from trackaccel.settlement.study import (  # noqa: F401
    CellResult,
    SettlementResult,
    _complete_mask,
    load_site_params,
    settlement_and_write,
    settlement_study,
)
from trackaccel.settlement.survey import (  # noqa: F401
    PERIOD_DAYS,
    SURVEY_COLUMNS,
    SURVEY_SCHEMA,
    Regression,
    SurveyPoint,
    read_survey,
    regress_survey,
)
from trackaccel.settlement.traffic import (  # noqa: F401
    AXLE_LOAD_MATCH_T,
    AXLE_LOAD_PRESETS,
    DIRECTIONS,
    TRAFFIC_COLUMNS,
    TRAFFIC_SCHEMA,
    TrafficCell,
    read_traffic,
    vehicle_for_axle_load,
)

__all__ = [
    "AXLE_LOAD_MATCH_T", "AXLE_LOAD_PRESETS", "CellResult", "DIRECTIONS", "PERIOD_DAYS",
    "RATE_MM_PER_MJ", "Regression", "RunEnergy", "SURVEY_COLUMNS", "SURVEY_SCHEMA",
    "SettlementResult", "SurveyPoint", "TRAFFIC_COLUMNS", "TRAFFIC_SCHEMA", "TrafficCell",
    "cell_params", "load_site_params", "read_survey", "read_traffic", "regress_survey",
    "run_energy", "settlement_and_write", "settlement_from_rate", "settlement_study",
    "total_energy", "vehicle_for_axle_load",
]
