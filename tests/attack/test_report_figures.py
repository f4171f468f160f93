"""What the attack report's figures draw (no simulation)."""

from __future__ import annotations

from types import SimpleNamespace

import matplotlib
import numpy as np
import xarray as xr

from phalanx.attack._report import inside_reach, plot_history

matplotlib.use("Agg")


def test_an_attack_curve_ends_at_its_window_instead_of_dropping_to_zero():
    t = np.linspace(0.0, 1.0, 11)
    reach = SimpleNamespace(t_start=0.2, t_end=1.0)
    drawn = inside_reach(t, np.ones_like(t), reach)
    assert np.isnan(drawn[[0, 1, -1]]).all()  # before the window, and at its (open) end
    assert (drawn[2:-1] == 1.0).all()


def test_the_history_axis_counts_whole_iterations():
    import matplotlib.pyplot as plt

    history = xr.Dataset({"objective": (("restart", "iteration"), [[0.1, 0.2]])})
    fig, ax = plt.subplots()
    plot_history(ax, history, sinusoid_value=0.15)
    fig.canvas.draw()
    ticks = [x for x in ax.get_xticks() if ax.get_xlim()[0] <= x <= ax.get_xlim()[1]]
    assert ticks and all(float(x).is_integer() for x in ticks), ticks
    plt.close(fig)
