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


def _help(*args: str, columns: int = 100) -> str:
    from typer.testing import CliRunner

    from wiggle_cli.app import app

    env = {"COLUMNS": str(columns), "NO_COLOR": "1"}
    res = CliRunner().invoke(app, [*args, "--help"], env=env)
    assert res.exit_code == 0, res.output
    return res.output


def _every_command() -> list[tuple[str, ...]]:
    from wiggle_cli.app import COMMANDS, load_command

    out = []
    for name, (_, _, kind, _) in COMMANDS.items():
        out.append((name,))
        if kind == "group":
            out += [(name, sub) for sub in load_command(name).list_commands(None)]
    return out


@pytest.mark.parametrize("args", _every_command(), ids=lambda a: " ".join(a))
def test_help_names_values_not_python_types(args):
    text = _help(*args)
    for word in ("<bool>", "<path>", "<float>", "<int>", "<str>", "<list", "{"):
        assert word not in text, (word, args)
    # at 80 columns nothing is cut: words too wide for their column fold
    assert "…" not in _help(*args, columns=80), args
    usage = next(line for line in text.splitlines() if "Usage:" in line)
    assert usage.split("[OPTIONS]")[-1].strip() == usage.split("[OPTIONS]")[-1].strip().upper()


def test_export_help_reads_in_sections_with_its_defaults_whole():
    text = _help("export")
    for panel in ("Output", "Time", "Damping", "Pose and frames", "Controller"):
        assert f"─ {panel} ─" in text, panel
    flat = " ".join(text.replace("│", " ").split())
    # the default's text stays (rich took "[default: ...]" for markup and printed "Encoding .")
    assert "Encoding [default: from" in flat and "rosbag2]." in flat and "Encoding ." not in flat
    assert "--orientation QX,QY,QZ,QW" in flat and "--at X,Y,Z" in flat
