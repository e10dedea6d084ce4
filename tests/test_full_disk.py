"""A full disk or a file-size limit while recording: every sample written before is kept,
the session stays readable, and the message says how much was kept (issue 15, item 3).

The limit is ``RLIMIT_FSIZE`` set in the child (no root needed): writes beyond it fail with
EFBIG exactly as ENOSPC fails them on a full disk. Library tests make the writes fail by
hand, at every stage, and check the kept session against the samples written.
"""

from __future__ import annotations

import errno
import os
import re
import resource
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from conftest import assert_one_line_error, make_samples

import wiggle.files.session as session_module
from wiggle.compute import compute_profile
from wiggle.errors import InputError
from wiggle.files.rawlog import RECORD_DTYPE, RawLog, is_raw_log, raw_log_path
from wiggle.files.session import SessionInfo, SessionReader, SessionWriteError, SessionWriter
from wiggle.params import Params

WIGGLE = str(Path(sys.executable).parent / "wiggle")
FIELDS = ("t", "device", "marker", "ee", "buttons", "stiffness", "force")


def record(out: Path, limit: int | None, seconds: float = 120) -> subprocess.CompletedProcess:
    def set_limit() -> None:
        if limit is not None:
            resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return subprocess.run(
        [WIGGLE, "record", "-o", str(out), "--fast", "--duration", str(seconds), "--seed", "3"],
        capture_output=True,
        text=True,
        timeout=180,
        preexec_fn=set_limit,
    )


def test_record_at_a_file_size_limit_keeps_every_sample(tmp_path):
    limited, full = tmp_path / "limited", tmp_path / "full"
    limited.mkdir()
    full.mkdir()
    res = record(limited / "s.h5", 1_500_000)
    line = assert_one_line_error(res, "s.h5", "writing failed", "File too large", "kept")
    kept = int(re.search(r"kept (\d+) samples", line).group(1))
    # What is left is the session, and only it: no raw log, no temporary.
    assert sorted(p.name for p in limited.iterdir()) == ["s.h5"]
    with SessionReader(limited / "s.h5") as r:
        assert len(r) == kept > 1000
        assert not r.info.complete and "writing failed" in r.info.stop_reason
        got = r.read_all().samples
    # The same recording without the limit: the kept rows are exactly its first rows.
    assert record(full / "s.h5", None, seconds=kept / 100 + 5).returncode == 0
    with SessionReader(full / "s.h5") as r:
        want = r.read(0, kept)
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)
    # Readable by the commands, as the issue asks.
    res = subprocess.run(
        [WIGGLE, "inspect", str(limited / "s.h5")], capture_output=True, text=True, timeout=60
    )
    assert res.returncode == 0 and f"{kept}" in res.stdout and "writing failed" in res.stdout
    res = subprocess.run(
        [WIGGLE, "compute", str(limited / "s.h5"), "-o", str(tmp_path / "p.h5")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 0, res.stderr
    with h5py.File(tmp_path / "p.h5") as f:
        assert len(f["t"]) == kept


class FailingWrites:
    """Make the n-th dataset write to ``path`` (and every later one) fail with ENOSPC."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch, path: Path, after: int) -> None:
        self.count = 0
        original = h5py.Dataset.__setitem__

        def setitem(ds, key, value):
            if ds.file.filename != str(path):
                return original(ds, key, value)
            self.count += 1
            if self.count > after:
                raise OSError(errno.ENOSPC, "No space left on device")
            return original(ds, key, value)

        monkeypatch.setattr(h5py.Dataset, "__setitem__", setitem)


def write_batches(path: Path, batches: int, fail_after: int, monkeypatch, convert_fails=False):
    """Write batches of 50 samples and two events each until a write fails."""
    samples = make_samples(n=50 * batches)
    w = SessionWriter(path, SessionInfo(rate_hz=100.0, source="test"), Params())
    if convert_fails:
        # The disk stays full: rebuilding the session does not fit either.
        def no_room(*args, **kwargs):
            raise OSError(errno.ENOSPC, "No space left on device")

        monkeypatch.setattr(session_module, "_session_from_raw_log", no_room)
    FailingWrites(monkeypatch, path, fail_after)
    # The raw log is written first, so a batch whose HDF5 write fails is kept as well.
    written = events = 0
    with pytest.raises(SessionWriteError) as info:
        for b in range(batches):
            events += 1
            w.add_event(float(samples.t[50 * b]), "trial_start", b, f"r{b}")
            written += 50
            w.append(samples.slice(50 * b, 50 * (b + 1)))
            w.flush()
        w.close()
    monkeypatch.undo()
    w.close()  # after the failure: nothing more happens, no second error
    return samples, written, events, info.value


@pytest.mark.parametrize("fail_after", [0, 5, 20, 33])
def test_a_failed_hdf5_write_keeps_every_row_of_the_raw_log(tmp_path, monkeypatch, fail_after):
    path = tmp_path / "s.h5"
    samples, written, events, exc = write_batches(path, 10, fail_after, monkeypatch)
    assert exc.errno == errno.ENOSPC
    assert f"kept {written} samples" in str(exc) and "\n" not in str(exc)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.h5"]
    assert h5py.is_hdf5(path)  # rebuilt as a session, not left as a raw log
    with SessionReader(path) as r:
        assert len(r) == written and not r.info.complete
        got = r.read_all()
    for name in FIELDS:
        np.testing.assert_array_equal(
            getattr(got.samples, name), getattr(samples.slice(0, written), name), err_msg=name
        )
    # Every event added before the failure is kept, even one with no samples after it.
    assert got.events.kind == ("trial_start",) * events
    assert got.events.reference == tuple(f"r{b}" for b in range(events))


def test_when_even_the_rebuild_does_not_fit_the_raw_log_is_the_session(tmp_path, monkeypatch):
    path = tmp_path / "s.h5"
    samples, written, _, exc = write_batches(path, 6, 20, monkeypatch, convert_fails=True)
    assert "raw-log form" in str(exc)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.h5"]
    assert is_raw_log(path) and not h5py.is_hdf5(path)
    with SessionReader(path) as r:
        assert len(r) == written and not r.info.complete
        assert r.info.rate_hz == 100.0 and r.info.source == "test"
        assert any("raw-log form" in w for w in r.warnings)
        got = r.read_all().samples
    for name in FIELDS:
        np.testing.assert_array_equal(
            getattr(got, name), getattr(samples.slice(0, written), name), err_msg=name
        )
    # compute reads it like any session: the same profile as from the same rows in HDF5.
    direct = tmp_path / "direct"
    direct.mkdir()
    with SessionWriter(direct / "s.h5", SessionInfo(rate_hz=100.0), Params(), raw_log=False) as w:
        w.append(samples.slice(0, written))
    compute_profile(path, tmp_path / "p.h5")
    compute_profile(direct / "s.h5", direct / "p.h5")
    with h5py.File(tmp_path / "p.h5") as a, h5py.File(direct / "p.h5") as b:
        np.testing.assert_array_equal(a["stiffness"][()], b["stiffness"][()])
    res = subprocess.run([WIGGLE, "inspect", str(path)], capture_output=True, text=True)
    assert res.returncode == 0 and f"{written}" in res.stdout


def test_a_raw_log_with_a_partial_last_record_reads_its_whole_records(tmp_path):
    path = tmp_path / "s.h5"
    w = SessionWriter(path, SessionInfo(rate_hz=100.0), Params())
    w.append(make_samples(n=120))
    w.flush()
    raw = raw_log_path(path)
    copy = tmp_path / "copy.rawlog"
    data = raw.read_bytes()
    copy.write_bytes(data + b"\x01" * (RECORD_DTYPE.itemsize // 2))  # a cut-off record
    w.close()
    assert not raw.exists()  # a clean close removes the raw log
    log = RawLog(copy)
    assert log.columns["t"].shape == (120,) and log.partial_bytes == RECORD_DTYPE.itemsize // 2
    np.testing.assert_array_equal(log.columns["t"][:], make_samples(n=120).t)


def test_a_broken_hdf5_beside_its_raw_log_is_read_from_the_raw_log(tmp_path):
    """A crash that leaves the HDF5 unreadable (power loss): the raw log beside has the rows."""
    path = tmp_path / "s.h5"
    code = (
        f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r})\n"
        "from conftest import make_samples\n"
        "from wiggle.params import Params\n"
        "from wiggle.files.session import SessionInfo, SessionWriter\n"
        f"w = SessionWriter({str(path)!r}, SessionInfo(rate_hz=100.0), Params())\n"
        "w.append(make_samples(n=400)); w.flush()\n"
        "import os; os._exit(0)\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
    assert raw_log_path(path).exists()
    with open(path, "r+b") as f:
        f.truncate(2000)
    with SessionReader(path) as r:
        assert len(r) == 400
        assert any("reading its raw log" in w for w in r.warnings)
        np.testing.assert_array_equal(r.read(0, 400).marker, make_samples(n=400).marker)
    res = subprocess.run(
        [WIGGLE, "compute", str(path), "-o", str(tmp_path / "p.h5")], capture_output=True, text=True
    )
    assert res.returncode == 0 and "reading its raw log" in res.stderr, res.stderr
    with h5py.File(tmp_path / "p.h5") as f:
        assert len(f["t"]) == 400


@pytest.mark.parametrize(
    "damage, needle",
    [
        (lambda b: b[:10], "not a raw log"),
        (lambda b: b[:30], "header is cut short"),
        (lambda b: b[:22] + b"\xff" + b[23:], "not JSON"),
    ],
)
def test_a_damaged_raw_log_is_one_error(tmp_path, damage, needle):
    path = tmp_path / "s.h5"
    w = SessionWriter(path, SessionInfo(rate_hz=100.0), Params())
    w.append(make_samples(n=10))
    w.flush()
    bad = tmp_path / "bad.h5"
    data = raw_log_path(path).read_bytes()
    w.close()
    bad.write_bytes(damage(data))
    if not is_raw_log(bad):
        bad.write_bytes(b"WIGGLE-RAWLOG\n" + damage(data)[14:])
    with pytest.raises(InputError, match=needle):
        SessionReader(bad)


def test_a_session_that_cannot_even_be_created_leaves_nothing(tmp_path, monkeypatch):
    def fail(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(session_module, "write_references", fail)
    with pytest.raises(OSError):
        SessionWriter(tmp_path / "s.h5", SessionInfo(), Params(), references={"reference": []})
    assert os.listdir(tmp_path) == []


def test_an_input_error_under_a_file_size_limit_is_the_error_reported(tmp_path):
    """compute allocates the profile's datasets when it makes the file, so closing a
    profile given up half-way extends it to its full size, which a file-size limit
    refuses: the error reported must still be the input's (a NaN row), not the close's."""
    from wiggle.files.session import Session, write_session

    clean, src = tmp_path / "clean.h5", tmp_path / "s.h5"
    write_session(clean, Session(make_samples(n=200_000), SessionInfo(rate_hz=100.0)), Params())
    src.write_bytes(clean.read_bytes())
    with h5py.File(src, "r+") as f:
        f["samples/marker"][140_000, 1] = np.nan
    compute_profile(clean, tmp_path / "whole.h5")
    # Less than the whole profile, more than what is written before row 140000's chunk.
    limit = (tmp_path / "whole.h5").stat().st_size - 1_000_000

    out = tmp_path / "out"
    out.mkdir()
    res = subprocess.run(
        [WIGGLE, "compute", str(src), "-o", str(out / "p.h5")],
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit)),
    )
    assert_one_line_error(res, "s.h5", "/samples/marker", "row 140000", "NaN")
    assert list(out.iterdir()) == []
