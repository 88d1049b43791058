"""``seat_history``: the template runs' lean path gives the reported rail-seat node's history
bit for bit as the full result does (``simulate(...).sleeper_rail_seat()``), with and without a
lost contact."""

from __future__ import annotations

import numpy as np
import pytest

from trackaccel.errors import ParameterError
from trackaccel.model.params import (
    DefectParams,
    ModelParams,
    RunParams,
    TrackParams,
    vehicle_preset,
)
from trackaccel.model.simulate import seat_history, simulate


@pytest.mark.parametrize("vehicle, defect, kb, speed", [
    ("gm", "site1", 25e6, 100.0),  # contact kept
    ("aqmh4247-empty", "site1", 15e6, 100.0),  # an empty wagon's wheel leaves the rail at the weld
    ("aqmh4228", "none", 40e6, 90.0),  # no defect: the model centre's sleeper
])
def test_seat_history_equals_the_full_result(vehicle, defect, kb, speed):
    p = ModelParams(track=TrackParams(kb=kb), vehicle=vehicle_preset(vehicle), run=RunParams(speed_kmh=speed),
                    defect=DefectParams(name=defect))
    full = simulate(p, energy=False, scheme="newmark", dt=2e-4, warn_liftoff=False)
    t, d, v, x, lost = seat_history(p, dt=2e-4)
    t0, d0, v0, x0 = full.sleeper_rail_seat()
    assert np.array_equal(t, t0) and np.array_equal(d, d0) and np.array_equal(v, v0)  # the same run, bit for bit
    assert x == x0
    assert lost == bool(np.min(full.contact_force) <= 0.0)


def test_seat_history_refuses_reverse_travel():
    p = ModelParams().replace(run__direction="reverse")
    with pytest.raises(ParameterError, match="forward"):
        seat_history(p, dt=2e-4)
