"""``wiggle compose``: window covariances of independent demonstrations add, eq. 5 maps the sum.

Checked against an independent computation: numpy's population covariance of every window
(``np.cov(..., bias=True)`` on a sliding-window view), summed, then eq. 5 through
``np.linalg.eigh`` — nothing of wiggle's kernel.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from wiggle.authoring.compose import compose_files
from wiggle.compute import compute_profile
from wiggle.errors import InputError
from wiggle.files.profile import read_profile
from wiggle.files.session import Samples, SessionInfo, SessionWriter
from wiggle.params import Params
from wiggle.study.references import load_reference_set

WIGGLE = str(Path(sys.executable).parent / "wiggle")
RATE, L, N = 100.0, 100, 1500
M = Params().method
EE = np.array([0.5, 0.0, 0.4])


#: Whole hertz per axis: over any 1 s window two such tones of different frequency are
#: orthogonal, so two demonstrations have no cross-covariance but the tremor's.
TONES = {0: (1.0, 3.0), 1: (1.0, 3.0), 2: (2.0, 4.0)}


def wiggle(axis: int, seed: int, amplitude: float = 0.35) -> np.ndarray:
    """(N, 3) perturbations: a two-tone wiggle along one axis, a 2 mm tremor on all."""
    rng = np.random.default_rng(seed)
    t = np.arange(N) / RATE
    p = rng.normal(scale=0.002, size=(N, 3))
    f1, f2 = TONES[axis]
    p[:, axis] += amplitude * (np.sin(2 * np.pi * f1 * t) + 0.5 * np.sin(2 * np.pi * f2 * t + 1))
    return p


def write_session(path: Path, p: np.ndarray, ee: np.ndarray | None = None, rate=RATE) -> Path:
    t = np.arange(len(p)) / rate
    ee = np.tile(EE, (len(p), 1)) if ee is None else ee
    with SessionWriter(path, SessionInfo(rate_hz=rate, source="test"), Params()) as w:
        w.append(Samples(t=t, marker=ee - p, ee=ee))
    return path


def window_covariances(p: np.ndarray) -> np.ndarray:
    """(N - L + 1, 3, 3): np.cov of each full window, population form."""
    win = np.lib.stride_tricks.sliding_window_view(p, L, axis=0)  # (N-L+1, 3, L)
    return np.array([np.cov(w, bias=True) for w in win])


def eq5(sigma: np.ndarray) -> np.ndarray:
    """K = Q diag(gamma(sqrt(lambda))) Q^T, eq. 5 as DESIGN 1 states it, via eigh."""
    lam, q = np.linalg.eigh(sigma)
    s = np.clip(np.sqrt(np.maximum(lam, 0)), M.sigma_min_m, M.sigma_max_m)
    gamma = M.k_max_n_per_m - (M.k_max_n_per_m - M.k_min_n_per_m) * (s - M.sigma_min_m) / (
        M.sigma_max_m - M.sigma_min_m
    )
    return (q * gamma[..., None, :]) @ np.swapaxes(q, -1, -2)


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    d = tmp_path_factory.mktemp("compose")
    px, pz = wiggle(0, 1), wiggle(2, 2)
    return {
        "dir": d,
        "px": px,
        "pz": pz,
        "x": write_session(d / "x.h5", px),
        "z": write_session(d / "z.h5", pz),
        "sum": write_session(d / "sum.h5", px + pz),
    }


def test_composed_rows_are_exactly_eq5_of_the_summed_covariances(demos, tmp_path):
    out = tmp_path / "xz.h5"
    result = compose_files([demos["x"], demos["z"]], out)
    p = read_profile(out)
    assert result.rows == len(p) == N
    want_sigma = window_covariances(demos["px"]) + window_covariances(demos["pz"])
    np.testing.assert_allclose(p.covariance[L - 1 :], want_sigma, rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(p.stiffness[L - 1 :], eq5(want_sigma), rtol=0, atol=1e-6)
    assert p.valid[L - 1 :].all() and not p.valid[: L - 1].any()
    # compliant in x and z, stiff in y (the point of composing)
    k = p.stiffness[L:]
    assert (k[:, 0, 0] < 600).all() and (k[:, 2, 2] < 600).all()
    assert (k[:, 1, 1] > 990).all()


def test_composition_equals_one_demonstration_of_the_summed_wiggle(demos, tmp_path):
    """The sum of two independent wiggles recorded at once gives the same K, to the
    windows' cross-covariance of the two (here the tremor's alone): stated tolerance
    5 N/m on every entry (0.5 % of the range 100-1000 N/m)."""
    compose_files([demos["x"], demos["z"]], tmp_path / "xz.h5")
    compute_profile(demos["sum"], tmp_path / "sum.h5")
    a, b = read_profile(tmp_path / "xz.h5"), read_profile(tmp_path / "sum.h5")
    diff = np.abs(a.stiffness - b.stiffness)[L - 1 :]
    assert diff.max() < 5.0, diff.max()


def test_path_alignment_follows_the_arc_length_not_the_clock(tmp_path):
    """The same demonstration run at half the speed, aligned by path, lands row on row:
    the composition is then eq. 5 of twice each covariance, exactly."""
    p = wiggle(0, 3)
    ee = np.column_stack([np.full(N, 0.5), np.linspace(-0.3, 0.3, N), np.full(N, 0.4)])
    a = write_session(tmp_path / "a.h5", p, ee)
    compute_profile(a, tmp_path / "a.profile.h5")
    slow = tmp_path / "slow.profile.h5"
    shutil.copy(tmp_path / "a.profile.h5", slow)
    with h5py.File(slow, "r+") as f:
        f["t"][...] = 2.0 * f["t"][()]  # half the speed: the same path, twice the time
    compose_files([tmp_path / "a.profile.h5", slow], tmp_path / "by_path.h5", align="path")
    got = read_profile(tmp_path / "by_path.h5")
    want = eq5(2.0 * window_covariances(p))
    np.testing.assert_allclose(got.stiffness[L - 1 :], want, rtol=0, atol=1e-6)
    # By time, the slow one covers only the first half of the rows, at other samples.
    compose_files([tmp_path / "a.profile.h5", slow], tmp_path / "by_time.h5", tolerance_m=1.0)
    assert not np.allclose(read_profile(tmp_path / "by_time.h5").stiffness[L:], want[1:])


def test_trajectories_farther_apart_than_the_tolerance_are_refused(demos, tmp_path):
    ee = np.tile(EE + np.array([0.0, 0.03, 0.0]), (N, 1))
    off = write_session(tmp_path / "off.h5", demos["pz"], ee)
    with pytest.raises(
        InputError, match=r"0\.03 m from that of .*x\.h5 at t = .*tolerance 0\.01 m"
    ):
        compose_files([demos["x"], off], tmp_path / "c.h5")
    assert not (tmp_path / "c.h5").exists()
    compose_files([demos["x"], off], tmp_path / "c.h5", tolerance_m=0.05)  # allowed when asked


def test_old_profiles_are_composed_from_their_unchanged_sessions(demos, tmp_path):
    d = tmp_path
    for name in ("x", "z"):
        shutil.copy(demos[name], d / f"{name}.h5")
        compute_profile(d / f"{name}.h5", d / f"{name}.profile.h5")
        with h5py.File(d / f"{name}.profile.h5", "r+") as f:  # as a version-2 profile was
            del f["covariance"]
            f.attrs["format_version"] = np.int64(2)
    compose_files([d / "x.profile.h5", d / "z.profile.h5"], d / "old.h5")
    compose_files([d / "x.h5", d / "z.h5"], d / "new.h5")
    np.testing.assert_array_equal(
        read_profile(d / "old.h5").stiffness, read_profile(d / "new.h5").stiffness
    )
    # the history names each session the covariance was rebuilt from, with its hash
    (entry,) = [e for e in read_profile(d / "old.h5").info.history if e["operation"] == "compose"]
    for src, name in zip(entry["sources"], ("x", "z"), strict=True):
        rebuilt = src["covariance_from"]
        assert Path(rebuilt["path"]).name == f"{name}.h5"
        assert rebuilt["sha256"] == hashlib.sha256((d / f"{name}.h5").read_bytes()).hexdigest()
    # A changed session is no longer the source: refused with the reason.
    with h5py.File(d / "z.h5", "r+") as f:
        f.attrs["participant"] = "someone else"
    with pytest.raises(InputError, match=r"no covariance.*not found unchanged"):
        compose_files([d / "x.profile.h5", d / "z.profile.h5"], d / "old2.h5", force=True)


def test_an_old_profile_computed_with_a_trajectory_composes_as_its_new_twin(demos, tmp_path):
    """Only its covariance comes from the session (K is the session's either way): the
    positions are the profile's, placed by its trajectory, and the warning says so."""
    from wiggle.files.csv_import import load_trajectory

    d = tmp_path
    line = d / "line.csv"  # the end-effector moves 5 mm along y over the session
    line.write_text("t,x,y,z\n0,0.5,0,0.4\n15,0.5,0.005,0.4\n")
    shutil.copy(demos["x"], d / "x.h5")
    compute_profile(d / "x.h5", d / "x.line.h5", trajectory=load_trajectory(line))
    shutil.copy(d / "x.line.h5", d / "x.old.h5")
    with h5py.File(d / "x.old.h5", "r+") as f:  # as a version-2 profile was
        del f["covariance"]
        f.attrs["format_version"] = np.int64(2)
    z_line = d / "z.line.h5"
    compute_profile(demos["z"], z_line, trajectory=load_trajectory(line))
    new = compose_files([d / "x.line.h5", z_line], d / "new.h5")
    old = compose_files([d / "x.old.h5", z_line], d / "old.h5")
    a, b = read_profile(d / "new.h5"), read_profile(d / "old.h5")
    for name in ("t", "position", "stiffness", "covariance"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert np.ptp(a.position[:, 1]) > 0.004  # placed along the trajectory, not the session's
    assert not any("source session" in w for w in new.warnings)
    assert any("taken from its source session" in w and "x.h5" in w for w in old.warnings)


def test_compose_cli_writes_history_and_a_scorable_trial(demos, tmp_path):
    refs = tmp_path / "refs.toml"
    refs.write_text(
        '[[reference]]\nid = "xz"\naxes = [0.25, 0.25, 0.0707]\n'
        "rotation = [0.7071067811865476, 0.0, 0.0, 0.7071067811865476]\ndof = 2\n"
    )
    out = tmp_path / "xz.h5"
    res = subprocess.run(
        [
            WIGGLE,
            "compose",
            demos["x"],
            demos["z"],
            "-o",
            out,
            "--references",
            refs,
            "--reference",
            "xz",
        ],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stderr
    assert f"{N} rows" in res.stdout
    with h5py.File(out) as f:
        (entry,) = json.loads(f.attrs["history"])
    assert entry["operation"] == "compose" and entry["arguments"]["align"] == "time"
    assert [s["path"] for s in entry["sources"]] == [str(demos["x"]), str(demos["z"])]
    for s, name in zip(entry["sources"], ("x", "z"), strict=True):
        assert s["sha256"] == hashlib.sha256(demos[name].read_bytes()).hexdigest()
    p = read_profile(out)
    assert [(tr.reference, tr.t_end) for tr in p.trials] == [("xz", p.t[-1])]
    assert p.references == load_reference_set(refs).to_dict()
    shown = subprocess.run([WIGGLE, "inspect", out], capture_output=True, text=True)
    assert "compose" in shown.stdout and "x.h5" in shown.stdout and "z.h5" in shown.stdout
    # exists without --force: refused, file unchanged
    before = out.read_bytes()
    again = subprocess.run(
        [WIGGLE, "compose", demos["x"], demos["z"], "-o", out], capture_output=True, text=True
    )
    assert again.returncode == 1 and "already exists" in again.stderr
    assert out.read_bytes() == before
    # an output that is an input: refused even with --force
    same = subprocess.run(
        [WIGGLE, "compose", demos["x"], demos["z"], "-o", demos["x"], "--force"],
        capture_output=True,
        text=True,
    )
    assert same.returncode == 1 and "is the input" in same.stderr
