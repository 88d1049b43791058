"""Typed rows of the catalog: a run of the log, a bogie window with its vehicles, a consist.

What the catalog hands to the rooms above it (:meth:`Catalog.run_info`, :meth:`Catalog.run_windows`,
:meth:`Catalog.consist`) instead of ``dict[str, Any]``: frozen dataclasses whose fields are the
table's columns (``line`` is the CSV line, the header being line 1). :meth:`to_dict` gives the
row as the table has it (``line`` and parsed parts left out), which is what the batch's run keys
and the bogie plans have always recorded.

The one parser of window vehicle strings is :func:`parse_vehicles`: ``"4228"`` one vehicle,
``"18(2)"`` bogie 2 of the articulated vehicle 18, ``"4247|4228"`` a window shared by two
vehicles (the trailing bogie of the first and the leading bogie of the second).

References
----------
Thesis 4.7 (digitised windows, the experimental log), Appendix 3.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

_ARTICULATED = re.compile(r"^(.*?)\((\d+)\)$")


@dataclass(frozen=True)
class VehiclePart:
    """One vehicle a window names.

    Attributes
    ----------
    label : str
        As the listing writes it (``"4228"``, ``"18(2)"``).
    short_id : str
        The consist's short id (``"18"`` for ``"18(2)"``).
    articulated : int or None
        Bogie number of an articulated vehicle (2 for ``"18(2)"``), else None.
    """

    label: str
    short_id: str
    articulated: int | None = None


def parse_vehicle(label: str) -> VehiclePart:
    """One window owner: ``"4228"`` or ``"18(2)"`` (an articulated vehicle's bogie)."""
    s = str(label).strip()
    m = _ARTICULATED.match(s)
    if m:
        return VehiclePart(label=s, short_id=m.group(1).strip(), articulated=int(m.group(2)))
    return VehiclePart(label=s, short_id=s)


def parse_vehicles(text: str) -> tuple[VehiclePart, ...]:
    """The vehicles of a window's ``vehicles`` string, in passing order (``"A|B"``: A then B)."""
    return tuple(parse_vehicle(p) for p in str(text).split("|"))


class _Row:
    """Shared by the typed rows: the row as the table has it, and read-only item access."""

    _skip: tuple[str, ...] = ("line",)

    def to_dict(self) -> dict[str, Any]:
        """The row's columns (``line`` and parsed parts left out), in table order."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)  # type: ignore[arg-type]
                if f.name not in self._skip}

    def __getitem__(self, key: str) -> Any:
        # The bogie plans held windows as dicts; ``plan.windows[i]["letter"]`` still reads.
        if key in self._skip or not hasattr(self, key):
            raise KeyError(key)
        return getattr(self, key)

    def get(self, key: str, default: Any = None) -> Any:
        try:
            return self[key]
        except KeyError:
            return default


def _fields(cls: type, row: Mapping[str, Any], **extra: Any) -> dict[str, Any]:
    names = {f.name for f in dataclasses.fields(cls)}
    out = {k: v for k, v in row.items() if k in names}
    if "_line" in row and "line" in names:
        out["line"] = row["_line"]
    out.update(extra)
    return out


@dataclass(frozen=True)
class Run(_Row):
    """One run of the experimental log (``runs.csv``).

    Attributes
    ----------
    run, test, site : int
    date : str  ``YYYY-MM-DD``
    tape : str  e.g. ``PG5``
    tape_count : int
    speed_kmh : int or None [km/h]  None for a calibration run
    channel15_position, channel16_position : str
    is_calibration, in_digitised_listing : bool
    speed_raw, tape_raw, channel15_raw, channel16_raw, flag : str or None
    line : int or None  CSV line
    """

    run: int
    test: int
    date: str
    site: int
    tape: str
    tape_count: int
    speed_kmh: int | None
    channel15_position: str
    channel16_position: str
    is_calibration: bool
    in_digitised_listing: bool
    speed_raw: str | None = None
    tape_raw: str | None = None
    channel15_raw: str | None = None
    channel16_raw: str | None = None
    flag: str | None = None
    line: int | None = None

    @classmethod
    def from_row(cls, row: Mapping[str, Any]) -> Run:
        return cls(**_fields(cls, row))


@dataclass(frozen=True)
class Window(_Row):
    """One bogie window of a digitised run (``windows.csv``), with its sample range at 32 kHz.

    Attributes
    ----------
    run, test, site : int
    run_label : str  ``"97S"``
    speed_kmh_listed : int [km/h]
    letter : str  ``B``, ``D``, ... ``ZJ``
    vehicles : str  as listed (``"4247|4228"``, ``"18(2)"``)
    kind : str  ``lead``, ``pair``, ``trail`` or ``articulated bogie``
    start_ksample, end_ksample : int [1000 samples]
    vehicles_raw, letter_raw, flag : str or None
    source_line : int or None  line of the OCR listing
    start_sample, end_sample : int [samples from the run record's start; end exclusive]
    start_s, end_s : float [s]
    fs_hz : int [Hz]
    parts : tuple of VehiclePart  :func:`parse_vehicles` of ``vehicles``
    line : int or None  CSV line
    """

    run: int
    run_label: str
    test: int
    site: int
    speed_kmh_listed: int
    letter: str
    vehicles: str
    kind: str
    start_ksample: int
    end_ksample: int
    vehicles_raw: str | None
    letter_raw: str | None
    source_line: int | None
    flag: str | None
    start_sample: int
    end_sample: int
    start_s: float
    end_s: float
    fs_hz: int
    parts: tuple[VehiclePart, ...] = ()
    line: int | None = None

    _skip = ("line", "parts")

    @classmethod
    def from_row(cls, row: Mapping[str, Any], fs_hz: int) -> Window:
        """From a ``windows.csv`` row; the sample range and times derived at ``fs_hz``."""
        a, b = int(row["start_ksample"]) * 1000, int(row["end_ksample"]) * 1000
        return cls(**_fields(cls, row, start_sample=a, end_sample=b, start_s=a / fs_hz, end_s=b / fs_hz,
                             fs_hz=int(fs_hz), parts=parse_vehicles(row["vehicles"])))

    @property
    def owners(self) -> tuple[str, ...]:
        """The vehicle labels in passing order (``("4247", "4228")``, ``("18(2)",)``)."""
        return tuple(p.label for p in self.parts)


@dataclass(frozen=True)
class ConsistVehicle(_Row):
    """One vehicle of a test day's consist (``consists.csv``), with its statistics class.

    Attributes
    ----------
    test, position : int
    date : str
    vehicle_id : str  ``"GM46"``, ``"AQMH 4228"``
    vehicle_class : str or None  the consist's class column (``GM``, ``AQYY``, ...)
    vehicle_number : int
    short_id : str  the id the windows use (``"46"``, ``"4228"``, ``"18"``)
    total_mass_t, axle_load_t : float or None [t]
    note, flag, raw_row : str or None
    stats_class : str  :func:`trackaccel.catalog.vehicle_class` of ``vehicle_id``
    line : int or None  CSV line
    """

    test: int
    date: str
    position: int
    vehicle_id: str
    vehicle_class: str | None
    vehicle_number: int
    short_id: str
    total_mass_t: float | None
    axle_load_t: float | None
    note: str | None
    flag: str | None
    raw_row: str | None
    stats_class: str
    line: int | None = None

    @classmethod
    def from_row(cls, row: Mapping[str, Any]) -> ConsistVehicle:
        return cls(**_fields(cls, row))


@dataclass(frozen=True)
class Consist:
    """A test day's train: its vehicles in running order."""

    test: int
    vehicles: tuple[ConsistVehicle, ...]

    def by_short_id(self) -> dict[str, ConsistVehicle]:
        """Vehicle by the short id the windows name."""
        return {v.short_id: v for v in self.vehicles}


__all__ = ["Consist", "ConsistVehicle", "Run", "VehiclePart", "Window", "parse_vehicle", "parse_vehicles"]
