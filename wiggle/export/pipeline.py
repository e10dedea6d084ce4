"""From a profile to checked output samples, and from those to files.

Order of work (nothing is written until every check passed):

1. The source samples must be finite, on strictly increasing time, with symmetric K.
2. Samples kept: all of them by default. Warm-up samples (``valid`` false) hold
   ``K = K_max I``: the robot stays stiff until a full window of demonstration exists, which
   is the method's intent and safe, and keeps the trajectory's timing. ``valid_only`` drops
   them (times are not shifted).
3. Time scaling ``t' = F t`` (F > 1 replays slower), then resampling to ``rate_hz``
   (:mod:`wiggle.export.resample`).
4. The stiffness the controller will execute: K itself, or ``diag K`` for the ``diagonal``
   encoding and the per-axis bag layouts (the lost off-diagonal share
   ``‖K − diag K‖_F / ‖K‖_F`` is reported); with ``stiffness_frame = "ee"`` the diagonal is
   taken in the end-effector frame (``diag(Rᵀ K R)``, R the equilibrium orientation), as a
   controller that holds per-axis values in a moving link (FZI's ``compliance_ref_link``)
   executes ``R diag(Rᵀ K R) Rᵀ``.
5. ``clamp``: eigenvalue clamping to the bounds and rate limiting (:mod:`wiggle.export.clamp`).
6. Damping from the model (:mod:`wiggle.export.damping`), projected like K for the per-axis
   encodings (``principal``: ``diag(Rᵀ D R)``; ``diagonal``: ``diag D``).
7. The checks (:mod:`wiggle.export.checks`) on exactly what will be written; the stability
   check on what the controller *executes*: K and D through the target's command filter
   (:mod:`wiggle.export.command_filter`), with the margin of the unfiltered command kept too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Protocol

import numpy as np

from wiggle.errors import InputError
from wiggle.export import approach as approach_segment
from wiggle.export.checks import (
    Bound,
    Check,
    CheckReport,
    ExportRefused,
    Span,
    basic_checks,
    bound_check,
    definiteness_check,
    sample_spans,
    stability_check,
    symmetry_check,
)
from wiggle.export.clamp import ClampReport, clamp_profile
from wiggle.export.command_filter import CommandFilter, executed_damping_ratio, filtered
from wiggle.export.damping import DampingModel, translational_inertia
from wiggle.export.frames import PrincipalFrames, track_frames
from wiggle.export.resample import Samples, resample, time_scaled, with_hold, with_ramp_in
from wiggle.export.stability import StabilityResult
from wiggle.export.targets import (
    MAYR_UPDATE_RANGE_HZ,
    TARGETS,
    Target,
    get_target,
    mayr_filter,
    mayr_min_time_constant_s,
)
from wiggle.files.profile import Profile
from wiggle.limits import MAX_RATE_HZ
from wiggle.method.spd import symmetrise
from wiggle.params import Params

FORMATS = ("matrix", "principal", "diagonal", "json", "npz", "rosbag2", "rosbag1")


class RobotInertia(Protocol):
    """A robot's operational-space inertia Λ₆ (N, 6, 6) along a trajectory, translation
    first (the robot room implements it; export only calls it, and needs no physics engine
    of its own)."""

    source: str

    def __call__(
        self, t: np.ndarray, position: np.ndarray, orientation: np.ndarray | None
    ) -> np.ndarray: ...


#: ROS bags: a ROS 2 bag directory, a ROS 1 ``.bag`` file.
BAG_FORMATS = ("rosbag2", "rosbag1")
#: Encodings that send an equilibrium *pose*: a controller drives the end-effector to it,
#: so they need a real orientation (the identity would turn a flange-down Franka by 180°).
POSE_FORMATS = BAG_FORMATS
#: The output suffix each format writes ("" = a directory, the ROS 2 bag).
SUFFIXES = {"matrix": ".csv", "principal": ".csv", "diagonal": ".csv", "json": ".json"}
SUFFIXES |= {"npz": ".npz", "rosbag2": "", "rosbag1": ".bag"}
#: How long a bag holds its last pose and stiffness, s: a controller latches the last
#: message, so the bag ends with the arm standing still there (the reference's twist zero).
BAG_HOLD_S = 2.0
#: The executed damping ratio may fall this far (relative) below the requested one.
DAMPING_RATIO_RTOL = 0.05
#: Suffixes wiggle knows: an output ending in one of these must be what the format writes.
KNOWN_SUFFIXES = {*SUFFIXES.values(), ".h5", ".hdf5", ".toml", ".db3", ".mcap"} - {""}
#: Encodings that carry the principal frame.
FRAME_FORMATS = ("principal", "json", "npz")
#: Outputs that carry a full 6x6 damping D₆ (``damping_6x6``): the files that hold the whole
#: profile, and the bag layout whose messages are our own 6x6 matrices.
FULL_DAMPING_FORMATS = ("json", "npz")
FULL_DAMPING_LAYOUTS = ("wiggle",)
#: Default rotational stiffness of the bag's 6x6 matrices, N·m/rad (libfranka's example: 10).
DEFAULT_ROTATIONAL_STIFFNESS = 10.0
#: A stiffness counts as diagonal when its off-diagonal share is at most this.
DIAGONAL_RTOL = 1e-9
#: A per-axis projection (a diagonal format or layout) is refused when it drops more than this
#: share of K, ``‖K − diag K‖_F / ‖K‖_F``, unless ``diagonal_only`` accepts it. 5 % is a
#: principal frame about 3° off the axes for a 1:10 ellipsoid (a 45° one loses 63 %).
DIAGONAL_LOSS_TOLERANCE = 0.05
#: Principal axes whose eigenvalues lie closer than this (relative) have no direction of
#: their own: their offset from the base axes is not counted.
DISTINCT_EIGENVALUE_RTOL = 0.05
#: Warn when the per-axis projection of D drops more than this share of it (an inertia that
#: couples the axes); below it the loss is rounding of near-degenerate frames.
DAMPING_OFFAXIS_WARN = 1e-6


def format_for_output(output: str | Path | None, format: str | None) -> str:
    """The export format: ``format``, checked against the output's suffix, or the one format
    the suffix names (``.json``, ``.npz``, ``.bag``: ``rosbag1``; no suffix: ``rosbag2``, a
    directory).

    Raises
    ------
    ValueError
        ``"--format: ..."`` when the suffix contradicts ``format`` (``x.csv`` with ``npz``),
        or when no format is given and the suffix names none or several (``.csv``).
    """
    suffix = "" if output is None else Path(output).suffix.lower()
    fits = [f for f in FORMATS if SUFFIXES[f] == suffix]
    if format is not None:
        if format not in FORMATS:
            raise ValueError(f"--format: expected one of {', '.join(FORMATS)}, got {format!r}")
        if output is not None and suffix in KNOWN_SUFFIXES | {""} and format not in fits:
            wanted = SUFFIXES[format] or "a directory name without a suffix"
            raise ValueError(
                f"--format: {format} writes {wanted}, but the output {output} ends in "
                f"{suffix or 'no suffix'}" + (f" ({' or '.join(fits)} would)" if fits else "")
            )
        return format
    if output is None:
        raise ValueError("--format: give the format (there is no output to take it from)")
    if len(fits) == 1:
        return fits[0]
    if fits:
        raise ValueError(f"--format: {suffix} fits {', '.join(fits)}; give one of them")
    raise ValueError(
        f"--format: no format writes {suffix} files (.csv: matrix, principal, diagonal; "
        ".json: json; .npz: npz; .bag: rosbag1; a directory without suffix: rosbag2)"
    )


@dataclass(frozen=True)
class ExportOptions:
    """What to export and how (see the ``wiggle export`` options).

    Attributes
    ----------
    format : one of :data:`FORMATS`.
    rate_hz : output rate in Hz (scaled time), or None to keep the source samples.
    time_scale : F, ``t' = F t`` (F > 1 replays slower).
    damping : the damping model (ζ, mass or inertia).
    target : a key of :data:`~wiggle.export.targets.TARGETS`; None: the layout's controller
        (``mayr``, ``icube``, ``franka``), else ``generic``. A target that contradicts the
        layout is refused (its bounds would not be the ones checked).
    rotational_stiffness : k_rot of the bag's 6x6 matrices, N·m/rad.
    clamp : clamp and rate-limit instead of refusing.
    frame_id : the frame the data are expressed in (sidecar; bag ``header.frame_id``); None:
        the layout's default for the bag's ROS version (``base`` for files).
    valid_only : drop warm-up samples.
    orientation : a constant equilibrium orientation, unit quaternion (x, y, z, w), base
        frame; replaces the profile's own. None: the profile's (unknown if it has none).
    layout : the bag layout (:data:`~wiggle.export.layouts.LAYOUTS`), for bag formats.
    namespace : the bag topics' namespace (None: the layout's default).
    start_time : bag stamps start here: ``"now"``, an ISO 8601 time (naive = UTC), or
        ``"0"`` (the profile's own times, from the epoch: for tests, not for robots).
    stiffness_frame : ``"base"``, or ``"ee"``: K and D written in the end-effector frame.
    filter_time_constant_s : override the target's command filter (0: none), s.
    ramp_in_s : prepend a ramp this long, s, from the target's initial stiffness (the
        controller's own state when it starts) to the profile's first K, at the first pose
        (0: none; the target must state its initial state).
    control_rate_hz : the rate the controller is updated at, Hz: the robot's control loop
        (None: the target's, 1 kHz on a Franka), which per-update filters are computed for
        (Mayr's ``update_frequency``); not the bag's rate.
    approach_from : where the arm stands when the controller starts: an approach from there
        to the first pose is prepended (:mod:`wiggle.export.approach`: at most 0.25 m/s and
        20 N), or None (the export says how far the arm may stand from the first pose).
    hold_s : append the last sample held this long, s (None: :data:`BAG_HOLD_S` for a bag,
        where a controller latches the last message and must end standing still, else 0).
    isotropic : accept the franka layout's one isotropic stiffness (franka_ros's example
        controller takes no other) where it drops more than :data:`DIAGONAL_LOSS_TOLERANCE`
        of K; the loss is recorded.
    diagonal_only : accept a per-axis projection of K (a diagonal format or layout) that
        drops more than :data:`DIAGONAL_LOSS_TOLERANCE` of it; the loss is recorded.
    at_m : place the trajectory: its first point moves here, m (base frame), the rest with it.
    robot_inertia : the robot's operational-space inertia along the trajectory, called on
        the output samples as ``robot_inertia(t, position, orientation) -> (N, 6, 6)``
        (:class:`wiggle.robot.inertia.InertiaAlongPath`); D then comes from its translational
        part sample by sample instead of ``damping``'s mass or inertia, and, where the target
        and the output take one, a full D₆ from all of it. Its ``source`` names the model.

    Raises
    ------
    ValueError
        for a value out of range (the message names the option).
    """

    format: str
    rate_hz: float | None = None
    time_scale: float = 1.0
    damping: DampingModel = field(default_factory=DampingModel)
    target: str | None = None
    rotational_stiffness: float = DEFAULT_ROTATIONAL_STIFFNESS
    clamp: bool = False
    frame_id: str | None = None
    valid_only: bool = False
    orientation: tuple[float, float, float, float] | None = None
    layout: str = "wiggle"
    namespace: str | None = None
    start_time: str = "now"
    stiffness_frame: str = "base"
    filter_time_constant_s: float | None = None
    at_m: tuple[float, float, float] | None = None
    robot_inertia: RobotInertia | None = field(default=None, compare=False)
    diagonal_only: bool = False
    isotropic: bool = False
    ramp_in_s: float = 0.0
    hold_s: float | None = None
    approach_from: approach_segment.ApproachStart | None = None
    control_rate_hz: float | None = None

    def __post_init__(self) -> None:
        if self.format not in FORMATS:
            raise ValueError(f"--format: expected one of {', '.join(FORMATS)}, got {self.format!r}")
        from wiggle.export.layouts import LAYOUTS

        implied = LAYOUTS[self.layout].target if self.layout in LAYOUTS else None
        if self.target is None:
            object.__setattr__(self, "target", implied or "generic")
        elif implied is not None and self.target != implied:
            raise ValueError(
                f"--target: --layout {self.layout} sends to the {implied} controller, whose "
                f"bounds are the ones to check; --target {self.target} contradicts it "
                "(leave --target out)"
            )
        if self.target not in TARGETS:
            raise ValueError(f"--target: expected one of {', '.join(TARGETS)}, got {self.target!r}")
        for name, value, lo, hi in (
            # Physical ranges: past them the numbers stop meaning a robot (and overflow).
            ("--rate", self.rate_hz, 1e-3, MAX_RATE_HZ),
            ("--time-scale", self.time_scale, 1e-3, 1e3),
            ("--damping-ratio", self.damping.damping_ratio, 1e-3, 10.0),
            ("--mass", self.damping.mass_kg, 1e-3, 1e4),
            ("--rotational-stiffness", self.rotational_stiffness, 1e-6, 1e5),
        ):
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name}: must be a positive number, got {value:g}")
            if value is not None and not lo <= value <= hi:
                raise ValueError(
                    f"{name}: {value:g} is outside the physical range [{lo:g}, {hi:g}]"
                )
        if self.orientation is not None:
            q = np.asarray(self.orientation, dtype=float)
            if q.shape != (4,) or not np.all(np.isfinite(q)):
                raise ValueError("--orientation: expected four numbers qx,qy,qz,qw")
            norm = float(np.linalg.norm(q))
            if abs(norm - 1.0) > 1e-6:
                raise ValueError(f"--orientation: a unit quaternion is needed, norm is {norm:.6g}")
            object.__setattr__(self, "orientation", tuple(float(v) for v in q / norm))
        if self.layout not in LAYOUTS:
            raise ValueError(f"--layout: expected one of {', '.join(LAYOUTS)}, got {self.layout!r}")
        layout = LAYOUTS[self.layout]
        if self.layout != "wiggle" and self.format not in BAG_FORMATS:
            raise ValueError(f"--layout: {self.layout} is a bag layout; give a bag format")
        ros = 1 if self.format == "rosbag1" else 2
        if self.format in BAG_FORMATS and ros not in layout.ros:
            raise ValueError(
                f"--ros: {layout.ros_refusal.get(ros)}"
                if ros in layout.ros_refusal
                else f"--ros: {layout.description} exists for ROS "
                f"{' and '.join(map(str, layout.ros))} only"
            )
        if self.frame_id is None:
            default = layout.frame_ids.get(ros, "base") if self.format in BAG_FORMATS else "base"
            object.__setattr__(self, "frame_id", default)
        elif not self.frame_id.strip() and not (
            self.format in BAG_FORMATS and layout.frame_ids.get(ros) == self.frame_id
        ):
            raise ValueError("--frame-id: must not be empty")
        if self.namespace is not None and not self.namespace.startswith("/"):
            raise ValueError(f"--namespace: must start with '/', got {self.namespace!r}")
        if self.namespace is not None and not _ros_namespace(self.namespace):
            raise ValueError(
                f"--namespace: {self.namespace!r} is not a ROS name: '/'-separated tokens of "
                "letters, digits and '_', each starting with a letter, no '//' or '__', no "
                "'/' at the end (ROS 1 wiki Names; ROS 2 design, Topic and Service name rules)"
            )
        first = start_ns(self.start_time)  # validates
        if first is not None and self.format in BAG_FORMATS:
            check_stamp(first, ros)
        if self.stiffness_frame not in ("base", "ee"):
            raise ValueError(
                f"--stiffness-frame: expected base or ee, got {self.stiffness_frame!r}"
            )
        if (
            self.stiffness_frame == "ee"
            and self.format in BAG_FORMATS
            and self.layout in ("mayr", "franka")
        ):
            raise ValueError(
                f"--stiffness-frame: {self.layout} applies its stiffness along the root frame's axes; "
                "ee does not apply"
            )
        if self.at_m is not None and (
            len(self.at_m) != 3 or not all(math.isfinite(v) and abs(v) <= 10.0 for v in self.at_m)
        ):
            raise ValueError("--at: expected three finite numbers x,y,z within 10 m")
        if self.filter_time_constant_s is not None and not (
            math.isfinite(self.filter_time_constant_s) and self.filter_time_constant_s >= 0
        ):
            raise ValueError("--filter-time-constant: must be a number >= 0 (0: no filter)")
        if self.approach_from is not None and self.format not in POSE_FORMATS:
            raise ValueError(
                f"--from: the approach moves an equilibrium pose; --format {self.format} sends "
                "none (export a bag)"
            )
        if self.approach_from is not None and self.start_time == "0":
            raise ValueError(
                "--from: the approach comes before the profile's first sample, at negative "
                "times: not with --start-time 0 (the profile's own times)"
            )
        if self.isotropic and not (self.format in BAG_FORMATS and self.layout == "franka"):
            raise ValueError(
                "--isotropic: only the franka layout holds one isotropic stiffness "
                "(--layout franka)"
            )
        if self.control_rate_hz is not None:
            rate = self.control_rate_hz
            if not (math.isfinite(rate) and 10.0 <= rate <= 1e5):
                raise ValueError(f"--control-rate: expected 10 to 1e5 Hz, got {rate:g}")
            fixed = TARGETS[self.target].rate_hz
            if self.target not in ("mayr", "generic") and fixed is not None and rate != fixed:
                raise ValueError(
                    f"--control-rate: the {self.target} target runs at {fixed:g} Hz (its filter "
                    "is per tick of that loop); leave --control-rate out"
                )
            lo, hi = MAYR_UPDATE_RANGE_HZ
            if self.target == "mayr" and self.ros == 2 and not lo <= rate <= hi:
                raise ValueError(
                    f"--control-rate: Mayr's ROS 2 controller takes update_frequency in "
                    f"[{lo:g}, {hi:g}] Hz (its parameters file), got {rate:g}"
                )
        if (
            self.target == "mayr"
            and self.filter_time_constant_s
            and self.filter_time_constant_s < mayr_min_time_constant_s(self.control_rate)
        ):
            shortest = mayr_min_time_constant_s(self.control_rate)
            raise ValueError(
                f"--filter-time-constant: Mayr's filter caps its share at 0.999999 per second, "
                f"so its time constant is at least {shortest:.4f} s at "
                f"{self.control_rate:g} Hz (or 0: none)"
            )
        if self.hold_s is not None and not (
            math.isfinite(self.hold_s) and 0.0 <= self.hold_s <= 60.0
        ):
            raise ValueError(f"--hold: expected 0-60 s, got {self.hold_s:g}")
        if not (math.isfinite(self.ramp_in_s) and 0.0 <= self.ramp_in_s <= 60.0):
            raise ValueError(f"--ramp-in: expected 0-60 s, got {self.ramp_in_s:g}")
        if self.ramp_in_s and self.start_time == "0":
            raise ValueError(
                "--ramp-in: the ramp comes before the profile's first sample, at negative "
                "times: not with --start-time 0 (the profile's own times)"
            )
        if self.ramp_in_s and TARGETS[self.target].initial_stiffness_n_per_m is None:
            stated = ", ".join(n for n, t in TARGETS.items() if t.initial_stiffness_n_per_m)
            raise ValueError(
                f"--ramp-in: the {self.target} target states no initial stiffness to ramp from "
                f"(targets that do: {stated})"
            )

    @property
    def hold(self) -> float:
        """How long the last sample is held at the end, s."""
        if self.hold_s is not None:
            return float(self.hold_s)
        return BAG_HOLD_S if self.format in BAG_FORMATS else 0.0

    @property
    def control_rate(self) -> float:
        """The controller's update rate, Hz: ``control_rate_hz``, else the target's, else
        1 kHz (a Franka's loop)."""
        if self.control_rate_hz is not None:
            return float(self.control_rate_hz)
        return float(TARGETS[self.target].rate_hz or 1000.0)

    @property
    def ros(self) -> int | None:
        """The bag's ROS version (None for other formats)."""
        return {"rosbag1": 1, "rosbag2": 2}.get(self.format)

    @property
    def diagonal(self) -> bool:
        """Whether per-axis stiffness is written (the rest of K does not reach the robot)."""
        from wiggle.export.layouts import LAYOUTS

        if self.format == "diagonal":
            return True
        return self.format in BAG_FORMATS and LAYOUTS[self.layout].diagonal


def _ros_namespace(name: str) -> bool:
    """A fully qualified ROS graph name both ROS 1 and ROS 2 accept (``/a/b_c``)."""
    import re

    return bool(re.fullmatch(r"(/[A-Za-z][A-Za-z0-9_]*)+", name)) and "__" not in name


#: The last second a stamp can hold. ROS 2's ``builtin_interfaces/msg/Time`` has
#: ``int32 sec``. ROS 1's ``time`` is ``uint32 secs`` (roscpp's ``TimeBase``), but rosbags
#: (0.11) serialises ROS 1 time as that same message (int32): 2038 for both, or the bag
#: writer fails mid-way.
LAST_STAMP_S = {1: 2**31 - 1, 2: 2**31 - 1}


def check_stamp(stamp_ns: int, ros: int) -> None:
    """Refuse a bag time the ROS version's stamps cannot hold (a ``--start-time`` too late).

    Raises
    ------
    ValueError
        ``"--start-time: ..."`` naming the last time the stamps can hold.
    """
    import datetime as dt

    def iso(seconds: int) -> str:
        try:
            return dt.datetime.fromtimestamp(seconds, dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
        except (OverflowError, ValueError, OSError):
            return "past the year 9999"

    last = LAST_STAMP_S[ros]
    seconds = stamp_ns // 1_000_000_000
    if seconds > last:
        kind = "int32 seconds, as rosbags writes ROS 1 time" if ros == 1 else "int32 sec"
        raise ValueError(
            f"--start-time: ROS {ros} stamps end at {iso(last)} ({kind}); this bag would "
            f"reach {iso(seconds)}"
        )


def start_ns(start_time: str, now_ns: int | None = None) -> int | None:
    """Bag time of the first sample, ns since the epoch; None for ``"0"`` (the profile's own
    times). ``"now"`` is the moment of the call (or ``now_ns``).

    Raises
    ------
    ValueError
        ``"--start-time: ..."`` for anything else than now, 0 or an ISO 8601 time.
    """
    import datetime as dt
    import time

    if start_time == "0":
        return None
    if start_time == "now":
        return time.time_ns() if now_ns is None else now_ns
    try:
        when = dt.datetime.fromisoformat(start_time)
    except ValueError:
        raise ValueError(
            f"--start-time: expected now, 0 or an ISO 8601 time, got {start_time!r}"
        ) from None
    if when.tzinfo is None:
        when = when.replace(tzinfo=dt.UTC)
    ns = round(when.timestamp() * 1e9)
    if ns < 0:
        raise ValueError(f"--start-time: {start_time} is before 1970")
    return ns


@dataclass(frozen=True)
class Executed:
    """The command filter's effect on what the robot executes.

    Attributes
    ----------
    command_filter : the filter applied.
    commanded : the stability result of the unfiltered command (the report holds the
        executed one).
    min_damping_ratio : the smallest executed modal damping ratio.
    low_damping_spans : where it is below the requested ratio by more than
        :data:`DAMPING_RATIO_RTOL`.
    """

    command_filter: CommandFilter
    commanded: StabilityResult
    min_damping_ratio: float
    low_damping_spans: tuple[Span, ...]


@dataclass(frozen=True)
class Prepared:
    """The checked output samples, ready to encode.

    Attributes
    ----------
    samples : output grid; ``samples.stiffness`` is the K to write (after projection and
        clamping), N/m.
    damping : (N, 3, 3) the D to write, N·s/m.
    damping6 : (N, 6, 6) the full D₆ to write beside it (``export --robot`` to a target and
        output that take one), translation first, row-major; else None.
    frames : tracked principal frames (encodings with a frame), else None.
    report : the checks on what will be written.
    clamp : what ``clamp`` changed (None without ``clamp``).
    offdiag_share : (N,) ``‖K − diag K‖_F / ‖K‖_F`` of the stiffness before projection.
    axis_offset_deg : (N,) the largest angle between K's principal axes and the axes of the
        stiffness frame, before projection, degrees (:func:`principal_axis_offset_deg`).
    damping_offaxis_share : max share of D lost by the per-axis projection (None: none made).
    source_rate_hz, output_rate_hz : Hz (output: nominal, ``rate_hz`` or source / F).
    target : the controller target.
    bounds : the stiffness bounds checked.
    warmup_samples : samples with ``valid`` false in the output.
    warnings : one line each.
    frame : (N, 3, 3) rotation base <- stiffness frame with ``stiffness_frame = "ee"``, else
        None; ``samples.stiffness`` and ``damping`` stay in the base frame (what is checked),
        the encoders write them in the stiffness frame.
    executed : what the controller executes through its command filter (None: no filter).
    damping_model : the damping model D came from (the options', or with the robot's inertia
        along the trajectory).
    """

    samples: Samples
    damping: np.ndarray
    frames: PrincipalFrames | None
    report: CheckReport
    clamp: ClampReport | None
    offdiag_share: np.ndarray
    axis_offset_deg: np.ndarray
    damping_offaxis_share: float | None
    source_rate_hz: float
    output_rate_hz: float
    target: Target
    bounds: tuple[Bound, ...]
    warmup_samples: int
    warnings: tuple[str, ...]
    options: ExportOptions
    frame: np.ndarray | None = None
    executed: Executed | None = None
    damping_model: DampingModel | None = None
    damping6: np.ndarray | None = None
    approach: approach_segment.Approach | None = None
    approach_samples: int = 0
    damping_designed: np.ndarray | None = None

    def in_stiffness_frame(self, a: np.ndarray) -> np.ndarray:
        """(N, 3, 3) or (N, 6, 6) base-frame matrices as written: in the stiffness frame."""
        return a if self.frame is None else to_frame(a, self.frame)

    @property
    def near_equal_spans(self) -> tuple[Span, ...]:
        """Spans where two principal stiffnesses are near-equal (frame poorly determined)."""
        if self.frames is None:
            return ()
        return sample_spans(self.samples.t, self.frames.near_equal)


def offdiagonal_share(k: np.ndarray) -> np.ndarray:
    """``‖K − diag K‖_F / ‖K‖_F`` per (N, 3, 3) matrix, (N,)."""
    diag = np.zeros_like(k)
    idx = np.arange(3)
    diag[:, idx, idx] = k[:, idx, idx]
    return np.linalg.norm(k - diag, axis=(1, 2)) / np.maximum(
        np.linalg.norm(k, axis=(1, 2)), 1e-300
    )


def isotropic_loss_share(k: np.ndarray, k_iso: float) -> np.ndarray:
    """``‖K − k_iso I‖_F / ‖K‖_F`` per sample (N,): the share of K (N, 3, 3) N/m that one
    isotropic stiffness ``k_iso`` N/m does not execute."""
    k = np.asarray(k, dtype=float)
    rest = k - k_iso * np.eye(3)
    return np.linalg.norm(rest, axis=(1, 2)) / np.maximum(np.linalg.norm(k, axis=(1, 2)), 1e-300)


def principal_axis_offset_deg(k: np.ndarray) -> np.ndarray:
    """Per (N, 3, 3) matrix, the largest angle between a principal axis of K and the base
    axis nearest it, degrees (N,): what a per-axis controller turns the ellipsoid by.

    Only axes with an eigenvalue of their own count (relative gap above
    :data:`DISTINCT_EIGENVALUE_RTOL` to both neighbours): within a near-degenerate pair any
    direction is a principal one, and the angle means nothing (an isotropic K gives 0).
    """
    lam, v = np.linalg.eigh(k)
    scale = np.maximum(np.abs(lam).max(axis=1, keepdims=True), 1e-300)
    gap = np.diff(lam, axis=1) / scale  # (N, 2)
    big = np.full((len(k), 1), np.inf)
    distinct = np.minimum(np.hstack([big, gap]), np.hstack([gap, big])) > DISTINCT_EIGENVALUE_RTOL
    cosine = np.clip(np.abs(v).max(axis=1), 0.0, 1.0)  # (N, 3): per axis, nearest base axis
    angle = np.degrees(np.arccos(cosine))
    return np.where(distinct, angle, 0.0).max(axis=1)


def _diagonal_part(a: np.ndarray) -> np.ndarray:
    out = np.zeros_like(a)
    idx = np.arange(3)
    out[:, idx, idx] = a[:, idx, idx]
    return out


def stiffness_bounds(params: Params, target: Target) -> tuple[Bound, ...]:
    """The parameters' ``[K_min, K_max]`` and, unless generic, the target's bounds."""
    m = params.method
    bounds = [
        Bound("parameters", m.k_min_n_per_m, m.k_max_n_per_m, f"parameters ({params.origin})")
    ]
    if target.k_min_n_per_m is not None or target.k_max_n_per_m is not None:
        bounds.append(
            Bound(
                target.name, target.k_min_n_per_m, target.k_max_n_per_m, "; ".join(target.sources)
            )
        )
    return tuple(bounds)


def _option_checks(
    options: ExportOptions,
    target: Target,
    offdiag: np.ndarray,
    t: np.ndarray,
    k: np.ndarray,
    k_framed: np.ndarray,
    damping: np.ndarray,
) -> list[Check]:
    """The checks an option or a target adds; ``damping`` (N, 3, 3) is the D exported (the
    arm's with ``robot_inertia``)."""
    checks = []
    z = options.damping.damping_ratio
    if target.damping_ratio_min is not None or target.damping_ratio_max is not None:
        lo, hi = target.damping_ratio_min or 0.0, target.damping_ratio_max or math.inf
        checks.append(
            Check(
                f"damping ratio {target.name} [{lo:g}, {hi:g}]",
                lo <= z <= hi,
                f"--damping-ratio {z:g}",
            )
        )
    if options.format in BAG_FORMATS and (
        target.k_rot_min is not None or target.k_rot_max is not None
    ):
        lo, hi = target.k_rot_min or 0.0, target.k_rot_max or math.inf
        k_rot = options.rotational_stiffness
        checks.append(
            Check(
                f"rotational stiffness {target.name} [{lo:g}, {hi:g}] Nm/rad",
                lo <= k_rot <= hi,
                f"--rotational-stiffness {k_rot:g} Nm/rad",
            )
        )
    if target.diagonal_only and not options.diagonal:
        bad = offdiag > DIAGONAL_RTOL
        checks.append(
            Check(
                f"{target.name} takes diagonal stiffness only",
                not bad.any(),
                f"off-diagonal share up to {offdiag.max(initial=0.0):.3g}"
                + (" (export --format diagonal)" if bad.any() else ""),
                sample_spans(t, bad),
            )
        )
    if options.diagonal:
        lost = offdiag > DIAGONAL_LOSS_TOLERANCE
        worst = int(np.argmax(offdiag)) if len(offdiag) else 0
        angle = float(principal_axis_offset_deg(k_framed[worst : worst + 1])[0]) if len(k) else 0.0
        way_out = (
            "accepted with --diagonal-only"
            if options.diagonal_only
            else "give --diagonal-only to accept it, or a layout that takes the full matrix "
            "(--layout icube, --layout wiggle)"
        )
        checks.append(
            Check(
                f"per-axis stiffness loses at most {DIAGONAL_LOSS_TOLERANCE:.0%} of K",
                options.diagonal_only or not lost.any(),
                f"the diagonal drops up to {offdiag.max(initial=0.0):.1%} of K (principal axes "
                f"{angle:.1f} deg off the axes there)" + (f": {way_out}" if lost.any() else ""),
                sample_spans(t, lost),
            )
        )
    if options.ros is not None and options.layout == "franka":
        # franka_ros's example controller takes one translational stiffness, k I, through
        # dynamic_reconfigure (compliance_param.cfg l.8-10; the damping 2 sqrt(k) I, .cpp
        # l.214-229): what K loses to the value the configuration beside the bag sets.
        from wiggle.export.controller_config import franka_isotropic_stiffness

        k_iso = franka_isotropic_stiffness(k)
        share = isotropic_loss_share(k, k_iso)
        lost = share > DIAGONAL_LOSS_TOLERANCE
        way_out = (
            "accepted with --isotropic"
            if options.isotropic
            else "give --isotropic to accept it, or a layout that streams the stiffness "
            "(--layout mayr, icube, wiggle)"
        )
        checks.append(
            Check(
                f"one isotropic stiffness loses at most {DIAGONAL_LOSS_TOLERANCE:.0%} of K",
                options.isotropic or not lost.any(),
                f"franka's example controller holds {k_iso:.4g} N/m along every axis: it drops "
                f"up to {share.max(initial=0.0):.1%} of K" + (f": {way_out}" if lost.any() else ""),
                sample_spans(t, lost),
            )
        )
    if options.ros is not None and options.layout == "mayr":
        # Mayr's ROS 1 controller clamps the damping factors it receives to [0.001, 2]
        # (ros.h l.306-307, ros.cpp l.348-357); ROS 2's topics take any (master ros.cpp
        # l.759-769). The bag sends what the controller executes, and says what that costs.
        from wiggle.export.layouts import MAYR_ROS1_FACTOR_BOUNDS, damping_factors

        f = damping_factors(k, damping)
        lo, hi = MAYR_ROS1_FACTOR_BOUNDS
        bad = (f < lo) | (f > hi)
        detail = f"factors {f.min():.4g}-{f.max():.4g} (D_ii = f 2 sqrt(K_ii))"
        if options.ros == 1 and bad.any():
            detail += (
                f"; ROS 1 clamps them to [{lo:g}, {hi:g}]: sent clamped, the damping ratio "
                "the arm gets is in the sidecar (with --robot)"
            )
        checks.append(
            Check(
                f"mayr damping factors [{lo:g}, {hi:g}]"
                if options.ros == 1
                else "mayr damping factors",
                True,
                detail,
                sample_spans(t, bad.any(axis=1)) if options.ros == 1 else (),
            )
        )
    if target.constant_only:
        change = np.abs(k - k[:1]).max(axis=(1, 2)) / np.abs(k[0]).max()
        bad = change > DIAGONAL_RTOL
        checks.append(
            Check(
                f"{target.name} takes one constant stiffness per motion",
                not bad.any(),
                f"K changes by up to {change.max(initial=0.0):.3g} of its first value"
                + (
                    " (it cannot be updated during a motion; use the franka target)"
                    if bad.any()
                    else ""
                ),
                sample_spans(t, bad),
            )
        )
    return checks


def prepare(profile: Profile, options: ExportOptions) -> Prepared:
    """Steps 1-7 of the module docstring. Returns a :class:`Prepared` whose report may fail.

    Raises
    ------
    ExportRefused
        when the source samples themselves are unusable (non-finite, time not increasing,
        K not symmetric).
    InputError
        for unusable parameters, no samples to export, or bounds that do not overlap.
    """
    from scipy.spatial.transform import Rotation

    path = profile.path
    params = Params.from_dict(profile.info.params, origin=f"{path} (stored)", path=path)
    target = get_target(options.target)
    model = options.damping
    n = len(profile)
    if n < 2:
        raise InputError(path, f"{n} samples; at least 2 are needed to export", "dataset /t")
    warnings: list[str] = []
    if options.orientation is not None:
        orientation = np.tile(np.asarray(options.orientation), (n, 1))
        if profile.orientation is not None:
            warnings.append("--orientation replaces the profile's own end-effector orientation")
    elif profile.orientation is not None:
        orientation = np.asarray(profile.orientation, dtype=float)
    else:
        orientation = None
    if orientation is None and options.format in POSE_FORMATS:
        raise InputError(
            path,
            f"{options.format} sends an equilibrium pose, but the profile has no end-effector "
            "orientation: the robot would turn to the identity orientation. Give --orientation "
            "qx,qy,qz,qw, or compute the profile with a trajectory that has qx,qy,qz,qw",
        )
    position = np.asarray(profile.position, dtype=float)
    if options.at_m is not None:
        position = position - position[0] + np.asarray(options.at_m, dtype=float)
    src = Samples(
        t=np.asarray(profile.t, dtype=float),
        position=position,
        stiffness=np.asarray(profile.stiffness, dtype=float),
        haptic_stiffness=np.asarray(profile.haptic_stiffness, dtype=float),
        valid=np.asarray(profile.valid, dtype=bool),
        source_index=np.arange(n),
        orientation=orientation,
    )
    source_checks = [
        *basic_checks(src.t, {"position": src.position, "stiffness": src.stiffness}),
    ]
    if all(c.ok for c in source_checks):
        source_checks.append(symmetry_check(src.t, {"stiffness": src.stiffness}))
    if not all(c.ok for c in source_checks):
        raise ExportRefused(path, CheckReport(tuple(source_checks)), "in the source profile")

    s = src.take(src.valid) if options.valid_only else src
    if len(s) < 2:
        what = "valid samples" if options.valid_only else "samples"
        raise InputError(path, f"{len(s)} {what}; at least 2 are needed to export")
    # no symmetrisation: source samples are exported bit for bit (their asymmetry, if any, is
    # rounding, below the symmetry check's tolerance)
    s = time_scaled(s, options.time_scale)
    source_rate = float(profile.info.rate_hz)
    if options.rate_hz is not None:
        scaled_rate = source_rate / options.time_scale if source_rate > 0 else 0.0
        if scaled_rate > 0 and options.rate_hz < scaled_rate * (1 - 1e-9):
            warnings.append(
                f"--rate {options.rate_hz:g} Hz is below the (scaled) source rate "
                f"{scaled_rate:g} Hz: samples between grid points are skipped"
            )
        try:
            s = resample(s, options.rate_hz)
        except ValueError as exc:  # an output too large to make
            raise InputError(path, str(exc)) from None
        if len(s) < 2:
            raise InputError(
                path,
                f"--rate {options.rate_hz:g} Hz puts {len(s)} sample on the profile's "
                f"{s.t[-1] - s.t[0]:g} s; at least 2 are needed to export",
            )
        output_rate = options.rate_hz
    else:
        output_rate = source_rate / options.time_scale
    if options.ramp_in_s:
        if not output_rate > 0:
            raise InputError(
                path, "--ramp-in needs a sample rate: the profile states none, give --rate HZ"
            )
        k_start = target.initial_stiffness_n_per_m * np.eye(3)  # type: ignore[operator]
        s = with_ramp_in(s, options.ramp_in_s, output_rate, k_start)
    if options.hold > 0:
        if not output_rate > 0:
            raise InputError(
                path, "--hold needs a sample rate: the profile states none, give --rate HZ"
            )
        s = with_hold(s, options.hold, output_rate)
    planned = None
    if options.approach_from is not None:
        s, planned = _with_approach(s, options, target, model, output_rate, path)
    elif options.format in POSE_FORMATS and s.orientation is not None:
        # the stiffest K before the profile's own first sample: a ramp-in ends at its K
        first = int(np.argmax(s.source_index >= 0)) if (s.source_index >= 0).any() else 0
        stiffest = max(s.stiffness[: first + 1], key=lambda m: np.linalg.eigvalsh(m).max())
        reach = approach_segment.reach_before_force_n(stiffest)
        warnings.append(
            f"the first message sets the equilibrium to the first pose: more than "
            f"{approach_segment.MAX_FORCE_N:g} N if the arm stands more than {reach * 1e3:.0f} "
            "mm from it (--from ready, joints:Q1,...,Q7 or pose:X,Y,Z,QX,QY,QZ,QW prepends a "
            "gentle approach)"
        )
    if (
        target.command_filter is None
        and target.rate_hz is not None
        and abs(output_rate - target.rate_hz) > 1e-6 * target.rate_hz
    ):
        warnings.append(
            f"output at {output_rate:g} Hz, {target.name} usually runs at {target.rate_hz:g} Hz "
            f"(--rate {target.rate_hz:g}, or interpolate on the robot)"
        )

    frame = None  # (N, 3, 3) base <- stiffness frame, when it is not the base
    if options.stiffness_frame == "ee":
        if s.orientation is None:
            raise InputError(
                path,
                "--stiffness-frame ee needs the end-effector orientation: the profile has none "
                "(give --orientation, or compute with a trajectory that has qx,qy,qz,qw)",
            )
        frame = Rotation.from_quat(s.orientation).as_matrix()
    full = target.full_damping and (
        options.format in FULL_DAMPING_FORMATS
        or (options.format in BAG_FORMATS and options.layout in FULL_DAMPING_LAYOUTS)
    )
    if options.robot_inertia is not None:
        # The arm's own inertia at each output sample: D follows the robot, not 1 kg.
        six = np.asarray(options.robot_inertia(s.t, s.position, s.orientation), dtype=float)
        if six.shape != (len(s.t), 6, 6):
            raise ValueError(f"robot_inertia gave shape {six.shape}, not ({len(s.t)}, 6, 6)")
        model = replace(
            model,
            inertia_series=translational_inertia(six),
            operational_series=six if full else None,
            inertia_source=options.robot_inertia.source,
        )
    k_framed = s.stiffness if frame is None else to_frame(s.stiffness, frame)
    offdiag = offdiagonal_share(k_framed)
    k = s.stiffness
    if options.diagonal:
        k = (
            _diagonal_part(k_framed)
            if frame is None
            else from_frame(_diagonal_part(k_framed), frame)
        )
    bounds = stiffness_bounds(params, target)

    clamp_report = None
    if options.clamp:
        lo = max(b.lo for b in bounds if b.lo is not None)
        his = [b.hi for b in bounds if b.hi is not None]
        hi = min(his) if his else math.inf
        if lo > hi:
            raise InputError(
                path,
                f"the bounds do not overlap: [{lo:g}, {hi:g}] N/m ({target.name} and parameters)",
            )
        k, clamp_report = clamp_profile(s.t, k, model, lo, hi)

    d = model.damping(k)
    d6 = None if options.diagonal else model.damping_6x6(k, options.rotational_stiffness)
    frames = track_frames(k) if options.format in FRAME_FORMATS else None
    offaxis = None
    if options.format == "principal" and frames is not None:
        r = frames.rotation
        d_axis = frames.per_axis(d)
        d_exec = symmetrise(np.einsum("nij,nj,nkj->nik", r, d_axis, r))
        offaxis = float(_share(d, d_exec).max(initial=0.0))
    elif options.diagonal:
        d_framed = d if frame is None else to_frame(d, frame)
        d_exec = (
            _diagonal_part(d_framed)
            if frame is None
            else from_frame(_diagonal_part(d_framed), frame)
        )
        offaxis = float(_share(d, d_exec).max(initial=0.0))
    else:
        d_exec = d
    if offaxis is not None and offaxis > DAMPING_OFFAXIS_WARN:
        warnings.append(
            f"the inertia couples the axes: per-axis damping drops up to {offaxis:.3g} of D "
            "(use a diagonal or scalar mass for per-axis encodings)"
        )
    out = Samples(s.t, s.position, k, s.haptic_stiffness, s.valid, s.source_index, s.orientation)

    checks = basic_checks(out.t, {"position": out.position, "stiffness": k, "damping": d_exec})
    checks.append(symmetry_check(out.t, {"stiffness": k, "damping": d_exec}))
    structural_ok = all(c.ok for c in checks)
    if structural_ok:
        checks.append(definiteness_check(out.t, k, d_exec))
        structural_ok = checks[-1].ok
    eig = np.linalg.eigvalsh(k)
    checks.extend(bound_check(out.t, eig, b) for b in bounds)
    checks.extend(_option_checks(options, target, offdiag, out.t, k, k_framed, d_exec))
    designed = None  # the D designed, where the controller executes less (clamped factors)
    if options.ros == 1 and options.layout == "mayr":
        from wiggle.export.layouts import MAYR_ROS1_FACTOR_BOUNDS, damping_factors

        f = damping_factors(k, d_exec)
        lo, hi = MAYR_ROS1_FACTOR_BOUNDS
        if ((f < lo) | (f > hi)).any():
            warnings.append(
                f"Mayr's ROS 1 controller clamps damping factors to [{lo:g}, {hi:g}]: factors "
                f"{f.min():.3g}-{f.max():.3g} are sent clamped, so D is less than designed "
                "(the damping ratio the arm gets is in the sidecar with --robot)"
            )
            if frame is None:
                # Everything below (the checks as executed, the bag, the sidecar) on the D
                # the controller executes: its rule on the clamped factors.
                designed = d_exec
                kd = np.diagonal(k, axis1=1, axis2=2)
                d_exec = np.einsum("ni,ij->nij", np.clip(f, lo, hi) * 2.0 * np.sqrt(kd), np.eye(3))
    stability = None
    executed = None
    command_filter = target.command_filter
    if target.name == "mayr":
        command_filter = mayr_filter(options.control_rate)  # per update, at the loop's rate
    if options.filter_time_constant_s is not None:
        command_filter = CommandFilter.from_time_constant(
            options.filter_time_constant_s,
            options.control_rate,
            f"--filter-time-constant {options.filter_time_constant_s:g} s at the controller's "
            f"{options.control_rate:g} Hz",
        )
        if options.filter_time_constant_s == 0:
            command_filter = None
    if structural_ok:
        if command_filter is None:
            check, stability = stability_check(out.t, model.unit_mass(k), model.unit_mass(d_exec))
        else:
            # The robot executes the filtered K and D: the check that counts is on those.
            # From what the controller holds when it starts (where its source states it).
            k_init = d_init = None
            if target.initial_stiffness_n_per_m is not None:
                k_init = target.initial_stiffness_n_per_m * np.eye(3)
                d_init = target.initial_damping_n_s_per_m * np.eye(3)  # type: ignore[operator]
            k_run = filtered(out.t, k, command_filter, k_init)
            d_run = filtered(out.t, d_exec, command_filter, d_init)
            _, commanded = stability_check(out.t, model.unit_mass(k), model.unit_mass(d_exec))
            check, stability = stability_check(
                out.t, model.unit_mass(k_run), model.unit_mass(d_run)
            )
            tau = command_filter.time_constant_s
            check = replace(check, name=f"{check.name}, as executed (filter tau {tau:.3g} s)")
            if (
                not check.ok
                and k_init is not None
                and not options.ramp_in_s
                and check.spans
                # the profile's first sample (after an approach, which holds the initial K)
                and check.spans[0].start_s
                <= out.t[0 if planned is None else approach_count(planned, output_rate)] + 1e-9
            ):
                check = replace(
                    check,
                    detail=f"{check.detail} (the controller starts at "
                    f"{target.initial_stiffness_n_per_m:g} N/m and filters from there: "
                    "--ramp-in S ramps to the profile's first K)",
                )
            zeta = executed_damping_ratio(model.unit_mass(k_run), model.unit_mass(d_run))
            low = zeta < model.damping_ratio * (1.0 - DAMPING_RATIO_RTOL)
            executed = Executed(
                command_filter, commanded, float(zeta.min()), sample_spans(out.t, low)
            )
            if low.any():
                warnings.append(
                    f"{target.name} filters K and D separately: the executed damping ratio falls "
                    f"to {zeta.min():.3g} (requested {model.damping_ratio:g}) in "
                    f"{len(executed.low_damping_spans)} span(s) (listed in the sidecar)"
                )
        checks.append(check)
    report = CheckReport(tuple(checks), stability)

    if frames is not None and frames.near_equal.any():
        spans = sample_spans(out.t, frames.near_equal)
        warnings.append(
            f"principal stiffnesses near-equal in {len(spans)} span(s) "
            "(frame poorly determined there; listed in the sidecar)"
        )
    return Prepared(
        samples=out,
        damping=d_exec,
        frames=frames,
        report=report,
        clamp=clamp_report,
        offdiag_share=offdiag,
        axis_offset_deg=principal_axis_offset_deg(k_framed),
        damping_offaxis_share=offaxis,
        source_rate_hz=source_rate,
        output_rate_hz=float(output_rate),
        target=target,
        bounds=bounds,
        warmup_samples=int((~out.valid).sum()),
        warnings=tuple(warnings),
        options=options,
        frame=frame,
        executed=executed,
        damping_model=model,
        damping6=d6,
        approach=planned,
        approach_samples=0 if planned is None else approach_count(planned, output_rate),
        damping_designed=designed,
    )


def approach_count(planned: approach_segment.Approach, rate_hz: float) -> int:
    """How many samples the approach takes at ``rate_hz``."""
    return max(1, math.ceil(planned.duration_s * rate_hz - 1e-9))


def _with_approach(
    s: Samples,
    options: ExportOptions,
    target: Target,
    model: DampingModel,
    rate_hz: float,
    path: Path | None,
) -> tuple[Samples, approach_segment.Approach]:
    """``s`` with the approach from ``options.approach_from`` prepended at ``rate_hz``:
    K held at the controller's initial stiffness (where the target states one) or the first
    K; its duration from the damping and the inertia the export states (the arm's at both
    ends of the approach with ``robot_inertia``)."""
    start = options.approach_from
    assert start is not None
    if not rate_hz > 0:
        raise InputError(
            path, "--from needs a sample rate: the profile states none, give --rate HZ"
        )
    if s.orientation is None:
        raise InputError(
            path, "--from: the approach needs the profile's orientation (--orientation)"
        )
    k_app = (
        target.initial_stiffness_n_per_m * np.eye(3)
        if target.initial_stiffness_n_per_m is not None
        else s.stiffness[0]
    )
    if options.robot_inertia is not None:
        ends_t = np.array([s.t[0] - 1.0, s.t[0]])
        ends_p = np.vstack([start.position, s.position[0]])
        ends_q = np.vstack([start.orientation, s.orientation[0]])
        six = np.asarray(options.robot_inertia(ends_t, ends_p, ends_q), dtype=float)
        lam = translational_inertia(six)
        d = replace(model, inertia_series=lam).damping(np.stack([k_app, k_app]))
        mass = float(np.linalg.eigvalsh(lam).max())
    else:
        d = model.damping(k_app[None])
        mass = float(np.linalg.eigvalsh(np.asarray(model.inertia, dtype=float)).max())
    d_max = float(np.linalg.eigvalsh(d).max())
    planned = approach_segment.plan(start, s.position[0], s.orientation[0], d_max, mass, k_app)
    n = approach_count(planned, rate_hz)
    u = np.arange(n) / n
    pos, quat = approach_segment.poses(start, s.position[0], s.orientation[0], u)
    t = s.t[0] - (n - np.arange(n)) / rate_hz
    out = Samples(
        np.concatenate([t, s.t]),
        np.concatenate([pos, s.position]),
        np.concatenate([np.repeat(k_app[None], n, axis=0), s.stiffness]),
        np.concatenate([np.repeat(s.haptic_stiffness[:1], n, axis=0), s.haptic_stiffness]),
        np.concatenate([np.ones(n, dtype=bool), s.valid]),
        np.concatenate([np.full(n, -1), s.source_index]),
        np.concatenate([quat, s.orientation]),
    )
    return out, planned


def to_frame(a: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``Rᵀ A R``: (N, 3, 3) base-frame matrices in the frames whose axes are R's (N, 3, 3)
    columns; (N, 6, 6) ones (translation first) with R on both blocks."""
    r = _acting_on(a, r)
    return symmetrise(np.einsum("nji,njk,nkl->nil", r, a, r))


def from_frame(a: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``R A Rᵀ``: back to the base frame (as :func:`to_frame`, 3x3 or 6x6)."""
    r = _acting_on(a, r)
    return symmetrise(np.einsum("nij,njk,nlk->nil", r, a, r))


def _acting_on(a: np.ndarray, r: np.ndarray) -> np.ndarray:
    """R, or ``diag(R, R)`` (N, 6, 6) for 6x6 matrices."""
    if a.shape[-1] != 6:
        return r
    r6 = np.zeros((len(r), 6, 6))
    r6[:, :3, :3] = r6[:, 3:, 3:] = r
    return r6


def _share(full: np.ndarray, kept: np.ndarray) -> np.ndarray:
    return np.linalg.norm(full - kept, axis=(1, 2)) / np.maximum(
        np.linalg.norm(full, axis=(1, 2)), 1e-300
    )


def refusal_hint(prepared_clamped: bool, report: CheckReport) -> str:
    """What to tell the user about a failed report."""
    if prepared_clamped:
        return "even after --clamp"
    if any(c.fixable for c in report.failed):
        return "--clamp clamps the stiffness to the bounds and rate-limits its increases"
    return ""


def prepare_export(profile: Profile, options: ExportOptions) -> Prepared:
    """:func:`prepare`, refusing a profile that fails any check.

    Raises
    ------
    ExportRefused
        naming the failed checks and their time spans.
    """
    p = prepare(profile, options)
    if not p.report.ok:
        raise ExportRefused(profile.path, p.report, refusal_hint(options.clamp, p.report))
    return p


__all__ = [
    "FORMATS",
    "ExportOptions",
    "Prepared",
    "offdiagonal_share",
    "prepare",
    "prepare_export",
    "principal_axis_offset_deg",
    "stiffness_bounds",
]
