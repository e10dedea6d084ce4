"""``--source`` specs -> device sources. Each source's module is imported only when chosen
(so the OpenHaptics library is loaded only for ``openhaptics``)."""

from __future__ import annotations

from pathlib import Path

from wiggle.devices.base import DeviceSource
from wiggle.params import Params


class SourceSpecError(ValueError):
    """A ``--source`` value that names no source."""


SOURCE_KINDS = (
    "sim[:overwrite=T0:T1,...]",
    "csv:PATH",
    "udp[:HOST:PORT]",
    "openhaptics[:DEVICE]",
)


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
    if kind == "sim":
        from wiggle.devices.sim import SimulatedOperator

        sim = SimulatedOperator.from_params(params, seed=seed)
        if rest:
            sim.overwrite_spans = _overwrite_spans(spec, rest)
        return sim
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


def _overwrite_spans(spec: str, rest: str) -> tuple[tuple[float, float], ...]:
    """``overwrite=T0:T1,T2:T3`` -> spans in s over which the simulated person holds button 2."""
    key, sep, value = rest.partition("=")
    if key != "overwrite" or not sep:
        raise SourceSpecError(f"{spec}: the simulated operator takes overwrite=T0:T1,... only")
    spans = []
    for part in value.split(","):
        a, sep, b = part.partition(":")
        try:
            t0, t1 = float(a), float(b)
        except ValueError:
            raise SourceSpecError(f"{spec}: expected T0:T1 in seconds, got {part!r}") from None
        if not sep or not (0 <= t0 < t1) or t1 == float("inf"):
            raise SourceSpecError(f"{spec}: a span needs 0 <= T0 < T1, got {part!r}")
        spans.append((t0, t1))
    return tuple(sorted(spans))
