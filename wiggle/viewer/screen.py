"""The operator's screen, drawn from frames: one drawer for the live view and the replay.

A :class:`ScreenFrame` is one tick as the operator saw it; the live loop makes one per tick
(:class:`wiggle.recorder.Recorder`), a replay makes the same from a session's samples and
events (:mod:`wiggle.viewer.replay`). :class:`ScreenWriter` draws them, so a replay shows
what the live screen showed at that time, pane by pane: every tick's time series, the 3D
scene at most :data:`RATE_3D_HZ` times per second of loop time, the reference while its trial
runs, and the ellipsoid at each press over its reference for :data:`scene.PRESS_HOLD_S`.

Base frame (REP-103), SI units; quaternions (x, y, z, w); matrices row-major.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np

from wiggle.viewer import scene

#: 3D entities are drawn at most this often per second of loop time, Hz.
RATE_3D_HZ = 30.0
#: How much of the trajectory ahead is drawn, s.
AHEAD_S = 3.0


@dataclass(frozen=True)
class Press:
    """A trial's press ("done"), as it was shown.

    Attributes
    ----------
    trial : the trial that ended, 0-based.
    reference_id : its reference.
    axes : (3,) m, the commanded compliance semi-axes at the press, descending.
    frame : (3, 3) their principal frame (columns in the order of ``axes``).
    reference_axes : (3,) m; reference_frame : (3, 3).
    size_accuracy, orientation_accuracy : %, or None when the window was not full.
    orientation_error_deg : deg, or None.
    """

    trial: int
    reference_id: str
    axes: np.ndarray
    frame: np.ndarray
    reference_axes: np.ndarray
    reference_frame: np.ndarray
    size_accuracy: float | None
    orientation_accuracy: float | None
    orientation_error_deg: float | None

    def text(self) -> str:
        """One line, the numbers first (a narrow log keeps them)."""
        if self.size_accuracy is None or self.orientation_accuracy is None:
            return f"trial {self.trial + 1} done (window not full: not scored)"
        deg = (
            "" if self.orientation_error_deg is None else f" ({self.orientation_error_deg:.1f} deg)"
        )
        return (
            f"trial {self.trial + 1} done: size {self.size_accuracy:.1f} %, "
            f"orientation {self.orientation_accuracy:.1f} %{deg}"
        )


@dataclass(frozen=True)
class ScreenFrame:
    """One tick as the operator saw it. Base frame, SI units.

    Attributes
    ----------
    t : loop time, s.
    ee : (3,) end-effector, m; ee_orientation : (4,) x, y, z, w, or None (unknown).
    marker : (3,) the virtual marker, m, or None (a profile has none).
    axes : (3,) compliance semi-axes, m, descending; frame : (3, 3) principal frame.
    gains : (3,) principal stiffnesses, N/m, ascending (the order of ``axes``).
    stiffness_diag : (3,) diagonal of K, N/m.
    force_base : (3,) the force felt on the device, base frame, N, or None (unknown).
    valid : the window is full.
    trial, trials_total : the trial under way (0-based) and how many there are (0: free).
    reference_id, reference_axes, reference_frame : the presented reference, or None.
    size_accuracy, orientation_accuracy : live accuracies, %, or None.
    event : what happened on this tick, one line per event, else None.
    press : the trial that ended on this tick, or None.
    robot_q : (J,) rad, the arm's joints when known (else the viewer poses it by inverse
        kinematics of ``ee``).
    """

    t: float
    ee: np.ndarray
    marker: np.ndarray | None
    axes: np.ndarray
    frame: np.ndarray
    gains: np.ndarray
    stiffness_diag: np.ndarray
    force_base: np.ndarray | None
    valid: bool
    trial: int
    trials_total: int
    reference_id: str | None = None
    reference_axes: np.ndarray | None = None
    reference_frame: np.ndarray | None = None
    size_accuracy: float | None = None
    orientation_accuracy: float | None = None
    event: str | None = None
    press: Press | None = None
    ee_orientation: np.ndarray | None = None
    robot_q: np.ndarray | None = None


@dataclass(frozen=True)
class ScreenConfig:
    """What the drawer needs besides the frames.

    Attributes
    ----------
    geometry : the views (:class:`scene.ViewGeometry`).
    max_distance_m : the marker distance drawn fully red, m.
    force_scale_m_per_n : the force arrow's length per newton, m/N.
    trajectory_t, trajectory : (M,) s and (M, 3) m, the path ahead's source, or None.
    root : the file's name when several share a recording ("" otherwise).
    """

    geometry: scene.ViewGeometry
    max_distance_m: float
    force_scale_m_per_n: float
    trajectory_t: np.ndarray | None = None
    trajectory: np.ndarray | None = None
    root: str = ""


def status_text(f: ScreenFrame, last_press: Press | None) -> str:
    """The status panel's markdown: the trial and its reference, the live accuracies, and
    the last press while it is held."""
    if f.trials_total == 0:
        lines = ["**free demonstration**"]
    elif f.reference_id is None:
        lines = [f"**all {f.trials_total} trials done**"]
    else:
        lines = [f"**trial {f.trial + 1} of {f.trials_total}**: {f.reference_id}"]
    if f.size_accuracy is not None and f.orientation_accuracy is not None:
        lines.append(
            f"size accuracy {f.size_accuracy:.1f} %, orientation accuracy "
            f"{f.orientation_accuracy:.1f} %"
        )
    elif not f.valid:
        lines.append("warming up (window not full)")
    if last_press is not None:
        lines.append(f"**{last_press.text()}**")
    return "\n\n".join(lines)


class ScreenWriter:
    """Draws frames into a Rerun recording ``rec`` (rerun module ``rr``).

    ``arm``: a :class:`wiggle.robot.model.Arm` to draw (joints from the frames, or by
    inverse kinematics of the end-effector, warm-started from the last frame's), or None.
    """

    def __init__(self, rr: ModuleType, rec: Any, config: ScreenConfig, arm: Any = None) -> None:
        self.rr, self.rec, self.config, self.arm = rr, rec, config, arm
        self._next_3d_t = -np.inf
        self._reference_id: str | None = None
        self._press: Press | None = None
        self._press_until = -np.inf
        self._q = None if arm is None else arm.ready
        self._reached = False
        scene.log_series_styles(rr, rec, config.root)
        if config.trajectory is not None and len(config.trajectory) > 1:
            scene.log_trajectory(rr, rec, config.trajectory, config.geometry, config.root)

    def _at(self, path: str) -> str:
        return scene.entity(self.config.root, path)

    def draw(self, frames: list[ScreenFrame]) -> None:
        """Every frame's series in one batch per entity; events, references and presses at
        their tick; the 3D scene at most :data:`RATE_3D_HZ` per second of loop time."""
        if not frames:
            return
        rr, rec = self.rr, self.rec
        t = np.array([f.t for f in frames])
        gains = np.array([f.gains for f in frames])
        diag = np.array([f.stiffness_diag for f in frames])
        columns = {self._at(p): gains[:, k] for k, p in enumerate(scene.PRINCIPAL)}
        columns |= {self._at(p): diag[:, k] for k, p in enumerate(scene.DIAGONAL)}
        if frames[0].force_base is not None:
            forces = np.array([f.force_base for f in frames])
            columns[self._at(scene.FORCE_NORM)] = np.linalg.norm(forces, axis=1)
        scene.send_series(rr, rec, t, columns)
        scored = [f for f in frames if f.size_accuracy is not None]
        if scored:
            scene.send_series(
                rr,
                rec,
                np.array([f.t for f in scored]),
                {
                    self._at(scene.ACCURACY[0]): np.array([f.size_accuracy for f in scored]),
                    self._at(scene.ACCURACY[1]): np.array([f.orientation_accuracy for f in scored]),
                },
            )
        for f in frames:
            self._tick(f)

    def _tick(self, f: ScreenFrame) -> None:
        rr, rec = self.rr, self.rec
        if self._press is not None and f.t >= self._press_until:
            rec.set_time(scene.TIMELINE, duration=self._press_until)
            scene.clear(rr, rec, self._at(scene.PRESS))
            self._press = None
            self._next_3d_t = -np.inf  # the status loses the press now
        rec.set_time(scene.TIMELINE, duration=f.t)
        if f.event:
            for line in f.event.splitlines():
                rec.log(self._at(scene.EVENTS), rr.TextLog(line))
        if f.press is not None:
            self._show_press(f)
        if f.reference_id != self._reference_id:
            if f.reference_id is None:  # between trials: no stale reference on screen
                scene.clear(rr, rec, self._at(scene.REFERENCE))
            self._reference_id = f.reference_id
            self._next_3d_t = -np.inf  # the new reference now, not at the next 3D frame
        if f.t >= self._next_3d_t:
            self._next_3d_t = f.t + 1.0 / RATE_3D_HZ - 1e-9
            self._draw_3d(f)

    def _show_press(self, f: ScreenFrame) -> None:
        p = f.press
        assert p is not None
        g = self.config.geometry
        line = g.cue_m("ellipsoid")
        self.rec.log(
            self._at(scene.PRESS_COMMANDED),
            scene.ellipsoids(
                self.rr, [p.axes], [scene.frame_quaternion(p.frame)], [f.ee], "press", line
            ),
        )
        self.rec.log(
            self._at(scene.PRESS_REFERENCE),
            scene.ellipsoids(
                self.rr,
                [p.reference_axes],
                [scene.frame_quaternion(p.reference_frame)],
                [f.ee],
                "reference",
                line,
                alpha=110,  # dimmer than the next trial's reference, which may show beside it
            ),
        )
        self._press, self._press_until = p, f.t + scene.PRESS_HOLD_S
        self._next_3d_t = -np.inf

    def _draw_3d(self, f: ScreenFrame) -> None:
        rr, rec, c = self.rr, self.rec, self.config
        ahead = None
        if c.trajectory is not None and c.trajectory_t is not None and len(c.trajectory_t) > 1:
            # The path the end-effector will follow over the next AHEAD_S seconds.
            ts = np.linspace(f.t, min(f.t + AHEAD_S, c.trajectory_t[-1]), 16)
            ahead = np.column_stack(
                [np.interp(ts, c.trajectory_t, c.trajectory[:, k]) for k in range(3)]
            )
        scene.log_pose(
            rr,
            rec,
            c.geometry,
            f.ee,
            f.marker,
            f.axes,
            f.frame,
            c.max_distance_m,
            f.force_base,
            ahead,
            root=c.root,
            force_scale_m_per_n=c.force_scale_m_per_n,
        )
        if f.reference_axes is not None and f.reference_frame is not None:
            rec.log(
                self._at(scene.REFERENCE),
                scene.ellipsoids(
                    rr,
                    [f.reference_axes],
                    [scene.frame_quaternion(f.reference_frame)],
                    [f.ee],
                    "reference",
                    c.geometry.cue_m("ellipsoid"),
                ),
            )
        rec.log(
            scene.STATUS, rr.TextDocument(status_text(f, self._press), media_type="text/markdown")
        )
        if self.arm is not None:
            self._draw_arm(f)

    def _draw_arm(self, f: ScreenFrame) -> None:
        """The arm at the frame's joints, or with its tool on ``ee`` (the frame's
        orientation, else flange down), joints warm-started from the last frame's; a pose
        out of reach leaves the last drawn arm."""
        from wiggle.robot.shapes import arm_shapes

        q = f.robot_q
        if q is None:
            from wiggle.robot.ik import (
                FLANGE_DOWN_MATRIX,
                ORIENTATION_TOLERANCE_RAD,
                POSITION_TOLERANCE_M,
                solve_pose,
            )

            if f.ee_orientation is not None:
                from scipy.spatial.transform import Rotation

                rotation = Rotation.from_quat(f.ee_orientation).as_matrix()
            else:
                rotation = FLANGE_DOWN_MATRIX
            iterations = 30 if self._reached else 400
            q, err_p, err_r = solve_pose(self.arm, np.asarray(f.ee), rotation, self._q, iterations)
            if err_p > POSITION_TOLERANCE_M or err_r > ORIENTATION_TOLERANCE_RAD:
                return
            self._q, self._reached = q, True
        scene.log_arm(self.rr, self.rec, arm_shapes(self.arm, q), self.config.root)
