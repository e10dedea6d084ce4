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
                                         edges of button 1
    /references/      the reference set used, when there was one

Sessions are written for crash safety: HDF5 ``libver="latest"`` with SWMR after every
object is created, flushed at least once a second, ``complete`` set only on a clean close.
A crash can leave the sample datasets at different lengths; readers cut them to the
shortest and report the session as incomplete.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from wiggle.errors import InputError
from wiggle.h5format import (
    attr_float,
    attr_int,
    attr_json,
    attr_str,
    check_finite,
    check_increasing,
    check_unit_quaternions,
    dataset,
    open_wiggle_file,
    signals_held,
    write_root_attrs,
)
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
    force : (N, 3) N, device frame, or None.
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
        self._f = open_wiggle_file(self.path, FORMAT, FORMAT_VERSION)
        try:
            self._open()
        except BaseException:
            self._f.close()
            raise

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
        complete = bool(f.attrs.get("complete", False))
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
        )
        self.events = _read_events(f, path)
        self.references = _read_references(f, path)
        self.warnings = tuple(warnings)
        self._last_t: float | None = None

    def __len__(self) -> int:
        return self._n

    def __enter__(self) -> SessionReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the file."""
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


def _seed(value: int | None) -> int:
    return -1 if value is None else value


def read_session(path: str | Path) -> Session:
    """Read a whole session file into memory."""
    with SessionReader(path) as reader:
        return reader.read_all()


def _read_events(f: h5py.File, path: Path) -> Events:
    if "events" not in f:
        return Events()
    g = f["events"]
    try:
        n = min(g[k].shape[0] for k in ("t", "kind", "trial"))
        t = np.asarray(g["t"][:n], dtype=np.float64)
        kind = tuple(k.decode() for k in g["kind"][:n])
        trial = g["trial"][:n].astype(np.int64)
        ref = tuple(r.decode() for r in g["reference"][:n]) if "reference" in g else ("",) * n
    except KeyError as exc:
        raise InputError(path, f"missing {exc.args[0]}", "group /events") from None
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
    """Store a reference set (plain data, see :mod:`wiggle.references`) under /references."""
    g = f.create_group("references")
    g.attrs["set"] = json.dumps(references)
    g.attrs["conventions"] = "axes in m (semi-axes, descending); rotation quaternion (x, y, z, w)"


class SessionWriter:
    """Write a session sample batch by sample batch, safe against crashes.

    Parameters
    ----------
    path : the session file. Created (truncated) here; the caller decides about overwriting.
    info : the root attributes (``complete`` is ignored: it becomes true on :meth:`close`).
    params : the resolved parameters.
    references : the reference set used, or None.
    chunk_rows : HDF5 chunk size in rows.
    orientation : whether the samples carry ``ee_orientation`` (every batch then must).

    Notes
    -----
    All datasets are created, then SWMR mode is switched on; after that only appends and
    flushes happen, which is what keeps a file readable after ``kill -9`` (see DESIGN 8).
    """

    @signals_held
    def __init__(
        self,
        path: str | Path,
        info: SessionInfo,
        params: Params,
        references: dict[str, Any] | None = None,
        chunk_rows: int = 1024,
        orientation: bool = False,
    ) -> None:
        self.path = Path(path)
        self._f = h5py.File(self.path, "w", libver="latest")
        f = self._f
        write_root_attrs(f, FORMAT, FORMAT_VERSION, params.to_dict())
        f.attrs["source"] = info.source
        f.attrs["rate_hz"] = float(info.rate_hz)
        f.attrs["participant"] = info.participant
        f.attrs["seed"] = np.int64(info.seed)
        f.attrs["device_info"] = json.dumps(info.device_info)
        f.attrs["complete"] = False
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
        f.swmr_mode = True
        self.n = 0
        self.n_events = 0
        self._closed = False

    def append(self, samples: Samples) -> None:
        """Append a batch of samples (missing optional fields are written as zeros)."""
        m = len(samples)
        if m == 0:
            return
        for name, ds in self._ds.items():
            values = getattr(samples, name)
            if values is None:
                if name in ONLY_WHEN_KNOWN:
                    raise ValueError(f"samples without {name} for a session that has it")
                values = np.zeros((m, *ds.shape[1:]), dtype=ds.dtype)
            ds.resize(self.n + m, axis=0)
            ds[self.n :] = values
        self.n += m

    def add_event(self, t: float, kind: str, trial: int, reference: str = "") -> None:
        """Append one trial event."""
        k = self.n_events
        for name, value in (
            ("t", t),
            ("kind", kind.encode()),
            ("trial", trial),
            ("reference", reference.encode()),
        ):
            ds = self._ev[name]
            ds.resize(k + 1, axis=0)
            ds[k] = value
        self.n_events += 1

    def flush(self) -> None:
        """Make everything appended so far durable and visible to readers."""
        self._f.flush()

    @signals_held
    def close(self, complete: bool = True, stop_reason: str = "") -> None:
        """Close the file; mark it complete (a clean close) unless ``complete`` is False.

        ``stop_reason`` (why the recording ended) is stored as the attribute ``stop_reason``.
        Attributes cannot be written in SWMR mode, so the file is reopened for them.
        """
        if self._closed:
            return
        self._closed = True
        self._f.close()
        if complete or stop_reason:
            with h5py.File(self.path, "r+") as f:
                f.attrs["complete"] = bool(complete)
                if stop_reason:
                    f.attrs["stop_reason"] = stop_reason

    def __enter__(self) -> SessionWriter:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        self.close(complete=exc_type is None)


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
