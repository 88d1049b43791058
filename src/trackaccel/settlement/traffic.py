"""The traffic spectrum of a settlement study: bogie passes per direction, speed and axle load, and
the model vehicle each axle load runs as.
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path

from trackaccel.errors import InputError, ParameterError
from trackaccel.io.tables import Column, read_schema_table

log = logging.getLogger("trackaccel")


#: Axle-load presets for the traffic spectrum's three-piece wagons: nominal axle load [t] -> preset.
AXLE_LOAD_PRESETS: dict[float, str] = {5.8: "aqmh4247-empty", 14.0: "aqmh4247-14t", 21.0: "aqmh4247-21t"}


#: An axle load within this of a preset's nominal load uses the preset unchanged [t].
AXLE_LOAD_MATCH_T: float = 0.5


#: Direction names in a traffic table -> model direction of travel.
DIRECTIONS: dict[str, str] = {
    "westbound": "forward",
    "eastbound": "reverse",
    "forward": "forward",
    "reverse": "reverse",
}


#: The traffic table (thesis Table 6.1), its dtypes declared once: cells are typed by polars
#: (:func:`trackaccel.io.tables.read_schema_table`), the values are then checked here.
TRAFFIC_SCHEMA: tuple[Column, ...] = (Column("direction", "str"), Column("speed_kmh", "float"),
                                      Column("axle_load_t", "float"), Column("bogies", "float"))


TRAFFIC_COLUMNS = tuple(c.name for c in TRAFFIC_SCHEMA)


@dataclass(frozen=True)
class TrafficCell:
    """One cell of a traffic spectrum.

    Attributes
    ----------
    direction : str
        As given (``westbound``/``eastbound``/``forward``/``reverse``).
    speed_kmh : float [km/h]
    axle_load_t : float [t]
    bogies : int
        Bogies in the period.
    """

    direction: str
    speed_kmh: float
    axle_load_t: float
    bogies: int

    @property
    def model_direction(self) -> str:
        """``forward`` or ``reverse``."""
        return DIRECTIONS[self.direction]

    @property
    def preset(self) -> str:
        """The vehicle preset that stands for this axle load (see :func:`vehicle_for_axle_load`)."""
        return vehicle_for_axle_load(self.axle_load_t)[0]

    @property
    def label(self) -> str:
        return f"{self.direction} {self.speed_kmh:g} km/h {self.axle_load_t:g} t"


def vehicle_for_axle_load(axle_load_t: float) -> tuple[str, float | None]:
    """The three-piece wagon preset for an axle load, and the axle load to rescale it to.

    Parameters
    ----------
    axle_load_t : float [t]

    Returns
    -------
    preset : str
        One of :data:`AXLE_LOAD_PRESETS`' values.
    rescale_to_t : float or None [t]
        None when the preset is used unchanged; else the axle load the preset's half-body mass
        must be changed to give.
    """
    if not (math.isfinite(axle_load_t) and 0.0 < axle_load_t <= 40.0):
        raise ParameterError(f"axle load must be in (0, 40] t, got {axle_load_t!r}")
    nominal = min(AXLE_LOAD_PRESETS, key=lambda a: abs(a - axle_load_t))
    if abs(nominal - axle_load_t) <= AXLE_LOAD_MATCH_T:
        return AXLE_LOAD_PRESETS[nominal], None
    return AXLE_LOAD_PRESETS[nominal], float(axle_load_t)


def read_traffic(path: str | os.PathLike[str]) -> list[TrafficCell]:
    """Read a traffic spectrum CSV (columns ``direction, speed_kmh, axle_load_t, bogies``).

    Extra columns (e.g. ``flag``) are ignored. Every value is checked; a bad one raises
    :class:`InputError` naming the file, line and column.

    Parameters
    ----------
    path : path
        CSV file, e.g. ``raw/catalog/traffic_spectrum.csv`` (thesis Table 6.1).

    Returns
    -------
    list of TrafficCell

    References
    ----------
    Thesis section 6.3, Table 6.1.
    """
    path = Path(path)
    # types (and blanks, truncated rows) first, for the whole table; then the values, line by line
    df = read_schema_table(path, TRAFFIC_SCHEMA, what="traffic table", strict_header=False)
    cells = []
    for r in df.iter_rows(named=True):
        lineno = r["_line"]
        direction = r["direction"].strip().lower()
        if direction not in DIRECTIONS:
            raise InputError(path, f"unknown direction {direction!r}; use one of {', '.join(DIRECTIONS)}", line=lineno, field="direction")
        if not 0 < r["speed_kmh"] <= 250:
            raise InputError(path, f"speed {r['speed_kmh']:g} km/h out of range (0, 250]", line=lineno, field="speed_kmh")
        if not 0 < r["axle_load_t"] <= 40:
            raise InputError(path, f"axle load {r['axle_load_t']:g} t out of range (0, 40]", line=lineno, field="axle_load_t")
        if r["bogies"] < 0 or r["bogies"] != int(r["bogies"]):
            raise InputError(path, f"bogies must be a whole number >= 0, got {r['bogies']:g}", line=lineno, field="bogies")
        cells.append(TrafficCell(direction, r["speed_kmh"], r["axle_load_t"], int(r["bogies"])))
    return cells
