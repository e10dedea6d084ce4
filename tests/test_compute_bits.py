"""``compute``'s outputs against files saved from the code before issue 17 (the fused
kernel: quaternions and haptic stiffness in its pass, the hash read in a thread, fewer
passes). The maths did not change: on the numpy the files were saved with, not one bit
changed. numpy 2.4.6 (what a fresh install gets now) rounds a few products differently in
their last bits (measured here: at most 10 ulp, in 54 of 22 500 stiffness values), so the
saved columns are compared to 16 ulp of their largest value, integers and booleans exactly;
and the chunked computation must be bit for bit the one-chunk one on whatever numpy runs it.

``tests/data/compute_before_issue17.npz`` holds, for ``profiles/examples/fig3.csv`` and for
the seeded session :func:`random_session` writes, every column of the profile ``compute``
wrote at commit 340bc83 (issue 16 done, issue 17 not started).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import FIG3_CSV

from wiggle.compute import compute_profile
from wiggle.files.profile import read_profile
from wiggle.files.session import Samples, SessionInfo, SessionWriter
from wiggle.params import Params

SAVED = Path(__file__).parent / "data" / "compute_before_issue17.npz"
COLUMNS = (
    "t", "position", "stiffness", "axes", "rotation", "valid", "haptic_stiffness",
    "covariance", "orientation",
)  # fmt: skip


def random_session(path: Path, n: int = 2500) -> Path:
    """The seeded session the saved file was computed from (with an orientation)."""
    rng = np.random.default_rng(17)
    t = np.arange(n) / 100.0
    ee = np.column_stack([0.4 + 0.1 * np.sin(t), 0.05 * t, np.full(n, 0.3)])
    p = rng.normal(scale=[0.15, 0.05, 0.1], size=(n, 3)) * (1 + np.sin(0.3 * t))[:, None]
    q = np.column_stack([np.zeros(n), np.zeros(n), np.sin(0.1 * t), np.cos(0.1 * t)])
    with SessionWriter(path, SessionInfo(rate_hz=100.0), Params(), orientation=True) as w:
        w.append(Samples(t=t, marker=ee - p, ee=ee, ee_orientation=q))
    return path


@pytest.mark.parametrize("name", ["fig3", "random"])
@pytest.mark.parametrize("chunk", [None, 300])
def test_compute_is_bit_for_bit_what_it_was(tmp_path, name, chunk):
    saved = np.load(SAVED)
    src = FIG3_CSV if name == "fig3" else random_session(tmp_path / "s.h5")
    kwargs = {} if chunk is None else {"chunk_samples": chunk}
    compute_profile(src, tmp_path / "p.h5", **kwargs)
    p = read_profile(tmp_path / "p.h5")
    for col in COLUMNS:
        key = f"{name}/{col}"
        if key not in saved:
            assert getattr(p, col) is None, col
            continue
        assert_same_to_rounding(getattr(p, col), saved[key], col)


def assert_same_to_rounding(actual: np.ndarray, saved: np.ndarray, name: str) -> None:
    """Equal, but for the last bits of floats (16 ulp of the column's largest value)."""
    actual, saved = np.asarray(actual), np.asarray(saved)
    assert actual.shape == saved.shape and actual.dtype == saved.dtype, name
    if not np.issubdtype(saved.dtype, np.floating):
        np.testing.assert_array_equal(actual, saved, err_msg=name)
        return
    ulp = np.spacing(np.max(np.abs(saved), initial=1.0))
    np.testing.assert_allclose(actual, saved, rtol=0, atol=16 * ulp, err_msg=name)


def test_an_error_in_the_append_thread_reaches_the_caller_and_leaves_nothing(tmp_path, monkeypatch):
    """The writes run in a thread beside the kernel: their errors must still end compute
    with the error (not a hang, not a half-written file)."""
    import wiggle.files.profile as profile_module
    from wiggle.errors import WiggleError

    real = profile_module.ProfileWriter.append
    calls = []

    def failing(self, **columns):
        calls.append(len(columns["t"]))
        if len(calls) == 3:
            raise WiggleError("disk on fire (test)")
        return real(self, **columns)

    monkeypatch.setattr(profile_module.ProfileWriter, "append", failing)
    src = random_session(tmp_path / "s.h5")
    with pytest.raises(WiggleError, match="disk on fire"):
        compute_profile(src, tmp_path / "p.h5", chunk_samples=300)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.h5"]


def test_an_error_in_a_read_ahead_chunk_names_its_row(tmp_path):
    """Reads run one chunk ahead in a thread; a bad row still fails with its place."""
    import h5py

    from wiggle.errors import InputError

    src = random_session(tmp_path / "s.h5")
    with h5py.File(src, "r+") as f:
        f["samples/marker"][1234, 1] = np.nan
    with pytest.raises(InputError, match=r"/samples/marker, row 1234"):
        compute_profile(src, tmp_path / "p.h5", chunk_samples=300)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.h5"]


#: SHA-256 of every column's bytes, from the code at 340bc83, for sessions too long to
#: store: several chunks of several kernel pieces each (made by ``python
#: tests/test_compute_bits.py`` with that code first on the path).
SAVED_LARGE = Path(__file__).parent / "data" / "compute_before_issue17_large.json"
LARGE_SAMPLES = 150_000


def trajectory_csv(path: Path) -> Path:
    """A trajectory with an orientation, knots every 7 s, over the large session."""
    t = np.arange(0.0, LARGE_SAMPLES / 100.0 + 7.0, 7.0)
    angle = 0.05 * t
    zero = np.zeros_like(t)
    position = [t, 0.3 + 0.01 * t, 0.1 * np.sin(t), np.full_like(t, 0.2)]
    rows = np.column_stack([*position, zero, np.sin(angle / 2), zero, np.cos(angle / 2)])
    np.savetxt(path, rows, delimiter=",", header="t,x,y,z,qx,qy,qz,qw", comments="", fmt="%.17g")
    return path


def column_hashes(profile_path: Path) -> dict[str, str]:
    import hashlib

    import h5py

    with h5py.File(profile_path, "r") as f:
        return {
            col: hashlib.sha256(np.ascontiguousarray(f[col][()]).tobytes()).hexdigest()
            for col in COLUMNS
            if col in f
        }


def large_cases(tmp: Path, **kwargs: int) -> dict[str, dict[str, str]]:
    """Column hashes of compute on the large session, alone and with a trajectory."""
    from wiggle.files.csv_import import load_trajectory

    tmp.mkdir(exist_ok=True)
    src = random_session(tmp / "large.h5", LARGE_SAMPLES)
    compute_profile(src, tmp / "p.h5", **kwargs)
    trajectory = load_trajectory(trajectory_csv(tmp / "t.csv"))
    compute_profile(src, tmp / "pt.h5", trajectory=trajectory, **kwargs)
    return {"large": column_hashes(tmp / "p.h5"), "large-trajectory": column_hashes(tmp / "pt.h5")}


def test_compute_is_bit_for_bit_what_it_was_on_many_chunks(tmp_path):
    """Several chunks of several kernel pieces give the bits of one chunk (the saved hashes
    of the code before issue 17, ``SAVED_LARGE``, hold only on the numpy they were made with)."""
    chunked = large_cases(tmp_path / "chunked")
    assert chunked == large_cases(tmp_path / "one", chunk_samples=LARGE_SAMPLES)


if __name__ == "__main__":
    import json
    import sys
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        json.dump(large_cases(Path(tmp)), sys.stdout, indent=1, sort_keys=True)
