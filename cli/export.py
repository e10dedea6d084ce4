"""``wiggle export``: a stiffness profile -> files an impedance controller can take."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path

import typer

from wiggle.export import (
    DEFAULT_MASS_KG,
    DEFAULT_ROTATIONAL_STIFFNESS,
    DampingModel,
    ExportOptions,
    ExportResult,
    export_profile,
    load_inertia,
)
from wiggle.export.checks import format_spans
from wiggle.export.pipeline import format_for_output
from wiggle_cli.console import err, out, warn
from wiggle_cli.options import comma_floats
from wiggle_cli.tables import Table


class Format(StrEnum):
    matrix = "matrix"
    principal = "principal"
    diagonal = "diagonal"
    json = "json"
    npz = "npz"
    rosbag2 = "rosbag2"
    rosbag1 = "rosbag1"


class LayoutName(StrEnum):
    wiggle = "wiggle"
    mayr = "mayr"
    icube = "icube"
    franka = "franka"


class TargetName(StrEnum):
    generic = "generic"
    franka = "franka"
    kuka = "kuka"
    fzi = "fzi"
    franka_internal = "franka-internal"
    mayr = "mayr"
    icube = "icube"


def export(
    profile: Path = typer.Argument(
        ..., help="Profile .h5 (from wiggle compute).", show_default=False
    ),
    output: Path | None = typer.Option(
        None,
        "-o",
        "--output",
        rich_help_panel="Output",
        help="File (bag: directory) to write; not with --check-only.",
    ),
    format: Format | None = typer.Option(
        None,
        "--format",
        "-f",
        rich_help_panel="Output",
        help="Encoding \\[default: from the output's suffix: .json, .npz, .bag = rosbag1, "
        "none = rosbag2].",
        show_default=False,
    ),
    rate: float | None = typer.Option(
        None,
        "--rate",
        rich_help_panel="Time",
        help="Resample to this rate, Hz (default: keep the samples).",
    ),
    time_scale: float = typer.Option(
        1.0,
        "--time-scale",
        rich_help_panel="Time",
        help="Replay F times slower: t' = F t (applied before --rate).",
    ),
    damping_ratio: float = typer.Option(
        1.0, "--damping-ratio", rich_help_panel="Damping", help="Damping ratio zeta."
    ),
    mass: float | None = typer.Option(
        None,
        "--mass",
        rich_help_panel="Damping",
        help=f"Scalar mass, kg (default {DEFAULT_MASS_KG:g}).",
    ),
    inertia: Path | None = typer.Option(
        None,
        "--inertia",
        rich_help_panel="Damping",
        help="3x3 inertia, kg (CSV or JSON): double diagonalisation.",
    ),
    robot: str | None = typer.Option(
        None,
        "--robot",
        rich_help_panel="Damping",
        help="Damping from this arm's own inertia along the trajectory: panda or an MJCF file.",
    ),
    at: str | None = typer.Option(
        None,
        "--at",
        rich_help_panel="Pose and frames",
        help="Place the trajectory's start at x,y,z, m (base frame).",
    ),
    target: TargetName | None = typer.Option(
        None,
        "--target",
        rich_help_panel="Controller",
        help="Controller whose bounds are checked \\[default: the layout's, else generic].",
        show_default=False,
    ),
    ramp_in: float = typer.Option(
        0.0,
        "--ramp-in",
        rich_help_panel="Controller",
        help="Prepend a ramp of S seconds from the controller's initial stiffness (mayr).",
        metavar="S",
    ),
    control_rate: float | None = typer.Option(
        None,
        "--control-rate",
        rich_help_panel="Controller",
        help="The robot's control loop, Hz, that the controller's filters run at (the YAML's "
        "update_frequency) \\[default: the target's: 1000, a Franka's].",
        metavar="HZ",
        show_default=False,
    ),
    start: str | None = typer.Option(
        None,
        "--from",
        rich_help_panel="Controller",
        help="Where the arm stands when the controller starts: ready (Franka's ready pose), "
        "joints:Q1,...,Q7 (rad) or pose:X,Y,Z,QX,QY,QZ,QW; an approach to the first pose is "
        "prepended (at most 0.25 m/s and 20 N; the arm of --robot, else panda).",
        metavar="START",
        show_default=False,
    ),
    hold: float | None = typer.Option(
        None,
        "--hold",
        rich_help_panel="Controller",
        help="Hold the last pose and stiffness S seconds at the end \\[default: 2 for a bag, "
        "0 for files].",
        metavar="S",
        show_default=False,
    ),
    isotropic: bool = typer.Option(
        False,
        "--isotropic",
        rich_help_panel="Controller",
        help="Accept the franka layout's one isotropic stiffness where it drops more than 5 % "
        "of K.",
    ),
    diagonal_only: bool = typer.Option(
        False,
        "--diagonal-only",
        rich_help_panel="Controller",
        help="Accept a per-axis layout or format that drops more than 5 % of K.",
    ),
    rotational_stiffness: float = typer.Option(
        DEFAULT_ROTATIONAL_STIFFNESS,
        "--rotational-stiffness",
        rich_help_panel="Controller",
        help="Rotational block of the bag's 6x6 stiffness, Nm/rad.",
    ),
    clamp: bool = typer.Option(
        False,
        "--clamp",
        rich_help_panel="Controller",
        help="Clamp to the bounds and rate-limit until the checks pass.",
    ),
    check_only: bool = typer.Option(
        False,
        "--check-only",
        rich_help_panel="Output",
        help="Run the checks, print verdict and margin, write nothing.",
    ),
    valid_only: bool = typer.Option(
        False,
        "--valid-only",
        rich_help_panel="Time",
        help="Drop warm-up samples (default: keep them, K = K_max I).",
    ),
    frame_id: str | None = typer.Option(
        None,
        "--frame-id",
        rich_help_panel="Pose and frames",
        help="Frame the data are expressed in: header.frame_id of bags "
        "\\[default: base; the layout's for bags].",
        show_default=False,
    ),
    orientation: str | None = typer.Option(
        None,
        "--orientation",
        rich_help_panel="Pose and frames",
        help="Constant end-effector orientation qx,qy,qz,qw (base frame) for the pose "
        "\\[default: the profile's].",
        show_default=False,
    ),
    layout: LayoutName = typer.Option(
        LayoutName.wiggle,
        "--layout",
        rich_help_panel="Controller",
        help="Bag topics for this controller (bags only).",
    ),
    ros: int | None = typer.Option(
        None,
        "--ros",
        min=1,
        max=2,
        rich_help_panel="Controller",
        help="ROS version of the bag: 1 (.bag file) or 2 (directory).",
        show_default=False,
    ),
    namespace: str | None = typer.Option(
        None,
        "--namespace",
        rich_help_panel="Controller",
        help="Bag topics' namespace, the controller's name \\[default: the layout's].",
        show_default=False,
    ),
    start_time: str = typer.Option(
        "now",
        "--start-time",
        rich_help_panel="Time",
        help="Bag stamps start at: now, an ISO 8601 time, or 0.",
    ),
    stiffness_frame: str = typer.Option(
        "base",
        "--stiffness-frame",
        rich_help_panel="Pose and frames",
        help="Write K and D in the base frame or the end-effector's (ee).",
    ),
    filter_time_constant: float | None = typer.Option(
        None,
        "--filter-time-constant",
        rich_help_panel="Controller",
        help="Override the target's command filter, s (0: none) \\[default: the target's].",
        show_default=False,
    ),
    force: bool = typer.Option(
        False, "--force", rich_help_panel="Output", help="Overwrite existing output."
    ),
) -> None:
    """Export a stiffness profile for an impedance controller, after safety checks."""
    if mass is not None and inertia is not None:
        raise typer.BadParameter("give --mass or --inertia, not both", param_hint="--mass")
    if robot is not None and (mass is not None or inertia is not None):
        raise typer.BadParameter(
            "--robot takes the damping's inertia from the arm: not with --mass or --inertia",
            param_hint="--robot",
        )
    at_m = None if at is None else comma_floats(at, "x,y,z", "--at", 3)
    if output is None and not check_only:
        raise typer.BadParameter("give -o OUTPUT (or --check-only)", param_hint="-o")
    if inertia is not None:
        m = load_inertia(inertia)
        model = DampingModel(
            damping_ratio=damping_ratio,
            inertia_kg=tuple(tuple(float(v) for v in row) for row in m),
            inertia_source=str(inertia),
        )
    else:
        model = DampingModel(
            damping_ratio=damping_ratio, mass_kg=DEFAULT_MASS_KG if mass is None else mass
        )
    fmt = None if format is None else format.value
    if ros is not None:
        wanted = f"rosbag{ros}"
        if fmt is None:
            fmt = wanted
        elif fmt != wanted:
            raise typer.BadParameter(
                f"--ros {ros} writes {wanted}, not --format {fmt}", param_hint="--ros"
            )
    quaternion = (
        None
        if orientation is None
        else comma_floats(orientation, "qx,qy,qz,qw", "--orientation", 4)
    )
    try:
        chosen = format_for_output(output, fmt)
        options = ExportOptions(
            format=chosen,
            rate_hz=rate,
            time_scale=time_scale,
            damping=model,
            target=None if target is None else target.value,
            diagonal_only=diagonal_only,
            isotropic=isotropic,
            hold_s=hold,
            approach_from=None if start is None else _approach_start(start, robot),
            ramp_in_s=ramp_in,
            control_rate_hz=control_rate,
            rotational_stiffness=rotational_stiffness,
            clamp=clamp,
            frame_id=frame_id,
            valid_only=valid_only,
            orientation=quaternion,  # type: ignore[arg-type]
            layout=layout.value,
            namespace=namespace,
            start_time=start_time,
            stiffness_frame=stiffness_frame,
            filter_time_constant_s=filter_time_constant,
            at_m=at_m,  # type: ignore[arg-type]
            robot_inertia=_robot_inertia(robot) if robot is not None else None,
        )
    except ValueError as exc:
        name, _, message = str(exc).partition(": ")
        raise typer.BadParameter(message, param_hint=name) from None
    result = export_profile(profile, output, options, force=force, check_only=check_only)
    print_export_result(result, check_only)
    if check_only and not result.report.ok:
        failed = "; ".join(c.describe() for c in result.report.failed)
        err.print(f"error: {profile}: checks failed: {failed}", markup=False)
        raise SystemExit(1)


def _approach_start(spec: str, robot: str | None):  # type: ignore[no-untyped-def]
    """``--from``: the start pose, by forward kinematics of the arm for joints (MuJoCo, the
    sim extra, loaded only here)."""
    import numpy as np

    from wiggle.export.approach import ApproachStart

    if spec.startswith("pose:"):
        v = comma_floats(spec[5:], "x,y,z,qx,qy,qz,qw", "--from pose:", 7)
        if not (np.isfinite(v).all() and np.abs(v[:3]).max() <= 10.0):
            raise typer.BadParameter(
                "pose: expected finite numbers, the position within 10 m", param_hint="--from"
            )
        q = np.asarray(v[3:], dtype=float)
        if not abs(np.linalg.norm(q) - 1.0) < 1e-6:
            raise typer.BadParameter(
                f"pose: the quaternion must have unit norm, got {np.linalg.norm(q):.6g}",
                param_hint="--from",
            )
        return ApproachStart(tuple(v[:3]), tuple(q), f"pose {spec[5:]}")  # type: ignore[arg-type]
    if spec != "ready" and not spec.startswith("joints:"):
        raise typer.BadParameter(
            f"expected ready, joints:Q1,...,Q7 or pose:X,Y,Z,QX,QY,QZ,QW, got {spec!r}",
            param_hint="--from",
        )
    from scipy.spatial.transform import Rotation

    from wiggle.robot.model import load_arm

    arm = load_arm(robot or "panda")
    if spec == "ready":
        q, what = arm.ready, "ready: the arm's ready pose"
    else:
        q = np.asarray(comma_floats(spec[7:], "q1,...,q7", "--from joints:", 7), dtype=float)
        what = "joints"
        if ((q < arm.limits.q_min) | (q > arm.limits.q_max)).any():
            raise typer.BadParameter("joints: outside the arm's joint limits", param_hint="--from")
    position, rotation = arm.tool_pose(q)
    quat = Rotation.from_matrix(rotation).as_quat()
    joints = ", ".join(f"{v:.4g}" for v in q)
    return ApproachStart(
        tuple(float(v) for v in position),  # type: ignore[arg-type]
        tuple(float(v) for v in quat),  # type: ignore[arg-type]
        f"{what} [{joints}] rad ({arm.path.name})",
    )


def _robot_inertia(robot: str):  # type: ignore[no-untyped-def]
    """The arm's inertia along the trajectory (MuJoCo, the sim extra, loaded only here)."""
    from wiggle.robot.inertia import InertiaAlongPath
    from wiggle.robot.model import load_arm

    return InertiaAlongPath(load_arm(robot))


def print_export_result(result: ExportResult, check_only: bool) -> None:
    """Warnings, then a table of what was exported and every check's outcome."""
    p = result.prepared
    if p is not None and not check_only:
        for w in p.warnings:
            warn(w)
    title = "checks (nothing written)" if check_only else f"{result.output}"
    table = Table(title=title, show_header=False, title_justify="left")
    table.add_column(style="bold")
    table.add_column()
    if p is not None:
        s = p.samples
        o = p.options
        table.add_row("format", o.format)
        table.add_row("samples", f"{len(s)} ({p.warmup_samples} warm-up)")
        table.add_row("time", f"{s.t[0]:.3f} – {s.t[-1]:.3f} s (time scale {o.time_scale:g})")
        table.add_row("rate", f"{p.source_rate_hz:g} Hz -> {p.output_rate_hz:g} Hz")
        model = p.damping_model or o.damping
        d = model.describe()
        mass, span = d.get("mass_kg"), d.get("inertia_eigenvalue_range_kg")
        if isinstance(span, list):
            what = f"the arm's inertia along the path, {span[0]:.2g}-{span[1]:.2g} kg"
            if p.damping6 is not None:
                what += "; and the full 6x6 from its operational-space inertia (damping_6x6)"
        elif mass is not None:
            what = f"mass {mass:g} kg"
        else:
            what = f"inertia {model.inertia_source}"
        table.add_row("damping", f"zeta {model.damping_ratio:g}, {what}")
        table.add_row("target", p.target.name)
        if o.format == "diagonal":
            table.add_row(
                "lost off-diagonal",
                f"max {p.offdiag_share.max() * 100:.2f} %, mean {p.offdiag_share.mean() * 100:.2f} %",
            )
        if p.frames is not None:
            spans = p.near_equal_spans
            table.add_row(
                "near-equal axes",
                f"{len(spans)} span(s)" + (f": {format_spans(spans)}" if spans else ""),
            )
        c = p.clamp
        if c is not None:
            table.add_row(
                "clamped",
                f"{c.clamped_samples} samples to [{c.lo:g}, {c.hi:g}] N/m, "
                f"largest change {c.clamped_max_change_n_per_m:.6g} N/m",
            )
            table.add_row(
                "rate-limited",
                f"{c.limited_samples} samples, largest change {c.limited_max_change_n_per_m:.6g} N/m"
                + (f" at {format_spans(c.limited_spans)}" if c.limited_spans else ""),
            )
    r = result.report
    for check in r.checks:
        table.add_row(
            check.name, ("ok: " if check.ok else "FAILED: ") + check.describe().split(": ", 1)[1]
        )
    st = r.stability
    verdict = "pass" if r.ok else "fail"
    if st is not None:
        verdict += f", margin {st.margin:.4g} (alpha {st.alpha:.4g} 1/s; negative = stable)"
    table.add_row("verdict", verdict)
    if result.sidecar is not None:
        table.add_row("sidecar", str(result.sidecar))
    if p is not None and check_only:
        # a report: warnings go in it (stderr keeps the one error line of a failure)
        for w in p.warnings:
            table.add_row("warning", w)
    out.print(table)
