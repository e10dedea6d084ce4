"""The live view of ``wiggle record``: what the operator sees besides the robot (paper II-B)."""

from __future__ import annotations

import numpy as np
from rich.console import Group
from rich.panel import Panel
from rich.text import Text

from wiggle.recorder import LiveStatus
from wiggle_cli.tables import Table

BAR_WIDTH = 30


def _bar(value: float, low: float, high: float, style: str) -> Text:
    frac = 0.0 if high <= low else float(np.clip((value - low) / (high - low), 0.0, 1.0))
    filled = round(frac * BAR_WIDTH)
    return Text("█" * filled + "·" * (BAR_WIDTH - filled), style=style)


def _distance_style(distance: float, max_distance: float) -> str:
    """Green at the end-effector, red at the largest meaningful wiggle (paper II-B)."""
    frac = float(np.clip(distance / max_distance, 0.0, 1.0)) if max_distance > 0 else 0.0
    r, g = round(255 * frac), round(255 * (1.0 - frac))
    return f"rgb({r},{g},0)"


def _direction(v: np.ndarray) -> str:
    return "(" + ", ".join(f"{x:+.2f}" for x in v) + ")"


def render_status(s: LiveStatus, k_min: float, k_max: float) -> Panel:
    """A panel with stiffness bars, ellipsoids, accuracies, marker distance, force and timing."""
    head = Text()
    if s.trials_total:
        head.append(
            f"trial {min(s.trial + 1, s.trials_total)} of {s.trials_total}   ", style="bold"
        )
    else:
        head.append("free demonstration   ", style="bold")
    head.append(f"t = {s.t:7.2f} s   samples {s.samples}")
    if not s.valid:
        head.append("   warming up (window not full)", style="yellow")

    stiff = Table.grid(padding=(0, 1))
    stiff.add_column(justify="right")
    stiff.add_column()
    stiff.add_column(justify="right")
    for i in range(3):
        stiff.add_row(f"k{i + 1}", _bar(s.gains[i], k_min, k_max, "cyan"), f"{s.gains[i]:7.1f} N/m")

    axes = Table(box=None, pad_edge=False, show_edge=False)
    axes.add_column("axis")
    axes.add_column("commanded [m]", justify="right")
    axes.add_column("direction")
    if s.reference_axes is not None:
        axes.add_column("reference [m]", justify="right")
        axes.add_column("direction")
    for i in range(3):
        row = [f"c{i + 1}", f"{s.axes[i]:.3f}", _direction(s.frame[:, i])]
        if s.reference_axes is not None and s.reference_frame is not None:
            row += [f"{s.reference_axes[i]:.3f}", _direction(s.reference_frame[:, i])]
        axes.add_row(*row)

    facts = Text()
    if s.size_accuracy is not None and s.orientation_accuracy is not None:
        facts.append(
            f"size accuracy {s.size_accuracy:5.1f} %   orientation accuracy {s.orientation_accuracy:5.1f} %\n"
        )
    facts.append("marker distance ")
    facts.append(
        f"{s.marker_distance_m:.3f} m",
        style=_distance_style(s.marker_distance_m, s.marker_distance_max_m),
    )
    facts.append(f"   force {np.linalg.norm(s.force_n):.2f} N {_direction(s.force_n)}\n")
    facts.append(f"loop {s.loop_rate_hz:7.1f} Hz   jitter p99 {s.jitter_ms:.2f} ms", style="dim")
    if s.device_warnings:
        facts.append(
            f"\ndevice force errors {s.device_warnings} (force paused, ramped back)", style="yellow"
        )
    return Panel(Group(head, stiff, axes, facts), title="wiggle record", border_style="blue")
