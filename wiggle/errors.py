"""The exceptions the library raises for bad input.

Every message is one line that names the file and the place (line, key or dataset), so a
command-line front end can print it as it is.
"""

from __future__ import annotations

from pathlib import Path


class WiggleError(Exception):
    """Base class of every error caused by the user's input rather than by a bug."""


class InputError(WiggleError):
    """A file, or a place in a file, that cannot be used.

    Parameters
    ----------
    path : path of the offending file, or None when the input is not a file.
    message : what is wrong, without the path.
    where : the place in the file: ``"line 12"``, ``"dataset /samples/t"``, ``"key method.rate_hz"``.
    """

    def __init__(self, path: str | Path | None, message: str, where: str | None = None) -> None:
        self.path = None if path is None else Path(path)
        self.where = where
        # One line, whatever a library's message carried (YAML and HDF5 errors span several).
        message = " ".join(line.strip() for line in message.splitlines() if line.strip())
        self.detail = message
        prefix = "" if path is None else f"{path}"
        if where:
            prefix = f"{prefix}, {where}" if prefix else where
        super().__init__(f"{prefix}: {message}" if prefix else message)


class OutputExistsError(WiggleError):
    """The output file exists and the caller did not ask to overwrite it."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        super().__init__(f"{path}: already exists (use --force to overwrite)")
