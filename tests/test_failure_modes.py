"""Failures found by attacking the commands: damaged files never hang, outputs never replace
their own inputs, a recording in progress is never deleted by ``--force``."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from conftest import FIG3_CSV, assert_one_line_error, make_samples

from wiggle.compute import compute_profile
from wiggle.files.session import SessionInfo, SessionWriter, read_session
from wiggle.params import Params

WIGGLE = str(Path(sys.executable).parent / "wiggle")


def run(*args, timeout=60, cwd=None):
    start = time.monotonic()
    res = subprocess.run(
        [WIGGLE, *map(str, args)], capture_output=True, text=True, timeout=timeout, cwd=cwd
    )
    res.elapsed = time.monotonic() - start  # type: ignore[attr-defined]
    return res


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("files")
    compute_profile(FIG3_CSV, d / "p.h5")
    w = SessionWriter(d / "s.h5", SessionInfo(rate_hz=100.0), Params())
    w.append(make_samples(n=400))
    w.close()
    # a crash: written in SWMR mode and never closed, marked "open for write"
    crashed = d / "crashed.h5"
    here = str(Path(__file__).parent)
    code = (
        f"import sys; sys.path.insert(0, {here!r})\n"
        "from conftest import make_samples\n"
        "from wiggle.params import Params\n"
        "from wiggle.files.session import SessionInfo, SessionWriter\n"
        f"w = SessionWriter({str(crashed)!r}, SessionInfo(rate_hz=100.0), Params())\n"
        "w.append(make_samples(n=400)); w.flush()\n"
        "import os; os._exit(0)\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
    return d


@pytest.mark.parametrize("name", ["s.h5", "p.h5", "crashed.h5"])
@pytest.mark.parametrize("command", ["inspect", "compute", "score", "view"])
def test_a_truncated_file_is_one_error_line_at_once(files, tmp_path, name, command):
    whole = (files / name).read_bytes()
    cut = tmp_path / name
    cut.write_bytes(whole[:4096])
    args = {
        "inspect": (cut,),
        "compute": (cut, "-o", tmp_path / "o.h5"),
        "score": (cut,),
        "view": (cut, "-o", tmp_path / "o.rrd"),
    }[command]
    res = run(command, *args, timeout=30)
    if command == "view" and "rerun-sdk" in res.stderr:
        pytest.skip("no viewer extra")
    assert_one_line_error(res, str(cut))
    assert res.elapsed < 10  # it used to wait inside HDF5 for minutes
    assert not (tmp_path / "o.h5").exists() and not (tmp_path / "o.rrd").exists()


def test_the_crashed_session_itself_still_opens(files):
    assert len(read_session(files / "crashed.h5")) == 400


@pytest.mark.parametrize("how", ["same", "hardlink", "symlink"])
def test_an_output_that_is_an_input_is_refused_even_with_force(files, tmp_path, how):
    src = tmp_path / "p.h5"
    shutil.copy(files / "p.h5", src)
    s_src = tmp_path / "s.h5"
    shutil.copy(files / "s.h5", s_src)

    def other(p: Path, suffix: str = "") -> Path:
        if how == "same":
            return p
        q = p.with_name(f"alias-of-{p.stem}" + (suffix or p.suffix))
        q.unlink(missing_ok=True)
        (os.link if how == "hardlink" else os.symlink)(p, q)
        return q

    before = src.read_bytes()
    cases = [
        ("export", src, "-o", other(src), "--format", "matrix", "--force"),
        ("compute", s_src, "-o", other(s_src), "--force"),
        ("score", src, "-o", other(src), "--force", "--format", "json"),
    ]
    for args in cases:
        res = run(*args)
        assert res.returncode in (1, 2), (args, res.stderr)
        assert "Traceback" not in res.stderr
        assert src.read_bytes() == before
    csv = tmp_path / "fig3.csv"
    shutil.copy(FIG3_CSV, csv)
    res = run("record", "-o", other(csv, ".csv"), "--source", f"csv:{csv}", "--fast", "--force")
    assert res.returncode in (1, 2) and "Traceback" not in res.stderr
    assert csv.read_bytes() == FIG3_CSV.read_bytes()
    # An option's file is an input too: score's --references (a TOML of any name).
    refs = tmp_path / "refs.json"
    refs.write_text(
        (
            Path(__file__).resolve().parent.parent / "profiles" / "references" / "icar2021.toml"
        ).read_text()
    )
    text = refs.read_text()
    study = tmp_path / "study.h5"  # a recorded study: its trials score, so score writes
    assert (
        run("record", "-o", study, "--references", refs, "--fast", "--duration", "30").returncode
        == 0
    )
    assert run("score", study, "--references", refs, "--format", "json").returncode == 0
    res = run("score", study, "--references", refs, "-o", other(refs, ".json"), "--force")
    assert res.returncode in (1, 2) and "Traceback" not in res.stderr, res.stderr
    assert refs.read_text() == text


def test_record_force_does_not_delete_a_recording_in_progress(tmp_path):
    out = tmp_path / "s.h5"
    first = subprocess.Popen(
        [WIGGLE, "record", "-o", str(out), "--duration", "30"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 30
        while not out.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(1.0)
        second = run("record", "-o", out, "--duration", "1", "--force")
        assert_one_line_error(second, str(out), "another wiggle process")
    finally:
        first.send_signal(signal.SIGINT)
        first.communicate(timeout=30)
    assert first.returncode == 0
    s = read_session(out)
    assert s.info.complete and len(s) > 100  # the first recording, whole
    with h5py.File(out) as f:
        assert f.attrs["stop_reason"] == "Ctrl-C"
    assert not (tmp_path / ".s.h5.lock").exists()
    # once it has ended, --force may replace it
    assert run("record", "-o", out, "--duration", "0.2", "--force").returncode == 0


@pytest.fixture(scope="module")
def big_session(tmp_path_factory):
    from wiggle.files.session import Session, write_session

    d = tmp_path_factory.mktemp("big")
    path = d / "big.h5"
    samples = make_samples(n=600_000)
    write_session(path, Session(samples, SessionInfo(rate_hz=100.0)), Params())
    return path


@pytest.mark.parametrize(("sig", "status"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_mid_compute_ends_it_cleanly(big_session, tmp_path, sig, status):
    out = tmp_path / "p.h5"
    proc = subprocess.Popen(
        [WIGGLE, "compute", str(big_session), "-o", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        if any(p.name.endswith(".part") for p in tmp_path.iterdir()):
            break
        time.sleep(0.002)
    assert proc.poll() is None, "compute ended before it could be interrupted"
    t0 = time.monotonic()
    proc.send_signal(sig)
    _, stderr = proc.communicate(timeout=30)
    assert time.monotonic() - t0 < 5
    assert proc.returncode == status, stderr
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("interrupted"), stderr
    assert list(tmp_path.iterdir()) == []  # no .part, no output


def _catches(pid: int, sig: int) -> bool:
    """Whether process ``pid`` has a handler installed for ``sig`` (from /proc)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("SigCgt:"):
            return bool(int(line.split()[1], 16) >> (sig - 1) & 1)
    return False


@pytest.mark.parametrize(("sig", "status"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_while_importing_is_one_line(tmp_path, sig, status):
    """The signal lands right after the entry point installs its handlers, that is, at the
    start of the heavy imports (numpy, h5py, typer: hundreds of ms), before any command."""
    proc = subprocess.Popen(
        [WIGGLE, "compute", FIG3_CSV, "-o", str(tmp_path / "p.h5")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    # Python itself catches SIGINT from start-up; SIGTERM is caught only by wiggle's entry.
    deadline = time.monotonic() + 30
    while not _catches(proc.pid, signal.SIGTERM) and time.monotonic() < deadline:
        time.sleep(0.0005)
    proc.send_signal(sig)
    _, stderr = proc.communicate(timeout=30)
    assert proc.returncode == status, stderr
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("interrupted"), stderr
    assert list(tmp_path.iterdir()) == []


def test_no_floating_point_warning_reaches_the_terminal(tmp_path):
    import numpy as np
    from conftest import write_csv

    # zero motion: every covariance is exactly zero (sqrt of 0, 0/0-free by design), and
    # a constant marker: the path where numpy would warn if anything divided by zero
    t = np.arange(300) / 100.0
    rows = np.column_stack([t, np.full((300, 3), 0.5), np.full((300, 3), 0.5)])
    write_csv(tmp_path / "still.csv", "t,marker_x,marker_y,marker_z,ee_x,ee_y,ee_z", rows)
    res = run("compute", tmp_path / "still.csv", "-o", tmp_path / "p.h5")
    assert res.returncode == 0 and "Warning" not in res.stderr, res.stderr


@pytest.mark.parametrize(
    ("attr", "value", "needle"),
    [
        ("format_version", "one", "attribute format_version"),
        ("params", "[1, 2]", "attribute params"),
        ("participant", b"\xff\xfe", "attribute participant"),
        ("rate_hz", "fast", "attribute rate_hz"),
    ],
)
def test_attributes_of_an_unexpected_type_are_one_line(files, tmp_path, attr, value, needle):
    bad = tmp_path / "bad.h5"
    shutil.copy(files / "s.h5", bad)
    with h5py.File(bad, "r+") as f:
        f.attrs[attr] = np.bytes_(value) if isinstance(value, bytes) else value
    for command in (("inspect", bad), ("compute", bad, "-o", tmp_path / "o.h5")):
        res = run(*command)
        assert_one_line_error(res, str(bad), needle)
    assert not (tmp_path / "o.h5").exists()


def test_nan_event_time_is_refused(files, tmp_path):
    bad = tmp_path / "nan.h5"
    shutil.copy(files / "s.h5", bad)
    with h5py.File(bad, "r+") as f:
        g = f.require_group("events")
        for name, dtype in (("t", "f8"), ("kind", "S16"), ("trial", "i8"), ("reference", "S64")):
            if name in g:
                del g[name]
            g.create_dataset(
                name,
                data=np.array(
                    [np.nan]
                    if name == "t"
                    else [b"trial_end"]
                    if name == "kind"
                    else [0]
                    if name == "trial"
                    else [b"r"],
                    dtype=dtype,
                ),
            )
    assert_one_line_error(run("compute", bad, "-o", tmp_path / "o.h5"), "/events/t", "NaN")


@pytest.mark.parametrize(
    ("option", "needle"),
    [
        (("--rate", "1e-9"), "physical range"),
        (("--rate", "1e300"), "physical range"),
        (("--time-scale", "1e-320"), "physical range"),
        (("--time-scale", "1e300"), "physical range"),
        (("--mass", "1e-320"), "physical range"),
    ],
)
def test_export_options_at_the_edge_are_usage_errors(files, tmp_path, option, needle):
    res = run("export", files / "p.h5", "-o", tmp_path / "k.csv", "--format", "matrix", *option)
    assert res.returncode == 2 and "Traceback" not in res.stderr, res.stderr
    assert needle in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert not any(tmp_path.iterdir())


def test_export_that_would_not_fit_and_huge_inertia(files, tmp_path):
    res = run(
        "export", files / "p.h5", "-o", tmp_path / "k.csv", "--format", "matrix", "--rate", "0.01"
    )
    assert_one_line_error(res, "at least 2")
    inertia = tmp_path / "m.csv"
    inertia.write_text("1e308,0,0\n0,1e308,0\n0,0,1e308\n")
    res = run(
        "export",
        files / "p.h5",
        "-o",
        tmp_path / "k.csv",
        "--format",
        "matrix",
        "--inertia",
        inertia,
    )
    assert_one_line_error(res, str(inertia), "physical range")
    assert not (tmp_path / "k.csv").exists()


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("[method]\nrate_hz = " + "9" * 5000 + "\n", "integer"),
        ("[method]\nrate_hz = 1e9\n", "key method.rate_hz"),
        ("[haptic]\nforce_max_n = 1e308\n", "key haptic.force_max_n"),
        ("[method]\nwindow_s = 100000.0\n", "key method.window_s"),
    ],
)
def test_unbounded_parameters_are_refused(tmp_path, text, needle):
    toml = tmp_path / "p.toml"
    toml.write_text(text)
    assert_one_line_error(run("inspect", toml), str(toml), needle)
    res = run("compute", FIG3_CSV, "-o", tmp_path / "o.h5", "--params", toml)
    assert_one_line_error(res, needle)


def test_huge_positions_are_refused_with_their_line(tmp_path):
    from conftest import write_csv

    t = np.arange(300) / 100.0
    rows = np.column_stack([t, np.full((300, 3), 0.5), np.full((300, 3), 0.5)])
    rows[150, 1] = 1e6  # an outlier of a million metres
    write_csv(tmp_path / "o.csv", "t,marker_x,marker_y,marker_z,ee_x,ee_y,ee_z", rows)
    res = run("compute", tmp_path / "o.csv", "-o", tmp_path / "p.h5")
    assert_one_line_error(res, "beyond any reach", "line")
    write_csv(tmp_path / "traj.csv", "t,x,y,z", np.array([[0, 0, 0, 0], [1, 1e308, 0, 0]]))
    res = run("compute", FIG3_CSV, "-o", tmp_path / "p.h5", "--trajectory", tmp_path / "traj.csv")
    assert_one_line_error(res, "traj.csv", "beyond any reach")
    assert not (tmp_path / "p.h5").exists()


def test_references_repetitions_are_bounded(tmp_path):
    res = run("references", "icar2021", "-o", tmp_path / "r.toml", "--repetitions", "100000000")
    assert res.returncode == 2 and not (tmp_path / "r.toml").exists()


def test_a_full_disk_is_one_error_line_and_leaves_nothing(big_session, tmp_path):
    """ENOSPC/EFBIG without root: a file-size limit (RLIMIT_FSIZE) in the child."""
    import resource

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (300_000, 300_000))

    res = subprocess.run(
        [WIGGLE, "compute", str(big_session), "-o", str(tmp_path / "p.h5")],
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=limit,
    )
    assert_one_line_error(res, "disk is full or a file-size limit")  # exit 1, not a crash
    assert list(tmp_path.iterdir()) == []


def test_profiles_without_trial_ends_or_rows(files, tmp_path):
    from test_export_support import write_profile

    bad = tmp_path / "no_t_end.h5"
    shutil.copy(files / "p.h5", bad)
    with h5py.File(bad, "r+") as f:
        g = f.require_group("trials")
        for name, data in (("trial", [0]), ("t_start", [0.0]), ("reference", [b"r"])):
            if name not in g:
                g.create_dataset(name, data=np.array(data))
        if "t_end" in g:
            del g["t_end"]
    for command in (
        ("inspect", bad),
        ("score", bad),
        ("export", bad, "--check-only", "--format", "matrix"),
    ):
        assert_one_line_error(run(*command), str(bad), "/trials/t_end")
    empty = write_profile(tmp_path / "empty.h5", np.zeros(0), np.zeros((0, 3, 3)))
    res = run("export", empty, "-o", tmp_path / "e.csv", "--format", "matrix")
    assert_one_line_error(res, "0 samples")
    assert not (tmp_path / "e.csv").exists()


def test_a_non_finite_computed_value_never_reaches_the_profile(tmp_path, monkeypatch):
    """The writer's last gate: were the kernel ever to give a NaN, nothing is written."""
    import wiggle.compute as compute_module
    from wiggle.errors import WiggleError

    real = compute_module.haptic_stiffness

    def poisoned(k, *args):
        out = real(k, *args)
        out[len(out) // 2, 1, 2] = np.nan
        return out

    monkeypatch.setattr(compute_module, "haptic_stiffness", poisoned)
    with pytest.raises(WiggleError, match=r"NaN or Inf haptic_stiffness at profile row \d+"):
        compute_profile(FIG3_CSV, tmp_path / "p.h5")
    assert list(tmp_path.iterdir()) == []
