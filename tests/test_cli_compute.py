"""``wiggle compute`` through the real console script: Fig. 3, warnings, overwriting."""

from __future__ import annotations

import os

import h5py
import numpy as np
import pytest
from conftest import FIG3_CSV, REPO, fig3_sigma, make_samples, write_csv

from wiggle.files.session import Session, SessionInfo, SessionWriter, write_session
from wiggle.params import Params


@pytest.fixture(scope="module")
def fig3_profile(tmp_path_factory, wiggle):
    out = tmp_path_factory.mktemp("fig3") / "fig3.h5"
    res = wiggle("compute", FIG3_CSV, "-o", out)
    assert res.returncode == 0, res.stderr
    with h5py.File(out, "r") as f:
        data = {k: f[k][()] for k in ("t", "stiffness", "valid", "axes")}
        data["attrs"] = dict(f.attrs)
    data["stdout"] = res.stdout
    data["stderr"] = res.stderr
    return data


def test_fig3_file_and_warm_up(fig3_profile):
    t, valid = fig3_profile["t"], fig3_profile["valid"]
    assert len(t) == 1000
    assert fig3_profile["attrs"]["format"] == "wiggle-profile"
    assert int(fig3_profile["attrs"]["window_samples"]) == 100
    assert not valid[:99].any() and valid[99:].all()
    assert fig3_profile["stderr"].strip() == ""  # no warnings for a clean metre CSV
    assert "1000" in fig3_profile["stdout"]  # samples in the summary


def test_fig3_stiff_before_the_wiggle(fig3_profile):
    t, k = fig3_profile["t"], fig3_profile["stiffness"]
    before = t < 4.5 - 1e-9
    np.testing.assert_allclose(
        k[before], np.broadcast_to(1000.0 * np.eye(3), (before.sum(), 3, 3)), atol=1e-9
    )
    # the sample at 4.5 s itself: p_x = A sin(0) = 0, the window still holds only noise
    i45 = int(np.argmin(np.abs(t - 4.5)))
    assert k[i45, 0, 0] == pytest.approx(1000.0, abs=1e-9)


def test_fig3_decreasing_during_the_first_window(fig3_profile):
    """From 4.5 s the window fills with the sinusoid and K_xx falls from 1000 to 600 N/m.

    Not strictly monotone: while the window holds just over half a period (4.90-4.99 s) the
    samples near zero lower the window variance a little, so K_xx rises by a few N/m there
    (a property of eq. 2, checked against np.cov in test_stiffness)."""
    t, k = fig3_profile["t"], fig3_profile["stiffness"]
    span = (t >= 4.5 - 1e-9) & (t <= 5.49 + 1e-9)
    kxx = k[span, 0, 0]
    assert len(kxx) == 100
    assert kxx[0] == pytest.approx(1000.0)
    assert kxx[-1] == pytest.approx(600.0, abs=0.5)
    assert np.all((kxx >= 600.0 - 0.5) & (kxx <= 1000.0 + 1e-9))
    assert np.polyfit(t[span], kxx, 1)[0] < -300.0  # falls, about 400 N/m over the second
    assert np.all(kxx[t[span] >= 4.75 - 1e-9] < 1000.0)  # sigma passes sigma_min at ~4.73 s
    late = t[span] >= 5.0 - 1e-9
    assert np.all(np.diff(kxx[late]) <= 1e-9)  # monotone over the last half period
    assert np.sum(np.diff(kxx) < -1e-6) > 50


def test_fig3_flat_at_600_after_one_period(fig3_profile):
    t, k, axes = fig3_profile["t"], fig3_profile["stiffness"], fig3_profile["axes"]
    flat = t >= 5.49 - 1e-9
    assert flat.sum() == 451
    np.testing.assert_allclose(k[flat, 0, 0], 600.0, atol=0.5)
    np.testing.assert_allclose(axes[flat, 0], fig3_sigma(), atol=2e-4)


def test_fig3_y_and_z_stay_at_k_max(fig3_profile):
    k = fig3_profile["stiffness"]
    np.testing.assert_allclose(k[:, 1, 1], 1000.0, atol=1e-6)
    np.testing.assert_allclose(k[:, 2, 2], 1000.0, atol=1e-6)
    flat = fig3_profile["t"] >= 5.49 - 1e-9  # the window holds no noise any more
    np.testing.assert_allclose(k[flat][:, [0, 0, 1], [1, 2, 2]], 0.0, atol=1e-6)


def test_existing_output_needs_force(tmp_path, wiggle):
    csv = write_csv(
        tmp_path / "s.csv",
        "t,dev_x,dev_y,dev_z",
        np.column_stack(
            [np.arange(120) / 100, np.random.default_rng(0).normal(scale=0.01, size=(120, 3))]
        ),
    )
    out = tmp_path / "p.h5"
    out.write_bytes(b"do not touch")
    res = wiggle("compute", csv, "-o", out)
    assert res.returncode == 1
    assert res.stderr.startswith("error: ") and "--force" in res.stderr and str(out) in res.stderr
    assert out.read_bytes() == b"do not touch"
    res = wiggle("compute", csv, "-o", out, "--force")
    assert res.returncode == 0, res.stderr
    with h5py.File(out, "r") as f:
        assert f.attrs["format"] == "wiggle-profile" and f["t"].shape == (120,)
    assert sorted(os.listdir(tmp_path)) == ["p.h5", "s.csv"]  # no temporary left


def test_mm_looking_csv_warns_and_units_mm_silences(tmp_path, wiggle):
    rng = np.random.default_rng(1)
    d_mm = rng.normal(scale=20.0, size=(150, 3))
    csv = write_csv(
        tmp_path / "mm.csv", "t,dev_x,dev_y,dev_z", np.column_stack([np.arange(150) / 100, d_mm])
    )
    res = wiggle("compute", csv, "-o", tmp_path / "a.h5")
    assert res.returncode == 0, res.stderr
    warnings = [line for line in res.stderr.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1 and "--units mm" in warnings[0] and "mm.csv" in warnings[0]
    res = wiggle("compute", csv, "-o", tmp_path / "b.h5", "--units", "mm")
    assert res.returncode == 0, res.stderr
    assert "warning" not in res.stderr
    with h5py.File(tmp_path / "b.h5", "r") as f:
        k = f["stiffness"][()]
    # 20 mm std on the device, scale 8.485 -> 0.17 m wiggles: in the interpolation range
    assert 100.0 < np.linalg.eigvalsh(k[-1]).min() < 1000.0


def test_params_option_and_session_input(tmp_path, wiggle):
    src = tmp_path / "s.h5"
    write_session(src, Session(make_samples(n=200), SessionInfo(rate_hz=100.0)), Params())
    out = tmp_path / "p.h5"
    res = wiggle("compute", src, "-o", out, "--params", REPO / "profiles" / "study-icar2021.toml")
    assert res.returncode == 0, res.stderr
    assert "preset study-icar2021" in res.stdout  # by name, not its installed path
    with h5py.File(out, "r") as f:
        import json

        stored = json.loads(f.attrs["params"])
    assert stored["method"]["sigma_min_m"] == 0.08 and stored["method"]["sigma_max_m"] == 0.5


def test_incomplete_session_warns(tmp_path, wiggle):
    src = tmp_path / "s.h5"
    w = SessionWriter(src, SessionInfo(rate_hz=100.0), Params())
    w.append(make_samples(n=150))
    w.close(complete=False)
    res = wiggle("compute", src, "-o", tmp_path / "p.h5")
    assert res.returncode == 0, res.stderr
    lines = [line for line in res.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("warning:") and "complete" in lines[0]


def test_version(wiggle):
    import wiggle as lib

    res = wiggle("--version")
    assert res.returncode == 0 and res.stdout.strip() == f"wiggle {lib.__version__}"
