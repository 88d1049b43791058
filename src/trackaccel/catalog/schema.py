"""The catalog's table schemas: columns, dtypes, ranges, keys (one declaration per table).

Read through :func:`read_table` (:func:`trackaccel.io.tables.read_schema_table`); any violation
raises :class:`~trackaccel.errors.InputError` naming the file, the CSV line and the column.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import polars as pl

from trackaccel.io.tables import Column, read_schema_table

#: Sampling rate of the digitised records [Hz] (thesis sec. 4.7).
FS_HZ = 32_000
#: The catalog folder, relative to the working directory or to the repository root.
DEFAULT_CATALOG = "raw/catalog"
#: Result-table run-windows that have values but no window in the digitised listing (run 91's
#: listing is blank from F to T; shared README "Cross-checks" and corrections.md F9).
KNOWN_UNLISTED_WINDOWS: frozenset[tuple[int, str]] = frozenset({(91, "F"), (91, "J"), (91, "L")})
#: Vehicle headers of the result tables that are not consist short ids (corrections.md F13).
RESULT_HEADER_ALIASES: dict[str, str] = {"EMPT": "2742"}

_LETTERS = ("B", "D", "F", "H", "J", "L", "N", "P", "R", "T", "V", "X", "Z", "ZB", "ZD", "ZF", "ZH", "ZJ")
_DATE = r"\d{4}-\d{2}-\d{2}"


# ----------------------------------------------------------------------------------------------
# schema
# ----------------------------------------------------------------------------------------------


def _c(name: str, dtype: str, nullable: bool = False, **kw: Any) -> Column:
    if "allowed" in kw and kw["allowed"] is not None:
        kw["allowed"] = frozenset(kw["allowed"])
    return Column(name, dtype, nullable, **kw)


def _note(name: str) -> Column:
    return _c(name, "str", True)


@dataclass(frozen=True)
class TableSchema:
    """Schema of one catalog table: columns in order, and the columns that form its key."""

    name: str
    columns: tuple[Column, ...]
    key: tuple[str, ...] = ()

    @property
    def file(self) -> str:
        return f"{self.name}.csv"

    @property
    def column_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.columns)


SITE: dict[str, Any] = dict(min=1, max=4)
TEST: dict[str, Any] = dict(min=1, max=4)
RUN: dict[str, Any] = dict(min=1, max=999)
SPEED: dict[str, Any] = dict(min=0, max=200)

SCHEMAS: dict[str, TableSchema] = {
    s.name: s
    for s in [
        TableSchema(
            "test_days",
            (
                _c("test", "int", **TEST),
                _c("date", "str", pattern=_DATE),
                _c("sites", "str", pattern=r"[1-4](\|[1-4])*"),
                _c("tape", "str", pattern=r"PG\d+"),
                _c("calibration_run", "int", **RUN),
                _c("first_run", "int", **RUN),
                _c("last_run", "int", **RUN),
                _c("n_runs", "int", min=1, max=999),
            ),
            key=("test",),
        ),
        TableSchema(
            "runs",
            (
                _c("run", "int", **RUN),
                _c("test", "int", **TEST),
                _c("date", "str", pattern=_DATE),
                _c("site", "int", **SITE),
                _c("tape", "str", pattern=r"PG\d+"),
                _c("tape_count", "int", min=0, max=99999),
                _c("speed_kmh", "int", True, **SPEED),
                _c("channel15_position", "str"),
                _c("channel16_position", "str"),
                _c("is_calibration", "bool"),
                _c("in_digitised_listing", "bool"),
                _note("speed_raw"),
                _note("tape_raw"),
                _note("channel15_raw"),
                _note("channel16_raw"),
                _note("flag"),
            ),
            key=("run",),
        ),
        TableSchema(
            "consists",
            (
                _c("test", "int", **TEST),
                _c("date", "str", pattern=_DATE),
                _c("position", "int", min=1, max=99),
                _c("vehicle_id", "str"),
                _c("vehicle_class", "str", True),
                _c("vehicle_number", "int", min=0, max=99999),
                _c("short_id", "str"),
                _c("total_mass_t", "float", True, min=0, max=500),
                _c("axle_load_t", "float", True, min=0, max=40),
                _note("note"),
                _note("flag"),
                _note("raw_row"),
            ),
            key=("test", "position"),
        ),
        TableSchema(
            "windows",
            (
                _c("run", "int", **RUN),
                _c("run_label", "str", pattern=r"\d+S"),
                _c("test", "int", **TEST),
                _c("site", "int", **SITE),
                _c("speed_kmh_listed", "int", **SPEED),
                _c("letter", "str", allowed=_LETTERS),
                _c("vehicles", "str", pattern=r"[^|]+(\|[^|]+)*"),
                _c("kind", "str", allowed=("lead", "pair", "trail", "articulated bogie")),
                _c("start_ksample", "int", min=0, max=10_000),
                _c("end_ksample", "int", min=0, max=10_000),
                _note("vehicles_raw"),
                _note("letter_raw"),
                _c("source_line", "int", True, min=1),
                _note("flag"),
            ),
            key=("run", "letter"),
        ),
        TableSchema(
            "peak_displacements",
            (
                _c("run", "int", **RUN),
                _c("letter", "str", allowed=_LETTERS),
                _c("run_id", "str", pattern=r"R\d+[A-Z]+"),
                _c("site", "int", **SITE),
                _c("test", "int", **TEST),
                _c("speed_kmh", "int", **SPEED),
                _c("output_file", "str", pattern=r"E\d{4}"),
                _c("window_from", "int", min=0, max=1_000_000),
                _c("window_to", "int", min=0, max=1_000_000),
                _c("column_index", "int", min=1, max=12),
                _c("vehicle", "str"),
                _c("vehicle_column", "int", min=1, max=3),
                _c("displacement_mm", "float", min=0, max=50),
                _note("vehicle_header_raw"),
                _note("run_id_raw"),
                _c("speed_raw", "int", True),
                _c("table_no", "int", True, min=1),
                _c("source_line", "int", True, min=1),
                _note("flag"),
            ),
            key=("run", "letter", "column_index"),
        ),
        TableSchema(
            "calibration",
            (
                _c("run", "int", **RUN),
                _c("test", "int", **TEST),
                _c("site", "int", **SITE),
                _c("max_pos_voltage_v", "float", min=0, max=10),
                _c("max_neg_voltage_v", "float", min=-10, max=0),
                _c("difference_v", "float", min=1e-6, max=20),
                _c("accelerometer_factor", "float", min=0.5, max=2),
                _c("calibration_factor", "float", min=1, max=1e6),
                _note("flag"),
            ),
            key=("run",),
        ),
        TableSchema(
            "cork_blocks",
            (
                _c("run", "int", True, **RUN),
                _c("condition", "str", allowed=("crawl", "passenger train", "test run")),
                _c("speed_kmh", "int", True, **SPEED),
                _c("site", "int", **SITE),
                _c("max_displacement_mm", "float", min=0, max=50),
                _note("speed_raw"),
                _note("flag"),
            ),
            key=("condition", "run", "site"),
        ),
        TableSchema(
            "site_displacements_110",
            (
                _c("source", "str", allowed=(
                    "GM locomotive (double-integrated accelerometer)",
                    "AQMH 4228 (double-integrated accelerometer)",
                    "cork block (whole train, maximum)",
                )),
                _c("site", "int", **SITE),
                _c("speed_kmh", "int", **SPEED),
                _c("displacement_mm", "float", min=0, max=50),
            ),
            key=("source", "site"),
        ),
        TableSchema(
            "damping_peaks",
            (
                _c("table", "str"),
                _c("run", "int", **RUN),
                _c("site", "int", **SITE),
                _c("series", "str", allowed=("upper", "lower")),
                _c("peak_1st_x0_v", "float", min=-100, max=100),
                _c("peak_3rd_x2_v", "float", min=-100, max=100),
                _c("n_cycles", "int", min=1, max=100),
                _note("source_lines"),
                _note("flag"),
            ),
            key=("run", "series"),
        ),
        TableSchema(
            "vehicles",
            (
                _c("group", "str", allowed=("locomotive", "3 piece bogie", "primary suspension bogie")),
                _c("vehicle", "str"),
                _c("load_condition", "str", True),
                _c("model_form", "str", True),
                _c("mv_half_body_bolster_t", "float", min=0, max=200),
                _c("mb_bogie_or_sideframe_kg", "float", min=0, max=1e5),
                _c("mb_count", "int", min=1, max=4),
                _c("mu_wheel_kg", "float", min=0, max=1e4),
                _c("ma_axle_kg", "float", min=0, max=1e4),
                _c("axs_wheel_spacing_m", "float", min=0.5, max=5),
                _c("bogie_centres_m", "float", min=1, max=50),
                _note("note"),
                _note("flag"),
            ),
            key=("vehicle", "load_condition", "model_form"),
        ),
        TableSchema(
            "traffic_spectrum",
            (
                _c("direction", "str", allowed=("westbound", "eastbound")),
                _c("speed_kmh", "int", **SPEED),
                _c("axle_load_t", "float", min=0, max=40),
                _c("bogies", "int", min=0, max=10_000_000),
                _note("flag"),
            ),
            key=("direction", "speed_kmh", "axle_load_t"),
        ),
        TableSchema(
            "track_parameters",
            (
                _c("symbol", "str"),
                _c("parameter", "str"),
                _c("site", "str", allowed=("all", "1", "2", "3", "4", "3/4")),
                _c("value", "float", min=0),
                _c("unit", "str"),
                _note("note"),
            ),
            key=("symbol", "site"),
        ),
    ]
}

TABLES: tuple[str, ...] = tuple(SCHEMAS)


# ----------------------------------------------------------------------------------------------
# reading one table
# ----------------------------------------------------------------------------------------------


def read_table(path: str | os.PathLike[str], schema: TableSchema) -> pl.DataFrame:
    """Read and validate one CSV against its schema (no cross-table checks).

    Through :func:`trackaccel.io.tables.read_schema_table`: the dtypes are the schema's, declared
    once in :data:`SCHEMAS`; a UTF-8 byte-order mark is accepted.

    Parameters
    ----------
    path : path-like
        The CSV file.
    schema : TableSchema
        Its schema.

    Returns
    -------
    polars.DataFrame
        Typed columns in schema order, plus ``_line`` (the CSV line number of each row).

    Raises
    ------
    InputError
        Missing or empty file, wrong header, a truncated or over-long row, a cell of the wrong
        type, a missing required value, an out-of-range or disallowed value, a duplicate key.
    """
    return read_schema_table(path, schema.columns, key=schema.key, what="catalog table")
