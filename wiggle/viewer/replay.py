"""``wiggle view``: sessions and profiles on the Rerun timeline, to scrub through.

The same entities as the live view (:mod:`wiggle.viewer.scene`), from the stored samples:
the commanded ellipsoid comes from the profile (a session is computed with its own stored
parameters, exactly as ``compute`` and ``score`` do), the marker, perturbation and force from
the session. 3D entities are logged at most :data:`RATE_3D_HZ` times per second of
recording time, the time series at every sample. For a study, each trial as the operator
saw it: its reference from the trial's start, the live accuracies while it runs (the same
eqs. 11 and 14 as the live view, on the profile's ellipsoids), and at the press the
demonstrated ellipsoid in white over the reference (``world/press/...``) with its scores
(``status``, and a line in ``events``), kept :data:`PRESS_HOLD_S` s or until the next trial
starts, then cleared: no reference outlives its trial. A trial the recording ended in is
shown to the end and logged as unfinished. ``every_s`` adds a trail of ellipsoids along the
trajectory (``world/trail``).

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
from wiggle.study.scoring import score_profile, stored_references
from wiggle.viewer import require_rerun, scene
from wiggle.viewer.sink import check_sink, recording

RATE_3D_HZ = 30.0
#: The most ellipsoids a trail (``every_s``) draws: more is no picture, only memory.
MAX_TRAIL = 10_000
#: How long a trial's press ellipsoid and scores stay on screen (at most until the next
#: trial starts), s.
PRESS_HOLD_S = 2.0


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
    geometry = _geometry(loaded)
    bp = scene.blueprint(rr, geometry)
    with recording(
        rec, sink, force, inputs=paths, blueprint=bp, on_url=on_url, keep_serving=keep_serving
    ):
        scene.log_static(rr, rec, None, geometry)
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


def _geometry(loaded: Sequence[_Loaded]) -> scene.ViewGeometry:
    """The views fitted to what the files hold: every end-effector and marker position, and
    the reach around them; from the first file's operator side."""
    points = []
    for item in loaded:
        points.append(item.position)
        if item.session is not None:
            points.append(np.asarray(item.session.samples.marker) + item.offset)
    reach = max(item.reach_m for item in loaded)
    all_points = np.vstack(points)
    g = scene.workspace_geometry(all_points, loaded[0].params.device.rotation, 0.0, 0.0)
    return dataclasses.replace(g, half_extent_m=max(g.half_extent_m, 1.1 * reach))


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
    from scipy.spatial.transform import Rotation

    p = item.profile
    off = item.offset
    position = np.asarray(p.position) + off
    t = np.asarray(p.t, dtype=float)
    frames = Rotation.from_quat(p.rotation).as_matrix()
    at = lambda path: scene.entity(root, path)  # noqa: E731
    if len(t) > 1:
        rec.log(
            at(scene.TRAJECTORY),
            rr.LineStrips3D([position], colors=[(150, 150, 150)], radii=0.002),
            static=True,
        )
    # Time series: every sample, one batch each.
    gains = np.linalg.eigvalsh(p.stiffness)  # ascending: the order of the axes (descending)
    diag = np.diagonal(p.stiffness, axis1=1, axis2=2)
    columns = {at(path): gains[:, k] for k, path in enumerate(scene.PRINCIPAL)}
    columns |= {at(path): diag[:, k] for k, path in enumerate(scene.DIAGONAL)}
    s = item.session
    force_base = None
    if s is not None and s.samples.force is not None:
        force_base = s.samples.force @ item.params.device.rotation.T
        columns[at(scene.FORCE_NORM)] = np.linalg.norm(force_base, axis=1)
    scene.send_series(rr, rec, t, columns)
    # 3D: at most RATE_3D_HZ per second of recording time.
    if arm_path is not None:
        from wiggle.robot.shapes import arm_shapes
    view_m = view.half_extent_m
    scale = scene.force_scale(item.params.haptic.force_max_n, view_m)
    for i in _frame_times(item):
        rec.set_time(scene.TIMELINE, duration=float(t[i]))
        marker = s.samples.marker[i] + off if s is not None else None
        force = force_base[i] if force_base is not None else None
        scene.log_pose(
            rr,
            rec,
            position[i],
            marker,
            p.axes[i],
            frames[i],
            item.reach_m,
            force,
            root=root,
            force_scale_m_per_n=scale,
            view_m=view_m,
        )
        if arm_path is not None:
            scene.log_arm(rr, rec, arm_shapes(arm_path[0], arm_path[1][int(i)]), root)
    if every_s is not None and every_s > 0:
        picks = np.searchsorted(t, np.arange(t[0], t[-1] + 1e-9, every_s))
        picks = np.unique(np.clip(picks, 0, len(t) - 1))
        rec.log(
            at("world/trail"),
            rr.Ellipsoids3D(
                half_sizes=p.axes[picks],
                quaternions=p.rotation[picks],
                centers=position[picks],
                colors=[scene.COMMANDED_RGBA],
                fill_mode="MajorWireframe",
            ),
            static=True,
        )
    _log_trials(rr, rec, item, root, on_warning, 0.004 * view.half_extent_m)


def _log_trials(rr, rec, item: _Loaded, root: str, on_warning, line_m: float) -> None:  # type: ignore[no-untyped-def]
    from scipy.spatial.transform import Rotation

    p = dataclasses.replace(item.profile, position=np.asarray(item.profile.position) + item.offset)
    refs = stored_references(p, item.path) if p.references else None
    if refs is None:
        return
    by_id = refs.by_id()
    at = lambda path: scene.entity(root, path)  # noqa: E731
    try:
        scores, warnings = score_profile(p, refs, item.path.stem, path=item.path)
    except InputError as exc:
        if on_warning is not None:
            on_warning(f"{item.path}: trials not scored ({exc.detail})")
        scores, warnings = [], []
    for w in warnings:
        if on_warning is not None:
            on_warning(w)
    score_of = {sc.trial: sc for sc in scores}
    t = np.asarray(p.t, dtype=float)
    trials = [(tr.trial, tr.t_start, tr.t_end, tr.reference) for tr in p.trials]
    trials += _unfinished(item, {tr.trial for tr in p.trials})
    trials.sort(key=lambda tr: tr[1])
    total = max(len(refs.references), max((tr[0] for tr in trials), default=-1) + 1)
    frames = Rotation.from_quat(p.rotation).as_matrix()
    for k, (number, t_start, t_end, ref_id) in enumerate(trials):
        ref = by_id.get(ref_id)
        if ref is None:
            continue
        finished = np.isfinite(t_end)
        stop = t_end if finished else float(t[-1])
        next_start = trials[k + 1][1] if k + 1 < len(trials) else np.inf
        rec.set_time(scene.TIMELINE, duration=float(t_start))
        i0 = int(np.clip(np.searchsorted(t, t_start), 0, len(t) - 1))
        label = f"trial {number + 1} of {total}"
        rec.log(at(scene.EVENTS), rr.TextLog(f"trial {number + 1} start: {ref.id}"))
        rec.log(
            scene.STATUS, rr.TextDocument(f"**{label}**\n\n{ref.id}", media_type="text/markdown")
        )
        scene.log_reference(
            rr, rec, p.position[i0], ref.axes, ref.frame, at(scene.REFERENCE), line_m
        )
        # The live accuracies, as the operator saw them during the trial.
        rows = np.flatnonzero((t >= t_start) & (t <= stop) & np.asarray(p.valid, dtype=bool))
        if len(rows):
            ref_axes = np.broadcast_to(np.asarray(ref.axes), (len(rows), 3))
            ref_frame = np.broadcast_to(ref.frame, (len(rows), 3, 3))
            size = size_accuracy(ref_axes, p.axes[rows])
            orient = orientation_accuracy(
                orientation_error(ref_axes, ref_frame, p.axes[rows], frames[rows])
            )
            scene.send_series(
                rr,
                rec,
                t[rows],
                {at(scene.ACCURACY[0]): size, at(scene.ACCURACY[1]): orient},
            )
        sc = score_of.get(number)
        rec.set_time(scene.TIMELINE, duration=float(stop))
        scene.clear(rr, rec, at(scene.REFERENCE))
        if not finished or sc is None:
            what = "unfinished (the recording ended)" if not finished else "not scored"
            rec.log(at(scene.EVENTS), rr.TextLog(f"trial {number + 1} {what}"))
            rec.log(
                scene.STATUS, rr.TextDocument(f"**{label}**\n\n{what}", media_type="text/markdown")
            )
            continue
        i = int(np.clip(np.searchsorted(t, sc.t_end_s, side="right") - 1, 0, len(t) - 1))
        numbers = (
            f"size {sc.size_accuracy_pct:.1f} %, orientation {sc.orientation_accuracy_pct:.1f} % "
            f"({sc.orientation_error_deg:.1f} deg)"
        )
        rec.log(at(scene.EVENTS), rr.TextLog(f"trial {number + 1} done: {numbers}"))
        rec.log(
            scene.STATUS,
            rr.TextDocument(f"**{label} done**\n\n{numbers}", media_type="text/markdown"),
        )
        rec.log(
            at(scene.PRESS_COMMANDED),
            scene.ellipsoids(
                rr,
                [p.axes[i]],
                [p.rotation[i]],
                [p.position[i]],
                rgba=scene.PRESS_RGBA,
                line_m=line_m,
            ),
        )
        scene.log_reference(
            rr, rec, p.position[i], ref.axes, ref.frame, at(scene.PRESS_REFERENCE), line_m
        )
        rec.set_time(scene.TIMELINE, duration=float(min(stop + PRESS_HOLD_S, next_start)))
        scene.clear(rr, rec, at("world/press"))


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
