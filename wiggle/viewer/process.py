"""The Rerun viewer processes wiggle starts: the native viewer and the web viewer's server.

Both are the ``rerun`` binary the ``rerun-sdk`` wheel ships (``rerun_cli/rerun``), started
directly in a session of its own, so that :meth:`RerunProcess.stop` ends it and every
process it started (``python -m rerun`` would leave the binary running behind its wrapper,
holding two loopback ports). Every wait has a timeout and sleeps in short steps, so Ctrl-C
and SIGTERM end it at once:

* start: the process must accept connections on its port within
  :data:`START_TIMEOUT_S`, or it is stopped and the error says why (it exited: with its
  first line of output);
* the native viewer needs a display: without ``DISPLAY`` or ``WAYLAND_DISPLAY`` (Linux) it
  is not started at all;
* flush: at most :data:`FLUSH_TIMEOUT_S` (the SDK's default is 1e38 s).

Everything binds to 127.0.0.1 only.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from wiggle.viewer import ViewerUnavailable

#: How long a viewer process may take to listen on its port, s.
START_TIMEOUT_S = 20.0
#: How long the recording stream may take to hand its data over, s.
FLUSH_TIMEOUT_S = 30.0
#: How long a stopped process may take to exit before it is killed, s.
STOP_TIMEOUT_S = 5.0
#: How long a native viewer must stay up after it listens to count as started, s.
WINDOW_GRACE_S = 1.0


def rerun_binary() -> str:
    """The ``rerun`` executable of the installed ``rerun-sdk`` (``RERUN_CLI_PATH`` overrides
    it, as ``python -m rerun`` does)."""
    if "RERUN_CLI_PATH" in os.environ:
        return os.environ["RERUN_CLI_PATH"]
    try:
        import rerun_cli
    except ImportError:
        raise ViewerUnavailable("rerun-sdk ships no rerun_cli: reinstall rerun-sdk") from None
    exe = Path(rerun_cli.__file__).parent / ("rerun.exe" if sys.platform == "win32" else "rerun")
    if not exe.is_file():
        raise ViewerUnavailable(f"the rerun executable is missing ({exe}): reinstall rerun-sdk")
    return str(exe)


def display_missing() -> str | None:
    """Why the native viewer cannot open a window here, or None when it can."""
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        return "no display to open the native viewer on (DISPLAY and WAYLAND_DISPLAY are unset)"
    return None


def free_port() -> int:
    """A free TCP port on 127.0.0.1."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class RerunProcess:
    """The ``rerun`` binary run with ``args``, listening on ``port`` once started.

    Raises
    ------
    ViewerUnavailable
        when it exits before it listens, or does not listen within :data:`START_TIMEOUT_S`.
    """

    def __init__(self, args: list[str], port: int, what: str) -> None:
        self.port = port
        self.what = what
        self._log = tempfile.TemporaryFile()
        self.proc = subprocess.Popen(
            [rerun_binary(), *args],
            stdin=subprocess.DEVNULL,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            start_new_session=True,  # its own process group: stop() ends all of it
        )
        try:
            self._wait_listening()
        except BaseException:
            self.stop()
            raise

    def _wait_listening(self) -> None:
        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline:
            with socket.socket() as s:
                s.settimeout(0.2)
                if s.connect_ex(("127.0.0.1", self.port)) == 0:
                    return
            if self.proc.poll() is not None:
                raise ViewerUnavailable(f"the {self.what} exited at start ({self.reason()})")
            time.sleep(0.1)
        raise ViewerUnavailable(f"the {self.what} did not start within {START_TIMEOUT_S:g} s")

    def _first_line(self) -> str:
        """The process's first line of output that says something (ANSI codes removed)."""
        import re

        self._log.seek(0)
        text = self._log.read(65536).decode("utf-8", "replace")
        for line in text.splitlines():
            clean = re.sub(r"\x1b\[[0-9;]*m", "", line).strip()
            if clean and ("ERROR" in clean or "rror" in clean):
                return clean[-200:]
        return ""

    def reason(self) -> str:
        """Its exit status and first error line, for a message."""
        line = self._first_line()
        return f"status {self.proc.returncode}" + (f": {line}" if line else "")

    @property
    def running(self) -> bool:
        return self.proc.poll() is None

    def stop(self) -> None:
        """End the process and its children: SIGTERM to its group, SIGKILL after
        :data:`STOP_TIMEOUT_S`."""
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(timeout=STOP_TIMEOUT_S)
        else:
            # The binary itself has gone: anything it left in its group goes too.
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self.proc.pid, signal.SIGKILL)
        self._log.close()


def grpc_url(port: int) -> str:
    """The recording stream's address of a viewer or server on ``port``."""
    return f"rerun+http://127.0.0.1:{port}/proxy"


def spawn_native(rec: Any, blueprint: Any) -> RerunProcess:
    """Start the native viewer and connect ``rec`` to it.

    Raises
    ------
    ViewerUnavailable
        without a display (the line says what to use instead), or when it cannot start.
    """
    missing = display_missing()
    if missing is not None:
        raise ViewerUnavailable(f"{missing}: use --viewer web, or save a recording (.rrd)")
    port = free_port()
    viewer = RerunProcess(
        ["--port", str(port), "--memory-limit", "75%", "--hide-welcome-screen"],
        port,
        "native Rerun viewer",
    )
    # A viewer that cannot open its window listens a moment before it exits: give it that
    # moment, so the error is this line and not a recording sent nowhere.
    deadline = time.monotonic() + WINDOW_GRACE_S
    while time.monotonic() < deadline:
        if not viewer.running:
            viewer.stop()
            raise ViewerUnavailable(
                f"the native Rerun viewer exited at start ({viewer.reason()}): use --viewer "
                "web, or save a recording (.rrd)"
            )
        time.sleep(0.05)
    rec.connect_grpc(grpc_url(port), default_blueprint=blueprint)
    return viewer


def serve_web(rec: Any, blueprint: Any) -> tuple[RerunProcess, str]:
    """Start a web viewer served on 127.0.0.1, connect ``rec`` to it; (process, the URL to
    open)."""
    grpc, web = free_port(), free_port()
    server = RerunProcess(
        [
            *("--serve-web", "--bind", "127.0.0.1"),
            *("--port", str(grpc), "--web-viewer-port", str(web)),
        ],
        grpc,
        "web viewer server",
    )
    rec.connect_grpc(grpc_url(grpc), default_blueprint=blueprint)
    return server, f"http://127.0.0.1:{web}/?url={grpc_url(grpc)}"


def flush(rec: Any, timeout_s: float = FLUSH_TIMEOUT_S) -> None:
    """Hand everything logged to the sink, within ``timeout_s``, in steps of at most 0.5 s
    (signals are handled between them).

    Raises
    ------
    ViewerUnavailable
        when the viewer is gone or does not take the data in time.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        step = max(0.01, min(0.5, deadline - time.monotonic()))
        try:
            rec.flush(timeout_sec=step)
            return
        except RuntimeError as exc:
            message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            timed_out = "timeout" in message.lower() or "timed out" in message.lower()
            if not timed_out or time.monotonic() >= deadline:
                raise ViewerUnavailable(
                    f"the viewer did not take the recording ({message})"
                ) from None
