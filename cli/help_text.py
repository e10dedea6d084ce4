"""How ``--help`` names values: what a value is (``FILE``, ``SECONDS``, ``QX,QY,QZ,QW``), not
its Python type (typer prints ``<bool>``, ``<path>``, ``<float>``).

:func:`install` sets the rule once, for every command: a flag shows no value; an option's
own ``metavar`` wins; else :data:`METAVARS` by option name; else the type's word
(``FILE``/``DIR`` for paths, ``NUMBER``, ``INTEGER``, ``TEXT``, the choices). Arguments are
named in capitals, in the usage line too (``wiggle export [OPTIONS] PROFILE``).
"""

from __future__ import annotations

from typing import Any

from typer.core import TyperArgument, TyperOption

#: The value of each option that has one meaning across commands (units in the name).
METAVARS = {
    "--at": "X,Y,Z",
    "--orientation": "QX,QY,QZ,QW",
    "--rate": "HZ",
    "--rate-hz": "HZ",
    "--time-scale": "F",
    "--damping-ratio": "ZETA",
    "--mass": "KG",
    "--inertia": "FILE",
    "--robot": "panda|FILE.xml",
    "--rotational-stiffness": "NM_PER_RAD",
    "--filter-time-constant": "SECONDS",
    "--ramp-in": "SECONDS",
    "--duration": "SECONDS",
    "--every": "SECONDS",
    "--probe-every": "SECONDS",
    "--probe-at": "T1,T2,...",
    "--probe-force": "NEWTONS",
    "--tolerance": "SHARE",
    "--tool-offset": "METRES",
    "--seed": "INTEGER",
    "--jobs": "N",
    "--trials": "N",
    "--repetitions": "N",
    "--params": "PRESET|FILE",
    "--references": "PRESET|FILE",
    "--trajectory": "FILE",
    "--prior": "PROFILE",
    "--participant": "NAME",
    "--namespace": "/NAME",
    "--frame-id": "FRAME",
    "--start-time": "now|0|ISO-TIME",
    "--source": "SOURCE",
    "--viewer": "spawn|web|FILE.rrd",
    "--output": "FILE",
    "--out-dir": "DIR",
    "--size": "WxH",
    "--dpi": "DPI",
}


def _option_metavar(param: Any, ctx: Any) -> str | None:
    if param.metavar is not None:
        return str(param.metavar)
    if param.is_flag or param.count:
        return None
    for opt in param.opts:
        if opt in METAVARS:
            return METAVARS[opt]
    label = _TYPER_DISPLAY(param, ctx)
    if label is None:
        return None
    word = label.strip("<>")
    if "|" in word:
        return word  # the choices themselves
    if word in ("path", "file", "Path"):
        name = (param.name or "").lower()
        word = "DIR" if name.endswith("dir") or "directory" in name else "FILE"
    else:
        word = {"float": "NUMBER", "int": "INTEGER", "str": "TEXT"}.get(word, word.upper())
    return word + ("..." if param.nargs != 1 else "")


_TYPER_DISPLAY = TyperOption.display_type


def _argument_name(self: Any) -> str:
    return str(self.metavar) if self.metavar is not None else str(self.name).upper()


def _argument_usage(self: Any) -> str:
    name = self.display_name_raw
    if not self.required:
        name = f"[{name}]"
    return name + ("..." if self.nargs != 1 else "")


def _folding(make: Any) -> Any:
    """typer's help text, folded where a word is wider than its column (rich elides it:
    ``openhaptics[:DEVI…``)."""

    def make_text(*args: Any, **kwargs: Any) -> Any:
        text = make(*args, **kwargs)
        if hasattr(text, "overflow"):
            text.overflow = "fold"
        return text

    return make_text


def install() -> None:
    """Apply the rule to every typer option and argument of this process."""
    import typer.rich_utils as rich_utils

    rich_utils._make_rich_text = _folding(rich_utils._make_rich_text)
    parameter_help = rich_utils._get_parameter_help

    def folded_parameter_help(*args: Any, **kwargs: Any) -> Any:
        help_columns = parameter_help(*args, **kwargs)
        for item in getattr(help_columns, "renderables", ()):
            if hasattr(item, "overflow"):
                item.overflow = "fold"  # the default's text too: "[default: …]"
        return help_columns

    rich_utils._get_parameter_help = folded_parameter_help
    TyperOption.display_type_rich = _option_metavar  # type: ignore[method-assign,assignment]
    TyperArgument.display_name_raw = property(_argument_name)  # type: ignore[assignment,method-assign]
    TyperArgument._usage_display_name = _argument_usage  # type: ignore[method-assign]
    TyperArgument.display_type_rich = lambda self, ctx: None  # type: ignore[method-assign,assignment]
