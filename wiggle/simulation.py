"""``wiggle simulate``: a profile (or an export of one) executed by a simulated arm.

The paper demonstrated on a simulated remote robot: the profile is tried in simulation
before a real robot runs it. Here the arm (MuJoCo; the shipped Panda or the user's MJCF)
follows the trajectory under the Cartesian impedance law of the real controllers
(:mod:`wiggle.robot.controller`) with K(t) and D(t) exactly as the chosen ``--target``
receives them (the export's resampling, clamping and damping; the target's command filter
applied per tick, as the controller does), and is pushed at the tool to measure what it
realises:

* **K frozen** (steady state): at each probe time the command is held, and pushes of
  ``probe_force_n`` along x, y, z and along K's principal axes, each held long enough to
  settle, give the realised 3x3 stiffness, the ratio realised/commanded along each principal
  axis, the damping ratio and the 2 % settling time per axis; without friction also the
  closed loop's modes there (:mod:`wiggle.robot.modes`): the damping ratio of the
  least-damped mode a push along each principal axis excites.
* **while the profile plays**: the same pushes at the probe times during the run, each
  response measured against the same run without pushes (so the motion and the tracking
  error cancel).

Friction off and on (the model's joint friction) are the two bounds. The verdict: every
frictionless ratio within ``tolerance`` of 1.

Conventions: SI units, base frame of the robot (MuJoCo's world), quaternions (x, y, z, w).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import numpy as np

from wiggle.errors import InputError
from wiggle.export.bag_commands import is_bag, read_bag_commands
from wiggle.export.command_filter import CommandFilter
from wiggle.export.damping import DampingModel
from wiggle.export.pipeline import ExportOptions, from_frame, prepare_export
from wiggle.export.targets import TARGETS, Target, get_target
from wiggle.files.h5format import input_file, sniff_format
from wiggle.files.output import check_output
from wiggle.files.profile import FORMAT as PROFILE_FORMAT
from wiggle.files.profile import read_profile
from wiggle.files.simulation_result import write_simulation_result
from wiggle.robot.controller import Gains, stacked
from wiggle.robot.ik import FLANGE_DOWN, JointPath, follow_trajectory
from wiggle.robot.model import Arm, load_arm
from wiggle.robot.modes import linearise
from wiggle.robot.probes import STEADY_SHARE, analyse_step, principal_ratios, realised_stiffness
from wiggle.robot.run import Commands, Push, execute, wxyz

#: The controller's tick, s (the Panda's 1 kHz).
DEFAULT_RATE_HZ = 1000.0
#: A trajectory within this distance of the base's axis and below this height sits inside
#: the robot (a profile recorded without a trajectory is at the origin).
BASE_RADIUS_M, BASE_HEIGHT_M = 0.15, 0.35
#: The pushes' hold, s, within these (see _hold_s).
HOLD_MIN_S, HOLD_MAX_S = 2.0, 8.0
AXIS_NAMES = ("x", "y", "z")


@dataclass(frozen=True)
class SimulateOptions:
    """How to simulate (the ``wiggle simulate`` options).

    Attributes
    ----------
    robot : an MJCF file or a shipped robot's name (``panda``).
    target : the controller target (``wiggle export --target``): its rate, bounds, filter.
    damping : the damping model; with ``robot_inertia`` the arm's own Λ(q(t)) replaces it.
    robot_inertia : damping from the arm's operational-space inertia along the trajectory.
    clamp : clamp and rate-limit instead of refusing (as ``export --clamp``).
    rotational_stiffness : k_rot, N m/rad.
    at_m : where the trajectory's first point is placed, m (None: where it is).
    probe_at_s : probe times, s from the profile's start.
    probe_every_s : probes every this many seconds (when ``probe_at_s`` is empty).
    probe_force_n : the push, N.
    friction : ``"both"``, ``"off"`` or ``"on"``.
    tolerance : the verdict's relative tolerance on realised/commanded stiffness.
    tool_offset_m : the tool point along the last body's z, m (None: the model's).
    rate_hz : the controller's rate, Hz.
    playing : also probe while the profile plays.
    """

    robot: str = "panda"
    target: str = "generic"
    damping: DampingModel = field(default_factory=DampingModel)
    robot_inertia: bool = False
    clamp: bool = False
    rotational_stiffness: float = 10.0
    at_m: tuple[float, float, float] | None = None
    probe_at_s: tuple[float, ...] = ()
    probe_every_s: float | None = None
    probe_force_n: float = 5.0
    friction: Literal["both", "off", "on"] = "both"
    tolerance: float = 0.05
    tool_offset_m: float | None = None
    rate_hz: float = DEFAULT_RATE_HZ
    playing: bool = True

    def __post_init__(self) -> None:
        if self.friction not in ("both", "off", "on"):
            raise ValueError(f"--friction: expected both, off or on, got {self.friction!r}")
        for name, value, lo, hi in (
            ("--probe-force", self.probe_force_n, 1e-3, 100.0),
            ("--tolerance", self.tolerance, 1e-6, 10.0),
            ("--rate", self.rate_hz, 100.0, 10_000.0),
        ):
            if not (math.isfinite(value) and lo <= value <= hi):
                raise ValueError(f"{name}: must be in [{lo:g}, {hi:g}], got {value:g}")
        if self.probe_every_s is not None and not (
            math.isfinite(self.probe_every_s) and self.probe_every_s > 0
        ):
            raise ValueError(
                f"--probe-every: must be a positive number, got {self.probe_every_s:g}"
            )
        if self.at_m is not None and not all(math.isfinite(v) and abs(v) < 10 for v in self.at_m):
            raise ValueError("--at: three finite numbers x,y,z in metres (|v| < 10 m)")


@dataclass(frozen=True)
class Probe:
    """What the pushes at one probe time found (one friction case).

    Attributes
    ----------
    time_s : the probe time, s from the profile's start.
    commanded : (3, 3) K as executed at that time, N/m.
    axes : (3, 3) its principal axes (columns, ascending stiffness).
    frozen : (3, 3) the realised K with the command held, N/m.
    frozen_ratio : (3,) realised / commanded along each principal axis, K frozen.
    damping_ratio : (3,) ζ along each principal axis, K frozen.
    settling_s : (3,) 2 % settling time along each principal axis, K frozen, s.
    apparent_mass_kg : (3,) the fitted apparent mass along each principal axis, kg.
    mode_damping_ratio : (3,) ζ of the least-damped closed-loop mode a push along each
        principal axis excites (:mod:`wiggle.robot.modes`; NaN with friction).
    mode_frequency_hz : (3,) that mode's natural frequency, Hz (NaN with friction).
    playing : (3, 3) the realised K while the profile plays (NaN when not probed).
    playing_commanded : (3, 3) the commanded K over the playing pushes' steady part.
    playing_ratio : (3,) realised / commanded along each principal axis while playing.
    """

    time_s: float
    commanded: np.ndarray
    axes: np.ndarray
    frozen: np.ndarray
    frozen_ratio: np.ndarray
    damping_ratio: np.ndarray
    settling_s: np.ndarray
    apparent_mass_kg: np.ndarray
    mode_damping_ratio: np.ndarray
    mode_frequency_hz: np.ndarray
    playing: np.ndarray
    playing_commanded: np.ndarray
    playing_ratio: np.ndarray


@dataclass(frozen=True)
class CaseResult:
    """One friction case: its probes and the unprobed run's figures.

    Attributes
    ----------
    friction : whether the joints had friction.
    probes : one per probe time.
    tracking_max_m, tracking_rms_m : |x - x_d| of the unprobed run, m.
    torque_share : (7,) the largest |τ| over the torque limit, per joint.
    limit_margin_rad : (7,) the smallest distance to a joint limit, rad.
    trace : the unprobed run every 10 ticks (t, position, commanded, q, tau).
    """

    friction: bool
    probes: tuple[Probe, ...]
    tracking_max_m: float
    tracking_rms_m: float
    torque_share: np.ndarray
    limit_margin_rad: np.ndarray
    trace: dict[str, np.ndarray]


@dataclass(frozen=True)
class SimulationResult:
    """Everything ``simulate`` found, and the verdict."""

    source: Path
    output: Path | None
    robot: str
    target: str
    hold_s: float
    probe_force_n: float
    tolerance: float
    cases: tuple[CaseResult, ...]
    joint_path_error_m: float
    inertia_kg: np.ndarray
    warnings: tuple[str, ...]
    damping: dict[str, object]
    picture: Path | None = None

    @property
    def frictionless(self) -> CaseResult | None:
        return next((c for c in self.cases if not c.friction), None)

    @property
    def worst_deviation(self) -> float:
        """The largest |realised/commanded - 1| along a principal axis, K frozen, without
        friction: the verdict's figure (the steady state a controller promises)."""
        case = self.frictionless or self.cases[0]
        ratios = [p.frozen_ratio for p in case.probes]
        return float(np.max(np.abs(np.concatenate(ratios) - 1.0))) if ratios else 0.0

    @property
    def worst_playing_deviation(self) -> float | None:
        """The same while the profile plays (None when not probed): K changing under the
        push makes the response lag the command, so this is reported, not judged."""
        case = self.frictionless or self.cases[0]
        ratios = [p.playing_ratio for p in case.probes if np.all(np.isfinite(p.playing_ratio))]
        return float(np.max(np.abs(np.concatenate(ratios) - 1.0))) if ratios else None

    @property
    def ok(self) -> bool:
        return self.worst_deviation <= self.tolerance


def simulate(
    source: str | Path,
    options: SimulateOptions,
    output: str | Path | None = None,
    force: bool = False,
    progress=None,  # type: ignore[no-untyped-def]
    picture: str | Path | None = None,
    viewer: str | Path | None = None,
) -> SimulationResult:
    """Simulate ``source`` (a profile, or an ``npz``/``json`` export) and probe the arm.

    ``picture``: a PNG of the arm at the first probe time, the commanded and the realised
    compliance ellipsoids at the tool and the next 3 s of the trajectory
    (:func:`wiggle.robot.picture.render_arm`). ``viewer``: the run in Rerun, a ``.rrd`` or
    ``"spawn"`` (:func:`view_result`; the viewer extra); ``"web"`` is only checked here, the
    caller shows it with :func:`view_result` once it has printed the result.

    Raises
    ------
    InputError
        for an unusable input, model or placement (the pose the arm cannot reach, a
        trajectory inside the robot's base).
    """
    source = Path(source)
    if not is_bag(source):
        source = input_file(source, "a profile or an export (npz, json, bag)")
    if output is not None:
        output = check_output(Path(output), force, inputs=(source,))
    if picture is not None:
        picture = check_output(Path(picture), force, inputs=(source,))
        if picture.suffix.lower() != ".png":
            raise InputError(picture, "the picture is written as PNG: give a .png name")
    if viewer is not None:
        from wiggle.viewer.sink import check_sink

        check_sink(viewer, force, inputs=(source,))  # before any work
    warnings: list[str] = []
    commands, info = _commands(source, options, warnings)
    commands = _placed(commands, source, None if info.get("placed") else options.at_m, warnings)
    cases: list[CaseResult] = []
    frictions = {"both": (False, True), "off": (False,), "on": (True,)}[options.friction]
    arm = load_arm(options.robot, friction=False, tool_offset_m=options.tool_offset_m)
    path = _joint_path(arm, commands, source)
    inertia = np.array([arm.translational_inertia(q) for q in path.q[:: max(1, len(path.q) // 50)]])
    gains = info.get("gains") or Gains(
        rotational_stiffness_n_m_per_rad=options.rotational_stiffness
    )
    first = _probe_times(commands, options, HOLD_MIN_S, source, check_gaps=False)
    hold = _hold_s(arm, gains, commands, path, [_index(commands, t) for t in first])
    probe_times = _probe_times(commands, options, hold, source)
    for friction in frictions:
        run_arm = arm if not friction else load_arm(options.robot, True, options.tool_offset_m)
        cases.append(_case(run_arm, commands, path, probe_times, hold, options, gains, progress))
    result = SimulationResult(
        source=source,
        output=output,
        robot=str(arm.path),
        target=options.target,
        hold_s=hold,
        probe_force_n=options.probe_force_n,
        tolerance=options.tolerance,
        cases=tuple(cases),
        joint_path_error_m=path.position_error_m,
        inertia_kg=inertia.mean(axis=0),
        warnings=tuple(warnings),
        damping=info["damping"],
    )
    if output is not None:
        write_result(result, output, force)
    if picture is not None:
        _picture(arm, commands, path, cases[0], Path(picture), force)
        result = replace(result, picture=Path(picture))
    if viewer is not None and str(viewer) != "web":
        view_result(result, viewer, options, force, arm=arm)
    return result


def view_result(
    result: SimulationResult,
    sink: str | Path,
    options: SimulateOptions,
    force: bool = False,
    arm: Arm | None = None,
    on_url=None,  # type: ignore[no-untyped-def]
    keep_serving=None,  # type: ignore[no-untyped-def]
) -> None:
    """The first case's run in Rerun (:func:`wiggle.viewer.simulation_view.view_simulation`):
    a ``.rrd``, ``"spawn"``, or ``"web"`` (its URL to ``on_url``, served until
    ``keep_serving`` returns). ``simulate(viewer=...)`` calls it for files and spawn; a
    caller that prints the result first calls it itself for ``"web"``."""
    from wiggle.viewer.simulation_view import view_simulation

    if arm is None:
        arm = load_arm(options.robot, friction=False, tool_offset_m=options.tool_offset_m)
    case = result.cases[0]
    tr = case.trace
    view_simulation(
        sink,
        arm,
        tr["t"],
        tr["position"],
        tr["commanded"],
        tr["q"],
        np.array([p.time_s for p in case.probes]),
        np.array([p.commanded for p in case.probes]),
        np.array([p.frozen for p in case.probes]),
        options.probe_force_n,
        force,
        on_url=on_url,
        keep_serving=keep_serving,
    )


def _picture(
    arm: Arm, commands: Commands, path: JointPath, case: CaseResult, out: Path, force: bool
) -> None:
    from wiggle.robot.picture import render_arm

    probe = case.probes[0]
    i = _index(commands, probe.time_s)
    ahead = commands.position[
        i : i + round(3.0 * commands.rate_hz) : max(1, round(commands.rate_hz / 20))
    ]
    render_arm(
        arm, _path_q(path, commands, i), out, probe.commanded, probe.frozen, ahead, force=force
    )


def _commands(source: Path, options: SimulateOptions, warnings: list[str]) -> tuple[Commands, dict]:
    """The command stream of a profile (through the export pipeline) or of an export file."""
    if is_bag(source):
        if options.robot_inertia:
            raise InputError(
                source,
                "an export carries its own damping: --robot-inertia applies to a profile "
                "(or export the profile with --robot)",
            )
        return _bag_commands(source, options)
    fmt = sniff_format(source)
    target = get_target(options.target)
    if fmt == PROFILE_FORMAT:
        profile = read_profile(source)
        position = np.asarray(profile.position, dtype=float)
        if options.at_m is not None:
            position = position - position[0] + np.asarray(options.at_m, dtype=float)
        _refuse_inside_base(position, np.asarray(profile.t) - profile.t[0], source)
        robot_inertia = None
        if options.robot_inertia:
            # The export's own rule (export --robot): D from Λ(q(t)) at every output sample.
            from wiggle.robot.inertia import InertiaAlongPath

            robot_inertia = InertiaAlongPath(load_arm(options.robot, False, options.tool_offset_m))
        try:
            export_options = ExportOptions(
                format="npz",
                rate_hz=target.rate_hz or options.rate_hz,
                damping=options.damping,
                target=options.target,
                rotational_stiffness=options.rotational_stiffness,
                clamp=options.clamp,
                at_m=options.at_m,
                robot_inertia=robot_inertia,
            )
        except ValueError as exc:
            raise InputError(None, str(exc)) from None
        prepared = prepare_export(profile, export_options)
        warnings.extend(prepared.warnings)
        s = prepared.samples
        orientation = s.orientation
        rate = prepared.output_rate_hz
        commands = Commands(
            s.t - s.t[0],
            s.position,
            orientation if orientation is not None else np.empty((len(s.t), 0)),
            s.stiffness,
            prepared.damping,
            rate,
            _filter_step(target.command_filter, options.rate_hz),
            _target_initial_kd(target),
            prepared.damping6,
        )
        model = prepared.damping_model or options.damping
        return commands, {"damping": model.describe(), "placed": True}
    if fmt is not None:
        raise InputError(
            source, f"is a {fmt} file; simulate takes a profile or an export (npz, json)"
        )
    if options.robot_inertia:
        raise InputError(
            source,
            "an export carries its own damping: --robot-inertia applies to a profile "
            "(or export the profile with --robot)",
        )
    return _export_commands(source, options, warnings)


def _export_commands(
    source: Path, options: SimulateOptions, warnings: list[str]
) -> tuple[Commands, dict]:
    """An ``npz`` or ``json`` export, as written by ``wiggle export``."""
    suffix = source.suffix.lower()
    try:
        if suffix == ".npz":
            with np.load(source, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
            meta = json.loads(str(arrays.pop("meta"))) if "meta" in arrays else {}
        elif suffix == ".json":
            doc = json.loads(source.read_text(encoding="utf-8"))
            meta = doc.pop("meta", {})
            arrays = {k: np.asarray(v, dtype=float) for k, v in doc.items() if k != "valid"}
        else:
            raise InputError(
                source, "not a profile, and not an npz or json export (bags: not yet simulated)"
            )
    except (OSError, ValueError, KeyError) as exc:
        raise InputError(source, f"not a readable export ({exc})") from None
    for name, tail in (("t", ()), ("position", (3,)), ("stiffness", (3, 3)), ("damping", (3, 3))):
        if name not in arrays:
            raise InputError(source, f"has no {name!r} (not a wiggle export of a profile)")
        a = np.asarray(arrays[name], dtype=float)
        if a.shape[1:] != tail or len(a) != len(arrays["t"]) or not np.all(np.isfinite(a)):
            raise InputError(source, f"{name!r} has shape {a.shape} or non-finite values", name)
        arrays[name] = a
    t = arrays["t"]
    if len(t) < 2 or np.any(np.diff(t) <= 0):
        raise InputError(source, "time must hold at least 2 strictly increasing samples", "t")
    if isinstance(meta, dict) and meta.get("stiffness_frame") == "ee":
        _to_base_frame(source, arrays)
    rate = 1.0 / float(np.median(np.diff(t)))
    target = _sidecar_target(meta, options.target)
    orientation = arrays.get("orientation")
    damping = meta.get("damping", {}) if isinstance(meta, dict) else {}
    damping6, gains = None, None
    if "damping_6x6" in arrays:
        damping6 = np.asarray(arrays["damping_6x6"], dtype=float)
        if damping6.shape != (len(t), 6, 6) or not np.all(np.isfinite(damping6)):
            raise InputError(
                source, f"'damping_6x6' has shape {damping6.shape} or non-finite values"
            )
        # The rotational stiffness the 6x6 was designed for, as the export states it.
        six = damping.get("damping_6x6") if isinstance(damping, dict) else None
        k_rot = six.get("rotational_stiffness_nm_per_rad") if isinstance(six, dict) else None
        if isinstance(k_rot, int | float) and k_rot > 0:
            gains = Gains(rotational_stiffness_n_m_per_rad=float(k_rot))
    commands = Commands(
        t - t[0],
        arrays["position"],
        np.asarray(orientation, dtype=float) if orientation is not None else np.empty((len(t), 0)),
        arrays["stiffness"],
        arrays["damping"],
        rate,
        *_sidecar_filter(meta, target, options.rate_hz),
        damping6=damping6,
    )
    return commands, {"damping": damping, "gains": gains}


def _to_base_frame(source: Path, arrays: dict[str, np.ndarray]) -> None:
    """K, D and D₆ of an export written in the end-effector frame, back in the base frame
    (``R A Rᵀ`` per sample, R the orientation's rotation; both blocks of D₆)."""
    from scipy.spatial.transform import Rotation

    if "orientation" not in arrays:
        raise InputError(source, "is in the end-effector frame but holds no orientation")
    r = Rotation.from_quat(np.asarray(arrays["orientation"], dtype=float)).as_matrix()
    for name in ("stiffness", "damping", "damping_6x6"):
        if name in arrays:
            arrays[name] = from_frame(np.asarray(arrays[name], dtype=float), r)


def _bag_commands(source: Path, options: SimulateOptions) -> tuple[Commands, dict]:
    """A ROS 1 or ROS 2 bag in one of the controllers' layouts: what ``rosbag play`` sends."""
    bag = read_bag_commands(source)
    rate = 1.0 / float(np.median(np.diff(bag.t)))
    target = _sidecar_target(bag.meta, options.target)
    commands = Commands(
        bag.t,
        bag.position,
        bag.orientation,
        bag.stiffness,
        bag.damping,
        rate,
        *_sidecar_filter(bag.meta, target, options.rate_hz),
        damping6=bag.damping6,
    )
    gains = Gains(bag.rotational_stiffness, bag.rotational_damping)
    damping = bag.meta.get("damping", {}) if isinstance(bag.meta.get("damping"), dict) else {}
    return commands, {"damping": damping, "gains": gains, "layout": bag.layout}


def _sidecar_target(meta: object, fallback: str) -> Target:
    """The controller target an export was made for (its sidecar's), else ``fallback``."""
    entry = meta.get("target") if isinstance(meta, dict) else None
    name = entry.get("name") if isinstance(entry, dict) else None
    return get_target(name if name in TARGETS else fallback)


def _sidecar_filter(
    meta: object, target: Target, tick_hz: float
) -> tuple[float, np.ndarray | None]:
    """The filter share per tick and the initial ``[K | D]`` the export's sidecar modelled
    (its ``executed`` block: the filter as given to the export), else the target's."""
    executed = meta.get("executed") if isinstance(meta, dict) else None
    if not isinstance(executed, dict):
        return _filter_step(target.command_filter, tick_hz), _target_initial_kd(target)
    f = executed.get("command_filter", {})
    try:
        command_filter = CommandFilter(float(f["step_per_tick"]), float(f["tick_hz"]), "sidecar")
    except (KeyError, TypeError, ValueError):
        command_filter = target.command_filter
    return _filter_step(command_filter, tick_hz), _initial_kd(executed.get("initial_state"))


def _target_initial_kd(target: Target) -> np.ndarray | None:
    """``[K | D]`` (3, 6) the target's controller holds when it starts, or None."""
    k, d = target.initial_stiffness_n_per_m, target.initial_damping_n_s_per_m
    if k is None or d is None:
        return None
    return np.hstack([k * np.eye(3), d * np.eye(3)])


def _initial_kd(state: object) -> np.ndarray | None:
    """``[K | D]`` (3, 6) of an ``initial_state`` entry (isotropic values), or None."""
    if not isinstance(state, dict):
        return None
    try:
        k = float(state["stiffness_n_per_m"])
        d = float(state["damping_n_s_per_m"])
    except (KeyError, TypeError, ValueError):
        return None
    return np.hstack([k * np.eye(3), d * np.eye(3)])


def _filter_step(command_filter, tick_hz: float) -> float:  # type: ignore[no-untyped-def]
    """The filter's share per tick of ``tick_hz`` (its own tick rate may differ)."""
    if command_filter is None or command_filter.step >= 1.0:
        return 1.0
    return -math.expm1(command_filter.tick_hz / tick_hz * math.log1p(-command_filter.step))


def _placed(
    commands: Commands,
    source: Path,
    at_m: tuple[float, float, float] | None,
    warnings: list[str],
) -> Commands:
    """The trajectory where the arm can work: moved to ``at_m``; flange down without an
    orientation; refused inside the robot's base."""
    position = commands.position
    if at_m is not None:
        position = position - position[0] + np.asarray(at_m, dtype=float)
    _refuse_inside_base(position, commands.t, source)
    orientation = commands.orientation
    if orientation.shape[1:] != (4,):
        orientation = np.tile(np.asarray(FLANGE_DOWN), (len(commands), 1))
        warnings.append("the profile has no end-effector orientation: simulated flange down")
    return replace(commands, position=position, orientation=orientation)


def _refuse_inside_base(position: np.ndarray, t: np.ndarray, source: Path) -> None:
    radial = np.linalg.norm(position[:, :2], axis=1)
    inside = (radial < BASE_RADIUS_M) & (position[:, 2] < BASE_HEIGHT_M)
    if inside.any():
        i = int(np.argmax(inside))
        raise InputError(
            source,
            f"the trajectory is inside the robot's base at t = {t[i]:.3f} s "
            f"({position[i][0]:.3f}, {position[i][1]:.3f}, {position[i][2]:.3f}) m "
            "(a profile recorded without a trajectory sits at the origin): place it in the "
            "workspace with --at x,y,z, e.g. --at 0.5,0,0.4",
        )


def _ik_step(commands: Commands) -> int:
    """Command samples per joint-path sample: the path is solved at 100 Hz."""
    return max(1, round(commands.rate_hz / 100.0))


def _path_q(path: JointPath, commands: Commands, i: int) -> np.ndarray:
    """The joint-path sample nearest before command sample ``i``."""
    return path.q[min(i // _ik_step(commands), len(path.q) - 1)]


def _joint_path(arm: Arm, commands: Commands, source: Path) -> JointPath:
    """The arm's joints along the trajectory (100 Hz), refused where it cannot reach."""
    index = np.arange(0, len(commands), _ik_step(commands))
    return follow_trajectory(
        arm, commands.t[index], commands.position[index], commands.orientation[index], str(source)
    )


def _hold_s(
    arm: Arm, gains: Gains, commands: Commands, path: JointPath, indices: list[int]
) -> float:
    """A push's hold: the time every push at the probe times takes to reach its final
    displacement (:meth:`wiggle.robot.modes.ClosedLoop.steady_after_s`, the arm linearised
    there; 8 s at most, and for an unstable loop), so that the last tenth of the hold is the
    final displacement and the settling time is measured against it: the tool's turn on the
    rotational spring is slower than the translation (0.4 s time constant on the Panda at
    k_rot = 10 N m/rad), and a hold sized for the translation alone ended inside that tail
    (realised K 1 % high, settling short)."""
    hold = 0.0
    for i in indices:
        held = commands.frozen_at(i)
        k = held.stiffness[0]
        loop = linearise(
            arm,
            gains,
            _path_q(path, commands, i),
            held.position[0],
            wxyz(held.orientation[0]),
            stacked(k, held.executed_damping[0], gains.rotational_damping),
        )
        directions = np.vstack([np.eye(3), np.linalg.eigh(k)[1].T])
        hold = max(hold, loop.steady_after_s(directions, HOLD_MAX_S))
    return float(min(HOLD_MAX_S, max(HOLD_MIN_S, hold / (1.0 - STEADY_SHARE))))


def _index(commands: Commands, t: float) -> int:
    """The command sample in force at ``t`` s from the start."""
    return min(int(t * commands.rate_hz + 1e-9), len(commands) - 1)


def _probe_times(
    commands: Commands, options: SimulateOptions, hold: float, source: Path, check_gaps: bool = True
) -> tuple[float, ...]:
    duration = commands.duration_s
    if options.probe_at_s:
        times = tuple(sorted(options.probe_at_s))
    else:
        every = options.probe_every_s or max(2.0 * hold, duration / 4.0)
        times = tuple(float(t) for t in np.arange(every / 2.0, duration, every))
        if not times:
            times = (duration / 2.0,)
    for t in times:
        if not 0.0 <= t < duration:
            raise InputError(
                source, f"probe time {t:g} s is outside the profile's 0-{duration:g} s"
            )
    gaps = np.diff(times)
    # (a tolerance: the default spacing is 2 hold exactly, and np.arange's steps round)
    if check_gaps and options.playing and len(gaps) and gaps.min() < 2.0 * hold * (1 - 1e-9):
        raise InputError(
            None,
            f"probes {gaps.min():g} s apart, but each push is held {hold:.2f} s and released as "
            f"long: give --probe-every {2.0 * hold:.2f} or more (or --no-playing)",
        )
    return times


def _case(
    arm: Arm,
    commands: Commands,
    path: JointPath,
    probe_times: tuple[float, ...],
    hold: float,
    options: SimulateOptions,
    gains: Gains,
    progress,  # type: ignore[no-untyped-def]
) -> CaseResult:
    force = options.probe_force_n
    dt = arm.timestep_s
    indices = [_index(commands, t) for t in probe_times]
    frozen = []
    for t_p, i in zip(probe_times, indices, strict=True):
        frozen.append(
            _frozen_probe(arm, commands, i, _path_q(path, commands, i), hold, force, gains, t_p)
        )
        if progress is not None:
            progress("frozen", t_p)
    duration = commands.duration_s + (2.0 * hold if options.playing else 0.0)
    windows = tuple((t, t + hold) for t in probe_times)
    nominal = execute(
        arm, commands, path.q[0], duration, gains, windows=windows if options.playing else ()
    )
    trace = nominal.trace
    err = np.linalg.norm(trace["position"] - trace["commanded"], axis=1)
    probes = []
    playing_k = [np.full((3, 3), np.nan) for _ in probe_times]
    playing_cmd = [np.full((3, 3), np.nan) for _ in probe_times]
    playing_ratio = [np.full(3, np.nan) for _ in probe_times]
    if options.playing:
        # Pushes along x, y and z at every probe time, one run each; the principal axes'
        # ratios follow from the realised 3x3 K (vᵀ K_realised v over vᵀ K_commanded v).
        columns = np.zeros((len(probe_times), 3, 3))
        for a in range(3):
            u = np.eye(3)[a]
            pushes = tuple(Push(t_p, hold, force * u) for t_p in probe_times)
            run = execute(
                arm, commands, path.q[0], duration, gains, pushes, windows, record_every=10**9
            )
            for p in range(len(probe_times)):
                columns[p, a] = analyse_step(
                    run.windows[p] - nominal.windows[p], u, force, dt
                ).steady_m
            if progress is not None:
                progress("playing", a)
        tail = max(2, round(0.1 * hold * commands.rate_hz))
        for p in range(len(probe_times)):
            stop = min(indices[p] + round(hold * commands.rate_hz), len(commands))
            playing_cmd[p] = commands.stiffness[max(indices[p], stop - tail) : stop].mean(axis=0)
            playing_k[p] = realised_stiffness(columns[p], force)
            playing_ratio[p], _ = principal_ratios(playing_k[p], playing_cmd[p])
    for p, fz in enumerate(frozen):
        probes.append(
            replace(
                fz,
                playing=playing_k[p],
                playing_commanded=playing_cmd[p],
                playing_ratio=playing_ratio[p],
            )
        )
    return CaseResult(
        friction=arm.friction,
        probes=tuple(probes),
        tracking_max_m=float(err.max()),
        tracking_rms_m=float(np.sqrt(np.mean(err**2))),
        torque_share=nominal.torque_share,
        limit_margin_rad=nominal.limit_margin_rad,
        trace=trace,
    )


def _frozen_probe(
    arm: Arm,
    commands: Commands,
    i: int,
    q_p: np.ndarray,
    hold: float,
    force: float,
    gains: Gains,
    t_p: float,
) -> Probe:
    """K, D and the pose of sample ``i`` held; pushes along x, y, z and the principal axes,
    each held ``hold`` s and released as long."""
    from scipy.spatial.transform import Rotation

    held = commands.frozen_at(i)
    k_cmd = held.stiffness[0]
    lam, v = np.linalg.eigh(k_cmd)
    directions = [np.eye(3)[a] for a in range(3)] + [v[:, a] for a in range(3)]
    # Start where the held pose puts the arm, the null space at rest there.
    from wiggle.robot.ik import solve_pose

    r_p = Rotation.from_quat(held.orientation[0]).as_matrix()
    q_start, _, _ = solve_pose(arm, held.position[0], r_p, q_p, 200)
    pushes = tuple(Push(2.0 * hold * j, hold, force * u) for j, u in enumerate(directions))
    windows = tuple((2.0 * hold * j, 2.0 * hold * j + hold) for j in range(len(directions)))
    run = execute(
        arm, held, q_start, 2.0 * hold * len(directions), gains, pushes, windows, record_every=10**9
    )
    dt = arm.timestep_s
    x_d = held.position[0]
    responses = [
        analyse_step(w - x_d, u, force, dt) for w, u in zip(run.windows, directions, strict=True)
    ]
    k_real = realised_stiffness(np.array([r.steady_m for r in responses[:3]]), force)
    principal = responses[3:]
    ratios = np.array([r.stiffness_n_per_m for r in principal]) / lam
    mode_zeta, mode_hz = np.full(3, np.nan), np.full(3, np.nan)
    if not arm.friction:
        loop = linearise(
            arm,
            gains,
            q_start,
            x_d,
            wxyz(held.orientation[0]),
            stacked(k_cmd, held.executed_damping[0], gains.rotational_damping),
        )
        for a in range(3):
            mode = loop.along(v[:, a])
            mode_zeta[a], mode_hz[a] = mode.damping_ratio, mode.frequency_hz
    probe = Probe(
        time_s=float(t_p),
        commanded=k_cmd,
        axes=v,
        frozen=k_real,
        frozen_ratio=ratios,
        damping_ratio=np.array([r.damping_ratio for r in principal]),
        settling_s=np.array([r.settling_s for r in principal]),
        apparent_mass_kg=np.array([r.apparent_mass_kg for r in principal]),
        mode_damping_ratio=mode_zeta,
        mode_frequency_hz=mode_hz,
        playing=np.full((3, 3), np.nan),
        playing_commanded=np.full((3, 3), np.nan),
        playing_ratio=np.full(3, np.nan),
    )
    return probe


def write_result(result: SimulationResult, output: Path, force: bool) -> None:
    """The result as HDF5 (:mod:`wiggle.files.simulation_result`): one group per case."""
    attrs: dict[str, object] = {
        "source_file": str(result.source),
        "robot": result.robot,
        "target": result.target,
        "hold_s": result.hold_s,
        "probe_force_n": result.probe_force_n,
        "tolerance": result.tolerance,
        "worst_deviation": result.worst_deviation,
        "ok": result.ok,
        "damping": result.damping,
        "warnings": list(result.warnings),
    }
    cases = {}
    for case in result.cases:
        probes = case.probes
        cases["friction_on" if case.friction else "friction_off"] = {
            "tracking_max_m": case.tracking_max_m,
            "tracking_rms_m": case.tracking_rms_m,
            "probe_time": np.array([p.time_s for p in probes]),
            "stiffness_commanded": np.array([p.commanded for p in probes]),
            "principal_axes": np.array([p.axes for p in probes]),
            "stiffness_frozen": np.array([p.frozen for p in probes]),
            "ratio_frozen": np.array([p.frozen_ratio for p in probes]),
            "damping_ratio": np.array([p.damping_ratio for p in probes]),
            "settling_time": np.array([p.settling_s for p in probes]),
            "apparent_mass": np.array([p.apparent_mass_kg for p in probes]),
            "mode_damping_ratio": np.array([p.mode_damping_ratio for p in probes]),
            "mode_frequency": np.array([p.mode_frequency_hz for p in probes]),
            "stiffness_playing": np.array([p.playing for p in probes]),
            "stiffness_playing_commanded": np.array([p.playing_commanded for p in probes]),
            "ratio_playing": np.array([p.playing_ratio for p in probes]),
            "torque_share": case.torque_share,
            "limit_margin": case.limit_margin_rad,
            **{f"trace_{k}": v for k, v in case.trace.items()},
        }
    write_simulation_result(output, attrs, cases, force)
