"""The plotting machinery every plot shares: the optional matplotlib import, figures without
global state, the output format from the file's suffix, and atomic writing.

matplotlib is an optional extra (``pip install "wiggle[plot]"``): it is imported only here,
lazily, when a plot is drawn, so the rest of the library (and the CLI) works without it.
Figures are :class:`matplotlib.figure.Figure` objects on an Agg canvas, never pyplot: no
global figure registry, no interactive backend, nothing that needs a display.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

from wiggle.errors import InputError, WiggleError
from wiggle.files.output import atomic_output, check_output

if TYPE_CHECKING:  # only for annotations: importing matplotlib here would make it required
    from matplotlib.figure import Figure

#: Output suffix (lower case) -> matplotlib format name.
FORMATS = {".png": "png", ".svg": "svg", ".pdf": "pdf"}

#: What to run when matplotlib is missing.
INSTALL_HINT = 'pip install "wiggle[plot]" (in a checkout: .venv/bin/pip install -e ".[plot]")'

#: Metadata that would make two renderings of the same figure differ (dates), left out so
#: that regenerated figures diff cleanly.
_METADATA: dict[str, dict[str, Any]] = {
    "png": {"Software": None},
    "svg": {"Date": None},
    "pdf": {"CreationDate": None},
}


class PlotDependencyError(WiggleError):
    """matplotlib (the ``plot`` extra) is not installed."""

    def __init__(self, missing: str = "matplotlib") -> None:
        super().__init__(f"plotting needs {missing}, which is not installed: {INSTALL_HINT}")


def require_matplotlib() -> ModuleType:
    """Import matplotlib (with its Agg canvas and mplot3d) or fail with the install hint.

    Returns
    -------
    The ``matplotlib`` module.

    Raises
    ------
    PlotDependencyError
        when matplotlib cannot be imported.
    """
    try:
        import matplotlib
        import matplotlib.backends.backend_agg  # the canvas every figure uses
        import mpl_toolkits.mplot3d  # noqa: F401  (registers the "3d" projection)
    except ImportError as exc:
        raise PlotDependencyError(getattr(exc, "name", None) or "matplotlib") from None
    return matplotlib


def image_format(path: str | Path) -> str:
    """The image format named by an output file's suffix.

    Parameters
    ----------
    path : the output file.

    Returns
    -------
    ``"png"``, ``"svg"`` or ``"pdf"``.

    Raises
    ------
    InputError
        for any other suffix (one line, listing the ones that work).
    """
    path = Path(path)
    fmt = FORMATS.get(path.suffix.lower())
    if fmt is None:
        got = f"suffix {path.suffix!r}" if path.suffix else "no suffix"
        raise InputError(path, f"cannot write an image with {got}; use .png, .svg or .pdf")
    return fmt


def check_plot_output(path: str | Path, force: bool) -> str:
    """Check an output before any work: a known image suffix, and writable without
    overwriting (unless ``force``).

    Returns
    -------
    The image format (see :func:`image_format`).

    Raises
    ------
    InputError, OutputExistsError
    """
    fmt = image_format(path)
    check_output(path, force)
    return fmt


@dataclass(frozen=True)
class FigureSize:
    """A figure's size.

    Attributes
    ----------
    width_in, height_in : size in inches, > 0.
    dpi : dots per inch of raster output (PNG), > 0; the pixel size is inches x dpi.
    """

    width_in: float = 8.0
    height_in: float = 5.0
    dpi: float = 100.0

    def __post_init__(self) -> None:
        for name in ("width_in", "height_in", "dpi"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")

    @property
    def pixels(self) -> tuple[int, int]:
        """(width, height) of a PNG in pixels (what Agg renders: inches x dpi, rounded)."""
        return (round(self.width_in * self.dpi), round(self.height_in * self.dpi))


@dataclass(frozen=True)
class PlotResult:
    """What a plot function wrote.

    Attributes
    ----------
    output : the file written.
    format : ``"png"``, ``"svg"`` or ``"pdf"``.
    size : the figure's size (PNG pixels = ``size.pixels``).
    description : one line saying what was drawn.
    warnings : one line each: what the plot had to leave out or fall back on.
    """

    output: Path
    format: str
    size: FigureSize
    description: str
    warnings: tuple[str, ...] = ()


def new_figure(size: FigureSize) -> Figure:
    """A figure on its own Agg canvas, with constrained layout (labels never overlap).

    Raises
    ------
    PlotDependencyError
        when matplotlib is missing.
    """
    require_matplotlib()
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(size.width_in, size.height_in), dpi=size.dpi, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig: Figure, path: str | Path, force: bool = False) -> str:
    """Write a figure to ``path`` atomically, in the format its suffix names.

    The temporary file :func:`wiggle.files.output.atomic_output` writes to ends in ``.part``, so
    the format is passed to matplotlib explicitly rather than left to its suffix guess.

    Parameters
    ----------
    fig : the figure.
    path : the output file (``.png``, ``.svg`` or ``.pdf``).
    force : overwrite an existing file.

    Returns
    -------
    The format written.

    Raises
    ------
    InputError, OutputExistsError
    """
    fmt = image_format(path)
    with atomic_output(path, force) as tmp:
        # No bbox_inches="tight": it would change the pixel size away from inches x dpi.
        fig.savefig(tmp, format=fmt, dpi=fig.dpi, metadata=_METADATA[fmt])
    return fmt
