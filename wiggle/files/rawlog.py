"""The session's raw log: an append-only copy of every sample and event, written ahead of HDF5.

HDF5 cannot survive a write that fails half-way (a full disk, a file-size limit): its
metadata flush fails and the file no longer opens. A file of fixed-size records written
with one ``os.write`` per batch can: at any moment it is a header followed by whole records
and at most one partial record, which a truncation to whole records removes (DESIGN 8).
:class:`~wiggle.files.session.SessionWriter` therefore writes each batch here first, then to HDF5;
on a clean close the raw log is deleted; after a write error the session is rebuilt from it,
or, when not even that fits, the raw log itself becomes the session, and
:class:`~wiggle.files.session.SessionReader` reads it like any session.

Layout (little-endian)::

    magic        14 bytes   b"WIGGLE-RAWLOG\\n"
    version      u4         1
    header_len   u4         bytes of the header that follows
    header       JSON (UTF-8): format "wiggle-session", the session's root attributes
                 (rate_hz, source, participant, seed, device_info, params, created,
                 software_version, format_version), "orientation" (whether the
                 ee_orientation field is a measurement), "references" (the set or null),
                 "record" (the record's numpy dtype description), padded with spaces to a
                 multiple of 8 bytes
    records      RECORD_DTYPE each: kind 1 = one sample, kind 2 = one event

SI units and conventions as in the session (:mod:`wiggle.files.session`): positions in m, base
frame REP-103, device and force in the device frame, stiffness N/m row-major, quaternion
(x, y, z, w).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from wiggle.errors import InputError

MAGIC = b"WIGGLE-RAWLOG\n"
VERSION = 1
KIND_SAMPLE = 1
KIND_EVENT = 2

RECORD_DTYPE = np.dtype(
    [
        ("kind", "<u4"),
        ("buttons", "<u4"),
        ("t", "<f8"),
        ("device", "<f8", (3,)),
        ("marker", "<f8", (3,)),
        ("ee", "<f8", (3,)),
        ("stiffness", "<f8", (3, 3)),
        ("force", "<f8", (3,)),
        ("ee_orientation", "<f8", (4,)),
        ("event_trial", "<i8"),
        ("event_kind", "S16"),
        ("event_reference", "S64"),
    ]
)
SAMPLE_COLUMNS = ("t", "device", "marker", "ee", "buttons", "stiffness", "force", "ee_orientation")
_PREFIX = len(MAGIC) + 8


def raw_log_path(session: str | Path) -> Path:
    """Where the raw log of ``session`` lives while it is written: ``.NAME.rawlog`` beside it."""
    session = Path(session)
    return session.with_name(f".{session.name}.rawlog")


def is_raw_log(path: str | Path) -> bool:
    """Whether ``path`` is a raw log (by its magic bytes)."""
    try:
        with open(path, "rb") as f:
            return f.read(len(MAGIC)) == MAGIC
    except OSError:
        return False


class RawLogWriter:
    """Append samples and events as fixed-size records; every write is whole or undone.

    Parameters
    ----------
    path : the raw log's file, created (truncated).
    header : JSON-able facts of the session (see the module docstring).
    """

    def __init__(self, path: Path, header: dict[str, Any]) -> None:
        self.path = path
        body = json.dumps({**header, "record": RECORD_DTYPE.descr}).encode()
        body += b" " * (-len(body) % 8)
        head = MAGIC + np.array([VERSION, len(body)], "<u4").tobytes() + body
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._end = 0  # bytes known to be whole records (or the header)
        self.samples = 0
        self.events = 0
        self._pending: list[np.ndarray] = []
        self._write(head)

    def add_event(self, t: float, kind: str, trial: int, reference: str) -> None:
        """Queue one event; it is written with the next batch of samples (or :meth:`sync`)."""
        r = np.zeros(1, RECORD_DTYPE)
        r["kind"] = KIND_EVENT
        r["t"] = t
        r["event_trial"] = trial
        r["event_kind"] = kind.encode()[:16]
        r["event_reference"] = reference.encode()[:64]
        self._pending.append(r)

    def append(self, columns: dict[str, np.ndarray], m: int) -> None:
        """Write ``m`` samples (``columns`` by name, absent ones zero) and the queued events."""
        r = np.zeros(m, RECORD_DTYPE)
        r["kind"] = KIND_SAMPLE
        for name, values in columns.items():
            r[name] = values
        self._commit([*self._pending, r], m)

    def sync(self) -> None:
        """Write the queued events."""
        if self._pending:
            self._commit(self._pending, 0)

    def _commit(self, parts: list[np.ndarray], m: int) -> None:
        records = np.concatenate(parts) if len(parts) > 1 else parts[0]
        n_events = len(records) - m
        self._write(records.tobytes())
        self._pending = []
        self.samples += m
        self.events += n_events

    def _write(self, data: bytes) -> None:
        view = memoryview(data)
        try:
            while view:
                view = view[os.write(self._fd, view) :]
        except BaseException:
            # Undo the partial record: shrinking a file needs no free space.
            os.ftruncate(self._fd, self._end)
            os.lseek(self._fd, self._end, os.SEEK_SET)
            raise
        self._end += len(data)

    def close(self) -> None:
        """Close the file (idempotent)."""
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


class _Column:
    """One field of the sample records, sliceable by row like an h5py dataset."""

    def __init__(self, records: np.ndarray, rows: np.ndarray, name: str) -> None:
        self._records, self._rows, self._name = records, rows, name
        self.shape = (len(rows), *records.dtype[name].shape)

    def __getitem__(self, index: slice | int) -> np.ndarray:
        rows = self._rows[index]
        return np.array(self._records[self._name][rows])


class RawLog:
    """A raw log opened for reading (memory-mapped; rows are copied only when read).

    Attributes
    ----------
    header : the header's facts.
    columns : the sample fields as sliceable columns (``ee_orientation`` only when recorded).
    events : (t, kind, trial, reference) arrays of the event records.
    partial_bytes : bytes of a trailing partial record (ignored).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = path = Path(path)
        with open(path, "rb") as f:
            prefix = f.read(_PREFIX)
            if len(prefix) < _PREFIX or prefix[: len(MAGIC)] != MAGIC:
                raise InputError(path, "not a raw log (bad magic or header)")
            version, length = np.frombuffer(prefix[len(MAGIC) :], "<u4")
            if version != VERSION:
                raise InputError(path, f"raw log version {version}; this wiggle reads {VERSION}")
            body = f.read(int(length))
        if len(body) < length:
            raise InputError(path, "raw log header is cut short")
        try:
            header = json.loads(body.decode("utf-8"))
        except (UnicodeDecodeError, ValueError) as exc:
            raise InputError(path, f"raw log header is not JSON ({exc})") from None
        if not isinstance(header, dict):
            raise InputError(path, "raw log header is not a JSON object")
        record = header.get("record")
        try:
            stored = np.dtype([tuple(d) for d in record])  # type: ignore[union-attr]
        except (TypeError, ValueError):
            stored = None
        if stored != RECORD_DTYPE:
            raise InputError(path, "raw log records of an unknown layout", "header key record")
        self.header = header
        offset = _PREFIX + int(length)
        size = path.stat().st_size
        n = (size - offset) // RECORD_DTYPE.itemsize
        self.partial_bytes = (size - offset) % RECORD_DTYPE.itemsize
        records = (
            np.memmap(path, RECORD_DTYPE, mode="r", offset=offset, shape=(n,))
            if n
            else np.zeros(0, RECORD_DTYPE)
        )
        kinds = records["kind"]
        bad = np.flatnonzero((kinds != KIND_SAMPLE) & (kinds != KIND_EVENT))
        if len(bad):
            raise InputError(path, f"record of unknown kind {kinds[bad[0]]}", f"record {bad[0]}")
        rows = np.flatnonzero(kinds == KIND_SAMPLE)
        names = SAMPLE_COLUMNS if header.get("orientation") else SAMPLE_COLUMNS[:-1]
        self.columns = {name: _Column(records, rows, name) for name in names}
        ev = np.array(records[kinds == KIND_EVENT])
        try:
            self.events = (
                ev["t"].astype(np.float64),
                tuple(k.decode() for k in ev["event_kind"]),
                ev["event_trial"].astype(np.int64),
                tuple(r.decode() for r in ev["event_reference"]),
            )
        except UnicodeDecodeError:
            raise InputError(path, "event of an unexpected encoding", "raw log events") from None
