"""The live viewer of ``wiggle record --viewer``: Rerun runs in a process of its own.

The loop hands each tick's :class:`~wiggle.recorder.LoopFrame` to :meth:`LiveViewer.offer`,
an append to a bounded deque (about a microsecond, nothing the loop can wait on). A small
sender thread wakes :data:`RATE_3D_HZ` times a second and passes what came, in one message,
through a pipe to the viewer process, which owns the Rerun recording: it sends the time
series of *every* tick in one batch per entity, and the 3D scene at most
:data:`RATE_3D_HZ` times per second of loop time.

Why a process: Rerun's Python side converts each logged archetype while holding the GIL,
and a thread holding the GIL keeps the loop waiting up to the interpreter's switch interval
(5 ms) — measured here, a viewer thread raised the 100 Hz loop's p99 period error to 4.4 ms.
In another process that work has its own interpreter. A slow or closed viewer costs the loop
nothing: the pipe fills, the sender waits, and the deque drops its oldest frames.

Sinks: ``"spawn"`` (the native viewer, which stays open after the recording), ``"web"`` (a
web viewer served on 127.0.0.1 only, ended with the recording; its URL is passed to
``on_url``), or a path ending in ``.rrd`` (a recording, written under a temporary name and
renamed on close). The processes are :mod:`wiggle.viewer.process`'s: no display, no start
within its timeout, or a viewer gone is one line, never a hang.
"""

from __future__ import annotations

import collections
import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from wiggle.errors import InputError
from wiggle.files.output import check_output, temporary_beside
from wiggle.viewer import ViewerUnavailable, require_rerun, scene
from wiggle.viewer.process import RerunProcess, flush, serve_web, spawn_native
from wiggle.viewer.rrd_file import RrdFile
from wiggle.viewer.screen import RATE_3D_HZ, ScreenConfig, ScreenWriter

#: Frames kept waiting for the sender at most (then the oldest are dropped).
MAX_PENDING = 20_000
#: The accuracy plot's note in a free demonstration.
NO_TRIALS_NOTE = (
    "A free demonstration: no reference set, so no accuracy (record with --references)."
)
#: How long the viewer process may take to start, s.
START_TIMEOUT_S = 60.0


@dataclass(frozen=True)
class ViewerConfig:
    """What the viewer process needs to open its sink and draw the static scene."""

    sink: str
    tmp: str | None
    trajectory_t: np.ndarray | None
    trajectory: np.ndarray | None
    max_distance_m: float
    view: scene.ViewGeometry
    force_scale_m_per_n: float
    robot: str | None = None
    trials: bool = False


class LiveViewer:
    """A Rerun viewer of the live loop, fed from the loop without blocking it.

    Parameters
    ----------
    sink : ``"spawn"``, ``"web"`` or a ``.rrd`` path.
    trajectory_t, trajectory : (M,) s and (M, 3) m, the path the end-effector follows
        (None: a fixed point).
    view : where the views look from and what they show (:class:`~wiggle.viewer.scene.ViewGeometry`).
    max_distance_m : the marker distance drawn fully red, m.
    force_scale_m_per_n : the force arrow's length per newton, m/N.
    force : overwrite an existing ``.rrd``.
    on_url : called with the web viewer's URL (``"web"`` only).
    robot : an MJCF file or a shipped robot (``panda``): the arm drawn with its tool on the
        end-effector (the trajectory's orientation, else flange down), posed in the viewer
        process, off the loop.
    trials : the recording presents references (the accuracy plot has something to show).

    Raises
    ------
    ViewerUnavailable
        without ``rerun-sdk``, or when the viewer cannot start.
    InputError, OutputExistsError
        for a ``.rrd`` sink that is not one, or exists (without ``force``).
    """

    def __init__(
        self,
        sink: str,
        trajectory_t: np.ndarray | None,
        trajectory: np.ndarray | None,
        view: scene.ViewGeometry,
        max_distance_m: float,
        force_scale_m_per_n: float = scene.FORCE_SCALE,
        force: bool = False,
        on_url: Callable[[str], None] | None = None,
        robot: str | None = None,
        trials: bool = False,
    ) -> None:
        require_rerun()  # fail here, in one line, not in the child
        if robot is not None:
            from wiggle.robot.model import load_arm

            robot = str(load_arm(robot).path)  # a bad model is one line here, not in the child
        self._final: Path | None = None
        self._tmp: Path | None = None
        if sink not in ("spawn", "web"):
            path = Path(sink)
            if path.suffix != ".rrd":
                raise InputError(path, "a viewer recording must end in .rrd (or use spawn, web)")
            check_output(path, force)
            self._final, self._tmp = path, temporary_beside(path)
        config = ViewerConfig(
            sink,
            None if self._tmp is None else str(self._tmp),
            trajectory_t,
            trajectory,
            max_distance_m,
            view,
            force_scale_m_per_n,
            robot,
            trials,
        )
        ctx = multiprocessing.get_context("spawn")  # no fork of a process with threads
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, args=(child, config), name="wiggle-viewer")
        self._proc.daemon = True
        self._proc.start()
        child.close()
        self._server_pid = 0  # the web server's process group, stopped with us whatever happens
        if not self._conn.poll(START_TIMEOUT_S):
            self._proc.kill()
            self._discard()
            raise ViewerUnavailable(f"the viewer did not start within {START_TIMEOUT_S:g} s")
        try:
            kind, message, self._server_pid = self._conn.recv()
        except EOFError:
            kind, message = (
                "error",
                f"the viewer process exited at start (status {self._proc.exitcode})",
            )
        if kind == "error":
            self._proc.join(timeout=10)
            self._discard()
            raise ViewerUnavailable(message)
        if message and on_url is not None:
            on_url(message)
        self.dropped = 0
        self._pending: collections.deque[Any] = collections.deque(maxlen=MAX_PENDING)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._send, name="wiggle-viewer-feed", daemon=True)
        self._thread.start()

    @classmethod
    def for_recording(
        cls,
        sink: str,
        trajectory_t: np.ndarray | None,
        trajectory: np.ndarray | None,
        ee_m: np.ndarray,
        params: Any,
        force: bool = False,
        on_url: Callable[[str], None] | None = None,
        robot: str | None = None,
        trials: bool = False,
    ) -> LiveViewer:
        """The viewer of a recording with ``params`` (:class:`wiggle.params.Params`): the
        views fitted to the trajectory (or the fixed end-effector ``ee_m``), the marker's
        reach around it and the arm where drawn; the marker red at that reach,
        ``sqrt(2) sigma_max`` (a sinusoid's amplitude for the largest standard deviation);
        the device's largest force :data:`scene.FORCE_SHARE` of the views' half extent
        long."""
        points = np.asarray(trajectory if trajectory is not None else [ee_m], dtype=float)
        extra = None
        if robot is not None:
            from wiggle.robot.model import load_arm
            from wiggle.robot.shapes import arm_shapes, shape_points

            arm = load_arm(robot)
            extra = shape_points(arm_shapes(arm, arm.ready))
        reach = float(np.sqrt(2.0) * params.method.sigma_max_m)
        view = scene.fit_geometry(points, params.device.rotation, reach, extra)
        return cls(
            sink,
            trajectory_t,
            trajectory,
            view,
            reach,
            view.force_scale(params.haptic.force_max_n),
            force=force,
            on_url=on_url,
            robot=robot,
            trials=trials,
        )

    def offer(self, frame: Any) -> None:
        """Queue one tick's frame (called from the loop; never blocks)."""
        if len(self._pending) == self._pending.maxlen:
            self.dropped += 1
        self._pending.append(frame)

    def _send(self) -> None:
        period = 1.0 / RATE_3D_HZ
        while True:
            stopping = self._stop.wait(period)
            batch = []
            while self._pending:
                batch.append(self._pending.popleft())
            if batch:
                try:
                    self._conn.send(batch)
                except (BrokenPipeError, EOFError, OSError):
                    return  # the viewer is gone: the recording goes on without it
            if stopping:
                return

    def close(self, keep_serving: Callable[[], None] | None = None) -> None:
        """Send what is left, let the viewer finish (rename the ``.rrd`` into place).

        Raises
        ------
        OSError
            when the ``.rrd`` could not be written (named by its final path; not kept).
        """
        self._stop.set()
        self._thread.join()
        if keep_serving is not None:
            keep_serving()
        reply: tuple[str, Any] = ("gone", None)
        try:
            self._conn.send(None)
            reply = self._conn.recv()  # "done": its sink is flushed and closed
        except (BrokenPipeError, EOFError, OSError):
            pass
        self._proc.join(timeout=60)
        if self._tmp is not None and self._final is not None and reply[0] == "done":
            os.replace(self._tmp, self._final)
            self._tmp = None
        self._discard()
        if self._final is not None and reply[0] == "failed":
            errno_, strerror = reply[1]
            raise OSError(errno_, strerror, str(self._final))
        if self._final is not None and reply[0] != "done":
            raise ViewerUnavailable(
                f"{self._final}: not written (the viewer process ended before it was complete)"
            )

    def abort(self) -> None:
        """Stop without keeping a half-written recording."""
        self._stop.set()
        self._thread.join(timeout=5)
        self._proc.kill()
        self._proc.join(timeout=10)
        if self._server_pid:
            # The killed process cannot stop the web server it started in a session of its
            # own: end that group here, so no server outlives the recording.
            for sig in (signal.SIGTERM, signal.SIGKILL):
                try:
                    os.killpg(self._server_pid, sig)
                except (ProcessLookupError, PermissionError):
                    break
                time.sleep(0.2)
        self._discard()

    def _discard(self) -> None:
        if self._tmp is not None:
            self._tmp.unlink(missing_ok=True)
            self._tmp = None


def _serve(conn: Any, config: ViewerConfig) -> None:
    """The viewer process: open the sink, then draw every batch until ``None`` comes.

    The web viewer's server ends with it; the native viewer's window stays open for the
    operator (a viewer of their own), unless it failed."""
    server = None
    try:
        writer = _SceneWriter(config)
        server = writer.server
        web_pid = server.proc.pid if server is not None and config.sink == "web" else 0
        conn.send(("ready", writer.url, web_pid))
    except ViewerUnavailable as exc:  # reported to the parent as one line
        conn.send(("error", str(exc), 0))
        return
    except Exception as exc:
        conn.send(("error", f"cannot start the Rerun viewer ({exc})", 0))
        return
    ok = False
    try:
        while True:
            try:
                batch = conn.recv()
            except EOFError:
                break  # the recorder is gone: stop serving
            if batch is None:
                break
            writer.draw(batch)
        if writer.file is not None:
            try:
                writer.file.close()
            except OSError as exc:  # a full disk, a file-size limit: told, then not kept
                conn.send(("failed", (exc.errno, exc.strerror or str(exc))))
                return
        else:
            flush(writer.rec)
        writer.rec.disconnect()
        ok = True
        conn.send(("done", None))
    except (BrokenPipeError, OSError, ViewerUnavailable):
        pass
    finally:
        if server is not None and (config.sink == "web" or not ok):
            server.stop()


class _SceneWriter:
    """The Rerun side, in the viewer process: the sink, the static scene and the drawer
    (:class:`~wiggle.viewer.screen.ScreenWriter`, the one a replay uses)."""

    def __init__(self, config: ViewerConfig) -> None:
        rr = require_rerun()
        self.rr = rr
        self.config = config
        self.server: RerunProcess | None = None
        self.file: RrdFile | None = None
        self.url = ""
        self.rec = rr.RecordingStream("wiggle", make_default=False)
        bp = scene.blueprint(rr, config.view, accuracy=config.trials)
        if config.sink == "spawn":
            self.server = spawn_native(self.rec, bp)
        elif config.sink == "web":
            self.server, self.url = serve_web(self.rec, bp)
        else:
            assert config.tmp is not None
            self.file = RrdFile(self.rec, config.tmp, bp)
        try:
            notes = {} if config.trials else {scene.ACCURACY_NOTE: NO_TRIALS_NOTE}
            key = scene.key_text(config.view, config.force_scale_m_per_n)
            scene.log_static(rr, self.rec, config.view, key, notes)
            arm = None
            if config.robot is not None:
                from wiggle.robot.model import load_arm

                arm = load_arm(config.robot)
            self.screen = ScreenWriter(
                rr,
                self.rec,
                ScreenConfig(
                    config.view,
                    config.max_distance_m,
                    config.force_scale_m_per_n,
                    config.trajectory_t,
                    config.trajectory,
                ),
                arm,
            )
        except BaseException:
            if self.server is not None:  # a viewer started for nothing: stopped
                self.server.stop()
            raise

    def draw(self, frames: list[Any]) -> None:
        self.screen.draw(frames)
