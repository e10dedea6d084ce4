"""wiggle.compute.compute_profile: datasets against an independent computation, chunking,
parameters, atomic output."""

from __future__ import annotations

import os

import h5py
import numpy as np
import pytest
from conftest import make_samples, method_args, ref_stiffness, wiggle_session_csv, write_csv
from scipy.spatial.transform import Rotation

from wiggle.compute import compute_profile
from wiggle.errors import InputError, OutputExistsError
from wiggle.files.parameters import load_params
from wiggle.files.session import (
    Session,
    SessionInfo,
    SessionWriter,
    events_from_buttons,
    write_session,
)
from wiggle.params import Params

DATASETS = ("t", "position", "stiffness", "axes", "rotation", "valid", "haptic_stiffness")


def read_datasets(path):
    with h5py.File(path, "r") as f:
        return {name: f[name][()] for name in DATASETS}


def k_s_by_hand(k, kmin=100.0, kmax=1000.0, fmin=0.2, fmax=0.8, xhd=0.05):
    gamma, q = np.linalg.eigh(k)
    ks = fmin / xhd + (fmax / xhd - fmin / xhd) * (gamma - kmin) / (kmax - kmin)
    return q @ np.diag(ks) @ q.T


def test_profile_datasets_match_independent_computation(tmp_path):
    n = 420
    csv = wiggle_session_csv(tmp_path / "s.csv", n=n, seed=4)
    out = tmp_path / "p.h5"
    summary = compute_profile(csv, out)
    d = read_datasets(out)
    raw = np.loadtxt(csv, delimiter=",", comments="#", skiprows=2)
    t, marker, ee = raw[:, 0], raw[:, 1:4], raw[:, 4:7]
    m = Params().method
    want_k = ref_stiffness(ee - marker, 100, *method_args(m))
    np.testing.assert_array_equal(d["t"], t)
    np.testing.assert_array_equal(d["position"], ee)
    np.testing.assert_allclose(d["stiffness"], want_k, rtol=0, atol=1e-8 * 1000)
    np.testing.assert_array_equal(d["valid"], np.arange(n) >= 99)
    for i in range(0, n, 37):
        np.testing.assert_allclose(
            d["haptic_stiffness"][i], k_s_by_hand(d["stiffness"][i]), atol=1e-9
        )
        r = Rotation.from_quat(d["rotation"][i]).as_matrix()  # (x, y, z, w)
        assert np.linalg.det(r) == pytest.approx(1.0)
        # K = R diag(gamma(axes)) R^T
        c = d["axes"][i]
        gamma = 1000.0 - 900.0 * (np.clip(c, 0.0707, 0.3) - 0.0707) / (0.3 - 0.0707)
        np.testing.assert_allclose(r @ np.diag(gamma) @ r.T, d["stiffness"][i], atol=1e-6)
        assert c[0] >= c[1] >= c[2]
    assert summary.samples == n and summary.window_samples == 100
    assert summary.valid_share == pytest.approx((n - 99) / n)
    valid = d["valid"]
    diag = np.diagonal(want_k[valid], axis1=1, axis2=2)
    np.testing.assert_allclose(summary.diagonal_min_n_per_m, diag.min(axis=0), atol=1e-6)
    np.testing.assert_allclose(summary.diagonal_max_n_per_m, diag.max(axis=0), atol=1e-6)
    gammas = np.linalg.eigvalsh(want_k[valid])
    assert summary.principal_min_n_per_m == pytest.approx(gammas.min(), abs=1e-6)
    assert summary.principal_max_n_per_m == pytest.approx(gammas.max(), abs=1e-6)
    assert summary.duration_s == pytest.approx(t[-1] - t[0])


@pytest.mark.parametrize("source", ["csv", "h5"])
@pytest.mark.parametrize("chunk", [100, 250, 301])
def test_chunked_equals_unchunked(tmp_path, source, chunk):
    n = 1037
    if source == "csv":
        src = wiggle_session_csv(tmp_path / "s.csv", n=n, seed=2)
    else:
        src = tmp_path / "s.h5"
        samples = make_samples(n=n, seed=2)
        write_session(src, Session(samples, SessionInfo(rate_hz=100.0)), Params())
    whole, parts = tmp_path / "whole.h5", tmp_path / "parts.h5"
    seen = []
    compute_profile(src, whole, chunk_samples=1 << 20)
    compute_profile(src, parts, chunk_samples=chunk, progress=lambda a, b: seen.append((a, b)))
    a, b = read_datasets(whole), read_datasets(parts)
    for name in DATASETS:
        assert a[name].shape == b[name].shape, name
        if a[name].dtype == bool:
            np.testing.assert_array_equal(a[name], b[name], err_msg=name)
        else:
            np.testing.assert_allclose(b[name], a[name], rtol=1e-12, atol=1e-12, err_msg=name)
    step = max(1, chunk // 100) * 100
    assert seen[-1] == (n, n)
    assert [s[0] for s in seen] == [min(k + step, n) for k in range(0, n, step)]


def test_session_input_uses_stored_params_and_trials(tmp_path):
    params = Params().with_method(sigma_min_m=0.05, window_s=0.5)
    samples = make_samples(n=200)
    events = events_from_buttons(samples.t, samples.buttons)
    src = tmp_path / "s.h5"
    write_session(src, Session(samples, SessionInfo(rate_hz=100.0), events), params)
    out = tmp_path / "p.h5"
    summary = compute_profile(src, out)  # no params: the session's own
    assert summary.window_samples == 50
    assert summary.params.method.sigma_min_m == 0.05
    d = read_datasets(out)
    want = ref_stiffness(samples.ee - samples.marker, 50, *method_args(params.method))
    np.testing.assert_allclose(d["stiffness"], want, atol=1e-5)
    assert summary.trials == 2
    with h5py.File(out, "r") as f:
        assert f.attrs["window_samples"] == 50
        assert list(f["trials/t_end"][()]) == [samples.t[200 // 3], samples.t[2 * 200 // 3]]


def test_params_argument_overrides_stored(tmp_path):
    samples = make_samples(n=200)
    src = tmp_path / "s.h5"
    write_session(src, Session(samples, SessionInfo(rate_hz=100.0)), Params())
    study = load_params(
        os.path.join(os.path.dirname(__file__), "..", "profiles", "study-icar2021.toml")
    )
    out = tmp_path / "p.h5"
    compute_profile(src, out, params=study)
    d = read_datasets(out)
    want = ref_stiffness(samples.ee - samples.marker, 100, 0.08, 0.5, 100.0, 1000.0)
    np.testing.assert_allclose(d["stiffness"], want, atol=1e-5)


def test_trajectory_gives_position(tmp_path):
    csv = wiggle_session_csv(tmp_path / "s.csv", n=150)
    traj = write_csv(tmp_path / "traj.csv", "t,x,y,z", [[0.0, 0, 0, 0], [1.0, 1.0, -1.0, 2.0]])
    from wiggle.files.csv_import import load_trajectory

    out = tmp_path / "p.h5"
    summary = compute_profile(csv, out, trajectory=load_trajectory(traj))
    d = read_datasets(out)
    tt = np.clip(d["t"], 0, 1)
    np.testing.assert_allclose(d["position"], np.column_stack([tt, -tt, 2 * tt]), atol=1e-12)
    assert any("trajectory spans" in w for w in summary.warnings)  # session runs to 1.49 s


def test_rate_mismatch_warns_and_window_follows_data(tmp_path):
    n = 120
    rng = np.random.default_rng(0)
    t = np.arange(n) / 50.0  # 50 Hz data, parameters say 100 Hz
    d = rng.normal(scale=0.01, size=(n, 3))
    csv = write_csv(tmp_path / "s.csv", "t,dev_x,dev_y,dev_z", np.column_stack([t, d]))
    summary = compute_profile(csv, tmp_path / "p.h5")
    assert summary.window_samples == 50
    assert summary.rate_hz == pytest.approx(50.0)
    assert any("50 Hz" in w for w in summary.warnings)


def test_window_too_short_at_data_rate(tmp_path):
    t = np.arange(10) / 2.0  # 2 Hz: a 1 s window holds 2 samples
    csv = write_csv(
        tmp_path / "s.csv", "t,dev_x,dev_y,dev_z", np.column_stack([t, np.zeros((10, 3))])
    )
    with pytest.raises(InputError) as exc:
        compute_profile(csv, tmp_path / "p.h5")
    assert "3" in str(exc.value) and str(csv) in str(exc.value)
    assert not (tmp_path / "p.h5").exists()


def test_fewer_samples_than_a_window(tmp_path):
    csv = wiggle_session_csv(tmp_path / "s.csv", n=99)
    with pytest.raises(InputError, match="fewer than one window"):
        compute_profile(csv, tmp_path / "p.h5")
    assert sorted(os.listdir(tmp_path)) == ["s.csv"]


def test_exactly_one_window(tmp_path):
    csv = wiggle_session_csv(tmp_path / "s.csv", n=100)
    summary = compute_profile(csv, tmp_path / "p.h5")
    assert summary.valid_share == pytest.approx(0.01)
    assert read_datasets(tmp_path / "p.h5")["valid"].tolist() == [False] * 99 + [True]


def test_existing_output_not_overwritten_without_force(tmp_path):
    csv = wiggle_session_csv(tmp_path / "s.csv", n=150)
    out = tmp_path / "p.h5"
    out.write_bytes(b"precious")
    with pytest.raises(OutputExistsError):
        compute_profile(csv, out)
    assert out.read_bytes() == b"precious"
    compute_profile(csv, out, force=True)
    assert read_datasets(out)["t"].shape == (150,)
    assert sorted(os.listdir(tmp_path)) == ["p.h5", "s.csv"]


def test_failure_while_writing_leaves_nothing(tmp_path):
    """A bad value found mid-way (after the temporary output exists) removes the temporary."""
    samples = make_samples(n=600)
    src_dir, out_dir = tmp_path / "in", tmp_path / "out"
    src_dir.mkdir()
    out_dir.mkdir()
    src = src_dir / "s.h5"
    write_session(src, Session(samples, SessionInfo(rate_hz=100.0)), Params())
    with h5py.File(src, "r+") as f:
        row = f["samples/marker"][450]
        row[1] = np.nan
        f["samples/marker"][450] = row
    with pytest.raises(InputError) as exc:
        compute_profile(src, out_dir / "p.h5", chunk_samples=200)
    assert "row 450" in str(exc.value) and "/samples/marker" in str(exc.value)
    assert os.listdir(out_dir) == []


def test_incomplete_session_warns(tmp_path):
    src = tmp_path / "s.h5"
    w = SessionWriter(src, SessionInfo(rate_hz=100.0), Params())
    w.append(make_samples(n=150))
    w.close(complete=False)
    summary = compute_profile(src, tmp_path / "p.h5")
    assert any("complete" in w for w in summary.warnings)
    assert summary.samples == 150


def test_output_directory_missing(tmp_path):
    csv = wiggle_session_csv(tmp_path / "s.csv", n=150)
    with pytest.raises(InputError):
        compute_profile(csv, tmp_path / "nope" / "p.h5")


def test_output_mode_is_that_of_a_normal_file(tmp_path):
    """Regression: outputs were renamed from a mkstemp file and so stayed mode 0600."""
    csv = wiggle_session_csv(tmp_path / "s.csv", n=150)
    out = tmp_path / "p.h5"
    compute_profile(csv, out)
    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    assert oct(out.stat().st_mode & 0o777) == oct(plain.stat().st_mode & 0o777)


@pytest.mark.parametrize("cpus", [2, 8])
@pytest.mark.parametrize("chunk", [300, 1 << 16, 1 << 20])
def test_kernel_threads_and_pieces_follow_the_rule(tmp_path, monkeypatch, cpus, chunk):
    """The kernel gets the CPUs less one, at most one thread per 32k-row piece of the
    chunk (the rule from before pieces depended on threads), and pieces of 16k rows on one
    thread, 32k on several: the rule written out here, beside what compute asks for."""
    import wiggle.compute as compute_module

    seen = []
    real = compute_module.BatchKernel

    def spy(window, method, threads, *, piece_rows=None):
        seen.append((window, threads, piece_rows))
        return real(window, method, threads, piece_rows=piece_rows)

    monkeypatch.setattr(compute_module, "BatchKernel", spy)
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(cpus)))
    src = tmp_path / "s.h5"
    n = 70_000
    write_session(src, Session(make_samples(n=n, seed=4), SessionInfo(rate_hz=100.0)), Params())
    compute_profile(src, tmp_path / "p.h5", chunk_samples=chunk)
    window = 100  # 1 s at 100 Hz (the default parameters)
    wide = (1 << 15) // window * window
    unit = wide if chunk >= wide else window
    want_threads = max(1, min(cpus - 1, min(n, max(1, chunk // unit) * unit + window) >> 15))
    want_piece = ((1 << 14) if want_threads == 1 else (1 << 15)) // window * window
    assert seen == [(window, want_threads, want_piece)]


@pytest.mark.parametrize("failing", ["ProfileWriter", "BatchKernel"])
def test_a_failure_while_setting_up_leaves_no_thread_running(tmp_path, monkeypatch, failing):
    import threading
    import time

    import wiggle.compute as compute_module

    def fail(*args, **kwargs):
        raise RuntimeError("can't start new thread")

    monkeypatch.setattr(compute_module, failing, fail)
    src = tmp_path / "s.h5"
    write_session(src, Session(make_samples(n=5000, seed=1), SessionInfo(rate_hz=100.0)), Params())
    with pytest.raises(RuntimeError, match="can't start new thread"):
        compute_profile(src, tmp_path / "p.h5")
    ours = ("input-sha256", "profile-appends", "session-read-ahead")
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        alive = [t.name for t in threading.enumerate() if t.name in ours]
        if not alive:
            break
        time.sleep(0.01)
    assert alive == []
    assert list(tmp_path.iterdir()) == [src]
