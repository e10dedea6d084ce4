"""The limits a command checks on what it reads hold for what it writes: a splice cannot
carry K past the output's own bounds, a time scale cannot make a rate past the limit, a
prior with other bounds is refused (the refined K would leave the session's)."""

from __future__ import annotations

import pytest
from conftest import assert_one_line_error, wiggle_session_csv


@pytest.fixture
def two(tmp_path, wiggle):
    csv = wiggle_session_csv(tmp_path / "s.csv", n=400)
    wide = tmp_path / "wide.toml"
    wide.write_text("[method]\nk_min_n_per_m = 100.0\nk_max_n_per_m = 5000.0\n", encoding="utf-8")
    assert wiggle("compute", csv, "-o", tmp_path / "p.h5").returncode == 0
    res = wiggle("compute", csv, "-o", tmp_path / "wide.h5", "--params", wide)
    assert res.returncode == 0, res.stderr
    return tmp_path


def test_a_splice_cannot_carry_k_past_the_output_s_bounds(two, wiggle):
    res = wiggle("edit", two / "p.h5", "-o", two / "e.h5", "--splice", f"{two / 'wide.h5'}@0.5:3")
    assert_one_line_error(res, "outside the file's own bounds [100, 1000] N/m")
    assert not (two / "e.h5").exists()


def test_a_time_scale_cannot_make_a_rate_past_the_limit(two, wiggle):
    res = wiggle("edit", two / "p.h5", "-o", two / "e.h5", "--time-scale", "1e-6")
    assert_one_line_error(res, "above the limit 100000 Hz")
    assert not (two / "e.h5").exists()


def test_a_prior_with_other_bounds_is_refused(two, wiggle):
    res = wiggle(
        "record", "-o", two / "r.h5", "--fast", "--duration", "2", "--prior", two / "wide.h5"
    )
    assert_one_line_error(res, "stiffness bounds [100, 5000]", "[100, 1000]")
    assert not (two / "r.h5").exists()


def test_compose_of_a_single_common_sample_is_refused(tmp_path, wiggle):
    """Two demonstrations that share one sample make no profile (export needs two rows)."""
    import numpy as np
    from conftest import write_csv

    t = np.arange(200) / 100.0
    rows = np.column_stack([t, 0.01 * np.sin(9 * t), np.zeros((200, 5))])
    write_csv(tmp_path / "a.csv", "t,marker_x,marker_y,marker_z,ee_x,ee_y,ee_z", rows)
    later = rows.copy()
    later[:, 0] += t[-1]  # starts at a's last sample
    write_csv(tmp_path / "b.csv", "t,marker_x,marker_y,marker_z,ee_x,ee_y,ee_z", later)
    from wiggle.compute import compute_profile

    compute_profile(tmp_path / "a.csv", tmp_path / "a.h5")
    compute_profile(tmp_path / "b.csv", tmp_path / "b.h5")
    res = wiggle("compose", tmp_path / "a.h5", tmp_path / "b.h5", "-o", tmp_path / "c.h5")
    assert_one_line_error(res, "single sample", "at least 2")
    assert not (tmp_path / "c.h5").exists()
