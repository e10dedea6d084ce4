"""CSV replay as a device (``--source csv:PATH``): zero-order hold, buttons, both column sets."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import write_csv

from wiggle.devices.base import DeviceSample
from wiggle.devices.replay import CsvReplaySource
from wiggle.errors import InputError
from wiggle.files.csv_import import load_csv_session
from wiggle.params import TOUCH_FRAME, DeviceParams, Params


@pytest.fixture
def dev_csv(tmp_path):
    """10 Hz device rows starting at t = 12.5 s, with a button press on rows 3-4."""
    t = 12.5 + 0.1 * np.arange(8)
    dev = np.column_stack([np.arange(8) * 0.001, -np.arange(8) * 0.002, np.full(8, 0.003)])
    buttons = np.array([0, 0, 0, 1, 1, 0, 0, 0])
    return (
        write_csv(
            tmp_path / "dev.csv", "t,dev_x,dev_y,dev_z,buttons", np.column_stack([t, dev, buttons])
        ),
        dev,
        buttons,
    )


def test_protocol_surface(dev_csv):
    path, _, _ = dev_csv
    src = CsvReplaySource(path, Params())
    assert src.name == "csv:dev.csv" and src.clocked is True
    assert src.rows == 8 and src.duration_s == pytest.approx(0.7)
    info = src.device_info()
    assert info["model"] == "csv replay" and info["rows"] == 8 and info["columns"] == "device"
    src.start()
    src.send_force(np.array([0.1, 0.0, 0.0]))  # accepted, ignored
    src.observe(None)  # type: ignore[arg-type]
    src.stop()
    src.stop()


def test_zero_order_hold_rows_and_buttons(dev_csv):
    path, dev, buttons = dev_csv
    src = CsvReplaySource(path, Params())
    # loop time is measured from the file's first time stamp (12.5 s)
    for t, row in [
        (0.0, 0),
        (0.05, 0),
        (0.0999999999, 1),
        (0.1, 1),
        (0.19, 1),
        (0.3, 3),
        (0.41, 4),
    ]:
        s = src.read(t)
        assert isinstance(s, DeviceSample)
        np.testing.assert_array_equal(s.position, dev[row])
        assert s.buttons == buttons[row] and s.seq == row
        assert s.t_device == pytest.approx(12.5 + 0.1 * row)
    # before the start: the first row; after the end: the last row, held
    np.testing.assert_array_equal(src.read(-1.0).position, dev[0])
    np.testing.assert_array_equal(src.read(5.0).position, dev[-1])
    # returned arrays are copies: the caller cannot corrupt the replay
    src.read(0.0).position[:] = 99.0
    np.testing.assert_array_equal(src.read(0.0).position, dev[0])


def test_finished_after_the_last_row(dev_csv):
    path, _, _ = dev_csv
    src = CsvReplaySource(path, Params())
    assert not src.finished(0.0)
    assert not src.finished(0.7)  # the last row is still played
    assert src.finished(0.71)
    # a loop at the file's own rate plays every row exactly once
    seen = []
    k = 0
    while not src.finished(k * 0.1):
        seen.append(src.read(k * 0.1).seq)
        k += 1
    assert seen == list(range(8))


def test_loop_times_hit_rows_despite_rounding(tmp_path):
    """Rows at 1234.56 + k/100 s (text, rounded) and loop times k/100 pair up one to one."""
    n = 500
    t = np.round(1234.56 + np.arange(n) / 100.0, 6)
    dev = np.column_stack([np.arange(n) * 1e-4, np.zeros(n), np.zeros(n)])
    path = write_csv(tmp_path / "r.csv", "t,dev_x,dev_y,dev_z", np.column_stack([t, dev]))
    src = CsvReplaySource(path, Params())
    assert [src.read(k / 100.0).seq for k in range(n)] == list(range(n))
    assert src.read(0.0).buttons == 0  # no buttons column: never pressed


def test_marker_ee_column_set_derives_the_device_deviation(tmp_path):
    params = Params(device=DeviceParams("touch", 4.0))
    rng = np.random.default_rng(3)
    n = 20
    t = np.arange(n) * 0.01
    ee = np.column_stack([0.5 + 0.01 * t, np.full(n, -0.1), np.full(n, 0.3)])
    d_true = rng.normal(scale=0.01, size=(n, 3))
    marker = ee + 4.0 * d_true @ TOUCH_FRAME.T  # x_m = x + s R d
    path = write_csv(
        tmp_path / "base.csv",
        "t,marker_x,marker_y,marker_z,ee_x,ee_y,ee_z",
        np.column_stack([t, marker, ee]),
    )
    src = CsvReplaySource(path, params)
    assert src.device_info()["columns"] == "marker/ee"
    got = np.array([src.read(k * 0.01).position for k in range(n)])
    np.testing.assert_allclose(got, d_true, atol=1e-12)
    # exactly as compute's import derives it
    np.testing.assert_array_equal(got, load_csv_session(path, params).samples.device)
    np.testing.assert_allclose(src.ee_at(0.05), ee[5])


def test_millimetres(tmp_path):
    path = write_csv(
        tmp_path / "mm.csv", "t,dev_x,dev_y,dev_z", [[0.0, 10.0, -20.0, 5.0], [0.01, 0, 0, 0]]
    )
    src = CsvReplaySource(path, Params(), units="mm")
    np.testing.assert_allclose(src.read(0.0).position, [0.01, -0.02, 0.005])
    # read as metres, the import's millimetre warning is passed on
    assert any("millimetres" in w for w in CsvReplaySource(path, Params()).warnings)


@pytest.mark.parametrize(
    "header,rows",
    [
        ("t,dev_x,dev_y", [[0, 0, 0]]),
        ("t,dev_x,dev_y,dev_z", [[0, 0, 0, 0], [0, 1, 1, 1]]),
        ("t,dev_x,dev_y,dev_z,buttons", [[0, 0, 0, 0, 0.5]]),
    ],
)
def test_bad_files_fail_like_the_import(tmp_path, header, rows):
    path = write_csv(tmp_path / "bad.csv", header, rows)
    with pytest.raises(InputError) as expected:
        load_csv_session(path, Params())
    with pytest.raises(InputError) as got:
        CsvReplaySource(path, Params())
    assert str(got.value) == str(expected.value)


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        CsvReplaySource(tmp_path / "nope.csv", Params())
