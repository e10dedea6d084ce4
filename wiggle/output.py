"""The one way every command writes a file: never over an existing file without ``force``,
never a half-written file under the final name.

Output is written to a temporary file beside the target (same directory, so the final
``os.replace`` is atomic on POSIX) and renamed only when writing succeeded.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path

from wiggle.errors import InputError, OutputExistsError


def check_output(path: str | Path, force: bool, inputs: Sequence[str | Path | None] = ()) -> Path:
    """Fail early, before any work, if ``path`` exists and ``force`` is False, cannot be made,
    is one of ``inputs`` (the same file by any name: path, hard link, symbolic link; with or
    without ``force``), or is being written by another wiggle process.
    """
    path = Path(path)
    if path.is_dir():
        raise InputError(path, "is a directory; give a file name for the output")
    refuse_inputs(path, inputs)
    if path.exists() and not force:
        raise OutputExistsError(path)
    if not path.parent.exists():
        raise InputError(path, f"output directory {path.parent} does not exist")
    _refuse_if_locked(path)
    return path


def refuse_inputs(path: str | Path, inputs: Sequence[str | Path | None]) -> None:
    """Refuse an output that is one of the inputs: the same file by any name (path, hard
    link, symbolic link), whatever ``--force`` says.

    Raises
    ------
    InputError
        naming the output and the input.
    """
    path = Path(path)
    for given in inputs:
        if given is not None and _same_file(path, Path(given)):
            raise InputError(path, f"is the input {given} itself; write to another file")


def _same_file(a: Path, b: Path) -> bool:
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
        return a.resolve() == b.resolve()
    except OSError:
        return False


def _lock_path(path: Path) -> Path:
    return path.with_name(f".{path.name}.lock")


def _refuse_if_locked(path: Path) -> None:
    import fcntl

    try:
        fd = os.open(_lock_path(path), os.O_RDWR)
    except OSError:
        return  # no lock file: nobody writes it in place
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        fcntl.flock(fd, fcntl.LOCK_UN)
    except BlockingIOError:
        raise InputError(
            path, "is being written by another wiggle process (--force does not stop it)"
        ) from None
    finally:
        os.close(fd)


@contextlib.contextmanager
def output_lock(path: Path) -> Iterator[None]:
    """Hold an advisory lock on an output written in place (a recording): ``.NAME.lock``
    beside it, ``flock``. While it is held, :func:`check_output` refuses ``path`` to every
    other wiggle process, ``--force`` or not. Outputs written under a temporary name need
    none: two of them end as whole files, the last rename wins.

    The lock goes with the process (a crash releases it); the lock file is removed at the end.

    Raises
    ------
    InputError
        when another process holds the lock.
    """
    import fcntl

    lock = _lock_path(path)
    try:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
    except OSError:
        yield  # a folder we cannot write the lock in: we cannot write the output either
        return
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise InputError(
                path, "is being written by another wiggle process (--force does not stop it)"
            ) from None
        try:
            yield
        finally:
            lock.unlink(missing_ok=True)
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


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
