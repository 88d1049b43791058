"""Vehicle classes of the site statistics (thesis sec. 4.3 and 4.7): a vehicle id to its class."""

from __future__ import annotations

import re

from trackaccel.errors import ParameterError

#: The four vehicle classes of the site statistics (thesis sec. 4.3 and 4.7).
VEHICLE_CLASSES: tuple[str, ...] = ("GM", "AQMH 4228", "AQMH 4247", "other")


def vehicle_class(name: str) -> str:
    """Map a vehicle id to its statistics class.

    Parameters
    ----------
    name : str
        A consist ``vehicle_id`` (``"GM46"``, ``"AQMH 4228"``), a listing ``short_id``
        (``"4228"``, ``"18(2)"``) or a result-table header (``"EMPT"``).

    Returns
    -------
    str
        ``"GM"`` (GM-class locomotives), ``"AQMH 4228"``, ``"AQMH 4247"`` or ``"other"``.

    References
    ----------
    Thesis sec. 4.3 and 4.7: the vehicles used were "the GM locomotives and vehicles AQMH 4228 and
    AQMH 4247"; every other vehicle is grouped as "other".
    """
    s = re.sub(r"\(\d+\)$", "", str(name).strip()).strip().upper().replace(" ", "")
    if re.fullmatch(r"GM\d*", s):
        return "GM"
    if s in ("4228", "AQMH4228"):
        return "AQMH 4228"
    if s in ("4247", "AQMH4247"):
        return "AQMH 4247"
    return "other"


def normalise_class(label: str) -> str:
    """Accept a user's spelling of a class (``gm``, ``4228``, ``AQMH 4247``, ``others``)."""
    s = str(label).strip().lower().replace(" ", "")
    table = {"gm": "GM", "gmloco": "GM", "gmlocomotive": "GM", "gmlocomotives": "GM",
             "4228": "AQMH 4228", "aqmh4228": "AQMH 4228", "4247": "AQMH 4247",
             "aqmh4247": "AQMH 4247", "other": "other", "others": "other"}
    if s not in table:
        raise ParameterError(f"unknown vehicle class {label!r} (choose from: {', '.join(VEHICLE_CLASSES)})")
    return table[s]
