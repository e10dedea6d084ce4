"""``wiggle plot``: figures of profiles, ellipsoids and scores (PNG, SVG or PDF).

Needs the optional ``plot`` extra (matplotlib); without it every sub-command fails with a
one-line error that says how to install it. The library functions live in
:mod:`wiggle.plots`; this module parses options and reports what was written.
"""

from __future__ import annotations

import math
from pathlib import Path

import typer
from rich.text import Text

from wiggle.plots import (
    DEFAULT_METRICS,
    VIEWS,
    FigureSize,
    PlotResult,
    check_score_inputs,
    parse_metrics,
    parse_trials,
    plot_ellipsoids,
    plot_profile,
    plot_scores,
    plot_simulation,
)
from wiggle_cli.console import out, warn

plot_app = typer.Typer(
    name="plot",
    help="Draw a profile (Fig. 3), its compliance ellipsoids, or scores (Fig. 4) to a "
    '.png, .svg or .pdf (needs matplotlib: pip install "wiggle\\[plot]").',
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)

_OUTPUT_HELP = "Image to write: .png, .svg or .pdf (by suffix)."
_SIZE_HELP = "Figure size in inches, WIDTHxHEIGHT (pixels of a PNG = inches x --dpi)."


def _size(size: str, dpi: float) -> FigureSize:
    """Parse ``--size WxH`` and ``--dpi`` (usage errors, exit 2)."""
    w, sep, h = size.lower().partition("x")
    try:
        width, height = float(w), float(h)
    except ValueError:
        raise typer.BadParameter(
            f"expected WIDTHxHEIGHT in inches such as 8x5, got {size!r}", param_hint="--size"
        ) from None
    if not sep or not all(math.isfinite(v) and v > 0 for v in (width, height)):
        raise typer.BadParameter(
            f"expected two positive numbers WIDTHxHEIGHT, got {size!r}", param_hint="--size"
        )
    if not (math.isfinite(dpi) and dpi > 0):
        raise typer.BadParameter(f"must be positive, got {dpi:g}", param_hint="--dpi")
    return FigureSize(width, height, dpi)


def _positive(value: float | None, name: str) -> float | None:
    if value is not None and not (math.isfinite(value) and value > 0):
        raise typer.BadParameter(f"must be a positive number, got {value:g}", param_hint=name)
    return value


def _report(result: PlotResult) -> None:
    for w in result.warnings:
        warn(w)
    w, h = result.size.pixels
    dims = (
        f"{w} x {h} px"
        if result.format == "png"
        else f"{result.size.width_in:g} x {result.size.height_in:g} in"
    )
    out.print(
        Text(f"wrote {result.output} ({result.format}, {dims}): {result.description}"),
        soft_wrap=True,
    )


@plot_app.command("profile")
def profile(
    profile: Path = typer.Argument(..., help="Profile .h5 file.", show_default=False),
    output: Path = typer.Option(..., "-o", "--output", help=_OUTPUT_HELP, show_default=False),
    session: Path | None = typer.Option(
        None,
        "--session",
        help="Session .h5 or CSV to take the perturbation from \\[default: the profile's "
        "source session, if found unchanged].",
        show_default=False,
    ),
    size: str = typer.Option("8x5", "--size", help=_SIZE_HELP),
    dpi: float = typer.Option(100.0, "--dpi", help="Dots per inch of a PNG."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing output file."),
) -> None:
    """Perturbation over time above the stiffnesses (the paper's Fig. 3 layout).

    Top: the perturbation x - x_m (m) from the profile's source session (or --session); without it, the compliance semi-axes (m). Bottom: the principal stiffnesses and the diagonal of K (N/m). Warm-up shaded, trial ends (presses) dotted.
    """
    fig_size = _size(size, dpi)
    _report(plot_profile(profile, output, session, force, fig_size))


@plot_app.command("ellipsoids")
def ellipsoids(
    profile: Path = typer.Argument(..., help="Profile .h5 file.", show_default=False),
    output: Path = typer.Option(..., "-o", "--output", help=_OUTPUT_HELP, show_default=False),
    every: float | None = typer.Option(
        None,
        "--every",
        help="Seconds between ellipsoids (path and time views) \\[default: about 16 along a "
        "path, 10 panels over time, at least one window].",
        show_default=False,
    ),
    view: str = typer.Option(
        "auto",
        "--view",
        help="path (3D along the trajectory), time (a panel per time), trials (each trial "
        "vs its reference) or auto (trials for a study file, else path; time when the "
        "trajectory does not move).",
    ),
    trials: str | None = typer.Option(
        None,
        "--trials",
        help="Trials of the trials view: numbers and ranges like 0-7,10, or all "
        "\\[default: the first 12].",
        show_default=False,
    ),
    scale: float | None = typer.Option(
        None,
        "--scale",
        help="Drawing scale of the path view's ellipsoids \\[default: as large as fits "
        "between neighbours, at most 1].",
        show_default=False,
    ),
    size: str = typer.Option("8x5", "--size", help=_SIZE_HELP),
    dpi: float = typer.Option(100.0, "--dpi", help="Dots per inch of a PNG."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing output file."),
) -> None:
    """Compliance ellipsoids in 3D, coloured by the mean principal stiffness (N/m).

    Along the trajectory, over time (a trajectory that does not move), or for a study file each trial's demonstrated ellipsoid at the press beside its reference.
    """
    _positive(every, "--every")
    _positive(scale, "--scale")
    if view not in VIEWS:
        raise typer.BadParameter(
            f"expected one of {', '.join(VIEWS)}, got {view!r}", param_hint="--view"
        )
    try:
        selected = None if trials is None else parse_trials(trials)
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--trials") from None
    fig_size = _size(size, dpi)
    _report(plot_ellipsoids(profile, output, every, view, selected, scale, force, fig_size))


@plot_app.command("scores")
def scores(
    inputs: list[Path] = typer.Argument(
        ...,
        help="A scores JSON (wiggle score --format json), or profile/session .h5 files "
        "(scored on the fly, one participant each).",
        show_default=False,
    ),
    output: Path = typer.Option(..., "-o", "--output", help=_OUTPUT_HELP, show_default=False),
    references: Path | None = typer.Option(
        None,
        "--references",
        help="Reference-set TOML or preset name for scoring profiles/sessions \\[default: each file's own].",
        show_default=False,
    ),
    metrics: str = typer.Option(
        ",".join(DEFAULT_METRICS),
        "--metrics",
        help="Comma-separated metrics, one panel each, or all.",
    ),
    by: str | None = typer.Option(
        None,
        "--by",
        help="Comma-separated condition fields, a group of boxes each \\[default: dof,plane, "
        "those the trials have].",
        show_default=False,
    ),
    size: str = typer.Option("8x5", "--size", help=_SIZE_HELP),
    dpi: float = typer.Option(100.0, "--dpi", help="Dots per inch of a PNG."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing output file."),
) -> None:
    """Box plots of the scores per condition (the paper's Fig. 4 a/b).

    One panel per metric, one box per level of each factor, brackets with the significance of the report's tests: * p <= 0.05, ** p <= 0.01, *** p <= 0.001.
    """
    try:
        chosen = parse_metrics(metrics)
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--metrics") from None
    try:
        check_score_inputs(inputs, references)
    except ValueError as exc:
        raise typer.BadParameter(str(exc)) from None
    fields = None if by is None else tuple(f.strip() for f in by.split(",") if f.strip())
    if fields is not None and not fields:
        raise typer.BadParameter("give at least one condition field", param_hint="--by")
    fig_size = _size(size, dpi)
    _report(plot_scores(inputs, output, references, chosen, fields, force, fig_size))


@plot_app.command("simulation")
def simulation(
    result: Path = typer.Argument(
        ..., help="Result .h5 of wiggle simulate -o.", show_default=False
    ),
    output: Path = typer.Option(..., "-o", "--output", help=_OUTPUT_HELP, show_default=False),
    size: str = typer.Option("10x4", "--size", help=_SIZE_HELP),
    dpi: float = typer.Option(100.0, "--dpi", help="Dots per inch of a PNG."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing output file."),
) -> None:
    """What the simulated arm realised against what was commanded.

    Per probe and principal axis, against the commanded stiffness: the realised stiffness (K frozen and while playing) with the tolerance band, the damping ratio with the requested one, the settling time; friction on hollow.
    """
    _report(plot_simulation(result, output, force, _size(size, dpi)))
