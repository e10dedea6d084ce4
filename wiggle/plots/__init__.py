"""Figures of profiles, compliance ellipsoids and scores (the optional ``plot`` extra).

matplotlib is imported only when a figure is drawn (``pip install "wiggle[plot]"``);
without it every plot function raises :class:`PlotDependencyError` with the install hint.
Figures are drawn on an Agg canvas without pyplot (headless, no global state) and written
atomically in the format the output's suffix names (``.png``, ``.svg``, ``.pdf``).

- :func:`plot_profile`: the paper's Fig. 3 layout (perturbation above stiffness over time).
- :func:`plot_ellipsoids`: compliance ellipsoids in 3D along the trajectory, over time, or
  per trial beside the reference.
- :func:`plot_scores`: the paper's Fig. 4 a/b box plots with significance stars.
- :func:`plot_simulation`: a ``wiggle simulate`` result, realised against commanded.
"""

from wiggle.plots.backend import (
    FORMATS,
    INSTALL_HINT,
    FigureSize,
    PlotDependencyError,
    PlotResult,
    image_format,
    require_matplotlib,
)
from wiggle.plots.ellipsoids import VIEWS, parse_trials, plot_ellipsoids
from wiggle.plots.profile_plot import find_perturbation, plot_profile
from wiggle.plots.scores_plot import (
    DEFAULT_FACTORS,
    DEFAULT_METRICS,
    check_score_inputs,
    load_scores,
    parse_metrics,
    plot_scores,
    significance,
)
from wiggle.plots.simulation_plot import plot_simulation

__all__ = [
    "DEFAULT_FACTORS",
    "DEFAULT_METRICS",
    "FORMATS",
    "INSTALL_HINT",
    "VIEWS",
    "FigureSize",
    "PlotDependencyError",
    "PlotResult",
    "check_score_inputs",
    "find_perturbation",
    "image_format",
    "load_scores",
    "parse_metrics",
    "parse_trials",
    "plot_ellipsoids",
    "plot_profile",
    "plot_scores",
    "plot_simulation",
    "require_matplotlib",
    "significance",
]
