"""``wiggle compose``: several demonstrations along one trajectory -> one profile."""

from __future__ import annotations

import math
from pathlib import Path

import typer

from wiggle.authoring.compose import DEFAULT_TOLERANCE_M, compose_files
from wiggle.study.references import load_reference_set
from wiggle_cli.console import out, warn


def compose(
    inputs: list[Path] = typer.Argument(
        ..., help="Sessions or profiles along the same trajectory.", show_default=False
    ),
    output: Path = typer.Option(..., "-o", "--output", help="Profile file to write."),
    align: str = typer.Option(
        "time", "--align", help="time (same timing) or path (arc length: different speeds)."
    ),
    tolerance: float = typer.Option(
        DEFAULT_TOLERANCE_M,
        "--tolerance",
        min=0.0,
        help="Largest distance between the trajectories, m.",
    ),
    references: Path | None = typer.Option(
        None, "--references", help="Reference set TOML or preset the --reference is from."
    ),
    reference: str | None = typer.Option(
        None, "--reference", help="Score the profile as one trial against this reference id."
    ),
    force: bool = typer.Option(False, "--force", help="Overwrite the output."),
) -> None:
    """Compose demonstrations in compliance space: their window covariances add (eq. 2),
    eq. 5 maps the sum to K."""
    if align not in ("time", "path"):
        raise typer.BadParameter(f"expected time or path, got {align!r}", param_hint="--align")
    if len(inputs) < 2:
        raise typer.BadParameter("give at least two demonstrations", param_hint="INPUTS")
    if not math.isfinite(tolerance):
        raise typer.BadParameter(
            f"must be a finite distance, got {tolerance}", param_hint="--tolerance"
        )
    if (reference is None) != (references is None) and reference is not None:
        raise typer.BadParameter("--reference needs --references", param_hint="--reference")
    if references is not None and reference is None:
        # Silently ignored before: the set names the trial's reference only with --reference.
        raise typer.BadParameter(
            "--references needs --reference ID (the reference the composed trial is scored "
            "against)",
            param_hint="--references",
        )
    refs = load_reference_set(references) if references is not None else None
    result = compose_files(inputs, output, align, tolerance, refs, reference, force)  # type: ignore[arg-type]
    for w in result.warnings:
        warn(w)
    out.print(
        f"{result.output}: {result.rows} rows, {result.t_start:.3f} – {result.t_end:.3f} s, "
        f"composed from {len(inputs)} demonstrations (aligned by {align}; trajectories within "
        f"{result.max_distance_m:.3g} m)",
        markup=False,
        highlight=False,
    )
