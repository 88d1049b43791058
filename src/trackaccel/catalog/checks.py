"""Cross-table checks of the catalog: every reference between its tables resolves and agrees.

Each raises :class:`~trackaccel.errors.InputError` naming the file, the CSV line and the column.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING, Any, NoReturn

import polars as pl

from trackaccel.catalog.rows import parse_vehicles
from trackaccel.catalog.schema import KNOWN_UNLISTED_WINDOWS, RESULT_HEADER_ALIASES
from trackaccel.errors import InputError

if TYPE_CHECKING:
    from trackaccel.catalog import Catalog


def _fail(cat: Catalog, table: str, row: dict[str, Any], field_: str, problem: str) -> NoReturn:
    raise InputError(cat.file(table), problem, line=row["_line"], field=field_)


def _rows(df: pl.DataFrame) -> Iterable[dict[str, Any]]:
    return df.iter_rows(named=True)


def _check_runs(cat: Catalog) -> None:
    days = {r["test"]: r for r in _rows(cat.test_days)}
    for r in _rows(cat.runs):
        if r["test"] not in days:
            _fail(cat, "runs", r, "test", f"test {r['test']} is not in test_days.csv")
        d = days[r["test"]]
        if r["date"] != d["date"]:
            _fail(cat, "runs", r, "date", f"date {r['date']} differs from test {r['test']}'s date {d['date']}")
        if r["is_calibration"] and r["speed_kmh"] is not None:
            _fail(cat, "runs", r, "speed_kmh", "a calibration run has a speed")
        if not r["is_calibration"] and r["speed_kmh"] is None:
            _fail(cat, "runs", r, "speed_kmh", "missing speed for a test run")
    # test_days must be exactly what runs.csv implies
    for t, d in days.items():
        sub = cat.runs.filter(pl.col("test") == t)
        expect = {
            "sites": "|".join(str(s) for s in sorted(set(sub["site"].to_list()))),
            "tape": "|".join(sorted(set(sub["tape"].to_list()))),
            "calibration_run": (sub.filter(pl.col("is_calibration"))["run"].to_list() or [None])[0],
            "first_run": sub["run"].min() if sub.height else None,
            "last_run": sub["run"].max() if sub.height else None,
            "n_runs": sub.height,
        }
        for k, v in expect.items():
            if d[k] != v:
                _fail(cat, "test_days", d, k, f"{d[k]!r} disagrees with runs.csv, which gives {v!r}")


def _check_consists(cat: Catalog) -> None:
    days = {r["test"]: r["date"] for r in _rows(cat.test_days)}
    seen: dict[tuple[int, str], int] = {}
    for r in _rows(cat.consists):
        if r["test"] not in days:
            _fail(cat, "consists", r, "test", f"test {r['test']} is not in test_days.csv")
        if r["date"] != days[r["test"]]:
            _fail(cat, "consists", r, "date", f"date {r['date']} differs from test {r['test']}'s date {days[r['test']]}")
        k = (r["test"], r["short_id"])
        if k in seen:
            _fail(cat, "consists", r, "short_id", f"short id {r['short_id']} appears twice in test {r['test']} (first on line {seen[k]})")
        seen[k] = r["_line"]


def _short_ids(cat: Catalog) -> dict[int, set[str]]:
    out: dict[int, set[str]] = {}
    for r in _rows(cat.consists):
        out.setdefault(r["test"], set()).add(r["short_id"])
    return out


def _check_windows(cat: Catalog) -> None:
    runs = {r["run"]: r for r in _rows(cat.runs)}
    ids = _short_ids(cat)
    for r in _rows(cat.windows):
        run = runs.get(r["run"])
        if run is None:
            _fail(cat, "windows", r, "run", f"run {r['run']} is not in runs.csv")
        for f_, rf in (("test", "test"), ("site", "site"), ("speed_kmh_listed", "speed_kmh")):
            if r[f_] != run[rf]:
                _fail(cat, "windows", r, f_, f"{r[f_]} differs from runs.csv ({rf} = {run[rf]} for run {r['run']})")
        if r["run_label"] != f"{r['run']}S":
            _fail(cat, "windows", r, "run_label", f"label {r['run_label']} does not belong to run {r['run']}")
        if r["end_ksample"] <= r["start_ksample"]:
            _fail(cat, "windows", r, "end_ksample", f"window ends ({r['end_ksample']}) at or before its start ({r['start_ksample']})")
        for part in parse_vehicles(r["vehicles"]):
            if part.short_id not in ids.get(r["test"], set()):
                _fail(cat, "windows", r, "vehicles", f"vehicle {part.label} is not in test {r['test']}'s consist")


def _check_peaks(cat: Catalog) -> None:
    runs = {r["run"]: r for r in _rows(cat.runs)}
    wins = {(r["run"], r["letter"]): r for r in _rows(cat.windows)}
    ids = _short_ids(cat)
    for r in _rows(cat.peak_displacements):
        run = runs.get(r["run"])
        if run is None:
            _fail(cat, "peak_displacements", r, "run", f"run {r['run']} is not in runs.csv")
        for f_ in ("test", "site", "speed_kmh"):
            if r[f_] != run[f_]:
                _fail(cat, "peak_displacements", r, f_, f"{r[f_]} differs from runs.csv ({f_} = {run[f_]} for run {r['run']})")
        if r["run_id"] != f"R{r['run']}{r['letter']}":
            _fail(cat, "peak_displacements", r, "run_id", f"{r['run_id']} does not match run {r['run']} letter {r['letter']}")
        if r["window_to"] <= r["window_from"]:
            _fail(cat, "peak_displacements", r, "window_to", f"window ends ({r['window_to']}) at or before its start ({r['window_from']})")
        w = wins.get((r["run"], r["letter"]))
        if w is None:
            if (r["run"], r["letter"]) not in KNOWN_UNLISTED_WINDOWS:
                _fail(cat, "peak_displacements", r, "letter", f"window {r['letter']} of run {r['run']} is not in windows.csv")
        elif r["window_to"] > (w["end_ksample"] - w["start_ksample"]) * 1000:
            _fail(cat, "peak_displacements", r, "window_to", f"{r['window_to']} lies beyond the end of block {r['run_id']} ({(w['end_ksample'] - w['start_ksample']) * 1000} samples)")
        sid = RESULT_HEADER_ALIASES.get(r["vehicle"], r["vehicle"])
        if sid not in ids.get(r["test"], set()):
            _fail(cat, "peak_displacements", r, "vehicle", f"vehicle {r['vehicle']} is not in test {r['test']}'s consist")


def _check_calibration(cat: Catalog) -> None:
    runs = {r["run"]: r for r in _rows(cat.runs)}
    for r in _rows(cat.calibration):
        run = runs.get(r["run"])
        if run is None:
            _fail(cat, "calibration", r, "run", f"run {r['run']} is not in runs.csv")
        if not run["is_calibration"]:
            _fail(cat, "calibration", r, "run", f"run {r['run']} is not a calibration run in runs.csv")
        for f_ in ("test", "site"):
            if r[f_] != run[f_]:
                _fail(cat, "calibration", r, f_, f"{r[f_]} differs from runs.csv ({f_} = {run[f_]})")
        diff = r["max_pos_voltage_v"] - r["max_neg_voltage_v"]
        if abs(diff - r["difference_v"]) > 0.002:  # printed to 3 decimals from 4-decimal voltages
            _fail(cat, "calibration", r, "difference_v", f"{r['difference_v']} V is not max_pos - max_neg = {diff:.4f} V")


def _check_refs(cat: Catalog) -> None:
    runs = set(cat.runs["run"].to_list())
    for table in ("cork_blocks", "damping_peaks"):
        for r in _rows(cat.table(table)):
            if r["run"] is not None and r["run"] not in runs:
                _fail(cat, table, r, "run", f"run {r['run']} is not in runs.csv")
    for r in _rows(cat.cork_blocks):
        if (r["condition"] == "test run") != (r["run"] is not None):
            _fail(cat, "cork_blocks", r, "run", "a test-run reading needs a run number, and only a test run has one")


_CROSS_CHECKS: tuple[Callable[[Catalog], None], ...] = (
    _check_runs, _check_consists, _check_windows, _check_peaks, _check_calibration, _check_refs,
)
