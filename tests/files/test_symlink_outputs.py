"""A symbolic link at the output name: a dangling one is an existing name, refused without
--force and named as a link (before, it was silently replaced by a new file)."""

from __future__ import annotations

import os

from conftest import assert_one_line_error, wiggle_session_csv


def test_a_dangling_link_at_the_output_is_refused_without_force(tmp_path, wiggle):
    csv = wiggle_session_csv(tmp_path / "s.csv", n=200)
    link = tmp_path / "p.h5"
    os.symlink(tmp_path / "nowhere" / "p.h5", link)
    res = wiggle("compute", csv, "-o", link)
    assert_one_line_error(res, str(link), "symbolic link", "--force")
    assert link.is_symlink() and not link.exists()  # left as it was
    res = wiggle("compute", csv, "-o", link, "--force")
    assert res.returncode == 0, res.stderr
    assert link.exists() and not link.is_symlink()  # replaced by the output, as --force says
