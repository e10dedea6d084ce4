"""ProfileWriter with a known row count (contiguous datasets, rows written by pwrite)
against the chunked layout h5py writes row by row: the same file content, read by h5py.

Conventions as in the profile format: quaternions (x, y, z, w), matrices row-major.
"""

from __future__ import annotations

import errno
import itertools
import os

import h5py
import numpy as np
import pytest

import wiggle.files.profile as profile_module
from wiggle.files.profile import (
    COVARIANCE_FIELD,
    ORIENTATION_FIELD,
    PROFILE_FIELDS,
    ProfileInfo,
    ProfileWriter,
    read_profile,
)
from wiggle.files.session import Trial

INFO = ProfileInfo(source_file="s.h5", rate_hz=100.0, window_samples=10, params={"a": 1})
TRIALS = (Trial(0, 0.0, 0.5, "r0"),)


def columns(n: int, seed: int = 0) -> dict[str, np.ndarray]:
    """Rows of every field, covariance and orientation included, of distinct bit patterns."""
    rng = np.random.default_rng(seed)
    shapes = {
        name: tail for name, tail, _, _ in (*PROFILE_FIELDS, ORIENTATION_FIELD, COVARIANCE_FIELD)
    }
    out = {name: rng.normal(size=(n, *tail)) for name, tail in shapes.items()}
    out["t"] = np.arange(n) * 0.01
    out["valid"] = rng.random(n) > 0.3
    for name in ("rotation", "orientation"):  # unit quaternions, as read_profile checks
        out[name] /= np.linalg.norm(out[name], axis=1, keepdims=True)
    # symmetric positive definite K within the default bounds, as read_profile checks
    q, _ = np.linalg.qr(rng.normal(size=(n, 3, 3)))
    lam = rng.uniform(150.0, 950.0, size=(n, 3))
    out["stiffness"] = (q * lam[:, None, :]) @ np.swapaxes(q, 1, 2)
    out["stiffness"] = 0.5 * (out["stiffness"] + np.swapaxes(out["stiffness"], 1, 2))
    return out


def write(path, pieces: list[dict[str, np.ndarray]], rows: int | None) -> None:
    writer = ProfileWriter(path, INFO, orientation=True, rows=rows)
    for piece in pieces:
        writer.append(**piece)
    writer.finish(TRIALS, None)


def pieces_of(cols: dict[str, np.ndarray], cuts: list[int]) -> list[dict[str, np.ndarray]]:
    bounds = [0, *cuts, len(cols["t"])]
    return [{k: v[a:b] for k, v in cols.items()} for a, b in itertools.pairwise(bounds)]


def datasets(path) -> dict[str, tuple[np.ndarray, dict]]:
    with h5py.File(path, "r") as f:
        return {
            name: (f[name][()], dict(f[name].attrs))
            for name in f
            if isinstance(f[name], h5py.Dataset)
        }


@pytest.mark.parametrize("raw", [True, False], ids=["pwrite", "h5py"])
@pytest.mark.parametrize(("n", "cuts"), [(1000, [1, 400, 999]), (3, []), (1, [])])
def test_known_rows_write_what_the_chunked_layout_writes(tmp_path, monkeypatch, raw, n, cuts):
    monkeypatch.setattr(profile_module, "_RAW_WRITES", raw)
    cols = columns(n)
    write(tmp_path / "chunked.h5", pieces_of(cols, cuts), rows=None)
    write(tmp_path / "fixed.h5", pieces_of(cols, cuts), rows=n)
    want, got = datasets(tmp_path / "chunked.h5"), datasets(tmp_path / "fixed.h5")
    assert set(got) == set(want) == set(cols)
    for name, (values, attrs) in want.items():
        assert got[name][0].dtype == values.dtype, name
        # Bit for bit, and both the very arrays appended (h5py's own write as reference).
        assert got[name][0].tobytes() == values.tobytes() == cols[name].tobytes(), name
        assert got[name][1] == attrs, name
    with h5py.File(tmp_path / "fixed.h5", "r") as f:
        assert f["stiffness"].chunks is None  # contiguous
        assert f["valid"].dtype == bool
    assert np.array_equal(read_profile(tmp_path / "fixed.h5").covariance, cols["covariance"])


def test_no_rows_at_all(tmp_path):
    write(tmp_path / "empty.h5", [columns(0)], rows=0)
    with h5py.File(tmp_path / "empty.h5", "r") as f:
        assert f["stiffness"].shape == (0, 3, 3) and f["t"].shape == (0,)


def test_strided_and_other_dtype_columns_are_written_as_their_values(tmp_path):
    cols = columns(50, seed=3)
    wide = np.repeat(cols["axes"], 2, axis=0)[::2]  # a strided view with the same values
    cols32 = {**cols, "axes": wide, "t": cols["t"].astype(np.float32)}
    write(tmp_path / "p.h5", [cols32], rows=50)
    got = datasets(tmp_path / "p.h5")
    np.testing.assert_array_equal(got["axes"][0], cols["axes"])
    np.testing.assert_array_equal(got["t"][0], cols["t"].astype(np.float32).astype(np.float64))


def test_short_pwrites_are_completed(tmp_path, monkeypatch):
    real = os.pwrite
    calls = []

    def short(fd, data, offset):  # a regular file may take fewer bytes than asked
        calls.append(len(data))
        return real(fd, memoryview(data)[:1000], offset)

    monkeypatch.setattr(profile_module.os, "pwrite", short)
    cols = columns(700, seed=5)
    write(tmp_path / "p.h5", pieces_of(cols, [300]), rows=700)
    assert max(calls) > 1000  # the rows did come in short writes
    got = datasets(tmp_path / "p.h5")
    for name in cols:
        assert got[name][0].tobytes() == cols[name].tobytes(), name


def test_rows_beyond_or_short_of_the_count_are_refused(tmp_path):
    cols = columns(20)
    writer = ProfileWriter(tmp_path / "over.h5", INFO, orientation=True, rows=10)
    with pytest.raises(ValueError, match="20 rows appended to a profile made for 10"):
        writer.append(**cols)
    writer.abort()
    writer = ProfileWriter(tmp_path / "short.h5", INFO, orientation=True, rows=30)
    writer.append(**cols)
    with pytest.raises(ValueError, match="20 rows appended to a profile made for 30"):
        writer.finish(TRIALS, None)
    writer.abort()
    writer = ProfileWriter(tmp_path / "shape.h5", INFO, orientation=True, rows=20)
    with pytest.raises(ValueError, match="stiffness"):
        writer.append(**{**cols, "stiffness": cols["stiffness"].reshape(20, 9)})
    writer.abort()


def test_no_append_after_finish(tmp_path):
    cols = columns(10)
    writer = ProfileWriter(tmp_path / "p.h5", INFO, orientation=True, rows=10)
    writer.append(**cols)
    writer.finish(TRIALS, None)
    with open(tmp_path / "other", "wb"):  # may take the closed file's descriptor number
        with pytest.raises(ValueError, match="closed"):
            writer.append(**cols)
    assert (tmp_path / "other").stat().st_size == 0
    assert datasets(tmp_path / "p.h5")["t"][0].tobytes() == cols["t"].tobytes()


def test_abort_whose_close_fails_is_quiet_and_final(tmp_path):
    """With rows, HDF5 extends the file to its allocated size on close; a file-size limit
    refuses that. abort() must not replace the error being handled, and the writer must
    not write through the descriptor, which the failed close has released."""
    cols = columns(20)
    writer = ProfileWriter(tmp_path / "p.h5", INFO, orientation=True, rows=20)
    writer.append(**pieces_of(cols, [5])[0])
    real_close = writer._f.close

    def failing_close():
        real_close()
        raise OSError(errno.EFBIG, "File too large")

    writer._f.close = failing_close
    writer.abort()  # no exception
    with open(tmp_path / "other", "wb"):
        with pytest.raises(ValueError, match="closed"):
            writer.append(**pieces_of(cols, [5])[1])
    assert (tmp_path / "other").stat().st_size == 0
