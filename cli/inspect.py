"""``wiggle inspect``: a summary of any file the tool reads or writes."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.text import Text

from wiggle.inspect.describe import describe
from wiggle_cli.console import out, warn
from wiggle_cli.tables import Table


def inspect(
    file: Path = typer.Argument(
        ...,
        help="Session, profile, parameters, reference set, session CSV, export (CSV, JSON, NPZ, bag, .meta.json) or score report.",
    ),
) -> None:
    """Summarise a wiggle file: format, version, sizes, time span, parameters, trials."""
    d = describe(file)
    for w in d.warnings:
        warn(w)
    version = f" v{d.format_version}" if d.format_version is not None else ""
    # The title on a line of its own: a table's title wraps at the table's width.
    out.print(Text(f"{d.path} — {d.kind} ({d.format}{version})", style="bold"), soft_wrap=True)
    table = Table(show_header=False)
    table.add_column(style="bold")
    table.add_column()
    for label, value in d.facts:
        table.add_row(label, value)
    out.print(table)
    if d.params:
        pt = Table(title="parameters", title_justify="left")
        pt.add_column("key")
        pt.add_column("value")
        for section in ("method", "haptic", "device"):
            values = d.params.get(section, {})
            if not isinstance(values, dict):  # a damaged store: shown as it is
                pt.add_row(section, str(values))
                continue
            for key, value in values.items():
                pt.add_row(
                    f"{section}.{key}", f"{value:.6g}" if isinstance(value, float) else str(value)
                )
        out.print(pt)
    if d.trials:
        tt = Table(title=f"trials ({len(d.trials)})", title_justify="left")
        for col in ("trial", "start [s]", "end [s]", "duration [s]", "reference"):
            tt.add_column(col)
        for tr in d.trials:
            tt.add_row(
                str(tr.trial),
                f"{tr.t_start:.3f}",
                f"{tr.t_end:.3f}",
                f"{tr.t_end - tr.t_start:.3f}",
                tr.reference or "—",
            )
        out.print(tt)
    if d.history:
        ht = Table(title=f"history ({len(d.history)}, oldest first)", title_justify="left")
        for col in ("#", "operation", "arguments", "sources (sha256)"):
            ht.add_column(col)
        for k, entry in enumerate(d.history, 1):
            args = entry.get("arguments") or {}
            sources = entry.get("sources") or []
            ht.add_row(
                str(k),
                str(entry.get("operation", "?")),
                "\n".join(_argument_lines(args)) or "—",
                "\n".join(
                    f"{src.get('path', '?')} ({str(src.get('sha256', ''))[:12]})"
                    for src in sources
                    if isinstance(src, dict)
                )
                or "—",
            )
        out.print(ht)


def _argument_lines(args: dict) -> list[str]:
    """One line per argument; a list (an edit's operations) one line per item."""
    import json

    lines = []
    for key, value in args.items():
        if isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            lines.append(f"{key}:")
            lines += [f"  {json.dumps(v)}" for v in value]
        else:
            lines.append(f"{key} = {value}")
    return lines
