"""The ``wiggle`` command: one sub-command per module of this package."""

from __future__ import annotations

import typer

from wiggle import __version__
from wiggle_cli import (
    compose,
    compute,
    demo,
    edit,
    export,
    inspect,
    plot,
    presets,
    record,
    references,
    score,
    simulate,
    view,
)
from wiggle_cli.console import State, run_main

app = typer.Typer(
    name="wiggle",
    help="Teach a robot a variable stiffness profile by wiggling a haptic device.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"wiggle {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    debug: bool = typer.Option(
        False, "--debug", help="Show tracebacks instead of one-line errors."
    ),
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version."
    ),
) -> None:
    State.debug = debug


app.command("record")(record.record)
app.command("compute")(compute.compute)
app.command("compose")(compose.compose)
app.command("edit", cls=edit.OrderedCommand)(edit.edit)
app.command("score")(score.score)
app.command("export")(export.export)
app.command("inspect")(inspect.inspect)
app.add_typer(plot.plot_app, name="plot")
app.command("demo")(demo.demo)
app.command("references")(references.references)
app.add_typer(presets.presets_app, name="presets")
app.command("view")(view.view)
app.command("simulate")(simulate.simulate_command)


def main() -> None:
    """Console-script entry point."""
    run_main(app)


if __name__ == "__main__":
    main()
