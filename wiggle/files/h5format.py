"""Conventions shared by the HDF5 files: root attributes, format checks, dataset reading.

Every file carries the root attributes ``format``, ``format_version`` (int),
``software_version``, ``created`` (ISO 8601), ``params`` (JSON of the resolved parameters)
and ``conventions``; every dataset a ``units`` attribute. Readers refuse files of another
format or of a newer version, and open sessions left incomplete by a crash (those need
``libver="latest", swmr=True``).
"""

from __future__ import annotations

import datetime as _dt
import functools
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import h5py
import numpy as np

from wiggle import __version__
from wiggle.errors import InputError
from wiggle.files.output import is_reserved_temporary
from wiggle.files.rawlog import is_raw_log, raw_log_path

T = TypeVar("T")

CONVENTIONS = (
    "SI units (m, s, N, N/m); base frame ROS REP-103 (x forward, y left, z up); "
    "quaternions (x, y, z, w); matrices row-major"
)


def signals_held(fn: Callable[..., T]) -> Callable[..., T]:
    """Run ``fn`` with SIGINT and SIGTERM held, delivered when it returns.

    h5py converts string attributes in callbacks that HDF5 calls; an exception raised there
    by a signal handler cannot leave them (h5py prints it and goes on), so an interrupt
    would be lost. The writers' set-up and close (where the attributes are written) take
    milliseconds; a signal waits for them.
    """

    @functools.wraps(fn)
    def held(*args: Any, **kwargs: Any) -> T:
        from wiggle.files.output import held_signals

        with held_signals():
            return fn(*args, **kwargs)

    return held


@signals_held
def write_root_attrs(f: h5py.File, fmt: str, version: int, params: dict[str, Any]) -> None:
    """Write the root attributes every wiggle file carries."""
    f.attrs["format"] = fmt
    f.attrs["format_version"] = np.int64(version)
    f.attrs["software_version"] = __version__
    f.attrs["created"] = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    f.attrs["params"] = json.dumps(params)
    f.attrs["conventions"] = CONVENTIONS


def open_wiggle_file(path: str | Path, fmt: str, max_version: int) -> h5py.File:
    """Open ``path`` read-only and check it is a ``fmt`` file of version <= ``max_version``.

    Raises
    ------
    InputError
        for a missing file, a directory, a non-HDF5 or truncated file, another format or a
        newer version.
    """
    path = Path(path)
    if path.is_dir():
        raise InputError(path, "is a directory, not a file")
    if not path.exists():
        raise InputError(path, "no such file")
    if path.stat().st_size == 0:
        raise InputError(path, "empty file")
    f = open_hdf5(path)
    try:
        found = attr_str(f, "format")
        if found != fmt:
            hint = WAY_FROM.get((found, fmt), "")
            raise InputError(
                path,
                f"is a {found or 'non-wiggle'} file, expected {fmt}"
                + (f": {hint}" if hint else ""),
                "attribute format",
            )
        version = attr_int(f, "format_version", path)
        if version is None or version > max_version:
            raise InputError(
                path,
                f"format version {version} is newer than this software reads ({max_version}); upgrade wiggle",
                "attribute format_version",
            )
    except BaseException:
        f.close()
        raise
    return f


def _reason(exc: Exception) -> str:
    """The innermost parenthesised part of an h5py error: HDF5's own words."""
    text = str(exc)
    if "(" in text:
        text = text[text.index("(") + 1 :].rstrip(")")
    return text.strip()


#: What turns one wiggle file into the kind a command expected: (found, expected) -> hint.
WAY_FROM = {
    ("wiggle-session", "wiggle-profile"): "run `wiggle compute SESSION -o PROFILE.h5` first",
    ("wiggle-profile", "wiggle-session"): "a profile is computed from a session; give the "
    "session it names (`wiggle inspect PROFILE`)",
}


def input_file(path: str | Path, expected: str) -> Path:
    """``path`` as a Path, or the one-line error for a directory or a missing file
    (``expected``: what should be there, e.g. ``"a session file"``)."""
    path = Path(path)
    if path.is_dir():
        raise InputError(path, f"is a directory, not {expected}")
    if not path.exists():
        raise InputError(path, "no such file")
    return path


def sniff_format(path: str | Path) -> str | None:
    """The ``format`` attribute of an HDF5 file, ``""`` for HDF5 without one, None if not HDF5.

    A session in its raw-log form (:mod:`wiggle.files.rawlog`, left by a write that failed) is
    a ``"wiggle-session"`` too: the session reader reads both.

    Raises
    ------
    InputError
        for a file with an HDF5 signature that cannot be opened (truncated, corrupt).
    """
    path = Path(path)
    if is_raw_log(path):
        return "wiggle-session"
    # A recording whose HDF5 a crash left unreadable: the raw log beside it has its rows.
    rescued = "wiggle-session" if is_raw_log(raw_log_path(path)) else None
    try:
        if not h5py.is_hdf5(path):
            return rescued
    except (OSError, RuntimeError):
        return rescued
    try:
        with open_hdf5(path) as f:
            try:
                return attr_str(f, "format")
            except (OSError, KeyError, RuntimeError) as exc:
                # h5py's words for a damaged structure (a bad object header, a checksum)
                reason = " ".join(str(exc).strip("'\"").split())
                raise InputError(path, f"damaged HDF5 file ({reason})") from None
    except InputError:
        if rescued:
            return rescued
        raise


def create_hdf5(path: Path, **kwargs: Any) -> h5py.File:
    """Create the HDF5 file ``path`` for writing, as h5py's mode ``"w"`` does.

    A temporary this process reserved for an output (:func:`wiggle.files.output.temporary_beside`,
    still empty) is removed and created afresh, exclusively, rather than truncated: ext4
    flushes a file that was truncated to zero and rewritten when it is closed (its
    ``auto_da_alloc`` safeguard for programs that rewrite files in place), and that close
    then waits for the block allocation of everything written, about 0.1 s for the 300 MB
    profile of 1e6 samples (``benchmarks/compute.py``). An output made under a temporary
    name and renamed has no need of that safeguard. Any other path (a user's file, a link)
    is opened with ``"w"``, as before.
    """
    if is_reserved_temporary(path):
        try:
            path.unlink()
        except OSError:
            return h5py.File(path, "w", **kwargs)
        # "x" (O_EXCL): if another process took the name meanwhile, its file is not touched.
        return h5py.File(path, "x", **kwargs)
    return h5py.File(path, "w", **kwargs)


def open_hdf5(path: Path) -> h5py.File:
    """Open an HDF5 file read-only, one-line errors; never waits on a damaged file.

    A session left open by a crash is marked "open for write" and readable only in SWMR
    mode, so that case (and only that case) falls back to it. SWMR skips HDF5's truncation
    check and then retries failed reads for minutes, so the file's size is first checked
    against the end-of-file address its superblock records.

    Raises
    ------
    InputError
        for a truncated, corrupt or otherwise unreadable file.
    """
    _check_global_heaps(path)
    try:
        return h5py.File(path, "r")
    except (OSError, RuntimeError) as exc:  # h5py raises RuntimeError for some corrupt headers
        if "already open for write" not in str(exc):
            raise InputError(path, f"not a readable HDF5 file ({_reason(exc)})") from None
    stored_eof = _superblock_eof(path)
    size = path.stat().st_size
    if stored_eof is not None and stored_eof > size:
        raise InputError(
            path,
            f"truncated: {size} bytes, its HDF5 header says {stored_eof} (a partial copy?)",
        )
    try:
        return h5py.File(path, "r", libver="latest", swmr=True)
    except (OSError, RuntimeError) as exc:
        raise InputError(path, f"not a readable HDF5 file ({_reason(exc)})") from None


#: Bytes at each end of a file searched for global heap collections (see below).
_HEAP_SCAN_BYTES = 4 << 20


def _check_global_heaps(path: Path) -> None:
    """Refuse a file whose global heap collections are inconsistent, before HDF5 reads them.

    Variable-length strings (every text attribute h5py writes) live in global heap
    collections. HDF5 2.0 loops for ever, holding the GIL, on a collection whose free-space
    object's size is damaged, so neither a timeout nor a signal would end the command.
    Each collection (HDF5 file format specification III.E): "GCOL", version (1), reserved
    (3), collection size (8); then objects: index (2), reference count (2), reserved (4),
    size (8), data padded to 8 bytes; index 0 is the free space, the last object. The walk
    through the objects must end exactly at the collection's end.

    wiggle's writers put their attributes at the start of a file (created first) and at its
    end (written at close), so the first and last ``_HEAP_SCAN_BYTES`` are searched: a
    bounded cost whatever the file's size.
    """
    st = path.stat()
    size = st.st_size
    # A file checked is not checked again by the open that follows (compute opens its
    # input to sniff the format, then to read it) if it is unchanged: its identity and
    # change times.
    identity = (st.st_dev, st.st_ino, size, st.st_mtime_ns, st.st_ctime_ns)
    if identity in _HEAPS_CHECKED:
        _HEAPS_CHECKED.discard(identity)  # good for the next open only
        return
    with path.open("rb") as fh:
        head = fh.read(_HEAP_SCAN_BYTES)
        if size > 2 * _HEAP_SCAN_BYTES:
            fh.seek(size - _HEAP_SCAN_BYTES)
            tail_at = size - _HEAP_SCAN_BYTES
            tail = fh.read(_HEAP_SCAN_BYTES)
        else:
            tail_at, tail = 0, b""
    for base, data in ((0, head), (tail_at, tail)):
        start = data.find(b"GCOL")
        while start >= 0:
            problem = _heap_problem(data, start)
            if problem:
                raise InputError(
                    path, f"damaged HDF5 file (global heap at byte {base + start}: {problem})"
                )
            start = data.find(b"GCOL", start + 4)
    if len(_HEAPS_CHECKED) >= 64:
        _HEAPS_CHECKED.clear()
    _HEAPS_CHECKED.add(identity)


#: Files whose global heaps passed :func:`_check_global_heaps` (see there).
_HEAPS_CHECKED: set[tuple[int, ...]] = set()


def _heap_problem(data: bytes, start: int) -> str:
    """What is wrong with the global heap collection at ``start`` ("" if nothing, or if
    it is not a collection's header after all, or runs past the bytes read)."""
    if len(data) < start + 16 or data[start + 4] != 1:
        return ""  # not a version-1 collection: a chance "GCOL" in other bytes
    total = int.from_bytes(data[start + 8 : start + 16], "little")
    end = start + total
    if total < 16 + 16 or end > len(data):
        return "" if end > len(data) else f"collection size {total}"
    p = start + 16
    while p + 16 <= end:
        index = int.from_bytes(data[p : p + 2], "little")
        length = int.from_bytes(data[p + 8 : p + 16], "little")
        if index == 0:  # the free space: exactly what is left of the collection
            return "" if length == end - p else f"free space of {length} bytes in {end - p}"
        step = 16 + (length + 7) // 8 * 8
        if step > end - p:
            return f"object {index} of {length} bytes past the collection's end"
        p += step
    return ""


def _superblock_eof(path: Path) -> int | None:
    """The end-of-file address of a version 2 or 3 superblock (the SWMR formats), or None.

    Layout (HDF5 file format specification, superblock version 2/3): signature (8 bytes),
    version (1), size of offsets (1), size of lengths (1), consistency flags (1), base
    address, superblock extension address, end-of-file address (each "size of offsets").
    """
    with path.open("rb") as fh:
        head = fh.read(64)
    if len(head) < 12 or head[:8] != b"\x89HDF\r\n\x1a\n" or head[8] not in (2, 3):
        return None
    width = head[9]
    start = 12 + 2 * width
    if width not in (4, 8) or len(head) < start + width:
        return None
    return int.from_bytes(head[start : start + width], "little")


def attr_str(obj: h5py.HLObject, name: str, default: str = "", path: Path | None = None) -> str:
    """A string attribute, decoded (UTF-8).

    Raises
    ------
    InputError
        for bytes that are not UTF-8, or an attribute h5py cannot read.
    """
    try:
        value = obj.attrs.get(name, default)
    except (OSError, TypeError, ValueError, UnicodeDecodeError) as exc:
        raise InputError(
            path or obj.file.filename, f"unreadable ({exc})", f"attribute {name}"
        ) from None
    if isinstance(value, bytes):
        try:
            return value.decode()
        except UnicodeDecodeError:
            raise InputError(
                path or obj.file.filename, "is not UTF-8 text", f"attribute {name}"
            ) from None
    text = str(value)
    try:
        # h5py passes bad UTF-8 of a variable-length string through as lone surrogates
        text.encode("utf-8")
    except UnicodeEncodeError:
        raise InputError(
            path or obj.file.filename, "is not UTF-8 text", f"attribute {name}"
        ) from None
    return text


def attr_bool(obj: h5py.HLObject, name: str, path: Path, default: bool = False) -> bool:
    """A true/false attribute (``default`` when absent): a boolean, or the integer 0 or 1.

    Raises
    ------
    InputError
        for anything else (a string, an array, another number).
    """
    if name not in obj.attrs:
        return default
    value = obj.attrs[name]
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer) and int(value) in (0, 1):
        return bool(value)
    raise InputError(path, f"must be true or false, got {value!r:.40}", f"attribute {name}")


def attr_int(obj: h5py.HLObject, name: str, path: Path) -> int | None:
    """An integer attribute (None when absent); integers exactly, whole floats accepted.

    Raises
    ------
    InputError
        for a value that is not a whole number.
    """
    if name not in obj.attrs:
        return None
    value = obj.attrs[name]
    if isinstance(value, int | np.integer) and not isinstance(value, bool | np.bool_):
        return int(value)  # exact, whatever its size (a float would round a 64-bit seed)
    number = attr_float(obj, name, path)
    if number != int(number):
        raise InputError(path, f"must be a whole number, got {value!r}", f"attribute {name}")
    return int(number)


def attr_float(obj: h5py.HLObject, name: str, path: Path, default: float = 0.0) -> float:
    """A finite number attribute (``default`` when absent).

    Raises
    ------
    InputError
        for a value that is not a finite number.
    """
    value = obj.attrs.get(name)
    if value is None:
        return default
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = math.nan
    if not math.isfinite(number):
        raise InputError(path, f"must be a finite number, got {value!r}", f"attribute {name}")
    return number


def attr_json(obj: h5py.HLObject, name: str, path: Path, kind: type = dict) -> Any:
    """A JSON attribute, parsed; a JSON object (or ``kind``: list) where one is expected
    (the default: empty).

    Raises
    ------
    InputError
        for text that is not JSON, or JSON that is not of ``kind``.
    """
    try:
        data = json.loads(attr_str(obj, name, json.dumps(kind()), path))
    except (json.JSONDecodeError, RecursionError):
        raise InputError(path, "is not valid JSON", f"attribute {name}") from None
    if not isinstance(data, kind):
        expected = "a JSON object" if kind is dict else f"a JSON {kind.__name__}"
        raise InputError(
            path, f"must be {expected}, got {type(data).__name__}", f"attribute {name}"
        )
    return data


def dataset(
    f: h5py.File,
    name: str,
    path: Path,
    tail: tuple[int, ...] = (),
    required: bool = True,
    kinds: str = "fiu",
) -> h5py.Dataset | None:
    """The dataset ``name`` with trailing shape ``tail`` and a dtype of one of ``kinds``
    (numpy kind letters: ``f`` float, ``i``/``u`` integer, ``b`` bool), or an InputError
    naming it."""
    where = f"dataset /{name.lstrip('/')}"
    obj = f.get(name)
    if obj is None:
        if required:
            raise InputError(path, "missing", where)
        return None
    if not isinstance(obj, h5py.Dataset):
        raise InputError(path, f"is a {type(obj).__name__.lower()}, expected a dataset", where)
    if obj.shape[1:] != tail or len(obj.shape) != 1 + len(tail):
        expected = ", ".join(["N", *map(str, tail)])
        raise InputError(path, f"has shape {obj.shape}, expected ({expected})", where)
    if obj.dtype.kind not in kinds:
        raise InputError(path, f"has dtype {obj.dtype}, expected numbers", where)
    return obj


def check_unit_quaternions(
    values: np.ndarray, path: Path, name: str, offset: int = 0, tol: float = 1e-6
) -> None:
    """Refuse (N, 4) quaternions whose norm is not 1 within ``tol``, naming the first bad row."""
    norm = np.linalg.norm(values, axis=-1)
    bad = np.abs(norm - 1.0) > tol
    if bad.any():
        r = int(np.argmax(bad))
        raise InputError(
            path,
            f"quaternion of norm {norm[r]:.6g}, expected 1",
            f"dataset {name}, row {offset + r}",
        )


def check_finite(
    values: np.ndarray, path: Path, name: str, offset: int = 0, limit: float | None = None
) -> None:
    """InputError naming the first row with a NaN or Inf; if there is none, the first row
    with a magnitude above ``limit``."""
    if values.size == 0:
        return
    # Fast path, no temporary, rows located only on failure. With a limit, the extremes
    # (NaN propagates through them and fails the comparisons; an Inf exceeds any limit);
    # without one, a sum, which is NaN or Inf if any value is (or if finite values
    # overflow it, which the exact check below then clears).
    if limit is not None:
        if -float(values.min()) <= limit and float(values.max()) <= limit:
            return
    else:
        with np.errstate(over="ignore"):  # an overflow is cleared below
            if math.isfinite(float(values.sum())):
                return
    flat = values.reshape(len(values), -1)
    bad = ~np.isfinite(flat).all(axis=1)
    if bad.any():
        row = offset + int(np.argmax(bad))
        raise InputError(path, "NaN or Inf value", f"dataset {name}, row {row}")
    if limit is not None and len(flat):
        big = (np.abs(flat) > limit).any(axis=1)
        if big.any():
            row = offset + int(np.argmax(big))
            raise InputError(
                path,
                f"value {np.abs(flat[row - offset]).max():.3g} beyond the physical limit {limit:g}",
                f"dataset {name}, row {row}",
            )


def check_increasing(
    t: np.ndarray, path: Path, name: str, offset: int = 0, previous: float | None = None
) -> None:
    """InputError naming the first row where time does not strictly increase."""
    if previous is not None and len(t) and not t[0] > previous:  # NaN fails too
        raise InputError(path, "time not strictly increasing", f"dataset {name}, row {offset}")
    # Compared, not subtracted: differences of unsigned integers wrap round to large
    # positive steps. A NaN fails the comparison.
    later = t[1:] > t[:-1]
    if later.all():
        return
    row = offset + int(np.argmin(later)) + 1
    raise InputError(path, "time not strictly increasing", f"dataset {name}, row {row}")
