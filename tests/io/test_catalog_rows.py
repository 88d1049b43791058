"""The catalog's typed rows (issue 9): runs, windows with their parsed vehicles, consists.

Checked against the catalog's own tables (the typed rows must say what the CSV rows say) and
against the listing's vehicle strings written out by hand.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from trackaccel.catalog import Run, VehiclePart, Window, load_catalog, parse_vehicles
from trackaccel.errors import ParameterError

CATALOG = Path(__file__).resolve().parents[2] / "raw" / "catalog"


@pytest.fixture(scope="module")
def cat():
    return load_catalog(CATALOG)


def test_vehicle_strings():
    assert parse_vehicles("4228") == (VehiclePart("4228", "4228"),)
    assert parse_vehicles("18(2)") == (VehiclePart("18(2)", "18", 2),)
    assert parse_vehicles("4247|4228") == (VehiclePart("4247", "4247"), VehiclePart("4228", "4228"))
    assert parse_vehicles("GM43 | 18(12)") == (VehiclePart("GM43", "GM43"), VehiclePart("18(12)", "18", 12))


def test_typed_rows_say_what_the_tables_say(cat):
    runs = sorted(set(cat.windows["run"].to_list()))
    assert len(runs) > 10
    for run in runs:
        rows = [{k: v for k, v in r.items() if k != "_line"} for r in cat.windows_for_run(run).to_dicts()]
        typed = cat.run_windows(run)
        assert [w.to_dict() for w in typed] == rows
        assert all(isinstance(w, Window) and w.parts == parse_vehicles(w.vehicles) for w in typed)
        # the sample range at 32 kHz: ksamples * 1000, times over the rate (thesis 4.7)
        assert all(w.start_sample == 1000 * w.start_ksample and w.end_s == w.end_sample / 32000 for w in typed)
        info = cat.run_info(run)
        assert isinstance(info, Run) and info.to_dict() == {k: v for k, v in cat.run(run).items() if k != "_line"}
    for test in (1, 2, 3, 4):
        c = cat.consist(test)
        assert [v.short_id for v in c.vehicles] == cat.consist_for_test(test)["short_id"].to_list()
        assert [v.position for v in c.vehicles] == sorted(v.position for v in c.vehicles)


def test_rows_are_frozen_and_still_read_as_the_old_dicts(cat):
    w = cat.run_windows(76)[0]
    with pytest.raises(AttributeError):
        w.letter = "Q"  # type: ignore[misc]
    assert w["letter"] == w.letter and w.get("nonexistent") is None
    with pytest.raises(KeyError):
        w["line"]  # not a column of the table
    with pytest.raises(ParameterError):
        cat.run_info(5)  # never logged
    # run 18's consist entry is the articulated AQYY; its windows name bogies 18(n)
    arts = [p for r in sorted(set(cat.windows["run"].to_list())) for x in cat.run_windows(r) for p in x.parts
            if p.articulated is not None]
    assert arts and {p.short_id for p in arts} == {"18"}
