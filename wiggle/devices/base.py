"""The interface every device source implements.

A source delivers the device's endpoint deviation from its zero position in the device
frame, in metres (sources convert at their boundary: OpenHaptics reports millimetres), and
the button bitmask (bit 0 = button 1, "done"). It accepts a feedback force in the device
frame, in newtons, already clamped by the caller to the device's limit.

The recorder's loop calls, at its own rate::

    source.start()
    while ...:
        sample = source.read(t)        # newest sample; t = loop time in s since start
        source.send_force(f)           # (3,) N, device frame
        source.observe(view)           # what the operator sees (only the sim uses it)
    source.stop()                      # always: sends zero force, releases the device

Clocked sources (``sim``, ``csv``) produce the sample *at* loop time ``t``, so the loop may
run faster than real time; live sources (``udp``, ``openhaptics``) ignore ``t`` and return
their newest sample.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from wiggle.errors import WiggleError


class DeviceLost(WiggleError):
    """The device stopped answering or reported an error; the message says which and why."""


@dataclass(frozen=True)
class DeviceSample:
    """One reading of the device.

    Attributes
    ----------
    position : (3,) endpoint deviation from the zero position, m, device frame.
    buttons : bitmask, bit 0 = button 1 ("done").
    seq : the source's sequence number of this reading (increasing).
    t_device : the device's own time stamp in s, or NaN when it has none.
    """

    position: np.ndarray
    buttons: int = 0
    seq: int = 0
    t_device: float = float("nan")


@dataclass(frozen=True)
class DeviceWarning:
    """A recoverable device error: the force was paused and ramps back in once it clears.

    Attributes
    ----------
    t_host : when the device first reported it, host monotonic clock, s.
    code : the device's error code (OpenHaptics: an HD_* force error).
    name : the code's name (``"HD_EXCEEDED_MAX_VELOCITY"``).
    count : how many ticks reported it in a row (a warm-motor spell reports every tick).
    t_last : when it was reported last, s.
    """

    t_host: float
    code: int
    name: str
    count: int = 1
    t_last: float = float("nan")


@dataclass(frozen=True)
class OperatorView:
    """What the operator sees on the screen (paper II-B), for the simulated operator.

    Attributes
    ----------
    t : loop time, s.
    reference_axes : (3,) semi-axes (m, descending) of the reference ellipsoid, or None in a
        free demonstration.
    reference_frame : (3, 3) its principal frame (columns in the order of the axes), or None.
    commanded_axes : (3,) semi-axes (m, descending) of the commanded compliance ellipsoid.
    commanded_frame : (3, 3) its principal frame.
    size_accuracy : live size accuracy in % (eq. 11), or None.
    orientation_accuracy : live orientation accuracy in % (eq. 14), or None.
    valid : False while the window is warming up.
    trial : current trial number (0-based), or -1.
    """

    t: float
    reference_axes: np.ndarray | None
    reference_frame: np.ndarray | None
    commanded_axes: np.ndarray
    commanded_frame: np.ndarray
    size_accuracy: float | None = None
    orientation_accuracy: float | None = None
    valid: bool = False
    trial: int = -1


class DeviceSource(Protocol):
    """A haptic device, real or simulated."""

    #: Name recorded in the session's ``source`` attribute (``sim``, ``udp://127.0.0.1:5005``, ...).
    name: str
    #: True if ``read(t)`` produces the sample at loop time t (may run faster than real time).
    clocked: bool

    def start(self) -> None:
        """Open the device (raise :class:`DeviceLost` with the reason if it cannot be)."""

    def read(self, t: float) -> DeviceSample:
        """The newest sample (clocked sources: the sample at loop time ``t`` s).

        Raises :class:`DeviceLost` when the device is gone (timeout, error).
        """

    def send_force(self, force: np.ndarray) -> None:
        """Command the force (3,) N in the device frame (already clamped)."""

    # Optional: ``force_gain() -> float``, the share of the commanded force the device
    # applies now, in [0, 1]: below 1 while it ramps its force (OpenHaptics: in at the
    # start and after a force error, out at the stop). A source without it applies the
    # whole force (the recorder takes 1).

    def observe(self, view: OperatorView) -> None:
        """What the operator sees; only the simulated operator reacts to it."""

    def stop(self) -> None:
        """Send zero force and release the device. Safe to call twice and after errors."""

    def device_info(self) -> dict[str, Any]:
        """Model, nominal/continuous max force (N), usable workspace (m): the session's ``device_info``."""


@dataclass
class SourceStats:
    """Counters a source keeps for the report (packets dropped, malformed, ...)."""

    counts: dict[str, int] = field(default_factory=dict)

    def bump(self, key: str, n: int = 1) -> None:
        """Add ``n`` to counter ``key``."""
        self.counts[key] = self.counts.get(key, 0) + n
