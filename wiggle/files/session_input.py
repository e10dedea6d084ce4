"""A session to read, whatever its file: a wiggle-session HDF5 or a session CSV, opened
with the parameters to use (given, the session's own stored ones, or the defaults)."""

from __future__ import annotations

from pathlib import Path

from wiggle.errors import InputError
from wiggle.files.csv_import import Trajectory, load_csv_session
from wiggle.files.h5format import input_file, sniff_format
from wiggle.files.session import FORMAT as SESSION_FORMAT
from wiggle.files.session import Session, SessionReader
from wiggle.params import Params


def open_session_input(
    path: str | Path, params: Params | None, units: str = "m", trajectory: Trajectory | None = None
) -> tuple[Session | SessionReader, Params]:
    """Open a session file or import a CSV; the parameters to use (given, the session's own, or defaults).

    Returns
    -------
    (source, params): ``source`` has ``len()``, ``read(start, stop)``, ``info``, ``events``,
    ``references``, ``warnings``; close it if it is a :class:`SessionReader`.
    """
    path = input_file(path, "a session file")
    fmt = sniff_format(path)
    if fmt is None:
        if path.suffix.lower() in (".h5", ".hdf5"):
            raise InputError(path, "not a readable HDF5 file (empty, truncated or not HDF5)")
        return load_csv_session(path, params or Params(), units, trajectory), params or Params()
    if fmt != SESSION_FORMAT:
        raise InputError(
            path,
            f"is a {fmt or 'non-wiggle HDF5'} file, expected a wiggle-session",
            "attribute format",
        )
    reader = SessionReader(path)
    if params is None:
        try:
            params = Params.from_dict(reader.info.params, origin=f"{path} (stored)", path=path)
        except InputError:
            reader.close()
            raise
    return reader, params
