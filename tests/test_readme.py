"""The README's examples are tests: every shell block of README.md and docs/*.md, run in order
in one fresh directory with the installed ``wiggle``, as a newcomer would type them.

Markers the text itself carries (so a reader sees them too):

* ``<!-- not run: REASON -->`` on the line before a block: the block is not run (it installs
  packages, needs the repository's own scripts, or runs for minutes);
* ``# not run: REASON`` at the end of a line: that line is not run (it opens a window, needs
  a device, ROS or a controller);
* ``# exits N: REASON`` at the end of a line: that line must exit with status N.

The one substitution: ``--source openhaptics`` (a 3D Systems Touch) runs as ``--source sim
--fast``. Every other line must be a ``wiggle`` command; a line of another program without
a marker fails the test, so an example cannot silently stop being checked.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
DOCUMENTS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
NOT_RUN_BLOCK = re.compile(r"^<!--\s*not run:\s*(.+?)\s*-->\s*$")
NOT_RUN_LINE = re.compile(r"#\s*not run:\s*\S")
EXITS = re.compile(r"#\s*exits (\d+):\s*\S")


@dataclass(frozen=True)
class Example:
    """One command line of a document: where it is, what runs, the status it must end with."""

    where: str
    command: str
    status: int


def examples() -> tuple[list[Example], list[str]]:
    """The lines to run, in order, and the unmarked lines of other programs (errors)."""
    run, unmarked = [], []
    for doc in DOCUMENTS:
        lines = doc.read_text(encoding="utf-8").splitlines()
        i = 0
        while i < len(lines):
            if lines[i].strip() != "```bash":
                i += 1
                continue
            skip = i > 0 and NOT_RUN_BLOCK.match(lines[i - 1].strip())
            j = i + 1
            block: list[tuple[int, str]] = []
            while lines[j].strip() != "```":
                block.append((j + 1, lines[j]))
                j += 1
            i = j + 1
            if skip:
                continue
            k = 0
            while k < len(block):
                number, text = block[k]
                while text.rstrip().endswith("\\") and k + 1 < len(block):
                    k += 1
                    text = text.rstrip()[:-1] + " " + block[k][1].strip()
                k += 1
                stripped = text.strip()
                where = f"{doc.name}:{number}"
                if not stripped or stripped.startswith("#") or NOT_RUN_LINE.search(stripped):
                    continue
                status = int(EXITS.search(stripped).group(1)) if EXITS.search(stripped) else 0
                command = stripped.replace(".venv/bin/wiggle", "wiggle")
                if not command.startswith("wiggle "):
                    unmarked.append(f"{where}: {stripped}")
                    continue
                command = re.sub(r"--source openhaptics(:\S+)?", "--source sim --fast", command)
                run.append(Example(where, command, status))
    return run, unmarked


def test_every_line_is_run_or_says_why_not():
    run, unmarked = examples()
    assert run, "no examples found"
    assert not unmarked, "lines of other programs without a '# not run: why' marker:\n" + (
        "\n".join(unmarked)
    )


@pytest.mark.skipif(
    not (Path(sys.executable).parent / "wiggle").exists(), reason="wiggle is not installed"
)
def test_the_examples_run_in_order_in_one_directory(tmp_path):
    pytest.importorskip("mujoco")
    pytest.importorskip("matplotlib")
    pytest.importorskip("rerun")
    run, _ = examples()
    env = dict(
        os.environ,
        PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
        COLUMNS="100",
        NO_COLOR="1",
        MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"),
    )
    env.pop("DISPLAY", None)
    log = []
    for ex in run:
        started = time.monotonic()
        res = subprocess.run(
            ["bash", "-c", ex.command],
            cwd=tmp_path,
            env=env,
            capture_output=True,
            text=True,
            timeout=600,
            stdin=subprocess.DEVNULL,
        )
        log.append(f"{time.monotonic() - started:6.1f} s  {ex.where}  {ex.command}")
        assert res.returncode == ex.status, (
            f"{ex.where}: `{ex.command}` exited {res.returncode}, the text says "
            f"{ex.status}\n{res.stderr[-2000:]}\n{res.stdout[-1000:]}\n" + "\n".join(log)
        )
    print("\n".join(log))
