"""The live loop of ``wiggle record`` (paper section II): device -> stiffness -> force -> session.

At the parameters' rate, each tick::

    d = source.read(t)                       device deviation, device frame, m
    x = trajectory(t); x_m = x + s R d       end-effector and marker, base frame (eq. 1)
    K = live stiffness of p = x - x_m        the same method as ``compute`` (eqs. 2-5)
    f = clamp(-R^T K_s R d)                  haptic feedback (eqs. 6-9), sent to the device
    rising edge of button 1                  ends the trial; the next reference is presented
    append the row                           flushed to disk at least once a second

The session is written crash-safe (:class:`~wiggle.files.session.SessionWriter`): after a
``kill -9`` it holds every sample but at most the last second's. A stop request
(Ctrl-C, SIGTERM), the end of the references, ``duration_s`` or a lost device end the
loop cleanly: zero force is sent, the session is closed and marked complete.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from wiggle.devices.base import DeviceLost, DeviceSource, OperatorView
from wiggle.files.csv_import import Trajectory
from wiggle.files.session import BUTTON_DONE, Samples, SessionInfo, SessionWriter
from wiggle.limits import MAX_TIME_S
from wiggle.method.haptics import haptic_stiffness, marker_from_device, restoring_force
from wiggle.method.kernel import LiveStiffness
from wiggle.method.stiffness import StiffnessSample, principal_from_stiffness
from wiggle.params import Params
from wiggle.refine import (
    BUTTON_OVERWRITE,
    OVERWRITE_END,
    OVERWRITE_START,
    LiveRefinement,
    Prior,
)
from wiggle.study.metrics import orientation_accuracy, orientation_error, size_accuracy
from wiggle.study.references import ReferenceSet
from wiggle.viewer.screen import Press, ScreenFrame

#: What the loop hands a viewer on every tick (:class:`wiggle.viewer.screen.ScreenFrame`).
LoopFrame = ScreenFrame


@dataclass(frozen=True)
class RecordOptions:
    """How to record.

    Attributes
    ----------
    duration_s : stop after this much loop time (s); None = until stopped or references end.
    realtime : pace the loop at the parameters' rate; False runs as fast as possible
        (clocked sources only).
    feedback : send the restoring force; False sends zero force.
    participant : stored in the session.
    seed : stored in the session (the simulated operator's and the shuffle's seed).
    flush_interval_s : at most this long between flushes to disk (<= 1 s).
    status_interval_s : loop time between status callbacks.
    """

    duration_s: float | None = None
    realtime: bool = True
    feedback: bool = True
    participant: str = ""
    seed: int = -1
    flush_interval_s: float = 0.5
    status_interval_s: float = 0.1

    def __post_init__(self) -> None:
        d = self.duration_s
        if d is not None and not (math.isfinite(d) and 0.0 < d <= MAX_TIME_S):
            # Before any work: an endless --fast run would fill the disk.
            raise ValueError(f"--duration: expected 0 < seconds <= {MAX_TIME_S:g}, got {d:g}")


@dataclass(frozen=True)
class LiveStatus:
    """What the live view shows, once per status interval.

    Attributes
    ----------
    t : loop time, s.
    samples : samples recorded so far.
    trial : current trial (0-based), -1 in a free demonstration.
    trials_total : number of references, 0 in a free demonstration.
    gains : (3,) principal stiffnesses, N/m, in the order of ``axes``.
    axes : (3,) commanded compliance semi-axes, m, descending.
    frame : (3, 3) commanded principal frame.
    reference_axes, reference_frame : the presented reference, or None.
    size_accuracy, orientation_accuracy : live accuracies in % (eqs. 11, 14), or None.
    marker_distance_m : |x_m - x|, m.
    marker_distance_max_m : the distance shown fully red (sqrt(2) sigma_max).
    force_n : (3,) force sent, N, device frame.
    valid : the window is full.
    loop_rate_hz : measured loop rate over the last interval.
    device_warnings : recoverable device errors so far (force paused and ramped back).
    jitter_ms : 99th percentile |period - nominal| over the last interval, ms (0 if not realtime).
    """

    t: float
    samples: int
    trial: int
    trials_total: int
    gains: np.ndarray
    axes: np.ndarray
    frame: np.ndarray
    reference_axes: np.ndarray | None
    reference_frame: np.ndarray | None
    size_accuracy: float | None
    orientation_accuracy: float | None
    marker_distance_m: float
    marker_distance_max_m: float
    force_n: np.ndarray
    valid: bool
    loop_rate_hz: float
    jitter_ms: float
    device_warnings: int = 0


@dataclass(frozen=True)
class RecordSummary:
    """The outcome of a recording."""

    path: Path
    samples: int
    duration_s: float
    trials_completed: int
    trials_total: int
    stop_reason: str
    period_errors_s: np.ndarray  # |measured loop period - nominal| per tick, s (realtime only)
    period_mean_ms: float
    overruns: int = 0  # ticks more than one period late (the schedule slipped)
    device_warnings: int = 0  # recoverable device errors (force paused, ramped back)
    source_counts: dict[str, int] = field(default_factory=dict)

    @property
    def period_p99_error_ms(self) -> float:
        """99th percentile of the loop period error, ms (0 when not paced in real time)."""
        e = self.period_errors_s
        return float(np.percentile(e, 99) * 1e3) if len(e) else 0.0

    @property
    def device_lost(self) -> bool:
        """Whether the recording ended because the device disappeared."""
        return self.stop_reason.startswith("device lost")


class _RowBuffer:
    """Preallocated rows between flushes.

    Rows ``[0, confirmed)`` are measurements; the rows after them repeat the device's last
    new sample (a live source holds it until it gives up) and become measurements only
    when a new sample follows. So a lost device leaves no repeated rows in the session.
    """

    def __init__(self, rows: int, orientation: bool = False) -> None:
        self._fields = ("t", "device", "marker", "ee", "buttons", "stiffness", "force")
        self.ee_orientation = np.empty((rows, 4)) if orientation else None
        if orientation:
            self._fields += ("ee_orientation",)
        self.t = np.empty(rows)
        self.device = np.empty((rows, 3))
        self.marker = np.empty((rows, 3))
        self.ee = np.empty((rows, 3))
        self.buttons = np.empty(rows, dtype=np.uint32)
        self.stiffness = np.empty((rows, 3, 3))
        self.force = np.empty((rows, 3))
        self.n = 0
        self.confirmed = 0

    @property
    def full(self) -> bool:
        return self.n == len(self.t)

    @property
    def held(self) -> int:
        """Rows that repeat the last new sample, not yet confirmed."""
        return self.n - self.confirmed

    def make_room(self) -> None:
        """Double the capacity: a full buffer of held rows cannot be flushed yet."""
        for name in self._fields:
            old = getattr(self, name)
            new = np.empty((2 * len(old), *old.shape[1:]), dtype=old.dtype)
            new[: self.n] = old[: self.n]
            setattr(self, name, new)

    def take_confirmed(self) -> Samples:
        """The confirmed rows (copies); the held ones move to the front."""
        k, n = self.confirmed, self.n
        taken = Samples(**{name: getattr(self, name)[:k].copy() for name in self._fields})
        for name in self._fields:
            a = getattr(self, name)
            a[: n - k] = a[k:n]
        self.n, self.confirmed = n - k, 0
        return taken


class Recorder:
    """Run the live loop and write the session.

    Parameters
    ----------
    source : the device.
    params : resolved parameters (rate, method, haptics, device frame and scale).
    output : the session file (the caller has checked it may be written).
    references : the study's references in presentation order, or None (free demonstration).
    trajectory : the end-effector's trajectory, or None for a fixed point at ``ee_m``; with a
        ``prior``, None takes the prior's own, and a given one must lie on it
        (:meth:`wiggle.refine.Prior.retake_trajectory`).
    options : see :class:`RecordOptions`.
    ee_m : (3,) fixed end-effector position, m, base frame.
    prior : a profile to refine (:mod:`wiggle.refine`): felt and shown along the way,
        overwritten while button 2 is held; None: every tick shows the new demonstration.
    """

    def __init__(
        self,
        source: DeviceSource,
        params: Params,
        output: str | Path,
        references: ReferenceSet | None = None,
        trajectory: Trajectory | None = None,
        options: RecordOptions | None = None,
        ee_m: np.ndarray | None = None,
        prior: Prior | None = None,
    ) -> None:
        self.source = source
        self.prior = prior
        self.params = params
        self.output = Path(output)
        self.references = references
        # A retake follows its prior's path: taken from the prior, or a given one checked.
        self.trajectory = trajectory if prior is None else prior.retake_trajectory(trajectory)
        if prior is not None:
            prior.check_bounds(params)
        self.options = options or RecordOptions()
        self.ee_m = np.zeros(3) if ee_m is None else np.asarray(ee_m, dtype=float)
        self._stop = threading.Event()
        self._stop_reason = ""
        if not self.options.realtime and not source.clocked:
            raise ValueError(f"{source.name} is a live device: it cannot run faster than real time")

    def _ee_at(self, t: float) -> np.ndarray:
        """The end-effector at loop time t: the trajectory, else a replayed file's own
        end-effector path, else the fixed point."""
        if self.trajectory is not None:
            return self.trajectory.at(np.array([t]))[0]
        ee_at = getattr(self.source, "ee_at", None)
        return ee_at(t) if ee_at is not None else self.ee_m

    def request_stop(self, reason: str = "stopped") -> None:
        """Ask the loop to end after the current tick (thread- and signal-safe)."""
        if not self._stop.is_set():
            self._stop_reason = reason
            self._stop.set()

    def run(
        self,
        on_status: Callable[[LiveStatus], None] | None = None,
        on_frame: Callable[[LoopFrame], None] | None = None,
    ) -> RecordSummary:
        """Record until the references end, ``duration_s`` passes, a stop request, or the device is lost.

        ``on_status`` is called every status interval (the terminal view); ``on_frame`` on
        every tick (a viewer; it must return at once: hand the frame to another thread).

        Raises
        ------
        DeviceLost
            if the device cannot be started or sends nothing at first (no session file is
            made then); a device lost mid-run ends the loop and is reported in
            ``stop_reason`` with the session kept.
        """
        p = self.params
        opts = self.options
        rate = p.method.rate_hz
        dt = 1.0 / rate
        window = p.method.window_samples()
        live = LiveStiffness(window, p.method)
        rotation = p.device.rotation
        refs = self.references.references if self.references is not None else ()
        info = SessionInfo(
            source=self.source.name,
            rate_hz=rate,
            participant=opts.participant,
            seed=opts.seed,
            device_info={},
            prior="" if self.prior is None else str(self.prior.path.resolve()),
            prior_given="" if self.prior is None else str(self.prior.path),
            prior_sha256="" if self.prior is None else self.prior.sha256,
        )
        has_orientation = self.trajectory is not None and self.trajectory.orientation is not None
        self.source.start()
        try:
            if not self.source.clocked:
                # A live device may take a while to send its first sample (a bridge started
                # after the recorder): wait for it before the clock starts, and before the
                # session file is created, so a device that never answers costs no file.
                self.source.read(0.0)
            info = SessionInfo(**{**info.__dict__, "device_info": self.source.device_info()})
            writer = SessionWriter(
                self.output,
                info,
                p,
                self.references.to_dict() if refs else None,
                orientation=has_orientation,
            )
        except BaseException:
            self.source.stop()
            raise
        buf = _RowBuffer(max(1, int(rate * min(opts.flush_interval_s, 1.0))), has_orientation)
        zero = np.zeros(3)
        trial = 0 if refs else -1
        trials_completed = 0
        prev_pressed = True  # a button held when recording starts is no press
        if refs:
            writer.add_event(0.0, "trial_start", 0, refs[0].id)
        status_every = max(1, round(opts.status_interval_s * rate))
        periods: list[float] = []  # measured loop periods, s
        last_flush = time.perf_counter()
        k = 0
        t = 0.0
        reason = ""
        t_last = 0.0
        t_fresh, last_seq = 0.0, None  # loop time of the newest new device sample
        t_start = time.perf_counter()
        overruns = 0
        force = zero
        take_warnings = getattr(self.source, "take_warnings", None)
        n_warnings = 0
        refining = None if self.prior is None else LiveRefinement(self.prior, window / rate)
        force_gain = getattr(self.source, "force_gain", None)
        overwriting = False

        def warning_event(w: Any, at: float) -> None:
            writer.add_event(at, "device_warning", trial, f"{w.name} (0x{w.code:04X}) x{w.count}")

        try:
            t_start = time.perf_counter()
            t_prev_tick = t_start
            while not self._stop.is_set():
                t = k * dt
                if opts.duration_s is not None and t > opts.duration_s + 1e-9:
                    reason = f"duration {opts.duration_s:g} s reached"
                    break
                if (
                    self.source.clocked
                    and getattr(self.source, "finished", None)
                    and self.source.finished(t)
                ):
                    reason = "end of the replayed file"
                    break
                if opts.realtime:
                    late = time.perf_counter() - (t_start + t)
                    if late > dt:
                        # Overrun (a stall of the machine or the device): slip the schedule
                        # instead of bursting ticks back to back to catch up.
                        t_start += late
                        overruns += 1
                    _sleep_until(t_start + t)
                now = time.perf_counter()
                if k:
                    periods.append(now - t_prev_tick)
                t_prev_tick = now
                try:
                    sample = self.source.read(t)
                except DeviceLost as exc:
                    # A live source repeats its last sample until it gives up: those rows
                    # are no measurements, and the session ends at the last new sample.
                    dropped, buf.n = buf.held, buf.confirmed
                    reason = (
                        f"device lost: {exc} (last new sample at t = {t_fresh:.3f} s; "
                        f"the {dropped} rows after it repeated it and are not stored)"
                    )
                    break
                if take_warnings is not None:
                    # Recoverable device errors: the device paused its force and ramps it
                    # back; the recording goes on and each spell becomes an event.
                    for w in take_warnings():
                        n_warnings += 1
                        # When the device reported it, on the loop's clock (both monotonic).
                        warning_event(w, max(0.0, t - (time.monotonic() - w.t_host)))
                fresh = sample.seq != last_seq
                if fresh:
                    last_seq, t_fresh = sample.seq, t
                d = np.asarray(sample.position, dtype=np.float64)
                ee = self._ee_at(t)
                marker = marker_from_device(ee, d, p.device)
                live_k = live.push(ee - marker)
                if refining is not None:
                    # With a prior the operator feels and sees it, and the new demonstration
                    # only while button 2 is held (blended over a window each way).
                    pressed2 = bool(sample.buttons & BUTTON_OVERWRITE)
                    if pressed2 != overwriting:
                        writer.add_event(t, OVERWRITE_START if pressed2 else OVERWRITE_END, trial)
                        overwriting = pressed2
                    shown, w = refining.step(t, pressed2, live_k.stiffness)
                    gains, frame, axes = principal_from_stiffness(shown, p.method)
                    live_k = StiffnessSample(
                        shown, axes, frame, gains, bool(live_k.valid) if w > 0 else True
                    )
                stiff = live_k.stiffness
                if opts.feedback:
                    force = restoring_force(
                        haptic_stiffness(stiff, p.method, p.haptic),
                        d,
                        rotation,
                        p.haptic.force_limit_n,
                    )
                else:
                    force = zero
                try:
                    self.source.send_force(force)
                except DeviceLost as exc:
                    reason = f"device lost: {exc}"
                    break
                # What the device applies: the command times its ramp gain (the session's
                # force is the force felt, not the one asked for).
                applied = force if force_gain is None else force * force_gain()

                if buf.full:
                    buf.make_room()
                i = buf.n
                buf.t[i] = t
                buf.device[i] = d
                buf.marker[i] = marker
                buf.ee[i] = ee
                if buf.ee_orientation is not None:
                    buf.ee_orientation[i] = self.trajectory.orientation_at(np.array([t]))[0]
                buf.buttons[i] = sample.buttons
                buf.stiffness[i] = stiff
                buf.force[i] = applied
                buf.n += 1
                if fresh:
                    buf.confirmed = buf.n

                ref = refs[trial] if refs and trial < len(refs) else None
                s_acc = o_acc = o_err = None
                if ref is not None and live_k.valid:
                    ref_axes = np.asarray(ref.axes)
                    s_acc = float(size_accuracy(ref_axes, live_k.axes))
                    o_err = float(orientation_error(ref_axes, ref.frame, live_k.axes, live_k.frame))
                    o_acc = float(orientation_accuracy(o_err))
                self.source.observe(
                    OperatorView(
                        t=t,
                        reference_axes=None if ref is None else np.asarray(ref.axes),
                        reference_frame=None if ref is None else ref.frame,
                        commanded_axes=live_k.axes,
                        commanded_frame=live_k.frame,
                        size_accuracy=s_acc,
                        orientation_accuracy=o_acc,
                        valid=bool(live_k.valid),
                        trial=trial,
                    )
                )
                pressed = bool(sample.buttons & BUTTON_DONE)
                event = None
                press = None
                if k == 0 and refs:
                    event = f"trial 1 start: {refs[0].id}"
                if pressed and not prev_pressed and refs and ref is not None:
                    writer.add_event(t, "trial_end", trial, ref.id)
                    press = Press(
                        trial,
                        ref.id,
                        live_k.axes,
                        live_k.frame,
                        np.asarray(ref.axes),
                        ref.frame,
                        s_acc,
                        o_acc,
                        None if o_err is None else math.degrees(o_err),
                    )
                    event = press.text()
                    trials_completed += 1
                    trial += 1
                    if trial < len(refs):
                        writer.add_event(t, "trial_start", trial, refs[trial].id)
                        event += f"\ntrial {trial + 1} start: {refs[trial].id}"
                prev_pressed = pressed
                if on_frame is not None:
                    # After a press the screen shows the next trial (its reference, no
                    # accuracy yet) beside the press.
                    shown = refs[trial] if refs and trial < len(refs) else None
                    on_frame(
                        ScreenFrame(
                            t=t,
                            ee=ee,
                            marker=marker,
                            axes=live_k.axes,
                            frame=live_k.frame,
                            gains=live_k.gains,
                            stiffness_diag=np.diagonal(stiff).copy(),
                            force_base=rotation @ applied,
                            valid=bool(live_k.valid),
                            trial=trial,
                            trials_total=len(refs),
                            reference_id=None if shown is None else shown.id,
                            reference_axes=None if shown is None else np.asarray(shown.axes),
                            reference_frame=None if shown is None else shown.frame,
                            size_accuracy=s_acc if press is None else None,
                            orientation_accuracy=o_acc if press is None else None,
                            event=event,
                            press=press,
                            ee_orientation=None
                            if buf.ee_orientation is None
                            else buf.ee_orientation[i].copy(),
                        )
                    )

                now = time.perf_counter()
                if buf.confirmed and (buf.full or now - last_flush >= opts.flush_interval_s):
                    rows = buf.take_confirmed()
                    writer.append(rows)
                    t_last = float(rows.t[-1])
                    writer.flush()
                    last_flush = now
                k += 1
                if on_status is not None and k % status_every == 0:
                    recent = np.asarray(periods[-status_every:])
                    on_status(
                        LiveStatus(
                            t=t,
                            samples=writer.n + buf.n,
                            trial=trial,
                            trials_total=len(refs),
                            gains=live_k.gains,
                            axes=live_k.axes,
                            frame=live_k.frame,
                            reference_axes=None if ref is None else np.asarray(ref.axes),
                            reference_frame=None if ref is None else ref.frame,
                            size_accuracy=s_acc,
                            orientation_accuracy=o_acc,
                            marker_distance_m=float(np.linalg.norm(marker - ee)),
                            marker_distance_max_m=math.sqrt(2.0) * p.method.sigma_max_m,
                            force_n=force,
                            valid=bool(live_k.valid),
                            loop_rate_hz=len(recent) / recent.sum() if len(recent) else rate,
                            jitter_ms=float(np.percentile(np.abs(recent - dt), 99) * 1e3)
                            if opts.realtime and len(recent)
                            else 0.0,
                            device_warnings=n_warnings,
                        )
                    )
                if refs and trial >= len(refs):
                    reason = f"all {len(refs)} references done"
                    break
            else:
                reason = reason or self._stop_reason or "stopped"
        finally:
            self.source.stop()  # zero force first, whatever happened
            if take_warnings is not None:
                for w in take_warnings():  # the spells still open when the loop ended
                    n_warnings += 1
                    warning_event(w, t)
            try:
                # Held rows are what the operator felt until a stop that was no loss.
                buf.confirmed = buf.n
                if buf.n:
                    rows = buf.take_confirmed()
                    writer.append(rows)
                    t_last = float(rows.t[-1])
            finally:
                writer.close(complete=True, stop_reason=reason or "error")
        period_errors = np.abs(np.asarray(periods) - dt) if opts.realtime else np.zeros(0)
        counts = dict(getattr(getattr(self.source, "stats", None), "counts", {}) or {})
        return RecordSummary(
            path=self.output,
            samples=writer.n,
            duration_s=t_last,  # first sample at t = 0
            trials_completed=trials_completed,
            trials_total=len(refs),
            stop_reason=reason,
            period_errors_s=period_errors,
            period_mean_ms=float(np.mean(periods) * 1e3) if periods else 0.0,
            overruns=overruns,
            source_counts=counts,
            device_warnings=n_warnings,
        )


def _sleep_until(target: float) -> None:
    """Sleep until ``time.perf_counter() >= target``: coarse sleep, then a short spin for precision."""
    while True:
        remaining = target - time.perf_counter()
        if remaining <= 0:
            return
        if remaining > 0.002:
            time.sleep(remaining - 0.0015)
        elif remaining > 0.0002:
            time.sleep(0)
