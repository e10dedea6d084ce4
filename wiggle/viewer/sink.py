"""Where a replayed recording goes: the native viewer (``spawn``), a web viewer (``web``,
served on 127.0.0.1 until the caller is done with it) or a ``.rrd`` file.

A file is written under a temporary name beside it and renamed when the recording is
complete, so no half-written ``.rrd`` is left under the final name (nor over an existing
one without ``force``). The viewer processes are :mod:`wiggle.viewer.process`'s: every wait
has a timeout, and no server outlives the call (the native viewer's window stays open for
the user, unless it failed).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from wiggle.errors import InputError
from wiggle.files.output import check_output, temporary_beside
from wiggle.viewer.process import RerunProcess, flush, serve_web, spawn_native
from wiggle.viewer.rrd_file import RrdFile

#: The sinks that are not files.
VIEWERS = ("spawn", "web")


def check_sink(sink: str | Path | None, force: bool, inputs: Sequence[Path] = ()) -> Path | None:
    """The ``.rrd`` path of ``sink`` checked before any work (None for a viewer)."""
    if sink is None or str(sink) in VIEWERS:
        return None
    final = Path(sink)
    if final.suffix != ".rrd":
        raise InputError(final, "a viewer recording must end in .rrd (or use spawn, web)")
    check_output(final, force, inputs=inputs)
    return final


@contextlib.contextmanager
def recording(
    rec: Any,
    sink: str | Path | None,
    force: bool,
    inputs: Sequence[Path] = (),
    blueprint: Any = None,
    on_url: Callable[[str], None] | None = None,
    keep_serving: Callable[[], None] | None = None,
) -> Iterator[Any]:
    """Open ``rec`` on ``sink`` (None or ``"spawn"``: the native viewer; ``"web"``: a web
    viewer, its URL passed to ``on_url``), yield it, then flush and, for a file, rename it
    into place; for the web viewer, ``keep_serving`` is called (it returns when the user is
    done) before the server stops. On an error the temporary is removed and any viewer
    started is stopped."""
    final = check_sink(sink, force, inputs)
    tmp = None
    viewer: RerunProcess | None = None
    web = str(sink) == "web"
    if final is None and web:
        viewer, url = serve_web(rec, blueprint)
        if on_url is not None:
            on_url(url)
    elif final is None:
        viewer = spawn_native(rec, blueprint)
    else:
        tmp = temporary_beside(final)
        rrd = RrdFile(rec, tmp, blueprint)
    ok = False
    try:
        yield rec
        if tmp is not None and final is not None:
            rrd.close()
            rec.disconnect()
            os.replace(tmp, final)
            tmp = None
        else:
            flush(rec)
            if web and keep_serving is not None:
                keep_serving()
        ok = True
    finally:
        if tmp is not None:
            tmp.unlink(missing_ok=True)
        if viewer is not None and (web or not ok):
            viewer.stop()
