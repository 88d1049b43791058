"""Model parameters: the typed sections, the thesis's vehicle presets, and plain dicts in and out.

The sections (:class:`TrackParams`, :class:`VehicleParams`, :class:`ContactParams`,
:class:`RunParams`, :class:`DefectParams`, :class:`ModelParams`) are declared with their types and
ranges in :mod:`trackaccel.model.sections` and importable from here; this module holds the presets
(Table 4.8, section 5.5) and the dict <-> object conversion. A parameter file's tables are checked
by the same declared types (:func:`trackaccel.schema.check_table`): an unknown key, a wrong type
or a value out of range is one :class:`~trackaccel.errors.InputError` naming the file and the key
(``p.toml: field 'track.kb': must be >= 0, got -5.0``).

The TOML files are read and written by :mod:`trackaccel.io.params` (``load_params``,
``save_params``); this module only converts plain dicts to objects and back.

References
----------
Williams (1994), sections 3.2, 3.3, 3.4, 3.6, 4.11, 4.12, 5.5 and Appendix 1.1 (TRCRV033.M).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from trackaccel.errors import InputError
from trackaccel.model.sections import (
    SECTIONS,
    SLEEPER_INERTIA_FORMS,
    ZETA_B_LOGDEC,
    ZETA_B_THESIS,
    ContactParams,
    DampingRatio,
    DefectParams,
    Direction,
    G,
    ModelParams,
    ProfilePoint,
    RunParams,
    SleeperInertia,
    TrackParams,
    VehicleKind,
    VehicleParams,
    sleeper_centre_inertia,
    to_dict,
)
from trackaccel.schema import FieldError, check_table, field_types

# ---------------------------------------------------------------------------------------------
# Presets (Table 4.8, listings, section 5.5)
# ---------------------------------------------------------------------------------------------

_VEHICLE_PRESETS: dict[str, dict[str, Any]] = {
    # Table 4.8 two-axle equivalent (29.1 t, 10.58 t); suspension not in the copy: chosen values,
    # see docs/model.md (primary ~24 mm, secondary ~40 mm static deflection).
    "gm": dict(name="gm", kind="rigid", mv=29100.0, mb=10580.0, mu=1600.0, ma=282.0, axs=2.007,
               ks=4.0e6, kss=3.6e6),
    # Table 4.8 and the listing comment values kss = 2.4e6, ks = 2.5e6.
    "aqmh4228": dict(name="aqmh4228", kind="rigid", mv=34700.0, mb=1212.0, mu=380.0, ma=282.0,
                     axs=1.753, ks=2.5e6, kss=2.4e6),
    # Three-piece bogie, TRCRV033: kss = 3.1e6, ks = 1000e6 (stiff stand-in), mb = 360 per sideframe.
    "aqmh4247-empty": dict(name="aqmh4247-empty", kind="three_piece", mv=8300.0, mb=360.0, mu=380.0,
                           ma=282.0, axs=1.753, ks=1000e6, kss=3.1e6),
    "aqmh4247-14t": dict(name="aqmh4247-14t", kind="three_piece", mv=24700.0, mb=360.0, mu=380.0,
                         ma=282.0, axs=1.753, ks=1000e6, kss=3.1e6),
    "aqmh4247-21t": dict(name="aqmh4247-21t", kind="three_piece", mv=38700.0, mb=360.0, mu=380.0,
                         ma=282.0, axs=1.753, ks=1000e6, kss=3.1e6),
    # British Rail validation vehicle (section 5.5): 380 kg unsprung, 280 kg axle, 18430 kg body on
    # four 2.26 MN/m springs (20 mm deflection). Single-stage suspension: a nominal 1000 kg frame
    # on the 2.26 MN/m springs and a stiff (1e9 N/m) secondary; mv + mb = 18430 kg.
    "br": dict(name="br", kind="rigid", mv=17430.0, mb=1000.0, mu=380.0, ma=280.0, axs=2.6,
               ks=2.26e6, kss=1.0e9, EIa=12.5e6),
}

VEHICLE_PRESETS: tuple[str, ...] = tuple(_VEHICLE_PRESETS)

#: Section 5.5 British Rail track: rail 4.86 MN m^2 (BR 113A, 56 kg/m), sleeper 3.75 MN m^2, ballast
#: 46.6 MN/m, pad 250 MN/m. Spacing 0.7 m and sleeper mass 285 kg are documented picks.
BR_TRACK: dict[str, Any] = dict(mr=56.0, EIr=4.86e6, EIs=3.75e6, kb=46.6e6, kp=250e6, spacing=0.7, ms=285.0)

#: Fitted ballast stiffness per site (section 4.11.6) [N/m].
SITE_KB = {1: 35e6, 2: 17e6, 3: 43e6, 4: 43e6}


def vehicle_preset(name: str) -> VehicleParams:
    """The thesis's vehicles by name: ``gm``, ``aqmh4228``, ``aqmh4247-empty``, ``aqmh4247-14t``,
    ``aqmh4247-21t``, ``br``.

    References
    ----------
    Williams (1994), Table 4.8, section 5.5, Appendix 1.1.
    """
    key = str(name).strip().lower()
    if key not in _VEHICLE_PRESETS:
        raise FieldError("vehicle.preset", f"unknown preset {name!r}; known: {', '.join(VEHICLE_PRESETS)}",
                         reason="choice", value=name, allowed=VEHICLE_PRESETS)
    return VehicleParams(**_VEHICLE_PRESETS[key])


def default_params(vehicle: str = "aqmh4228", **run: Any) -> ModelParams:
    """Thesis defaults with the named vehicle; ``br`` also gets the BR track and 135 km/h."""
    veh = vehicle_preset(vehicle)
    if veh.name == "br":
        track = TrackParams(**BR_TRACK)
        run.setdefault("speed_kmh", 135.0)
        return ModelParams(track=track, vehicle=veh, run=RunParams(**run))
    return ModelParams(vehicle=veh, run=RunParams(**run))



# ---------------------------------------------------------------------------------------------
# plain dicts (the TOML files: trackaccel.io.params)
# ---------------------------------------------------------------------------------------------

#: Tables a parameter file may carry besides the sections (ignored here).
EXTRA_TABLES = ("meta", "provenance", "fit")
#: Keys of a section whose value is a word: the string "inf" is not read as a number there.
_WORD_KEYS = ("name", "kind", "direction", "rail", "sleeper_inertia")


def _inf_strings(raw: dict[str, Any]) -> dict[str, Any]:
    """``"inf"``/``"-inf"`` as floats (how :func:`to_dict` writes an infinite tyre radius)."""
    return {k: float(v) if isinstance(v, str) and v in ("inf", "-inf") and k not in _WORD_KEYS else v
            for k, v in raw.items()}


def _file_error(source: str, err: FieldError, known: tuple[str, ...] = ()) -> InputError:
    if err.reason == "unknown":
        sec = err.key.split(".", 1)[0]
        return InputError(source, f"unknown key in [{sec}]; known: {', '.join(known)}", field=err.key)
    return InputError(source, err.problem, field=err.key or None)


def from_dict(data: dict[str, Any], *, base: ModelParams | None = None, source: str = "<dict>") -> ModelParams:
    """Build ModelParams from a (possibly partial) nested dict, overriding ``base`` (defaults).

    A ``[vehicle]`` section with only ``preset = "name"`` (or a ``preset`` key among overrides)
    starts from that preset. Every key is checked against its section's declared type and range
    (:mod:`trackaccel.model.sections`); tables ``[meta]``, ``[provenance]`` and ``[fit]`` are ignored.

    Raises
    ------
    InputError
        An unknown section or key, a wrong type, a value out of range, or fields that do not fit
        together: one line naming ``source`` and the key (``field 'track.kb'``).
    """
    base = base or ModelParams()
    unknown = set(data) - set(SECTIONS) - set(EXTRA_TABLES)
    if unknown:
        raise InputError(source, f"unknown section(s) {sorted(unknown)}; known: {', '.join(SECTIONS)}")
    kw: dict[str, Any] = {}
    for sec, cls in SECTIONS.items():
        cur = getattr(base, sec)
        raw = data.get(sec)
        if raw is None:
            kw[sec] = cur
            continue
        if not isinstance(raw, dict):
            raise InputError(source, f"must be a table, got {type(raw).__name__} {raw!r}", field=sec)
        raw = dict(raw)
        try:
            if sec == "vehicle" and "preset" in raw:
                cur = vehicle_preset(raw.pop("preset"))
        except FieldError as err:
            raise _file_error(source, err) from None
        types = field_types(cls)
        vals, problems = check_table(types, _inf_strings(raw), prefix=sec)
        if problems:
            raise _file_error(source, problems[0], tuple(types))
        # derived inertias follow the new values unless given explicitly
        if sec == "defect" and "name" in vals and "profile" not in vals:
            vals["profile"] = None  # a new name: the old file's points do not belong to it
        if sec == "track" and "Js" not in vals and any(
                k in vals for k in ("ms", "sl", "sleeper_mass_fractions", "sleeper_inertia")):
            vals["Js"] = None
        if sec == "vehicle" and not set(vals) & {"I_pitch", "I_roll", "J_axle", "I_body_roll"} and set(vals) & {"mb", "mv", "axs", "pss", "ma", "axle_half_length"}:
            vals.update(I_pitch=None, I_roll=None, J_axle=None, I_body_roll=None)
        try:
            kw[sec] = dataclasses.replace(cur, **vals)
        except FieldError as err:
            raise _file_error(source, err) from None
    try:
        return ModelParams(**kw)
    except FieldError as err:
        raise _file_error(source, err) from None


__all__ = [
    "BR_TRACK", "EXTRA_TABLES", "G", "SECTIONS", "SITE_KB", "SLEEPER_INERTIA_FORMS", "VEHICLE_PRESETS",
    "ZETA_B_LOGDEC", "ZETA_B_THESIS", "ContactParams", "DampingRatio", "DefectParams", "Direction",
    "ModelParams", "ProfilePoint", "RunParams", "SleeperInertia", "TrackParams", "VehicleKind",
    "VehicleParams", "default_params", "from_dict", "sleeper_centre_inertia", "to_dict", "vehicle_preset",
]
