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
