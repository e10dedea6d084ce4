"""Compliance ellipsoids in 3D (mplot3d surfaces), coloured by stiffness.

An ellipsoid is drawn from a profile row's semi-axes ``c`` (m) and principal frame (the
``rotation`` quaternion, x, y, z, w; columns in the order of ``c``): the points
``centre + R diag(c) u`` for unit vectors ``u``. Its colour is the row's mean principal
stiffness ``tr(K)/3`` (N/m) on a colormap spanning ``[K_min, K_max]`` of the profile's
parameters, with a colorbar.

Three views (:data:`VIEWS`):

- ``path``: the ellipsoids at every ``every`` seconds, each at its trajectory point, in one
  3D plot with the trajectory, equal scale on x, y and z. Semi-axes are tenths of a metre and
  a trajectory's points may be closer than that, so ellipsoids are scaled down (``scale``,
  default: the largest semi-axis 0.6 times the median distance between neighbours; never
  enlarged) and the scale is written in the title. The camera looks at the path from the
  side, so its main horizontal direction runs across the picture.
- ``time``: one small 3D panel per sampled time, every ellipsoid at true size around its
  trajectory point (panel axes are offsets from that point, m). What ``path`` turns into
  when the trajectory does not move (the bundled Fig. 3 example, simulated studies).
- ``trials``: for a study file (trials with a stored reference set), one panel per trial:
  the demonstrated ellipsoid at the trial's end (the press; the row scoring uses) as a
  coloured surface, the reference as a grey wireframe, with the trial's size accuracy
  (eq. 11) and orientation error (eqs. 12-13) in the panel's title.

``auto`` (the default) is ``trials`` for a study file, else ``path``, or ``time`` when the
trajectory's extent is below :data:`STATIONARY_M`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from wiggle.errors import InputError
from wiggle.files.profile import Profile, read_profile
from wiggle.plots.backend import (
    FigureSize,
    PlotResult,
    check_plot_output,
    new_figure,
    require_matplotlib,
    save_figure,
)
from wiggle.plots.profile_plot import profile_params
from wiggle.plots.style import FONT_SIZE, stiffness_colorbar, stiffness_colours
from wiggle.study.scoring import TrialScore, score_profile, stored_references

if TYPE_CHECKING:
    from matplotlib.figure import Figure

VIEWS = ("auto", "path", "time", "trials")

#: A trajectory whose points all lie within this many metres of each other (per axis)
#: counts as not moving: ``auto`` then draws the ``time`` view.
STATIONARY_M = 0.01
#: Most ellipsoids drawn: 3D surfaces are slow to render and unreadable beyond this.
MAX_PATH_ELLIPSOIDS = 60
MAX_TIME_PANELS = 24
#: Trials shown when none are selected, and at most when they are.
DEFAULT_TRIALS = 12
MAX_TRIALS = 36
#: ``auto`` ``every``: about this many ellipsoids per view, never closer than one window.
_TARGET_COUNT = {"path": 16, "time": 10}
#: Auto scale of the path view: the largest semi-axis is this share of the median distance
#: between neighbouring ellipsoids (0.5 would let the largest ones just touch when they
#: lie along the path; they rarely do, so a little more is still readable).
_PATH_FILL = 0.6
#: Mesh resolution (longitude x latitude): smooth enough at panel size, cheap to render.
_MESH = (28, 14)


@dataclass(frozen=True)
class Ellipsoid:
    """One ellipsoid to draw.

    Attributes
    ----------
    t : sample time, s.
    centre : (3,) m, base frame.
    axes : (3,) semi-axes, m, descending.
    frame : (3, 3) principal frame, columns the directions of ``axes``.
    mean_stiffness : tr(K)/3, N/m.
    valid : False during warm-up.
    """

    t: float
    centre: np.ndarray
    axes: np.ndarray
    frame: np.ndarray
    mean_stiffness: float
    valid: bool


def ellipsoid_mesh(
    axes: np.ndarray,
    frame: np.ndarray,
    centre: np.ndarray | None = None,
    scale: float = 1.0,
    resolution: tuple[int, int] = _MESH,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Surface grid of an ellipsoid.

    Parameters
    ----------
    axes : (3,) semi-axes, m.
    frame : (3, 3) rotation; column i is the direction of ``axes[i]``.
    centre : (3,) m (default the origin).
    scale : drawing scale applied to the semi-axes.
    resolution : (longitudes, latitudes) of the grid.

    Returns
    -------
    X, Y, Z : (latitudes, longitudes) arrays of base-frame coordinates, m, for
    ``Axes3D.plot_surface``.
    """
    n_u, n_v = resolution
    u = np.linspace(0.0, 2.0 * np.pi, n_u)
    v = np.linspace(0.0, np.pi, n_v)
    unit = np.stack(
        [
            np.outer(np.sin(v), np.cos(u)),
            np.outer(np.sin(v), np.sin(u)),
            np.outer(np.cos(v), np.ones_like(u)),
        ]
    )  # (3, n_v, n_u)
    a = np.asarray(axes, dtype=float) * scale
    pts = np.einsum("ij,j,jkl->ikl", np.asarray(frame, dtype=float), a, unit)
    c = np.zeros(3) if centre is None else np.asarray(centre, dtype=float)
    return pts[0] + c[0], pts[1] + c[1], pts[2] + c[2]


def ellipsoid_at(profile: Profile, row: int) -> Ellipsoid:
    """The ellipsoid of one profile row."""
    from scipy.spatial.transform import Rotation

    q = np.asarray(profile.rotation[row], dtype=float)
    frame = Rotation.from_quat(q / np.linalg.norm(q)).as_matrix()
    return Ellipsoid(
        t=float(profile.t[row]),
        centre=np.asarray(profile.position[row], dtype=float),
        axes=np.asarray(profile.axes[row], dtype=float),
        frame=frame,
        mean_stiffness=float(np.trace(profile.stiffness[row]) / 3.0),
        valid=bool(profile.valid[row]),
    )


def nice_step(value: float) -> float:
    """The smallest of 1, 2, 2.5, 5 x 10^k that is >= ``value`` (> 0)."""
    exp = math.floor(math.log10(value))
    for m in (1.0, 2.0, 2.5, 5.0, 10.0):
        step = m * 10.0**exp
        if step >= value * (1 - 1e-9):
            return step
    return 10.0 ** (exp + 1)


def default_every(profile: Profile, view: str) -> float:
    """The default spacing of ellipsoids in s: about 16 along a path or 10 panels over
    time (a round number of seconds), never closer than one window (ellipsoids less than a
    window apart are computed from mostly the same samples)."""
    window_s = profile_params(profile).method.window_s
    duration = float(profile.t[-1] - profile.t[0]) if len(profile) else 0.0
    return nice_step(max(window_s, duration / _TARGET_COUNT[view]))


def sample_rows(profile: Profile, every: float) -> np.ndarray:
    """Rows at ``t0, t0 + every, ...`` (the last sample at or before each time)."""
    t = np.asarray(profile.t, dtype=float)
    times = t[0] + every * np.arange(math.floor((t[-1] - t[0]) / every + 1e-9) + 1)
    return np.searchsorted(t, times, side="right") - 1


def is_stationary(profile: Profile) -> bool:
    """Whether the trajectory stays within :data:`STATIONARY_M` on every axis."""
    pos = np.asarray(profile.position, dtype=float)
    return bool(len(pos) == 0 or np.ptp(pos, axis=0).max() < STATIONARY_M)


def parse_trials(spec: str) -> tuple[int, ...] | None:
    """Parse a trial selection: ``"all"`` (None), or numbers and ranges ``"0-7,10"``.

    Raises
    ------
    ValueError
        for anything else.
    """
    spec = spec.strip()
    if spec == "all":
        return None
    chosen: list[int] = []
    for part in spec.split(","):
        part = part.strip()
        lo, sep, hi = part.partition("-")
        try:
            a = int(lo)
            b = int(hi) if sep else a
        except ValueError:
            raise ValueError(
                f"expected trial numbers and ranges like 0-7,10 or all, got {spec!r}"
            ) from None
        if a < 0 or b < a:
            raise ValueError(f"bad trial range {part!r} in {spec!r}")
        chosen.extend(range(a, b + 1))
    return tuple(dict.fromkeys(chosen))


def _grid(n: int, width: float, height: float) -> tuple[int, int]:
    """(rows, columns) for n panels that makes the panels largest (ties: fewest empty)."""
    best = (1, n)
    best_key = (-1.0, 0)
    for cols in range(1, n + 1):
        rows = math.ceil(n / cols)
        key = (min(width / cols, height / rows), -(rows * cols - n))
        if key > best_key:
            best, best_key = (rows, cols), key
    return best


def _draw(
    ax: Any,
    e: Ellipsoid,
    colour: Any,
    scale: float = 1.0,
    centre: np.ndarray | None = None,
    alpha: float = 0.85,
) -> None:
    x, y, z = ellipsoid_mesh(e.axes, e.frame, e.centre if centre is None else centre, scale)
    ax.plot_surface(
        x, y, z, color=colour, shade=True, linewidth=0, antialiased=True, alpha=alpha, zorder=1
    )


def _style_panel(ax: Any) -> None:
    """Small 3D panel: few ticks, bare axis names (the unit is in the figure title)."""
    ax.tick_params(labelsize=FONT_SIZE - 2.5, pad=-3)
    for axis, name in ((ax.xaxis, "x"), (ax.yaxis, "y"), (ax.zaxis, "z")):
        axis.set_major_locator(_locator(3))
        axis.set_label_text(name, fontsize=FONT_SIZE - 1)
        axis.labelpad = -9


def _locator(n: int) -> Any:
    from matplotlib.ticker import MaxNLocator

    return MaxNLocator(n, symmetric=True)


def _box(ax: Any, lo: np.ndarray, hi: np.ndarray, zoom: float = 1.0) -> None:
    """Equal scale on the three axes (an ellipsoid must look like its shape): the box's
    aspect follows the data ranges, so a long straight path does not waste the plot."""
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(float(v) for v in hi - lo), zoom=zoom)


def _cube(ax: Any, centre: np.ndarray, half: float) -> None:
    _box(ax, centre - half, centre + half)


def _side_view_azimuth(position: np.ndarray) -> float:
    """Camera azimuth (degrees) looking at the trajectory from the side, 25 degrees off
    square: its main horizontal direction then runs across the picture instead of into it.
    A path along x gives -65 degrees, close to matplotlib's default view."""
    xy = position[:, :2] - position[:, :2].mean(axis=0)
    if len(xy) < 2 or not np.any(xy):
        return -60.0
    _, _, vt = np.linalg.svd(xy, full_matrices=False)
    d = vt[0] if vt[0][0] >= 0 else -vt[0]  # x-positive, so the camera stays on one side
    return float(np.degrees(np.arctan2(d[1], d[0])) - 65.0)


def path_figure(
    profile: Profile, every: float, scale: float | None = None, size: FigureSize | None = None
) -> tuple[Figure, str]:
    """The ``path`` view. Returns (figure, one-line description)."""
    rows = sample_rows(profile, every)
    if len(rows) > MAX_PATH_ELLIPSOIDS:
        raise _too_many(profile, every, len(rows), MAX_PATH_ELLIPSOIDS, "path")
    m = profile_params(profile).method
    norm, cmap = stiffness_colours(m.k_min_n_per_m, m.k_max_n_per_m)
    ells = [ellipsoid_at(profile, int(r)) for r in rows]
    centres = np.array([e.centre for e in ells])
    a_max = max(float(e.axes.max()) for e in ells)
    if scale is None:
        gaps = np.linalg.norm(np.diff(centres, axis=0), axis=1) if len(ells) > 1 else np.zeros(0)
        gaps = gaps[gaps > 0]
        spacing = float(np.median(gaps)) if len(gaps) else 0.0
        scale = min(1.0, _PATH_FILL * spacing / a_max) if spacing > 0 else 1.0
    fig = new_figure(size or FigureSize())
    ax = fig.add_subplot(projection="3d")
    pos = np.asarray(profile.position, dtype=float)
    ax.plot(pos[:, 0], pos[:, 1], pos[:, 2], color="0.4", lw=0.8, label="trajectory")
    for e in ells:
        _draw(ax, e, cmap(norm(e.mean_stiffness)), scale)
    lo = np.minimum(pos.min(axis=0), centres.min(axis=0) - a_max * scale)
    hi = np.maximum(pos.max(axis=0), centres.max(axis=0) + a_max * scale)
    # A thin dimension gets at least a fifth of the longest one, so the box stays a box.
    mid, half = (lo + hi) / 2.0, np.maximum((hi - lo) / 2.0, (hi - lo).max() / 10.0) * 1.05
    _box(ax, mid - half, mid + half, zoom=1.05)
    ax.view_init(elev=28, azim=_side_view_azimuth(pos))
    ax.tick_params(labelsize=FONT_SIZE - 1, pad=0)
    for setter, name in ((ax.set_xlabel, "x"), (ax.set_ylabel, "y"), (ax.set_zlabel, "z")):
        setter(f"{name} [m]", fontsize=FONT_SIZE)
    # mplot3d turns the z label with the view, upside down for some azimuths: keep it upright.
    ax.zaxis.set_rotate_label(False)
    ax.zaxis.label.set_rotation(90)
    fig.legend(fontsize=FONT_SIZE - 1, loc="lower left", frameon=False)
    stiffness_colorbar(fig, norm, cmap, ax, shrink=0.7, pad=0.08)
    shown = "true size" if scale == 1.0 else f"drawn at {scale:.3g} x true size"
    fig.suptitle(
        f"compliance ellipsoids of {_name(profile)} every {every:g} s along the trajectory "
        f"({shown})",
        fontsize=FONT_SIZE + 1,
    )
    return fig, f"path view: {len(ells)} ellipsoids every {every:g} s, {shown}"


def time_figure(
    profile: Profile, every: float, size: FigureSize | None = None
) -> tuple[Figure, str]:
    """The ``time`` view. Returns (figure, one-line description)."""
    rows = sample_rows(profile, every)
    if len(rows) > MAX_TIME_PANELS:
        raise _too_many(profile, every, len(rows), MAX_TIME_PANELS, "time")
    m = profile_params(profile).method
    norm, cmap = stiffness_colours(m.k_min_n_per_m, m.k_max_n_per_m)
    ells = [ellipsoid_at(profile, int(r)) for r in rows]
    half = max(float(e.axes.max()) for e in ells) * 1.05
    size = size or FigureSize()
    nrows, ncols = _grid(len(ells), size.width_in * 0.88, size.height_in * 0.85)
    fig = new_figure(size)
    axes = []
    for k, e in enumerate(ells):
        ax = fig.add_subplot(nrows, ncols, k + 1, projection="3d")
        _draw(ax, e, cmap(norm(e.mean_stiffness)), centre=np.zeros(3))
        _cube(ax, np.zeros(3), half)
        _style_panel(ax)
        ax.set_title(
            f"t = {e.t:g} s" + ("" if e.valid else " (warm-up)"), fontsize=FONT_SIZE - 1, pad=0
        )
        axes.append(ax)
    stiffness_colorbar(fig, norm, cmap, axes, shrink=0.8, pad=0.02)
    fixed = np.asarray(profile.position, dtype=float)[0]
    where = (
        f"at the fixed trajectory point ({fixed[0]:.3g}, {fixed[1]:.3g}, {fixed[2]:.3g}) m"
        if is_stationary(profile)
        else "each around its trajectory point"
    )
    fig.suptitle(
        f"compliance ellipsoids of {_name(profile)} every {every:g} s, true size, {where};"
        " axes: offset [m]",
        fontsize=FONT_SIZE,
    )
    return fig, f"time view: {len(ells)} panels every {every:g} s"


def _press_row(profile: Profile, t_end: float) -> int:
    # The same row scoring uses: the last sample at or before the press.
    return max(0, int(np.searchsorted(np.asarray(profile.t), t_end, side="right")) - 1)


def trials_figure(
    profile: Profile, trials: Sequence[int] | None = None, size: FigureSize | None = None
) -> tuple[Figure, str, tuple[str, ...]]:
    """The ``trials`` view. Returns (figure, description, warnings).

    Raises
    ------
    InputError
        for a profile without trials or without a stored reference set, a selected trial
        that is not in the profile, more than :data:`MAX_TRIALS` selected, or anything
        scoring refuses (:func:`wiggle.study.scoring.score_profile`).
    """
    if not profile.trials:
        raise InputError(profile.path, "has no trials to draw (--view trials)", "group /trials")
    refs = stored_references(profile)
    if refs is None:
        raise InputError(
            profile.path,
            "has trials but no stored reference set (--view trials)",
            "group /references",
        )
    scores, _ = score_profile(profile, refs, participant="", path=profile.path)
    by_trial = {s.trial: s for s in scores}
    warnings: list[str] = []
    if trials is None:
        chosen = [s.trial for s in scores]
        if len(chosen) > DEFAULT_TRIALS:
            warnings.append(
                f"{profile.path}: showing trials {chosen[0]}-{chosen[DEFAULT_TRIALS - 1]} of "
                f"{len(chosen)}; choose others with --trials (at most {MAX_TRIALS})"
            )
            chosen = chosen[:DEFAULT_TRIALS]
    else:
        missing = [k for k in trials if k not in by_trial]
        if missing:
            have = f"{min(by_trial)}-{max(by_trial)}"
            raise InputError(
                profile.path, f"has no trial {missing[0]} (its trials: {have})", "--trials"
            )
        if len(trials) > MAX_TRIALS:
            raise InputError(
                profile.path,
                f"{len(trials)} trials selected; at most {MAX_TRIALS} fit in one figure",
                "--trials",
            )
        chosen = list(trials)
    ref_by_id = refs.by_id()
    m = profile_params(profile).method
    norm, cmap = stiffness_colours(m.k_min_n_per_m, m.k_max_n_per_m)
    trial_by_number = {tr.trial: tr for tr in profile.trials}
    shown: list[tuple[TrialScore, Ellipsoid, Any]] = []
    for k in chosen:
        s = by_trial[k]
        e = ellipsoid_at(profile, _press_row(profile, trial_by_number[k].t_end))
        shown.append((s, e, ref_by_id[s.reference]))
    half = 1.05 * max(max(float(e.axes.max()), max(r.axes)) for _, e, r in shown)
    size = size or FigureSize()
    nrows, ncols = _grid(len(shown), size.width_in * 0.88, size.height_in * 0.8)
    fig = new_figure(size)
    axes = []
    for k, (s, e, ref) in enumerate(shown):
        ax = fig.add_subplot(nrows, ncols, k + 1, projection="3d")
        # Drawn in call order, wireframe last: mplot3d's depth sort would hide the
        # reference inside (or behind) a demonstration that matches it well.
        ax.computed_zorder = False
        _draw(ax, e, cmap(norm(e.mean_stiffness)), centre=np.zeros(3), alpha=0.7)
        x, y, z = ellipsoid_mesh(np.asarray(ref.axes), ref.frame, resolution=(19, 10))
        ax.plot_wireframe(x, y, z, color="0.15", lw=0.4, alpha=0.8, zorder=2)
        _cube(ax, np.zeros(3), half)
        _style_panel(ax)
        ax.set_title(
            f"trial {s.trial}: {s.reference}\nsize {s.size_accuracy_pct:.0f} %, "
            f"angle {s.orientation_error_deg:.0f}°",
            fontsize=FONT_SIZE - 2,
            pad=0,
        )
        axes.append(ax)
    stiffness_colorbar(fig, norm, cmap, axes, shrink=0.8, pad=0.02)
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    fig.legend(
        handles=[
            Patch(color=cmap(0.55), label="demonstrated at the press"),
            Line2D([], [], color="0.25", lw=0.8, label="reference"),
        ],
        loc="lower left",
        fontsize=FONT_SIZE - 1,
        frameon=False,
        ncols=2,
    )
    fig.suptitle(
        f"trials of {_name(profile)}: demonstrated vs reference compliance ellipsoids "
        "(true size, axes: m; size accuracy eq. 11, orientation error eqs. 12-13)",
        fontsize=FONT_SIZE - 0.5,
    )
    return fig, f"trials view: {len(shown)} of {len(scores)} trials", tuple(warnings)


def _name(profile: Profile) -> str:
    return profile.path.name if profile.path is not None else "profile"


def _too_many(profile: Profile, every: float, n: int, limit: int, view: str) -> InputError:
    duration = float(profile.t[-1] - profile.t[0])
    least = nice_step(duration / limit) if duration > 0 else every
    return InputError(
        profile.path,
        f"--every {every:g} s gives {n} ellipsoids over {duration:.4g} s, more than the "
        f"{limit} the {view} view draws; use --every {least:g} or more",
    )


def choose_view(profile: Profile, view: str = "auto") -> str:
    """The view ``auto`` stands for (see the module docstring); other views unchanged."""
    if view not in VIEWS:
        raise ValueError(f"view must be one of {', '.join(VIEWS)}, got {view!r}")
    if view != "auto":
        return view
    if profile.trials and profile.references is not None:
        return "trials"
    return "time" if is_stationary(profile) else "path"


def plot_ellipsoids(
    profile: str | Path,
    output: str | Path,
    every: float | None = None,
    view: str = "auto",
    trials: Sequence[int] | None = None,
    scale: float | None = None,
    force: bool = False,
    size: FigureSize | None = None,
) -> PlotResult:
    """Draw a profile's compliance ellipsoids and write them to ``output``.

    Parameters
    ----------
    profile : the profile ``.h5``.
    output : ``.png``, ``.svg`` or ``.pdf`` (by suffix).
    every : spacing of the ellipsoids in s, > 0 (``path`` and ``time`` views; default
        :func:`default_every`).
    view : one of :data:`VIEWS`.
    trials : trial numbers for the ``trials`` view (default: the first :data:`DEFAULT_TRIALS`).
    scale : drawing scale of the ``path`` view, > 0 (default: automatic, see the module
        docstring).
    force : overwrite an existing output.
    size : figure size (default 8 x 5 in at 100 dpi).

    Returns
    -------
    PlotResult.

    Raises
    ------
    ValueError
        for a non-positive ``every`` or ``scale`` or an unknown view.
    InputError, OutputExistsError, PlotDependencyError
    """
    if every is not None and not (math.isfinite(every) and every > 0):
        raise ValueError(f"every must be a positive number of seconds, got {every!r}")
    if scale is not None and not (math.isfinite(scale) and scale > 0):
        raise ValueError(f"scale must be a positive number, got {scale!r}")
    if view not in VIEWS:
        raise ValueError(f"view must be one of {', '.join(VIEWS)}, got {view!r}")
    check_plot_output(output, force)
    require_matplotlib()
    prof = read_profile(profile)
    if len(prof) == 0:
        raise InputError(prof.path, "has no samples to plot", "dataset /t")
    chosen = choose_view(prof, view)
    warnings: tuple[str, ...] = ()
    if chosen == "trials":
        fig, desc, warnings = trials_figure(prof, trials, size)
    else:
        step = every if every is not None else default_every(prof, chosen)
        if chosen == "path":
            fig, desc = path_figure(prof, step, scale, size)
        else:
            fig, desc = time_figure(prof, step, size)
    fmt = save_figure(fig, output, force)
    return PlotResult(Path(output), fmt, size or FigureSize(), desc, warnings)
