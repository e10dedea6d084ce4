"""Line numbers in CSV errors count newlines only."""

from __future__ import annotations

from conftest import assert_one_line_error


def test_a_comment_with_a_form_feed_or_line_separator_keeps_the_line_numbers(tmp_path, wiggle):
    """Only newlines end lines: a form feed or U+2028 in a comment neither splits it nor
    shifts the line a later error names."""
    text = (
        "# recorded\u2028by hand\x0cthen saved\n"
        "t,marker_x,marker_y,marker_z,ee_x,ee_y,ee_z\n"
        + "".join(f"{i / 100},0.01,0,0,0,0,0\n" for i in range(150))
        + "1.5,0.01,0,0,0,0\n"  # line 153: one value short
    )
    f = tmp_path / "s.csv"
    f.write_text(text, encoding="utf-8")
    res = wiggle("compute", f, "-o", tmp_path / "p.h5")
    assert_one_line_error(res, str(f), "line 153")


def test_a_time_past_the_limit_names_the_file_and_line_before_any_work(tmp_path, wiggle):
    rows = [f"{i / 100},0.01,0,0,0,0,0\n" for i in range(150)]
    rows[120] = "1e10,0.01,0,0,0,0,0\n"  # line 122: past MAX_TIME_S (and out of order)
    f = tmp_path / "s.csv"
    f.write_text("t,marker_x,marker_y,marker_z,ee_x,ee_y,ee_z\n" + "".join(rows))
    for args in (("compute", f, "-o", tmp_path / "p.h5"),
                 ("record", "-o", tmp_path / "r.h5", "--source", f"csv:{f}", "--fast")):  # fmt: skip
        assert_one_line_error(wiggle(*args), str(f), "line 122", "beyond the limit")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.csv"]
