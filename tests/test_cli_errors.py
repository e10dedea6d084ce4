"""Bad input through the real ``wiggle`` console script: exit 1, one ``error:`` line naming the
file and the place, no traceback, no output or temporary file left behind."""

from __future__ import annotations

import os

import h5py
import numpy as np
import pytest
from conftest import assert_one_line_error, make_samples, wiggle_session_csv

from wiggle.compute import compute_profile
from wiggle.files.session import Session, SessionInfo, write_session
from wiggle.params import Params

HEADER = "t,marker_x,marker_y,marker_z,ee_x,ee_y,ee_z"
ROW = "0.00,0.5,0.0,0.4,0.5,0.0,0.4"


def csv_text(rows: list[str], header: str = HEADER) -> str:
    return "# comment line\n" + header + "\n" + "\n".join(rows) + "\n"


def good_rows(n: int) -> list[str]:
    return [f"{i / 100:.2f},0.5,{0.01 * np.sin(i)},0.4,0.5,0.0,0.4" for i in range(n)]


def _bad_csv_cases():
    rows = good_rows(150)
    cases = {}
    cases["missing-column"] = (csv_text(rows, HEADER.replace(",ee_z", "")), "line 2", "ee_z")
    r = list(rows)
    r[40] = "0.40,0.5,oops,0.4,0.5,0.0,0.4"
    cases["non-numeric"] = (csv_text(r), "line 43", "oops")
    r = list(rows)
    r[70] = "0.70,0.5,nan,0.4,0.5,0.0,0.4"
    cases["nan"] = (csv_text(r), "line 73", "NaN")
    r = list(rows)
    r[71] = "0.71,0.5,0.0,inf,0.5,0.0,0.4"
    cases["inf"] = (csv_text(r), "line 74", "Inf")
    r = list(rows)
    r[100] = "0.98,0.5,0.0,0.4,0.5,0.0,0.4"  # after 0.99
    cases["time-backwards"] = (csv_text(r), "line 103", "time")
    r = list(rows)
    r[5] = r[4]
    cases["time-repeated"] = (csv_text(r), "line 8", "time")
    cases["fewer-than-a-window"] = (csv_text(good_rows(60)), None, "fewer than one window")
    cases["empty"] = ("", None, "empty")
    cases["only-header"] = (csv_text([]), "line 2", "no data")
    return cases


BAD_CSV = _bad_csv_cases()


@pytest.fixture
def dirs(tmp_path):
    src, out = tmp_path / "in", tmp_path / "out"
    src.mkdir()
    out.mkdir()
    return src, out


def assert_nothing_written(out_dir):
    assert os.listdir(out_dir) == [], os.listdir(out_dir)


@pytest.mark.parametrize("name", list(BAD_CSV))
def test_bad_csv(dirs, wiggle, name):
    src, out = dirs
    text, where, needle = BAD_CSV[name]
    f = src / f"{name}.csv"
    f.write_text(text)
    res = wiggle("compute", f, "-o", out / "p.h5")
    needles = [str(f), needle] + ([where] if where else [])
    assert_one_line_error(res, *needles)
    assert_nothing_written(out)


def test_other_hdf5_format(dirs, wiggle):
    src, out = dirs
    f = src / "other.h5"
    with h5py.File(f, "w") as h:
        h.create_dataset("x", data=np.arange(200.0))
    res = wiggle("compute", f, "-o", out / "p.h5")
    assert_one_line_error(res, str(f), "attribute format")
    assert_nothing_written(out)


def test_profile_given_as_session(dirs, wiggle):
    src, out = dirs
    csv = wiggle_session_csv(src / "s.csv", n=150)
    prof = src / "p.h5"
    compute_profile(csv, prof)
    res = wiggle("compute", prof, "-o", out / "q.h5")
    assert_one_line_error(res, str(prof), "wiggle-profile", "attribute format")
    assert_nothing_written(out)


def test_newer_format_version(dirs, wiggle, session_file):
    _, out = dirs
    with h5py.File(session_file, "r+") as h:
        h.attrs["format_version"] = np.int64(7)
    res = wiggle("compute", session_file, "-o", out / "p.h5")
    assert_one_line_error(res, str(session_file), "format_version", "7")
    assert_nothing_written(out)


def test_nan_in_session_dataset(dirs, wiggle):
    src, out = dirs
    f = src / "s.h5"
    write_session(f, Session(make_samples(n=200), SessionInfo(rate_hz=100.0)), Params())
    with h5py.File(f, "r+") as h:
        row = h["samples/ee"][123]
        row[2] = np.inf
        h["samples/ee"][123] = row
    res = wiggle("compute", f, "-o", out / "p.h5")
    assert_one_line_error(res, str(f), "/samples/ee", "row 123")
    assert_nothing_written(out)


def test_truncated_session(dirs, wiggle, session_file):
    """Regression: with events in the file, an SWMR fallback made this read hang for minutes."""
    src, out = dirs
    cut = src / "cut.h5"
    data = session_file.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    res = wiggle("compute", cut, "-o", out / "p.h5", timeout=10)
    assert_one_line_error(res, str(cut))
    assert_nothing_written(out)


@pytest.mark.parametrize("suffix", [".h5", ".csv"])
def test_empty_file(dirs, wiggle, suffix):
    src, out = dirs
    f = src / f"empty{suffix}"
    f.write_bytes(b"")
    res = wiggle("compute", f, "-o", out / "p.h5")
    assert_one_line_error(res, str(f))
    assert_nothing_written(out)


def test_directory_as_input(dirs, wiggle):
    src, out = dirs
    d = src / "a_directory"
    d.mkdir()
    res = wiggle("compute", d, "-o", out / "p.h5")
    assert_one_line_error(res, str(d), "directory")
    assert_nothing_written(out)


def test_directory_as_output(dirs, wiggle):
    src, out = dirs
    csv = wiggle_session_csv(src / "s.csv", n=150)
    res = wiggle("compute", csv, "-o", out)
    assert_one_line_error(res, str(out), "directory")
    assert_nothing_written(out)


def test_missing_input(dirs, wiggle):
    src, out = dirs
    res = wiggle("compute", src / "nope.csv", "-o", out / "p.h5")
    assert_one_line_error(res, str(src / "nope.csv"))
    assert_nothing_written(out)


@pytest.mark.parametrize("suffix", [".csv", ".h5"])
def test_binary_garbage(dirs, wiggle, suffix):
    src, out = dirs
    f = src / f"garbage{suffix}"
    f.write_bytes(np.random.default_rng(0).bytes(5000))
    res = wiggle("compute", f, "-o", out / "p.h5")
    assert_one_line_error(res, str(f))
    assert_nothing_written(out)


def test_garbage_without_nul_bytes(dirs, wiggle):
    """Non-UTF-8 bytes without NUL: named as not text, with the line."""
    src, out = dirs
    f = src / "latin.csv"
    f.write_bytes(HEADER.encode() + b"\n" + ROW.encode() + b"\n\xe9\xe8\xff\n")
    res = wiggle("compute", f, "-o", out / "p.h5")
    assert_one_line_error(res, str(f), "line 3")
    assert_nothing_written(out)


def test_header_mixing_column_sets(dirs, wiggle):
    src, out = dirs
    f = src / "mixed.csv"
    f.write_text("t,dev_x,dev_y,dev_z,ee_x\n" + "\n".join(f"{i / 100},0,0,0,0" for i in range(150)))
    res = wiggle("compute", f, "-o", out / "p.h5")
    assert_one_line_error(res, str(f), "line 1")
    assert_nothing_written(out)


def test_bad_params_file(dirs, wiggle):
    src, out = dirs
    csv = wiggle_session_csv(src / "s.csv", n=150)
    p = src / "bad.toml"
    p.write_text("[method]\nsigma_min_m = 0.5\nsigma_max_m = 0.2\n")
    res = wiggle("compute", csv, "-o", out / "p.h5", "--params", p)
    assert_one_line_error(res, str(p), "method.sigma_min_m")
    assert_nothing_written(out)


def test_output_exists_is_one_line(dirs, wiggle):
    src, out = dirs
    csv = wiggle_session_csv(src / "s.csv", n=150)
    target = out / "p.h5"
    target.write_text("keep me")
    res = wiggle("compute", csv, "-o", target)
    assert_one_line_error(res, str(target), "--force")
    assert target.read_text() == "keep me"
    assert os.listdir(out) == ["p.h5"]


def test_output_equal_to_input_is_refused(tmp_path, wiggle, session_file):
    """Regression: with --force the session was replaced by its own profile."""
    before = session_file.read_bytes()
    res = wiggle("compute", session_file, "-o", session_file, "--force")
    assert session_file.read_bytes() == before  # the recording survives
    assert_one_line_error(res, str(session_file))


def test_debug_shows_traceback(dirs, wiggle):
    src, out = dirs
    f = src / "short.csv"
    f.write_text(csv_text(good_rows(10)))
    res = wiggle("--debug", "compute", f, "-o", out / "p.h5")
    assert res.returncode != 0
    assert "Traceback" in res.stderr
    assert "InputError" in res.stderr and "fewer than one window" in res.stderr
    assert_nothing_written(out)


@pytest.mark.parametrize(
    "args",
    [
        ["compute", "--bogus", "x.csv", "-o", "p.h5"],
        ["compute", "x.csv"],  # -o is required
        ["compute", "x.csv", "-o", "p.h5", "--units", "cm"],
        ["frobnicate"],
    ],
    ids=["unknown-option", "missing-output", "bad-units", "unknown-command"],
)
def test_usage_errors_exit_2(dirs, wiggle, args):
    src, _ = dirs
    (src / "x.csv").write_text(csv_text(good_rows(150)))
    res = wiggle(*args, cwd=src)
    assert res.returncode == 2, (res.stdout, res.stderr)
    assert "Traceback" not in res.stderr
    assert not (src / "p.h5").exists()


def test_a_session_where_a_profile_is_expected_says_what_to_run(dirs, wiggle, session_file):
    _, out = dirs
    for args in (
        ("export", session_file, "-o", out / "k.json"),
        ("plot", "profile", session_file, "-o", out / "p.png"),
    ):
        res = wiggle(*args)
        assert_one_line_error(res, str(session_file), "wiggle-session", "run `wiggle compute")
    assert_nothing_written(out)


def test_compute_names_a_profile_h5(dirs, wiggle):
    src, out = dirs
    csv = wiggle_session_csv(src / "s.csv", n=150)
    for name in ("out.csv", "out.json", "profile"):
        res = wiggle("compute", csv, "-o", out / name)
        assert_one_line_error(res, str(out / name), "HDF5", ".h5", "export")
    assert_nothing_written(out)
    assert wiggle("compute", csv, "-o", out / "p.hdf5").returncode == 0


def test_compute_out_dir_is_created(dirs, wiggle):
    src, out = dirs
    csv = wiggle_session_csv(src / "s.csv", n=150)
    res = wiggle("compute", csv, "--out-dir", out / "study" / "profiles")
    assert res.returncode == 0, res.stderr
    assert [p.name for p in (out / "study" / "profiles").iterdir()] == ["s.profile.h5"]
    (out / "file").write_text("x")
    assert_one_line_error(wiggle("compute", csv, "--out-dir", out / "file"), "not a directory")


def test_a_toml_given_as_a_session_is_named(dirs, wiggle):
    src, out = dirs
    for text in ("# my parameters\n[method]\nrate_hz = 100\n", "name = 'mine'\n[[reference]]\n"):
        f = src / "p.csv"
        f.write_text(text)
        res = wiggle("compute", f, "-o", out / "p.h5")
        assert_one_line_error(res, str(f), "is a TOML file", "--params")
    assert_nothing_written(out)


def test_a_folder_named_like_a_preset_does_not_hide_it(tmp_path, wiggle):
    (tmp_path / "default").mkdir()
    csv = wiggle_session_csv(tmp_path / "s.csv", n=150)
    res = wiggle("compute", csv, "-o", tmp_path / "p.h5", "--params", "default", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
