"""Profile files (``format = "wiggle-profile"``): a stiffness profile along a trajectory.

Layout (HDF5; SI units, base frame REP-103, quaternions (x, y, z, w), matrices row-major)::

    /                  attrs: format, format_version, software_version, created, params (JSON),
                              conventions, source_file, source_sha256, rate_hz, window_samples
    /t                 (N,)       s     sample time
    /position          (N, 3)     m     trajectory (equilibrium) point
    /stiffness         (N, 3, 3)  N/m   commanded K
    /axes              (N, 3)     m     compliance semi-axes, descending
    /rotation          (N, 4)     -     principal frame (columns in the order of axes, det +1)
    /valid             (N,)       bool  false during warm-up
    /haptic_stiffness  (N, 3, 3)  N/m   K_s felt on the device, base frame
    /orientation       (N, 4)     -     equilibrium (end-effector) orientation, quaternion
                                        (x, y, z, w), base frame, sign-continuous; only
                                        when known (format version 2): absent = unknown
    /covariance        (N, 3, 3)  m^2   window covariance Sigma (eq. 2) that K comes from
                                        (format version 3; zeros where not valid); what
                                        ``wiggle compose`` adds
    /trials/           trial, t_start, t_end, reference   (from the session's events)
    /references/       carried over from the session

The root attribute ``history`` (JSON list, oldest first; format version 3) records how the
profile was made: one entry per operation (``compute``, ``compose``, ``edit``), each with
its arguments and its sources (path, SHA-256, and a source profile's own history).
"""

from __future__ import annotations

import json
import math
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from wiggle.errors import InputError, WiggleError
from wiggle.files.h5format import (
    attr_float,
    attr_int,
    attr_json,
    attr_str,
    check_finite,
    check_unit_quaternions,
    create_hdf5,
    dataset,
    open_wiggle_file,
    signals_held,
    write_root_attrs,
)
from wiggle.files.output import atomic_output, check_output
from wiggle.files.session import Trial, write_references
from wiggle.limits import MAX_POSITION_M, MAX_RATE_HZ, MAX_STIFFNESS_N_PER_M, MAX_TIME_S

FORMAT = "wiggle-profile"
#: Version 2 added ``/orientation``, version 3 ``/covariance`` and ``history``; older files
#: read as profiles without them.
FORMAT_VERSION = 3

# name, trailing shape, dtype, units
PROFILE_FIELDS: tuple[tuple[str, tuple[int, ...], str, str], ...] = (
    ("t", (), "f8", "s"),
    ("position", (3,), "f8", "m"),
    ("stiffness", (3, 3), "f8", "N/m"),
    ("axes", (3,), "f8", "m"),
    ("rotation", (4,), "f8", "quaternion (x, y, z, w)"),
    ("valid", (), "bool", "1"),
    ("haptic_stiffness", (3, 3), "f8", "N/m"),
)
#: The optional field: written only when known, never as identity.
ORIENTATION_FIELD = ("orientation", (4,), "f8", "quaternion (x, y, z, w)")
#: Written by this version always; absent from profiles of format versions 1 and 2.
COVARIANCE_FIELD = ("covariance", (3, 3), "f8", "m^2")


@dataclass(frozen=True)
class ProfileInfo:
    """A profile's root attributes."""

    source_file: str = ""
    source_sha256: str = ""
    rate_hz: float = 0.0
    window_samples: int = 0
    params: dict[str, Any] = field(default_factory=dict)
    format_version: int = FORMAT_VERSION
    created: str = ""
    software_version: str = ""
    #: How the profile was made, oldest first (see the module docstring); JSON-able.
    history: tuple[dict[str, Any], ...] = ()


@dataclass(frozen=True)
class Profile:
    """A whole profile in memory. Arrays as in the module docstring."""

    t: np.ndarray
    position: np.ndarray
    stiffness: np.ndarray
    axes: np.ndarray
    rotation: np.ndarray
    valid: np.ndarray
    haptic_stiffness: np.ndarray
    info: ProfileInfo
    trials: tuple[Trial, ...] = ()
    references: dict[str, Any] | None = None
    path: Path | None = None
    #: (N, 4) equilibrium orientation (x, y, z, w), base frame; None when unknown.
    orientation: np.ndarray | None = None
    #: (N, 3, 3) window covariance in m^2; None in profiles older than format version 3.
    covariance: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.t)


#: HDF5 chunk of the profile's datasets, rows (see ProfileWriter).
DEFAULT_CHUNK_ROWS = 4096


class ProfileWriter:
    """Write a profile chunk by chunk into ``path`` (the caller provides a temporary path).

    Parameters
    ----------
    path : file to create.
    info : root attributes.
    chunk_rows : HDF5 chunk size in rows.
    orientation : whether the rows carry ``orientation`` (every ``append`` then must).
    covariance : whether the rows carry ``covariance`` (every ``append`` then must); None:
        as the first ``append`` does. Profiles without it cannot be composed.
    rows : the number of rows the profile will have, when known (``compute`` and
        :func:`write_profile` know it): the datasets are then contiguous, allocated when
        they are made, and the appends must fill them exactly. None: chunked datasets of
        ``chunk_rows`` rows, extended by each append.

    Notes
    -----
    With ``rows``, an append writes its rows' bytes straight to their place in the file
    (``os.pwrite`` at the dataset's address; the file's types are the arrays' own,
    little-endian, row-major). h5py holds the GIL through HDF5's writes, so a thread
    computing beside them (``compute``'s kernel) waited for them between its numpy calls:
    0.09 s of 0.45 s on 1e6 samples. ``pwrite`` releases the GIL. HDF5 never reads or
    writes these bytes itself (no fill value is written, nothing is cached), and it
    writes the datasets' headers when the file is closed, as for any dataset.
    """

    @signals_held
    def __init__(
        self,
        path: str | Path,
        info: ProfileInfo,
        chunk_rows: int = DEFAULT_CHUNK_ROWS,
        orientation: bool = False,
        covariance: bool | None = None,
        rows: int | None = None,
    ) -> None:
        self.path = Path(path)
        self._rows = rows
        self._closed = False
        # No chunk cache (for the chunked layout): rows come in large appends and are never
        # read back, and without it HDF5 writes whole chunks straight from the arrays
        # instead of copying them through the cache (a fifth less CPU for the writes).
        self._f = create_hdf5(self.path, rdcc_nbytes=0)
        f = self._f
        write_root_attrs(f, FORMAT, FORMAT_VERSION, info.params)
        f.attrs["source_file"] = info.source_file
        f.attrs["source_sha256"] = info.source_sha256
        f.attrs["rate_hz"] = float(info.rate_hz)
        f.attrs["window_samples"] = np.int64(info.window_samples)
        f.attrs["history"] = json.dumps(list(info.history))
        self._ds: dict[str, h5py.Dataset] = {}
        self._chunk_rows = chunk_rows
        # The file's own descriptor, for the bytes of contiguous datasets (see Notes).
        self._fd: int | None = None
        if rows is not None and _RAW_WRITES and f.driver == "sec2":
            self._fd = f.id.get_vfd_handle()
        self._offsets: dict[str, tuple[int, np.dtype, tuple[int, ...]]] = {}
        self._covariance = covariance
        fields = (*PROFILE_FIELDS, *((ORIENTATION_FIELD,) if orientation else ()))
        for field_ in fields:
            self._create(field_)
        if covariance:
            self._create(COVARIANCE_FIELD)
        self._ds["rotation"].attrs["convention"] = (
            "quaternion (x, y, z, w), frame columns ordered as axes, det +1"
        )
        self._ds["stiffness"].attrs["frame"] = "base"
        if orientation:
            self._ds["orientation"].attrs["frame"] = "base"
        self.n = 0

    def _create(self, spec: tuple[str, tuple[int, ...], str, str]) -> None:
        name, tail, dtype, units = spec
        if self._rows is None:
            ds = self._f.create_dataset(
                name,
                (0, *tail),
                dtype=dtype,
                maxshape=(None, *tail),
                chunks=(self._chunk_rows, *tail),
            )
        else:
            dcpl = h5py.h5p.create(h5py.h5p.DATASET_CREATE)
            dcpl.set_alloc_time(h5py.h5d.ALLOC_TIME_EARLY)
            dcpl.set_fill_time(h5py.h5d.FILL_TIME_NEVER)  # every row is written by append
            ds = self._f.create_dataset(name, (self._rows, *tail), dtype=dtype, dcpl=dcpl)
            offset = ds.id.get_offset()  # None for a dataset of no bytes
            if offset is not None:
                # Kept here: each h5py property read takes the GIL, append after append.
                self._offsets[name] = (offset, np.dtype(dtype), tail)
        ds.attrs["units"] = units
        self._ds[name] = ds

    def append(self, **columns: np.ndarray) -> None:
        """Append rows: one keyword per field of :data:`PROFILE_FIELDS` (and ``orientation``
        when the writer has it), equal lengths."""
        if self._closed:
            # A closed file's descriptor number may be another file's by now.
            raise ValueError(f"{self.path}: append after the profile was closed")
        m = len(columns["t"])
        if self._rows is not None and self.n + m > self._rows:
            raise ValueError(f"{self.n + m} rows appended to a profile made for {self._rows}")
        far = np.abs(columns["t"]) > MAX_TIME_S
        if far.any():
            row = int(np.argmax(far))
            raise WiggleError(
                f"time t = {columns['t'][row]:.6g} s at profile row {self.n + row} is beyond "
                f"the limit {MAX_TIME_S:g} s; nothing was written"
            )
        for name, values in columns.items():
            # The last gate before the file: nothing non-finite is ever written (bounded
            # inputs should make it impossible; if not, this says where, not the file).
            # One pass without a temporary: a sum is NaN or Inf if any value is (or if
            # finite values overflow it: the exact check then clears them); rows on failure.
            if values.dtype.kind != "f" or not values.size or math.isfinite(values.sum()):
                continue
            bad = ~np.isfinite(values.reshape(m, -1)).all(axis=1)
            if bad.any():
                row = int(np.argmax(bad))
                raise WiggleError(
                    f"computed a NaN or Inf {name} at profile row {self.n + row} "
                    f"(t = {columns['t'][row]:.6g} s); nothing was written"
                )
        if self._covariance is None:
            self._covariance = "covariance" in columns
            if self._covariance:
                self._create(COVARIANCE_FIELD)
        for name, ds in self._ds.items():
            if self._rows is None:
                ds.resize(self.n + m, axis=0)
                ds[self.n :] = columns[name]
            elif self._fd is None:
                ds[self.n : self.n + m] = columns[name]
            elif name in self._offsets:  # (a dataset of no bytes has no address)
                self._write_rows(name, columns[name], m)
        self.n += m

    def _write_rows(self, name: str, values: np.ndarray, m: int) -> None:
        """Rows ``n .. n + m`` of contiguous dataset ``name``: their bytes, by pwrite."""
        offset, dtype, tail = self._offsets[name]
        rows = np.ascontiguousarray(values, dtype=dtype)
        if rows.shape != (m, *tail):
            raise ValueError(f"{name}: rows of shape {rows.shape}, expected {(m, *tail)}")
        if not rows.nbytes:
            return
        data = memoryview(rows).cast("B")
        at = offset + self.n * (rows.nbytes // m)
        while data:  # a regular file may take fewer bytes than asked (a signal, a limit)
            done = os.pwrite(self._fd, data, at)
            data, at = data[done:], at + done

    @signals_held
    def finish(
        self,
        trials: list[Trial] | tuple[Trial, ...],
        references: dict[str, Any] | None,
        info: ProfileInfo | None = None,
    ) -> None:
        """Write trials and references and close the file; with ``info``, its source hash
        and history replace those given at the start (known only at the end: ``compute``
        hashes its input while it computes)."""
        if self._rows is not None and self.n != self._rows:
            raise ValueError(f"{self.n} rows appended to a profile made for {self._rows}")
        if info is not None:
            self._f.attrs["source_sha256"] = info.source_sha256
            self._f.attrs["history"] = json.dumps(list(info.history))
        for tr in trials:
            for label, value in (("starts", tr.t_start), ("ends", tr.t_end)):
                if not (math.isfinite(value) and abs(value) <= MAX_TIME_S):
                    raise WiggleError(
                        f"trial {tr.trial} {label} at t = {value:.6g} s, not a finite time "
                        f"within {MAX_TIME_S:g} s; nothing was written"
                    )
        f = self._f
        g = f.create_group("trials")
        g.create_dataset("trial", data=np.array([tr.trial for tr in trials], dtype=np.int64))
        g.create_dataset(
            "t_start", data=np.array([tr.t_start for tr in trials], dtype=np.float64)
        ).attrs["units"] = "s"
        g.create_dataset(
            "t_end", data=np.array([tr.t_end for tr in trials], dtype=np.float64)
        ).attrs["units"] = "s"
        g.create_dataset(
            "reference", data=np.array([tr.reference.encode() for tr in trials], dtype="S64")
        )
        if references is not None:
            write_references(f, references)
        # Closed from here on, even if the close fails (its descriptor is then gone too).
        self._closed, self._fd = True, None
        f.close()

    @signals_held
    def abort(self) -> None:
        """Close without finishing (the caller removes the file).

        A failure to close is not raised: the file is discarded, and the error being
        handled is the one to report. (With ``rows``, HDF5 extends the file to its
        allocated size on close, which a file-size limit or a full disk refuses.)
        """
        self._closed, self._fd = True, None
        try:
            self._f.close()
        except (OSError, RuntimeError):
            pass


#: Whether contiguous datasets are written by pwrite: the arrays' bytes are the file's
#: (little-endian) bytes, and the OS has pwrite (not Windows).
_RAW_WRITES = sys.byteorder == "little" and hasattr(os, "pwrite")

#: Physical bounds on the stored values (past them a file is damaged, not a demonstration).
_LIMITS = {
    "t": MAX_TIME_S,
    "position": MAX_POSITION_M,
    "axes": MAX_POSITION_M,
    "stiffness": MAX_STIFFNESS_N_PER_M,
    "haptic_stiffness": MAX_STIFFNESS_N_PER_M,
}


def read_profile(path: str | Path) -> Profile:
    """Read a whole profile file.

    Raises
    ------
    InputError
        for a file that is not a readable profile, naming the dataset at fault.
    """
    path = Path(path)
    try:
        return _read_profile(path)
    except (OSError, KeyError, RuntimeError) as exc:
        # h5py's words for damaged HDF5 structures (a bad checksum, an unreadable chunk)
        reason = " ".join(str(exc).strip("'\"").split())
        raise InputError(path, f"damaged HDF5 file ({reason})") from None


#: K counts as symmetric when ``|K - Kᵀ|`` is at most this share of ``|K|`` (rounding).
SYMMETRY_RTOL = 1e-9
#: Eigenvalues may pass the file's own [K_min, K_max] by this share (rounding).
BOUNDS_RTOL = 1e-6


def check_stiffness(
    stiffness: np.ndarray, params: dict[str, Any] | None, path: Path | None, where: str
) -> None:
    """Every K (N, 3, 3) N/m symmetric, positive definite and within the parameters'
    ``[k_min_n_per_m, k_max_n_per_m]``: the one check of what a profile may hold, made by
    :func:`read_profile` and :func:`write_profile` (an operator would feel any other K).

    Raises
    ------
    InputError
        naming the first row that is not, and what it is.
    """
    k = np.asarray(stiffness, dtype=np.float64)
    if len(k) == 0:
        return
    # On the nine (N,) components, not (N, 3, 3) temporaries: a million rows in ~0.1 s.
    xx, yy, zz = k[:, 0, 0], k[:, 1, 1], k[:, 2, 2]
    xy, yx, xz, zx, yz, zy = k[:, 0, 1], k[:, 1, 0], k[:, 0, 2], k[:, 2, 0], k[:, 1, 2], k[:, 2, 1]
    scale = np.maximum.reduce(
        [np.abs(xx), np.abs(yy), np.abs(zz), np.abs(xy), np.abs(xz), np.abs(yz)]
    )
    asym = np.maximum.reduce([np.abs(xy - yx), np.abs(xz - zx), np.abs(yz - zy)]) / np.maximum(
        scale, 1e-300
    )
    bad = np.flatnonzero(~(asym <= SYMMETRY_RTOL))
    if len(bad):
        raise InputError(
            path,
            f"K is not symmetric (relative asymmetry {asym[bad[0]]:.3g})",
            f"{where}, row {bad[0]}",
        )
    method = params.get("method") if isinstance(params, dict) else None
    method = method if isinstance(method, dict) else {}  # damaged parameters: no bounds
    lo, hi = method.get("k_min_n_per_m"), method.get("k_max_n_per_m")
    bounded = all(isinstance(v, int | float) and not isinstance(v, bool) for v in (lo, hi))
    bounded = bounded and 0 < lo <= hi  # type: ignore[operator]
    # Gershgorin's discs bound every eigenvalue: rows whose discs lie inside the bounds (the
    # warm-up's K_max I, most rows) need no eigenvalues; only the others are decomposed.
    ax, ay, az = np.abs(xy), np.abs(xz), np.abs(yz)
    low = np.minimum.reduce([xx - ax - ay, yy - ax - az, zz - ay - az])
    high = np.maximum.reduce([xx + ax + ay, yy + ax + az, zz + ay + az])
    floor = lo * (1 - BOUNDS_RTOL) if bounded else 0.0  # type: ignore[operator]
    sure = (low > floor) & (low > 0.0)
    if bounded:
        sure &= high <= hi * (1 + BOUNDS_RTOL)  # type: ignore[operator]
    rows = np.flatnonzero(~sure)
    if not len(rows):
        return
    eig = np.linalg.eigvalsh(0.5 * (k[rows] + np.swapaxes(k[rows], 1, 2)))
    bad = np.flatnonzero(~(eig[:, 0] > 0.0))
    if len(bad):
        raise InputError(
            path,
            f"K is not positive definite (smallest eigenvalue {eig[bad[0], 0]:.6g} N/m)",
            f"{where}, row {rows[bad[0]]}",
        )
    if bounded:
        out = np.flatnonzero(
            (eig[:, 0] < lo * (1 - BOUNDS_RTOL)) | (eig[:, -1] > hi * (1 + BOUNDS_RTOL))  # type: ignore[operator]
        )
        if len(out):
            r = out[0]
            raise InputError(
                path,
                f"K has principal stiffnesses {eig[r, 0]:.6g}-{eig[r, -1]:.6g} N/m, outside "
                f"the file's own bounds [{lo:g}, {hi:g}] N/m",
                f"{where}, row {rows[r]}",
            )


def _read_profile(path: Path) -> Profile:
    with open_wiggle_file(path, FORMAT, FORMAT_VERSION) as f:
        data = {}
        n = None
        for name, tail, _dtype, _units in PROFILE_FIELDS:
            values = dataset(f, name, path, tail, kinds="b" if name == "valid" else "fiu")[()]
            if n is None:
                n = len(values)
            elif len(values) != n:
                raise InputError(path, f"has {len(values)} rows, expected {n}", f"dataset /{name}")
            if name != "valid":
                check_finite(values, path, f"/{name}", limit=_LIMITS.get(name))
            if name == "rotation":
                check_unit_quaternions(values, path, "/rotation")
            data[name] = values
        if "covariance" in f:
            values = dataset(f, "covariance", path, (3, 3))[()]
            if len(values) != n:
                raise InputError(
                    path, f"has {len(values)} rows, expected {n}", "dataset /covariance"
                )
            check_finite(values, path, "/covariance", limit=MAX_POSITION_M**2)
            data["covariance"] = values
        if "orientation" in f:
            values = dataset(f, "orientation", path, (4,))[()]
            if len(values) != n:
                raise InputError(
                    path, f"has {len(values)} rows, expected {n}", "dataset /orientation"
                )
            check_finite(values, path, "/orientation")
            check_unit_quaternions(values, path, "/orientation")
            data["orientation"] = values
        info = ProfileInfo(
            source_file=attr_str(f, "source_file"),
            source_sha256=attr_str(f, "source_sha256"),
            rate_hz=attr_float(f, "rate_hz", path),
            window_samples=attr_int(f, "window_samples", path) or 0,
            params=attr_json(f, "params", path),
            format_version=attr_int(f, "format_version", path) or 0,
            created=attr_str(f, "created"),
            software_version=attr_str(f, "software_version"),
            history=_history(f, path),
        )
        trials = _read_trials(f, path) if "trials" in f else ()
        references = attr_json(f["references"], "set", path) if "references" in f else None
    check_stiffness(data["stiffness"], info.params, path, "dataset /stiffness")
    if not 0.0 <= info.rate_hz <= MAX_RATE_HZ:
        raise InputError(
            path,
            f"rate {info.rate_hz:g} Hz is outside [0, {MAX_RATE_HZ:g}] Hz",
            "attribute rate_hz",
        )
    return Profile(**data, info=info, trials=trials, references=references, path=path)


def _read_trials(f: h5py.File, path: Path) -> tuple[Trial, ...]:
    """The trials: four (N,) datasets of equal length, validated (type, shape, encoding,
    finite times within :data:`~wiggle.limits.MAX_TIME_S`)."""
    if not isinstance(f["trials"], h5py.Group):
        raise InputError(path, "is a dataset, expected a group", "group /trials")
    trial = dataset(f, "trials/trial", path, kinds="iu")[()]
    times = {name: dataset(f, f"trials/{name}", path)[()] for name in ("t_start", "t_end")}
    reference = _strings(f, "trials/reference", path)
    lengths = {"trial": len(trial), **{k: len(v) for k, v in times.items()}}
    lengths["reference"] = len(reference)
    if len(set(lengths.values())) > 1:
        raise InputError(path, f"trial datasets of unequal lengths {lengths}", "group /trials")
    for name, values in times.items():
        check_finite(values, path, f"/trials/{name}", limit=MAX_TIME_S)
    return tuple(
        Trial(int(k), float(a), float(b), r)
        for k, a, b, r in zip(trial, times["t_start"], times["t_end"], reference, strict=True)
    )


def _strings(f: h5py.File, name: str, path: Path) -> tuple[str, ...]:
    """An (N,) dataset of strings (fixed-length or variable), decoded as UTF-8."""
    where = f"dataset /{name}"
    obj = f.get(name)
    if obj is None:
        raise InputError(path, "missing", where)
    if not isinstance(obj, h5py.Dataset) or h5py.check_string_dtype(obj.dtype) is None:
        found = obj.dtype if isinstance(obj, h5py.Dataset) else "a group"
        raise InputError(path, f"has dtype {found}, expected strings", where)
    if obj.ndim != 1:
        raise InputError(path, f"has shape {obj.shape}, expected (N,)", where)
    out = []
    for row, value in enumerate(obj[()]):
        try:
            out.append(value.decode() if isinstance(value, bytes) else str(value))
        except UnicodeDecodeError:
            raise InputError(path, "is not UTF-8 text", f"{where}, row {row}") from None
    return tuple(out)


def _history(f: h5py.File, path: Path) -> tuple[dict[str, Any], ...]:
    entries = attr_json(f, "history", path, list)
    if not all(isinstance(e, dict) for e in entries):
        raise InputError(path, "entries must be JSON objects", "attribute history")
    return tuple(entries)


def write_profile(
    path: str | Path,
    profile: Profile,
    force: bool = False,
    inputs: tuple[str | Path | None, ...] = (),
) -> Path:
    """Write a whole in-memory profile to ``path`` (temporary file, then renamed).

    Refuses an existing ``path`` without ``force``, a ``path`` that is one of ``inputs``,
    and a profile whose K a reader would refuse (:func:`check_stiffness`).
    """
    path = check_output(Path(path), force, inputs=inputs)
    check_stiffness(profile.stiffness, profile.info.params, path, "stiffness to write")
    with atomic_output(path, force) as tmp:
        writer = ProfileWriter(
            tmp,
            profile.info,
            orientation=profile.orientation is not None,
            covariance=profile.covariance is not None,
            rows=len(profile.t),
        )
        try:
            columns = {
                "t": profile.t,
                "position": profile.position,
                "stiffness": profile.stiffness,
                "axes": profile.axes,
                "rotation": profile.rotation,
                "valid": profile.valid,
                "haptic_stiffness": profile.haptic_stiffness,
            }
            if profile.orientation is not None:
                columns["orientation"] = profile.orientation
            if profile.covariance is not None:
                columns["covariance"] = profile.covariance
            writer.append(**columns)
            writer.finish(profile.trials, profile.references)
        except BaseException:
            writer.abort()
            raise
    return path


class BackgroundAppender:
    """:meth:`ProfileWriter.append` in a thread of its own, so that HDF5's writes (and the
    writer's finite gate) overlap the next chunk's computation: numpy releases the GIL in
    the kernel, and the writes run meanwhile. At most ``depth`` chunks wait in the queue.

    Parameters
    ----------
    writer : the profile being written.
    depth : chunks that may wait in the queue.
    prepare : run in the thread on each chunk's columns, in order, before its append:
        the rest of a chunk's work, so that it too overlaps the next chunk's computation.
        Returns the columns to append.

    An error in the thread is raised again by the next :meth:`put` or by :meth:`close`.
    """

    def __init__(
        self,
        writer: ProfileWriter,
        depth: int = 2,
        prepare: Callable[[dict[str, np.ndarray]], dict[str, np.ndarray]] | None = None,
    ) -> None:
        import queue
        import threading

        self._writer = writer
        self._prepare = prepare
        self._queue: queue.Queue[dict[str, np.ndarray] | None] = queue.Queue(maxsize=depth)
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="profile-appends", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while (columns := self._queue.get()) is not None:
            if self._error is None:
                try:
                    if self._prepare is not None:
                        columns = self._prepare(columns)
                    self._writer.append(**columns)
                except BaseException as exc:  # handed to the main thread
                    self._error = exc

    def _raise(self) -> None:
        if self._error is not None:
            error, self._error = self._error, None
            raise error

    def put(self, **columns: np.ndarray) -> None:
        """Queue rows to append (as :meth:`ProfileWriter.append` takes them)."""
        self._raise()
        self._queue.put(columns)

    def close(self) -> None:
        """Wait for every queued append; raise the thread's error, if any."""
        if self._thread.is_alive():
            self._queue.put(None)
            self._thread.join()
        self._raise()

    def abort(self) -> None:
        """Stop after the append in progress, dropping the rest (errors are dropped too)."""
        if self._thread.is_alive():
            while True:  # empty the queue so the sentinel fits
                try:
                    self._queue.get_nowait()
                except Exception:
                    break
            self._queue.put(None)
            self._thread.join()
        self._error = None
