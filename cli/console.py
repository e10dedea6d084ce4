"""The one error-reporting and output path every command shares.

Data errors print one line ``error: ...`` on stderr and exit with status 1; ``--debug``
shows the traceback instead. Usage errors are typer's own (status 2).
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
from rich.text import Text

# markup=False: paths and messages are user text; "[x]" in a file name must print as it is.
out = Console(highlight=False, markup=False)
err = Console(stderr=True, highlight=False, soft_wrap=True, markup=False)
if not out.is_terminal and "COLUMNS" not in os.environ:
    out.width = 200  # a pipe or a file: do not cut tables to 80 columns


class State:
    """Options of the top-level callback."""

    debug = False


def warn(message: str) -> None:
    """One line ``warning: ...`` on stderr."""
    err.print(Text("warning: ", style="yellow") + Text(message))


def wait_for_enter() -> None:
    """Hold a web viewer's server until the user presses Enter (at once without a terminal:
    nothing could press it)."""
    import contextlib
    import sys

    if sys.stdin.isatty():
        out.print("the web viewer keeps serving; press Enter to stop it", highlight=False)
        with contextlib.suppress(EOFError):
            input()


def shown_origin(origin: str) -> str:
    """Where parameters came from, as a user reads it: a shipped preset by its name, a
    file relative to the working directory when it is under it (no site-packages path)."""
    from pathlib import Path

    from wiggle.files.presets import preset_of

    preset = preset_of(origin) if origin and not origin.endswith(")") else None
    if preset is not None:
        return f"preset {preset.name}"
    try:
        return str(Path(origin).resolve().relative_to(Path.cwd().resolve()))
    except (ValueError, OSError):
        return origin


def heading(text: str) -> None:
    """A bold line on stdout (a step of a longer job)."""
    out.print(Text(text, style="bold"))


def fail(message: str) -> None:
    """One line ``error: ...`` on stderr, exit status 1 (no traceback, even with --debug)."""
    err.print(f"error: {message}", markup=False)
    raise SystemExit(1)


@contextlib.contextmanager
def progress_bar(label: str, enabled: bool = True) -> Iterator[Progress]:
    """A progress bar on stderr, shown only on a terminal."""
    bar = Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=err,
        transient=True,
        disable=not (enabled and err.is_terminal),
    )
    with bar:
        yield bar


def report_exception(exc: BaseException) -> int:
    """Print an exception as the one-line error and return the exit status."""
    from wiggle.errors import WiggleError

    if isinstance(exc, WiggleError):
        err.print(f"error: {exc}", markup=False)
        return 1
    from wiggle.files.output import os_error_line

    if isinstance(exc, OSError | RuntimeError) and _disk_full(exc):
        detail = os_error_line(exc) if isinstance(exc, OSError) else _one_line(exc)
        err.print(
            f"error: the disk is full or a file-size limit was reached while writing ({detail})",
            markup=False,
        )
        return 1
    if isinstance(exc, OSError):
        err.print(f"error: {os_error_line(exc)}", markup=False)
        return 1
    if isinstance(exc, MemoryError):
        err.print(
            "error: out of memory (an option asks for more data than fits; try smaller values)"
        )
        return 1
    if isinstance(exc, KeyboardInterrupt):
        err.print("interrupted", markup=False)
        return 130
    raise exc


def _click_exception() -> type[Exception]:
    # Typer re-exports click's BadParameter (vendored in typer >= 0.2x, click's own before):
    # its base class ClickException is what every usage error derives from, in either case.
    import typer

    return next(c for c in typer.BadParameter.__mro__ if c.__name__ == "ClickException")


_CLICK_EXCEPTION = _click_exception()


def _one_line(exc: BaseException) -> str:
    return " ".join(str(getattr(exc, "strerror", None) or exc).split())


def _disk_full(exc: BaseException) -> bool:
    """ENOSPC or EFBIG, as the OS says it or as HDF5 words it inside its message."""
    import errno

    if getattr(exc, "errno", None) in (errno.ENOSPC, errno.EFBIG):
        return True
    text = str(exc)
    return f"errno = {errno.ENOSPC}," in text or f"errno = {errno.EFBIG}," in text


def run_main(app: object) -> None:
    """Run the typer app with the shared error path.

    Usage errors are one line too, ``error: ...`` with a pointer to ``--help``, exit 2
    (click's own rendering is a multi-line panel).
    """
    import typer

    try:
        status = app(standalone_mode=False)  # type: ignore[operator]
    except SystemExit:
        raise
    except _CLICK_EXCEPTION as exc:
        ctx = getattr(exc, "ctx", None)
        if type(exc).__name__ == "NoArgsIsHelpError" and ctx is not None:
            out.print(ctx.get_help(), markup=False, highlight=False)
            sys.exit(exc.exit_code)
        hint = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
        message = " ".join(exc.format_message().split())
        err.print(f"error: {message}{hint}", markup=False)
        sys.exit(exc.exit_code)
    except typer.Abort:
        err.print("aborted", markup=False)
        sys.exit(1)
    except BaseException as exc:
        if State.debug:
            raise
        status = report_exception(exc)
        if _disk_full(exc):
            # HDF5 keeps the failed file's buffers and crashes flushing them at exit: the
            # outputs are already removed, so leave without its shutdown.
            from wiggle.files.output import remove_temporaries

            remove_temporaries()
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(status)
        sys.exit(status)
    sys.exit(status if isinstance(status, int) else 0)
