"""The ``wiggle`` console script: signals handled before anything heavy is imported.

SIGINT and SIGTERM raise ``SystemExit(130)`` / ``SystemExit(143)`` in the main thread, so
every ``finally`` runs (temporary files are removed) on the way out, and one line says what
happened; ``--debug`` also prints where the signal came in. ``wiggle record`` installs its
own handlers while it records (a stop request ends the recording cleanly). numpy's
floating-point warnings are off: where a non-finite value means bad data, the code checks
for it and says so in the one ``error:`` line.
"""

from __future__ import annotations

import signal
import sys
import traceback
from types import FrameType

_DEBUG = "--debug" in sys.argv[1:]


class Interrupted(SystemExit):
    """A signal ended the command (exit status 128 + the signal's number)."""


_said = False
_rearm = signal.SIGINT


def _stop(signum: int, frame: FrameType | None) -> None:
    global _said
    from wiggle.files.output import defer_signal

    if defer_signal(signum):
        return  # inside a clean-up or a short write: it comes back right after
    if isinstance(sys.exc_info()[1], Interrupted):
        return  # already on its way out (a clean-up is running): let it finish
    if not _said:
        name = "Ctrl-C" if signum == signal.SIGINT else signal.Signals(signum).name
        sys.stderr.write(f"interrupted ({name})\n")
        if _DEBUG and frame is not None:
            traceback.print_stack(frame, file=sys.stderr)
        _said = True
    raise Interrupted(128 + signum)


def _unraisable(hook: object) -> object:
    """A signal that lands inside a C callback (h5py's type conversion) cannot leave it:
    Python would print it as "Exception ignored" and go on. Raise the signal again instead,
    so it ends the command at the next chance, and print nothing."""

    def unraisable(info: object) -> None:
        exc = getattr(info, "exc_value", None)
        if isinstance(exc, Interrupted):
            # Again in 10 ms, from a timer signal: raised here, it would be lost again.
            global _rearm
            _rearm = int(exc.code) - 128  # type: ignore[arg-type]
            signal.setitimer(signal.ITIMER_REAL, 0.01)
            return
        hook(info)  # type: ignore[operator]

    return unraisable


def main() -> None:
    """Install the handlers, then import and run the app."""
    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    # A file-size limit (RLIMIT_FSIZE) must fail the write (EFBIG), not kill the process.
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    signal.signal(signal.SIGALRM, lambda _s, frame: _stop(_rearm, frame))
    sys.unraisablehook = _unraisable(sys.unraisablehook)  # type: ignore[assignment]
    import numpy as np

    np.seterr(all="ignore")
    from wiggle.files.output import remove_temporaries
    from wiggle_cli.app import main as app_main

    try:
        app_main()
    finally:
        remove_temporaries()
