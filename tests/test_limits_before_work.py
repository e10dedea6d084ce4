"""Limits and option values are refused before any work, one usage line (exit 2), nothing
written: an endless --fast recording, a trail of a billion ellipsoids, an infinite
tolerance, a --references that would be silently ignored."""

from __future__ import annotations

import pytest
from conftest import wiggle_session_csv


def one_usage_line(res, *needles):
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.returncode == 2 and len(lines) == 1, (res.returncode, res.stderr)
    for n in needles:
        assert n in lines[0], (n, lines[0])


@pytest.mark.parametrize("duration", ["inf", "1e12", "nan"])
def test_record_refuses_a_duration_past_the_time_limit(wiggle, tmp_path, duration):
    res = wiggle("record", "-o", tmp_path / "s.h5", "--fast", "--duration", duration, timeout=30)
    one_usage_line(res, "--duration")
    assert not list(tmp_path.iterdir())


def test_view_refuses_a_trail_past_its_limit(wiggle, tmp_path):
    pytest.importorskip("rerun")
    from wiggle.compute import compute_profile

    compute_profile(wiggle_session_csv(tmp_path / "s.csv", n=300), tmp_path / "p.h5")
    res = wiggle("view", tmp_path / "p.h5", "-o", tmp_path / "v.rrd", "--every", "1e-9")
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.returncode == 1 and len(lines) == 1 and "at most 10000" in lines[0], res.stderr
    assert not (tmp_path / "v.rrd").exists()


def test_compose_options_out_of_range_are_usage_errors(wiggle, tmp_path):
    a = wiggle_session_csv(tmp_path / "a.csv", n=200)
    b = wiggle_session_csv(tmp_path / "b.csv", n=200, seed=2)
    one_usage_line(wiggle("compose", a, b, "-o", tmp_path / "c.h5", "--tolerance", "inf"), "finite")
    one_usage_line(
        wiggle("compose", a, b, "-o", tmp_path / "c.h5", "--references", "icar2021"),
        "--reference ID",
    )
    assert not (tmp_path / "c.h5").exists()
