"""Model parameters through the one configuration check (trackaccel.schema, msgspec): every preset
round-trips through the TOML file unchanged, and each class of bad input is one line naming the
file and the key (a dotted path)."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

from trackaccel.errors import InputError, ParameterError
from trackaccel.io.params import load_params, save_params
from trackaccel.model.params import (
    VEHICLE_PRESETS,
    ContactParams,
    DefectParams,
    ModelParams,
    RunParams,
    TrackParams,
    VehicleParams,
    default_params,
    from_dict,
    to_dict,
)
from trackaccel.schema import FieldError


@pytest.mark.parametrize("vehicle", VEHICLE_PRESETS)
def test_every_preset_round_trips_through_toml(tmp_path, vehicle):
    p = default_params(vehicle).replace(
        track__kb_ends=tuple(30e6 + i for i in range(46)), contact__R1_tyre=-0.7,
        defect__name="site2", run__direction="reverse")
    q = load_params(save_params(p, tmp_path / "p.toml"))
    assert q == p
    assert to_dict(q) == to_dict(p)
    assert from_dict(to_dict(p)) == p


def test_integers_in_a_file_mean_the_same_floats(tmp_path):
    f = tmp_path / "ints.toml"
    f.write_text("[track]\nkb = 35000000\nn_sleepers = 23\n[run]\nspeed_kmh = 80\n[contact]\nR1_tyre = 'inf'\n",
                 encoding="utf-8")
    q = load_params(f)
    assert q.track.kb == 35e6 and type(q.track.kb) is float
    assert q.run.speed_kmh == 80.0 and type(q.run.speed_kmh) is float
    assert q.track.n_sleepers == 23 and type(q.track.n_sleepers) is int
    assert q.contact.R1_tyre == math.inf
    assert q == ModelParams().replace(run__speed_kmh=80.0)


@pytest.mark.parametrize(
    ("content", "field", "what"),
    [
        # unknown key
        ("[track]\nkbb = 1.0\n", "track.kbb", "unknown key in [track]; known: mr, EIr,"),
        ("[vehicle]\npreset = 'tgv'\n", "vehicle.preset", "unknown preset 'tgv'"),
        # wrong type
        ("[track]\nkb = 'soft'\n", "track.kb", "must be a number, got str 'soft'"),
        ("[track]\nn_sleepers = 23.5\n", "track.n_sleepers", "must be an integer, got float 23.5"),
        ("[run]\nspeed_kmh = true\n", "run.speed_kmh", "must be a number, got bool True"),
        ("[track]\nkb_ends = 3\n", "track.kb_ends", "must be a list, got int 3"),
        ("[track]\nsleeper_inertia = 'rod'\n", "track.sleeper_inertia",
         "must be one of 'treig4', 'trckv033', 'slender-rod', got 'rod'"),
        ("[track]\nsleeper_inertia = 3\n", "track.sleeper_inertia", "must be one of"),
        ("[defect]\nprofile = [['C', 0.0, 0.0]]\n", "defect.profile[0][0]", "must be one of 'A', 'B', got 'C'"),
        # out of range
        ("[track]\nkb = -5.0\n", "track.kb", "must be >= 0, got -5.0"),
        ("[track]\nn_sleepers = 2\n", "track.n_sleepers", "must be >= 3, got 2"),
        ("[track]\nzeta_b = 11\n", "track.zeta_b", "must be <= 10, got 11"),
        ("[track]\nEIr = inf\n", "track.EIr", "must be finite, got inf"),
        ("[track]\nkb = nan\n", "track.kb", "must be finite, got nan"),
        ("[contact]\nnu = 0.5\n", "contact.nu", "must be <= 0.4999, got 0.5"),
        ("[run]\nend_bay = 0.5\n", "run.end_bay", "must exceed start_bay (1.0), got 0.5"),
        ("[run]\nend_bay = 23\n", "run.end_bay", "leading axle would leave the model"),
        ("[track]\nkb_ends = [1e6, -1.0]\n", "track.kb_ends[1]", "must be >= 0, got -1.0"),
        ("[track]\nsleeper_mass_fractions = [0.4, 0.4]\n", "track.sleeper_mass_fractions", "2*outer + centre must be 1"),
        # missing: a value a list must hold (no key of a section is required: defaults fill them)
        ("[track]\nsleeper_mass_fractions = [0.5]\n", "track.sleeper_mass_fractions", "needs 2 values, got 1"),
        ("[track]\nkb_ends = [1e6, 1e6]\n", "track.kb_ends", "needs 0 or 46 values (2 per sleeper), got 2"),
        ("[defect]\nprofile = [['A', 0.0]]\n", "defect.profile[0]", "needs 3 values, got 2"),
        ("[defect]\nprofile = []\n", "defect.profile", "needs at least 1 value, got 0"),
        ("[defect]\nname = ''\n", "defect.name", "must not be blank, got ''"),
        # a table that is not one
        ("track = 3\n", "track", "must be a table, got int 3"),
    ],
)
def test_each_bad_value_is_one_line_naming_file_and_key(tmp_path, content, field, what):
    f = tmp_path / "bad.toml"
    f.write_text(content, encoding="utf-8")
    with pytest.raises(InputError) as ei:
        load_params(f)
    msg = str(ei.value)
    assert "\n" not in msg
    assert msg.startswith(f"{f}: field '{field}': "), msg
    assert what in msg, msg
    assert ei.value.source == str(f) and ei.value.field == field


@pytest.mark.parametrize(
    ("make", "key", "what"),
    [
        (lambda: TrackParams(kb="35e6"), "track.kb", "must be a number, got str '35e6'"),
        (lambda: TrackParams(kb_ends=(1.0,) * 45 + (math.inf,)), "track.kb_ends[45]", "must be finite, got inf"),
        (lambda: TrackParams(rail_elements_per_bay=True), "track.rail_elements_per_bay", "must be an integer, got bool True"),
        (lambda: VehicleParams(I_pitch=-1.0), "vehicle.I_pitch", "must be > 0, got -1.0"),
        (lambda: VehicleParams(kind="bogus"), "vehicle.kind", "must be one of 'rigid', 'three_piece', got 'bogus'"),
        (lambda: ContactParams(R1_tyre=0.0), "contact.R1_tyre", "must be a non-zero number or inf"),
        (lambda: ContactParams(R1_tyre=math.nan), "contact.R1_tyre", "must be finite, got nan"),
        (lambda: RunParams(body_roll=0.3), "run.body_roll", "must be <= 0.2, got 0.3"),
        (lambda: DefectParams(profile=(("A", 0.0, 0.06),)), "defect.profile[0][2]", "must be <= 0.05, got 0.06"),
        (lambda: ModelParams(track=3), "track", "must be a TrackParams, got int"),
    ],
)
def test_objects_built_in_python_get_the_same_check(make, key, what):
    with pytest.raises(ParameterError) as ei:
        make()
    err = ei.value
    assert isinstance(err, FieldError) and err.key == key and what in err.problem
    assert str(err) == f"{key}: {err.problem}" and "\n" not in str(err)


def test_numpy_scalars_and_lists_are_read_as_plain_values():
    t = TrackParams(kb=np.float64(20e6), n_sleepers=np.int64(30), kb_ends=list(np.full(60, 1e7)),
                    sleeper_mass_fractions=[0.25, 0.5], kp_ends=np.full(60, 2e8))
    assert t.kp_ends == (2e8,) * 60 and type(t.kp_ends) is tuple
    assert type(t.kb) is float and type(t.n_sleepers) is int and t.n_sleepers == 30
    assert t.kb_ends == (1e7,) * 60 and all(type(v) is float for v in t.kb_ends)
    assert t.sleeper_mass_fractions == (0.25, 0.5)
    d = DefectParams(name="x.csv", profile=[["A", -0.2, 0], ["B", 0, -0.001]])
    assert d.profile == (("A", -0.2, 0.0), ("B", 0.0, -0.001))


def test_field_errors_survive_a_process_pool():
    try:
        TrackParams(kb=-1.0)
    except FieldError as err:
        back = pickle.loads(pickle.dumps(err))
        assert (back.key, back.problem, back.reason, back.value) == ("track.kb", err.problem, "range", -1.0)
        assert str(back) == str(err)
    else:  # pragma: no cover
        pytest.fail("kb = -1 was accepted")
