"""``wiggle simulate``: a profile executed by a simulated arm, probed, with a verdict."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import typer

from wiggle.export.damping import DEFAULT_MASS_KG, DampingModel
from wiggle.export.targets import TARGETS
from wiggle.simulation import SimulateOptions, SimulationResult, simulate, view_result
from wiggle_cli.console import err, out, progress_bar, wait_for_enter, warn
from wiggle_cli.options import comma_floats
from wiggle_cli.tables import Table


def simulate_command(
    source: Path = typer.Argument(
        ...,
        help="Profile .h5, or an export (.npz, .json, a ROS bag): what the robot gets.",
        show_default=False,
    ),
    output: Path | None = typer.Option(None, "-o", "--output", help="Result file (.h5) to write."),
    robot: str = typer.Option("panda", "--robot", help="MJCF file, or a shipped robot: panda."),
    at: str | None = typer.Option(
        None, "--at", help="Place the trajectory's start at x,y,z (m, robot base frame)."
    ),
    target: str = typer.Option(
        "generic", "--target", help=f"Controller target, as for export: {', '.join(TARGETS)}."
    ),
    damping_ratio: float = typer.Option(1.0, "--damping-ratio", help="ζ of the damping."),
    mass: float = typer.Option(DEFAULT_MASS_KG, "--mass", help="Scalar mass of the damping, kg."),
    robot_inertia: bool = typer.Option(
        False, "--robot-inertia", help="Damping from the arm's own inertia Λ(q(t)) (not --mass)."
    ),
    clamp: bool = typer.Option(False, "--clamp", help="Clamp and rate-limit, as export --clamp."),
    probe_at: str | None = typer.Option(None, "--probe-at", help="Probe times T,... s."),
    probe_every: float | None = typer.Option(None, "--probe-every", help="Probe every S s."),
    probe_force: float = typer.Option(5.0, "--probe-force", help="The push, N."),
    friction: str = typer.Option("both", "--friction", help="Joint friction: both, off or on."),
    tolerance: float = typer.Option(
        0.05, "--tolerance", help="Exit 1 when realised/commanded K misses 1 by more."
    ),
    playing: bool = typer.Option(
        True, "--playing/--no-playing", help="Also probe while the profile plays."
    ),
    viewer: str | None = typer.Option(
        None,
        "--viewer",
        help="The run in Rerun: FILE.rrd, spawn, or web (served on 127.0.0.1; viewer extra).",
    ),
    picture: Path | None = typer.Option(
        None,
        "--picture",
        help="PNG of the arm at the first probe, commanded and realised ellipsoids.",
    ),
    force: bool = typer.Option(False, "--force", help="Overwrite existing output files."),
) -> None:
    """Execute a profile on a simulated arm; realised against commanded stiffness and damping."""
    try:
        options = SimulateOptions(
            robot=robot,
            target=target,
            damping=DampingModel(damping_ratio=damping_ratio, mass_kg=mass),
            robot_inertia=robot_inertia,
            clamp=clamp,
            at_m=comma_floats(at, "x,y,z", "--at", 3) if at is not None else None,  # type: ignore[arg-type]
            probe_at_s=comma_floats(probe_at, "T,...", "--probe-at")
            if probe_at is not None
            else (),
            probe_every_s=probe_every,
            probe_force_n=probe_force,
            friction=friction,  # type: ignore[arg-type]
            tolerance=tolerance,
            playing=playing,
        )
    except ValueError as exc:
        name, _, message = str(exc).partition(": ")
        raise typer.BadParameter(message, param_hint=name) from None
    if target not in TARGETS:
        raise typer.BadParameter(f"expected one of {', '.join(TARGETS)}", param_hint="--target")
    with progress_bar(f"simulating {source.name}") as bar:
        task = bar.add_task(f"simulating {source.name}", total=None)
        result = simulate(
            source, options, output, force, lambda *_: bar.advance(task), picture, viewer
        )
    print_simulation(result)
    if viewer == "web":
        view_result(
            result,
            "web",
            options,
            force,
            on_url=lambda url: out.print(f"web viewer: {url}", highlight=False, soft_wrap=True),
            keep_serving=wait_for_enter,
        )
    if not result.ok:
        err.print(
            f"error: {source}: realised stiffness misses the commanded by "
            f"{result.worst_deviation:.1%} (tolerance {result.tolerance:.1%})",
            markup=False,
        )
        raise SystemExit(1)


def print_simulation(result: SimulationResult) -> None:
    for line in result.warnings:
        warn(line)
    for case in result.cases:
        title = "friction on (upper bound)" if case.friction else "friction off"
        table = Table(title=f"{title}: realised / commanded along K's principal axes")
        columns = ["t s", "K N/m", "frozen", "playing"]
        if not case.friction:
            columns += ["ζ mode", "Hz"]
        columns += ["ζ fit", "settle s", "mass kg"]
        for column in columns:
            table.add_column(column, justify="right")
        for p in case.probes:
            k = np.linalg.eigvalsh(p.commanded)
            for a in range(3):
                row = [
                    f"{p.time_s:.2f}" if a == 0 else "",
                    f"{k[a]:.0f}",
                    f"{p.frozen_ratio[a]:.3f}",
                    "-" if not np.isfinite(p.playing_ratio[a]) else f"{p.playing_ratio[a]:.3f}",
                ]
                if not case.friction:
                    row += [f"{p.mode_damping_ratio[a]:.2f}", f"{p.mode_frequency_hz[a]:.2f}"]
                row += [
                    f"{p.damping_ratio[a]:.2f}",
                    f"{p.settling_s[a]:.2f}",
                    f"{p.apparent_mass_kg[a]:.1f}",
                ]
                table.add_row(*row)
        out.print(table)
        modes = np.array([p.mode_damping_ratio for p in case.probes])
        if not case.friction and np.isfinite(modes).any():
            zeta = result.damping.get("damping_ratio") if isinstance(result.damping, dict) else None
            asked = f" (requested {zeta:g})" if isinstance(zeta, int | float) else ""
            settle = max(float(p.settling_s.max()) for p in case.probes)
            out.print(
                f"least-damped mode a push excites: ζ {np.nanmin(modes):.2f}-"
                f"{np.nanmax(modes):.2f}{asked}; every axis settled within {settle:.2f} s"
            )
        out.print(
            f"tracking error max {case.tracking_max_m * 1000:.2f} mm, rms "
            f"{case.tracking_rms_m * 1000:.2f} mm; torque use max "
            f"{case.torque_share.max():.0%}; joint-limit margin min "
            f"{np.degrees(case.limit_margin_rad.min()):.1f} deg"
        )
    verdict = "within" if result.ok else "outside"
    out.print(
        f"worst |realised/commanded - 1| without friction, K frozen: {result.worst_deviation:.2%} "
        f"({verdict} the tolerance {result.tolerance:.1%}); pushes of {result.probe_force_n:g} N "
        f"held {result.hold_s:.2f} s"
    )
    playing = result.worst_playing_deviation
    if playing is not None:
        out.print(f"while the profile plays: {playing:.2%} (K changing under the push)")
    if result.output is not None:
        out.print(f"wrote {result.output}")
    if result.picture is not None:
        out.print(f"wrote {result.picture}")
