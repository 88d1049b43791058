"""The context of a record from the catalog: a 1990 run's consist placed in time, speed, site.

Kept apart from :mod:`trackaccel.estimate.context` because the bogie plan comes from
:func:`trackaccel.synth.recording.plan_run` (which builds on the templates of this package).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from trackaccel.bogie_plan import plan_run
from trackaccel.errors import ParameterError
from trackaccel.estimate.context import RecordContext
from trackaccel.estimate.templates import BogieSpec


def run_bogies(catalog, run: int) -> tuple[dict[str, Any], ...]:
    """Every bogie of a run placed in time from the catalog (consist, windows, speed).

    Returns
    -------
    tuple of dict
        ``owner``, ``which``, ``preset``, ``axle_load_t`` [t] and ``t_centre_s`` [s from the
        record start], in passing order (:func:`trackaccel.synth.recording.plan_run`).
    """
    plan = plan_run(catalog, run)
    return tuple(sorted((b.to_dict() for b in plan.bogies), key=lambda b: b["t_centre_s"]))


def whole_run_context(bogies: Iterable[dict[str, Any]], n: int, fs: float, speed_kmh: float,
                      site: int) -> dict[str, Any]:
    """The ``model-fit`` parameters of a whole run record: the bogies whose centre passes within
    the record (half a second of margin), their passing times, the run's speed and site.

    Bogies are ``(preset, axle_load_t)`` tuples so the history stays JSON-serialisable.
    """
    dur = n / fs
    sel = [b for b in bogies if -0.5 <= float(b["t_centre_s"]) <= dur + 0.5]
    if not sel:
        raise ParameterError(f"no bogie of the run passes within the record ({dur:.3f} s)")
    return {"bogies": tuple((str(b["preset"]), None if b["axle_load_t"] is None else float(b["axle_load_t"]))
                            for b in sel),
            "t_guess_s": tuple(float(b["t_centre_s"]) for b in sel),
            "speed_kmh": float(speed_kmh), "site": int(site)}


def run_record_context(bogies: Iterable[dict[str, Any]], n: int, fs: float, speed_kmh: float, site: int,
                       source: str) -> RecordContext:
    """:class:`RecordContext` of a whole run record from its placed bogies (:func:`run_bogies`)."""
    sel = [b for b in bogies if -0.5 <= float(b["t_centre_s"]) <= n / fs + 0.5]
    if not sel:
        raise ParameterError(f"no bogie of the run passes within the record ({n / fs:.3f} s)")
    specs = tuple(BogieSpec(str(b["preset"]), None if b["axle_load_t"] is None else float(b["axle_load_t"]),
                            str(b.get("owner", ""))) for b in sel)
    return RecordContext(bogies=specs, speed_kmh=float(speed_kmh), site=int(site),
                         t_guess_s=tuple(float(b["t_centre_s"]) for b in sel), source=source)


def catalog_context(rec, catalog, run: int | None = None) -> tuple[RecordContext, str]:
    """The context of a record from a loaded catalog: its run (``run``, default the record's
    own), every bogie of that day's consist placed in time, the run's speed and site.

    A single-window record (``meta.extra["letter"]``, shorter than the run) is placed at its
    window. Raises :class:`ParameterError` / :class:`InputError` when the run gives no context.

    Returns
    -------
    (RecordContext, str)
        The context and a note on where it came from.
    """
    run = rec.meta.run if run is None else int(run)
    if run is None:
        raise ParameterError("the record names no run")
    info = catalog.run_info(int(run))
    bogies = run_bogies(catalog, int(run))
    wins = catalog.run_windows(int(run))
    offset = 0.0
    letter = str((rec.meta.extra or {}).get("letter") or "").strip().upper()
    run_end = max(w.end_s for w in wins)
    if letter and rec.n / rec.fs < 0.9 * run_end:  # a single-window record: starts at its window
        w = [w for w in wins if w.letter.upper() == letter]
        if not w:
            raise ParameterError(f"run {run} has no window {letter} in the catalog")
        offset = float(w[0].start_s)
    elif rec.n / rec.fs < 0.9 * run_end:
        raise ParameterError(f"the record ({rec.n / rec.fs:.3f} s) is shorter than run {run} "
                             f"({run_end:.3f} s to its last window) and names no window letter")
    shifted = [{**b, "t_centre_s": float(b["t_centre_s"]) - offset} for b in bogies]
    where = f"catalog run {run}" + (f", window {letter}" if offset else "")
    if info.speed_kmh is None:
        raise ParameterError(f"run {run} has no logged speed (a calibration run?)")
    ctx = run_record_context(shifted, rec.n, rec.fs, float(info.speed_kmh), info.site, where)
    note = f"{where}: {len(ctx.bogies)} bogies at {ctx.speed_kmh:g} km/h, site {ctx.site}"
    return ctx, note


__all__ = ["catalog_context", "run_bogies", "run_record_context", "whole_run_context"]
