"""``wiggle edit``: trim, time-scale, smooth and splice a profile, in the order given."""

from __future__ import annotations

from pathlib import Path

import typer
from typer.core import TyperCommand

from wiggle.authoring.edit import Operation, Smooth, Splice, TimeScale, Trim, edit_file, parse_span
from wiggle_cli.console import out

_ORDER = "wiggle.option_order"


class OrderedCommand(TyperCommand):
    """Remembers the order the options came in on the command line (click keeps the values
    of each option, not their order among different options)."""

    def parse_args(self, ctx, args):  # type: ignore[no-untyped-def]
        _, _, order = self.make_parser(ctx).parse_args(args=list(args))
        ctx.meta[_ORDER] = [p.name for p in order]
        return super().parse_args(ctx, args)


#: The class ``wiggle_cli.app`` builds this command with.
COMMAND_CLASS = OrderedCommand


def _operations(
    ctx: typer.Context,
    trims: list[str],
    scales: list[float],
    smooths: list[float],
    splices: list[str],
) -> list[Operation]:
    # keyed by the parameters' names, as click's parser reports them
    given = {
        "trims": ("trim", iter(trims)),
        "scales": ("time_scale", iter(scales)),
        "smooths": ("smooth", iter(smooths)),
        "splices": ("splice", iter(splices)),
    }
    ops: list[Operation] = []
    for param in ctx.meta.get(_ORDER, []):
        if param not in given:
            continue
        name, values = given[param]
        value = next(values)
        try:
            if name == "trim":
                ops.append(Trim(*parse_span(value, "--trim")))
            elif name == "time_scale":
                ops.append(TimeScale(float(value)))
            elif name == "smooth":
                ops.append(Smooth(float(value)))
            else:
                other, sep, span = value.rpartition("@")
                if not sep or not other:
                    raise ValueError(f"--splice: expected OTHER@T0:T1, got {value!r}")
                ops.append(Splice(Path(other), *parse_span(span, "--splice")))
        except ValueError as exc:
            raise typer.BadParameter(str(exc), param_hint=f"--{name.replace('_', '-')}") from None
    return ops


def edit(
    ctx: typer.Context,
    profile: Path = typer.Argument(..., help="Profile to edit.", show_default=False),
    output: Path = typer.Option(..., "-o", "--output", help="Profile file to write."),
    trims: list[str] = typer.Option(
        [], "--trim", metavar="T0:T1", help="Keep T0 <= t <= T1 s (an end may be left open)."
    ),
    scales: list[float] = typer.Option(
        [], "--time-scale", metavar="F", help="Stretch time by F about the start (F > 1: slower)."
    ),
    smooths: list[float] = typer.Option(
        [], "--smooth", metavar="S", help="Log-Euclidean moving average over S seconds."
    ),
    splices: list[str] = typer.Option(
        [],
        "--splice",
        metavar="OTHER@T0:T1",
        help="Take OTHER's stiffness over T0:T1 s, blended over one window at the borders.",
    ),
    force: bool = typer.Option(False, "--force", help="Overwrite the output."),
) -> None:
    """Edit a profile; the operations apply in the order given, and the result records them
    in its history. Every K stays symmetric positive definite."""
    ops = _operations(ctx, trims, scales, smooths, splices)
    if not ops:
        raise typer.BadParameter(
            "give at least one of --trim, --time-scale, --smooth, --splice", param_hint="options"
        )
    edited = edit_file(profile, output, ops, force)
    out.print(
        f"{output}: {len(edited.t)} rows, {edited.t[0]:.3f} – {edited.t[-1]:.3f} s, "
        f"after {len(ops)} operation{'s' if len(ops) != 1 else ''}: "
        + ", ".join(f"{type(op).__name__.lower()}" for op in ops),
        markup=False,
        highlight=False,
    )
