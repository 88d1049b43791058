"""Template responses (trackaccel.estimate.templates): the content key of the in-process memo."""

from __future__ import annotations

import numpy as np
import pytest

from trackaccel.errors import ParameterError
from trackaccel.estimate.templates import BogieSpec, bogie_response, same_physics


def test_bogies_of_different_owners_share_one_response():
    # GM43 and GM44 of a consist are the same bogie to the model: one simulation serves both
    a = bogie_response(BogieSpec("gm", 19.3, "GM43"), 100.0, 1, 30e6)
    b = bogie_response(BogieSpec("gm", 19.3, "GM44"), 100.0, 1, 30e6)
    assert a is b
    assert same_physics(BogieSpec("gm", 19.3, "GM43")) == BogieSpec("gm", 19.3)
    # ... but not a bogie that differs in what the model sees (its load)
    c = bogie_response(BogieSpec("gm", 20.3, "GM44"), 100.0, 1, 30e6)
    assert c is not a
    assert c.disp.max() > a.disp.max()
    assert np.array_equal(a.disp, bogie_response(BogieSpec("gm", 19.3), 100.0, 1, 30e6).disp)


def test_a_bad_bogie_is_named_by_its_owner():
    with pytest.raises(ParameterError, match="GM99"):
        bogie_response(BogieSpec("gm", 1.0, "GM99"), 100.0, 1, 30e6)
