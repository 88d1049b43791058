"""Bogie plans of the field log: when each bogie of a run's consist passes the instrumented sleeper.

Built from the catalog alone (:mod:`trackaccel.catalog`): the run's windows (Table 4.7's letters,
the vehicles they name: ``"18(2)"`` an articulated bogie, ``"A|B"`` a window shared by two
vehicles) and the test day's consist. Used by the synthetic recordings (to place every bogie)
and by the estimation layer (the model fit's run context). The catalog hands typed rows
(:class:`~trackaccel.catalog.Run`, :class:`~trackaccel.catalog.Window` with its parsed vehicles,
:class:`~trackaccel.catalog.Consist`); window vehicle strings are parsed once, by
:func:`trackaccel.catalog.parse_vehicles`.

References
----------
Thesis 4.7 (digitised windows), Table 4.8 (bogie centres).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from trackaccel.catalog import Catalog, ConsistVehicle, Window
from trackaccel.errors import InputError, ParameterError

#: Digitiser sample rate of the field records [Hz] (thesis 4.7).
FS = 32000.0
#: Bogie centres [m] (Table 4.8): locomotives and wagons.
BOGIE_CENTRES_M = {"loco": 10.363, "wagon": 14.935}
#: Quiet time kept after the last window [s] (the sleeper at rest after the train).
TAIL_S = 0.5
LOCO_CLASSES = ("GM", "CL", "DL", "AL")


def vehicle_model(row: ConsistVehicle | Mapping[str, Any]) -> tuple[str, float | None, str]:
    """(model preset, axle load [t] or None, kind) for one consist vehicle (or its row as a dict).

    Locomotives (GM, CL, DL, AL, and no. 601) run as the GM two-axle equivalent with the
    consist's axle load; AQMH 4228 as its preset; AQMH 4247 and every other wagon as the
    three-piece bogie, loaded to the consist's axle load where one is given, else empty
    (the thesis gives no masses for them; documented in docs/synth.md).
    """
    if isinstance(row, ConsistVehicle):
        cls, sid, raw = (row.vehicle_class or "").strip(), str(row.short_id), row.axle_load_t
    else:
        cls, sid, raw = (row.get("vehicle_class") or "").strip(), str(row.get("short_id")), row.get("axle_load_t")
    load = float(raw) if raw is not None and np.isfinite(float(raw)) else None
    if cls in LOCO_CLASSES or sid == "601":
        return "gm", load, "loco"
    if sid == "4228":
        return "aqmh4228", None, "wagon"
    if load is None:
        return "aqmh4247-empty", None, "wagon"
    return "aqmh4247-14t", load, "wagon"


@dataclass(frozen=True)
class PlacedBogie:
    """One bogie in the run: what it is and when its centre passes the sleeper."""

    owner: str
    which: str  # "lead", "trail" or "articulated n"
    preset: str
    axle_load_t: float | None
    t_centre_s: float

    def to_dict(self) -> dict[str, Any]:
        return dict(owner=self.owner, which=self.which, preset=self.preset,
                    axle_load_t=self.axle_load_t, t_centre_s=self.t_centre_s)


@dataclass(frozen=True)
class RunPlan:
    """Everything needed to synthesise one run (from the catalog)."""

    run: int
    test: int
    site: int
    speed_kmh: float
    date: str
    tape: str
    position: str
    n_samples: int
    bogies: tuple[PlacedBogie, ...]
    #: The run's windows (typed rows; ``w["letter"]`` still reads as when they were dicts).
    windows: tuple[Window, ...] = field(default_factory=tuple)


def plan_run(catalog: Catalog, run: int) -> RunPlan:
    """Place every bogie of the run's consist in time so the catalog's windows line up."""
    info = catalog.run_info(run)
    if info.is_calibration:
        raise ParameterError(f"run {run} is a calibration run; use tone_for_test()")
    if info.speed_kmh is None:
        raise ParameterError(f"run {run} has no logged speed")
    wins = catalog.run_windows(run)
    cons = catalog.consist(info.test).vehicles
    v = float(info.speed_kmh) / 3.6
    lead_win: dict[str, Window] = {}
    trail_win: dict[str, Window] = {}
    artic: dict[int, Window] = {}
    for w in wins:
        kind = w.kind
        for i, part in enumerate(w.parts):
            if part.articulated is not None:
                artic[part.articulated] = w
                continue
            if kind == "lead" or (kind == "pair" and i == 1):
                lead_win[part.label] = w
            elif kind == "trail" or (kind == "pair" and i == 0):
                trail_win[part.label] = w
    centres: list[float | None] = []
    ids = [str(r.short_id) for r in cons]
    for sid in ids:
        lw, tw = lead_win.get(sid), trail_win.get(sid)
        if lw is not None and tw is not None:
            centres.append((lw.end_s + tw.start_s) / 2)
        elif lw is not None:
            centres.append(lw.end_s)
        elif tw is not None:
            centres.append(tw.start_s)
        else:
            centres.append(None)
    known = [i for i, c in enumerate(centres) if c is not None]
    if not known:
        raise InputError(catalog.file("windows"), f"run {run}: no window names a consist vehicle")
    ki = np.array(known, dtype=float)
    kc = np.array([centres[i] for i in known], dtype=float)
    step = float(np.mean(np.diff(kc) / np.diff(ki))) if len(known) > 1 else 0.6
    bogies: list[PlacedBogie] = []
    for i, (row, sid) in enumerate(zip(cons, ids, strict=True)):
        preset, load, kind = vehicle_model(row)
        if sid == "18" or row.vehicle_class == "AQYY":
            if not artic:
                continue
            ts = {n: (w.start_s + w.end_s) / 2 for n, w in artic.items() if n >= 2}
            if 1 in artic and 2 in ts:
                sp = (ts[3] - ts[2]) if 3 in ts else 0.4
                ts[1] = ts[2] - sp
            for n in sorted(ts):
                bogies.append(PlacedBogie(f"18({n})", f"articulated {n}", preset, load, float(ts[n])))
            continue
        c = centres[i]
        if c is None:
            c = float(np.interp(i, ki, kc, left=kc[0] - step * (ki[0] - i), right=kc[-1] + step * (i - ki[-1])))
            if i < ki[0]:
                c = kc[0] - step * (ki[0] - i)
            elif i > ki[-1]:
                c = kc[-1] + step * (i - ki[-1])
        half = BOGIE_CENTRES_M[kind] / 2 / v
        bogies.append(PlacedBogie(sid, "lead", preset, load, float(c - half)))
        bogies.append(PlacedBogie(sid, "trail", preset, load, float(c + half)))
    end_s = max(w.end_s for w in wins) + TAIL_S
    return RunPlan(run=run, test=info.test, site=info.site, speed_kmh=float(info.speed_kmh),
                   date=str(info.date), tape=str(info.tape or ""),
                   position=str(info.channel16_position or ""), n_samples=int(round(end_s * FS)),
                   bogies=tuple(bogies), windows=wins)
