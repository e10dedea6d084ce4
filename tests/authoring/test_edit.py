"""``wiggle edit``: trim, time-scale, smooth, splice — checked against scipy's ``logm`` and
``expm`` row by row (an independent log-Euclidean computation), and for the invariants every
edit keeps: SPD with eigenvalues in [K_min, K_max], time strictly increasing, the stored
covariance mapping back to K by eq. 5."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import warnings
from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.linalg
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from wiggle.authoring.edit import Smooth, Splice, TimeScale, Trim, edit_file, edit_profile
from wiggle.compute import compute_profile
from wiggle.errors import InputError
from wiggle.files.profile import read_profile
from wiggle.files.session import Samples, SessionInfo, SessionWriter
from wiggle.params import Params

WIGGLE = str(Path(sys.executable).parent / "wiggle")
RATE, L, N = 100.0, 100, 1200
M = Params().method
EE = np.array([0.5, 0.0, 0.4])


def session(path: Path, axis: int, seed: int) -> Path:
    """A wiggle along ``axis`` whose amplitude swells and fades (K varies in time)."""
    rng = np.random.default_rng(seed)
    t = np.arange(N) / RATE
    p = rng.normal(scale=0.003, size=(N, 3))
    envelope = 0.05 + 0.3 * np.sin(np.pi * t / t[-1]) ** 2
    p[:, axis] += envelope * np.sin(2 * np.pi * (1.5 + 0.5 * axis) * t)
    ee = np.tile(EE, (N, 1))
    with SessionWriter(path, SessionInfo(rate_hz=RATE), Params()) as w:
        w.append(Samples(t=t, marker=ee - p, ee=ee))
    return path


@pytest.fixture(scope="module")
def profiles(tmp_path_factory):
    d = tmp_path_factory.mktemp("edit")
    for name, axis in (("a", 0), ("b", 2)):
        compute_profile(session(d / f"{name}.session.h5", axis, axis), d / f"{name}.h5")
    return d


def logm(k):
    # scipy warns of an estimated error of 3e-13 on these well-conditioned matrices
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.array([scipy.linalg.logm(m).real for m in k])


def expm(x):
    return np.array([scipy.linalg.expm(m) for m in x])


def eq5(sigma):
    lam, q = np.linalg.eigh(sigma)
    s = np.clip(np.sqrt(np.maximum(lam, 0)), M.sigma_min_m, M.sigma_max_m)
    g = M.k_max_n_per_m - (M.k_max_n_per_m - M.k_min_n_per_m) * (s - M.sigma_min_m) / (
        M.sigma_max_m - M.sigma_min_m
    )
    return (q * g[..., None, :]) @ np.swapaxes(q, -1, -2)


def assert_a_profile(p):
    """What every edit keeps."""
    assert np.all(np.diff(p.t) > 0)
    eig = np.linalg.eigvalsh(p.stiffness)
    assert eig.min() >= M.k_min_n_per_m * (1 - 1e-9) and eig.max() <= M.k_max_n_per_m * (1 + 1e-9)
    np.testing.assert_allclose(p.stiffness, np.swapaxes(p.stiffness, -1, -2), atol=1e-9)
    # the measured covariance travels as a covariance: symmetric, positive semi-definite
    # (a warm-up row measured nothing: zero)
    np.testing.assert_allclose(p.covariance, np.swapaxes(p.covariance, -1, -2), atol=1e-15)
    assert np.linalg.eigvalsh(p.covariance).min() >= -1e-15
    for name in ("t", "position", "stiffness", "axes", "rotation", "haptic_stiffness"):
        assert np.isfinite(getattr(p, name)).all(), name


def test_trim_keeps_the_rows_in_the_span(profiles):
    p = read_profile(profiles / "a.h5")
    got, _ = edit_profile(p, [Trim(3.0, 7.5)])
    keep = (p.t >= 3.0) & (p.t <= 7.5)
    for name in ("t", "position", "stiffness", "axes", "rotation", "valid", "covariance"):
        np.testing.assert_array_equal(getattr(got, name), getattr(p, name)[keep], err_msg=name)
    with pytest.raises(InputError, match="keeps 0 rows"):
        edit_profile(p, [Trim(100.0, 200.0)])


def test_time_scale_stretches_time_and_keeps_stiffness(profiles):
    p = read_profile(profiles / "a.h5")
    got, _ = edit_profile(p, [TimeScale(2.5)])
    np.testing.assert_allclose(got.t, p.t[0] + 2.5 * (p.t - p.t[0]), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(got.stiffness, p.stiffness)
    assert got.info.rate_hz == pytest.approx(RATE / 2.5)
    with pytest.raises(InputError, match="time-scale"):
        edit_profile(p, [TimeScale(0.0)])


def test_smooth_is_the_log_euclidean_moving_average(profiles):
    p = read_profile(profiles / "a.h5")
    got, _ = edit_profile(p, [Smooth(0.5)])
    for i in (0, 600, N - 1):
        near = np.abs(p.t - p.t[i]) <= 0.25 + 1e-12
        want = scipy.linalg.expm(logm(p.stiffness[near]).mean(axis=0))
        np.testing.assert_allclose(got.stiffness[i], want, rtol=1e-8, atol=1e-8)
    assert_a_profile(got)
    # the covariance: the same log-Euclidean moving average of what was measured (floored
    # where nothing was wiggled), not the one eq. 5 maps back from the smoothed K
    floor = (1e-3 * M.sigma_min_m) ** 2
    for i in (0, 600, N - 1):
        near = np.abs(p.t - p.t[i]) <= 0.25 + 1e-12
        lam, q = np.linalg.eigh(p.covariance[near])
        floored = (q * np.maximum(lam, floor)[..., None, :]) @ np.swapaxes(q, -1, -2)
        want = scipy.linalg.expm(logm(floored).mean(axis=0))
        np.testing.assert_allclose(got.covariance[i], want, rtol=1e-7, atol=1e-12)
    # a low-pass: less variation from row to row than the original
    assert np.abs(np.diff(got.stiffness, axis=0)).max() < np.abs(np.diff(p.stiffness, axis=0)).max()


def test_splice_takes_the_other_inside_and_blends_one_window_at_the_borders(profiles):
    a, b = read_profile(profiles / "a.h5"), read_profile(profiles / "b.h5")
    got, (source,) = edit_profile(a, [Splice(profiles / "b.h5", 4.0, 8.0)])
    t, ramp = a.t, L / RATE
    outside = (t < 4.0) | (t > 8.0)
    inside = (t >= 4.0 + ramp) & (t <= 8.0 - ramp)
    np.testing.assert_array_equal(got.stiffness[outside], a.stiffness[outside])
    np.testing.assert_allclose(got.stiffness[inside], b.stiffness[inside], rtol=0, atol=1e-6)
    np.testing.assert_allclose(got.covariance[inside], b.covariance[inside], rtol=1e-12)
    border = ((t > 4.0) & (t < 4.0 + ramp)) | ((t > 8.0 - ramp) & (t < 8.0))
    border &= np.arange(len(t)) % 7 == 0  # a sample of the border rows: scipy's logm is slow
    w = np.clip(np.minimum(t - 4.0, 8.0 - t) / ramp, 0, 1)[border][:, None, None]
    want = expm((1 - w) * logm(a.stiffness[border]) + w * logm(b.stiffness[border]))
    np.testing.assert_allclose(got.stiffness[border], want, rtol=1e-8, atol=1e-7)
    assert_a_profile(got)
    # No step in K: the largest change from row to row is that of a or b, not a jump.
    step = np.abs(np.diff(got.stiffness, axis=0)).max()
    jump = np.abs(a.stiffness - b.stiffness)[(t >= 4.0) & (t <= 8.0)].max()
    assert step < 0.1 * jump, (step, jump)
    assert source["path"] == str(profiles / "b.h5") and len(source["sha256"]) == 64


def test_open_or_earlier_splice_ends_clip_to_both_profiles(profiles, tmp_path):
    a, b = read_profile(profiles / "a.h5"), read_profile(profiles / "b.h5")
    t, ramp = a.t, L / RATE
    # Open, or before the edited profile's start: the same, no ramp at the start.
    open_, _ = edit_profile(a, [Splice(profiles / "b.h5", -np.inf, 4.0)])
    early, _ = edit_profile(a, [Splice(profiles / "b.h5", -1.0, 4.0)])
    np.testing.assert_array_equal(open_.stiffness, early.stiffness)
    head = t <= 4.0 - ramp
    np.testing.assert_allclose(open_.stiffness[head], b.stiffness[head], rtol=0, atol=1e-6)
    np.testing.assert_array_equal(open_.stiffness[t > 4.0], a.stiffness[t > 4.0])
    late, _ = edit_profile(a, [Splice(profiles / "b.h5", 8.0, 99.0)])
    tail = t >= 8.0 + ramp
    np.testing.assert_allclose(late.stiffness[tail], b.stiffness[tail], rtol=0, atol=1e-6)
    # An other that starts later: an open start clips to it (and blends in from there) ...
    edit_file(profiles / "b.h5", tmp_path / "b-late.h5", [Trim(3.0, np.inf)])
    got, _ = edit_profile(a, [Splice(tmp_path / "b-late.h5", -np.inf, 8.0)])
    b_t0 = read_profile(tmp_path / "b-late.h5").t[0]
    np.testing.assert_array_equal(got.stiffness[t < b_t0], a.stiffness[t < b_t0])
    inside = (t >= b_t0 + ramp) & (t <= 8.0 - ramp)
    np.testing.assert_allclose(got.stiffness[inside], b.stiffness[inside], rtol=0, atol=1e-6)
    # ... but a start given inside the edited profile that the other misses is refused.
    with pytest.raises(InputError, match="not the whole --splice span 1:8"):
        edit_profile(a, [Splice(tmp_path / "b-late.h5", 1.0, 8.0)])


def test_a_one_row_profile_is_refused_by_every_edit(profiles):
    a = read_profile(profiles / "a.h5")
    one = dataclasses.replace(
        a,
        **{
            f.name: getattr(a, f.name)[:1]
            for f in dataclasses.fields(a)
            if isinstance(getattr(a, f.name), np.ndarray) and len(getattr(a, f.name)) == N
        },
    )
    assert len(one.t) == 1
    for op in (Smooth(0.5), TimeScale(2.0), Trim(0.0, 1.0), Splice(profiles / "b.h5", 0, 1)):
        with pytest.raises(InputError, match="1 samples; at least 2"):
            edit_profile(one, [op])


OPS = st.lists(
    st.one_of(
        st.tuples(st.floats(0.0, 6.0), st.floats(0.5, 6.0)).map(lambda x: Trim(x[0], x[0] + x[1])),
        st.floats(0.05, 20.0).map(TimeScale),
        st.floats(0.01, 3.0).map(Smooth),
        st.tuples(st.floats(0.0, 8.0), st.floats(0.2, 4.0)).map(lambda x: ("splice", x[0], x[1])),
    ),
    min_size=1,
    max_size=4,
)


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(OPS)
def test_any_sequence_of_edits_keeps_a_profile(profiles, ops):
    p = read_profile(profiles / "a.h5")
    for op in ops:
        if isinstance(op, tuple):  # a splice of b over a span of the current times
            t0 = float(p.t[0]) + op[1] * float(p.t[-1] - p.t[0]) / 8.0
            op = Splice(profiles / "b.h5", t0, t0 + op[2])
        try:
            p, _ = edit_profile(p, [op])
        except InputError as exc:
            assert "\n" not in str(exc)
            continue
        assert_a_profile(p)


def test_cli_applies_operations_in_the_order_given_and_records_them(profiles, tmp_path):
    src = profiles / "a.h5"

    def run(*args):
        return subprocess.run(
            [WIGGLE, "edit", src, *map(str, args)], capture_output=True, text=True
        )

    first = run("-o", tmp_path / "1.h5", "--time-scale", "2", "--trim", "0:5")
    second = run("-o", tmp_path / "2.h5", "--trim", "0:5", "--time-scale", "2")
    assert first.returncode == 0 and second.returncode == 0, first.stderr + second.stderr
    p1, p2 = read_profile(tmp_path / "1.h5"), read_profile(tmp_path / "2.h5")
    lib1, _ = edit_profile(read_profile(src), [TimeScale(2.0), Trim(0.0, 5.0)])
    lib2, _ = edit_profile(read_profile(src), [Trim(0.0, 5.0), TimeScale(2.0)])
    np.testing.assert_array_equal(p1.t, lib1.t)
    np.testing.assert_array_equal(p2.t, lib2.t)
    assert p1.t[-1] <= 5.0 < p2.t[-1]  # trimmed after scaling vs before
    with h5py.File(tmp_path / "1.h5") as f:
        history = json.loads(f.attrs["history"])
    assert [e["operation"] for e in history] == ["compute", "edit"]
    assert history[1]["arguments"]["operations"] == [{"time_scale": 2.0}, {"trim": [0.0, 5.0]}]
    assert history[1]["sources"][0]["path"] == str(src)
    # usage errors are one line, exit 2; an empty span is one error, exit 1, nothing written
    bad = run("-o", tmp_path / "3.h5", "--splice", "nowhere")
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "OTHER@T0:T1" in bad.stderr
    empty = run("-o", tmp_path / "4.h5", "--trim", "500:600")
    assert empty.returncode == 1 and "keeps 0 rows" in empty.stderr
    assert not (tmp_path / "3.h5").exists() and not (tmp_path / "4.h5").exists()


def test_edit_file_refuses_its_input_as_output(profiles, tmp_path):
    with pytest.raises(InputError, match="is the input"):
        edit_file(profiles / "a.h5", profiles / "a.h5", [Smooth(0.2)], force=True)


def test_composing_edited_profiles_adds_what_was_measured(profiles, tmp_path):
    """An edit that leaves K as it was (a smoothing far shorter than a row) leaves the
    covariance too: composing the edited profiles gives what composing the originals
    gives, eq. 5 of the summed measured covariances (the y axis nobody wiggled stays at
    K_max; before, it was rebuilt as sigma_min^2 per profile and softened to 885 N/m)."""
    from wiggle.authoring.compose import compose_files

    for name in ("a", "b"):
        edit_file(profiles / f"{name}.h5", tmp_path / f"{name}_s.h5", [Smooth(0.001)])
    before = compose_files([profiles / "a.h5", profiles / "b.h5"], tmp_path / "before.h5")
    after = compose_files([tmp_path / "a_s.h5", tmp_path / "b_s.h5"], tmp_path / "after.h5")
    a, b = read_profile(profiles / "a.h5"), read_profile(profiles / "b.h5")
    want = eq5(a.covariance + b.covariance)
    got_before = read_profile(tmp_path / "before.h5")
    got_after = read_profile(tmp_path / "after.h5")
    valid = got_before.valid
    np.testing.assert_allclose(got_before.stiffness[valid], want[valid], atol=1e-6)
    np.testing.assert_allclose(got_after.stiffness[valid], got_before.stiffness[valid], atol=1e-6)
    assert before is not None and after is not None
