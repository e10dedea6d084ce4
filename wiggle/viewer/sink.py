"""Where a replayed recording goes: the native viewer (``spawn``) or a ``.rrd`` file.

A file is written under a temporary name beside it and renamed when the recording is
complete, so no half-written ``.rrd`` is left under the final name (nor over an existing
one without ``force``).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from wiggle.errors import InputError
from wiggle.files.output import check_output, temporary_beside
from wiggle.viewer import ViewerUnavailable


def check_sink(sink: str | Path | None, force: bool, inputs: Sequence[Path] = ()) -> Path | None:
    """The ``.rrd`` path of ``sink`` checked before any work (None for the native viewer)."""
    if sink is None or str(sink) == "spawn":
        return None
    final = Path(sink)
    if final.suffix != ".rrd":
        raise InputError(final, "a viewer recording must end in .rrd (or use spawn)")
    check_output(final, force, inputs=inputs)
    return final


@contextlib.contextmanager
def recording(
    rec: Any,
    sink: str | Path | None,
    force: bool,
    inputs: Sequence[Path] = (),
    blueprint: Any = None,
) -> Iterator[Any]:
    """Open ``rec`` on ``sink`` (None or ``"spawn"``: the native viewer), yield it, then
    flush and, for a file, rename it into place; on an error the temporary is removed."""
    final = check_sink(sink, force, inputs)
    tmp = None
    if final is None:
        try:
            rec.spawn(default_blueprint=blueprint)
        except Exception as exc:
            raise ViewerUnavailable(f"cannot start the native Rerun viewer ({exc})") from None
    else:
        tmp = temporary_beside(final)
        rec.save(tmp, default_blueprint=blueprint)
    try:
        yield rec
        rec.flush()
        rec.disconnect()
        if tmp is not None and final is not None:
            os.replace(tmp, final)
            tmp = None
    finally:
        if tmp is not None:
            tmp.unlink(missing_ok=True)
