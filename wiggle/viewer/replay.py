"""``wiggle view``: sessions and profiles on the Rerun timeline, to scrub through.

A replay is drawn by the live view's own drawer (:class:`wiggle.viewer.screen.ScreenWriter`)
from the frames the live loop made (:func:`screen_frames`), so it shows what the live screen
showed at that time, pane by pane: the commanded ellipsoid from the profile (a session is
computed with its own stored parameters, exactly as ``compute`` and ``score`` do: the live
K), the marker, perturbation and force felt from the session; for a study, each trial's
reference while it runs, the live accuracies (eqs. 11 and 14), and at the press the
demonstrated ellipsoid in white over the reference (``world/press/...``) with its numbers,
for :data:`wiggle.viewer.scene.PRESS_HOLD_S`. A trial the recording ended in is logged as
unfinished. ``every_s`` adds a trail of ellipsoids along the trajectory (``world/trail``).

Several files go into one recording, each under its own name where the views find it
(``world/<stem>/commanded``, ``plots/principal/<stem>/k1``, ``events/<stem>``:
:func:`wiggle.viewer.scene.entity`).
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from wiggle.compute import compute_profile
from wiggle.errors import InputError
from wiggle.files.h5format import sniff_format
from wiggle.files.profile import FORMAT as PROFILE_FORMAT
from wiggle.files.profile import read_profile
from wiggle.files.session import FORMAT as SESSION_FORMAT
from wiggle.files.session import read_session
from wiggle.params import Params
from wiggle.study.metrics import orientation_accuracy, orientation_error, size_accuracy
from wiggle.study.scoring import stored_references
from wiggle.viewer import require_rerun, scene
from wiggle.viewer.screen import RATE_3D_HZ, Press, ScreenConfig, ScreenFrame, ScreenWriter
from wiggle.viewer.sink import check_sink, recording

#: The most ellipsoids a trail (``every_s``) draws: more is no picture, only memory.
MAX_TRAIL = 10_000
#: The force plot's note when no file holds a force.
NO_FORCE_NOTE = (
    "A profile carries no device force: view its session for the force the operator felt."
)
#: The accuracy plot's note when no file holds a trial.
NO_TRIALS_NOTE = "No trials: a free demonstration has no reference, so no accuracy."


def view_files(
    paths: Sequence[str | Path],
    sink: str | Path | None,
    every_s: float | None = None,
    force: bool = False,
    on_warning: Callable[[str], None] | None = None,
    robot: str | Path | None = None,
    at_m: tuple[float, float, float] | None = None,
    on_url: Callable[[str], None] | None = None,
    keep_serving: Callable[[], None] | None = None,
) -> None:
    """Log ``paths`` (sessions or profiles) into a recording ``sink`` (``.rrd``), the web
    viewer (``"web"``: its URL to ``on_url``, served until ``keep_serving`` returns), or the
    native viewer (None or ``"spawn"``).

    ``robot``: an MJCF file or a shipped robot (``panda``): the arm is drawn with its tool
    on the end-effector's pose at every 3D frame (the paper's Fig. 2), its joints from
    inverse kinematics along the path (flange down where the profile has no orientation).
    ``at_m``: the whole scene moved so the trajectory starts there (m, base frame), as
    ``simulate --at`` places it.

    Raises
    ------
    InputError
        for an unreadable input or an output that exists (without ``force``).
    ViewerUnavailable
        without ``rerun-sdk``, or when the native viewer cannot start.
    """
    rr = require_rerun()
    paths = [Path(p) for p in paths]
    check_sink(sink, force, inputs=paths)  # before any work
    loaded = [_load(p) for p in paths]  # every input read before anything is written
    if every_s is not None and every_s > 0:
        for item in loaded:
            t = np.asarray(item.profile.t)
            count = (t[-1] - t[0]) / every_s + 1 if len(t) else 0
            if not count <= MAX_TRAIL:
                raise InputError(
                    item.path,
                    f"--every {every_s:g} s makes {count:.3g} ellipsoids over its "
                    f"{t[-1] - t[0]:g} s; at most {MAX_TRAIL} (--every "
                    f"{(t[-1] - t[0]) / (MAX_TRAIL - 1):.3g} or more)",
                )
    if at_m is not None:
        for item in loaded:
            item.offset = np.asarray(at_m, dtype=float) - item.position[0]
            item.position = item.position + item.offset
    arms = [_arm_path(item, robot) for item in loaded] if robot is not None else None
    rec = rr.RecordingStream("wiggle", make_default=False)
    geometry = _geometry(loaded, arms)
    has_force = any(
        item.session is not None and item.session.samples.force is not None for item in loaded
    )
    has_trials = any(item.profile.references for item in loaded)
    bp = scene.blueprint(rr, geometry, force=has_force, accuracy=has_trials)
    notes = {} if has_force else {scene.FORCE_NOTE: NO_FORCE_NOTE}
    if not has_trials:
        notes[scene.ACCURACY_NOTE] = NO_TRIALS_NOTE
    force_scale = geometry.force_scale(max(item.params.haptic.force_max_n for item in loaded))
    has_marker = any(item.session is not None for item in loaded)
    key = scene.key_text(geometry, force_scale if has_force else None, marker=has_marker)
    with recording(
        rec, sink, force, inputs=paths, blueprint=bp, on_url=on_url, keep_serving=keep_serving
    ):
        scene.log_static(rr, rec, geometry, key, notes)
        for k, item in enumerate(loaded):
            root = item.path.stem if len(loaded) > 1 else ""
            arm = arms[k] if arms else None
            _log_item(rr, rec, item, root, every_s, on_warning, geometry, arm)


class _Loaded:
    """One input: its profile (computed for a session) and, for a session, its samples."""

    def __init__(self, path: Path, kind: str, profile: Any, session: Any) -> None:
        self.path = path
        self.kind = kind
        self.profile = profile
        self.session = session
        self.position = np.asarray(profile.position)
        params = Params.from_dict(profile.info.params, origin=str(path), path=path)
        self.params = params
        self.reach_m = float(np.sqrt(2.0) * params.method.sigma_max_m)
        #: Added to every position logged (``at_m``), m.
        self.offset = np.zeros(3)


def _geometry(
    loaded: Sequence[_Loaded], arms: Sequence[tuple[Any, dict[int, np.ndarray]]] | None
) -> scene.ViewGeometry:
    """The views fitted to the work: every end-effector position, the marker's reach around
    it (``sqrt(2) sigma_max``, where it turns red; the largest ellipsoid, ``sigma_max``,
    fits inside), and the arm where drawn; from the first file's operator side."""
    points = np.vstack([item.position for item in loaded])
    margin = max(item.reach_m for item in loaded)
    extra = None
    if arms:
        from wiggle.robot.shapes import arm_shapes, shape_points

        extra = np.vstack(
            [
                shape_points(arm_shapes(arm, q))
                for arm, joints in arms
                for q in list(joints.values())[:: max(1, len(joints) // 8)]
            ]
        )
    return scene.fit_geometry(points, loaded[0].params.device.rotation, margin, extra)


def _frame_times(item: _Loaded) -> np.ndarray:
    """The rows logged in 3D: at most RATE_3D_HZ per second, the last always."""
    p = item.profile
    step = max(1, math.ceil(p.info.rate_hz / RATE_3D_HZ - 1e-9)) if p.info.rate_hz > 0 else 1
    return np.unique(np.r_[np.arange(0, len(p.t), step), len(p.t) - 1])


def _arm_path(item: _Loaded, robot: str | Path) -> tuple[Any, dict[int, np.ndarray]]:
    """The arm and its joints at each 3D row: inverse kinematics along the placed path."""
    from wiggle.robot.ik import follow_trajectory
    from wiggle.robot.model import load_arm

    arm = load_arm(robot)
    p = item.profile
    index = _frame_times(item)
    quats = None if p.orientation is None else np.asarray(p.orientation)[index]
    path = follow_trajectory(
        arm, np.asarray(p.t)[index], item.position[index], quats, source=str(item.path)
    )
    return arm, dict(zip(index.tolist(), path.q, strict=True))


def _load(path: Path) -> _Loaded:
    if not path.is_file():
        raise InputError(path, "no such file" if not path.exists() else "is not a file")
    fmt = sniff_format(path)
    if fmt == SESSION_FORMAT:
        # Computed with the session's own parameters, in a temporary directory: the same
        # ellipsoids compute and score give (a free demonstration too, unlike scoring).
        with tempfile.TemporaryDirectory(prefix="wiggle-view-") as tmp:
            profile = read_profile(compute_profile(path, Path(tmp) / "p.h5").output)
        return _Loaded(path, "session", dataclasses.replace(profile, path=path), read_session(path))
    if fmt == PROFILE_FORMAT:
        return _Loaded(path, "profile", read_profile(path), None)
    raise InputError(
        path, "not a wiggle session or profile (HDF5 with format wiggle-session or wiggle-profile)"
    )


def _log_item(
    rr: Any,
    rec: Any,
    item: _Loaded,
    root: str,
    every_s: float | None,
    on_warning: Callable[[str], None] | None,
    view: scene.ViewGeometry,
    arm_path: tuple[Any, dict[int, np.ndarray]] | None = None,
) -> None:
    """One file through the live view's drawer, from its own frames."""
    p = item.profile
    position = item.position
    t = np.asarray(p.t, dtype=float)
    config = ScreenConfig(
        view,
        item.reach_m,
        view.force_scale(item.params.haptic.force_max_n),
        t if len(t) > 1 else None,
        position if len(t) > 1 else None,
        root,
    )
    writer = ScreenWriter(rr, rec, config, None if arm_path is None else arm_path[0])
    frames, last_event = screen_frames(item, on_warning)
    if arm_path is not None:
        joints = arm_path[1]
        frames = [
            dataclasses.replace(f, robot_q=joints.get(i)) if i in joints else f
            for i, f in enumerate(frames)
        ]
    step = 1000  # frames per batch, as the live view sends them (bounded memory in Rerun's calls)
    for k in range(0, len(frames), step):
        writer.draw(frames[k : k + step])
    if last_event and len(t):
        rec.set_time(scene.TIMELINE, duration=float(t[-1]))
        rec.log(scene.entity(root, scene.EVENTS), rr.TextLog(last_event))
    if every_s is not None and every_s > 0:
        picks = np.searchsorted(t, np.arange(t[0], t[-1] + 1e-9, every_s))
        picks = np.unique(np.clip(picks, 0, len(t) - 1))
        rec.log(
            scene.entity(root, "world/trail"),
            scene.ellipsoids(
                rr,
                p.axes[picks],
                p.rotation[picks],
                position[picks],
                line_m=view.cue_m("ellipsoid"),
                alpha=150,
            ),
            static=True,
        )


def screen_frames(
    item: _Loaded, on_warning: Callable[[str], None] | None = None
) -> tuple[list[ScreenFrame], str | None]:
    """The frames the live screen showed, one per sample, rebuilt from a file: the
    commanded ellipsoid of the profile (a session's computed with its own parameters, which
    gives the live K: one method), the marker and the force felt from a session, and each
    trial's reference, live accuracies (eqs. 11 and 14, as the live loop computes them) and
    press. Also the line to log at the end (a trial the recording ended in), or None."""
    from scipy.spatial.transform import Rotation

    p = item.profile
    t = np.asarray(p.t, dtype=float)
    n = len(t)
    axes = np.asarray(p.axes, dtype=float)
    frames = Rotation.from_quat(p.rotation).as_matrix()
    gains = np.linalg.eigvalsh(p.stiffness)  # ascending: the order of the axes (descending)
    diag = np.diagonal(p.stiffness, axis1=1, axis2=2)
    valid = np.asarray(p.valid, dtype=bool)
    s = item.session
    marker = force_base = None
    if s is not None:
        marker = np.asarray(s.samples.marker) + item.offset
        if s.samples.force is not None:
            force_base = np.asarray(s.samples.force) @ item.params.device.rotation.T
    orientation = None if p.orientation is None else np.asarray(p.orientation)
    # Per sample: the trial under way (the count of presses so far), the reference shown.
    shown: list[Any] = [None] * n
    trial_of = np.zeros(n, dtype=int)
    s_acc = np.full(n, np.nan)
    o_acc = np.full(n, np.nan)
    events: dict[int, list[str]] = {}
    presses: dict[int, Press] = {}
    trials, total, by_id = _trials(item, on_warning)
    last_event = None
    for number, t_start, t_end, ref_id in trials:
        ref = by_id.get(ref_id)
        if ref is None:
            continue
        finished = np.isfinite(t_end)
        i0 = int(np.searchsorted(t, t_start - 1e-9))
        i1 = int(np.searchsorted(t, t_end, side="right")) - 1 if finished else n - 1
        i1 = min(max(i1, i0), n - 1)
        if i0 >= n:
            continue
        events.setdefault(i0, []).append(f"trial {number + 1} start: {ref.id}")
        rows = np.arange(i0, i1 + 1)
        trial_of[i0:] = number
        for i in rows[:-1] if finished else rows:
            shown[i] = ref
        live = rows[valid[rows]]
        if len(live):
            ref_axes = np.broadcast_to(np.asarray(ref.axes), (len(live), 3))
            ref_frame = np.broadcast_to(ref.frame, (len(live), 3, 3))
            s_acc[live] = size_accuracy(ref_axes, axes[live])
            o_acc[live] = orientation_accuracy(
                orientation_error(ref_axes, ref_frame, axes[live], frames[live])
            )
        if not finished:
            last_event = f"trial {number + 1} unfinished (the recording ended)"
            continue
        scored = bool(valid[i1])
        alpha = (
            float(orientation_error(np.asarray(ref.axes), ref.frame, axes[i1], frames[i1]))
            if scored
            else None
        )
        press = Press(
            number,
            ref.id,
            axes[i1],
            frames[i1],
            np.asarray(ref.axes),
            ref.frame,
            float(s_acc[i1]) if scored else None,
            float(o_acc[i1]) if scored else None,
            None if alpha is None else math.degrees(alpha),
        )
        presses[i1] = press
        events.setdefault(i1, []).insert(0, press.text())
        trial_of[i1:] = number + 1
    out = []
    for i in range(n):
        ref = shown[i]
        press = presses.get(i)
        scored = ref is not None and press is None and bool(np.isfinite(s_acc[i]))
        out.append(
            ScreenFrame(
                t=float(t[i]),
                ee=item.position[i],
                marker=None if marker is None else marker[i],
                axes=axes[i],
                frame=frames[i],
                gains=gains[i],
                stiffness_diag=diag[i],
                force_base=None if force_base is None else force_base[i],
                valid=bool(valid[i]),
                trial=int(trial_of[i]),
                trials_total=total,
                reference_id=None if ref is None else ref.id,
                reference_axes=None if ref is None else np.asarray(ref.axes),
                reference_frame=None if ref is None else ref.frame,
                size_accuracy=float(s_acc[i]) if scored else None,
                orientation_accuracy=float(o_acc[i]) if scored else None,
                event="\n".join(events[i]) if i in events else None,
                press=press,
                ee_orientation=None if orientation is None else orientation[i],
            )
        )
    return out, last_event


def _trials(
    item: _Loaded, on_warning: Callable[[str], None] | None
) -> tuple[list[tuple[int, float, float, str]], int, dict[str, Any]]:
    """(trial, start s, end s or nan, reference id) in order of their start, how many trials
    the set has, and its references by id; nothing for a free demonstration."""
    p = dataclasses.replace(item.profile, position=item.position)
    refs = stored_references(p, item.path) if p.references else None
    if refs is None:
        return [], 0, {}
    by_id = refs.by_id()
    trials = [(tr.trial, tr.t_start, tr.t_end, tr.reference) for tr in p.trials]
    trials += _unfinished(item, {tr.trial for tr in p.trials})
    trials.sort(key=lambda tr: tr[1])
    for number, _, _, ref_id in trials:
        if ref_id not in by_id and on_warning is not None:
            on_warning(
                f"{item.path}: trial {number + 1}: reference {ref_id!r} is not in the stored "
                "reference set (not shown)"
            )
    total = max(len(refs.references), max((tr[0] for tr in trials), default=-1) + 1)
    return trials, total, by_id


def _unfinished(item: _Loaded, finished: set[int]) -> list[tuple[int, float, float, str]]:
    """A session's trials that started and never ended (the recording stopped in them)."""
    s = item.session
    if s is None or s.events is None:
        return []
    e = s.events
    return [
        (int(n), float(t0), float("nan"), ref)
        for t0, kind, n, ref in zip(e.t, e.kind, e.trial, e.reference, strict=True)
        if kind == "trial_start" and int(n) not in finished
    ]


__all__ = ["view_files"]
