"""Output readable at 80 columns: numbers are never cut (tables fold their text and wrap
like a page instead of eliding), paths and presets are shown as a user names them."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

WIGGLE = str(Path(sys.executable).parent / "wiggle")


def run(*args, cwd=None, columns=80):
    env = dict(os.environ, COLUMNS=str(columns), NO_COLOR="1", TERM="dumb")
    return subprocess.run(
        [WIGGLE, *map(str, args)], capture_output=True, text=True, env=env, cwd=cwd, timeout=300
    )


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    d = tmp_path_factory.mktemp("narrow")
    res = run(
        "record", "-o", d / "s.h5", "--fast", "--references", "icar2021",
        "--params", "study-icar2021", "--duration", "40",
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    res = run("compute", d / "s.h5", "-o", d / "p.h5", "--params", "study-icar2021")
    assert res.returncode == 0, res.stderr
    return d, res.stdout


def test_score_at_80_columns_cuts_no_number(study):
    d, _ = study
    res = run("score", d / "p.h5")
    assert res.returncode == 0, res.stderr
    assert "…" not in res.stdout
    assert max(len(line) for line in res.stdout.splitlines()) <= 80
    # every figure of the machine-readable report is in the text, whole
    wide = run("score", d / "p.h5", "--format", "csv")
    assert wide.returncode == 0, wide.stderr
    header, *rows = [line.split(",") for line in wide.stdout.strip().splitlines()]
    column = header.index("size_accuracy_pct")
    text = res.stdout.replace("│", " ")
    for row in rows:
        assert f"{float(row[column]):.2f}" in text


def test_a_preset_is_named_not_its_installed_path(study):
    _, stdout = study
    flat = " ".join(stdout.replace("│", " ").split())
    assert "preset study-icar2021" in flat and "site-packages" not in stdout


def test_a_table_wrapped_in_parts_keeps_its_sections_and_row_styles():
    from rich.console import Console

    from wiggle_cli.tables import Table

    t = Table(title="t", pad_edge=False)
    for name in ["name", *(f"value {k}" for k in range(8))]:
        t.add_column(name)
    t.add_row("a", *(f"{k}.125" for k in range(8)), end_section=True)
    t.add_row("b", *(f"{k}.5" for k in range(8)), style="red")
    console = Console(width=50, record=True, force_terminal=True, color_system="truecolor")
    console.print(t)
    text = console.export_text(clear=False)
    assert text.count("name") >= 2  # wrapped: the first column in front of each part
    for k in range(8):
        assert f"{k}.125" in text and f"{k}.5" in text  # whole
    assert text.count("├") >= 2  # the section line after row a, in every part
    styled = console.export_text(styles=True)
    assert styled.count("\x1b[31m") >= 2  # row b red in both parts
