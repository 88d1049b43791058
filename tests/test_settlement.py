"""Tests of trackaccel.settlement: readers, sums and regression (fast, no model), then the sweep
through the real model on a shortened track (directions, defect depth, perfect rail, totals,
Dask LocalCluster against the local pool, CLI JSON keys).
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import numpy as np
import pytest

from trackaccel import settlement as S
from trackaccel.errors import InputError, ParameterError

REPO = Path(__file__).resolve().parents[1]
TABLE_6_1 = REPO / "raw" / "catalog" / "traffic_spectrum.csv"


# ---------------------------------------------------------------------------------------------
# traffic table
# ---------------------------------------------------------------------------------------------


def test_table_6_1_reads_as_18_cells():
    cells = S.read_traffic(TABLE_6_1)
    assert len(cells) == 18
    # Table 6.1: 80 km/h westbound 14 t = 4534 bogies; the grand total of the table
    assert next(c for c in cells if c.direction == "westbound" and c.speed_kmh == 80 and c.axle_load_t == 14).bogies == 4534
    # row sums of Table 6.1: 14171 (80 km/h) + 8715 (100 km/h) + 528 (120 km/h)
    assert sum(c.bogies for c in cells) == 14171 + 8715 + 528
    assert {c.preset for c in cells} == {"aqmh4247-empty", "aqmh4247-14t", "aqmh4247-21t"}
    assert {c.model_direction for c in cells} == {"forward", "reverse"}


@pytest.mark.parametrize(
    "body, line, field",
    [
        ("direction,speed_kmh,axle_load_t,bogies\nwestbound,80,14,x\n", 2, "bogies"),
        ("direction,speed_kmh,axle_load_t,bogies\nnorthbound,80,14,3\n", 2, "direction"),
        ("direction,speed_kmh,axle_load_t,bogies\nwestbound,80,14,3\neastbound,nan,14,3\n", 3, "speed_kmh"),
        ("direction,speed_kmh,axle_load_t,bogies\nwestbound,80,-14,3\n", 2, "axle_load_t"),
        ("direction,speed_kmh,axle_load_t,bogies\nwestbound,80,14,2.5\n", 2, "bogies"),
        ("direction,speed_kmh,axle_load_t,bogies\nwestbound,80\n", 2, None),
        ("direction,speed_kmh,bogies\nwestbound,80,3\n", 1, None),
    ],
)
def test_bad_traffic_rows_name_file_line_field(tmp_path, body, line, field):
    p = tmp_path / "traffic.csv"
    p.write_text(body)
    with pytest.raises(InputError) as err:
        S.read_traffic(p)
    msg = str(err.value)
    assert str(p) in msg and f":{line}" in msg and "\n" not in msg
    if field:
        assert f"field '{field}'" in msg


@pytest.mark.parametrize("body", ["", "direction,speed_kmh,axle_load_t,bogies\n"])
def test_empty_traffic_table(tmp_path, body):
    p = tmp_path / "t.csv"
    p.write_text(body)
    with pytest.raises(InputError, match="empty|no rows"):
        S.read_traffic(p)


def test_missing_traffic_file(tmp_path):
    with pytest.raises(InputError, match="not found"):
        S.read_traffic(tmp_path / "nope.csv")


def test_axle_load_mapping():
    assert S.vehicle_for_axle_load(5.8) == ("aqmh4247-empty", None)
    assert S.vehicle_for_axle_load(14) == ("aqmh4247-14t", None)
    assert S.vehicle_for_axle_load(21.0) == ("aqmh4247-21t", None)
    assert S.vehicle_for_axle_load(18.0) == ("aqmh4247-21t", 18.0)
    with pytest.raises(ParameterError):
        S.vehicle_for_axle_load(0.0)


def test_rescaled_axle_load_gives_that_static_load():
    from trackaccel.model.params import ModelParams

    cell = S.TrafficCell("eastbound", 90.0, 18.0, 10)
    p = S.cell_params(ModelParams(), cell)
    assert p.vehicle.axle_load_t == pytest.approx(18.0, rel=1e-12)
    assert p.run.direction == "reverse" and p.run.speed_kmh == 90.0


# ---------------------------------------------------------------------------------------------
# sums, rate, regression
# ---------------------------------------------------------------------------------------------


def test_total_energy_is_sum_of_cells_times_bogies():
    rng = np.random.default_rng(7)
    e = rng.uniform(0, 5, size=(6, 23, 2))
    b = [10, 0, 3, 4534, 1, 7]
    tot = S.total_energy(e, b)
    ref = sum(bi * ei for bi, ei in zip(b, e, strict=True))
    np.testing.assert_allclose(tot, ref, rtol=1e-13)
    with pytest.raises(ParameterError):
        S.total_energy(e, b[:-1])


def test_settlement_is_rate_times_energy():
    e = np.array([0.0, 1e6, 2.5e5])
    np.testing.assert_allclose(S.settlement_from_rate(e), [0.0, 23.8, 5.95], rtol=1e-12)
    np.testing.assert_allclose(S.settlement_from_rate(e, 10.0), [0.0, 10.0, 2.5], rtol=1e-12)
    with pytest.raises(ParameterError):
        S.settlement_from_rate(e, float("nan"))


def test_regression_recovers_a_known_line(tmp_path):
    # survey: baseline day 0, then 21 and 63 days; settlement = 0.4 mm + 23.8 mm/MJ x energy
    offsets = list(range(-5, 6))
    e_period = np.linspace(20e3, 120e3, len(offsets))  # J per 28 days
    rows = ["sleeper,date,settlement_mm"]
    d0 = dt.date(1990, 11, 20)
    for days in (0, 21, 63):
        for o, e in zip(offsets, e_period, strict=True):
            s = 0.0 if days == 0 else 0.4 + 23.8 * e * days / 28 / 1e6
            rows.append(f"{o},{(d0 + dt.timedelta(days=days)).isoformat()},{s:.9f}")
    rows.append("40,1990-12-11,9.9")  # a sleeper outside the model: skipped
    p = tmp_path / "survey.csv"
    p.write_text("\n".join(rows) + "\n")
    survey = S.read_survey(p)
    reg = S.regress_survey(survey, offsets, e_period)
    assert reg.slope_mm_per_mj == pytest.approx(23.8, rel=1e-6)
    assert reg.intercept_mm == pytest.approx(0.4, abs=1e-6)
    assert reg.r2 == pytest.approx(1.0, abs=1e-9)
    assert reg.n == 2 * len(offsets)


@pytest.mark.parametrize(
    "body, field",
    [
        ("sleeper,date,settlement_mm\n1,1990-13-01,2\n", "date"),
        ("sleeper,date,settlement_mm\n1.5,1990-11-01,2\n", "sleeper"),
        ("sleeper,date,settlement_mm\n1,1990-11-01,inf\n", "settlement_mm"),
    ],
)
def test_bad_survey_rows(tmp_path, body, field):
    p = tmp_path / "s.csv"
    p.write_text(body)
    with pytest.raises(InputError, match=f"field '{field}'"):
        S.read_survey(p)
