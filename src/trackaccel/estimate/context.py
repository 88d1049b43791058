"""What is known about a record besides its samples: the :class:`RecordContext`.

Bogies in passing order, speed, site, defect, track stiffness or parameters, the sensor's own
roll-off and, from a catalog run, guessed passing times. It comes from the user (the command's
``--vehicle``, ``--speed``, ``--site`` ... or the API), from the catalog (a 1990 run:
:mod:`trackaccel.estimate.catalog_context`), or both (the user's values replace the catalog's).

How a vehicle maps to bogies
    The model's vehicle is half a vehicle on ONE bogie (:class:`trackaccel.model.params.VehicleParams`),
    so each vehicle named (``--vehicle``) is one bogie passing the sleeper. A whole wagon that
    passes in the record is named twice (``--vehicle aqmh4228 --vehicle aqmh4228``, or
    ``--vehicle aqmh4228*2``). No bogie is added that the user did not name; where in the record
    each one passes is found by the fit (:mod:`trackaccel.estimate.model_fit`).

A vehicle is a preset (:data:`trackaccel.model.params.VEHICLE_PRESETS`), a bogie class with the
user's axle load and spacing (:data:`BOGIE_CLASSES`: ``primary``, ``three-piece``), or a TOML
file with a ``[vehicle]`` table (a full description, the keys of ``VehicleParams``, or
``preset = NAME`` plus overrides).
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

from trackaccel.errors import ParameterError
from trackaccel.estimate.templates import BogieSpec, vehicle_of
from trackaccel.io.defects import read_profile_csv
from trackaccel.io.params import load_params
from trackaccel.model.defects import NAMED as NAMED_DEFECTS
from trackaccel.model.params import SITE_KB, VEHICLE_PRESETS, DefectParams, TrackParams
from trackaccel.model.sections import ProfilePoint

#: Bogie classes a vehicle without a preset is described on: class -> the preset it starts from.
#: ``primary``: a rigid bogie frame on primary springs (AQMH 4228's); ``three-piece``: two
#: sideframes on a stiff primary (AQMH 4247's, empty).
BOGIE_CLASSES: dict[str, str] = {"primary": "aqmh4228", "three-piece": "aqmh4247-empty"}

#: Default sensor/charge-amplifier roll-off (corner [Hz], Butterworth order): the 1990 chain's.
DEFAULT_SENSOR_HIGHPASS: tuple[float, int] = (1.0, 2)

#: Relative half-width of the speed bracket the model fit searches around a given speed.
SPEED_TOLERANCE = 0.08

#: Ballast stiffness [N/m] prior when nothing is known: the middle of the thesis's 17-43 MN/m,
#: with a factor of 2 for one standard deviation.
KB_PRIOR_UNKNOWN: tuple[float, float] = (30e6, 2.0)
#: Prior factor around a site's fitted stiffness (thesis 4.11.6) or a given one.
KB_PRIOR_FACTOR_KNOWN = 1.5
#: The model fit's stiffness grid around a known stiffness (x its value): +/- 1.2 prior sigma,
#: refined on a fine grid between the best point's neighbours.
KNOWN_KB_GRID = (0.6, 1.0, 1.65)


def _known_vehicles() -> str:
    return (f"presets: {', '.join(VEHICLE_PRESETS)}; bogie classes (with axle load / spacing): "
            f"{', '.join(BOGIE_CLASSES)}; or a .toml file with a [vehicle] table")


def vehicle_spec(name: str, *, axle_load_t: float | None = None, axle_spacing_m: float | None = None,
                 owner: str = "") -> BogieSpec:
    """One bogie from a vehicle name (preset or bogie class) or a TOML file.

    Raises
    ------
    ParameterError
        Unknown name (one line listing the presets and classes).
    InputError
        A TOML file that cannot be read or has no valid ``[vehicle]``.
    """
    text = str(name).strip()
    if text.lower().endswith(".toml"):
        p = Path(text)
        params = load_params(p)  # InputError names the file
        return BogieSpec(params.vehicle.name or p.stem, axle_load_t, owner or p.name, axle_spacing_m, params.vehicle)
    key = text.lower()
    if key in BOGIE_CLASSES:
        spec = BogieSpec(BOGIE_CLASSES[key], axle_load_t, owner or key, axle_spacing_m)
    elif key in VEHICLE_PRESETS:
        spec = BogieSpec(key, axle_load_t, owner or key, axle_spacing_m)
    else:
        raise ParameterError(f"vehicle {text!r} is unknown; {_known_vehicles()}")
    vehicle_of(spec)  # load and spacing checked now, not in the fit
    return spec


def parse_vehicles(names: Sequence[str], axle_loads: Sequence[float] = (),
                   axle_spacings: Sequence[float] = ()) -> tuple[BogieSpec, ...]:
    """Bogies in passing order from vehicle names (``NAME``, ``NAME*N`` for N bogies of it).

    ``axle_loads`` / ``axle_spacings``: one value for every vehicle, or one per name (in order).
    """
    items: list[str] = []
    for raw in names:
        m = re.fullmatch(r"(.+?)\*(\d+)", str(raw).strip())
        items.extend([m.group(1)] * int(m.group(2)) if m else [str(raw).strip()])
    if not items:
        return ()

    def per_item(values: Sequence[float], what: str) -> list[float | None]:
        vals: list[float | None] = [float(v) for v in values]
        if not vals:
            return [None] * len(items)
        if len(vals) == 1:
            return vals * len(items)
        if len(vals) == len(names) == len(items):
            return vals
        raise ParameterError(f"{what}: give one value for every vehicle or one per vehicle named "
                             f"({len(names)}), got {len(vals)}")

    loads = per_item(axle_loads, "axle_load")
    spacings = per_item(axle_spacings, "axle_spacing")
    return tuple(vehicle_spec(n, axle_load_t=lo, axle_spacing_m=sp, owner=f"{n}#{i + 1}")
                 for i, (n, lo, sp) in enumerate(zip(items, loads, spacings, strict=True)))


def parse_sensor_highpass(text: str | None) -> tuple[float, int] | None:
    """``HZ[:ORDER]`` -> (corner [Hz], order); ``0`` -> (0.0, 0) (no roll-off); None -> None."""
    if text is None:
        return None
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][-+]?\d+)?)\s*(?::\s*(\d+))?\s*", str(text))
    if not m:
        raise ParameterError(f"sensor_highpass: expected HZ or HZ:ORDER (e.g. 0.5:1), got {text!r}")
    hz = float(m.group(1))
    order = int(m.group(2)) if m.group(2) else 2
    if hz == 0:
        return (0.0, 0)
    if not 1 <= order <= 8:
        raise ParameterError(f"sensor_highpass: order must be 1-8, got {order}")
    return (hz, order)


def parse_defect(text: str | None) -> DefectParams | None:
    """A named defect (``none``, ``corrugation``, ``site1`` ...) or a defect CSV file."""
    if text is None:
        return None
    t = str(text).strip()
    if t.lower() in NAMED_DEFECTS:
        return DefectParams(name=t.lower())
    p = Path(t)
    if not p.is_file():
        raise ParameterError(f"defect {t!r} is neither a named defect ({', '.join(NAMED_DEFECTS)}) nor a file")
    raw = read_profile_csv(p)  # read at the edge: the model reads no file
    # read_profile_csv keys its profiles by rail "A"/"B" (it refuses any other rail)
    points = tuple(cast(ProfilePoint, (rail, float(x), float(z))) for rail, (xs, zs) in sorted(raw.items())
                   for x, z in zip(xs, zs, strict=True))
    return DefectParams(name=str(p), profile=points)


@dataclass(frozen=True)
class RecordContext:
    """Everything known about a record besides its samples (module docstring).

    Attributes
    ----------
    bogies : tuple of BogieSpec
        In passing order (one per vehicle named: the model's vehicle is one bogie).
    speed_kmh : float or None [km/h]
        Given speed (logged); the fit searches +/- ``speed_tolerance`` around it.
    site : int or None
        1-4: the site's defect profile and fitted stiffness (thesis 4.11.6).
    defect : DefectParams or None
        Rail-surface defect (default the site's; none without a site).
    kb_n_per_m : float or None [N/m]
        Known ballast stiffness (from ``--kb`` or a parameter file): the centre of the fit's prior.
    track : TrackParams or None
        The track's other parameters (a ``trackaccel fit --out`` file).
    sensor_highpass : (float, int) or None
        Sensor/charge-amplifier roll-off (corner [Hz], order); None: :data:`DEFAULT_SENSOR_HIGHPASS`.
    t_guess_s : tuple of float
        Guessed passing time of each bogie [s from the record start] (a catalog run's plan);
        empty: the fit finds the bogies in the record.
    speed_tolerance : float
        Relative half-width of the speed bracket (0: the speed is exact).
    source : str
        Where it came from (``user``, ``catalog run 81``, ``catalog run 81 + user``).
    params_file : str or None
        The parameter file the track came from.
    """

    bogies: tuple[BogieSpec, ...] = ()
    speed_kmh: float | None = None
    site: int | None = None
    defect: DefectParams | None = None
    kb_n_per_m: float | None = None
    track: TrackParams | None = None
    sensor_highpass: tuple[float, int] | None = None
    t_guess_s: tuple[float, ...] = ()
    speed_tolerance: float = SPEED_TOLERANCE
    source: str = "user"
    params_file: str | None = None

    def __post_init__(self) -> None:
        if self.site is not None and self.site not in (1, 2, 3, 4):
            raise ParameterError(f"site must be 1-4, got {self.site!r}")
        if self.speed_kmh is not None and not 0 < float(self.speed_kmh) <= 300:
            raise ParameterError(f"speed must be in (0, 300] km/h, got {self.speed_kmh!r}")
        if self.kb_n_per_m is not None and not float(self.kb_n_per_m) > 0:
            raise ParameterError(f"kb must be > 0 N/m, got {self.kb_n_per_m!r}")
        if self.t_guess_s and len(self.t_guess_s) != len(self.bogies):
            raise ParameterError("t_guess_s needs one time per bogie")
        if not 0 <= self.speed_tolerance < 0.5:
            raise ParameterError(f"speed_tolerance must be in [0, 0.5), got {self.speed_tolerance!r}")

    @property
    def fittable(self) -> bool:
        """Whether the model fit can run: bogies and a speed."""
        return bool(self.bogies) and self.speed_kmh is not None

    @property
    def describes_record(self) -> bool:
        """Whether anything beyond the sensor's roll-off is known (then the model fit is meant)."""
        return bool(self.bogies) or any(v is not None for v in (self.speed_kmh, self.site, self.defect,
                                                                 self.kb_n_per_m, self.track))

    def missing(self) -> list[str]:
        """What the model fit still needs."""
        return [k for k, ok in (("vehicle", bool(self.bogies)), ("speed", self.speed_kmh is not None)) if not ok]

    @property
    def rolloff(self) -> tuple[float, int]:
        return self.sensor_highpass if self.sensor_highpass is not None else DEFAULT_SENSOR_HIGHPASS

    def kb_prior(self) -> tuple[float, float]:
        """Median and factor of the fit's log-normal stiffness prior: the given stiffness, else
        the site's fitted one, else :data:`KB_PRIOR_UNKNOWN`."""
        kb = self.kb_n_per_m
        if kb is None and self.track is not None:
            kb = self.track.kb
        if kb is not None:
            return (float(kb), KB_PRIOR_FACTOR_KNOWN)
        if self.site is not None:
            return (float(SITE_KB[self.site]), KB_PRIOR_FACTOR_KNOWN)
        return KB_PRIOR_UNKNOWN

    def kb_source(self) -> str:
        if self.kb_n_per_m is not None:
            return "given"
        if self.track is not None:
            return f"parameter file {self.params_file or ''}".strip()
        if self.site is not None:
            return f"site {self.site}'s fitted stiffness (thesis 4.11.6)"
        return "unknown (thesis range)"

    def fit_params(self) -> dict[str, Any]:
        """Keyword parameters of :func:`trackaccel.estimate.model_fit.model_fit_displacement`."""
        if not self.fittable:
            raise ParameterError(f"the model fit needs {' and '.join(self.missing())}")
        hz, order = self.rolloff
        prior = self.kb_prior()
        assert self.speed_kmh is not None  # fittable
        out: dict[str, Any] = {"bogies": tuple(self.bogies), "speed_kmh": float(self.speed_kmh), "site": self.site,
               "t_guess_s": tuple(self.t_guess_s), "kb_prior": prior, "defect": self.defect,
               "track": self.track, "rolloff_hz": float(hz), "rolloff_order": int(order),
               "speed_range": float(self.speed_tolerance)}
        if prior != KB_PRIOR_UNKNOWN:  # a known stiffness: a grid around it (one simulation less)
            out["kb_grid"] = tuple(prior[0] * f for f in KNOWN_KB_GRID)
        return out

    def replace(self, **changes: Any) -> RecordContext:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (the ``context`` of ``trackaccel process --json``)."""
        hz, order = self.rolloff
        return {
            "from": self.source,
            "speed_kmh": self.speed_kmh,
            "site": self.site,
            "n_bogies": len(self.bogies),
            "bogies": [{"vehicle": b.preset, "owner": b.owner, "axle_load_t": float(vehicle_of(b).axle_load_t),
                        "axle_spacing_m": float(vehicle_of(b).axs), "described": b.vehicle is not None}
                       for b in self.bogies],
            "defect": None if self.defect is None else self.defect.name,
            "kb_n_per_m": self.kb_n_per_m if self.kb_n_per_m is not None else (
                None if self.track is None else float(self.track.kb)),
            "kb_prior_n_per_m": self.kb_prior()[0] if self.bogies else None,
            "kb_source": self.kb_source(),
            "params_file": self.params_file,
            "sensor_highpass_hz": hz,
            "sensor_highpass_order": order,
            "speed_tolerance": self.speed_tolerance,
            "bogies_placed": "catalog plan" if self.t_guess_s else "found in the record",
        }


def user_context(*, vehicles: Sequence[str] = (), axle_load_t: Sequence[float] = (),
                 axle_spacing_m: Sequence[float] = (), speed_kmh: float | None = None, site: int | None = None,
                 defect: str | None = None, kb_n_per_m: float | None = None, params_file: str | None = None,
                 sensor_highpass: str | tuple[float, int] | None = None,
                 base: RecordContext | None = None) -> RecordContext | None:
    """The context the user gave (command flags or API keywords), on top of ``base`` (a
    catalog run's) where given; None when nothing was given and there is no base.

    The user's vehicles replace the catalog's bogies (and their guessed times); every other value
    given replaces the catalog's.
    """
    if (axle_load_t or axle_spacing_m) and not vehicles:
        raise ParameterError("axle_load / axle_spacing describe a vehicle: name its bogie class "
                             f"({', '.join(BOGIE_CLASSES)}) or a preset as the vehicle")
    given = bool(vehicles) or any(v is not None for v in (speed_kmh, site, defect, kb_n_per_m, params_file,
                                                           sensor_highpass))
    if not given:
        return base
    ctx = base if base is not None else RecordContext()
    changes: dict[str, Any] = {}
    if vehicles:
        changes.update(bogies=parse_vehicles(vehicles, axle_load_t, axle_spacing_m), t_guess_s=())
    if speed_kmh is not None:
        changes["speed_kmh"] = float(speed_kmh)
    if site is not None:
        changes["site"] = int(site)
    if defect is not None:
        changes["defect"] = parse_defect(defect)
    if kb_n_per_m is not None:
        changes["kb_n_per_m"] = float(kb_n_per_m)
    if params_file is not None:
        mp = load_params(params_file)
        changes.update(track=mp.track, params_file=str(params_file))
    if sensor_highpass is not None:
        changes["sensor_highpass"] = (parse_sensor_highpass(sensor_highpass) if isinstance(sensor_highpass, str)
                                      else (float(sensor_highpass[0]), int(sensor_highpass[1])))
    changes["source"] = "user" if base is None else f"{base.source} + user"
    return ctx.replace(**changes)


__all__ = ["BOGIE_CLASSES", "DEFAULT_SENSOR_HIGHPASS", "SPEED_TOLERANCE", "RecordContext", "parse_defect",
           "parse_sensor_highpass", "parse_vehicles", "user_context", "vehicle_spec"]
