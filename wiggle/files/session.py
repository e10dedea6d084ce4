"""Session files (``format = "wiggle-session"``): what was recorded.

Layout (HDF5; SI units, base frame REP-103, quaternions (x, y, z, w), matrices row-major)::

    /                 attrs: format, format_version, software_version, created, params (JSON),
                             conventions, source, rate_hz, participant, seed,
                             device_info (JSON), complete
    /samples/t        (N,)      s        sample time
    /samples/device   (N, 3)    m        device deviation from its zero position, device frame
    /samples/marker   (N, 3)    m        virtual marker x_m, base frame
    /samples/ee       (N, 3)    m        end-effector (equilibrium) position x, base frame
    /samples/buttons  (N,)      bitmask  bit 0 = button 1 ("done")
    /samples/stiffness(N, 3, 3) N/m      live K the operator saw and felt
    /samples/force    (N, 3)    N        feedback force sent, device frame
    /samples/ee_orientation (N, 4) -     end-effector orientation, quaternion (x, y, z, w),
                                         base frame, sign-continuous; only when the
                                         trajectory gave one (format version 2)
    /events/t, /events/kind, /events/trial, /events/reference
                                         trial_start / trial_end; trials end on rising
                                         edges of button 1; device_warning;
                                         overwrite_start / overwrite_end (button 2
                                         held, with a prior: see wiggle.refine)
    attrs prior, prior_sha256, prior_given   the profile refined (record --prior), if any:
                                         absolute path, SHA-256, the path as given
    /references/      the reference set used, when there was one

Sessions are written for crash safety: HDF5 ``libver="latest"`` with SWMR after every
object is created, flushed at least once a second, ``complete`` set only on a clean close.
A crash can leave the sample datasets at different lengths; readers cut them to the
shortest and report the session as incomplete.

Every batch is first written to the session's raw log (:mod:`wiggle.files.rawlog`), which is
deleted on a clean close. A write that fails (a full disk, a file-size limit) leaves HDF5
unusable but the raw log whole: the session is rebuilt from it, or, when even that does
not fit, the raw log is renamed to the session's name, and this module reads it as a
session (incomplete) all the same.
"""

from __future__ import annotations

import contextlib
import errno as _errno
import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from wiggle.errors import InputError, WiggleError
from wiggle.files.h5format import (
    attr_bool,
    attr_float,
    attr_int,
    attr_json,
    attr_str,
    check_finite,
    check_increasing,
    check_unit_quaternions,
    create_hdf5,
    dataset,
    open_wiggle_file,
    signals_held,
    write_root_attrs,
)
from wiggle.files.output import error_reason, temporary_beside
from wiggle.files.rawlog import RawLog, RawLogWriter, is_raw_log, raw_log_path
from wiggle.limits import MAX_POSITION_M
from wiggle.params import Params

FORMAT = "wiggle-session"
#: Version 2 added ``/samples/ee_orientation``; version-1 files read as sessions without one.
FORMAT_VERSION = 2

BUTTON_DONE = 1  # bit 0: button 1 ends a trial
_KINDS = {"f8": "fiu", "u4": "iub"}  # dtypes a reader accepts for each stored dtype

# name, trailing shape, dtype, units, required when reading
SAMPLE_FIELDS: tuple[tuple[str, tuple[int, ...], str, str, bool], ...] = (
    ("t", (), "f8", "s", True),
    ("device", (3,), "f8", "m", False),
    ("marker", (3,), "f8", "m", True),
    ("ee", (3,), "f8", "m", True),
    ("buttons", (), "u4", "bitmask", False),
    ("stiffness", (3, 3), "f8", "N/m", False),
    ("force", (3,), "f8", "N", False),
    ("ee_orientation", (4,), "f8", "quaternion (x, y, z, w)", False),
)
#: Sample fields written only when known: absent is *unknown* (never zeros, never identity).
ONLY_WHEN_KNOWN = ("ee_orientation",)


@dataclass(frozen=True)
class Samples:
    """A run of consecutive samples. Arrays share the first dimension N.

    Attributes
    ----------
    t : (N,) s.
    marker, ee : (N, 3) m, base frame.
    device : (N, 3) m, device frame, or None when not recorded.
    buttons : (N,) uint32 bitmask.
    stiffness : (N, 3, 3) N/m live K, or None.
    force : (N, 3) N, device frame, or None: the force the device applied (the command
        times the device's ramp gain while it ramps, ``force_gain``), what the hand felt.
    ee_orientation : (N, 4) end-effector orientation, quaternion (x, y, z, w), base frame,
        or None when unknown.
    """

    t: np.ndarray
    marker: np.ndarray
    ee: np.ndarray
    device: np.ndarray | None = None
    buttons: np.ndarray | None = None
    stiffness: np.ndarray | None = None
    force: np.ndarray | None = None
    ee_orientation: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.t)

    @property
    def perturbation(self) -> np.ndarray:
        """(N, 3) p = x - x_m (eq. 1), m, base frame."""
        return self.ee - self.marker

    def slice(self, start: int, stop: int) -> Samples:
        """Rows ``start:stop``."""
        return Samples(
            **{k: (None if v is None else v[start:stop]) for k, v in self.__dict__.items()}
        )


@dataclass(frozen=True)
class Events:
    """Trial events: (M,) times in s, kinds (``trial_start``/``trial_end``), trial numbers
    (0-based) and the reference id presented in that trial (``""`` when none)."""

    t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    kind: tuple[str, ...] = ()
    trial: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    reference: tuple[str, ...] = ()

    def __len__(self) -> int:
        return len(self.t)


@dataclass(frozen=True)
class Trial:
    """One trial: from the reference's presentation to the operator's "done" press."""

    trial: int
    t_start: float
    t_end: float
    reference: str = ""


def trials_from_events(events: Events) -> list[Trial]:
    """Pair ``trial_start``/``trial_end`` events into trials (unfinished trials are dropped)."""
    starts: dict[int, tuple[float, str]] = {}
    trials = []
    for t, kind, trial, ref in zip(
        events.t, events.kind, events.trial, events.reference, strict=True
    ):
        if kind == "trial_start":
            starts[int(trial)] = (float(t), ref)
        elif kind == "trial_end" and int(trial) in starts:
            t0, ref0 = starts.pop(int(trial))
            trials.append(Trial(int(trial), t0, float(t), ref0 or ref))
    return trials


def events_from_buttons(
    t: np.ndarray, buttons: np.ndarray, references: Sequence[str] = ()
) -> Events:
    """Trial events from button presses: each rising edge of button 1 ends a trial and starts
    the next one; the first trial starts at the first sample.

    A trailing trial without a press is not ended. With ``references``, trial ``k`` is
    given ``references[k]`` and no trial starts after the last reference.
    """
    pressed = (np.asarray(buttons, dtype=np.uint32) & BUTTON_DONE) != 0
    # A button already held at the first sample is no press: a press is a rising edge.
    edges = np.flatnonzero(pressed[1:] & ~pressed[:-1]) + 1
    if references:
        edges = edges[: len(references)]
    times, kinds, trials, refs = [], [], [], []

    def ref_of(k: int) -> str:
        return references[k] if k < len(references) else ""

    if len(t) and (not references or len(references) > 0):
        times.append(float(t[0]))
        kinds.append("trial_start")
        trials.append(0)
        refs.append(ref_of(0))
    for k, i in enumerate(edges):
        times.append(float(t[i]))
        kinds.append("trial_end")
        trials.append(k)
        refs.append(ref_of(k))
        if not references or k + 1 < len(references):
            times.append(float(t[i]))
            kinds.append("trial_start")
            trials.append(k + 1)
            refs.append(ref_of(k + 1))
    return Events(np.array(times), tuple(kinds), np.array(trials, dtype=np.int64), tuple(refs))


@dataclass(frozen=True)
class SessionInfo:
    """A session's root attributes."""

    source: str = "unknown"
    rate_hz: float = 100.0
    participant: str = ""
    seed: int = -1
    device_info: dict[str, Any] = field(default_factory=dict)
    complete: bool = True
    params: dict[str, Any] = field(default_factory=dict)
    format_version: int = FORMAT_VERSION
    created: str = ""
    software_version: str = ""
    #: Why the recording ended, as the recorder stored it ("" when not stored).
    stop_reason: str = ""
    #: The prior profile refined by this recording (``record --prior``): its absolute path,
    #: its SHA-256, and the path as it was given (relative to where the command ran), so a
    #: moved folder can still be resolved by name and hash.
    prior: str = ""
    prior_sha256: str = ""
    prior_given: str = ""


@dataclass(frozen=True)
class Session:
    """A whole session in memory (what CSV import produces, or a small session file read)."""

    samples: Samples
    info: SessionInfo
    events: Events = field(default_factory=Events)
    references: dict[str, Any] | None = None
    path: Path | None = None
    warnings: tuple[str, ...] = ()

    def __len__(self) -> int:
        return len(self.samples)

    def read(self, start: int, stop: int, fields: tuple[str, ...] | None = None) -> Samples:
        """Samples ``start:stop`` (the same interface as :class:`SessionReader`)."""
        return self.samples.slice(start, stop)

    def has(self, name: str) -> bool:
        """Whether the optional sample field ``name`` is present."""
        return getattr(self.samples, name) is not None


class SessionReader:
    """A session file opened for reading, chunk by chunk (constant memory).

    Use as a context manager. ``len(reader)`` is the number of complete sample rows (the
    shortest sample dataset after a crash). Every ``read`` checks its rows for NaN/Inf and
    strictly increasing time and names the dataset and row of the first bad value.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._f: h5py.File | None = None
        self._last_t: float | None = None
        if is_raw_log(self.path):
            self._open_raw(RawLog(self.path), ())
            return
        try:
            self._f = open_wiggle_file(self.path, FORMAT, FORMAT_VERSION)
        except InputError as exc:
            # A recording whose HDF5 a crash left unreadable: its raw log has every row.
            beside = raw_log_path(self.path)
            if not is_raw_log(beside):
                raise
            self._open_raw(RawLog(beside), (f"{exc}; reading its raw log {beside}",))
            return
        try:
            self._open()
        except (OSError, KeyError, RuntimeError) as exc:
            # h5py's words for a damaged structure (a group header failing its checksum, an
            # unreadable chunk): one line naming the file.
            self._f.close()
            reason = " ".join(str(exc).strip("'\"").split())
            raise InputError(self.path, f"damaged HDF5 file ({reason})") from None
        except BaseException:
            self._f.close()
            raise

    def _open_raw(self, raw: RawLog, warnings: tuple[str, ...]) -> None:
        """A session in its raw-log form (:mod:`wiggle.files.rawlog`): always incomplete."""
        path, h = raw.path, raw.header
        if h.get("format") != FORMAT:
            raise InputError(path, f"raw log of format {h.get('format')!r}, not {FORMAT!r}")
        self._ds = dict(raw.columns)
        self._n = raw.columns["t"].shape[0]
        self.info = SessionInfo(
            source=_header(h, "source", str, path, "unknown"),
            rate_hz=_header(h, "rate_hz", float, path, 0.0),
            participant=_header(h, "participant", str, path, ""),
            seed=_seed(_header(h, "seed", int, path, None)),
            device_info=_header(h, "device_info", dict, path, {}),
            complete=False,
            params=_header(h, "params", dict, path, None),
            format_version=_header(h, "format_version", int, path, 0),
            created=_header(h, "created", str, path, ""),
            software_version=_header(h, "software_version", str, path, ""),
            stop_reason="recording ended by a failed write",
            prior=_header(h, "prior", str, path, ""),
            prior_sha256=_header(h, "prior_sha256", str, path, ""),
            prior_given=_header(h, "prior_given", str, path, ""),
        )
        t, kind, trial, reference = raw.events
        check_finite(t, path, "raw log events")
        self.events = Events(t, kind, trial, reference)
        self.references = _header(h, "references", dict, path, None)
        self.warnings = (
            *warnings,
            f"{path}: session in its raw-log form (its writing failed); reading {self._n} samples",
        )

    def _open(self) -> None:
        f, path = self._f, self.path
        if "samples" not in f:
            raise InputError(path, "missing", "group /samples")
        self._ds: dict[str, h5py.Dataset] = {}
        for name, tail, dtype, _units, required in SAMPLE_FIELDS:
            ds = dataset(f, f"samples/{name}", path, tail, required, _KINDS[dtype])
            if ds is not None:
                self._ds[name] = ds
        lengths = {name: ds.shape[0] for name, ds in self._ds.items()}
        self._n = min(lengths.values())
        complete = attr_bool(f, "complete", path)
        if complete and len(set(lengths.values())) > 1:
            # Only a crash leaves datasets at different lengths; a file that says it was closed
            # cleanly and has them is damaged, and cutting it silently would hide that.
            short = min(lengths, key=lengths.get)
            raise InputError(
                path,
                f"has {lengths[short]} rows, other sample datasets {max(lengths.values())}, "
                "in a session marked complete",
                f"dataset /samples/{short}",
            )
        warnings = []
        if not complete:
            warnings.append(
                f"{path}: session was not closed cleanly (complete = false); reading {self._n} samples"
            )
        self.info = SessionInfo(
            source=attr_str(f, "source", "unknown"),
            rate_hz=attr_float(f, "rate_hz", path),
            participant=attr_str(f, "participant"),
            seed=_seed(attr_int(f, "seed", path)),
            device_info=attr_json(f, "device_info", path),
            complete=complete,
            params=attr_json(f, "params", path),
            format_version=attr_int(f, "format_version", path) or 0,
            created=attr_str(f, "created"),
            software_version=attr_str(f, "software_version"),
            stop_reason=attr_str(f, "stop_reason"),
            prior=attr_str(f, "prior"),
            prior_sha256=attr_str(f, "prior_sha256"),
            prior_given=attr_str(f, "prior_given"),
        )
        self.events = _read_events(f, path)
        self.references = _read_references(f, path)
        self.warnings = tuple(warnings)

    def __len__(self) -> int:
        return self._n

    def __enter__(self) -> SessionReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the file."""
        if self._f is not None:
            self._f.close()

    def has(self, name: str) -> bool:
        """Whether the optional sample dataset ``name`` is present."""
        return name in self._ds

    def read(self, start: int, stop: int, fields: tuple[str, ...] | None = None) -> Samples:
        """Samples ``start:stop``, validated; only ``fields`` (plus t, marker, ee) if given."""
        stop = min(stop, self._n)
        data = {}
        for name, ds in self._ds.items():
            if fields is not None and name not in fields and name not in ("t", "marker", "ee"):
                continue
            values = ds[start:stop]
            if name != "buttons":
                limit = MAX_POSITION_M if name in ("device", "marker", "ee") else None
                check_finite(values, self.path, f"/samples/{name}", start, limit)
            if name == "ee_orientation":
                check_unit_quaternions(values, self.path, f"/samples/{name}", start)
            data[name] = values
        previous = None
        if start > 0:
            previous = float(self._ds["t"][start - 1])
        check_increasing(data["t"], self.path, "/samples/t", start, previous)
        return Samples(**data)

    def read_all(self) -> Session:
        """The whole session in memory."""
        return Session(
            self.read(0, self._n), self.info, self.events, self.references, self.path, self.warnings
        )


def _header(h: dict[str, Any], key: str, kind: type, path: Path, default: Any) -> Any:
    """A raw log's header value, checked like the HDF5 attribute it stands for."""
    value = h.get(key, default)
    if value is None or value is default:
        return value
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, kind) or isinstance(value, bool):
        raise InputError(path, f"{kind.__name__} expected, got {value!r:.40}", f"header key {key}")
    if kind is float and not np.isfinite(value):
        raise InputError(path, f"not finite: {value}", f"header key {key}")
    return value


def _seed(value: int | None) -> int:
    return -1 if value is None else value


def read_session(path: str | Path) -> Session:
    """Read a whole session file into memory."""
    with SessionReader(path) as reader:
        return reader.read_all()


def _read_events(f: h5py.File, path: Path) -> Events:
    if "events" not in f:
        return Events()
    # Each events dataset through the validated reader: one dimension, the dtype it needs.
    t_ds = dataset(f, "events/t", path, (), kinds="fiu")
    kind_ds = dataset(f, "events/kind", path, (), kinds="S")
    trial_ds = dataset(f, "events/trial", path, (), kinds="iu")
    ref_ds = dataset(f, "events/reference", path, (), required=False, kinds="S")
    lengths = {d.name: d.shape[0] for d in (t_ds, kind_ds, trial_ds, ref_ds) if d is not None}
    if len(set(lengths.values())) > 1:
        raise InputError(path, f"events of unequal lengths {lengths}", "group /events")
    n = t_ds.shape[0]
    try:
        t = np.asarray(t_ds[:n], dtype=np.float64)
        kind = tuple(k.decode() for k in kind_ds[:n])
        trial = trial_ds[:n].astype(np.int64)
        ref = tuple(r.decode() for r in ref_ds[:n]) if ref_ds is not None else ("",) * n
    except (UnicodeDecodeError, AttributeError, TypeError, ValueError) as exc:
        raise InputError(path, f"events of an unexpected type ({exc})", "group /events") from None
    # A NaN press time would become a trial ending at NaN in every profile and score.
    check_finite(t, path, "/events/t")
    return Events(t, kind, trial, ref)


def _read_references(f: h5py.File, path: Path) -> dict[str, Any] | None:
    if "references" not in f:
        return None
    return attr_json(f["references"], "set", path)


@signals_held
def write_references(f: h5py.File, references: dict[str, Any]) -> None:
    """Store a reference set (plain data, see :mod:`wiggle.study.references`) under /references."""
    g = f.create_group("references")
    g.attrs["set"] = json.dumps(references)
    g.attrs["conventions"] = "axes in m (semi-axes, descending); rotation quaternion (x, y, z, w)"


class SessionWriteError(WiggleError):
    """Writing a session failed (a full disk, a file-size limit, an I/O error); what was
    written before is kept, and the message says how much and where.

    ``errno`` is the failed write's, so a front end can tell a full disk from other faults.
    """

    def __init__(self, message: str, errno: int | None) -> None:
        super().__init__(message)
        self.errno = errno


class SessionWriter:
    """Write a session sample batch by sample batch, safe against crashes and full disks.

    Parameters
    ----------
    path : the session file. Created (truncated) here; the caller decides about overwriting.
    info : the root attributes (``complete`` is ignored: it becomes true on :meth:`close`).
    params : the resolved parameters (or their plain-data form, :meth:`Params.to_dict`).
    references : the reference set used, or None.
    chunk_rows : HDF5 chunk size in rows.
    orientation : whether the samples carry ``ee_orientation`` (every batch then must).
    raw_log : whether to write the raw log ahead of HDF5 (see below).

    Notes
    -----
    All datasets are created, then SWMR mode is switched on; after that only appends and
    flushes happen, which is what keeps a file readable after ``kill -9`` (see DESIGN 8).
    Each batch and event goes to the raw log (:mod:`wiggle.files.rawlog`, ``.NAME.rawlog``)
    before HDF5. When a write fails, :meth:`append`, :meth:`flush` and :meth:`close` raise
    :class:`SessionWriteError` after keeping every row written before: the session is
    rebuilt from the raw log as an incomplete session, or, when that does not fit either,
    the raw log itself is renamed to ``path`` (which :class:`SessionReader` reads). After
    that the writer is closed and further calls do nothing.
    """

    @signals_held
    def __init__(
        self,
        path: str | Path,
        info: SessionInfo,
        params: Params | dict[str, Any],
        references: dict[str, Any] | None = None,
        chunk_rows: int = 1024,
        orientation: bool = False,
        raw_log: bool = True,
    ) -> None:
        self.path = Path(path)
        self._params = params.to_dict() if isinstance(params, Params) else params
        self._raw: RawLogWriter | None = None
        self._f = create_hdf5(self.path, libver="latest")
        try:
            self._create(info, references, chunk_rows, orientation, raw_log)
        except BaseException:
            # Nothing was recorded yet: a file that could not even be set up is removed.
            with contextlib.suppress(Exception):
                self._f.close()
            if self._raw is not None:
                self._raw.close()
            self.path.unlink(missing_ok=True)
            raw_log_path(self.path).unlink(missing_ok=True)
            raise

    def _create(
        self,
        info: SessionInfo,
        references: dict[str, Any] | None,
        chunk_rows: int,
        orientation: bool,
        raw_log: bool,
    ) -> None:
        f = self._f
        write_root_attrs(f, FORMAT, FORMAT_VERSION, self._params)
        f.attrs["source"] = info.source
        f.attrs["rate_hz"] = float(info.rate_hz)
        f.attrs["participant"] = info.participant
        f.attrs["seed"] = np.int64(info.seed)
        f.attrs["device_info"] = json.dumps(info.device_info)
        f.attrs["complete"] = False
        if info.prior:
            f.attrs["prior"] = info.prior
            f.attrs["prior_sha256"] = info.prior_sha256
            f.attrs["prior_given"] = info.prior_given or info.prior
        g = f.create_group("samples")
        self._ds = {}
        for name, tail, dtype, units, _required in SAMPLE_FIELDS:
            if name in ONLY_WHEN_KNOWN and not orientation:
                continue
            ds = g.create_dataset(
                name, (0, *tail), dtype=dtype, maxshape=(None, *tail), chunks=(chunk_rows, *tail)
            )
            ds.attrs["units"] = units
            if name in ("device", "force"):
                ds.attrs["frame"] = "device"
            elif name != "t" and name != "buttons":
                ds.attrs["frame"] = "base"
            self._ds[name] = ds
        ev = f.create_group("events")
        self._ev = {
            "t": ev.create_dataset("t", (0,), "f8", maxshape=(None,), chunks=(256,)),
            "kind": ev.create_dataset("kind", (0,), "S16", maxshape=(None,), chunks=(256,)),
            "trial": ev.create_dataset("trial", (0,), "i8", maxshape=(None,), chunks=(256,)),
            "reference": ev.create_dataset(
                "reference", (0,), "S64", maxshape=(None,), chunks=(256,)
            ),
        }
        self._ev["t"].attrs["units"] = "s"
        if references is not None:
            write_references(f, references)
        if raw_log:
            header = {
                "format": FORMAT,
                "format_version": FORMAT_VERSION,
                "software_version": attr_str(f, "software_version"),
                "created": attr_str(f, "created"),
                "source": info.source,
                "rate_hz": float(info.rate_hz),
                "participant": info.participant,
                "seed": int(info.seed),
                "device_info": info.device_info,
                "params": self._params,
                "references": references,
                "orientation": orientation,
                "prior": info.prior,
                "prior_sha256": info.prior_sha256,
                "prior_given": info.prior_given,
            }
            self._raw = RawLogWriter(raw_log_path(self.path), header)
        f.swmr_mode = True
        self.n = 0
        self.n_events = 0
        self._closed = False

    def append(self, samples: Samples) -> None:
        """Append a batch of samples (missing optional fields are written as zeros)."""
        m = len(samples)
        if m == 0 or self._closed:
            return
        columns = {}
        for name, ds in self._ds.items():
            values = getattr(samples, name)
            if values is None:
                if name in ONLY_WHEN_KNOWN:
                    raise ValueError(f"samples without {name} for a session that has it")
                values = np.zeros((m, *ds.shape[1:]), dtype=ds.dtype)
            columns[name] = values
        try:
            if self._raw is not None:
                self._raw.append(columns, m)
            for name, ds in self._ds.items():
                ds.resize(self.n + m, axis=0)
                ds[self.n :] = columns[name]
        except (OSError, RuntimeError) as exc:
            self._keep_what_was_written(exc)
        self.n += m

    def add_event(self, t: float, kind: str, trial: int, reference: str = "") -> None:
        """Append one trial event."""
        if self._closed:
            return
        if self._raw is not None:
            self._raw.add_event(t, kind, trial, reference)
        k = self.n_events
        try:
            for name, value in (
                ("t", t),
                ("kind", kind.encode()),
                ("trial", trial),
                ("reference", reference.encode()),
            ):
                ds = self._ev[name]
                ds.resize(k + 1, axis=0)
                ds[k] = value
        except (OSError, RuntimeError) as exc:
            self._keep_what_was_written(exc)
        self.n_events += 1

    def flush(self) -> None:
        """Make everything appended so far durable and visible to readers."""
        if self._closed:
            return
        try:
            if self._raw is not None:
                self._raw.sync()
            self._f.flush()
        except (OSError, RuntimeError) as exc:
            self._keep_what_was_written(exc)

    @signals_held
    def close(self, complete: bool = True, stop_reason: str = "") -> None:
        """Close the file; mark it complete (a clean close) unless ``complete`` is False.

        ``stop_reason`` (why the recording ended) is stored as the attribute ``stop_reason``.
        Attributes cannot be written in SWMR mode, so the file is reopened for them.
        """
        if self._closed:
            return
        try:
            if self._raw is not None:
                self._raw.sync()
            self._f.close()
            if complete or stop_reason:
                with h5py.File(self.path, "r+") as f:
                    f.attrs["complete"] = bool(complete)
                    if stop_reason:
                        f.attrs["stop_reason"] = stop_reason
        except (OSError, RuntimeError) as exc:
            self._keep_what_was_written(exc, stop_reason)
        self._closed = True
        if self._raw is not None:
            self._raw.close()
            raw_log_path(self.path).unlink(missing_ok=True)

    @signals_held
    def _keep_what_was_written(self, exc: BaseException, stop_reason: str = "") -> None:
        """After a failed write: keep every row of the raw log as the session, then raise."""
        self._closed = True
        with contextlib.suppress(Exception):
            self._f.close()  # HDF5's state after a failed write is not to be trusted
        reason = error_reason(exc)
        code = getattr(exc, "errno", None)
        if code is None:
            code = next(
                (c for c in (_errno.ENOSPC, _errno.EFBIG) if f"errno = {c}," in str(exc)), None
            )
        if self._raw is None:
            raise SessionWriteError(f"{self.path}: writing the session failed ({reason})", code)
        with contextlib.suppress(OSError):
            self._raw.sync()  # events queued since the last batch, if they still fit
        self._raw.close()
        raw = RawLog(raw_log_path(self.path))
        n = raw.columns["t"].shape[0]
        span = f" ({raw.columns['t'][n - 1]:.3f} s)" if n else ""
        kept = f"kept {n} samples{span} and {len(raw.events[0])} events"
        note = f"writing failed ({reason})" + (f"; {stop_reason}" if stop_reason else "")
        # The broken HDF5 holds nothing the raw log lacks; removing it first frees its space.
        self.path.unlink(missing_ok=True)
        tmp = self.path.with_name(f".{self.path.name}.rebuilt")
        try:
            tmp = temporary_beside(self.path)
            _session_from_raw_log(raw, tmp, note)
            os.replace(tmp, self.path)
            raw_log_path(self.path).unlink()
            form = "as an incomplete session"
        except (OSError, RuntimeError, SessionWriteError):
            tmp.unlink(missing_ok=True)
            os.replace(raw_log_path(self.path), self.path)
            form = "in its raw-log form (no room to convert it; wiggle reads it as it is)"
        raise SessionWriteError(
            f"{self.path}: {note}; {kept} in the session, {form}", code
        ) from None

    def __enter__(self) -> SessionWriter:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        self.close(complete=exc_type is None)


def _session_from_raw_log(raw: RawLog, path: Path, stop_reason: str) -> None:
    """Write the session a raw log holds to ``path`` as an HDF5 session marked incomplete."""
    h = raw.header
    info = SessionInfo(
        source=h["source"],
        rate_hz=h["rate_hz"],
        participant=h["participant"],
        seed=h["seed"],
        device_info=h["device_info"],
        prior=h.get("prior", ""),
        prior_sha256=h.get("prior_sha256", ""),
    )
    n = raw.columns["t"].shape[0]
    w = SessionWriter(
        path,
        info,
        h["params"],
        h["references"],
        chunk_rows=max(1, min(n, 1 << 16)),
        orientation=bool(h["orientation"]),
        raw_log=False,
    )
    try:
        step = 1 << 16
        for start in range(0, n, step):
            w.append(Samples(**{k: c[start : start + step] for k, c in raw.columns.items()}))
        for t, kind, trial, ref in zip(*raw.events, strict=True):
            w.add_event(float(t), kind, int(trial), ref)
    finally:
        w.close(complete=False, stop_reason=stop_reason)


def write_session(path: str | Path, session: Session, params: Params) -> None:
    """Write a whole in-memory session to ``path`` (a fresh file)."""
    orientation = session.samples.ee_orientation is not None
    with SessionWriter(
        path, session.info, params, session.references, orientation=orientation
    ) as w:
        w.append(session.samples)
        for t, kind, trial, ref in zip(
            session.events.t,
            session.events.kind,
            session.events.trial,
            session.events.reference,
            strict=True,
        ):
            w.add_event(float(t), kind, int(trial), ref)
