"""What a profile was made from: file hashes and the history of operations.

A profile's ``history`` attribute (JSON list, oldest first) holds one entry per operation
that made it::

    {"operation": "compute" | "compose" | "edit" | "refine",
     "arguments": {...},                       # what the operation was given
     "sources": [{"path": ..., "sha256": ..., "history": [...]}, ...],
     "software_version": "0.1.0", "time": "2026-12-15T03:00:00+00:00"}

A source that is itself a profile carries its own history, so the whole tree back to the
recorded sessions is in the file, and the profile can be rebuilt from its sources.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from wiggle import __version__


def file_sha256(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(1 << 20):
            h.update(block)
    return h.hexdigest()


class FileHash:
    """The SHA-256 of a file, read in a thread of its own (hashlib and file reads release
    the GIL, so it runs beside numpy work). :meth:`cancel` stops it at the next block;
    the thread is a daemon, so an interrupted command never waits for it."""

    def __init__(self, path: str | Path) -> None:
        import threading

        self._path = Path(path)
        self._stop = threading.Event()
        self._digest: str | None = None
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="input-sha256", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        _lower_this_threads_priority()
        try:
            h = hashlib.sha256()
            with open(self._path, "rb") as f:
                while not self._stop.is_set() and (block := f.read(1 << 20)):
                    h.update(block)
            self._digest = h.hexdigest()
        except BaseException as exc:  # handed to result()
            self._error = exc

    def result(self) -> str:
        """The hex digest (waits for the thread); re-raises its error."""
        self._thread.join()
        if self._error is not None:
            raise self._error
        if self._stop.is_set() or self._digest is None:
            raise RuntimeError("the hash was cancelled")
        return self._digest

    def cancel(self) -> None:
        """Stop reading (the result is then unavailable)."""
        self._stop.set()


def _lower_this_threads_priority() -> None:
    """Nice this thread as far as it goes (Linux: a thread is a task with its own nice).

    The hash is wanted only when the work beside it ends, and on two cores it would take
    a third of each from the threads on the critical path (compute's kernel, reads and
    writes); at the lowest priority it runs in the time they leave.
    """
    import os
    import threading

    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 19)
    except (AttributeError, OSError):  # not Linux, or not permitted: full priority, slower
        pass


def source(
    path: str | Path, sha256: str | None = None, history: Sequence[dict[str, Any]] = ()
) -> dict[str, Any]:
    """A history source: its path, SHA-256 (computed when not given) and own history."""
    entry: dict[str, Any] = {
        "path": str(path),
        "sha256": sha256 if sha256 is not None else file_sha256(path),
    }
    if history:
        entry["history"] = list(history)
    return entry


def operation(
    name: str, arguments: dict[str, Any], sources: Sequence[dict[str, Any]]
) -> dict[str, Any]:
    """One history entry (see the module docstring)."""
    return {
        "operation": name,
        "arguments": arguments,
        "sources": list(sources),
        "software_version": __version__,
        "time": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
    }


def source_session(source_file: str, source_sha256: str, beside: Path) -> Path | None:
    """The session a profile was computed from, if it can be found *unchanged*: at its
    stored path, or under its name beside the profile, with the stored SHA-256."""
    from wiggle.errors import InputError
    from wiggle.h5format import sniff_format
    from wiggle.session import FORMAT as SESSION_FORMAT

    if not source_file:
        return None
    for cand in dict.fromkeys([Path(source_file), beside.parent / Path(source_file).name]):
        try:
            if not cand.is_file() or sniff_format(cand) != SESSION_FORMAT:
                continue
            if source_sha256 and file_sha256(cand) != source_sha256:
                continue
        except (InputError, OSError):
            continue
        return cand
    return None
