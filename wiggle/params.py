"""Method, haptic-feedback and device parameters: the dataclasses and their validation.

A parameter file has three tables; every key carries its unit in its name::

    [method]                      # the wiggling method (paper section II-A, eqs. 1-5)
    rate_hz = 100.0               # f_s, the software (loop) rate
    window_s = 1.0                # T, the sliding window span; L = round(T * f_s)
    sigma_min_m = 0.0707          # wiggle std. deviation at and below which K = K_max
    sigma_max_m = 0.3             # wiggle std. deviation at and above which K = K_min
    k_min_n_per_m = 100.0         # K_min
    k_max_n_per_m = 1000.0        # K_max

    [haptic]                      # force feedback (paper section II-C, eqs. 6-9)
    max_deviation_m = 0.05        # x_hd, the device deviation the force range refers to
    force_min_n = 0.2             # f_hd,min at x_hd
    force_max_n = 0.8             # f_hd,max at x_hd
    force_limit_n = 0.88          # |f_hd| is always clamped to this
    force_ramp_s = 0.5            # the force ramps in and out (start, recovery, stop) over this

    [device]
    frame = "auto"                # device-to-base rotation: "auto", "identity", "touch" or [qx, qy, qz, qw]
    scale = "auto"                # s, marker metres per device metre; "auto" = sqrt(2) sigma_max / x_hd

Every value is validated when built (:meth:`Params.from_dict`); a bad key or value raises
:class:`~wiggle.errors.InputError` naming it. Quaternions are (x, y, z, w). Files and presets
are read by :func:`wiggle.files.parameters.load_params`; this module reads no file, so the
method can depend on it.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from wiggle.errors import InputError
from wiggle.limits import (
    MAX_FORCE_N,
    MAX_POSITION_M,
    MAX_RATE_HZ,
    MAX_STIFFNESS_N_PER_M,
    MAX_WINDOW_SAMPLES,
    MIN_PARAMETER,
    SCALE_RANGE,
)

#: Device-to-base rotation of the OpenHaptics frame (x right, y up, z toward the user) for an
#: operator facing the robot's workspace: x_d -> -y, y_d -> z, z_d -> -x. Row-major 3x3.
TOUCH_FRAME = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


@dataclass(frozen=True)
class MethodParams:
    """The wiggling method's parameters (paper eqs. 2 and 5). SI units."""

    rate_hz: float = 100.0
    window_s: float = 1.0
    sigma_min_m: float = 0.0707
    sigma_max_m: float = 0.3
    k_min_n_per_m: float = 100.0
    k_max_n_per_m: float = 1000.0

    def window_samples(self, rate_hz: float | None = None) -> int:
        """Window length L = round(T * f_s) in samples, at ``rate_hz`` (default: ``self.rate_hz``)."""
        return round(self.window_s * (self.rate_hz if rate_hz is None else rate_hz))


@dataclass(frozen=True)
class HapticParams:
    """Force-feedback parameters (paper eqs. 6-9). SI units."""

    max_deviation_m: float = 0.05
    force_min_n: float = 0.2
    force_max_n: float = 0.8
    force_limit_n: float = 0.88
    force_ramp_s: float = 0.5

    @property
    def k_hd_min(self) -> float:
        """K_hd,min = f_hd,min / x_hd in N/m (eq. 6)."""
        return self.force_min_n / self.max_deviation_m

    @property
    def k_hd_max(self) -> float:
        """K_hd,max = f_hd,max / x_hd in N/m (eq. 6)."""
        return self.force_max_n / self.max_deviation_m


@dataclass(frozen=True)
class DeviceParams:
    """How device deviations map into the base frame: ``x_m = x + scale * R @ d``.

    Attributes
    ----------
    frame : ``"identity"``, ``"touch"``, or a unit quaternion (x, y, z, w) as a tuple.
    scale : s, marker metres per device metre (resolved, never ``"auto"``).
    """

    frame: str | tuple[float, float, float, float] = "identity"
    scale: float = math.sqrt(2.0) * 0.3 / 0.05

    @property
    def rotation(self) -> np.ndarray:
        """R, the (3, 3) device-to-base rotation matrix (row-major)."""
        if self.frame == "identity":
            return np.eye(3)
        if self.frame == "touch":
            return TOUCH_FRAME.copy()
        from scipy.spatial.transform import Rotation

        return Rotation.from_quat(np.asarray(self.frame, dtype=float)).as_matrix()


@dataclass(frozen=True)
class Params:
    """All parameters of a run, as resolved from a file (``origin``) or the defaults."""

    method: MethodParams = field(default_factory=MethodParams)
    haptic: HapticParams = field(default_factory=HapticParams)
    device: DeviceParams = field(default_factory=DeviceParams)
    origin: str = "built-in defaults"
    #: Whether the source named ``[device] frame`` (else ``"auto"``: identity until a source
    #: with a frame of its own resolves it, as ``--source openhaptics`` does to ``touch``).
    frame_explicit: bool = field(default=False, compare=False)

    def to_dict(self) -> dict[str, Any]:
        """The resolved parameters as plain data (what output files store as JSON)."""
        device = asdict(self.device)
        if isinstance(self.device.frame, tuple):
            device["frame"] = list(self.device.frame)
        return {
            "method": asdict(self.method),
            "haptic": asdict(self.haptic),
            "device": device,
            "origin": self.origin,
        }

    @classmethod
    def from_dict(
        cls, data: dict[str, Any], origin: str = "dict", path: Path | None = None
    ) -> Params:
        """Validate and build parameters from plain data (a parsed TOML file or stored JSON).

        Raises
        ------
        InputError
            naming the first bad key or value.
        """
        return _build(data, origin, path)

    def with_device_frame(self, frame: str | tuple[float, float, float, float]) -> Params:
        """A copy with another device frame (the scale is kept)."""
        data = self.to_dict()
        data["device"]["frame"] = frame
        return _build(data, self.origin, None)

    def with_method(self, **changes: float) -> Params:
        """A copy with some method values replaced (validated like a file)."""
        data = self.to_dict()
        data["method"].update(changes)
        return _build(data, self.origin, None)


_SECTIONS = {"method": MethodParams, "haptic": HapticParams, "device": DeviceParams}


def _build(data: dict[str, Any], origin: str, path: Path | None) -> Params:
    data = dict(data)
    data.pop("origin", None)
    for section in data:
        if section not in _SECTIONS:
            raise InputError(
                path, f"unknown table [{section}] (expected one of: method, haptic, device)"
            )
    method = _section(data, "method", path)
    haptic = _section(data, "haptic", path)
    device_raw = _section(data, "device", path, numeric=False)

    for key, value in {**method, **haptic}.items():
        section = "method" if key in method else "haptic"
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise InputError(path, f"must be a number, got {value!r}", f"key {section}.{key}")
        if not _finite(value) or value <= 0:
            raise InputError(
                path, f"must be a positive finite number, got {value!r}", f"key {section}.{key}"
            )
    m = MethodParams(**{k: float(v) for k, v in method.items()})
    h = HapticParams(**{k: float(v) for k, v in haptic.items()})
    for section, values in (("method", asdict(m)), ("haptic", asdict(h))):
        for key, value in values.items():
            limit = _upper_bound(key)
            if limit is not None and value > limit[0]:
                raise InputError(
                    path,
                    f"{value:g} exceeds the physical limit {limit[0]:g} {limit[1]}",
                    f"key {section}.{key}",
                )
            if limit is not None and value < MIN_PARAMETER[limit[1]]:
                raise InputError(
                    path,
                    f"{value:g} is below the smallest meaningful value "
                    f"{MIN_PARAMETER[limit[1]]:g} {limit[1]}",
                    f"key {section}.{key}",
                )
    _ordered(path, "method.sigma_min_m", m.sigma_min_m, "method.sigma_max_m", m.sigma_max_m)
    _ordered(path, "method.k_min_n_per_m", m.k_min_n_per_m, "method.k_max_n_per_m", m.k_max_n_per_m)
    _ordered(path, "haptic.force_min_n", h.force_min_n, "haptic.force_max_n", h.force_max_n)
    if m.window_samples() > MAX_WINDOW_SAMPLES:
        raise InputError(
            path,
            f"window of {m.window_s} s at {m.rate_hz} Hz holds {m.window_samples()} samples; at most {MAX_WINDOW_SAMPLES}",
            "key method.window_s",
        )
    if m.window_samples() < 3:
        raise InputError(
            path,
            f"window of {m.window_s} s at {m.rate_hz} Hz holds {m.window_samples()} samples; at least 3 needed",
            "key method.window_s",
        )

    frame: str | tuple[float, float, float, float] = device_raw.get("frame", "auto")
    if isinstance(frame, str):
        if frame not in ("auto", "identity", "touch"):
            raise InputError(
                path,
                f'must be "auto", "identity", "touch" or [qx, qy, qz, qw], got {frame!r}',
                "key device.frame",
            )
    else:
        frame = unit_quaternion(frame, path, "key device.frame")
    scale = device_raw.get("scale", "auto")
    if scale == "auto":
        scale = math.sqrt(2.0) * m.sigma_max_m / h.max_deviation_m
    elif (
        isinstance(scale, bool)
        or not isinstance(scale, int | float)
        or not _finite(scale)
        or scale <= 0
    ):
        raise InputError(
            path, f'must be a positive number or "auto", got {scale!r}', "key device.scale"
        )
    if not SCALE_RANGE[0] <= scale <= SCALE_RANGE[1]:
        raise InputError(
            path,
            f"{scale:g} marker m per device m is outside {SCALE_RANGE[0]:g}..{SCALE_RANGE[1]:g}"
            + (
                " (auto: sqrt(2) sigma_max_m / haptic.max_deviation_m)"
                if device_raw.get("scale", "auto") == "auto"
                else ""
            ),
            "key device.scale",
        )
    # "auto": the source's own frame, resolved where the source is known (a Touch's own
    # axes take "touch"; every other source gives base-aligned deviations: identity).
    explicit = device_raw.get("frame", "auto") != "auto"
    if frame == "auto":
        frame = "identity"
    return Params(m, h, DeviceParams(frame, float(scale)), origin, frame_explicit=explicit)


def _finite(value: int | float) -> bool:
    """Whether a number is finite; an integer too large for a float is not (stored JSON and
    TOML keep integers of any size, and ``float()`` of one would overflow)."""
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


def _upper_bound(key: str) -> tuple[float, str] | None:
    """The largest sensible value of a parameter, by the unit its name carries."""
    if key.endswith("_hz"):
        return MAX_RATE_HZ, "Hz"
    if key.endswith("_n_per_m"):
        return MAX_STIFFNESS_N_PER_M, "N/m"
    if key.endswith("_m"):
        return MAX_POSITION_M, "m"
    if key.endswith("_n"):
        return MAX_FORCE_N, "N"
    if key.endswith("_s"):
        return 3600.0, "s"
    return None


def _section(
    data: dict[str, Any], name: str, path: Path | None, numeric: bool = True
) -> dict[str, Any]:
    raw = data.get(name, {})
    if not isinstance(raw, dict):
        raise InputError(path, f"[{name}] must be a table", f"key {name}")
    known = {f.name for f in fields(_SECTIONS[name])}
    for key in raw:
        if key not in known:
            raise InputError(
                path,
                f"unknown key (expected one of: {', '.join(sorted(known))})",
                f"key {name}.{key}",
            )
    return dict(raw)


def _ordered(path: Path | None, low_key: str, low: float, high_key: str, high: float) -> None:
    if not low < high:
        raise InputError(
            path, f"must be less than {high_key} = {high}, got {low}", f"key {low_key}"
        )


def unit_quaternion(value: Any, path: Path | None, where: str) -> tuple[float, float, float, float]:
    """Validate a unit quaternion (x, y, z, w) within 1e-6 and return it normalised."""
    try:
        q = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise InputError(
            path, f"must be a quaternion [qx, qy, qz, qw], got {value!r}", where
        ) from None
    if q.shape != (4,) or not np.all(np.isfinite(q)):
        raise InputError(path, f"must be a quaternion [qx, qy, qz, qw], got {value!r}", where)
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > 1e-6:
        raise InputError(path, f"quaternion must have unit norm, got norm {norm:.6g}", where)
    q = q / norm
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))
