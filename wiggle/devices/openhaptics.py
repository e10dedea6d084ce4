"""``openhaptics[:DEVICE]``: a 3D Systems Touch (or any OpenHaptics device) through libHD.

A small ctypes binding of our own to the OpenHaptics HD API. Importing this module loads
nothing: the library is loaded by :meth:`OpenHapticsSource.start`, so every other source
works on machines without OpenHaptics.

How it runs
-----------
``start()`` initialises the device, enables force output, reads ``HD_UPDATE_RATE`` and
schedules one asynchronous callback at the highest priority on the HD servo scheduler (its
own thread). Each servo tick the callback, and only it, talks to the device::

    hdBeginFrame
    read HD_CURRENT_POSITION (mm) and HD_CURRENT_BUTTONS   -> the newest sample (seqlock)
    hdSetDoublev(HD_CURRENT_FORCE, gain x the commanded force, clamped to the continuous force)
    hdEndFrame
    hdGetError: force errors pause the force (ramped back in); any other error ends it

The callback is C (``hd_servo.c``, built at install time), so no tick waits for the Python
interpreter; where it was not built, the same rules run in Python
(:mod:`wiggle.devices.hd_servo`), and ``start()`` then lowers the GIL switch interval to
0.5 ms (``gil_switch_interval``) so the servo thread gets the interpreter within a tick.
The recorder's loop (100 Hz) exchanges the newest sample and the force command with it
lock-free (a lock held by the loop would delay a servo tick). The rules, the ramps and the
shutdown order (``hdStopScheduler``, ``hdUnschedule``, ``hdDisableDevice``, the SDK
examples' order) are documented in :mod:`wiggle.devices.hd_servo` and ``hd_servo.c``.

Units: millimetres only at the OpenHaptics boundary (positions, workspace); everything this
module returns is in metres and newtons, in the OpenHaptics device frame (x right, y up,
z toward the user).

API values used (OpenHaptics 3.x headers; copies read in public repositories)
-----------------------------------------------------------------------------
From ``hdDefines.h`` (github.com/hhmai/PhantomAPI, ``include/HD/hdDefines.h``, commit
e01998cb43cf04cdafa7595392b3a352ce7f4941, HD_VERSION 3.30):

- types: ``HHD``, ``HDerror``, ``HDenum``, ``HDuint`` = unsigned int; ``HDint`` = int;
  ``HDushort`` = unsigned short; ``HDstring`` = const char *;
  ``HDErrorInfo = {HDerror errorCode; int internalErrorCode; HHD hHD;}``
- ``HD_SUCCESS`` 0x0000; error codes 0x0100-0x0600 (table ``HD_ERROR_NAMES`` below)
- ``HD_CURRENT_BUTTONS`` 0x2000, ``HD_CURRENT_POSITION`` 0x2050,
  ``HD_DEVICE_MODEL_TYPE`` 0x2501, ``HD_DEVICE_SERIAL_NUMBER`` 0x2504,
  ``HD_USABLE_WORKSPACE_DIMENSIONS`` 0x2551 (6 doubles: minx, miny, minz, maxx, maxy, maxz, mm),
  ``HD_NOMINAL_MAX_FORCE`` 0x2603, ``HD_NOMINAL_MAX_CONTINUOUS_FORCE`` 0x2604 (N),
  ``HD_CURRENT_FORCE`` 0x2700 (3 doubles, N), ``HD_FORCE_OUTPUT`` 0x4000
- ``HD_MAX_SCHEDULER_PRIORITY`` = USHRT_MAX = 65535, ``HD_MIN_SCHEDULER_PRIORITY`` 0,
  ``HD_DEFAULT_SCHEDULER_PRIORITY`` = (max + min) / 2 = 32767
- ``HD_INVALID_HANDLE`` 0xFFFFFFFF, ``HD_DEFAULT_DEVICE`` NULL

From ``hdDevice.h`` and ``hdScheduler.h`` (github.com/ShepherdSosimple/AcuRobot_G1_CtrPlt,
``hdDevice.h`` / ``hdScheduler.h``, commit a252ff9fc3c0df80669c1de1a361e0677b7ae872):

- ``HHD hdInitDevice(HDstring)``, ``void hdDisableDevice(HHD)``,
  ``void hdBeginFrame(HHD)``, ``void hdEndFrame(HHD)``,
  ``HDErrorInfo hdGetError()`` (by value; pops the most recent error first),
  ``HDstring hdGetErrorString(HDerror)``, ``void hdEnable(HDenum)``,
  ``void hdGetDoublev(HDenum, HDdouble *)``, ``void hdGetIntegerv(HDenum, HDint *)``,
  ``HDstring hdGetString(HDenum)``, ``void hdSetDoublev(HDenum, const HDdouble *)``
- ``typedef unsigned int HDCallbackCode``; ``HD_CALLBACK_DONE`` 0, ``HD_CALLBACK_CONTINUE`` 1;
  ``typedef unsigned long HDSchedulerHandle``;
  ``typedef HDCallbackCode (HDCALLBACK *HDSchedulerCallback)(void *pUserData)``;
  ``void hdStartScheduler()``, ``void hdStopScheduler()``,
  ``HDSchedulerHandle hdScheduleAsynchronous(HDSchedulerCallback, void *, HDushort)``,
  ``void hdUnschedule(HDSchedulerHandle)``

From ``hdExport.h`` (same SDK): on Linux ``HDAPIENTRY`` and ``HDCALLBACK`` are
``__attribute__((stdcall))``, which gcc ignores on x86_64 and aarch64, so the C calling
convention (``ctypes.CDLL``, ``ctypes.CFUNCTYPE``) is right there; on 32-bit x86 it is a
real stdcall that ctypes cannot express on Linux, so that platform is refused.
"""

from __future__ import annotations

import atexit
import ctypes
import ctypes.util
import math
import os
import platform
import sys
import time
import weakref
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any, NamedTuple

import numpy as np

from wiggle.devices.base import DeviceLost, DeviceSample, DeviceWarning, OperatorView, SourceStats
from wiggle.devices.hd_servo import (
    ServoExchange,
    ServoState,
    bind_library,
    load_compiled,
    python_callback,
)

# ---- HD API values (sources: module docstring) ----------------------------------------------

HD_SUCCESS = 0x0000
HD_ERROR_NAMES: dict[int, str] = {
    0x0000: "HD_SUCCESS",
    0x0100: "HD_INVALID_ENUM",
    0x0101: "HD_INVALID_VALUE",
    0x0102: "HD_INVALID_OPERATION",
    0x0103: "HD_INVALID_INPUT_TYPE",
    0x0104: "HD_BAD_HANDLE",
    0x0200: "HD_WARM_MOTORS",
    0x0201: "HD_EXCEEDED_MAX_FORCE",
    0x0202: "HD_EXCEEDED_MAX_FORCE_IMPULSE",
    0x0203: "HD_EXCEEDED_MAX_VELOCITY",
    0x0204: "HD_FORCE_ERROR",
    0x0300: "HD_DEVICE_FAULT",
    0x0301: "HD_DEVICE_ALREADY_INITIATED",
    0x0302: "HD_COMM_ERROR",
    0x0303: "HD_COMM_CONFIG_ERROR",
    0x0304: "HD_TIMER_ERROR",
    0x0400: "HD_ILLEGAL_BEGIN",
    0x0401: "HD_ILLEGAL_END",
    0x0402: "HD_FRAME_ERROR",
    0x0500: "HD_INVALID_PRIORITY",
    0x0501: "HD_SCHEDULER_FULL",
    0x0600: "HD_INVALID_LICENSE",
}

HD_UPDATE_RATE = 0x2600
HD_CURRENT_BUTTONS = 0x2000
HD_CURRENT_POSITION = 0x2050
HD_DEVICE_MODEL_TYPE = 0x2501
HD_DEVICE_SERIAL_NUMBER = 0x2504
HD_USABLE_WORKSPACE_DIMENSIONS = 0x2551
HD_NOMINAL_MAX_FORCE = 0x2603
HD_NOMINAL_MAX_CONTINUOUS_FORCE = 0x2604
HD_CURRENT_FORCE = 0x2700
HD_FORCE_OUTPUT = 0x4000

HD_MAX_SCHEDULER_PRIORITY = 0xFFFF  # USHRT_MAX
HD_MIN_SCHEDULER_PRIORITY = 0
HD_DEFAULT_SCHEDULER_PRIORITY = (HD_MAX_SCHEDULER_PRIORITY + HD_MIN_SCHEDULER_PRIORITY) // 2

HD_CALLBACK_DONE = 0
HD_CALLBACK_CONTINUE = 1

HD_INVALID_HANDLE = 0xFFFFFFFF
HD_DEFAULT_DEVICE = None  # NULL: the device configured as default in Touch Setup

#: Force warnings of one code this close together are one spell (one event), s.
COALESCE_S = 0.05

#: Environment variable naming the library file, checked before the system search.
LIBRARY_ENV = "WIGGLE_LIBHD"

#: Device-name spelling that selects ``HD_DEFAULT_DEVICE`` (``openhaptics`` alone does too).
DEFAULT_DEVICE_NAME = "default"

_MM_PER_M = 1000.0  # OpenHaptics reports millimetres; dividing rounds correctly (43 mm -> 0.043 m)


class HDErrorInfo(ctypes.Structure):
    """``HDErrorInfo`` of hdDefines.h, returned by value from ``hdGetError``."""

    _fields_ = (
        ("errorCode", ctypes.c_uint),
        ("internalErrorCode", ctypes.c_int),
        ("hHD", ctypes.c_uint),
    )


#: ``HDSchedulerCallback``: ``HDCallbackCode (*)(void *pUserData)``.
HDSchedulerCallback = ctypes.CFUNCTYPE(ctypes.c_uint, ctypes.c_void_p)

_DOUBLE_P = ctypes.POINTER(ctypes.c_double)
_PROTOTYPES: tuple[tuple[str, Any, tuple[Any, ...]], ...] = (
    ("hdInitDevice", ctypes.c_uint, (ctypes.c_char_p,)),
    ("hdDisableDevice", None, (ctypes.c_uint,)),
    ("hdBeginFrame", None, (ctypes.c_uint,)),
    ("hdEndFrame", None, (ctypes.c_uint,)),
    ("hdGetError", HDErrorInfo, ()),
    ("hdGetErrorString", ctypes.c_char_p, (ctypes.c_uint,)),
    ("hdEnable", None, (ctypes.c_uint,)),
    ("hdGetDoublev", None, (ctypes.c_uint, _DOUBLE_P)),
    ("hdGetIntegerv", None, (ctypes.c_uint, ctypes.POINTER(ctypes.c_int))),
    ("hdGetString", ctypes.c_char_p, (ctypes.c_uint,)),
    ("hdSetDoublev", None, (ctypes.c_uint, _DOUBLE_P)),
    ("hdStartScheduler", None, ()),
    ("hdStopScheduler", None, ()),
    (
        "hdScheduleAsynchronous",
        ctypes.c_ulong,
        (HDSchedulerCallback, ctypes.c_void_p, ctypes.c_ushort),
    ),
    ("hdUnschedule", None, (ctypes.c_ulong,)),
)

_INSTALL_HINT = (
    "install OpenHaptics for Linux (the 3D Systems Touch device driver and the OpenHaptics "
    f"Developer Edition, which provide libHD.so) or set {LIBRARY_ENV} to the full path of libHD.so"
)


def error_name(code: int) -> str:
    """The ``HD_*`` name of an HD error code (``"unknown HD error"`` if not in hdDefines.h)."""
    return HD_ERROR_NAMES.get(code, "unknown HD error")


def library_path(library: str | os.PathLike[str] | None = None) -> str:
    """The libHD file to load: ``library``, else ``$WIGGLE_LIBHD``, else the system's libHD.

    Parameters
    ----------
    library : an explicit path, or None.

    Returns
    -------
    str : a path, or a bare name for the dynamic loader's search path.
    """
    if library is not None:
        return os.fspath(library)
    env = os.environ.get(LIBRARY_ENV)
    if env:
        return env
    return ctypes.util.find_library("HD") or "libHD.so"


def load_library(path: str) -> ctypes.CDLL:
    """Load libHD from ``path`` and declare the prototypes this module calls.

    Raises
    ------
    DeviceLost
        if the file cannot be loaded or lacks an HD function, with the install hint.
    """
    if platform.machine().lower() in ("i386", "i486", "i586", "i686", "x86"):
        # hdExport.h: HDAPIENTRY is a real stdcall there, which ctypes.CDLL would corrupt.
        raise DeviceLost("openhaptics: 32-bit x86 is not supported (libHD uses stdcall there)")
    try:
        lib = ctypes.CDLL(path)
    except OSError as exc:
        reason = " ".join(str(exc).split())
        raise DeviceLost(
            f"openhaptics: cannot load the OpenHaptics HD library {path!r} ({reason}): {_INSTALL_HINT}"
        ) from None
    for name, restype, argtypes in _PROTOTYPES:
        try:
            fn = getattr(lib, name)
        except AttributeError:
            raise DeviceLost(
                f"openhaptics: {path!r} does not export {name}, so it is not the OpenHaptics HD library: {_INSTALL_HINT}"
            ) from None
        fn.restype = restype
        fn.argtypes = argtypes
    return lib


class _HDError(NamedTuple):
    """An error the device reported (code None: the servo callback itself failed)."""

    code: int | None
    internal: int
    where: str
    text: str = ""

    def describe(self) -> str:
        """One line: what failed, the code and its name, the device's own text."""
        if self.code is None:
            return f"{self.where}: {self.text}"
        msg = f"{self.where}: {error_name(self.code)} (0x{self.code:04X}, internal error {self.internal})"
        return f"{msg}: {self.text}" if self.text else msg


# Live sources get zero force and a released device when the interpreter exits with one
# still started (an exception that skipped stop()). Registered at the first start().
_LIVE: weakref.WeakSet[OpenHapticsSource] = weakref.WeakSet()
_ATEXIT_REGISTERED = False


def _stop_all_at_exit() -> None:
    for src in list(_LIVE):
        src.stop()


def parse_device(spec: str) -> str | None:
    """The device name of an ``openhaptics[:DEVICE]`` spec; None for the default device.

    Raises
    ------
    ValueError
        if ``spec`` is not an ``openhaptics`` spec.
    """
    kind, sep, rest = spec.partition(":")
    if kind != "openhaptics":
        raise ValueError(f"not an openhaptics source: {spec!r}")
    return None if not sep or rest in ("", DEFAULT_DEVICE_NAME) else rest


class OpenHapticsSource:
    """A live OpenHaptics device (3D Systems Touch family) as a :class:`DeviceSource`.

    Parameters
    ----------
    device : the device's configuration name (as in Touch Setup), or None / ``"default"``
        for ``HD_DEFAULT_DEVICE``.
    zero_mm : (3,) zero position in mm, OpenHaptics device frame; None takes the device's
        position at ``start()``. Readings are the deviation from it.
    timeout_s : ``read()`` raises :class:`DeviceLost` when the newest servo reading is older
        than this, s.
    start_timeout_s : how long ``start()`` waits for the first servo tick, s.
    library : path of libHD; None uses ``$WIGGLE_LIBHD``, then the system search, then
        ``libHD.so``.
    gil_switch_interval : ``sys.setswitchinterval`` value (s) while started with the Python
        callback, so the servo thread gets the GIL within a servo period; None leaves it alone.
    force_ramp_s : the force ramps in (start, recovery) and out (stop) over this long, s.
    force_clear_s, warm_clear_s : after a force error (warm motors), the force stays off
        until none came for this long, s, then ramps back in.
    backend : ``"c"`` (the compiled callback, hd_servo.c), ``"python"`` (ctypes), or
        ``"auto"`` (the compiled one where it was built).

    Attributes
    ----------
    name : ``openhaptics:DEVICE`` (``openhaptics:default`` for the default device).
    clocked : False: a live device, ``read(t)`` ignores ``t``.
    stats : counters: ``servo_ticks``, ``force_clamped`` (ticks where the safety clamp
        reduced the force), updated at ``stop()``.
    """

    clocked = False

    def __init__(
        self,
        device: str | None = None,
        *,
        zero_mm: Sequence[float] | None = None,
        timeout_s: float = 0.5,
        start_timeout_s: float = 2.0,
        library: str | os.PathLike[str] | None = None,
        gil_switch_interval: float | None = 0.0005,
        force_ramp_s: float = 0.5,
        force_clear_s: float = 0.1,
        warm_clear_s: float = 1.0,
        backend: str = "auto",
    ) -> None:
        self.device = None if device in (None, "", DEFAULT_DEVICE_NAME) else device
        self.name = f"openhaptics:{self.device or DEFAULT_DEVICE_NAME}"
        if zero_mm is not None:
            z = np.asarray(zero_mm, dtype=float)
            if z.shape != (3,) or not np.all(np.isfinite(z)):
                raise ValueError(f"zero_mm must be 3 finite numbers (mm), got {zero_mm!r}")
            self._zero_given: tuple[float, float, float] | None = (
                float(z[0]),
                float(z[1]),
                float(z[2]),
            )
        else:
            self._zero_given = None
        if not timeout_s > 0 or not start_timeout_s > 0:
            raise ValueError("timeout_s and start_timeout_s must be positive (s)")
        self.timeout_s = float(timeout_s)
        self.start_timeout_s = float(start_timeout_s)
        self._library = library
        self._gil_switch_interval = gil_switch_interval
        if backend not in ("auto", "c", "python"):
            raise ValueError(f"backend must be auto, c or python, got {backend!r}")
        if not (force_ramp_s >= 0 and force_clear_s > 0 and warm_clear_s > 0):
            raise ValueError("force_ramp_s must be >= 0, force_clear_s and warm_clear_s > 0 (s)")
        self.backend = backend
        self.force_ramp_s = float(force_ramp_s)
        self.force_clear_s = float(force_clear_s)
        self.warm_clear_s = float(warm_clear_s)
        self.stats = SourceStats()
        self._lib: ctypes.CDLL | None = None
        self._lib_path = ""
        self._info: dict[str, Any] = {}
        self._reset_state()

    # ---- state ------------------------------------------------------------------------------

    def _reset_state(self) -> None:
        self._handle: int | None = None  # HHD from hdInitDevice
        self._sched: int | None = None  # HDSchedulerHandle
        self._scheduler_started = False
        self._started = False
        self._zero_mm = (0.0, 0.0, 0.0)
        # The servo callback's state (wiggle/devices/hd_servo.py): shared lock-free.
        self._state = ServoState()
        self._exchange = ServoExchange(self._state)
        self._callback_error: str | None = None  # the Python callback itself failed
        self._warnings: list[DeviceWarning] = []
        self._force_limit = 0.0  # N, nominal max continuous force
        self.update_rate_hz = 1000.0
        self.servo_backend = ""
        self._saved_switch_interval: float | None = None

    # ---- DeviceSource -------------------------------------------------------------------------

    def start(self) -> None:
        """Load libHD, open the device and start the 1 kHz servo callback.

        Raises
        ------
        DeviceLost
            the library is missing, the device cannot be initialised, reports an error, or
            the servo does not tick within ``start_timeout_s``; the device is released.
        RuntimeError
            if already started.
        """
        if self._started:
            raise RuntimeError(f"{self.name}: already started")
        global _ATEXIT_REGISTERED
        self._reset_state()
        self._info = {}
        self._lib_path = library_path(self._library)
        self._lib = load_library(self._lib_path)
        if not _ATEXIT_REGISTERED:
            atexit.register(_stop_all_at_exit)
            _ATEXIT_REGISTERED = True
        self._started = True
        _LIVE.add(self)
        try:
            self._open()
        except BaseException:
            self._shutdown()
            raise

    def read(self, t: float) -> DeviceSample:
        """The newest servo reading (``t`` is ignored: a live device).

        Parameters
        ----------
        t : loop time, s (unused).

        Returns
        -------
        DeviceSample : position = deviation from the zero position, m, OpenHaptics device
            frame; buttons = HD_CURRENT_BUTTONS; seq = servo tick count.

        Raises
        ------
        DeviceLost
            the servo callback ended on a communication, timer, scheduler or device error,
            or its newest reading is older than ``timeout_s``. (Force errors do not end it:
            :meth:`take_warnings`.)
        """
        if not self._started:
            raise RuntimeError(f"{self.name}: read() before start()")
        err = self._fatal()
        if err is not None:
            raise DeviceLost(f"{self.name}: {err}")
        self._collect_warnings()
        snap = self._exchange.sample()
        age = math.inf if snap is None else time.monotonic() - snap.t_host
        if age > self.timeout_s:
            raise DeviceLost(
                f"{self.name}: no servo reading for {age:.2f} s (timeout {self.timeout_s:g} s): the HD scheduler stalled or the device stopped answering"
            )
        assert snap is not None
        zx, zy, zz = self._zero_mm
        pos = np.array([snap.x_mm - zx, snap.y_mm - zy, snap.z_mm - zz]) / _MM_PER_M
        return DeviceSample(position=pos, buttons=snap.buttons, seq=snap.tick)

    def take_warnings(self) -> list[DeviceWarning]:
        """The spells of force errors the servo met that are over (no report of the same code
        for ``COALESCE_S``), oldest first; after ``stop()`` all of them. The recording goes on:
        the force was zeroed and ramps back in once they clear."""
        self._collect_warnings()
        now = time.monotonic()
        over = [not self._started or now - w.t_last > COALESCE_S for w in self._warnings]
        done = [w for w, o in zip(self._warnings, over, strict=True) if o]
        self._warnings = [w for w, o in zip(self._warnings, over, strict=True) if not o]
        return done

    def servo_timings(self) -> tuple[list[float], list[float]]:
        """The recent servo ticks' start times (host monotonic clock) and callback durations,
        s: up to 65536 ticks (about a minute at 1 kHz); kept after ``stop()``."""
        return self._exchange.timings()

    def send_force(self, force: np.ndarray) -> None:
        """Command the force for the next servo ticks.

        Parameters
        ----------
        force : (3,) N, OpenHaptics device frame, already clamped by the caller. The servo
            ramps it (start, recovery, stop) and clamps its norm again to the device's
            nominal max continuous force.

        Raises
        ------
        ValueError
            if ``force`` is not 3 finite numbers (the force is set to zero first).
        """
        f = np.asarray(force, dtype=float)
        if f.shape != (3,) or not np.all(np.isfinite(f)):
            self._exchange.command(0.0, 0.0, 0.0)
            raise ValueError(f"{self.name}: force must be 3 finite numbers (N), got {force!r}")
        self._exchange.command(float(f[0]), float(f[1]), float(f[2]))

    def force_gain(self) -> float:
        """The servo's ramp gain on its latest tick, in [0, 1]: the share of the commanded
        force the device applies (it ramps in at the start and after a force error, out at
        the stop; hd_servo.c). An aligned double, written by the servo thread only."""
        if not self._started:
            return 0.0
        return float(self._exchange.state.gain)

    def observe(self, view: OperatorView) -> None:
        """Nothing: the operator looks at the screen, not at us."""

    def stop(self) -> None:
        """Ramp the force out, then stop the scheduler, unschedule, disable the device (the
        SDK examples' order): zero force is in effect before ``hdStopScheduler``.

        Waits at most ``force_ramp_s + timeout_s`` for the ramp. Safe to call twice, before
        ``start()`` and after errors; never raises for device errors.
        """
        if not self._started:
            return
        st = self._state
        st.stop = 1  # the last command stays: the gain, not the force, ramps to zero
        if self._sched is not None:
            _wait_for(lambda: bool(st.ramped_out or st.done), self.force_ramp_s + self.timeout_s)
            # one more tick after the ramp: the zero force has been written
            t0 = st.tick
            _wait_for(lambda: bool(st.done) or st.tick >= t0 + 1, self.timeout_s)
        self._shutdown()

    def device_info(self) -> dict[str, Any]:
        """The device as opened: model, serial, forces (N), usable workspace (m).

        Returns
        -------
        dict : ``model``, ``serial_number``, ``max_force`` (N, HD_NOMINAL_MAX_FORCE),
            ``max_continuous_force`` (N, HD_NOMINAL_MAX_CONTINUOUS_FORCE, also the servo's
            force clamp), ``workspace_min`` / ``workspace_max`` ((3,) m, usable workspace
            corners in device coordinates, not relative to the zero), ``zero_position``
            ((3,) m, device coordinates), ``frame``, ``device``, ``library``, ``units``.
            Before ``start()`` only ``device`` and ``frame``.
        """
        base: dict[str, Any] = {
            "driver": "OpenHaptics HD",
            "device": self.device or DEFAULT_DEVICE_NAME,
            "frame": "openhaptics device frame: x right, y up, z toward the user",
        }
        return {**base, **self._info}

    # ---- context manager ----------------------------------------------------------------------

    def __enter__(self) -> OpenHapticsSource:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ---- opening and closing ------------------------------------------------------------------

    def _open(self) -> None:
        lib = self._lib
        assert lib is not None
        name = None if self.device is None else self.device.encode()
        handle = int(lib.hdInitDevice(name if name is not None else HD_DEFAULT_DEVICE))
        err = self._pop_error("hdInitDevice")
        if handle != HD_INVALID_HANDLE:
            self._handle = handle
        if handle == HD_INVALID_HANDLE or err is not None:
            why = (
                err.describe()
                if err is not None
                else "hdInitDevice: HD_INVALID_HANDLE without an error"
            )
            raise DeviceLost(
                f"{self.name}: cannot initialise the device ({why}); is it connected, powered and configured (Touch Setup / Touch Diagnostic)?"
            )

        max_force = self._get_double(HD_NOMINAL_MAX_FORCE, 1)[0]
        cont_force = self._get_double(HD_NOMINAL_MAX_CONTINUOUS_FORCE, 1)[0]
        ws = self._get_double(HD_USABLE_WORKSPACE_DIMENSIONS, 6)
        model = _decode(lib.hdGetString(HD_DEVICE_MODEL_TYPE))
        serial = _decode(lib.hdGetString(HD_DEVICE_SERIAL_NUMBER))
        self._raise_on_error("reading the device properties")
        if not (math.isfinite(cont_force) and cont_force > 0):
            raise DeviceLost(
                f"{self.name}: the device reports a nominal max continuous force of {cont_force!r} N: no safe force limit"
            )
        self._force_limit = cont_force
        self._info = {
            "model": model,
            "serial_number": serial,
            "max_force": max_force,
            "max_continuous_force": cont_force,
            "workspace_min": [v / _MM_PER_M for v in ws[:3]],
            "workspace_max": [v / _MM_PER_M for v in ws[3:]],
            "library": self._lib_path,
            "units": {
                "max_force": "N",
                "max_continuous_force": "N",
                "workspace_min": "m",
                "workspace_max": "m",
                "zero_position": "m",
            },
        }

        lib.hdEnable(HD_FORCE_OUTPUT)
        self._raise_on_error("hdEnable(HD_FORCE_OUTPUT)")

        # The servo rate, not an assumed 1 kHz: ramps and recovery times are in ticks.
        rate = (ctypes.c_int * 1)()
        lib.hdGetIntegerv(HD_UPDATE_RATE, rate)
        if self._pop_error("hdGetIntegerv(HD_UPDATE_RATE)") is None and rate[0] > 0:
            self.update_rate_hz = float(rate[0])
        self._info["update_rate_hz"] = self.update_rate_hz

        st = self._state
        bind_library(st, lib, self._handle)
        st.force_limit = cont_force
        f = self.update_rate_hz
        st.ramp_step = 1.0 if self.force_ramp_s <= 0 else 1.0 / (self.force_ramp_s * f)
        st.clear_ticks = max(1, round(self.force_clear_s * f))
        st.warm_clear_ticks = max(1, round(self.warm_clear_s * f))
        st.quiet = st.clear_ticks  # at start the force ramps in at once
        st.gain = 0.0

        compiled = load_compiled() if self.backend in ("auto", "c") else None
        if self.backend == "c" and compiled is None:
            raise DeviceLost(
                f"{self.name}: the compiled servo callback was not built (no C compiler at install?); use the python backend"
            )
        # The callback object must outlive the scheduling: libHD keeps only the C pointer.
        if compiled is not None:
            self.servo_backend = "c"
            self._servo_lib = compiled
            address = ctypes.cast(compiled.wg_servo_callback, ctypes.c_void_p).value
            self._callback = HDSchedulerCallback(address)
        else:
            self.servo_backend = "python"
            if self._gil_switch_interval is not None:
                # A Python callback needs the GIL every tick: hand it over sooner.
                self._saved_switch_interval = sys.getswitchinterval()
                sys.setswitchinterval(self._gil_switch_interval)
            self._callback = HDSchedulerCallback(self._python_tick(python_callback(lib, st)))
        self._info["servo_callback"] = self.servo_backend
        self._sched = int(
            lib.hdScheduleAsynchronous(
                self._callback, ctypes.addressof(st), HD_MAX_SCHEDULER_PRIORITY
            )
        )
        self._raise_on_error("hdScheduleAsynchronous")
        lib.hdStartScheduler()
        self._scheduler_started = True
        self._raise_on_error("hdStartScheduler")

        if not _wait_for(
            lambda: self._exchange.sample() is not None or bool(st.done), self.start_timeout_s
        ):
            raise DeviceLost(
                f"{self.name}: the HD servo scheduler did not run within {self.start_timeout_s:g} s"
            )
        err = self._fatal()
        if err is not None:
            raise DeviceLost(f"{self.name}: {err}")
        snap = self._exchange.sample()
        assert snap is not None
        self._zero_mm = (
            self._zero_given if self._zero_given is not None else (snap.x_mm, snap.y_mm, snap.z_mm)
        )
        self._info["zero_position"] = [v / _MM_PER_M for v in self._zero_mm]

    def _shutdown(self) -> None:
        """Release whatever ``_open`` acquired, in the SDK examples' order; never raises."""
        lib = self._lib
        st = self._state
        st.stop = 1
        self._exchange.command(0.0, 0.0, 0.0)
        if lib is not None:
            if self._scheduler_started:
                lib.hdStopScheduler()
            if self._sched is not None:
                lib.hdUnschedule(self._sched)
            if self._handle is not None:
                lib.hdDisableDevice(self._handle)
            self._drain_errors()  # errors of the teardown itself change nothing now
        self._collect_warnings()
        self.stats.bump("servo_ticks", int(st.tick))
        self.stats.bump("force_clamped", int(st.clamped))
        self.stats.bump("force_warnings", int(st.n_warnings))
        if self._saved_switch_interval is not None:
            sys.setswitchinterval(self._saved_switch_interval)
            self._saved_switch_interval = None
        self._sched = None
        self._scheduler_started = False
        self._handle = None
        self._started = False
        _LIVE.discard(self)

    def _fatal(self) -> str | None:
        """What ended the servo callback, one line, or None while it runs."""
        st = self._state
        if self._callback_error is not None:
            return self._callback_error
        code = int(st.fatal_code)
        if not code:
            return None
        text = _decode(self._lib.hdGetErrorString(code)) if self._lib is not None else ""
        return _HDError(code, int(st.fatal_internal), "servo", text).describe()

    def _collect_warnings(self) -> None:
        new, lost = self._exchange.warnings()
        for k, (t_host, code) in enumerate(new):
            last = self._warnings[-1] if self._warnings else None
            extra = lost if k == 0 else 0  # lost ones precede the first kept one
            if last is not None and last.code == code and t_host - last.t_last <= COALESCE_S:
                self._warnings[-1] = replace(last, count=last.count + 1 + extra, t_last=t_host)
            else:
                self._warnings.append(
                    DeviceWarning(t_host, code, error_name(code), 1 + extra, t_host)
                )

    def _python_tick(self, frame: Callable[[], int]) -> Callable[[int | None], int]:
        def tick(_user_data: int | None) -> int:
            # Nothing may propagate into C: ctypes would print the traceback and return 0.
            try:
                return frame()
            except BaseException as exc:
                self._exchange.command(0.0, 0.0, 0.0)
                self._callback_error = f"servo callback: {type(exc).__name__}: {exc}"
                self._state.done = 1
                return HD_CALLBACK_DONE

        return tick

    # ---- helpers ------------------------------------------------------------------------------

    def _drain_errors(self) -> list[HDErrorInfo]:
        """Pop the HD error stack (most recent first), at most 32 entries."""
        lib = self._lib
        out: list[HDErrorInfo] = []
        if lib is None:
            return out
        for _ in range(32):  # bounded: a broken library must not hang us
            e = lib.hdGetError()
            if e.errorCode == HD_SUCCESS:
                break
            out.append(e)
        return out

    def _pop_error(self, where: str) -> _HDError | None:
        """The most recent HD error (the stack emptied), or None."""
        errs = self._drain_errors()
        if not errs:
            return None
        e = errs[0]
        text = ""
        if self._lib is not None:
            text = _decode(self._lib.hdGetErrorString(e.errorCode))
        more = f" (+{len(errs) - 1} earlier)" if len(errs) > 1 else ""
        return _HDError(int(e.errorCode), int(e.internalErrorCode), where + more, text)

    def _raise_on_error(self, where: str) -> None:
        err = self._pop_error(where)
        if err is not None:
            raise DeviceLost(f"{self.name}: {err.describe()}")

    def _get_double(self, pname: int, n: int) -> list[float]:
        assert self._lib is not None
        buf = (ctypes.c_double * n)()
        self._lib.hdGetDoublev(pname, buf)
        return list(buf)


def _decode(s: bytes | None) -> str:
    return "" if s is None else s.decode("utf-8", errors="replace")


def _wait_for(cond: Callable[[], bool], timeout_s: float) -> bool:
    """Poll ``cond`` every millisecond for up to ``timeout_s`` s; its last value."""
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            return cond()
        time.sleep(0.001)
    return True
