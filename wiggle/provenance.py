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
