"""``wiggle presets``: the shipped parameter sets, reference sets and examples, by name."""

from __future__ import annotations

import sys

import typer

from wiggle.files.presets import find_preset, list_presets
from wiggle_cli.console import out
from wiggle_cli.tables import Table

presets_app = typer.Typer(
    help="List the shipped presets, or print one (to copy and edit it).",
    invoke_without_command=True,
    no_args_is_help=False,
)

_KIND_LABELS = {
    "params": "parameters",
    "references": "references",
    "example": "example",
    "robot": "robot",
}
_OPTIONS = {
    "params": "--params NAME",
    "references": "--references NAME",
    "example": "",
    "robot": "--robot NAME",
}


@presets_app.callback()
def presets(ctx: typer.Context) -> None:
    """List the shipped presets, one line each: kind, name, what it is."""
    if ctx.invoked_subcommand is not None:
        return
    table = Table(box=None, show_header=True, header_style="bold", pad_edge=False)
    for column in ("kind", "name", "what it is", "use as"):
        table.add_column(column)
    for p in list_presets():
        table.add_row(_KIND_LABELS[p.kind], p.name, p.summary, _OPTIONS[p.kind])
    out.print(table)


@presets_app.command("show")
def show(
    name: str = typer.Argument(..., help="Preset name (see `wiggle presets`).", show_default=False),
) -> None:
    """Print a preset's file as it is, e.g. `wiggle presets show default > mine.toml`."""
    preset = find_preset(name)  # an unknown name: the one-line error listing the names
    sys.stdout.write(preset.path.read_text(encoding="utf-8"))
    sys.stdout.flush()
