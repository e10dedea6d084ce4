"""``--source`` specs -> device sources. Each source's module is imported only when chosen
(so the OpenHaptics library is loaded only for ``openhaptics``)."""

from __future__ import annotations

from pathlib import Path

from wiggle.devices.base import DeviceSource
from wiggle.params import Params


class SourceSpecError(ValueError):
    """A ``--source`` value that names no source."""


SOURCE_KINDS = ("sim", "csv:PATH", "udp[:HOST:PORT]", "openhaptics[:DEVICE]")


def open_source(spec: str, params: Params, seed: int = 0, units: str = "m") -> DeviceSource:
    """Build the source named by ``spec`` (not started yet).

    Raises
    ------
    SourceSpecError
        for an unknown or malformed spec (a usage error).
    InputError
        for a replay file that cannot be read.
    """
    kind, _, rest = spec.partition(":")
    if kind == "sim" and not rest:
        from wiggle.devices.sim import SimulatedOperator

        return SimulatedOperator.from_params(params, seed=seed)
    if kind == "csv" and rest:
        from wiggle.devices.replay import CsvReplaySource

        return CsvReplaySource(Path(rest), params, units=units)
    if kind == "udp":
        from wiggle.devices.udp import UdpSource, parse_udp_spec

        try:
            host, port = parse_udp_spec(spec)
        except ValueError as exc:
            raise SourceSpecError(f"{spec}: {exc}") from None
        return UdpSource(host, port)
    if kind == "openhaptics":
        from wiggle.devices.openhaptics import OpenHapticsSource

        return OpenHapticsSource(rest or None, force_ramp_s=params.haptic.force_ramp_s)
    raise SourceSpecError(f"unknown source {spec!r} (expected one of: {', '.join(SOURCE_KINDS)})")
