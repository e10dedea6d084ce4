"""What a profile was made from: file hashes and the history of operations.

A profile's ``history`` attribute (JSON list, oldest first) holds one entry per operation
that made it::

    {"operation": "compute" | "compose" | "edit" | "refine",
     "arguments": {...},                       # what the operation was given
     "sources": [{"path": ..., "absolute_path": ..., "sha256": ..., "history": [...]}, ...],
     "software_version": "0.1.0", "time": "2026-12-15T03:00:00+00:00"}

A source that is itself a profile carries its own history, so the whole tree back to the
recorded sessions is in the file, and the profile can be rebuilt from its sources.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any, BinaryIO

from wiggle import __version__


def file_sha256(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(1 << 20):
            h.update(block)
    return h.hexdigest()


class FileHash:
    """The SHA-256 of a file, read in a thread of its own at the lowest priority (hashlib
    and file reads release the GIL, so it runs beside numpy work, in the time the threads
    on the critical path leave). :meth:`result` hashes whatever is left in the calling
    thread, at the caller's priority: on a busy machine a thread at the lowest priority
    may hardly run, and the caller must not wait for it. :meth:`cancel` stops it at the
    next block; the thread is a daemon, so an interrupted command never waits for it.

    Blocks are hashed in file order, one at a time under a lock, by whichever thread
    holds it: the digest is that of the whole file, as :func:`file_sha256` gives it.
    """

    #: Bytes per block (the most the caller of :meth:`result` waits for the thread).
    BLOCK = 1 << 18

    def __init__(self, path: str | Path) -> None:
        import threading

        self._path = Path(path)
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._sha = hashlib.sha256()
        self._file: BinaryIO | None = None
        self._done = False  # the whole file is hashed
        self._taken = False  # result() hashes the rest
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="input-sha256", daemon=True)
        self._thread.start()

    def _step(self) -> None:
        """Hash the next block (the lock held); at the end of the file, close it."""
        if self._file is None:
            self._file = open(self._path, "rb")  # closed at the end, on cancel or on error
        block = self._file.read(self.BLOCK)
        if block:
            self._sha.update(block)
            return
        self._done = True
        self._file.close()

    def _run(self) -> None:
        _lower_this_threads_priority()
        try:
            while not self._stop.is_set():
                with self._lock:
                    if self._taken or self._done:
                        return
                    self._step()
        except BaseException as exc:  # handed to result()
            self._error = exc
        finally:
            if self._stop.is_set():
                with self._lock:
                    if self._file is not None:
                        self._file.close()

    def result(self) -> str:
        """The hex digest, once the whole file is hashed (the rest in this thread); re-raises
        the thread's error."""
        # Said before waiting for the lock: the thread then stops after the block it
        # holds the lock for, rather than taking the lock again for the next one.
        self._taken = True
        with self._lock:
            if self._error is not None:
                raise self._error
            if self._stop.is_set():
                raise RuntimeError("the hash was cancelled")
            try:
                while not self._done:
                    self._step()
            except BaseException:
                if self._file is not None:
                    self._file.close()
                raise
            digest = self._sha.hexdigest()
        self._thread.join()
        return digest

    def cancel(self) -> None:
        """Stop reading (the result is then unavailable)."""
        self._stop.set()


def _lower_this_threads_priority() -> None:
    """Nice this thread as far as it goes (Linux only: there a thread is a task with a nice
    of its own; elsewhere the call would take a thread id for a process id).

    The hash is wanted only when the work beside it ends, and on two cores it would take
    a third of each from the threads on the critical path (compute's kernel, reads and
    writes); at the lowest priority it runs in the time they leave.
    """
    import os
    import sys
    import threading

    if not sys.platform.startswith("linux"):
        return
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 19)
    except (AttributeError, OSError):  # not permitted: full priority, slower
        pass


def source(
    path: str | Path, sha256: str | None = None, history: Sequence[dict[str, Any]] = ()
) -> dict[str, Any]:
    """A history source: its path as given and absolute (a moved folder is still found by
    name and hash), its SHA-256 (computed when not given) and its own history."""
    entry: dict[str, Any] = {
        "path": str(path),
        "absolute_path": str(Path(path).resolve()),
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
    from wiggle.files.h5format import sniff_format
    from wiggle.files.session import FORMAT as SESSION_FORMAT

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
