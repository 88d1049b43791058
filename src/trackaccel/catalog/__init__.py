r"""The field-test catalog: one typed, validated loader for the thesis's field log and results.

The catalog is a folder of CSV files (``raw/catalog/`` in the repository; see its
``PROVENANCE.md``). Each table has a :class:`TableSchema` (column names, dtypes, nullability,
allowed values or ranges, key uniqueness) and the catalog as a whole has cross-table references
(every window's run exists in ``runs``, every result row's window exists in ``windows``, and so
on). Any violation raises :class:`~trackaccel.errors.InputError` naming the file, the CSV line
number (the header is line 1) and the column.

The package: :mod:`~trackaccel.catalog.schema` (the tables' schemas and :func:`read_table`),
:mod:`~trackaccel.catalog.checks` (the cross-table checks), :mod:`~trackaccel.catalog.classes`
(vehicle classes of the statistics), :mod:`~trackaccel.catalog.rows` (the typed rows the rooms
above receive: :class:`Run`, :class:`Window` with its parsed :class:`VehiclePart`\ s,
:class:`Consist`) and this module (the :class:`Catalog` and its loaders).

Examples
--------
>>> from trackaccel.catalog import load_catalog, vehicle_class
>>> cat = load_catalog()                                    # doctest: +SKIP
>>> cat.windows_for_run(97).select("letter", "start_sample", "end_sample")  # doctest: +SKIP
>>> vehicle_class("GM46"), vehicle_class("4228"), vehicle_class("18(2)")
('GM', 'AQMH 4228', 'other')

References
----------
Thesis, sections 4.1-4.8 and Appendix 3 (experimental log, digitised-data listing, result tables);
Table 4.1 (sec. 4.6), Table 4.2 (sec. 4.8), Table 4.3 (sec. 4.10), Tables 4.5-4.6 (sec. 4.11.5),
sec. 4.11.6, Table 4.8 (sec. 4.12), Table 6.1 (sec. 6.3).
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import polars as pl

from trackaccel.catalog.checks import _CROSS_CHECKS
from trackaccel.catalog.classes import VEHICLE_CLASSES, normalise_class, vehicle_class
from trackaccel.catalog.rows import (
    Consist,
    ConsistVehicle,
    Run,
    VehiclePart,
    Window,
    parse_vehicles,
)
from trackaccel.catalog.schema import (
    DEFAULT_CATALOG,
    FS_HZ,
    KNOWN_UNLISTED_WINDOWS,
    RESULT_HEADER_ALIASES,
    RUN,
    SCHEMAS,
    SITE,
    SPEED,
    TABLES,
    TEST,
    TableSchema,
    read_table,
)
from trackaccel.errors import InputError, ParameterError
from trackaccel.io.tables import Column

log = logging.getLogger("trackaccel")


@dataclass(frozen=True)
class Calibration:
    """One test day's calibration (Table 4.2).

    Attributes
    ----------
    test, run, site : int
    factor : float [m/s^2 per V]  the printed calibration factor
    factor_formula : float [m/s^2 per V]  ``1000 * 2 * 1.414 / difference_v * accelerometer_factor``
    difference_v : float [V]
    accelerometer_factor : float [-]
    flag : str or None
    """

    test: int
    run: int
    site: int
    factor: float
    factor_formula: float
    difference_v: float
    accelerometer_factor: float
    flag: str | None


@dataclass(frozen=True, eq=False)
class Catalog:
    """The validated catalog: one polars DataFrame per table (column ``_line`` = CSV line)."""

    path: Path
    test_days: pl.DataFrame
    runs: pl.DataFrame
    consists: pl.DataFrame
    windows: pl.DataFrame
    peak_displacements: pl.DataFrame
    calibration: pl.DataFrame
    cork_blocks: pl.DataFrame
    site_displacements_110: pl.DataFrame
    damping_peaks: pl.DataFrame
    vehicles: pl.DataFrame
    traffic_spectrum: pl.DataFrame
    track_parameters: pl.DataFrame

    def table(self, name: str) -> pl.DataFrame:
        if name not in SCHEMAS:
            raise ParameterError(f"unknown catalog table {name!r} (tables: {', '.join(TABLES)})")
        return getattr(self, name)

    def file(self, name: str) -> Path:
        """Path of a table's CSV (for provenance)."""
        return self.path / SCHEMAS[name].file

    # -- helpers ---------------------------------------------------------------------------
    def runs_for_site(self, site: int, *, include_calibration: bool = False) -> pl.DataFrame:
        """Runs logged at ``site`` (1-4), in run order; calibration runs only if asked."""
        _check_site(site)
        df = self.runs.filter(pl.col("site") == site)
        if not include_calibration:
            df = df.filter(~pl.col("is_calibration"))
        return df.sort("run")

    def run(self, run: int) -> dict[str, Any]:
        """The log row of one run as a dict (raises ParameterError if the run is not logged)."""
        df = self.runs.filter(pl.col("run") == run)
        if df.height == 0:
            raise ParameterError(f"run {run} is not in the run log ({self.file('runs')})")
        return df.row(0, named=True)

    def windows_for_run(self, run: int) -> pl.DataFrame:
        """The bogie windows of a digitised run, in passing order, with sample ranges at 32 kHz.

        Returns
        -------
        polars.DataFrame
            The ``windows`` columns plus ``start_sample``, ``end_sample`` [samples at 32 kHz,
            from the start of the digitised run record; ``end_sample`` exclusive], ``start_s``,
            ``end_s`` [s] and ``fs_hz``.
        """
        self.run(run)
        df = self.windows.filter(pl.col("run") == run)
        if df.height == 0:
            raise ParameterError(f"run {run} has no windows in the digitised data listing")
        return df.with_columns(
            start_sample=pl.col("start_ksample") * 1000,
            end_sample=pl.col("end_ksample") * 1000,
            start_s=pl.col("start_ksample") * 1000 / FS_HZ,
            end_s=pl.col("end_ksample") * 1000 / FS_HZ,
            fs_hz=pl.lit(FS_HZ, dtype=pl.Int64),
        ).sort("start_ksample", maintain_order=True)

    def consist_for_test(self, test: int) -> pl.DataFrame:
        """The test day's consist, vehicles in running order, with axle loads [t] and class."""
        df = self.consists.filter(pl.col("test") == test)
        if df.height == 0:
            raise ParameterError(f"test {test} has no consist (tests: 1-4)")
        return df.sort("position").with_columns(
            stats_class=pl.col("vehicle_id").map_elements(vehicle_class, return_dtype=pl.String)
        )

    def calibration_for_test(self, test: int) -> Calibration:
        """Table 4.2's calibration for a test day (tests 1-3; test 4 has none in the thesis)."""
        df = self.calibration.filter(pl.col("test") == test)
        if df.height == 0:
            day = self.test_days.filter(pl.col("test") == test)
            run = day["calibration_run"][0] if day.height else None
            raise ParameterError(
                f"test {test} has no calibration in Table 4.2 ({self.file('calibration')})"
                + (f"; its calibration run {run} must be calibrated from the tone" if run else "")
            )
        r = df.row(0, named=True)
        return Calibration(
            test=r["test"], run=r["run"], site=r["site"], factor=r["calibration_factor"],
            factor_formula=1000.0 * 2 * 1.414 / r["difference_v"] * r["accelerometer_factor"],
            difference_v=r["difference_v"], accelerometer_factor=r["accelerometer_factor"], flag=r["flag"],
        )

    # -- typed rows (what the rooms above use) -------------------------------------------
    def run_info(self, run: int) -> Run:
        """The log row of one run (raises ParameterError if the run is not logged)."""
        return Run.from_row(self.run(run))

    def run_windows(self, run: int) -> tuple[Window, ...]:
        """The bogie windows of a digitised run in passing order, each with its parsed vehicles
        (:meth:`windows_for_run` as typed rows)."""
        return tuple(Window.from_row(r, FS_HZ) for r in self.windows_for_run(run).iter_rows(named=True))

    def consist(self, test: int) -> Consist:
        """The test day's consist in running order (:meth:`consist_for_test` as typed rows)."""
        return Consist(test=int(test), vehicles=tuple(
            ConsistVehicle.from_row(r) for r in self.consist_for_test(test).iter_rows(named=True)))

    def test_for_run(self, run: int) -> int:
        return int(self.run(run)["test"])

    def measured_table(self) -> pl.DataFrame:
        """The thesis's measured peak displacements with ``vehicle_class`` added."""
        return self.peak_displacements.with_columns(
            vehicle_class=pl.col("vehicle").map_elements(vehicle_class, return_dtype=pl.String)
        )


def _check_site(site: int) -> None:
    if site not in (1, 2, 3, 4):
        raise ParameterError(f"site must be 1, 2, 3 or 4, got {site!r}")


def resolve_catalog_path(path: str | os.PathLike[str] | None = DEFAULT_CATALOG) -> Path:
    """Resolve a catalog folder: as given, else relative to the repository root.

    ``TRACKACCEL_CATALOG`` in the environment replaces the default.
    """
    if path is None or os.fspath(path) == DEFAULT_CATALOG:
        path = os.environ.get("TRACKACCEL_CATALOG", DEFAULT_CATALOG)
    p = Path(path)
    if p.is_dir() or p.is_absolute():
        return p
    repo = Path(__file__).resolve().parents[3] / p
    return repo if repo.is_dir() else p


def load_table(name: str, path: str | os.PathLike[str] | None = DEFAULT_CATALOG) -> pl.DataFrame:
    """Read and validate one table of a catalog folder (its own schema only).

    Parameters
    ----------
    name : str
        Table name, one of :data:`TABLES` (``"runs"``, ``"windows"``, ...).
    path : path-like
        The catalog folder.
    """
    if name not in SCHEMAS:
        raise ParameterError(f"unknown catalog table {name!r} (tables: {', '.join(TABLES)})")
    folder = resolve_catalog_path(path)
    return read_table(folder / SCHEMAS[name].file, SCHEMAS[name])


def load_catalog(path: str | os.PathLike[str] | None = DEFAULT_CATALOG) -> Catalog:
    """Read, validate and cross-check every table of a catalog folder.

    Parameters
    ----------
    path : path-like, default ``"raw/catalog"``
        The folder. A relative path that does not exist in the working directory is looked up
        from the repository root.

    Returns
    -------
    Catalog

    Raises
    ------
    InputError
        Naming the file, the CSV line and the column of the first violation found.
    """
    folder = resolve_catalog_path(path)
    if not folder.is_dir():
        raise InputError(folder, "catalog folder not found")
    key = _stamp(folder)
    if key is not None and (hit := _LOADED.get(key)) is not None:
        return hit
    tables = {name: read_table(folder / s.file, s) for name, s in SCHEMAS.items()}
    cat = Catalog(path=folder, **tables)
    for check in _CROSS_CHECKS:
        check(cat)
    log.debug("catalog %s: %s", folder, {n: t.height for n, t in tables.items()})
    if key is not None:
        if len(_LOADED) >= _LOADED_MAX:
            _LOADED.pop(next(iter(_LOADED)))
        _LOADED[key] = cat
    return cat


#: Catalogs already read and validated in this process, keyed by :func:`_stamp`: a pipeline, a
#: batch and a report load the same folder many times (about 0.25 s each: twelve tables through
#: polars with their schema and cross-checks). A changed, added or removed table changes the key,
#: so a hit is the catalog the files hold now. Only catalogs that validated are kept; the Catalog
#: is frozen and its tables are polars frames, which are not changed in place.
_LOADED: dict[tuple, Catalog] = {}
_LOADED_MAX = 8


def _stamp(folder: Path) -> tuple | None:
    """(folder, and for each table its file's mtime [ns], size and inode), or None when a table
    file cannot be stat'ed (the read then reports it)."""
    parts: list[object] = [str(folder.resolve())]
    for s in SCHEMAS.values():
        try:
            st = (folder / s.file).stat()
        except OSError:
            return None
        parts.append((s.file, st.st_mtime_ns, st.st_size, st.st_ino))
    return tuple(parts)


__all__ = [
    "FS_HZ", "DEFAULT_CATALOG", "VEHICLE_CLASSES", "KNOWN_UNLISTED_WINDOWS", "Column", "TableSchema",
    "SCHEMAS", "TABLES", "Catalog", "Calibration", "load_catalog", "load_table", "read_table",
    "vehicle_class", "normalise_class", "resolve_catalog_path", "RESULT_HEADER_ALIASES", "SITE", "TEST", "RUN",
    "SPEED", "Run", "Window", "VehiclePart", "Consist", "ConsistVehicle", "parse_vehicles",
]
