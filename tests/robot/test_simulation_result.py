"""The ``wiggle-simulation`` result file read back with h5py, and drawn by ``plot simulation``."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("matplotlib")

from test_simulate import constant

from wiggle.errors import InputError
from wiggle.files.simulation_result import CASE_DATASETS, read_simulation_result
from wiggle.simulation import SimulateOptions, simulate


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sim")
    path = constant(tmp / "p.h5", np.diag([300.0, 600.0, 900.0]), seconds=3.0)
    options = SimulateOptions(friction="both", probe_at_s=(0.5,))
    r = simulate(path, options, output=tmp / "sim.h5")
    return r, tmp / "sim.h5"


def test_every_value_is_in_the_file_with_its_units(result):
    r, path = result
    with h5py.File(path, "r") as f:
        assert f.attrs["format"] == "wiggle-simulation" and f.attrs["ok"] == r.ok
        for case in r.cases:
            g = f["friction_on" if case.friction else "friction_off"]
            assert set(g) == set(CASE_DATASETS)
            for name in g:
                assert g[name].attrs["units"] == CASE_DATASETS[name][1]
            p = case.probes[0]
            np.testing.assert_array_equal(g["stiffness_frozen"][0], p.frozen)
            np.testing.assert_array_equal(g["ratio_playing"][0], p.playing_ratio)
            np.testing.assert_array_equal(g["trace_tau"][()], case.trace["tau"])
    back = read_simulation_result(path)
    assert set(back.cases) == {"friction_off", "friction_on"}
    assert back.attrs["damping"]["damping_ratio"] == 1.0


def test_reader_refuses_other_files(result, tmp_path):
    _, path = result
    with pytest.raises(InputError, match="expected wiggle-simulation"):
        read_simulation_result(path.parent / "p.h5")
    with h5py.File(tmp_path / "x.h5", "w") as f:
        f.attrs["format"] = "wiggle-simulation"
        f.attrs["format_version"] = 1
        f.create_group("friction_off")
    with pytest.raises(InputError, match="dataset /friction_off/probe_time: missing"):
        read_simulation_result(tmp_path / "x.h5")


def test_plot_simulation_writes_the_picture(result, wiggle, tmp_path):
    _, path = result
    res = wiggle("plot", "simulation", path, "-o", tmp_path / "s.png")
    assert res.returncode == 0, res.stderr
    data = (tmp_path / "s.png").read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert int.from_bytes(data[16:20], "big") == 1000 and int.from_bytes(data[20:24], "big") == 400
    res = wiggle("plot", "simulation", path, "-o", tmp_path / "s.png")
    assert res.returncode == 1 and "already exists" in res.stderr


def test_simulate_viewer_recording(tmp_path):
    """``simulate --viewer FILE.rrd``: the arm at 30 Hz, and at each probe time the commanded
    and realised ellipsoids at the tool (semi-axes F / k along K's axes) with the pushes."""
    pytest.importorskip("rerun")
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "viewer"))
    from test_viewer import read_rrd

    k = np.diag([300.0, 600.0, 900.0])
    path = constant(tmp_path / "p.h5", k, seconds=2.0)
    r = simulate(
        path,
        SimulateOptions(friction="off", playing=False, probe_at_s=(1.0,)),
        viewer=tmp_path / "run.rrd",
    )
    rows = read_rrd(tmp_path / "run.rrd")
    links = [w for w, _ in rows["/world/robot/links"] if w is not None]
    assert 0.9 * 30 * 2.0 <= len(links) <= 1.1 * 30 * 2.0 + 2
    ((when, cols),) = [row for row in rows["/world/probe/commanded"] if row[0] is not None]
    assert when == pytest.approx(1.0, abs=0.011)
    half = sorted(np.array(cols["Ellipsoids3D:half_sizes"][0]))
    np.testing.assert_allclose(half, sorted(60.0 / np.diag(k)), rtol=1e-6)
    ((_, real),) = [row for row in rows["/world/probe/realised"] if row[0] is not None]
    realised = sorted(60.0 / np.linalg.eigvalsh(r.frictionless.probes[0].frozen))
    np.testing.assert_allclose(sorted(real["Ellipsoids3D:half_sizes"][0]), realised, rtol=1e-6)


def test_simulate_viewer_web_serves_on_loopback_until_done(tmp_path):
    """``simulate --viewer web``: the run served on 127.0.0.1 while the caller holds it, the
    server and its ports gone when it returns."""
    pytest.importorskip("rerun")
    import re
    import socket

    from wiggle.simulation import view_result

    path = constant(tmp_path / "p.h5", np.diag([300.0, 600.0, 900.0]), seconds=1.0)
    options = SimulateOptions(friction="off", playing=False, probe_at_s=(0.5,))
    result = simulate(path, options)
    urls, seen = [], []

    def up(port: int) -> bool:
        with socket.socket() as s:
            s.settimeout(0.5)
            return s.connect_ex(("127.0.0.1", port)) == 0

    def ports() -> tuple[int, int]:
        m = re.match(r"http://127\.0\.0\.1:(\d+)/\?url=rerun\+http://127\.0\.0\.1:(\d+)/", urls[0])
        assert m, urls
        return int(m.group(1)), int(m.group(2))

    view_result(
        result,
        "web",
        options,
        on_url=urls.append,
        keep_serving=lambda: seen.append(all(up(p) for p in ports())),
    )
    assert seen == [True]
    assert not any(up(p) for p in ports())


def test_picture_is_a_png_of_the_arm(tmp_path):
    """``--picture``: MuJoCo's offscreen renderer (EGL without a display), written as PNG."""
    import zlib

    path = constant(tmp_path / "p.h5", np.diag([300.0, 600.0, 900.0]), seconds=1.0)
    out = tmp_path / "arm.png"
    r = simulate(
        path, SimulateOptions(friction="off", playing=False, probe_at_s=(0.5,)), picture=out
    )
    assert r.picture == out
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    w, h = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    assert (w, h) == (960, 720)
    idat = data.index(b"IDAT")
    length = int.from_bytes(data[idat - 4 : idat], "big")
    rows = np.frombuffer(zlib.decompress(data[idat + 4 : idat + 4 + length]), np.uint8)
    pixels = rows.reshape(h, 1 + 3 * w)[:, 1:].reshape(h, w, 3)
    assert pixels.std() > 20  # a scene, not a blank frame
    # The arm (light grey) and the blue commanded ellipsoid are both there.
    assert (pixels[..., 2] > pixels[..., 0] + 40).sum() > 500
    with pytest.raises(InputError, match=r"give a \.png name"):
        simulate(
            path,
            SimulateOptions(friction="off", playing=False, probe_at_s=(0.5,)),
            picture=tmp_path / "a.jpg",
        )
