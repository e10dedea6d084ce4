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
    /trials/           trial, t_start, t_end, reference   (from the session's events)
    /references/       carried over from the session
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from wiggle.errors import InputError, WiggleError
from wiggle.h5format import (
    attr_float,
    attr_int,
    attr_json,
    attr_str,
    check_finite,
    check_unit_quaternions,
    dataset,
    open_wiggle_file,
    signals_held,
    write_root_attrs,
)
from wiggle.limits import MAX_POSITION_M
from wiggle.session import Trial, write_references

FORMAT = "wiggle-profile"
#: Version 2 added ``/orientation``; version-1 files read as profiles without one.
FORMAT_VERSION = 2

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

    def __len__(self) -> int:
        return len(self.t)


class ProfileWriter:
    """Write a profile chunk by chunk into ``path`` (the caller provides a temporary path).

    Parameters
    ----------
    path : file to create.
    info : root attributes.
    chunk_rows : HDF5 chunk size in rows.
    orientation : whether the rows carry ``orientation`` (every ``append`` then must).
    """

    @signals_held
    def __init__(
        self, path: str | Path, info: ProfileInfo, chunk_rows: int = 4096, orientation: bool = False
    ) -> None:
        self.path = Path(path)
        self._f = h5py.File(self.path, "w")
        f = self._f
        write_root_attrs(f, FORMAT, FORMAT_VERSION, info.params)
        f.attrs["source_file"] = info.source_file
        f.attrs["source_sha256"] = info.source_sha256
        f.attrs["rate_hz"] = float(info.rate_hz)
        f.attrs["window_samples"] = np.int64(info.window_samples)
        self._ds = {}
        fields = PROFILE_FIELDS + ((ORIENTATION_FIELD,) if orientation else ())
        for name, tail, dtype, units in fields:
            ds = f.create_dataset(
                name, (0, *tail), dtype=dtype, maxshape=(None, *tail), chunks=(chunk_rows, *tail)
            )
            ds.attrs["units"] = units
            self._ds[name] = ds
        self._ds["rotation"].attrs["convention"] = (
            "quaternion (x, y, z, w), frame columns ordered as axes, det +1"
        )
        self._ds["stiffness"].attrs["frame"] = "base"
        if orientation:
            self._ds["orientation"].attrs["frame"] = "base"
        self.n = 0

    def append(self, **columns: np.ndarray) -> None:
        """Append rows: one keyword per field of :data:`PROFILE_FIELDS` (and ``orientation``
        when the writer has it), equal lengths."""
        m = len(columns["t"])
        for name, values in columns.items():
            # The last gate before the file: nothing non-finite is ever written (bounded
            # inputs should make it impossible; if not, this says where, not the file).
            if values.dtype.kind == "f" and not np.isfinite(values).all():
                row = int(np.argmax(~np.isfinite(values.reshape(m, -1)).all(axis=1)))
                raise WiggleError(
                    f"computed a NaN or Inf {name} at profile row {self.n + row} "
                    f"(t = {columns['t'][row]:.6g} s); nothing was written"
                )
        for name, ds in self._ds.items():
            ds.resize(self.n + m, axis=0)
            ds[self.n :] = columns[name]
        self.n += m

    @signals_held
    def finish(
        self, trials: list[Trial] | tuple[Trial, ...], references: dict[str, Any] | None
    ) -> None:
        """Write trials and references and close the file."""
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
        f.close()

    @signals_held
    def abort(self) -> None:
        """Close without finishing (the caller removes the file)."""
        self._f.close()


def read_profile(path: str | Path) -> Profile:
    """Read a whole profile file.

    Raises
    ------
    InputError
        for a file that is not a readable profile, naming the dataset at fault.
    """
    path = Path(path)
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
                check_finite(
                    values, path, f"/{name}", limit=MAX_POSITION_M if name == "position" else None
                )
            data[name] = values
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
        )
        trials: tuple[Trial, ...] = ()
        if "trials" in f:
            g = f["trials"]
            for name in ("trial", "t_start", "t_end", "reference"):
                if name not in g:
                    raise InputError(path, "missing", f"dataset /trials/{name}")
            lengths = {
                name: g[name].shape[0] for name in ("trial", "t_start", "t_end", "reference")
            }
            if len(set(lengths.values())) > 1:
                raise InputError(
                    path, f"trial datasets of unequal lengths {lengths}", "group /trials"
                )
            for name in ("t_start", "t_end"):
                check_finite(np.asarray(g[name][()], dtype=float), path, f"/trials/{name}")
            trials = tuple(
                Trial(int(k), float(a), float(b), r.decode())
                for k, a, b, r in zip(
                    g["trial"][()],
                    g["t_start"][()],
                    g["t_end"][()],
                    g["reference"][()],
                    strict=True,
                )
            )
        references = json.loads(attr_str(f["references"], "set")) if "references" in f else None
    return Profile(**data, info=info, trials=trials, references=references, path=path)
