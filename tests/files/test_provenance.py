"""The input hash read beside the compute (``wiggle.files.provenance.FileHash``), against
hashlib on the whole file: whoever hashes the blocks, the digest is the file's."""

from __future__ import annotations

import hashlib
import os
import threading
import time

import pytest

from wiggle.files.provenance import FileHash, file_sha256


@pytest.fixture
def data_file(tmp_path):
    path = tmp_path / "data.bin"
    # Not a whole number of blocks, so the last one is short.
    path.write_bytes(os.urandom(7 * FileHash.BLOCK + 12345))
    return path


def test_the_digest_is_that_of_the_whole_file(data_file):
    want = hashlib.sha256(data_file.read_bytes()).hexdigest()
    h = FileHash(data_file)
    assert h.result() == want == file_sha256(data_file)
    assert h.result() == want  # asked twice, the same


def test_the_caller_hashes_what_the_thread_has_not(data_file, monkeypatch):
    """A thread that hardly runs (a busy machine, its lowest priority) must not hold up
    result(): the caller hashes the rest, and the digest is the same."""
    want = hashlib.sha256(data_file.read_bytes()).hexdigest()
    started, release = threading.Event(), threading.Event()
    steps = {"thread": 0, "caller": 0}
    real_step = FileHash._step

    def step(self):
        if threading.current_thread() is self._thread:
            steps["thread"] += 1
            if steps["thread"] == 2:  # two blocks in, the thread stalls
                started.set()
                release.wait(10)
        else:
            steps["caller"] += 1
        real_step(self)

    monkeypatch.setattr(FileHash, "_step", step)
    h = FileHash(data_file)
    assert started.wait(10)

    def release_once_taken():  # the thread wakes once result() has said it takes over
        while not h._taken:
            time.sleep(0.001)
        release.set()

    threading.Thread(target=release_once_taken, daemon=True).start()
    t0 = time.perf_counter()
    assert h.result() == want
    assert time.perf_counter() - t0 < 5
    # The thread finished the block it held the lock for, and no other: the caller did
    # the remaining five full blocks, the short one and the end.
    assert steps == {"thread": 2, "caller": 7}


def test_an_error_is_raised_by_result(tmp_path):
    h = FileHash(tmp_path / "missing.bin")
    with pytest.raises(FileNotFoundError):
        h.result()


def test_a_cancelled_hash_has_no_result(data_file):
    h = FileHash(data_file)
    h.cancel()
    with pytest.raises(RuntimeError, match="cancelled"):
        h.result()


@pytest.mark.skipif(not hasattr(os, "getpriority"), reason="no thread priorities")
def test_the_hash_thread_alone_runs_at_the_lowest_priority(data_file, monkeypatch):
    """Its nice is its own: the caller's stays as it was."""
    import sys

    if not sys.platform.startswith("linux"):
        pytest.skip("per-thread nice is Linux's")
    seen = {}
    real_step = FileHash._step

    def step(self):
        if threading.current_thread() is self._thread and "nice" not in seen:
            seen["nice"] = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
        real_step(self)

    monkeypatch.setattr(FileHash, "_step", step)
    before = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    FileHash(data_file).result()
    assert os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) == before
    if "nice" in seen:  # the thread may not have run a block before result() took over
        assert seen["nice"] == 19
