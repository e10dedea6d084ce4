"""Writes that fail, and limits of what the files can hold: one line naming the output the
user gave (never a temporary, never HDF5's or SQLite's raw text), nothing half-written left,
no hang (issue 29, item 5 and its extras).

The file-size limit is ``RLIMIT_FSIZE`` set in the child: writes beyond it fail with EFBIG,
as ENOSPC fails them on a full disk.
"""

from __future__ import annotations

import errno
import os
import shutil
import subprocess
from pathlib import Path

import pytest
from conftest import assert_one_line_error, wiggle_session_csv

from wiggle.files.output import os_error_line, output_name


@pytest.fixture(scope="module")
def profile(tmp_path_factory) -> Path:
    from wiggle.compute import compute_profile

    d = tmp_path_factory.mktemp("profile")
    compute_profile(wiggle_session_csv(d / "s.csv", n=1000), d / "p.h5")
    return d / "p.h5"


def names(d: Path) -> list[str]:
    return sorted(p.name for p in d.iterdir())


def test_view_under_a_file_size_limit_fails_at_once(wiggle, profile, tmp_path):
    # Rerun's own file sink blocked forever here (and ignored Ctrl-C).
    pytest.importorskip("rerun")
    res = wiggle("view", profile, "-o", tmp_path / "v.rrd", limit=20_000, timeout=60)
    line = assert_one_line_error(res, "v.rrd", "File too large")
    assert ".part" not in line
    assert names(tmp_path) == []


def test_the_live_viewer_file_under_a_limit_is_one_line_and_the_session_is_kept(wiggle, tmp_path):
    pytest.importorskip("rerun")
    # 250 kB: the 5 s session fits (about 200 kB), its viewer recording (about 330 kB) does not.
    res = wiggle(
        "record", "-o", tmp_path / "s.h5", "--fast", "--duration", "5", "--viewer",
        tmp_path / "live.rrd", limit=250_000, timeout=120,
    )  # fmt: skip
    lines = [ln for ln in res.stderr.splitlines() if ln.startswith("error:")]
    assert res.returncode == 1 and len(lines) == 1, res.stderr
    assert "live.rrd" in lines[0] and "File too large" in lines[0] and ".part" not in lines[0]
    assert "Traceback" not in res.stderr
    assert names(tmp_path) == ["s.h5"]


@pytest.mark.parametrize("output", ["b2", "b1.bag"])
def test_a_bag_under_a_file_size_limit_is_one_line(wiggle, profile, tmp_path, output):
    res = wiggle(
        "export", profile, "-o", tmp_path / output, "--orientation", "1,0,0,0", limit=40_000
    )
    line = assert_one_line_error(res, output)
    assert ".part" not in line and "sqlite3" not in line and "OperationalError" not in line
    assert names(tmp_path) == []


@pytest.mark.parametrize(
    ("start", "ros"),
    [("2038-01-20", "b2"), ("2106-02-08", "b2"), ("9999-01-01", "b2"), ("2107-01-01", "b.bag")],
)
def test_a_start_past_what_bag_stamps_hold_is_a_usage_error(wiggle, profile, tmp_path, start, ros):
    res = wiggle("export", profile, "-o", tmp_path / ros, "--orientation", "1,0,0,0",
              "--start-time", start)  # fmt: skip
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.returncode == 2 and len(lines) == 1, res.stderr
    assert "--start-time" in lines[0] and "2038-01-19T03:14:07Z" in lines[0]
    assert names(tmp_path) == []


def test_a_bag_whose_end_passes_what_stamps_hold_names_the_profile(wiggle, profile, tmp_path):
    # The start fits (2 s before the end of int32 seconds), the profile's 10 s do not.
    res = wiggle("export", profile, "-o", tmp_path / "b2", "--orientation", "1,0,0,0",
              "--start-time", "2038-01-19T03:14:05")  # fmt: skip
    assert_one_line_error(res, profile.name, "--start-time", "2038-01-19T03:14:07Z")
    assert names(tmp_path) == []
    res = wiggle("export", profile, "-o", tmp_path / "b2", "--orientation", "1,0,0,0",
              "--start-time", "2038-01-19T03:10:00")  # fmt: skip
    assert res.returncode == 0, res.stderr


@pytest.mark.parametrize("value", ["1e-320", "1e-9"])
def test_a_parameter_below_its_meaning_is_refused_before_recording(wiggle, tmp_path, value):
    params = tmp_path / "p.toml"
    text = (Path(__file__).resolve().parent.parent / "profiles" / "default.toml").read_text()
    assert "max_deviation_m = 0.05 " in text
    params.write_text(text.replace("max_deviation_m = 0.05 ", f"max_deviation_m = {value} "))
    res = wiggle("record", "-o", tmp_path / "s.h5", "--fast", "--duration", "2", "--params", params)
    assert_one_line_error(res, "p.toml", "haptic.max_deviation_m", "1e-06 m")
    assert names(tmp_path) == ["p.toml"]


def test_errors_name_the_output_not_its_temporary():
    assert output_name("/d/.x.h5.fqblbirk.part") == Path("/d/x.h5")
    assert output_name("/d/.profile.v2.h5.ab_12345.part") == Path("/d/profile.v2.h5")
    assert output_name("/d/.x.h5.short.part") == Path("/d/.x.h5.short.part")
    assert output_name("/d/x.h5") == Path("/d/x.h5")
    exc = OSError(errno.EPERM, "Operation not permitted", "/d/.x.h5.fqblbirk.part")
    assert os_error_line(exc) == "/d/x.h5: Operation not permitted"
    # h5py's OSError carries HDF5's whole line and no filename.
    hdf5 = OSError(
        "Unable to synchronously create file (unable to open file: name = "
        "'imm/.s.h5.k2j4h5g6.part', errno = 1, error message = 'Operation not permitted', "
        "flags = 13, o_flags = 242)"
    )
    assert os_error_line(hdf5) == "imm/s.h5: cannot create file: Operation not permitted"
    quoted = OSError("Unable to open file (unable to open file: name = 'd/O'Brien.h5', "
                     "errno = 13, error message = 'Permission denied', flags = 0)")  # fmt: skip
    assert os_error_line(quoted) == "d/O'Brien.h5: cannot open file: Permission denied"


@pytest.mark.skipif(shutil.which("chattr") is None or os.geteuid() != 0, reason="needs chattr")
def test_a_directory_nobody_may_write_is_one_line_naming_the_output(wiggle, profile, tmp_path):
    # An immutable directory refuses even root (as a read-only one refuses a user).
    locked = tmp_path / "locked"
    locked.mkdir()
    if subprocess.run(["chattr", "+i", str(locked)], capture_output=True).returncode != 0:
        pytest.skip("this file system has no immutable flag")
    try:
        cases = [
            ("record", "-o", locked / "s.h5", "--fast", "--duration", "1"),
            ("compute", wiggle_session_csv(tmp_path / "s.csv", n=300), "-o", locked / "p.h5"),
            ("export", profile, "-o", locked / "x.npz"),
            ("edit", profile, "--trim", "1:5", "-o", locked / "e.h5"),
        ]
        for args in cases:
            line = assert_one_line_error(wiggle(*args))
            out = Path(args[args.index("-o") + 1])
            assert f"{out.name}:" in line and ".part" not in line and "errno" not in line, line
    finally:
        subprocess.run(["chattr", "-i", str(locked)], check=True)
    assert names(locked) == []
