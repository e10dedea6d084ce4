"""``wiggle record --prior``: the operator feels and sees the prior, overwrites it while
holding button 2; ``compute`` gives the prior outside the spans, the new demonstration
inside, blended log-Euclidean over one window at each border.

The expected profile is built independently: the prior's rows, the profile of the same
session computed *without* its prior (the kernel alone), and the blend with scipy's
``logm``/``expm`` at weights written out by hand from the rule in :mod:`wiggle.refine`.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.linalg

from wiggle.compute import compute_profile
from wiggle.errors import InputError
from wiggle.files.profile import read_profile
from wiggle.files.session import read_session
from wiggle.refine import OverwriteBlend

WIGGLE = str(Path(sys.executable).parent / "wiggle")
SPAN = (5.0, 12.0)
RAMP = 1.0  # one window: 100 samples at 100 Hz


def run(*args):
    res = subprocess.run([WIGGLE, *map(str, args)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    return res


def log_euclidean(a, b, w):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # scipy's error estimate, ~1e-13
        return scipy.linalg.expm(
            (1 - w) * scipy.linalg.logm(a).real + w * scipy.linalg.logm(b).real
        )


@pytest.fixture(scope="module")
def refined(tmp_path_factory):
    d = tmp_path_factory.mktemp("refine")
    run("record", "-o", d / "first.h5", "--fast", "--duration", "20", "--seed", "4")
    run("compute", d / "first.h5", "-o", d / "prior.h5")
    run(
        "record", "-o", d / "second.h5", "--fast", "--duration", "20", "--seed", "5",
        "--prior", d / "prior.h5", "--source", f"sim:overwrite={SPAN[0]}:{SPAN[1]}",
    )  # fmt: skip
    run("compute", d / "second.h5", "-o", d / "refined.h5")
    # the new demonstration alone: the same session without its prior
    shutil.copy(d / "second.h5", d / "alone.h5")
    with h5py.File(d / "alone.h5", "r+") as f:
        del f.attrs["prior"], f.attrs["prior_sha256"]
    compute_profile(d / "alone.h5", d / "alone.profile.h5")
    return d


def test_the_blend_weight_by_hand():
    b = OverwriteBlend(1.0)
    ticks = [(0.5, False), (1.0, True), (1.5, True), (2.0, True), (2.9, True), (3.0, False),
             (3.5, False), (3.9, False), (4.5, False)]  # fmt: skip
    got = [b.step(t, inside) for t, inside in ticks]
    # (w, a): a = the share of the new part that is held (1 after a release)
    want = [(0.0, 0.0), (0.0, 0.0), (0.5, 0.0), (1.0, 0.0), (1.0, 0.0), (0.9, 1.0),
            (0.4, 1.0), (0.0, 0.0), (0.0, 0.0)]  # fmt: skip
    for (w, a), (w_want, a_want) in zip(got, want, strict=True):
        assert w == pytest.approx(w_want, abs=1e-12) and a == pytest.approx(a_want, abs=1e-12)
    # pressed again at 3.5 s with 0.4 left: w goes on from 0.4 (1 s to reach 1 at 0.6/s),
    # and the held part gives way to the live one over the window: a = 0.4 (1 - tau) / w
    b = OverwriteBlend(1.0)
    for t, inside in ticks[:7]:
        b.step(t, inside)
    for t, (w_want, a_want) in ((3.5, (0.4, 1.0)), (3.75, (0.65, 0.4 * 0.75 / 0.65)),
                                (4.1, (1.0, 0.4 * 0.4)), (4.5, (1.0, 0.0))):  # fmt: skip
        w, a = b.step(t, True)
        assert w == pytest.approx(w_want, abs=1e-12) and a == pytest.approx(a_want, abs=1e-12)


def test_the_session_stores_the_prior_and_the_spans(refined):
    s = read_session(refined / "second.h5")
    assert s.info.prior == str((refined / "prior.h5").resolve())
    assert s.info.prior_sha256 == hashlib.sha256((refined / "prior.h5").read_bytes()).hexdigest()
    spans = [(k, t) for k, t in zip(s.events.kind, s.events.t, strict=True) if "overwrite" in k]
    assert spans == [("overwrite_start", SPAN[0]), ("overwrite_end", SPAN[1])]


def test_compute_gives_the_prior_outside_the_new_inside_and_blends_at_the_borders(refined):
    r = read_profile(refined / "refined.h5")
    prior = read_profile(refined / "prior.h5")
    new = read_profile(refined / "alone.profile.h5")
    t = r.t
    np.testing.assert_array_equal(t, prior.t)  # the same 100 Hz ticks
    before = t < SPAN[0]
    inside = (t >= SPAN[0] + RAMP) & (t < SPAN[1])
    after = t >= SPAN[1] + RAMP
    np.testing.assert_allclose(
        r.stiffness[before | after], prior.stiffness[before | after], atol=1e-9
    )
    np.testing.assert_allclose(r.stiffness[inside], new.stiffness[inside], atol=1e-9)
    last_in = int(np.flatnonzero(t < SPAN[1])[-1])
    for i in np.flatnonzero((t >= SPAN[0]) & (t < SPAN[0] + RAMP))[::9]:
        want = log_euclidean(prior.stiffness[i], new.stiffness[i], (t[i] - SPAN[0]) / RAMP)
        np.testing.assert_allclose(r.stiffness[i], want, rtol=1e-8, atol=1e-7)
    for i in np.flatnonzero((t >= SPAN[1]) & (t < t[last_in] + RAMP))[::9]:
        w = 1.0 - (t[i] - t[last_in]) / RAMP  # falling from 1, new K held at the last row in
        want = log_euclidean(prior.stiffness[i], new.stiffness[last_in], w)
        np.testing.assert_allclose(r.stiffness[i], want, rtol=1e-8, atol=1e-7)
    # no step at the borders: each row-to-row change is a small part of the jump
    border = (t >= SPAN[0] - 0.1) & (t <= SPAN[0] + RAMP + 0.1) | (t >= SPAN[1] - 0.1) & (
        t <= SPAN[1] + RAMP + 0.1
    )
    jump = np.abs(prior.stiffness - new.stiffness)[border].max()
    step = np.abs(np.diff(r.stiffness, axis=0))[border[1:]].max()
    assert step < 0.1 * jump, (step, jump)


def test_the_operator_felt_what_compute_gives(refined):
    """The live K stored in the session (what was shown and felt) is compute's K."""
    s = read_session(refined / "second.h5")
    r = read_profile(refined / "refined.h5")
    np.testing.assert_allclose(s.samples.stiffness[100:], r.stiffness[100:], atol=1e-6)


def test_history_names_the_session_and_the_prior(refined):
    with h5py.File(refined / "refined.h5") as f:
        (entry,) = json.loads(f.attrs["history"])
    assert entry["operation"] == "refine"
    assert entry["arguments"]["overwrite_spans_s"] == [list(SPAN)]
    paths = [s["path"] for s in entry["sources"]]
    assert paths == [str(refined / "second.h5"), str((refined / "prior.h5").resolve())]
    assert entry["sources"][1]["history"][0]["operation"] == "compute"


def test_a_changed_prior_is_refused(refined, tmp_path):
    d = tmp_path
    shutil.copy(refined / "second.h5", d / "second.h5")
    shutil.copy(refined / "prior.h5", d / "prior.h5")
    with h5py.File(d / "second.h5", "r+") as f:
        f.attrs["prior"] = str(d / "prior.h5")
    compute_profile(d / "second.h5", d / "ok.h5")  # the same bytes: fine
    with h5py.File(d / "prior.h5", "r+") as f:
        f.attrs["created"] = "another day"
    with pytest.raises(InputError, match="prior profile has changed"):
        compute_profile(d / "second.h5", d / "bad.h5")
    assert not (d / "bad.h5").exists()


def test_a_retake_follows_its_prior_s_trajectory_and_refuses_another(tmp_path):
    """Without --trajectory a retake runs along the prior's own path (positions and
    orientations); a given trajectory 0.2 m off is refused, the prior's own is taken."""
    from conftest import write_csv

    header = "t,x,y,z,qx,qy,qz,qw"
    flange_down = [1.0, 0.0, 0.0, 0.0]
    rows = np.array([[0.0, 0.45, -0.1, 0.35, *flange_down], [20.0, 0.55, 0.1, 0.40, *flange_down]])
    write_csv(tmp_path / "traj.csv", header, rows)
    off = rows.copy()
    off[:, 2] += 0.2
    write_csv(tmp_path / "off.csv", header, off)
    run(
        "record", "-o", tmp_path / "first.h5", "--fast", "--duration", "10", "--seed", "4",
        "--trajectory", tmp_path / "traj.csv",
    )  # fmt: skip
    run("compute", tmp_path / "first.h5", "-o", tmp_path / "prior.h5")
    prior = read_profile(tmp_path / "prior.h5")
    run(
        "record", "-o", tmp_path / "retake.h5", "--fast", "--duration", "10", "--seed", "5",
        "--prior", tmp_path / "prior.h5", "--source", "sim:overwrite=2:4",
    )  # fmt: skip
    s = read_session(tmp_path / "retake.h5")
    # the retake's end-effector is the prior's at the same times (its rows, interpolated)
    want = np.column_stack(
        [np.interp(s.samples.t, prior.t, prior.position[:, k]) for k in range(3)]
    )
    np.testing.assert_allclose(s.samples.ee, want, atol=1e-12)
    np.testing.assert_allclose(np.abs(s.samples.ee_orientation[:, 0]), 1.0, atol=1e-12)
    # 0.2 m off: one line, nothing written
    res = subprocess.run(
        [WIGGLE, "record", "-o", tmp_path / "bad.h5", "--fast", "--duration", "5",
         "--prior", tmp_path / "prior.h5", "--trajectory", tmp_path / "off.csv"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.returncode == 1 and len(lines) == 1, res.stderr
    assert "0.200 m from the prior's path" in lines[0] and "0.01 m" in lines[0]
    assert not (tmp_path / "bad.h5").exists()
    # the prior's own trajectory, given again, is taken
    run(
        "record", "-o", tmp_path / "same.h5", "--fast", "--duration", "5",
        "--prior", tmp_path / "prior.h5", "--trajectory", tmp_path / "traj.csv",
    )  # fmt: skip


class _SmoothPrior:
    """A prior K(t) turning slowly (0.5 rad/s about z) between 200 and 800 N/m."""

    def stiffness_at(self, t):
        from scipy.spatial.transform import Rotation

        r = Rotation.from_rotvec([0.0, 0.0, 0.5 * t]).as_matrix()
        return r @ np.diag([200.0, 800.0, 400.0]) @ r.T


def _live(t):
    """The new demonstration's K(t): another slow turn, another shape."""
    from scipy.spatial.transform import Rotation

    r = Rotation.from_rotvec([0.7 * t, 0.0, 0.0]).as_matrix()
    return r @ np.diag([900.0, 150.0, 500.0]) @ r.T


@pytest.mark.parametrize("seed", range(6))
def test_refining_never_steps_k_for_any_spacing_of_spans(seed):
    """Random span lists, gaps shorter and longer than a window: the K felt changes per tick
    no more than the prior, the live K and the blend's own ramp make it change."""
    from wiggle.method.spd import logm_spd
    from wiggle.refine import LiveRefinement

    rng = np.random.default_rng(seed)
    dt, ramp = 0.01, 1.0
    edges = np.cumsum(rng.uniform(0.2, 1.8, size=12))  # press, release, press, ... (s)
    t = np.arange(0.0, edges[-1] + 2.0, dt)
    inside = np.zeros(len(t), dtype=bool)
    for a, b in edges.reshape(-1, 2):
        inside |= (t >= a) & (t < b)
    live = LiveRefinement(_SmoothPrior(), ramp)
    logs = np.array(
        [
            logm_spd(live.step(ti, bool(x), _live(ti))[0][None])[0]
            for ti, x in zip(t, inside, strict=True)
        ]
    )
    steps = np.linalg.norm(np.diff(logs, axis=0), axis=(1, 2))
    prior = np.array([logm_spd(_SmoothPrior().stiffness_at(ti)[None])[0] for ti in t])
    new = np.array([logm_spd(_live(ti)[None])[0] for ti in t])
    # what may move K in one tick: either source moving, and the weight's ramp between them
    allowed = (
        np.linalg.norm(np.diff(prior, axis=0), axis=(1, 2)).max()
        + np.linalg.norm(np.diff(new, axis=0), axis=(1, 2)).max()
        + 2.0 * dt / ramp * np.linalg.norm(new[:, None] - prior[None, ::50], axis=(2, 3)).max()
    )
    assert steps.max() <= allowed, (steps.max(), allowed, t[np.argmax(steps)])


def test_the_prior_is_stored_as_given_and_absolute_and_found_after_a_move(tmp_path):
    """A session keeps the prior's path as typed and as absolute; history sources keep both;
    a folder moved whole still computes (the prior found by its given path and hash)."""
    study = tmp_path / "study"
    study.mkdir()
    subprocess.run(
        [WIGGLE, "record", "-o", "first.h5", "--fast", "--duration", "5"],
        cwd=study, check=True, capture_output=True, timeout=120,
    )  # fmt: skip
    subprocess.run(
        [WIGGLE, "compute", "first.h5", "-o", "prior.h5"], cwd=study, check=True,
        capture_output=True, timeout=120,
    )  # fmt: skip
    subprocess.run(
        [WIGGLE, "record", "-o", "second.h5", "--fast", "--duration", "5", "--prior",
         "prior.h5", "--source", "sim:overwrite=1:3"],
        cwd=study, check=True, capture_output=True, timeout=120,
    )  # fmt: skip
    with h5py.File(study / "second.h5") as f:
        assert f.attrs["prior_given"] == "prior.h5"
        assert f.attrs["prior"] == str((study / "prior.h5").resolve())
    moved = tmp_path / "moved"
    study.rename(moved)
    res = subprocess.run(
        [WIGGLE, "compute", moved / "second.h5", "-o", moved / "refined.h5"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    history = read_profile(moved / "refined.h5").info.history
    sources = [s for entry in history for s in entry["sources"]]
    prior = next(s for s in sources if s["path"].endswith("prior.h5"))
    assert prior["absolute_path"] == str((moved / "prior.h5").resolve())
