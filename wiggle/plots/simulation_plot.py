"""The result of ``wiggle simulate``: what the arm realised against what was commanded.

Three panels over the probes, one point per probe and principal axis, against the commanded
principal stiffness (N/m):

* realised stiffness (K frozen: circles; while playing: triangles), the identity line and
  the result's tolerance band; friction off filled, friction on hollow;
* the damping ratio (K frozen), with the requested ζ ± 10 %: circles the least-damped
  closed-loop mode a push along the axis excites (friction off: :mod:`wiggle.robot.modes`),
  crosses the second-order fit along the axis (a blend of the modes);
* the 2 % settling time, s.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from wiggle.files.simulation_result import read_simulation_result
from wiggle.plots.backend import (
    FigureSize,
    PlotResult,
    check_plot_output,
    new_figure,
    require_matplotlib,
    save_figure,
)
from wiggle.plots.style import PRINCIPAL_COLOURS


def plot_simulation(
    result: str | Path,
    output: str | Path,
    force: bool = False,
    size: FigureSize | None = None,
) -> PlotResult:
    """Draw a simulation result (``wiggle simulate -o``) and write it to ``output``.

    Raises
    ------
    InputError, OutputExistsError, PlotDependencyError
    """
    fmt = check_plot_output(output, force)
    require_matplotlib()
    size = size or FigureSize(10.0, 4.0, 100.0)
    sim = read_simulation_result(result)
    tolerance = float(sim.attrs.get("tolerance", 0.05))
    requested = _requested_zeta(sim.attrs.get("damping"))
    fig = new_figure(size)
    ax_k, ax_z, ax_s = fig.subplots(1, 3)
    lo, hi = np.inf, 0.0
    for name, data in sim.cases.items():
        hollow = name == "friction_on"
        k_cmd = np.linalg.eigvalsh(data["stiffness_commanded"])  # (P, 3) ascending
        lo, hi = min(lo, float(k_cmd.min())), max(hi, float(k_cmd.max()))
        for a in range(3):
            colour = PRINCIPAL_COLOURS[a]
            face = "none" if hollow else colour
            label = f"k{a + 1}" if not hollow else None
            ax_k.scatter(
                k_cmd[:, a],
                k_cmd[:, a] * data["ratio_frozen"][:, a],
                marker="o",
                facecolors=face,
                edgecolors=colour,
                label=label,
                zorder=3,
            )
            playing = data["ratio_playing"][:, a]
            if np.isfinite(playing).any():
                ax_k.scatter(
                    k_cmd[:, a],
                    k_cmd[:, a] * playing,
                    marker="^",
                    facecolors=face,
                    edgecolors=colour,
                    zorder=3,
                )
            mode = data["mode_damping_ratio"][:, a]
            if np.isfinite(mode).any():
                ax_z.scatter(
                    k_cmd[:, a], mode, marker="o", facecolors=face, edgecolors=colour, zorder=3
                )
            ax_z.scatter(
                k_cmd[:, a],
                data["damping_ratio"][:, a],
                marker="x",
                color=colour,
                alpha=0.35 if hollow else 0.7,
                zorder=2,
            )
            ax_s.scatter(
                k_cmd[:, a],
                data["settling_time"][:, a],
                marker="o",
                facecolors=face,
                edgecolors=colour,
                zorder=3,
            )
    line = np.linspace(0.0, hi * 1.1, 50)
    ax_k.plot(line, line, color="0.3", lw=0.8, label="realised = commanded")
    ax_k.fill_between(
        line,
        line * (1 - tolerance),
        line * (1 + tolerance),
        color="0.85",
        label=f"±{tolerance:.0%}",
    )
    ax_k.set(
        xlabel="commanded principal stiffness [N/m]",
        ylabel="realised [N/m]",
        title="stiffness (o frozen, ^ playing)",
    )
    if requested is not None:
        ax_z.axhline(requested, color="0.3", lw=0.8, label=f"requested ζ = {requested:g}")
        ax_z.axhspan(0.9 * requested, 1.1 * requested, color="0.9", label="±10 %")
        ax_z.legend(loc="best", fontsize=7)
    ax_z.set(
        xlabel="commanded principal stiffness [N/m]",
        ylabel="ζ",
        title="damping ratio (o mode, x fit; K frozen)",
    )
    ax_s.set(
        xlabel="commanded principal stiffness [N/m]",
        ylabel="[s]",
        title="2 % settling time",
    )
    ax_k.legend(loc="upper left", fontsize=7)
    cases = ", ".join(n.replace("_", " ") for n in sim.cases)
    fig.suptitle(
        f"{Path(str(sim.attrs.get('source_file', sim.path))).name} on "
        f"{Path(str(sim.attrs.get('robot', '?'))).stem}: {cases} (hollow: friction on)",
        fontsize=9,
    )
    fmt = save_figure(fig, output, force)
    probes = len(next(iter(sim.cases.values()))["probe_time"])
    return PlotResult(Path(output), fmt, size, f"{probes} probes x 3 principal axes, {cases}")


def _requested_zeta(damping: object) -> float | None:
    value = damping.get("damping_ratio") if isinstance(damping, dict) else None
    return float(value) if isinstance(value, int | float) else None
