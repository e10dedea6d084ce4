"""The viewer's processes: none outlives a command, no display is one line at once, never a
hang. Real processes, real loopback ports."""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_one_line_error, write_csv

pytest.importorskip("rerun")

WIGGLE = str(Path(sys.executable).parent / "wiggle")


def rerun_processes() -> set[int]:
    """PIDs of running ``rerun`` binaries (the SDK's), from /proc."""
    from wiggle.viewer.process import rerun_binary

    exe = os.path.realpath(rerun_binary())
    pids = set()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            if os.path.realpath(entry / "exe") == exe:
                pids.add(int(entry.name))
        except OSError:
            continue
    return pids


def listening(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.5)
        return s.connect_ex(("127.0.0.1", port)) == 0


@pytest.fixture(scope="module")
def profile(tmp_path_factory):
    from wiggle.compute import compute_profile

    d = tmp_path_factory.mktemp("processes")
    t = np.arange(300) / 100.0
    write_csv(
        d / "s.csv",
        "t,marker_x,marker_y,marker_z,ee_x,ee_y,ee_z",
        np.column_stack([t, 0.1 * np.sin(6 * t), np.zeros((300, 5))]),
    )
    compute_profile(d / "s.csv", d / "p.h5")
    return d / "p.h5"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("command", ["record", "view"])
def test_the_web_viewer_s_server_ends_with_the_command(command, profile, tmp_path):
    before = rerun_processes()
    args = (
        ["record", "-o", tmp_path / "s.h5", "--fast", "--duration", "2", "--viewer", "web"]
        if command == "record"
        else ["view", profile, "--web"]
    )
    # Without a terminal nobody can press Enter: the server stops when the command is done.
    res = subprocess.run(
        [WIGGLE, *map(str, args)],
        capture_output=True,
        text=True,
        timeout=120,
        stdin=subprocess.DEVNULL,
    )
    assert res.returncode == 0, res.stderr
    url = re.search(r"web viewer: (http://127\.0\.0\.1:(\d+)/\?url=\S+:(\d+)/proxy)", res.stdout)
    assert url, res.stdout
    web, grpc = int(url.group(2)), int(url.group(3))
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and (rerun_processes() - before or listening(grpc)):
        time.sleep(0.2)
    assert not rerun_processes() - before, "a rerun process outlived the command"
    assert not listening(web) and not listening(grpc)


@pytest.mark.parametrize("command", ["record", "view"])
def test_no_display_is_one_line_at_once(command, profile, tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    session = tmp_path / "s.h5"
    args = (
        ["record", "-o", session, "--fast", "--duration", "30", "--viewer", "spawn"]
        if command == "record"
        else ["view", profile]
    )
    started = time.monotonic()
    res = subprocess.run(
        [WIGGLE, *map(str, args)], capture_output=True, text=True, env=env, timeout=60
    )
    assert time.monotonic() - started < 20  # at once: not the 30 s recording, not a hang
    assert_one_line_error(res, "no display", "web")
    assert not session.exists()  # nothing recorded without the view asked for


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_an_aborted_recording_leaves_no_web_server():
    """A recording that fails or is interrupted aborts its viewer (the viewer's process is
    killed); the web server that process started, in a session of its own, goes too."""
    from wiggle.viewer.live import LiveViewer
    from wiggle.viewer.scene import ViewGeometry

    before = rerun_processes()
    viewer = LiveViewer(
        "web", None, None, ViewGeometry(np.zeros(3), np.ones(3), -np.eye(3)[0]), 0.5
    )
    assert rerun_processes() - before  # serving
    viewer.abort()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and rerun_processes() - before:
        time.sleep(0.2)
    assert not rerun_processes() - before
