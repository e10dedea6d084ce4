"""The paper's Fig. 3 for any profile: the perturbation over time above the stiffness.

Top panel: the perturbation ``p = x - x_m`` (eq. 1; m, base frame), components x, y, z,
read from the profile's source session (its ``source_file`` attribute, as stored or beside
the profile, and only when its SHA-256 is the one the profile recorded) or from a session the
caller names. A profile alone does not hold the perturbation (only its consequence), so when
no session is found the top panel shows the compliance semi-axes ``c1 >= c2 >= c3`` instead
(m; the windowed standard deviations the stiffness was computed from, clipped to
``[sigma_min, sigma_max]``), and a warning says so.

Bottom panel: the principal stiffnesses ``k1 <= k2 <= k3`` (eigenvalues of K; ``k1`` belongs
to the long compliance axis) and the diagonal ``K_xx, K_yy, K_zz``, N/m. In both panels the
warm-up (``valid`` false: the window is not full yet and ``K = K_max I``) is shaded and each
trial's end (the "done" press) is a dotted vertical line.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from wiggle.errors import InputError
from wiggle.files.profile import Profile, read_profile
from wiggle.files.provenance import file_sha256
from wiggle.files.session import SessionReader
from wiggle.files.session_input import open_session_input
from wiggle.params import Params
from wiggle.plots.backend import (
    FigureSize,
    PlotResult,
    check_plot_output,
    new_figure,
    require_matplotlib,
    save_figure,
)
from wiggle.plots.style import (
    AXIS_COLOURS,
    FONT_SIZE,
    PRINCIPAL_COLOURS,
    TRIAL_END_COLOUR,
    decimate,
    mark_trial_ends,
    shade_warm_up,
)

if TYPE_CHECKING:
    from matplotlib.figure import Figure

#: Trial numbers are written above the trial-end lines only up to this many trials.
MAX_TRIAL_LABELS = 12


@dataclass(frozen=True)
class Perturbation:
    """The perturbation of a session, for the top panel.

    Attributes
    ----------
    t : (N,) s.
    p : (N, 3) ``x - x_m``, m, base frame.
    source : the session (or session CSV) it was read from.
    """

    t: np.ndarray
    p: np.ndarray
    source: Path


def profile_params(profile: Profile) -> Params:
    """The parameters stored in a profile (validated).

    Raises
    ------
    InputError
        naming the profile and the bad key.
    """
    return Params.from_dict(
        profile.info.params, origin=f"{profile.path} (stored)", path=profile.path
    )


def read_perturbation(path: Path, params: Params) -> tuple[Perturbation, tuple[str, ...]]:
    """Read a session ``.h5`` or session CSV and return its perturbation.

    Parameters
    ----------
    path : the session file.
    params : parameters to map a CSV's ``dev_*`` columns with (the profile's own).

    Returns
    -------
    (perturbation, warnings of the import).

    Raises
    ------
    InputError
        for a file that is not a readable session.
    """
    source, _ = open_session_input(path, params)
    try:
        samples = source.read(0, len(source))
        warnings = tuple(source.warnings)
    finally:
        if isinstance(source, SessionReader):
            source.close()
    return Perturbation(np.asarray(samples.t), np.asarray(samples.perturbation), path), warnings


def find_perturbation(
    profile: Profile, session: str | Path | None = None
) -> tuple[Perturbation | None, tuple[str, ...]]:
    """The perturbation for a profile's top panel, and why it is missing if it is.

    Parameters
    ----------
    profile : the profile (its ``info.source_file``, ``info.source_sha256`` and ``path``).
    session : a session or session CSV to read instead of the recorded source; read even
        when its hash differs from the recorded one (with a warning), since it was asked for.

    Returns
    -------
    (perturbation or None, warnings).

    Raises
    ------
    InputError
        only for a ``session`` given explicitly that cannot be read.
    """
    params = profile_params(profile)
    recorded = profile.info.source_sha256
    warnings: list[str] = []
    if session is not None:
        path = Path(session)
        pert, w = read_perturbation(path, params)
        warnings.extend(w)
        if recorded and file_sha256(path) != recorded:
            warnings.append(
                f"{path}: not the session this profile was computed from (SHA-256 differs "
                "from the profile's source_sha256); its perturbation is plotted anyway"
            )
        return pert, _check_overlap(profile, pert, warnings)

    name = profile.info.source_file
    fallback = "the top panel shows the compliance semi-axes instead (give --session)"
    if not name:
        return None, (f"{profile.path}: no source session recorded; {fallback}",)
    candidates = [Path(name)]
    if profile.path is not None:
        candidates.append(profile.path.parent / Path(name).name)
    changed = []
    for cand in dict.fromkeys(candidates):
        if not cand.is_file():
            continue
        # Only the very file the profile was computed from: a session of the same name
        # recorded again would draw a perturbation that does not belong to these stiffnesses.
        if recorded and file_sha256(cand) != recorded:
            changed.append(cand)
            continue
        try:
            pert, w = read_perturbation(cand, params)
        except InputError as exc:
            warnings.append(f"source session unreadable ({exc}); {fallback}")
            return None, tuple(warnings)
        warnings.extend(w)
        return pert, _check_overlap(profile, pert, warnings)
    if changed:
        why = f"{changed[0]} has changed since the profile was computed (SHA-256 differs)"
    else:
        looked = " or ".join(str(c) for c in dict.fromkeys(candidates))
        why = f"source session {name} not found (looked for {looked})"
    return None, (f"{profile.path}: {why}; {fallback}",)


def _check_overlap(profile: Profile, pert: Perturbation, warnings: list[str]) -> tuple[str, ...]:
    if len(pert.t) and len(profile.t):
        if pert.t[-1] < profile.t[0] or pert.t[0] > profile.t[-1]:
            warnings.append(
                f"{pert.source}: its time span {pert.t[0]:g}-{pert.t[-1]:g} s does not overlap "
                f"the profile's {profile.t[0]:g}-{profile.t[-1]:g} s"
            )
    return tuple(warnings)


def profile_figure(
    profile: Profile, perturbation: Perturbation | None, size: FigureSize | None = None
) -> Figure:
    """Draw the Fig. 3 layout of a profile (see the module docstring).

    Parameters
    ----------
    profile : the profile.
    perturbation : the top panel's data, or None for the compliance semi-axes.
    size : figure size (default 8 x 5 in at 100 dpi).

    Returns
    -------
    The figure (not saved).
    """
    require_matplotlib()
    size = size or FigureSize()
    params = profile_params(profile)
    m = params.method
    fig = new_figure(size)
    ax_top, ax_k = fig.subplots(2, 1, sharex=True, height_ratios=(1.0, 1.2))
    t = np.asarray(profile.t, dtype=float)
    valid = np.asarray(profile.valid, dtype=bool)
    ends = [tr.t_end for tr in profile.trials]

    if perturbation is not None:
        tp, p = decimate(perturbation.t, perturbation.p)
        for k, axis in enumerate("xyz"):
            ax_top.plot(tp, p[:, k], color=AXIS_COLOURS[k], lw=0.9, label=f"$p_{axis}$")
        ax_top.set_ylabel("perturbation\n$x - x_m$ [m]", fontsize=FONT_SIZE)
        ax_top.set_title(
            f"perturbation (from {perturbation.source.name})", fontsize=FONT_SIZE, loc="left"
        )
    else:
        ta, c = decimate(t, np.asarray(profile.axes, dtype=float))
        for k in range(3):
            ax_top.plot(ta, c[:, k], color=PRINCIPAL_COLOURS[k], lw=1.2, label=f"$c_{k + 1}$")
        for value, text in ((m.sigma_min_m, r"$\sigma_{min}$"), (m.sigma_max_m, r"$\sigma_{max}$")):
            _bound_line(ax_top, value, text, ls="--")
        ax_top.set_ylim(0.0, m.sigma_max_m * 1.12)
        ax_top.set_ylabel("compliance\nsemi-axes [m]", fontsize=FONT_SIZE)
        ax_top.set_title(
            "compliance semi-axes (source session not available: no perturbation)",
            fontsize=FONT_SIZE,
            loc="left",
        )

    k_all = np.asarray(profile.stiffness, dtype=float)
    principal = np.linalg.eigvalsh(k_all) if len(k_all) else np.zeros((0, 3))  # ascending
    diagonal = np.diagonal(k_all, axis1=1, axis2=2) if len(k_all) else np.zeros((0, 3))
    tk, pk = decimate(t, principal)
    for k in range(3):
        ax_k.plot(
            tk, pk[:, k], color=PRINCIPAL_COLOURS[k], lw=2.6, alpha=0.45, label=f"$k_{k + 1}$"
        )
    td, dk = decimate(t, diagonal)
    for k, axis in enumerate("xyz"):
        ax_k.plot(
            td, dk[:, k], color=AXIS_COLOURS[k], lw=1.0, ls="--", label=f"$K_{{{axis}{axis}}}$"
        )
    for value, text in ((m.k_min_n_per_m, r"$K_{min}$"), (m.k_max_n_per_m, r"$K_{max}$")):
        _bound_line(ax_k, value, text, ls="-", alpha=0.5)
    ax_k.set_ylim(0.0, m.k_max_n_per_m * 1.1)
    ax_k.set_ylabel("stiffness [N/m]", fontsize=FONT_SIZE)
    ax_k.set_xlabel("time [s]", fontsize=FONT_SIZE)
    ax_k.set_title(
        "principal stiffnesses $k_1 \\leq k_2 \\leq k_3$ (solid) and diagonal of K (dashed)",
        fontsize=FONT_SIZE,
        loc="left",
    )

    for ax in (ax_top, ax_k):
        shade_warm_up(ax, t, valid, label=ax is ax_k)
        mark_trial_ends(ax, ends, label=ax is ax_k)
        ax.tick_params(labelsize=FONT_SIZE)
        ax.grid(True, lw=0.4, alpha=0.5)
        ax.legend(
            fontsize=FONT_SIZE - 0.5,
            loc="upper left",
            bbox_to_anchor=(1.04, 1.0),
            borderaxespad=0.0,
            frameon=False,
        )
    if len(t):
        ax_k.set_xlim(t[0], t[-1])
    if 0 < len(ends) <= MAX_TRIAL_LABELS:
        for tr in profile.trials:
            ax_top.annotate(
                f"{tr.trial}",
                (tr.t_end, 1.0),
                xycoords=("data", "axes fraction"),
                xytext=(-2, -2),
                textcoords="offset points",
                ha="right",
                va="top",
                fontsize=FONT_SIZE - 2,
                color=TRIAL_END_COLOUR,
            )
    name = profile.path.name if profile.path is not None else "profile"
    fig.suptitle(f"stiffness profile {name}", fontsize=FONT_SIZE + 1)
    return fig


def plot_profile(
    profile: str | Path,
    output: str | Path,
    session: str | Path | None = None,
    force: bool = False,
    size: FigureSize | None = None,
) -> PlotResult:
    """Draw a profile in the Fig. 3 layout and write it to ``output``.

    Parameters
    ----------
    profile : the profile ``.h5``.
    output : ``.png``, ``.svg`` or ``.pdf`` (by suffix).
    session : session ``.h5`` or CSV for the perturbation (default: the profile's source).
    force : overwrite an existing output.
    size : figure size (default 8 x 5 in at 100 dpi).

    Returns
    -------
    PlotResult, with warnings when the perturbation could not be shown.

    Raises
    ------
    InputError, OutputExistsError, PlotDependencyError
    """
    check_plot_output(output, force)  # before any work
    require_matplotlib()
    size = size or FigureSize()
    prof = read_profile(profile)
    if len(prof) == 0:
        raise InputError(prof.path, "has no samples to plot", "dataset /t")
    pert, warnings = find_perturbation(prof, session)
    fig = profile_figure(prof, pert, size)
    fmt = save_figure(fig, output, force)
    top = f"perturbation from {pert.source}" if pert is not None else "compliance semi-axes"
    desc = (
        f"{len(prof)} samples, {prof.t[-1] - prof.t[0]:.3g} s, {len(prof.trials)} trials; "
        f"top: {top}"
    )
    return PlotResult(Path(output), fmt, size, desc, warnings)


def _bound_line(ax: Any, value: float, text: str, **style: Any) -> None:
    """A horizontal line at a parameter bound, labelled just right of the axes."""
    ax.axhline(value, color="0.5", lw=0.7, zorder=1, **style)
    ax.annotate(
        text,
        (1.0, value),
        xycoords=("axes fraction", "data"),
        xytext=(2, 0),
        textcoords="offset points",
        fontsize=FONT_SIZE - 1,
        va="center",
        color="0.4",
    )
