"""The one way every command writes a file: never over an existing file without ``force``,
never a half-written file under the final name.

Output is written to a temporary file beside the target (same directory, so the final
``os.replace`` is atomic on POSIX) and renamed only when writing succeeded.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from wiggle.errors import InputError, OutputExistsError


def check_output(path: str | Path, force: bool) -> Path:
    """Fail early, before any work, if ``path`` exists and ``force`` is False, or cannot be made."""
    path = Path(path)
    if path.is_dir():
        raise InputError(path, "is a directory; give a file name for the output")
    if path.exists() and not force:
        raise OutputExistsError(path)
    if not path.parent.exists():
        raise InputError(path, f"output directory {path.parent} does not exist")
    return path


def temporary_beside(path: Path) -> Path:
    """A new empty file ``.NAME.XXXX.part`` beside ``path``, with the mode an output gets.

    The caller renames it to ``path`` when complete (``os.replace``) or removes it.
    """
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    os.close(fd)
    # mkstemp makes the file private (0600); an output should get the usual mode (umask).
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    return Path(tmp)


@contextlib.contextmanager
def atomic_output(path: str | Path, force: bool = False) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it to ``path``.

    On any exception the temporary file is removed and ``path`` is left as it was.
    """
    path = check_output(path, force)
    tmp_path = temporary_beside(path)
    try:
        yield tmp_path
        if path.exists() and not force:  # appeared while we worked
            raise OutputExistsError(path)
        os.replace(tmp_path, path)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise
