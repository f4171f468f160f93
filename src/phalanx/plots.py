"""Figures of results: the paper's Figures 3-8 for one run, overlays for a comparison.

Every function takes a result Dataset (or, for the comparison overlays, a mapping of names to
results) and `ax=`, and returns the matplotlib Figure it drew on:

- `ax=None`: a new figure in the paper's layout, with its title and one legend (what
  `phalanx run` and `phalanx plot` write);
- one Axes per panel (a sequence or an array), e.g. from your own `plt.subplots`;
- a single Axes for a figure of several panels: they are overlaid, told apart by line style.

The look of a new figure is a `FigureOptions` (format, dpi, style "paper" or "screen",
titles): the figure functions take it as `options=` (default: the "screen" look, the user's
rcParams and a title), `write_figures` and `write_compare_figures` too (default:
`FigureOptions()`, PNG in the "paper" style: journal column widths, serif, no title). The paper
style is scoped to the call (matplotlib.rc_context): global rcParams are never changed.

Nothing here simulates; the functions use matplotlib's object-oriented API and work headless.

    fig, ax = plt.subplots()
    px.plots.formation_errors(ds, ax=ax)
    px.plots.write_figures(ds, "figs", options=px.plots.FigureOptions(format="pdf"))
"""

from .io._compare_figures import (
    compare_attack_estimates,
    compare_errors,
    compare_torques,
    compare_trajectories,
    compare_velocities,
    write_compare_figures,
)
from .io._figures import (
    FigureOptions,
    attack_estimates,
    formation_errors,
    impulse_attacks,
    rbf_outputs,
    torques,
    trajectories,
    write_figures,
)

__all__ = [
    "FigureOptions",
    "attack_estimates",
    "compare_attack_estimates",
    "compare_errors",
    "compare_torques",
    "compare_trajectories",
    "compare_velocities",
    "formation_errors",
    "impulse_attacks",
    "rbf_outputs",
    "torques",
    "trajectories",
    "write_compare_figures",
    "write_figures",
]
