"""``wiggle compute``: session -> stiffness profile."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import typer

from wiggle.batch import BatchResult, compute_many
from wiggle.compute import ComputeSummary, compute_profile
from wiggle.files.csv_import import Trajectory, load_trajectory
from wiggle.files.parameters import load_params
from wiggle.params import Params
from wiggle_cli.console import err, fail, out, progress_bar, shown_origin, warn
from wiggle_cli.entry import Interrupted
from wiggle_cli.tables import Table

PROGRESS_MIN_SAMPLES = 200_000


def compute(
    inputs: list[Path] = typer.Argument(
        ..., help="Session .h5 or session CSV files.", show_default=False
    ),
    output: Path | None = typer.Option(
        None, "-o", "--output", help="Profile file to write (one input)."
    ),
    out_dir: Path | None = typer.Option(
        None, "--out-dir", help="Directory for one <stem>.profile.h5 per input (many inputs)."
    ),
    jobs: int | None = typer.Option(
        None, "--jobs", "-j", min=1, help="Parallel processes (default: CPUs)."
    ),
    params: Path | None = typer.Option(
        None,
        "--params",
        help="Parameter TOML or preset name, see `wiggle presets` (default: the session's own).",
    ),
    trajectory: Path | None = typer.Option(
        None, "--trajectory", help="CSV t,x,y,z of the equilibrium point."
    ),
    units: str = typer.Option("m", "--units", help="Units of CSV position columns: m or mm."),
    force: bool = typer.Option(False, "--force", help="Overwrite existing output files."),
) -> None:
    """Compute the time-stamped stiffness profile of sessions."""
    if units not in ("m", "mm"):
        raise typer.BadParameter(f"expected m or mm, got {units!r}", param_hint="--units")
    if (output is None) == (out_dir is None):
        raise typer.BadParameter(
            "give either -o PROFILE (one input) or --out-dir DIR", param_hint="-o/--out-dir"
        )
    if output is not None and len(inputs) > 1:
        raise typer.BadParameter(
            f"-o takes one input, got {len(inputs)}; use --out-dir", param_hint="-o"
        )
    p = load_params(params) if params is not None else None
    traj = load_trajectory(trajectory, units) if trajectory is not None else None
    if out_dir is not None:
        _compute_many(inputs, out_dir, p, traj, units, force, jobs)
        return
    (input,) = inputs
    with progress_bar(f"computing {input.name}") as bar:
        task = bar.add_task(f"computing {input.name}", total=None)

        def step(done: int, total: int) -> None:
            if total >= PROGRESS_MIN_SAMPLES:
                bar.update(task, completed=done, total=total)

        summary = compute_profile(input, output, p, traj, units, force, step)
    print_compute_summary(summary)


def _compute_many(
    inputs: list[Path],
    out_dir: Path,
    params: Params | None,
    trajectory: Trajectory | None,
    units: str,
    force: bool,
    jobs: int | None,
) -> None:
    if out_dir.exists() and not out_dir.is_dir():
        fail(f"{out_dir}: is not a directory")
    # Made here (its parents too), as the user asked for it; nothing else is created.
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []

    def done(r: BatchResult) -> None:
        bar.advance(task)
        if r.written:
            written.append(r.output)

    try:
        with progress_bar("computing", enabled=True) as bar:
            task = bar.add_task("computing", total=len(inputs))
            results = compute_many(inputs, out_dir, params, trajectory, units, force, jobs, done)
    except ValueError as exc:
        raise typer.BadParameter(str(exc)) from None
    except Interrupted:
        names = ", ".join(sorted(p.name for p in written)) or "none"
        err.print(
            f"finished before the interrupt: {len(written)} of {len(inputs)} ({names});"
            " nothing else was written",
            markup=False,
        )
        raise
    table = Table(title=f"{len(inputs)} sessions -> {out_dir}", title_justify="left")
    for col in ("input", "output", "samples", "valid", "principal K [N/m]"):
        table.add_column(col)
    failed = 0
    for r in results:
        if r.summary is None:
            failed += 1
            continue
        s = r.summary
        for w in s.warnings:
            warn(w)
        table.add_row(
            str(r.input),
            str(r.output),
            str(s.samples),
            f"{s.valid_share * 100:.1f} %",
            f"{s.principal_min_n_per_m:.1f} – {s.principal_max_n_per_m:.1f}",
        )
    out.print(table)
    for r in results:
        if r.error is not None:
            err.print(f"error: {r.error}", markup=False)
    if failed:
        raise SystemExit(1)


def print_compute_summary(summary: ComputeSummary) -> None:
    """Warnings, then a short table of what was computed."""
    for w in summary.warnings:
        warn(w)
    table = Table(title=f"{summary.output}", show_header=False, title_justify="left")
    table.add_column(style="bold")
    table.add_column()
    table.add_row("samples", f"{summary.samples}")
    table.add_row("duration", f"{summary.duration_s:.3f} s")
    table.add_row("rate", f"{summary.rate_hz:.4g} Hz")
    window_s = summary.window_samples / summary.rate_hz
    table.add_row("window", f"{summary.window_samples} samples ({window_s:.3g} s)")
    table.add_row("valid", f"{summary.valid_share * 100:.1f} % (after warm-up)")
    if np.isfinite(summary.principal_min_n_per_m):
        for k, axis in enumerate("xyz"):
            lo, hi = summary.diagonal_min_n_per_m[k], summary.diagonal_max_n_per_m[k]
            table.add_row(f"K_{axis}{axis}", f"{lo:.1f} – {hi:.1f} N/m")
        table.add_row(
            "principal",
            f"{summary.principal_min_n_per_m:.1f} – {summary.principal_max_n_per_m:.1f} N/m",
        )
    table.add_row("trials", f"{summary.trials}")
    table.add_row("parameters", shown_origin(summary.params.origin))
    out.print(table)
