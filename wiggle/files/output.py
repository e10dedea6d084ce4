"""The one way every command writes a file: never over an existing file without ``force``,
never a half-written file under the final name.

Output is written to a temporary file beside the target (same directory, so the final
``os.replace`` is atomic on POSIX) and renamed only when writing succeeded.
"""

from __future__ import annotations

import contextlib
import os
import re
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
    if path.is_symlink() and not path.exists():
        # A dangling link is a name that exists: it is replaced (by a file, not written
        # through) only with --force, like any existing output.
        target = os.readlink(path)
        if not force:
            raise InputError(
                path,
                f"is a symbolic link to {target}, which does not exist; it is replaced by the "
                "output only with --force",
            )
    elif path.exists() and not force:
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


def temporary_beside(path: Path, created: list[Path] | None = None) -> Path:
    """A new empty file ``.NAME.XXXX.part`` beside ``path``, with the mode an output gets.

    The caller renames it to ``path`` when complete (``os.replace``) or removes it. With
    ``created``, the path is appended to it before any signal can interrupt (SIGINT and
    SIGTERM are held meanwhile), so a cleanup that walks the list never misses the file.
    """
    with held_signals():
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
        os.close(fd)
        # mkstemp makes the file private (0600); an output should get the usual mode (umask).
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        if created is not None:
            created.append(Path(tmp))
        _LIVE_TEMPORARIES.add(Path(tmp))
    return Path(tmp)


#: ``.NAME.XXXXXXXX.part``: a temporary :func:`temporary_beside` made for NAME.
_TEMPORARY_NAME = re.compile(r"^\.(?P<name>.+)\.[A-Za-z0-9_]{8}\.part$")
#: An HDF5 error's own words for the file and the system's message (h5py raises OSError
#: with HDF5's whole line: "Unable to synchronously create file (unable to open file:
#: name = 'x.h5', errno = 13, error message = 'Permission denied', ...)").
_HDF5_NAME = re.compile(r"name = '(?P<name>.*?)', ")
_HDF5_MESSAGE = re.compile(r"error message = '(?P<message>[^']*)'")


def output_name(path: str | Path) -> Path:
    """The output a temporary stands for (``.x.h5.ab12cd34.part`` -> ``x.h5`` in the same
    directory); any other path as it is. Errors name what the user gave, never a temporary."""
    path = Path(path)
    match = _TEMPORARY_NAME.match(path.name)
    return path.with_name(match.group("name")) if match else path


def error_reason(exc: BaseException) -> str:
    """What went wrong, in one line without the file's name: the system's message, HDF5's
    long wording reduced to its action and that message ("cannot create file: Permission
    denied"; the time, descriptor and buffer address it adds are left out)."""
    text = " ".join(str(getattr(exc, "strerror", None) or exc).split())
    message = _HDF5_MESSAGE.search(text)
    if message is None:
        return text
    action = text.split(" (", 1)[0].replace("Unable to synchronously ", "cannot ")
    return f"{action.replace('Unable to ', 'cannot ')}: {message.group('message')}"


def os_error_line(exc: OSError) -> str:
    """One line for an OSError: ``FILE: what`` (:func:`error_reason`), FILE the output's
    name, not its temporary."""
    filename = exc.filename
    if filename is None:
        hdf5_name = _HDF5_NAME.search(str(exc))
        filename = hdf5_name.group("name") if hdf5_name is not None else None
    reason = error_reason(exc)
    if filename is None:
        return reason
    return f"{output_name(os.fsdecode(filename))}: {reason}"


#: Temporaries this process made and has not renamed or removed yet.
_LIVE_TEMPORARIES: set[Path] = set()


def is_reserved_temporary(path: Path) -> bool:
    """Whether ``path`` is a temporary :func:`temporary_beside` made in this process and
    still the empty regular file it made (no link to it, nothing written yet)."""
    import stat

    if Path(path) not in _LIVE_TEMPORARIES:
        return False
    try:
        st = os.lstat(path)
    except OSError:
        return False
    return stat.S_ISREG(st.st_mode) and st.st_nlink == 1 and st.st_size == 0


def remove_temporaries() -> None:
    """Remove every temporary output this process left (the last line of defence when an
    interrupt cut a clean-up short); renamed ones are gone from the list already."""
    with held_signals():
        for tmp in list(_LIVE_TEMPORARIES):
            tmp.unlink(missing_ok=True)
            _LIVE_TEMPORARIES.discard(tmp)


_hold = 0
_pending: list[int] = []


@contextlib.contextmanager
def held_signals() -> Iterator[None]:
    """SIGINT, SIGTERM and SIGALRM wait while the block runs and are delivered after it:
    for clean-ups that must not be cut short, and short writes a handler must not interrupt.

    Two layers: the signals are blocked for this thread, and a handler that asks
    :func:`defer_signal` is told to wait — a signal the kernel hands to another thread
    still runs its Python handler in the main thread, blocked or not.
    """
    import signal

    global _hold
    held = {signal.SIGINT, signal.SIGTERM, signal.SIGALRM}
    old = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    _hold += 1
    try:
        yield
    finally:
        _hold -= 1
        signal.pthread_sigmask(signal.SIG_SETMASK, old)
        if _hold == 0 and _pending:
            signum = _pending[-1]
            _pending.clear()
            signal.raise_signal(signum)  # its handler runs now, after the block


def defer_signal(signum: int) -> bool:
    """For a signal handler: True (and the signal is kept for later) inside
    :func:`held_signals`; False when the handler should act now."""
    if _hold:
        _pending.append(signum)
        return True
    return False


@contextlib.contextmanager
def atomic_output(path: str | Path, force: bool = False) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it to ``path``.

    On any exception the temporary file is removed and ``path`` is left as it was.
    """
    path = check_output(path, force)
    created: list[Path] = []
    try:
        tmp_path = temporary_beside(path, created)
        yield tmp_path
        if path.exists() and not force:  # appeared while we worked
            raise OutputExistsError(path)
        with held_signals():
            os.replace(tmp_path, path)
            _LIVE_TEMPORARIES.discard(tmp_path)
    except BaseException as exc:
        if isinstance(exc, OSError) and exc.filename is None:
            exc.filename = str(path)  # a failed write names the output, not nothing
        with held_signals():  # a second interrupt must not leave the temporary behind
            for tmp in created:
                tmp.unlink(missing_ok=True)
                _LIVE_TEMPORARIES.discard(tmp)
        raise
