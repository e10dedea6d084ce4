"""Option values the commands share the parsing of."""

from __future__ import annotations

import typer


def comma_floats(text: str, names: str, option: str, count: int | None = None) -> tuple[float, ...]:
    """``"0.5,0,0.4"`` -> ``(0.5, 0.0, 0.4)``: numbers separated by commas, ``count`` of them
    (any number when None); else a usage error ``expected NAMES, got TEXT`` for ``option``."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if not values or (count is not None and len(values) != count):
        raise typer.BadParameter(f"expected {names}, got {text!r}", param_hint=option)
    return values
