"""The command starts at once: ``wiggle --version`` and ``wiggle --help`` import no command's
module, and so none of the heavy libraries; every command still runs and lists its line."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

HEAVY = ("numpy", "scipy", "h5py", "rosbags", "rerun", "mujoco", "matplotlib")


def test_the_cli_module_imports_no_heavy_library():
    code = (
        "import json, sys, time\n"
        "t = time.perf_counter()\n"
        "import wiggle_cli.app\n"
        "dt = time.perf_counter() - t\n"
        "print(json.dumps([dt, sorted({m.split('.')[0] for m in sys.modules})]))\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    seconds, modules = json.loads(res.stdout)
    heavy = sorted(set(HEAVY) & set(modules))
    assert not heavy, f"wiggle_cli.app imports {heavy}"
    # A generous bound on a shared machine; the figure itself is about 0.07 s.
    assert seconds < 1.5


def test_version_and_help_start_quickly(wiggle):
    for args in (("--version",), ("--help",)):
        started = time.monotonic()
        res = wiggle(*args)
        assert res.returncode == 0, res.stderr
        assert time.monotonic() - started < 3.0  # about 0.2 s here; generous for a busy host
    assert "simulate" in wiggle("--help").stdout


@pytest.mark.parametrize("name", sorted(__import__("wiggle_cli.app").app.COMMANDS))
def test_each_command_s_listed_line_is_its_own_description(name):
    """The line ``wiggle --help`` lists without importing is the command's docstring's first
    paragraph (or its group's help), whitespace aside."""
    from wiggle_cli.app import COMMANDS, load_command

    command = load_command(name)
    first = " ".join((command.help or "").split("\n\n")[0].split())
    assert " ".join(COMMANDS[name][3].split()) == first
