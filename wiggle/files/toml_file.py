"""Reading a TOML file (parameters, reference sets) with one-line errors that name it."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from wiggle.errors import InputError


def read_toml(path: str | Path, what: str) -> dict[str, Any]:
    """Parse the TOML file ``path``; ``what`` names the kind of file in error messages.

    Raises
    ------
    InputError
        for a missing file, a directory, non-text content or invalid TOML.
    """
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise InputError(path, "no such file") from None
    except IsADirectoryError:
        raise InputError(path, f"is a directory, not a {what}") from None
    except UnicodeDecodeError:
        raise InputError(path, "not a text (TOML) file") from None
    except OSError as exc:
        raise InputError(path, f"cannot read ({exc.strerror})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(path, f"not valid TOML: {exc}") from None
    except ValueError as exc:  # e.g. an integer of thousands of digits
        raise InputError(path, f"not usable TOML: {' '.join(str(exc).split())[:200]}") from None
