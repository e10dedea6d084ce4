"""The OpenHaptics servo callback: the state it shares with the recorder, and its two
implementations.

``hd_servo.c`` (built at install time into ``wiggle/devices/_hd_servo*.so``; loaded with
ctypes) runs every servo tick on the HD scheduler's thread without the Python interpreter.
Where no compiler was there at install, :func:`python_callback` runs the same rules in
Python (it needs the GIL every tick, so the recorder's Python work can delay it). Both work
on one :class:`ServoState`, so the recorder's side (:class:`ServoExchange`) is the same.

The rules (hd_servo.c's header says them in full): a *force error* (OpenHaptics'
``hduIsForceError``: HD_WARM_MOTORS, HD_EXCEEDED_MAX_FORCE, HD_EXCEEDED_MAX_FORCE_IMPULSE,
HD_EXCEEDED_MAX_VELOCITY, HD_FORCE_ERROR) zeroes the force and keeps it off until no force
error came for ``clear_ticks`` (warm motors: ``warm_clear_ticks``), then the force ramps back
in; any other error zeroes the force and ends the callback. The force ramps in at start and
out on stop at ``ramp_step`` per tick, and ``|f|`` is clamped to ``force_limit``.

Units: mm at the OpenHaptics boundary (positions), N, s.
"""

from __future__ import annotations

import ctypes
import importlib.machinery
import math
import time
from pathlib import Path
from typing import Any, NamedTuple

HD_SUCCESS = 0x0000
HD_WARM_MOTORS = 0x0200
HD_FORCE_ERROR = 0x0204
HD_CURRENT_BUTTONS = 0x2000
HD_CURRENT_POSITION = 0x2050
HD_CURRENT_FORCE = 0x2700
HD_CALLBACK_DONE = 0
HD_CALLBACK_CONTINUE = 1

WARNINGS = 256
TIMING = 65536

_d3 = ctypes.c_double * 3


class ServoState(ctypes.Structure):
    """``wg_servo`` of hd_servo.c, field by field (checked against ``wg_servo_size``)."""

    _fields_ = (
        ("begin_frame", ctypes.c_void_p),
        ("end_frame", ctypes.c_void_p),
        ("get_doublev", ctypes.c_void_p),
        ("get_integerv", ctypes.c_void_p),
        ("set_doublev", ctypes.c_void_p),
        ("get_error", ctypes.c_void_p),
        ("handle", ctypes.c_uint32),
        ("clear_ticks", ctypes.c_uint32),
        ("warm_clear_ticks", ctypes.c_uint32),
        ("pad0", ctypes.c_uint32),
        ("force_limit", ctypes.c_double),
        ("ramp_step", ctypes.c_double),
        ("cmd_seq", ctypes.c_uint32),
        ("pad1", ctypes.c_uint32),
        ("cmd_force", _d3),
        ("stop", ctypes.c_int32),
        ("smp_seq", ctypes.c_uint32),
        ("tick", ctypes.c_uint64),
        ("pos_mm", _d3),
        ("buttons", ctypes.c_int32),
        ("pad2", ctypes.c_uint32),
        ("t_host", ctypes.c_double),
        ("gain", ctypes.c_double),
        ("last_cmd", _d3),
        ("quiet", ctypes.c_uint32),
        ("warm", ctypes.c_int32),
        ("final_zero_frame", ctypes.c_int32),
        ("done", ctypes.c_int32),
        ("fatal_code", ctypes.c_uint32),
        ("fatal_internal", ctypes.c_int32),
        ("ramped_out", ctypes.c_int32),
        ("pad3", ctypes.c_uint32),
        ("clamped", ctypes.c_uint64),
        ("n_warnings", ctypes.c_uint64),
        ("warn_code", ctypes.c_uint32 * WARNINGS),
        ("warn_time", ctypes.c_double * WARNINGS),
        ("n_timing", ctypes.c_uint64),
        ("tick_start", ctypes.c_double * TIMING),
        ("tick_duration", ctypes.c_float * TIMING),
    )


class Sample(NamedTuple):
    """The newest servo reading: tick count, position (mm, device frame), buttons, and the
    host time of the tick (CLOCK_MONOTONIC, s; ``time.monotonic()`` on Linux)."""

    tick: int
    x_mm: float
    y_mm: float
    z_mm: float
    buttons: int
    t_host: float


def bind_library(state: ServoState, lib: ctypes.CDLL, handle: int) -> None:
    """Give the C callback libHD's functions (by address) and the device handle."""
    for field, fn in (
        ("begin_frame", lib.hdBeginFrame),
        ("end_frame", lib.hdEndFrame),
        ("get_doublev", lib.hdGetDoublev),
        ("get_integerv", lib.hdGetIntegerv),
        ("set_doublev", lib.hdSetDoublev),
        ("get_error", lib.hdGetError),
    ):
        setattr(state, field, ctypes.cast(fn, ctypes.c_void_p).value)
    state.handle = handle


def is_force_error(code: int) -> bool:
    """Whether an HD error is a force error (hduError.cpp, ``hduIsForceError``)."""
    return HD_WARM_MOTORS <= code <= HD_FORCE_ERROR


def load_compiled() -> ctypes.CDLL | None:
    """The compiled callback library, or None where it was not built (no compiler)."""
    here = Path(__file__).parent
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        path = here / f"_hd_servo{suffix}"
        if path.is_file():
            try:
                lib = ctypes.CDLL(str(path))
            except OSError:
                return None
            lib.wg_servo_size.restype = ctypes.c_ulong
            if lib.wg_servo_size() != ctypes.sizeof(ServoState):
                return None  # a stale build with another layout: do not trust it
            return lib
    return None


class ServoExchange:
    """The recorder's side of the state: command the force, read the newest sample, take
    the force warnings. Lock-free seqlocks (hd_servo.c); safe from any Python thread."""

    def __init__(self, state: ServoState) -> None:
        self.state = state
        self._warnings_seen = 0

    def command(self, fx: float, fy: float, fz: float) -> None:
        s = self.state
        s.cmd_seq += 1  # odd: writing
        s.cmd_force[0], s.cmd_force[1], s.cmd_force[2] = fx, fy, fz
        s.cmd_seq += 1

    def sample(self) -> Sample | None:
        s = self.state
        for _ in range(100):
            a = s.smp_seq
            if a & 1:
                continue
            snap = Sample(
                int(s.tick), s.pos_mm[0], s.pos_mm[1], s.pos_mm[2], int(s.buttons), s.t_host
            )
            if s.smp_seq == a:
                return snap if snap.tick > 0 else None
        return None

    def warnings(self) -> tuple[list[tuple[float, int]], int]:
        """Force warnings since the last call: (host time s, HD error code), oldest first,
        and how many more the ring lost (more than its size between two calls)."""
        s = self.state
        n = int(s.n_warnings)
        first = max(self._warnings_seen, n - WARNINGS)
        lost = first - self._warnings_seen
        out = [(s.warn_time[k % WARNINGS], int(s.warn_code[k % WARNINGS])) for k in range(first, n)]
        self._warnings_seen = n
        return out, lost

    def timings(self) -> tuple[list[float], list[float]]:
        """Recent ticks' start times and callback durations, s (up to the ring's size)."""
        s = self.state
        n = int(s.n_timing)
        first = max(0, n - TIMING)
        idx = [k % TIMING for k in range(first, n)]
        return [s.tick_start[i] for i in idx], [float(s.tick_duration[i]) for i in idx]


def python_callback(lib: ctypes.CDLL, state: ServoState) -> Any:
    """The fallback callback: hd_servo.c's ``wg_servo_callback`` in Python, same state."""
    pos = (ctypes.c_double * 3)()
    btn = (ctypes.c_int * 1)()
    force = (ctypes.c_double * 3)()
    s = state

    def drain(t: float) -> tuple[int, int, int, bool]:
        worst, fatal, internal, warm = 0, 0, 0, False
        for _ in range(32):
            e = lib.hdGetError()
            code = int(e.errorCode)
            if code == HD_SUCCESS:
                break
            if is_force_error(code):
                n = s.n_warnings
                s.warn_code[n % WARNINGS] = code
                s.warn_time[n % WARNINGS] = t
                s.n_warnings = n + 1
                warm = warm or code == HD_WARM_MOTORS
                worst = max(worst, 1)
            elif worst < 2:
                worst, fatal, internal = 2, code, int(e.internalErrorCode)
        return worst, fatal, internal, warm

    def frame() -> int:
        t0 = time.monotonic()
        h = s.handle
        force[0] = force[1] = force[2] = 0.0
        if s.final_zero_frame:
            lib.hdBeginFrame(h)
            lib.hdSetDoublev(HD_CURRENT_FORCE, force)
            lib.hdEndFrame(h)
            drain(t0)
            s.done = 1
            _time(s, t0)
            return HD_CALLBACK_DONE
        lib.hdBeginFrame(h)
        lib.hdGetDoublev(HD_CURRENT_POSITION, pos)
        lib.hdGetIntegerv(HD_CURRENT_BUTTONS, btn)
        found, fatal, internal, warm = drain(t0)
        if found == 2:
            lib.hdSetDoublev(HD_CURRENT_FORCE, force)
            lib.hdEndFrame(h)
            s.fatal_internal, s.fatal_code, s.done = internal, fatal, 1
            _time(s, t0)
            return HD_CALLBACK_DONE
        seq = s.cmd_seq
        if not seq & 1:
            cmd = (s.cmd_force[0], s.cmd_force[1], s.cmd_force[2])
            if s.cmd_seq == seq:
                s.last_cmd[0], s.last_cmd[1], s.last_cmd[2] = cmd
        if found == 1:
            s.gain, s.quiet = 0.0, 0
            if warm:
                s.warm = 1
        elif s.stop:
            s.gain = max(0.0, s.gain - s.ramp_step)
        else:
            need = s.warm_clear_ticks if s.warm else s.clear_ticks
            if s.quiet < need:
                s.quiet += 1
            else:
                s.warm = 0
                s.gain = min(1.0, s.gain + s.ramp_step)
        if found == 0:
            g = s.gain
            fx, fy, fz = g * s.last_cmd[0], g * s.last_cmd[1], g * s.last_cmd[2]
            n2 = fx * fx + fy * fy + fz * fz
            lim = s.force_limit
            if not n2 <= lim * lim:
                k = lim / math.sqrt(n2) if n2 > 0 and math.isfinite(n2) else 0.0
                fx, fy, fz = fx * k, fy * k, fz * k
                s.clamped += 1
            force[0], force[1], force[2] = fx, fy, fz
        lib.hdSetDoublev(HD_CURRENT_FORCE, force)
        lib.hdEndFrame(h)
        found, fatal, internal, warm = drain(t0)
        if found == 2:
            s.fatal_internal, s.fatal_code, s.final_zero_frame = internal, fatal, 1
        elif found == 1:
            s.gain, s.quiet = 0.0, 0
            if warm:
                s.warm = 1
        if s.stop and s.gain == 0.0:
            s.ramped_out = 1
        q = s.smp_seq
        s.smp_seq = q + 1
        s.tick += 1
        s.pos_mm[0], s.pos_mm[1], s.pos_mm[2] = pos[0], pos[1], pos[2]
        s.buttons = btn[0]
        s.t_host = t0
        s.smp_seq = q + 2
        _time(s, t0)
        return HD_CALLBACK_CONTINUE

    return frame


def _time(s: ServoState, t0: float) -> None:
    n = s.n_timing
    s.tick_start[n % TIMING] = t0
    s.tick_duration[n % TIMING] = time.monotonic() - t0
    s.n_timing = n + 1
