"""The ``wiggle`` command: one sub-command per module of this package, each imported only
when it runs.

A command's module brings the library with it (numpy, h5py, scipy, …): importing all of them
to print ``--version`` or the list of commands cost half a second. :data:`COMMANDS` names
each command's module and its one-line description (its docstring's first paragraph, which
``--help`` lists; a test holds the two equal), and :class:`LazyGroup` imports a module when
its command is invoked or its own ``--help`` is asked for.
"""

from __future__ import annotations

import difflib
import importlib
from typing import Any

import typer
from typer._click import exceptions as click_exceptions
from typer.core import TyperCommand, TyperGroup

from wiggle import __version__
from wiggle_cli import help_text
from wiggle_cli.console import State, run_main

help_text.install()

#: name -> (module in this package, attribute, "command" or "group", the line --help lists).
COMMANDS: dict[str, tuple[str, str, str, str]] = {
    "record": (
        "record",
        "record",
        "command",
        "Record a wiggling session: live stiffness, force feedback, live view.",
    ),
    "compute": (
        "compute",
        "compute",
        "command",
        "Compute the time-stamped stiffness profile of sessions.",
    ),
    "compose": (
        "compose",
        "compose",
        "command",
        "Compose demonstrations in compliance space: their window covariances add (eq. 2), "
        "eq. 5 maps the sum to K.",
    ),
    "edit": (
        "edit",
        "edit",
        "command",
        "Edit a profile; the operations apply in the order given, and the result records them "
        "in its history. Every K stays symmetric positive definite.",
    ),
    "score": (
        "score",
        "score",
        "command",
        "Score trials against their reference ellipsoids (paper III-C) and test conditions "
        "(Table I).",
    ),
    "export": (
        "export",
        "export",
        "command",
        "Export a stiffness profile for an impedance controller, after safety checks.",
    ),
    "inspect": (
        "inspect",
        "inspect",
        "command",
        "Summarise a wiggle file: format, version, sizes, time span, parameters, trials.",
    ),
    "plot": (
        "plot",
        "plot_app",
        "group",
        "Draw a profile (Fig. 3), its compliance ellipsoids, or scores (Fig. 4) to a .png, "
        '.svg or .pdf (needs matplotlib: pip install "wiggle\\[plot]").',
    ),
    "demo": (
        "demo",
        "demo",
        "command",
        "Run a short simulated user study: record, compute, score, export; then compose a "
        "2-DoF profile from two 1-DoF demonstrations and score it.",
    ),
    "references": (
        "references",
        "references",
        "command",
        "Write the reference ellipsoids of a study protocol (e.g. icar2021) as a TOML file.",
    ),
    "presets": (
        "presets",
        "presets_app",
        "group",
        "List the shipped presets, or print one (to copy and edit it).",
    ),
    "view": (
        "view",
        "view",
        "command",
        "Scrub through sessions and profiles in 3D: the ellipsoid along the trajectory, the "
        "marker and force, and each trial's ellipsoid at the press over its reference.",
    ),
    "simulate": (
        "simulate",
        "simulate_command",
        "command",
        "Execute a profile on a simulated arm; realised against commanded stiffness and damping.",
    ),
}


def load_command(name: str) -> Any:
    """The click command of ``name``, its module imported now."""
    module_name, attribute, kind, _ = COMMANDS[name]
    module = importlib.import_module(f"wiggle_cli.{module_name}")
    target = getattr(module, attribute)
    if kind == "group":
        return typer.main.get_group(target)
    one = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
    # A module may parse its command itself (edit keeps the order of its options).
    one.command(name, cls=getattr(module, "COMMAND_CLASS", TyperCommand))(target)
    command = typer.main.get_command(one)
    command.name = name
    return command


class LazyGroup(TyperGroup):
    """The commands of :data:`COMMANDS`: listed by their line, loaded when they run."""

    def list_commands(self, ctx: Any) -> list[str]:
        return list(COMMANDS)

    def get_command(self, ctx: Any, cmd_name: str) -> Any:
        if cmd_name in self.commands:
            return self.commands[cmd_name]
        if cmd_name not in COMMANDS:
            return None
        # The listing needs only the name and its line: no import.
        return TyperCommand(name=cmd_name, help=COMMANDS[cmd_name][3])

    def resolve_command(self, ctx: Any, args: list[str]) -> Any:
        if args and args[0] in COMMANDS and args[0] not in self.commands:
            self.commands[args[0]] = load_command(args[0])
        try:
            return super().resolve_command(ctx, args)
        except click_exceptions.UsageError as exc:
            # typer suggests from the commands loaded so far: none here, so from the list
            close = difflib.get_close_matches(args[0], COMMANDS) if args else []
            if close and "Did you mean" not in exc.message:
                names = ", ".join(repr(c) for c in close)
                exc.message = f"{exc.message.rstrip('.')}. Did you mean {names}?"
            raise


app = typer.Typer(
    name="wiggle",
    cls=LazyGroup,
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


def main() -> None:
    """Console-script entry point."""
    run_main(app)


if __name__ == "__main__":
    main()
