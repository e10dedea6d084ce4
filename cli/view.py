"""``wiggle view``: sessions and profiles in the Rerun viewer, or saved as an ``.rrd``."""

from __future__ import annotations

from pathlib import Path

import typer

from wiggle_cli.console import out, wait_for_enter, warn
from wiggle_cli.options import comma_floats


def view(
    files: list[Path] = typer.Argument(..., help="Sessions or profiles (.h5).", show_default=False),
    output: Path | None = typer.Option(
        None, "-o", "--output", help="Save a recording (.rrd) instead of opening the viewer."
    ),
    every: float | None = typer.Option(
        None, "--every", min=0.0, help="A trail of ellipsoids along the trajectory every S seconds."
    ),
    robot: str | None = typer.Option(
        None, "--robot", help="Draw this arm at the end-effector: panda or an MJCF file."
    ),
    at: str | None = typer.Option(
        None, "--at", help="Move the scene so the trajectory starts at x,y,z (m), as simulate --at."
    ),
    web: bool = typer.Option(
        False, "--web", help="Serve a web viewer on 127.0.0.1 instead of the native one."
    ),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing recording."),
) -> None:
    """Scrub through sessions and profiles in 3D: the ellipsoid along the trajectory, the
    marker and force, and each trial's ellipsoid at the press over its reference."""
    from wiggle.viewer.replay import view_files

    if web and output is not None:
        raise typer.BadParameter("give -o (a recording) or --web, not both", param_hint="--web")
    at_m = None if at is None else comma_floats(at, "x,y,z", "--at", 3)
    view_files(
        files,
        "web" if web else output,
        every,
        force,
        on_warning=warn,
        robot=robot,
        at_m=at_m,  # type: ignore[arg-type]
        on_url=lambda url: out.print(f"web viewer: {url}", highlight=False, soft_wrap=True),
        keep_serving=wait_for_enter,
    )
    if output is not None:
        out.print(f"wrote {output} (open it with: rerun {output})", highlight=False, soft_wrap=True)
