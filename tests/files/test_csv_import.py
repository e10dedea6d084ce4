"""CSV import (DESIGN.md section 4): column sets, units, comments, buttons, device frames."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import write_csv

from wiggle.errors import InputError
from wiggle.files.csv_import import load_csv_session, load_trajectory, read_table
from wiggle.files.parameters import load_params
from wiggle.params import Params

E = np.eye(3)
TOUCH_R = np.column_stack([-E[1], E[2], -E[0]])  # x_d -> -y, y_d -> z, z_d -> -x (DESIGN 3)


def params_with_device(tmp_path, frame: str, scale: str = '"auto"') -> Params:
    f = tmp_path / "dev.toml"
    f.write_text(f"[device]\nframe = {frame}\nscale = {scale}\n")
    return load_params(f)


def base_rows(n=12, seed=0):
    rng = np.random.default_rng(seed)
    t = 0.01 * np.arange(n)
    marker = rng.normal(scale=0.1, size=(n, 3)) + np.array([0.5, 0.0, 0.4])
    ee = np.tile([0.5, 0.0, 0.4], (n, 1)) + rng.normal(scale=0.01, size=(n, 3))
    return t, marker, ee


def test_base_column_set(tmp_path):
    t, marker, ee = base_rows()
    f = write_csv(
        tmp_path / "s.csv",
        "t,marker_x,marker_y,marker_z,ee_x,ee_y,ee_z",
        np.column_stack([t, marker, ee]),
    )
    s = load_csv_session(f, Params())
    np.testing.assert_allclose(s.samples.t, t, rtol=0, atol=0)
    np.testing.assert_allclose(s.samples.marker, marker, rtol=1e-15)
    np.testing.assert_allclose(s.samples.ee, ee, rtol=1e-15)
    np.testing.assert_allclose(s.samples.perturbation, ee - marker, atol=1e-15)
    # the device deviation that would have produced the marker: d = R^T (x_m - x) / s
    np.testing.assert_allclose(s.samples.device, (marker - ee) / Params().device.scale, atol=1e-15)
    assert s.samples.buttons is None and len(s.events) == 0
    assert s.info.source == "csv:s.csv"
    assert s.info.rate_hz == pytest.approx(100.0)
    assert s.warnings == ()


def test_column_order_is_free(tmp_path):
    t, marker, ee = base_rows()
    f = write_csv(
        tmp_path / "s.csv",
        "ee_z, ee_y, ee_x, marker_z, marker_y, marker_x, t",
        np.column_stack([ee[:, ::-1], marker[:, ::-1], t]),
    )
    s = load_csv_session(f, Params())
    np.testing.assert_allclose(s.samples.marker, marker, rtol=1e-15)
    np.testing.assert_allclose(s.samples.ee, ee, rtol=1e-15)


@pytest.mark.parametrize(
    "frame", ['"identity"', '"touch"', "[0.0, 0.0, 0.29552020666133955, 0.955336489125606]"]
)
def test_device_column_set_maps_with_frame_and_scale(tmp_path, frame):
    rng = np.random.default_rng(1)
    n = 15
    t = 0.01 * np.arange(n)
    d = rng.normal(scale=0.02, size=(n, 3))
    f = write_csv(tmp_path / "d.csv", "t,dev_x,dev_y,dev_z", np.column_stack([t, d]))
    params = params_with_device(tmp_path, frame, "5.0")
    if frame == '"identity"':
        r = np.eye(3)
    elif frame == '"touch"':
        r = TOUCH_R
    else:  # 0.6 rad about z
        c, s_ = np.cos(0.6), np.sin(0.6)
        r = np.array([[c, -s_, 0], [s_, c, 0], [0, 0, 1]])
    s = load_csv_session(f, params)
    p_by_hand = np.array([-5.0 * r @ di for di in d])  # p = -s R d
    np.testing.assert_allclose(s.samples.perturbation, p_by_hand, atol=1e-14)
    np.testing.assert_allclose(s.samples.ee, 0.0)  # no trajectory: the origin
    np.testing.assert_allclose(s.samples.device, d, rtol=1e-15)


def test_touch_frame_hand_values(tmp_path):
    f = write_csv(
        tmp_path / "d.csv",
        "t,dev_x,dev_y,dev_z",
        [[0.0, 0.01, 0.0, 0.0], [0.01, 0.0, 0.01, 0.0], [0.02, 0.0, 0.0, 0.01]],
    )
    s = load_csv_session(f, params_with_device(tmp_path, '"touch"', "2.0"))
    # x_m - x = s R d: x_d -> -y, y_d -> z, z_d -> -x
    np.testing.assert_allclose(
        s.samples.marker, [[0, -0.02, 0], [0, 0, 0.02], [-0.02, 0, 0]], atol=1e-15
    )


def test_device_columns_with_auto_scale(tmp_path):
    f = write_csv(
        tmp_path / "d.csv", "t,dev_x,dev_y,dev_z", [[0.0, 0.01, 0.0, 0.0], [0.1, 0, 0, 0]]
    )
    s = load_csv_session(f, Params())
    np.testing.assert_allclose(s.samples.perturbation[0], [-np.sqrt(2) * 0.3 / 0.05 * 0.01, 0, 0])


def test_device_columns_with_trajectory(tmp_path):
    traj_file = write_csv(
        tmp_path / "traj.csv", "t,x,y,z", [[0.0, 0.0, 0.0, 0.0], [1.0, 1.0, 2.0, 3.0]]
    )
    traj = load_trajectory(traj_file)
    f = write_csv(
        tmp_path / "d.csv", "t,dev_x,dev_y,dev_z", [[0.25, 0.0, 0.0, 0.0], [0.5, 0.0, 0.0, 0.0]]
    )
    s = load_csv_session(f, Params(), trajectory=traj)
    np.testing.assert_allclose(s.samples.ee, [[0.25, 0.5, 0.75], [0.5, 1.0, 1.5]])
    np.testing.assert_allclose(s.samples.marker, s.samples.ee)


def test_units_mm(tmp_path):
    t, marker, ee = base_rows()
    f = write_csv(
        tmp_path / "s.csv",
        "t,marker_x,marker_y,marker_z,ee_x,ee_y,ee_z",
        np.column_stack([t, marker * 1000, ee * 1000]),
    )
    s = load_csv_session(f, Params(), units="mm")
    np.testing.assert_allclose(s.samples.marker, marker, rtol=1e-12)
    np.testing.assert_allclose(s.samples.ee, ee, rtol=1e-12)
    np.testing.assert_allclose(s.samples.t, t)  # time stays in seconds

    d_mm = np.array([[0.0, 12.0, -30.0, 5.0], [0.01, 40.0, 0.0, 0.0]])
    g = write_csv(tmp_path / "d.csv", "t,dev_x,dev_y,dev_z", d_mm)
    s = load_csv_session(g, params_with_device(tmp_path, '"identity"', "3.0"), units="mm")
    np.testing.assert_allclose(s.samples.device, d_mm[:, 1:] * 1e-3)
    np.testing.assert_allclose(s.samples.perturbation, -3.0 * d_mm[:, 1:] * 1e-3)
    assert s.warnings == ()


def test_unknown_units(tmp_path):
    f = write_csv(tmp_path / "d.csv", "t,dev_x,dev_y,dev_z", [[0, 0, 0, 0]])
    with pytest.raises(InputError, match="units"):
        load_csv_session(f, Params(), units="cm")


def test_mm_looking_values_warn(tmp_path):
    d_mm = np.array([[0.0, 12.0, -30.0, 5.0], [0.01, 40.0, 0.0, 0.0]])
    f = write_csv(tmp_path / "d.csv", "t,dev_x,dev_y,dev_z", d_mm)
    s = load_csv_session(f, Params())
    assert len(s.warnings) == 1
    assert "--units mm" in s.warnings[0] and str(f) in s.warnings[0]


def test_small_metre_values_do_not_warn(tmp_path):
    f = write_csv(
        tmp_path / "d.csv", "t,dev_x,dev_y,dev_z", [[0, 0.02, -0.03, 0.01], [0.01, 0, 0, 0]]
    )
    assert load_csv_session(f, Params()).warnings == ()


def test_comments_and_blank_lines(tmp_path):
    f = tmp_path / "c.csv"
    f.write_text(
        "# a comment before the header\n"
        "\n"
        "   # indented comment\n"
        "t,dev_x,dev_y,dev_z\n"
        "0.00,0.001,0.002,0.003\n"
        "\n"
        "# between rows\n"
        "   \n"
        "0.01,0.004,0.005,0.006\n"
        "0.02,0.007,0.008,0.009\n"
        "\n"
    )
    s = load_csv_session(f, params_with_device(tmp_path, '"identity"', "1.0"))
    np.testing.assert_allclose(s.samples.t, [0.0, 0.01, 0.02])
    np.testing.assert_allclose(
        s.samples.device, [[0.001, 0.002, 0.003], [0.004, 0.005, 0.006], [0.007, 0.008, 0.009]]
    )
    table = read_table(f, (("t", "dev_x", "dev_y", "dev_z"),))
    assert table.header_line == 4
    assert table.lines.tolist() == [5, 9, 10]


def test_line_numbers_count_comments(tmp_path):
    f = tmp_path / "c.csv"
    f.write_text("# c\n\nt,dev_x,dev_y,dev_z\n0,0,0,0\n# c\n\n0.01,0,oops,0\n")
    with pytest.raises(InputError) as exc:
        load_csv_session(f, Params())
    assert "line 7" in str(exc.value) and "dev_y" in str(exc.value) and "oops" in str(exc.value)


def test_buttons_give_events(tmp_path):
    rows = [[0.1 * i, 0.0, 0.0, 0.0, b] for i, b in enumerate([0, 0, 1, 1, 0, 0, 1, 0])]
    f = write_csv(tmp_path / "b.csv", "t,dev_x,dev_y,dev_z,buttons", rows)
    s = load_csv_session(f, Params())
    np.testing.assert_array_equal(s.samples.buttons, [0, 0, 1, 1, 0, 0, 1, 0])
    assert s.samples.buttons.dtype == np.uint32
    assert s.events.kind == (
        "trial_start",
        "trial_end",
        "trial_start",
        "trial_end",
        "trial_start",
    )
    np.testing.assert_allclose(s.events.t, [0.0, 0.2, 0.2, 0.6, 0.6])
    np.testing.assert_array_equal(s.events.trial, [0, 0, 1, 1, 2])


def test_buttons_with_base_columns(tmp_path):
    t, marker, ee = base_rows(n=4)
    b = np.array([0, 1, 0, 0])
    f = write_csv(
        tmp_path / "s.csv",
        "t,marker_x,marker_y,marker_z,ee_x,ee_y,ee_z,buttons",
        np.column_stack([t, marker, ee, b]),
    )
    s = load_csv_session(f, Params())
    np.testing.assert_array_equal(s.samples.buttons, b)
    assert s.events.kind.count("trial_end") == 1


@pytest.mark.parametrize("value", ["-1", "1.5", "4294967296"])
def test_bad_buttons_name_the_line(tmp_path, value):
    f = tmp_path / "b.csv"
    f.write_text(f"t,dev_x,dev_y,dev_z,buttons\n0,0,0,0,0\n0.01,0,0,0,{value}\n")
    with pytest.raises(InputError) as exc:
        load_csv_session(f, Params())
    assert "line 3" in str(exc.value) and "buttons" in str(exc.value)


BAD_CSV = [
    ("missing-column", "t,dev_x,dev_y\n0,0,0\n", "line 1", "dev_z"),
    ("unknown-column", "t,dev_x,dev_y,dev_z,dev_w\n0,0,0,0,0\n", "line 1", "dev_w"),
    ("duplicate", "t,dev_x,dev_y,dev_z,dev_z\n0,0,0,0,0\n", "line 1", "duplicate"),
    ("non-numeric", "t,dev_x,dev_y,dev_z\n0,0,0,0\n0.01,0,abc,0\n", "line 3", "abc"),
    ("empty-cell", "t,dev_x,dev_y,dev_z\n0,0,0,0\n0.01,0,,0\n", "line 3", "dev_y"),
    ("too-few-cells", "t,dev_x,dev_y,dev_z\n0,0,0,0\n0.01,0,0\n", "line 3", "4"),
    ("too-many-cells", "t,dev_x,dev_y,dev_z\n0,0,0,0,0\n", "line 2", "4"),
    ("nan", "t,dev_x,dev_y,dev_z\n0,0,0,0\n0.01,0,0,nan\n0.02,0,0,0\n", "line 3", "dev_z"),
    ("inf", "t,dev_x,dev_y,dev_z\n0,0,0,0\n0.01,-inf,0,0\n", "line 3", "dev_x"),
    ("nan-time", "t,dev_x,dev_y,dev_z\n0,0,0,0\nnan,0,0,0\n", "line 3", "'t'"),
    ("time-equal", "t,dev_x,dev_y,dev_z\n0,0,0,0\n0.01,0,0,0\n0.01,0,0,0\n", "line 4", "time"),
    ("time-backwards", "t,dev_x,dev_y,dev_z\n# c\n0.5,0,0,0\n0.2,0,0,0\n", "line 4", "time"),
    ("no-rows", "t,dev_x,dev_y,dev_z\n# only a comment\n", "line 1", "no data"),
    ("only-comments", "# nothing\n# here\n", None, "header"),
    ("empty", "", None, "empty"),
]


@pytest.mark.parametrize("name,text,where,needle", BAD_CSV, ids=[b[0] for b in BAD_CSV])
def test_bad_csv_names_the_line(tmp_path, name, text, where, needle):
    f = tmp_path / f"{name}.csv"
    f.write_text(text)
    with pytest.raises(InputError) as exc:
        load_csv_session(f, Params())
    msg = str(exc.value)
    assert msg.startswith(str(f))
    if where:
        assert where in msg
    assert needle in msg
    assert "\n" not in msg


@pytest.mark.parametrize(
    "header",
    ["t,dev_x,dev_y,dev_z,ee_x", "t,dev_x,dev_y,dev_z,marker_x,marker_y,marker_z,ee_x,ee_y,ee_z"],
    ids=["device+ee_x", "both-sets"],
)
def test_header_mixing_column_sets_is_an_input_error(tmp_path, header):
    f = tmp_path / "mixed.csv"
    n = len(header.split(","))
    f.write_text(header + "\n" + ",".join(["0"] * n) + "\n")
    with pytest.raises(InputError) as exc:
        load_csv_session(f, Params())
    assert "line 1" in str(exc.value)


def test_underscore_number_names_the_line(tmp_path):
    f = tmp_path / "u.csv"
    f.write_text("t,dev_x,dev_y,dev_z\n0,0,0,0\n0.01,1_000,0,0\n")
    with pytest.raises(InputError) as exc:
        load_csv_session(f, Params())
    assert "line 3" in str(exc.value)


@pytest.mark.parametrize("kind", ["binary", "latin1", "directory", "missing"])
def test_unreadable_csv(tmp_path, kind):
    f = tmp_path / "x.csv"
    if kind == "binary":
        f.write_bytes(np.random.default_rng(0).bytes(3000) + b"\0")
    elif kind == "latin1":
        f.write_bytes("t,dev_x,dev_y,dev_z\n0,0,0,0\n# caf\xe9\n".encode("latin-1"))
    elif kind == "directory":
        f.mkdir()
    with pytest.raises(InputError) as exc:
        load_csv_session(f, Params())
    assert str(f) in str(exc.value)
    if kind == "latin1":
        assert "line 3" in str(exc.value)


def test_trajectory_csv(tmp_path):
    f = write_csv(tmp_path / "t.csv", "t,x,y,z", [[0, 1, 2, 3], [2, 3, 2, 1]])
    tr = load_trajectory(f)
    np.testing.assert_allclose(tr.at(np.array([-1.0, 1.0, 5.0])), [[1, 2, 3], [2, 2, 2], [3, 2, 1]])
    assert tr.covers(0.0, 2.0) and not tr.covers(0.0, 2.5)
    mm = load_trajectory(f, units="mm")
    np.testing.assert_allclose(mm.position, [[0.001, 0.002, 0.003], [0.003, 0.002, 0.001]])


def test_base_frame_csv_in_mm_warns(tmp_path):
    """Regression: only the derived device deviation was checked, so this passed silently."""
    rng = np.random.default_rng(0)
    n = 150
    t = np.arange(n) / 100
    ee = np.tile([500.0, 0.0, 400.0], (n, 1))  # millimetres: the robot half a metre out
    marker = ee + rng.normal(scale=1.0, size=(n, 3))  # 1 mm wiggles
    f = write_csv(
        tmp_path / "mm.csv",
        "t,marker_x,marker_y,marker_z,ee_x,ee_y,ee_z",
        np.column_stack([t, marker, ee]),
    )
    s = load_csv_session(f, Params())
    assert any("--units mm" in w for w in s.warnings)


def test_utf8_bom_is_accepted(tmp_path):
    from wiggle.files.csv_import import load_csv_session
    from wiggle.params import Params

    path = tmp_path / "bom.csv"
    rows = "".join(f"{k / 100:.2f},{0.01 * k:.3f},0,0\n" for k in range(5))
    path.write_bytes(b"\xef\xbb\xbf" + ("t,dev_x,dev_y,dev_z\n" + rows).encode())
    s = load_csv_session(path, Params())
    assert len(s) == 5
    np.testing.assert_allclose(s.samples.device[:, 0], [0.0, 0.01, 0.02, 0.03, 0.04])


def test_button_held_at_first_sample_is_no_press():
    from wiggle.files.session import events_from_buttons

    t = np.arange(6) * 0.1
    ev = events_from_buttons(t, np.array([1, 1, 0, 0, 1, 0]))
    assert list(ev.kind) == ["trial_start", "trial_end", "trial_start"]
    np.testing.assert_allclose(ev.t, [0.0, 0.4, 0.4])
