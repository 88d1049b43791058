"""Figures of the modal analysis return populated matplotlib Figures and refuse bad modes."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.figure import Figure

from trackaccel.errors import ParameterError
from trackaccel.model.modal import (
    frequency_vs_sleepers,
    modes,
    pinned_pinned_frequency,
    pinned_pinned_frequency_lumped,
    receptance,
)
from trackaccel.model.params import default_params
from trackaccel.plots.modal import (
    plot_frequency_vs_sleepers,
    plot_mode_shape,
    plot_receptance,
    sleeper_curve,
)


def test_sleeper_curve_passes_through_nodes_and_is_smooth_at_centre() -> None:
    q = np.array([-0.3, 1.0, 0.2, -0.5])
    y, w = sleeper_curve(q, 0.95, n=2001)  # step 0.5 mm: one-sided slope error ~3e-3
    assert w[0] == pytest.approx(q[0]) and w[-1] == pytest.approx(q[3])
    c = len(y) // 2
    assert y[c] == 0.0 and w[c] == pytest.approx(q[1])
    slope_l = (w[c] - w[c - 1]) / (y[c] - y[c - 1])
    slope_r = (w[c + 1] - w[c]) / (y[c + 1] - y[c])
    assert slope_l == pytest.approx(q[2], abs=0.01) and slope_r == pytest.approx(q[2], abs=0.01)


def test_mode_shape_figures() -> None:
    r = modes(n_modes=10)
    fig = plot_mode_shape(r, 5)
    assert isinstance(fig, Figure) and len(fig.axes) == 3
    assert "Mode 6" in fig.axes[0].get_title()
    assert len(fig.axes[0].lines) >= 5
    s = modes(component="sleeper")
    fig2 = plot_mode_shape(s, 2)
    assert "sleeper bending, symmetric" in fig2.axes[0].get_title()
    with pytest.raises(ParameterError):
        plot_mode_shape(r, 10)
    with pytest.raises(ParameterError):
        plot_mode_shape(r, -1)


def test_sweep_and_receptance_figures() -> None:
    sw = frequency_vs_sleepers(default_params(), [20, 21, 22], n_modes=4)
    fig = plot_frequency_vs_sleepers(sw)
    assert len(fig.axes) == 2 and len(fig.axes[0].lines) == 4
    with pytest.raises(ParameterError):
        plot_frequency_vs_sleepers(sw, modes=[7])
    p = default_params()
    f = np.linspace(100, 1200, 56)
    x = 12.5 * p.track.spacing
    H = receptance(p, f, ("A", x), ("A", x))
    fig = plot_receptance(f, {"midspan": H}, marks={
        "Eq. 2.2": pinned_pinned_frequency(p.track.EIr, p.track.mr, p.track.spacing),
        "model": pinned_pinned_frequency_lumped(p.track.EIr, p.track.mr, p.track.spacing)})
    assert len(fig.axes[0].lines) == 3
