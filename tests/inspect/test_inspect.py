"""``wiggle inspect`` on every kind of file, through the real console script."""

from __future__ import annotations

import re
import tomllib

import pytest
from conftest import (
    FIG3_CSV,
    PRESETS,
    assert_one_line_error,
    make_samples,
    wiggle_session_csv,
    write_csv,
)

from wiggle.compute import compute_profile
from wiggle.files.profile import FORMAT_VERSION as PROFILE_VERSION
from wiggle.files.session import (
    Session,
    SessionInfo,
    SessionWriter,
    events_from_buttons,
    write_session,
)
from wiggle.params import Params


def fact(output: str, label: str, value: str) -> bool:
    """Whether the table row ``label | value`` appears (any box-drawing between them)."""
    return re.search(rf"{re.escape(label)}[\s│|]+{re.escape(value)}", output) is not None


def test_inspect_session(tmp_path, wiggle):
    samples = make_samples(n=300)
    events = events_from_buttons(samples.t, samples.buttons, ["r1", "r2", "r3"])
    f = tmp_path / "s.h5"
    info = SessionInfo(source="sim", rate_hz=100.0, participant="P07", seed=42)
    write_session(f, Session(samples, info, events), Params())
    res = wiggle("inspect", f)
    assert res.returncode == 0, res.stderr
    out = res.stdout
    assert "wiggle-session v2" in out
    assert fact(out, "samples", "300")
    assert fact(out, "participant", "P07") and fact(out, "seed", "42")
    assert fact(out, "complete", "yes")
    assert fact(out, "events", str(len(events)))
    assert "2.000" in out and "4.990" in out  # time span
    assert "method.sigma_min_m" in out  # the stored parameters
    assert "trials (2)" in out and "r1" in out and "r2" in out
    assert res.stderr.strip() == ""


def test_inspect_incomplete_session(tmp_path, wiggle):
    f = tmp_path / "crashed.h5"
    w = SessionWriter(f, SessionInfo(rate_hz=100.0), Params())
    w.append(make_samples(n=77))
    w.close(complete=False)
    res = wiggle("inspect", f)
    assert res.returncode == 0, res.stderr
    assert fact(res.stdout, "samples", "77")
    assert fact(res.stdout, "complete", "no")
    assert "warning:" in res.stderr and "complete" in res.stderr


def test_inspect_profile(tmp_path, wiggle):
    out = tmp_path / "fig3.h5"
    compute_profile(FIG3_CSV, out)
    res = wiggle("inspect", out)
    assert res.returncode == 0, res.stderr
    o = res.stdout
    assert f"wiggle-profile v{PROFILE_VERSION}" in o
    assert fact(o, "samples", "1000")
    assert fact(o, "window", "100 samples")
    assert fact(o, "valid", "90.1 %")  # 901 of 1000 samples past warm-up
    assert fact(o, "K_xx", "600.0 – 1000.0 N/m")
    assert fact(o, "K_yy", "1000.0 – 1000.0 N/m")
    assert str(FIG3_CSV) in o


@pytest.mark.parametrize("preset", PRESETS, ids=[p.name for p in PRESETS])
def test_inspect_presets(wiggle, preset):
    res = wiggle("inspect", preset)
    assert res.returncode == 0, res.stderr
    o = res.stdout
    data = tomllib.loads(preset.read_text())
    if "reference" in data:
        assert "reference set" in o
        assert fact(o, "references", str(len(data["reference"])))
    else:
        assert "wiggle-params (TOML)" in o
        m = data["method"]
        assert fact(o, "sigma range", f"{m['sigma_min_m']:g} – {m['sigma_max_m']:g} m")
        samples = round(m["window_s"] * m["rate_hz"])
        assert f"{samples} samples" in o


def test_inspect_csv(wiggle):
    res = wiggle("inspect", FIG3_CSV)
    assert res.returncode == 0, res.stderr
    assert "session CSV" in res.stdout and "(csv)" in res.stdout
    assert fact(res.stdout, "samples", "1000")
    assert fact(res.stdout, "buttons", "no")


def test_inspect_csv_with_buttons_and_mm_warning(tmp_path, wiggle):
    rows = [[i / 100, 30.0, -20.0, 5.0, 1 if i in (40, 41, 90) else 0] for i in range(120)]
    f = write_csv(tmp_path / "b.csv", "t,dev_x,dev_y,dev_z,buttons", rows)
    res = wiggle("inspect", f)
    assert res.returncode == 0, res.stderr
    assert fact(res.stdout, "samples", "120") and fact(res.stdout, "buttons", "yes")
    assert "trials (2)" in res.stdout
    assert "--units mm" in res.stderr


@pytest.mark.parametrize(
    "kind", ["garbage.h5", "garbage.csv", "dir", "other.h5", "empty.csv", "truncated.h5"]
)
def test_inspect_bad_input(tmp_path, wiggle, kind):
    import h5py
    import numpy as np

    f = tmp_path / kind
    if kind.startswith("garbage"):
        f.write_bytes(np.random.default_rng(3).bytes(2000))
    elif kind == "dir":
        f.mkdir()
    elif kind == "other.h5":
        with h5py.File(f, "w") as h:
            h.attrs["format"] = "something-else"
    elif kind == "empty.csv":
        f.write_text("")
    else:
        full = tmp_path / "full.h5"
        write_session(full, Session(make_samples(n=300), SessionInfo()), Params())
        data = full.read_bytes()
        f.write_bytes(data[: len(data) // 2])
    res = wiggle("inspect", f, timeout=20)
    assert_one_line_error(res, str(f))


def test_inspect_bad_csv_names_line(tmp_path, wiggle):
    f = wiggle_session_csv(tmp_path / "s.csv", n=20)
    lines = f.read_text().splitlines()
    lines[10] = lines[10].replace(",", ",x", 1)
    f.write_text("\n".join(lines) + "\n")
    res = wiggle("inspect", f)
    assert_one_line_error(res, str(f), "line 11")
