"""Session and profile files (DESIGN.md section 4): round trips, format checks, events."""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import os
from pathlib import Path

import h5py
import numpy as np
import pytest
from conftest import make_samples, wiggle_session_csv

import wiggle
from wiggle.compute import compute_profile
from wiggle.errors import InputError
from wiggle.files.parameters import load_params
from wiggle.files.profile import read_profile
from wiggle.files.session import (
    Events,
    Session,
    SessionInfo,
    SessionReader,
    SessionWriter,
    events_from_buttons,
    read_session,
    trials_from_events,
    write_session,
)
from wiggle.params import Params

REFS = {
    "name": "test set",
    "reference": [
        {"id": "a", "axes": [0.25, 0.08, 0.08], "rotation": [0.0, 0.0, 0.0, 1.0], "dof": 1},
        {"id": "b", "axes": [0.46, 0.23, 0.08], "plane": "horizontal", "angle_deg": 45.0},
    ],
}
INFO = SessionInfo(
    source="udp://127.0.0.1:9000",
    rate_hz=100.0,
    participant="P03",
    seed=1234,
    device_info={"model": "Touch", "max_force_n": 3.3, "continuous_force_n": 0.88},
)


def assert_samples_equal(a, b):
    for name in ("t", "marker", "ee", "device", "buttons", "stiffness", "force"):
        x, y = getattr(a, name), getattr(b, name)
        assert x is not None and y is not None, name
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y), err_msg=name)


# --------------------------------------------------------------------------------------
# Sessions
# --------------------------------------------------------------------------------------


def test_session_writer_round_trip(tmp_path):
    params = Params()
    samples = make_samples(n=257)
    path = tmp_path / "s.h5"
    with SessionWriter(path, INFO, params, REFS, chunk_rows=64) as w:
        for a, b in ((0, 100), (100, 101), (101, 257)):  # uneven batches
            w.append(samples.slice(a, b))
            w.flush()
        w.add_event(2.0, "trial_start", 0, "a")
        w.add_event(3.5, "trial_end", 0, "a")
        w.add_event(3.5, "trial_start", 1, "b")
    s = read_session(path)
    assert len(s) == 257
    assert_samples_equal(s.samples, samples)
    assert s.samples.buttons.dtype == np.uint32
    i = s.info
    assert i.source == INFO.source and i.rate_hz == 100.0
    assert i.participant == "P03" and i.seed == 1234
    assert i.device_info == INFO.device_info
    assert i.complete is True
    assert i.format_version == 2
    assert i.software_version == wiggle.__version__
    assert dt.datetime.fromisoformat(i.created).tzinfo is not None
    assert i.params == params.to_dict()
    assert s.references == REFS
    assert s.warnings == ()
    np.testing.assert_array_equal(s.events.t, [2.0, 3.5, 3.5])
    assert s.events.kind == ("trial_start", "trial_end", "trial_start")
    np.testing.assert_array_equal(s.events.trial, [0, 0, 1])
    assert s.events.reference == ("a", "a", "b")
    assert trials_from_events(s.events)[0].reference == "a"


def test_session_file_layout(tmp_path):
    path = tmp_path / "s.h5"
    write_session(path, Session(make_samples(n=50), INFO, Events(), REFS), Params())
    with h5py.File(path, "r") as f:
        assert f.attrs["format"] == "wiggle-session"
        assert int(f.attrs["format_version"]) == 2
        assert json.loads(f.attrs["params"])["method"]["window_s"] == 1.0
        assert bool(f.attrs["complete"]) is True
        for name, units in (
            ("t", "s"),
            ("device", "m"),
            ("marker", "m"),
            ("ee", "m"),
            ("buttons", "bitmask"),
            ("stiffness", "N/m"),
            ("force", "N"),
        ):
            assert f[f"samples/{name}"].attrs["units"] == units
            assert f[f"samples/{name}"].shape[0] == 50
        assert f["samples/stiffness"].shape == (50, 3, 3)
        assert "references" in f


def test_write_session_round_trip_with_events(tmp_path):
    samples = make_samples(n=300)
    events = events_from_buttons(samples.t, samples.buttons, ["a", "b", "c"])
    path = tmp_path / "s.h5"
    write_session(path, Session(samples, INFO, events, REFS), Params())
    s = read_session(path)
    assert_samples_equal(s.samples, samples)
    np.testing.assert_array_equal(s.events.t, events.t)
    assert s.events.kind == events.kind
    np.testing.assert_array_equal(s.events.trial, events.trial)
    assert s.events.reference == events.reference
    assert s.references == REFS
    assert s.info.participant == "P03"


def test_optional_fields_missing_are_written_as_zeros(tmp_path):
    samples = make_samples(n=20, with_optional=False)
    path = tmp_path / "s.h5"
    write_session(path, Session(samples, SessionInfo()), Params())
    s = read_session(path)
    np.testing.assert_array_equal(s.samples.marker, samples.marker)
    np.testing.assert_array_equal(s.samples.force, np.zeros((20, 3)))
    assert s.references is None
    assert len(s.events) == 0


def test_incomplete_session_reads_and_warns(tmp_path):
    samples = make_samples(n=120)
    path = tmp_path / "crashed.h5"
    w = SessionWriter(path, INFO, Params())
    w.append(samples)
    w.flush()
    w.close(complete=False)
    s = read_session(path)
    assert len(s) == 120
    assert s.info.complete is False
    assert len(s.warnings) == 1
    assert str(path) in s.warnings[0] and "complete" in s.warnings[0]
    assert_samples_equal(s.samples, samples)


def test_writer_context_with_exception_is_incomplete(tmp_path):
    path = tmp_path / "s.h5"
    with pytest.raises(RuntimeError), SessionWriter(path, INFO, Params()) as w:
        w.append(make_samples(n=10))
        raise RuntimeError("crash")
    assert read_session(path).info.complete is False


def test_samples_of_unequal_length_are_cut_to_the_shortest(tmp_path):
    """What a crash can leave: the reader uses the shortest sample dataset."""
    path = tmp_path / "s.h5"
    write_session(path, Session(make_samples(n=40), INFO), Params())
    with h5py.File(path, "r+") as f:
        f["samples/force"].resize(31, axis=0)
        f.attrs["complete"] = False  # a crash: the file was never closed cleanly
    with SessionReader(path) as r:
        assert len(r) == 31
        assert len(r.read(0, 1000)) == 31


def test_unequal_lengths_in_a_complete_session_are_refused(tmp_path):
    """Only a crash explains unequal lengths; a file marked complete with them is damaged."""
    path = tmp_path / "s.h5"
    write_session(path, Session(make_samples(n=40), INFO), Params())
    with h5py.File(path, "r+") as f:
        f["samples/marker"].resize(31, axis=0)
    with pytest.raises(InputError, match=r"dataset /samples/marker: has 31 rows"):
        SessionReader(path)


@pytest.mark.parametrize(
    "name,data", [("samples/t", np.array([b"a"] * 40)), ("samples/ee", np.zeros((40, 3), "S1"))]
)
def test_non_numeric_datasets_are_refused(tmp_path, name, data):
    path = tmp_path / "s.h5"
    write_session(path, Session(make_samples(n=40), INFO), Params())
    with h5py.File(path, "r+") as f:
        del f[name]
        f[name] = data
    with pytest.raises(InputError, match=rf"dataset /{name}: has dtype"):
        SessionReader(path)


def test_reader_reads_in_chunks(tmp_path):
    samples = make_samples(n=100)
    path = tmp_path / "s.h5"
    write_session(path, Session(samples, INFO), Params())
    with SessionReader(path) as r:
        assert r.has("force") and r.has("device")
        part = r.read(30, 60)
        np.testing.assert_array_equal(part.t, samples.t[30:60])
        np.testing.assert_array_equal(part.perturbation, samples.ee[30:60] - samples.marker[30:60])


@pytest.mark.parametrize(
    "dataset,row,value",
    [("samples/marker", 17, np.nan), ("samples/t", 23, 0.0), ("samples/ee", 3, np.inf)],
)
def test_bad_session_values_name_dataset_and_row(tmp_path, dataset, row, value):
    path = tmp_path / "s.h5"
    write_session(path, Session(make_samples(n=40), INFO), Params())
    with h5py.File(path, "r+") as f:
        ds = f[dataset]
        x = ds[row]
        if ds.ndim == 1:
            ds[row] = value
        else:
            x[0] = value
            ds[row] = x
    with pytest.raises(InputError) as exc:
        read_session(path)
    msg = str(exc.value)
    assert str(path) in msg and f"/{dataset}" in msg and f"row {row}" in msg


# --------------------------------------------------------------------------------------
# Format and version checks
# --------------------------------------------------------------------------------------


@pytest.fixture
def profile_file(tmp_path):
    csv = wiggle_session_csv(tmp_path / "s.csv", n=250)
    out = tmp_path / "p.h5"
    compute_profile(csv, out)
    return out


def test_profile_where_session_expected(profile_file):
    with pytest.raises(InputError) as exc:
        read_session(profile_file)
    assert "wiggle-profile" in str(exc.value) and str(profile_file) in str(exc.value)


def test_session_where_profile_expected(session_file):
    with pytest.raises(InputError) as exc:
        read_profile(session_file)
    assert "wiggle-session" in str(exc.value)


@pytest.mark.parametrize("which", ["session", "profile"])
def test_newer_format_version_is_refused(tmp_path, session_file, profile_file, which):
    from wiggle.files.profile import FORMAT_VERSION as PROFILE_VERSION
    from wiggle.files.session import FORMAT_VERSION as SESSION_VERSION

    path = session_file if which == "session" else profile_file
    current = SESSION_VERSION if which == "session" else PROFILE_VERSION
    with h5py.File(path, "r+") as f:
        f.attrs["format_version"] = np.int64(current + 1)
    reader = read_session if which == "session" else read_profile
    with pytest.raises(InputError) as exc:
        reader(path)
    assert "format_version" in str(exc.value) or "version" in str(exc.value)
    assert str(current) in str(exc.value)


@pytest.mark.parametrize("reader", [read_session, read_profile])
def test_hdf5_without_wiggle_attrs(tmp_path, reader):
    path = tmp_path / "other.h5"
    with h5py.File(path, "w") as f:
        f.create_dataset("t", data=np.arange(10.0))
    with pytest.raises(InputError) as exc:
        reader(path)
    assert str(path) in str(exc.value) and "format" in str(exc.value)


@pytest.mark.parametrize("reader", [read_session, read_profile])
@pytest.mark.parametrize("kind", ["missing", "directory", "empty", "garbage"])
def test_unreadable_files(tmp_path, reader, kind):
    path = tmp_path / "x.h5"
    if kind == "directory":
        path.mkdir()
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "garbage":
        path.write_bytes(np.random.default_rng(0).bytes(4000))
    with pytest.raises(InputError) as exc:
        reader(path)
    assert str(path) in str(exc.value)


def test_missing_required_dataset(session_file):
    with h5py.File(session_file, "r+") as f:
        del f["samples/ee"]
    with pytest.raises(InputError) as exc:
        read_session(session_file)
    assert "samples/ee" in str(exc.value)


def _write_truncated(src, dst):
    data = src.read_bytes()
    dst.write_bytes(data[: len(data) // 2])


def test_truncated_session_is_refused(tmp_path):
    """A real session cut in half. Regression: an SWMR fallback once read this layout as a
    complete session with the lost rows as zeros (no events, so it does not hang)."""
    full = tmp_path / "full.h5"
    write_session(full, Session(make_samples(n=300), INFO), Params())
    cut = tmp_path / "cut.h5"
    _write_truncated(full, cut)
    with pytest.raises(InputError) as exc:
        read_session(cut)
    assert str(cut) in str(exc.value)


# --------------------------------------------------------------------------------------
# Profiles
# --------------------------------------------------------------------------------------


def test_profile_round_trip_through_compute(tmp_path):
    samples = make_samples(n=320)
    events = events_from_buttons(samples.t, samples.buttons, ["a", "b"])
    src = tmp_path / "s.h5"
    write_session(src, Session(samples, INFO, events, REFS), load_params(None))
    out = tmp_path / "p.h5"
    summary = compute_profile(src, out)
    p = read_profile(out)
    with h5py.File(out, "r") as f:
        assert f.attrs["format"] == "wiggle-profile"
        assert int(f.attrs["format_version"]) == 3
        names = ("t", "position", "stiffness", "axes", "rotation", "valid", "haptic_stiffness")
        for name in (*names, "covariance"):
            np.testing.assert_array_equal(getattr(p, name), f[name][()], err_msg=name)
            assert "units" in f[name].attrs
        assert f.attrs["source_sha256"] == hashlib.sha256(src.read_bytes()).hexdigest()
        assert f.attrs["window_samples"] == 100
    assert len(p) == 320 == summary.samples
    np.testing.assert_array_equal(p.t, samples.t)
    np.testing.assert_array_equal(p.position, samples.ee)
    assert p.info.source_file == str(src)
    assert p.info.source_sha256 == hashlib.sha256(src.read_bytes()).hexdigest()
    assert p.info.rate_hz == 100.0 and p.info.window_samples == 100
    assert p.info.params == Params().to_dict() | {"origin": f"{src} (stored)"}
    assert p.info.software_version == wiggle.__version__
    assert p.references == REFS
    # covariance: numpy's population covariance of each full window of x - x_m
    pert = samples.ee - samples.marker
    for i in (99, 100, 250, 319):
        want_cov = np.cov(pert[i - 99 : i + 1].T, bias=True)
        np.testing.assert_allclose(p.covariance[i], want_cov, rtol=1e-9, atol=1e-15)
    # history: one compute entry naming the session by path and hash
    (entry,) = p.info.history
    assert entry["operation"] == "compute"
    assert entry["sources"] == [
        {
            "path": str(src),
            "absolute_path": str(src.resolve()),
            "sha256": hashlib.sha256(src.read_bytes()).hexdigest(),
        }
    ]
    # trials carried over: two presses in make_samples, references a and b
    want = trials_from_events(events)
    assert [(tr.trial, tr.t_start, tr.t_end, tr.reference) for tr in p.trials] == [
        (tr.trial, tr.t_start, tr.t_end, tr.reference) for tr in want
    ]
    assert [tr.reference for tr in p.trials] == ["a", "b"]
    assert summary.trials == 2


# --------------------------------------------------------------------------------------
# Events and trials
# --------------------------------------------------------------------------------------


def _events(ev: Events):
    return list(zip(ev.t.tolist(), ev.kind, ev.trial.tolist(), ev.reference, strict=True))


def test_events_from_buttons_hand_made():
    t = np.arange(8) * 0.5
    b = np.array([0, 0, 1, 1, 0, 1, 0, 0], dtype=np.uint32)  # rising edges at 2 and 5
    ev = events_from_buttons(t, b)
    assert _events(ev) == [
        (0.0, "trial_start", 0, ""),
        (1.0, "trial_end", 0, ""),
        (1.0, "trial_start", 1, ""),
        (2.5, "trial_end", 1, ""),
        (2.5, "trial_start", 2, ""),
    ]
    trials = trials_from_events(ev)  # the trailing unfinished trial is dropped
    assert [(tr.trial, tr.t_start, tr.t_end) for tr in trials] == [(0, 0.0, 1.0), (1, 1.0, 2.5)]


def test_events_only_button_one_counts():
    t = np.arange(6.0)
    b = np.array([0, 2, 2, 0, 3, 2], dtype=np.uint32)  # bit 1 alone is not "done"; 3 has bit 0
    ev = events_from_buttons(t, b)
    assert _events(ev) == [
        (0.0, "trial_start", 0, ""),
        (4.0, "trial_end", 0, ""),
        (4.0, "trial_start", 1, ""),
    ]


def test_events_held_button_is_one_press():
    t = np.arange(6.0)
    ev = events_from_buttons(t, np.array([0, 1, 1, 1, 1, 1], dtype=np.uint32))
    assert [k for k in ev.kind].count("trial_end") == 1


def test_events_no_press():
    ev = events_from_buttons(np.arange(4.0), np.zeros(4, dtype=np.uint32))
    assert _events(ev) == [(0.0, "trial_start", 0, "")]
    assert trials_from_events(ev) == []


def test_events_empty():
    ev = events_from_buttons(np.zeros(0), np.zeros(0, dtype=np.uint32))
    assert len(ev) == 0 and trials_from_events(ev) == []


def test_events_with_references_stop_after_the_last():
    t = np.arange(10.0)
    b = np.array([0, 1, 0, 1, 0, 1, 0, 1, 0, 0], dtype=np.uint32)  # four presses
    ev = events_from_buttons(t, b, ["r0", "r1"])
    assert _events(ev) == [
        (0.0, "trial_start", 0, "r0"),
        (1.0, "trial_end", 0, "r0"),
        (1.0, "trial_start", 1, "r1"),
        (3.0, "trial_end", 1, "r1"),
    ]
    trials = trials_from_events(ev)
    assert [(tr.trial, tr.t_start, tr.t_end, tr.reference) for tr in trials] == [
        (0, 0.0, 1.0, "r0"),
        (1, 1.0, 3.0, "r1"),
    ]


def test_trials_from_events_pairs_by_trial_number():
    ev = Events(
        np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0]),
        ("trial_start", "trial_start", "trial_end", "trial_end", "trial_end", "trial_start"),
        np.array([0, 1, 1, 0, 7, 2]),
        ("a", "b", "", "", "", "c"),
    )
    trials = trials_from_events(ev)
    # trial 1 ends first; trial 0 second; the end of 7 has no start; 2 never ends
    assert [(tr.trial, tr.t_start, tr.t_end, tr.reference) for tr in trials] == [
        (1, 1.0, 2.0, "b"),
        (0, 0.0, 3.0, "a"),
    ]


# --------------------------------------------------------------------------------------
# Checks and creation helpers shared by the readers and writers
# --------------------------------------------------------------------------------------


def _first_not_increasing(t, previous):
    """The straightforward rule: the first row i with t[i] <= the time before it (NaN too)."""
    before = previous
    for i, x in enumerate(t):
        if before is not None and not x > before:
            return i
        before = x
    return None


_TIMES = (
    [1.0, 2.0, 3.0, 4.0],
    [1.0, 2.0, 2.0, 4.0],
    [1.0, 3.0, 2.0, 4.0],
    [1.0, np.nan, 3.0, 4.0],
    [1.0, 2.0, 3.0, np.nan],
    [2.0],
    [],
)
_TIME_CASES = [
    (t, previous, dtype)
    for t in _TIMES
    for previous in (None, 0.5, 1.0, np.nan)
    for dtype in ("f8", "u4", "i8")
    # Integers have no NaN.
    if dtype == "f8" or not (np.isnan(t).any() or (previous is not None and np.isnan(previous)))
]


@pytest.mark.parametrize("t,previous,dtype", _TIME_CASES)
def test_time_order_check_names_the_first_bad_row(t, previous, dtype):
    """Also for integer times (a session may store them so): unsigned differences wrap."""
    from wiggle.files.h5format import check_increasing

    t = np.array(t, dtype=float).astype(dtype)
    want = _first_not_increasing(t, previous)
    if previous is not None and np.isnan(previous):
        want = 0 if len(t) else None  # nothing is after a NaN
    if want is None:
        check_increasing(t, Path("f.h5"), "/samples/t", 100, previous)
        return
    with pytest.raises(InputError, match=rf"dataset /samples/t, row {100 + want}\b"):
        check_increasing(t, Path("f.h5"), "/samples/t", 100, previous)


def _first_bad_row(values, limit):
    """The straightforward rule: the first row with a NaN or Inf; if none, the first row
    with a magnitude beyond the limit."""
    for i, row in enumerate(values):
        if not np.isfinite(row).all():
            return i
    for i, row in enumerate(values):
        if limit is not None and (np.abs(row) > limit).any():
            return i
    return None


@pytest.mark.parametrize("limit", [None, 10.0])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf, 11.0, -11.0, 1e308])
@pytest.mark.parametrize("early", [2.0, 1e308])
def test_finite_check_names_the_first_bad_row(limit, bad, early):
    """Two 1e308 overflow a sum to Inf though every value is finite: only the exact check
    may decide then."""
    from wiggle.files.h5format import check_finite

    values = np.ones((50, 3))
    values[7, 2] = early
    values[31, 1] = bad
    want = _first_bad_row(values, limit)
    if want is None:
        check_finite(values, Path("f.h5"), "/x", 0, limit)
        return
    with pytest.raises(InputError, match=rf"dataset /x, row {want}\b"):
        check_finite(values, Path("f.h5"), "/x", 0, limit)


def test_hdf5_outputs_are_created_afresh_over_a_reserved_name(tmp_path):
    """An empty file reserved for an output (temporary_beside) is replaced by a new file,
    not truncated (ext4 flushes a truncated-and-rewritten file on close); any other
    existing file is overwritten as by h5py's "w"."""
    from wiggle.files.h5format import create_hdf5
    from wiggle.files.output import temporary_beside

    tmp = temporary_beside(tmp_path / "p.h5")
    reserved = tmp.stat()
    held = os.open(tmp, os.O_RDONLY)  # the reserved file, kept alive to look at afterwards
    try:
        with create_hdf5(tmp) as f:
            f["x"] = np.arange(3)
        # Truncated and rewritten, the reserved file itself would hold the HDF5 file now.
        assert os.fstat(held).st_size == 0
        assert os.fstat(held).st_ino != tmp.stat().st_ino
    finally:
        os.close(held)
    assert tmp.stat().st_mode == reserved.st_mode  # the mode an output gets, kept
    with h5py.File(tmp, "r") as f:
        np.testing.assert_array_equal(f["x"][()], np.arange(3))
    # Anything else is written in place, as h5py's "w" does: a user's file, even an
    # empty one, keeps its inode (and its mode, its hard links); a symlink is written
    # through.
    for name, content in (("old.h5", b"not empty"), ("empty.h5", b"")):
        other = tmp_path / name
        other.write_bytes(content)
        other.chmod(0o600)
        inode = other.stat().st_ino
        with create_hdf5(other) as f:
            f["y"] = 1.0
        assert other.stat().st_ino == inode and other.stat().st_mode & 0o777 == 0o600
        with h5py.File(other, "r") as f:
            assert float(f["y"][()]) == 1.0
    target, link = tmp_path / "target.h5", tmp_path / "link.h5"
    target.write_bytes(b"")
    link.symlink_to(target)
    with create_hdf5(link) as f:
        f["z"] = 2.0
    assert link.is_symlink()
    with h5py.File(target, "r") as f:
        assert float(f["z"][()]) == 2.0
