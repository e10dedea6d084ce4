"""``wiggle record`` end to end, as a user runs it: real processes, signals, sockets, files."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from wiggle.files.session import SessionReader, read_session

ROOT = Path(__file__).resolve().parent.parent
WIGGLE = str(Path(sys.executable).parent / "wiggle")
FIG3 = ROOT / "profiles" / "examples" / "fig3.csv"


def _count(path: Path) -> int:
    """Samples visible to a concurrent (SWMR) reader, 0 while the file is not there yet."""
    try:
        with h5py.File(path, "r", libver="latest", swmr=True) as f:
            return min(f["samples"][k].shape[0] for k in ("t", "marker", "ee"))
    except (OSError, KeyError):
        return 0


def _wait_for(cond, timeout: float = 30.0, step: float = 0.05) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return
        time.sleep(step)
    raise AssertionError("condition not met in time")


def _start_record(tmp_path: Path, *args: str) -> tuple[subprocess.Popen, Path]:
    out = tmp_path / "s.h5"
    proc = subprocess.Popen(
        [WIGGLE, "record", "-o", str(out), "--duration", "60", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
    )
    return proc, out


def test_kill_9_loses_at_most_the_last_second(tmp_path):
    proc, out = _start_record(tmp_path)
    try:
        _wait_for(lambda: _count(out) >= 150)
        time.sleep(1.3)
        seen = _count(out)
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        proc.kill()
    assert seen >= 200
    # Everything a reader could see before the kill is still there, and the file opens with
    # the tool's own commands.
    with SessionReader(out) as r:
        assert not r.info.complete
        assert len(r) >= seen
        t = r.read(0, len(r)).t
    np.testing.assert_allclose(np.diff(t), 0.01, atol=1e-12)
    res = subprocess.run([WIGGLE, "inspect", str(out)], capture_output=True, text=True)
    assert res.returncode == 0 and "not closed cleanly" in res.stdout + res.stderr
    res = subprocess.run(
        [WIGGLE, "compute", str(out), "-o", str(tmp_path / "p.h5")], capture_output=True, text=True
    )
    assert res.returncode == 0, res.stderr


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_ctrl_c_and_sigterm_close_cleanly(tmp_path, sig):
    proc, out = _start_record(tmp_path)
    try:
        _wait_for(lambda: _count(out) >= 100)
        proc.send_signal(sig)
        stdout, stderr = proc.communicate(timeout=20)
    finally:
        proc.kill()
    assert proc.returncode == 0, stderr
    assert ("Ctrl-C" if sig == signal.SIGINT else "SIGTERM") in stdout
    s = read_session(out)
    assert s.info.complete and len(s) >= 100


def test_existing_session_is_not_overwritten(tmp_path):
    out = tmp_path / "s.h5"
    out.write_bytes(b"precious")
    res = subprocess.run(
        [WIGGLE, "record", "-o", str(out), "--fast", "--duration", "1"],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 1 and "--force" in res.stderr
    assert out.read_bytes() == b"precious"
    res = subprocess.run(
        [WIGGLE, "record", "-o", str(out), "--fast", "--duration", "1", "--force"],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stderr
    assert len(read_session(out)) == 101


def test_csv_replay_reproduces_compute_on_the_csv(tmp_path):
    out = tmp_path / "s.h5"
    res = subprocess.run(
        [WIGGLE, "record", "-o", str(out), "--source", f"csv:{FIG3}", "--fast"],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stderr
    direct = tmp_path / "direct.h5"
    assert (
        subprocess.run(
            [WIGGLE, "compute", str(FIG3), "-o", str(direct)], capture_output=True
        ).returncode
        == 0
    )
    with h5py.File(out, "r") as s, h5py.File(direct, "r") as p:
        live = s["samples/stiffness"][()]
        ref = p["stiffness"][()]
    assert live.shape == ref.shape == (1000, 3, 3)
    assert np.abs(live - ref).max() < 1e-9 * 1000
    assert abs(live[-1, 0, 0] - 600.0) < 0.5


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_udp_device_that_disappears_stops_with_session_kept(tmp_path):
    port = _free_udp_port()
    proc, out = _start_record(tmp_path, "--source", f"udp:127.0.0.1:{port}")
    sender = subprocess.run(
        [
            sys.executable,
            str(ROOT / "examples" / "udp_device.py"),
            "--port",
            str(port),
            "--sine",
            "0.02:1.5",
            "--rate",
            "200",
            "--duration",
            "3",  # the recorder's start-up (imports) takes a good part of a second
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    try:
        _, stderr = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert sender.returncode == 0, sender.stdout + sender.stderr
    assert proc.returncode == 1
    lines = [ln for ln in stderr.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and "device lost" in lines[0] and "no packet" in lines[0]
    s = read_session(out)
    assert s.info.complete and len(s) > 50
    assert s.info.source == f"udp://127.0.0.1:{port}"
    # the session ends at the last new packet: the rows that repeated it until the 1 s
    # timeout are not measurements and are not stored (the error says how many)
    t_fresh = float(lines[0].split("last new sample at t = ")[1].split(" s")[0])
    assert s.samples.t[-1] == pytest.approx(t_fresh, abs=5e-4)
    held = int(lines[0].split(" rows after it")[0].rsplit(" ", 1)[-1])
    assert 80 <= held <= 110  # ~1 s at 100 Hz
    # No held rows stored: the last row is a new sample, and no run of repeated rows comes
    # near the ~100 the timeout held (a short one is a tick that found no new packet on a
    # loaded machine, a gap of the sender's, not the device lost).
    new = np.any(np.diff(s.samples.device, axis=0) != 0, axis=1)
    assert new[-1]
    runs = np.diff(np.flatnonzero(np.concatenate([[True], new, [True]])))
    assert runs.max() <= 10, runs.max()
    # the sine on x reached the session: device deviation amplitude ~ 2 cm
    assert 0.015 < np.abs(s.samples.device[:, 0]).max() < 0.025
    # the last force the recorder sent restored toward zero (opposite to the deviation)
    moving = np.abs(s.samples.device[:, 0]) > 0.01
    assert np.all(np.sign(s.samples.force[moving, 0]) == -np.sign(s.samples.device[moving, 0]))


def test_demo_runs_the_whole_pipeline(tmp_path):
    env = {**os.environ, "COLUMNS": "200"}  # rich wraps tables to the terminal's width
    res = subprocess.run(
        # one reference of each DoF x plane condition: the whole pipeline, in seconds
        [WIGGLE, "demo", str(tmp_path / "demo"), "--trials", "4"],
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
    )
    assert res.returncode == 0, res.stderr
    s = read_session(tmp_path / "demo" / "session.h5")
    assert s.info.complete
    assert len(s.events) >= 8  # 4 trials, each a start and an end
    assert (tmp_path / "demo" / "profile.h5").exists()
    assert "per condition" in res.stdout and "1 DoF = 2 DoF" in res.stdout
    exported = tmp_path / "demo" / "profile-principal-1khz.csv"
    rows = np.loadtxt(exported, delimiter=",", skiprows=1)
    # t, x, y, z, the pose's quaternion, the principal frame (4) and stiffness, damping (3+3)
    assert exported.read_text().splitlines()[0].startswith("t,x,y,z,ee_qx,ee_qy,ee_qz,ee_qw,")
    assert rows.shape[1] == 18
    np.testing.assert_allclose(np.diff(rows[:, 0]), 0.001, atol=1e-9)  # 1 kHz
    assert "margin" in res.stdout
    # 5: a 1-DoF x and a 1-DoF z demonstration composed into a 2-DoF profile, scored
    from wiggle.files.profile import read_profile

    d = tmp_path / "demo"
    composed = read_profile(d / "composed-xz.profile.h5")
    x, z = read_session(d / "demo-x.h5"), read_session(d / "demo-z.h5")
    n = len(composed)
    assert n == min(len(x), len(z))
    window = composed.info.window_samples
    for i in (window - 1, n // 2, n - 1):
        sigma = sum(
            np.cov((s.samples.ee - s.samples.marker)[i - window + 1 : i + 1].T, bias=True)
            for s in (x, z)
        )
        np.testing.assert_allclose(composed.covariance[i], sigma, rtol=1e-9, atol=1e-14)
    assert [tr.reference for tr in composed.trials] == ["xz-2dof"]
    assert "5.4 score the composition" in res.stdout and "2 DoF" in res.stdout.split("5.4")[1]
    # The demo reaches a robot: its profile has a pose a Panda can take, flange down in
    # front of its base, and exports to every layout with what each layout's checks ask
    profile = read_profile(d / "profile.h5")
    from scipy.spatial.transform import Rotation

    tool_z = Rotation.from_quat(profile.orientation).as_matrix()[:, :, 2]
    np.testing.assert_allclose(tool_z @ [0.0, 0.0, -1.0], 1.0, atol=1e-9)
    assert 0.3 < profile.position[:, 0].min() and np.abs(profile.position[:, 1]).max() <= 0.15
    from wiggle.export import ExportOptions, export_profile

    for name, layout, extra in (
        ("wiggle", "wiggle", {"clamp": True}),
        ("icube", "icube", {"clamp": True}),
        ("mayr", "mayr", {"diagonal_only": True, "ramp_in_s": 1.0}),
        ("franka.bag", "franka", {"clamp": True, "diagonal_only": True, "isotropic": True}),
    ):
        fmt = "rosbag1" if name.endswith(".bag") else "rosbag2"
        result = export_profile(
            d / "profile.h5", tmp_path / name, ExportOptions(format=fmt, layout=layout, **extra)
        )
        assert result.report.ok, (name, [c.describe() for c in result.report.failed])


def test_fast_sim_without_an_end_is_a_usage_error(tmp_path):
    out = tmp_path / "s.h5"
    res = subprocess.run(
        [WIGGLE, "record", "-o", str(out), "--fast"], capture_output=True, text=True, timeout=60
    )
    assert res.returncode == 2, res
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ")
    assert "--duration" in lines[0] and "--references" in lines[0] and "--fast" in lines[0]
    assert not out.exists()
    # Either one ends it.
    ok = subprocess.run(
        [WIGGLE, "record", "-o", str(out), "--fast", "--duration", "2"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert ok.returncode == 0, ok.stderr
    assert len(read_session(out)) == 201
